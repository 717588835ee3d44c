"""The link budget (link/budget.py), its fleet keys ([link] in hil/fleet/) and its CLI."""

from __future__ import annotations

import json
import math

import pytest

from hil.cli.link_emu import main as cli_main
from hil.fleet import FleetError, load_fleet
from link import budget as bud
from link.radio import RadioParams, analytic

# hardware.md, "MAVLink wire sizes (confirmed, common.xml)"
HARDWARE_MD_SIZES = {
    "HEARTBEAT": (17, 21),
    "ATTITUDE": (36, 40),
    "GLOBAL_POSITION_INT": (36, 40),
    "SET_ATTITUDE_TARGET": (47, 51),
    "RADIO_STATUS": (17, 21),
}


@pytest.mark.parametrize("name", sorted(HARDWARE_MD_SIZES))
def test_wire_sizes_match_the_hardware_table(name):
    v1, v2 = HARDWARE_MD_SIZES[name]
    assert bud.frame_bytes(name, 1) == v1
    assert bud.frame_bytes(name, 2) == v2
    assert bud.frame_bytes(name, 2, signing=True) == v2 + 13


def test_extensions_are_counted_on_request():
    assert bud.frame_bytes("SET_ATTITUDE_TARGET", 2, extensions=True) == 63  # + thrust_body[3]
    with pytest.raises(bud.BudgetError, match="cannot be signed"):
        bud.frame_bytes("HEARTBEAT", 1, signing=True)
    with pytest.raises(bud.BudgetError, match="unknown MAVLink message 'NOPE'"):
        bud.frame_bytes("NOPE")


def test_sample_frames_have_the_budgeted_size():
    from pymavlink.dialects.v20 import common as mavlink2

    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    for name in ("HEARTBEAT", "GLOBAL_POSITION_INT", "SET_ATTITUDE_TARGET", "ATTITUDE", "SYS_STATUS"):
        assert len(bud.sample_frame(name, mav)) == bud.frame_bytes(name, 2)


def test_physical_limit_for_three_vehicles_is_600_over_273():
    cfg = bud.BudgetConfig(n_vehicles=3)
    assert bud.guidance_bytes_per_vehicle(cfg) == 91
    assert bud.physical_limit_hz(cfg) == pytest.approx(600 / 273)
    # the zero-overhead maximum with heartbeats is the same arithmetic by hand
    hb = 21 * (3 + 1)  # three vehicles and the ground, 1 Hz each
    assert bud.max_rate_hz(cfg, zero_overhead=True) == pytest.approx((600 - hb) / 273, abs=0.001)


def test_utilisation_is_the_sum_of_packet_channel_times():
    p = RadioParams()
    cfg = bud.BudgetConfig(n_vehicles=3, guidance_rate_hz=0.5, radio=p)
    # ground: 3 x 51 B per update, heartbeat 1 Hz apart; vehicles: 40 B per update, heartbeat 1 Hz
    by_hand = (
        0.5 * analytic.packet_channel_time_s(153, p)
        + analytic.packet_channel_time_s(21, p)
        + 3 * (0.5 * analytic.packet_channel_time_s(40, p) + analytic.packet_channel_time_s(21, p))
    )
    rho, rho0 = bud.utilisation(cfg)
    assert rho == pytest.approx(by_hand)
    assert rho0 == pytest.approx((0.5 * 153 + 21 + 3 * (0.5 * 40 + 21)) * 8 / 4800)


def test_equal_rates_share_packets_and_big_bursts_split():
    cfg = bud.BudgetConfig(n_vehicles=6, guidance_rate_hz=1.0)
    ground = [b for b in bud.bursts(cfg) if b.radio == "ground"]
    assert len(ground) == 1 and ground[0].bytes == 6 * 51 + 21
    assert ground[0].packets == [255, 327 - 255]  # five 51 B frames fill a packet exactly
    assert bud.pack_frames([279], 255) == [255, 24]


def test_max_rate_and_max_vehicles_are_consistent():
    cfg = bud.BudgetConfig(n_vehicles=3)
    r = bud.max_rate_hz(cfg)
    assert 0 < r < bud.physical_limit_hz(cfg)
    assert bud.utilisation(cfg, guidance_hz=r)[0] <= 1.0 < bud.utilisation(cfg, guidance_hz=r + 0.01)[0]
    n = bud.max_vehicles(cfg)
    assert bud.utilisation(cfg, n)[0] <= 1.0 < bud.utilisation(cfg, n + 1)[0]
    assert bud.max_rate_hz(bud.BudgetConfig(n_vehicles=3, mavlink_version=1)) > r  # v1 frames are smaller
    assert bud.max_rate_hz(bud.BudgetConfig(n_vehicles=3, signing=True)) < r


