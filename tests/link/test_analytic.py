"""Closed-form link formulas (link/radio/analytic.py) and the parameter table."""

from __future__ import annotations

import numpy as np
import pytest

from link.radio import RadioParams, analytic, params_from_mapping
from link.radio.params import PRESETS


def test_defaults_reproduce_the_mu4_figure_of_75_ms_per_32_bytes():
    p = RadioParams()
    assert p.air_time_s(32) + p.turnaround_s == pytest.approx(0.075, abs=0.001)
    assert 32 * 8 / (p.air_time_s(32) + p.turnaround_s) == pytest.approx(3400, rel=0.01)


def test_air_time_formula_and_fec_parity():
    p = RadioParams(fec=True)
    assert p.coded_bytes(247) == 255 and p.coded_bytes(248) == 248 + 16
    body = p.coded_bytes(p.header_bytes + 100 + p.crc_bytes)
    assert p.air_time_s(100) == pytest.approx(8 * (p.preamble_bytes + p.sync_bytes + body) / 4800)


def test_channels_span_the_paper_band():
    f = [RadioParams(channel=k).frequency_hz for k in range(40)]
    assert f[0] == 429.25e6 and f[-1] == pytest.approx(429.7375e6)
    assert np.allclose(np.diff(f), 12.5e3)


def test_free_space_loss_at_429_mhz():
    # 20 log10(4 pi d f / c): 1 km at 429.25 MHz = 85.1 dB, +6.02 dB per doubling
    assert analytic.fspl_db(1000, 429.25e6) == pytest.approx(85.1, abs=0.05)
    assert analytic.fspl_db(2000, 429.25e6) - analytic.fspl_db(1000, 429.25e6) == pytest.approx(
        6.0206, abs=1e-3
    )
    p = RadioParams()
    assert analytic.rx_power_dbm(1000, p) == pytest.approx(10 - 85.1, abs=0.05)


def test_packet_success_probability_against_monte_carlo():
    rng = np.random.default_rng(5)
    ber = 3e-3
    for fec in (False, True):
        p = RadioParams(fec=fec)
        q = analytic.packet_success_prob(60, ber, p)
        n = 20000
        if not fec:
            bits = 8 * (p.sync_bytes + p.header_bytes + 60 + p.crc_bytes)
            ok = (rng.binomial(bits, ber, n) == 0).mean()
        else:
            p_byte = 1 - (1 - ber) ** 8
            blocks = analytic.fec_blocks(60, p)
            sync_ok = rng.binomial(8 * p.sync_bytes, ber, n) == 0
            blocks_ok = np.all(rng.binomial(blocks, p_byte, (n, len(blocks))) <= 4, axis=1)
            ok = (sync_ok & blocks_ok).mean()
        assert ok == pytest.approx(q, abs=4 * np.sqrt(q * (1 - q) / n))
    assert analytic.packet_success_prob(60, 3e-3, RadioParams(fec=True)) > analytic.packet_success_prob(
        60, 3e-3, RadioParams()
    )


def test_rssi_scale_is_sik():
    assert analytic.rssi_sik_units(-127) == 0 and analytic.rssi_sik_units(-50) == 146
    assert analytic.rssi_sik_units(20) == 255


def test_params_from_mapping_converts_and_names_bad_keys():
    p = params_from_mapping({"air_bps": "9600", "fec": "true", "channel": 3.0})
    assert p.air_bps == 9600.0 and p.fec is True and p.channel == 3
    with pytest.raises(ValueError, match="where: unknown radio parameter 'x'"):
        params_from_mapping({"x": 1}, where="where")
    with pytest.raises(ValueError, match="'fec' must be bool"):
        params_from_mapping({"fec": "maybe"})
    with pytest.raises(ValueError, match="'channel' must be int"):
        params_from_mapping({"channel": 1.5})
    for preset in PRESETS.values():
        params_from_mapping(preset)