def test_paper_default_fleet_fits_with_headroom():
    rep = bud.compute(bud.BudgetConfig(n_vehicles=3, guidance_rate_hz=1.0))
    assert rep.verdict == "FITS" and rep.headroom > 0.2
    assert "Verdict: FITS" in bud.format_report(rep)


def _rows(text: str) -> list[list[str]]:
    return [ln.split() for ln in text.splitlines() if ln.startswith("  ")]


def test_the_report_tables_carry_every_figure_in_its_own_column():
    rep = bud.compute(bud.BudgetConfig(n_vehicles=3, guidance_rate_hz=1.0))
    rep.simulation = bud.simulate(rep.cfg, 20.0, 1, "staggered")
    rows = _rows(bud.format_report(rep))
    assert ["message", "v1", "v2", "v2+sig", "used"] in rows
    for name, size in rep.sizes.items():
        v1 = "-" if size["v1"] is None else str(size["v1"])
        assert [name, v1, str(size["v2"]), str(size["v2_signed"]), str(size["used"])] in rows
    for r in rep.per_radio:
        who = ["ground", "radio"] if r["radio"] == "ground" else ["each", "vehicle", f"(x{r['copies']})"]
        packets = str(r["packets"]).split()
        figures = [
            f"{r['rate_hz']:.3g}",
            str(r["burst_bytes"]),
            *packets,
            f"{r['channel_s_per_burst'] * 1e3:.1f}",
        ]
        assert who + figures in rows
    for name, row in rep.latency.items():
        figures = [f"{row['fixed_s']:.3f}", f"{row['queueing_s']:.3f}", f"{row['total_s']:.3f}"]
        assert name.split() + figures + [row["radio"], str(row["packet_bytes"])] in rows
    for name, row in rep.simulation["latency"].items():
        figures = [f"{row[k]:.3f}" for k in ("mean_s", "p50_s", "p95_s")] + [str(row["count"])]
        assert name.split() + figures in rows


def test_latency_model_bounds_the_emulator():
    """The analytic mean (P-K, Poisson) is conservative for periodic traffic; the fixed part of
    the frame last in its burst is a floor its measured latency never beats."""
    cfg = bud.BudgetConfig(n_vehicles=3, guidance_rate_hz=1.0)
    table = bud.latency_table(cfg)
    sim = bud.simulate(cfg, duration_s=60.0, seed=3, phases="staggered")
    assert sim["collided_transmissions"] == 0 and not any(sim["drops"].values())
    for key, row in sim["latency"].items():
        assert row["max_s"] >= table[key]["fixed_s"] - 1e-9  # the frame last in its burst
        assert row["mean_s"] <= table[key]["total_s"]
    # carrier-on utilisation measured = air time per second of the budget's packets
    air = sum(
        b.rate_hz * (1 if b.radio == "ground" else 3) * sum(cfg.radio.air_time_s(s) for s in b.packets)
        for b in bud.bursts(cfg)
    )
    assert sim["utilisation"] == pytest.approx(air, rel=0.01)


def test_aligned_vehicles_collide_staggered_ones_do_not():
    """Vehicles sending on GPS-aligned fixes key up within the sensing delay of each other."""
    cfg = bud.BudgetConfig(n_vehicles=3, guidance_rate_hz=1.0)
    aligned = bud.simulate(cfg, duration_s=30.0, seed=1, phases="aligned")
    staggered = bud.simulate(cfg, duration_s=30.0, seed=1, phases="staggered")
    assert aligned["drops"]["collision"] > 0 and staggered["drops"]["collision"] == 0
    free = bud.simulate(cfg, duration_s=30.0, seed=1, phases="random")
    assert {k for k, v in free["drops"].items() if v} <= {"collision", "half_duplex"}
    with pytest.raises(bud.BudgetError, match="phases"):
        bud.simulate(cfg, 1.0, phases="sync")


# ------------------------------------------------------------------ fleet keys
def _fleet(repo_root, extra: str, **replace: str) -> str:
    text = (repo_root / "hil" / "fleets" / "paper-ideal.toml").read_text()
    for old, new in replace.items():
        text = text.replace(old, new)
    return text + extra


def test_fleet_link_table_and_vehicle_names(tmp_path, repo_root):
    cfg = load_fleet(repo_root / "hil" / "fleets" / "paper-ideal.toml")
    assert [v.name for v in cfg.vehicles] == ["A", "B", "C"] and cfg.link.radio == RadioParams()
    f = tmp_path / "fleet.toml"
    f.write_text(
        _fleet(
            repo_root,
            '[link]\npreset = "9600"\nber = 1e-4\nmavlink_version = 1\n'
            'downlink = { GLOBAL_POSITION_INT = "guidance", HEARTBEAT = 0.5 }\n',
            **{"rate_hz = 50.0": "rate_hz = 0.5", 'name = "A"': 'name = "X"', 'name = "B"': 'name = "Y"'},
        )
    )
    cfg = load_fleet(f)
    assert [v.name for v in cfg.vehicles] == ["X", "Y", "C"]
    assert cfg.link.radio.air_bps == 9600.0 and cfg.link.radio.ber == 1e-4
    b = cfg.link.budget  # the fleet's own: its vehicles, its radio, its one guidance rate
    assert (b.mavlink_version, b.guidance_rate_hz, b.n_vehicles, b.radio) == (1, 0.5, 3, cfg.link.radio)


@pytest.mark.parametrize(
    "text, words",
    [
        ("[link]\nair_bps = 'fast'\n", "[link] air_bps: must be a number"),
        ("[link]\nairbps = 4800\n", "[link] airbps: unknown key"),
        ("[link]\nchannel = 45\n", "[link] channel: RadioParams.channel"),
        ("[link]\npreset = 'lora'\n", "[link] preset"),
        ("[link]\nmax_utilisation = 1.5\n", "[link] max_utilisation"),
        ("[link\n", "TOML syntax error"),
    ],
)
def test_bad_fleet_link_tables_name_file_and_key(tmp_path, repo_root, text, words):
    f = tmp_path / "bad.toml"
    f.write_text(_fleet(repo_root, text))
    with pytest.raises(FleetError) as info:
        load_fleet(f)
    assert words in str(info.value) and str(info.value).startswith(f"{f}:")


# ------------------------------------------------------------------ CLI
def test_budget_cli_from_arguments_alone(capsys):
    assert cli_main(["budget", "--vehicles", "3", "--rate", "1.5", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["inputs"]["n_vehicles"] == 3 and rep["inputs"]["guidance_rate_hz"] == 1.5
    assert rep["physical_limit_hz"] == pytest.approx(600 / 273)
    assert rep["verdict"] == "DOES NOT FIT"


def test_budget_cli_text_with_fleet_and_both_versions(capsys, repo_root):
    fleet = str(repo_root / "hil" / "fleets" / "paper-ideal.toml")
    assert cli_main(["budget", "--fleet", fleet, "--mavlink", "1"]) == 0
    out = capsys.readouterr().out
    assert "MAVLink 1" in out and "Verdict:" in out and "Physical limit" in out
    assert cli_main(["budget", "--fleet", fleet, "--signing"]) == 0
    assert "v2+sig" in capsys.readouterr().out


def test_budget_cli_with_a_fleet_runs_at_its_one_guidance_rate(capsys, repo_root):
    # the fleet's [guidance] rate_hz (50 Hz here), not the budget's 1 Hz default; --rate still wins
    fleet = str(repo_root / "hil" / "fleets" / "paper-ideal.toml")
    assert cli_main(["budget", "--fleet", fleet, "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["inputs"]["guidance_rate_hz"] == 50.0 and rep["inputs"]["n_vehicles"] == 3
    assert cli_main(["budget", "--fleet", fleet, "--rate", "2", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["inputs"]["guidance_rate_hz"] == 2.0


@pytest.mark.parametrize(
    "argv, words",
    [
        (["budget", "--uplink", "SET_ATTITUDE_TARGET"], "expected NAME=RATE"),
        (["budget", "--downlink", "GLOBAL_POSITION_INT=-1"], "RATE must be a number within 0.001..1000"),
        (["budget", "--downlink", "GLOBAL_POSITION_INT=nan"], "RATE must be a number within 0.001..1000"),
        (["budget", "--mavlink", "1", "--signing"], "cannot be signed"),
        (["budget", "--param", "nope=1"], "unknown radio parameter 'nope'"),
        (["budget", "--fleet", "/nonexistent.toml"], "cannot read"),
        (["budget", "--rate", "nan"], "argument --rate: must be a finite number within 0.001..1000"),
        (["budget", "--rate", "1e6"], "argument --rate: must be a finite number within 0.001..1000"),
        (["budget", "--simulate", "1e7"], "argument --simulate: must be a finite number within 0..3600"),
        (["budget", "--rate", "1000", "--simulate", "60"], "more than 200000 (about 20 s of CPU)"),
        (["budget", "--param", "carrier_sense_s=nan"], "RadioParams.carrier_sense_s must be a finite number"),
        (["budget", "--param", "turnaround_s=inf"], "RadioParams.turnaround_s must be a finite number"),
        (["budget", "--param", "air_bps=-1"], "RadioParams.air_bps must be a number > 0"),
        (
            ["budget", "--air-bps", "1e12"],
            "argument --air-bps: must be a finite number within 50..1000000000",
        ),
    ],
)
def test_budget_cli_errors_are_one_line_exit_2(capsys, argv, words):
    assert cli_main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and len(err.splitlines()) == 1


def test_tools_budget_script_runs(repo_root):
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, str(repo_root / "tools" / "budget.py"), "--vehicles", "2"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "2 vehicles" in out and "Verdict: FITS" in out
    assert not math.isnan(len(out))


# -- the largest guidance rate: a bisection, the same answer as the grid scan ---------------------
def _scan_max_rate_hz(cfg, limit=1.0, zero_overhead=False, n_vehicles=None, step_hz=0.001):
    """The former max_rate_hz: every grid rate up to the physical limit, the largest that fits."""
    top = bud.physical_limit_hz(cfg, n_vehicles)
    best = 0.0
    for k in range(1, int(top / step_hz) + 2):
        rho, rho0 = bud.utilisation(cfg, n_vehicles, k * step_hz)
        if (rho0 if zero_overhead else rho) <= limit + 1e-12:
            best = k * step_hz
    return best


@pytest.mark.parametrize(
    "changes",
    [
        {},
        {"n_vehicles": 1},
        {"n_vehicles": 7, "signing": True},
        {"mavlink_version": 1},
        {"downlink": {"GLOBAL_POSITION_INT": "guidance", "HEARTBEAT": 1.0, "SYS_STATUS": 0.5}},
        # a fixed rate near the answer: there the guidance frames share the heartbeat's bursts
        {"n_vehicles": 9, "downlink": {"GLOBAL_POSITION_INT": "guidance", "HEARTBEAT": 1.5}},
    ],
)
@pytest.mark.parametrize("limit, zero_overhead", [(1.0, False), (0.8, False), (1.0, True), (0.3, False)])
def test_max_rate_equals_the_grid_scan_on_ordinary_inputs(changes, limit, zero_overhead):
    cfg = bud.BudgetConfig(**changes)
    assert bud.max_rate_hz(cfg, limit, zero_overhead) == _scan_max_rate_hz(cfg, limit, zero_overhead)


def test_max_rate_equals_the_grid_scan_where_a_shared_burst_fits_above_the_line():
    """A fixed rate whose shared burst fits although slightly lower rates do not."""
    for n in range(1, 13):
        cfg = bud.BudgetConfig(n_vehicles=n)
        for limit in (0.5, 0.9):
            assert bud.max_rate_hz(cfg, limit, n_vehicles=n) == _scan_max_rate_hz(cfg, limit, n_vehicles=n)


def test_max_rate_is_fast_on_a_fast_radio():
    """1 Mbit/s (the scan: 33 s) and 1 Tbit/s (the scan: ~10**12 grid rates); the bisection ~40."""
    import time

    for air_bps in (1e6, 1e12):
        cfg = bud.BudgetConfig(radio=RadioParams(air_bps=air_bps))
        t0 = time.process_time()
        rate = bud.max_rate_hz(cfg)
        assert time.process_time() - t0 < 2.0
        assert 0 < rate <= bud.physical_limit_hz(cfg) + 0.001
        assert (
            bud.utilisation(cfg, None, rate)[0] <= 1.0 + 1e-12 < bud.utilisation(cfg, None, rate + 0.001)[0]
        )
