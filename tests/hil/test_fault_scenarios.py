"""Scripted faults in lockstep: the paper's fleet over the MU-2 model
(``examples/paper-radio.toml``), with a ``[[fault]]`` script or a degraded radio.

Each scenario asserts on safety (the true minimum separation against the fleet's safety
distance, ``hil.preflight_check.safety_distance_m``: 1.47 m), on command integrity (every
command a vehicle's parser accepted is byte for byte a frame the ground sent, and every position
the ground accepted one a vehicle sent), and on the logs (the ground's tlog, link states and
counters). The stated bounds:

- radio outage of 5 s: every vehicle's command-loss failsafe within its 2 s timeout of its last
  setpoint, the chosen action (FS_LONG_ACTN 0: wings level on the last heading) flown, the first
  setpoint applied again within ``RECOVERY_S`` of the link's return, every vehicle back LIVE
  and in GUIDED;
- bit-error rates 1e-4 and 1e-3, with the MU-2's packet CRC and without one (``crc_bytes = 0``:
  the flipped bits reach the MAVLink parsers): no corrupted frame accepted on either side;
- a GPS dropout of 10 s on one vehicle: it goes STALE within the stale timeout, the others never,
  and it is LIVE again once its fixes return; the others keep clear (safety distance) while the
  station dead-reckons its last report (``gcs/link_state.py``);
- a radio queue overflow (a station at 4 Hz on a link that carries 1 Hz): with ArduPilot's
  back-off on RADIO_STATUS ``txbuf`` (``gcs/stream_slowdown.py``) no host byte is lost and no
  vehicle fails safe; without it the ground radio's queue overflows.
"""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from gcs.tlog import LOCKSTEP_EPOCH_S, read_tlog
from hil.compose import vehicle_facts
from hil.fleet import parse_fleet
from hil.lockstep.mavlink_link import GCS_RADIO, MavlinkLink
from hil.lockstep.simulation import run_lockstep
from hil.preflight_check import safety_distance_m
from link import wire

FAILSAFE_TIMEOUT_S = 2.0  # firmware_model.firmware.endpoint.EndpointParams.failsafe_timeout_s
GUIDANCE_PERIOD_S = 1.0  # examples/paper-radio.toml
RECOVERY_S = 2.0  # stated: a setpoint is applied again within this of the link's return
STATE_CHANGING = {"SET_ATTITUDE_TARGET", "COMMAND_LONG", "COMMAND_INT", "SET_MODE", "PARAM_SET"}


def _fleet(repo_root, duration_s: float, faults=(), link=None, seed: int = 1, guidance_rate_hz=None):
    data = tomllib.loads((repo_root / "examples" / "paper-radio.toml").read_text())
    data["fleet"].update(duration_s=duration_s, seed=seed)
    data["schedule"] = [c for c in data.get("schedule", []) if c["at_s"] < duration_s]
    data["fault"] = [dict(f) for f in faults]
    data["link"].update(link or {})
    if guidance_rate_hz is not None:
        data["guidance"]["rate_hz"] = guidance_rate_hz
        data["link"].setdefault("downlink", {})["GLOBAL_POSITION_INT"] = 1.0
    return parse_fleet(data, str(repo_root / "examples" / "paper-radio.toml"))


class WatchedLink(MavlinkLink):
    """The radio link, with what every parser accepted and what every side wrote kept aside."""

    def install(self, sched, fleet, station) -> None:
        super().install(sched, fleet, station)
        self.vehicle_parsed: list[tuple[str, bytes]] = []  # state-changing frames a vehicle accepted
        self.ground_parsed: list[bytes] = []  # GLOBAL_POSITION_INT frames the ground accepted
        self.vehicle_written: set[bytes] = set()  # GLOBAL_POSITION_INT frames the vehicles sent
        self._split = wire.WireCodec(0, 0)
        for name, ep in zip(self.names, self.endpoints):
            ep.codec.parse = self._watch(ep.codec.parse, name)
        ground_parse = self.ground.codec.parse

        def parse_ground(data):
            msgs = ground_parse(data)
            self.ground_parsed += [
                bytes(m.get_msgbuf()) for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"
            ]
            return msgs

        self.ground.codec.parse = parse_ground
        self._net_receive = self.net.receive
        self.net.receive = self._receive

    def _watch(self, parse, name):
        def parse_vehicle(data):
            msgs = parse(data)
            self.vehicle_parsed += [
                (name, bytes(m.get_msgbuf())) for m in msgs if m.get_type() in STATE_CHANGING
            ]
            return msgs

        return parse_vehicle

    def _receive(self, radio_id, data, now_s):
        if radio_id != GCS_RADIO:
            for m in self._split.parse(data):
                if m.get_type() == "GLOBAL_POSITION_INT":
                    self.vehicle_written.add(bytes(m.get_msgbuf()))
        self._net_receive(radio_id, data, now_s)


def _src(frame: bytes) -> int:
    return frame[5 if frame[0] == 0xFD else 3]  # the sender's sysid (MAVLink 2 / 1 header)


def _ground_sent(result) -> set[bytes]:
    """Every frame the ground sent, from its tlog."""
    return {frame for _t, frame in read_tlog(result.files["telemetry.tlog"]) if _src(frame) == wire.GCS_SYSID}


def _safety_m(cfg) -> float:
    return safety_distance_m(vehicle_facts(cfg))[0]


def _transitions(summary, name):
    return [(t, a, e, b) for t, a, e, b in summary["link"]["ground"]["vehicles"][name]["transitions"]]


def _min_sep_between(result, t0: float, t1: float) -> float:
    ts = result.timeseries
    t = ts["t_s"]
    sel = (t >= t0) & (t <= t1)
    pos = ts["pos_ned_m"][sel]
    n = pos.shape[1]
    d = [np.linalg.norm(pos[:, i] - pos[:, j], axis=1).min() for i in range(n) for j in range(i + 1, n)]
    return float(min(d))


# -- a 5 s radio outage ----------------------------------------------------------------------------
OUTAGE = (40.0, 5.0)  # in the cluster phase (30-60 s), where the vehicles are closest


@pytest.fixture(scope="module")
def outage_run(repo_root):
    cfg = _fleet(repo_root, 60.0, [{"kind": "radio_outage", "at_s": OUTAGE[0], "duration_s": OUTAGE[1]}])
    link = WatchedLink(cfg, radio=True)
    return cfg, link, run_lockstep(cfg, link=link)


def test_an_outage_loses_every_packet_on_air_and_the_ground_hears_nothing_in_it(outage_run):
    cfg, _link, result = outage_run
    radios = result.summary["link"]["radio"]["radios"]
    assert all(r["drops"]["outage"] > 0 for r in radios.values())
    t0, t1 = OUTAGE[0], OUTAGE[0] + OUTAGE[1]
    vehicles = {v.sysid for v in cfg.vehicles}
    heard_s = (
        np.array([t for t, frame in read_tlog(result.files["telemetry.tlog"]) if _src(frame) in vehicles])
        - LOCKSTEP_EPOCH_S
    )
    # the ground radio's own RADIO_STATUS still reaches its host (it never goes on air), but
    # nothing from a vehicle between the last packet that ended before the outage and
    # the first that started after it (one packet is at most ~0.3 s on air)
    assert not np.any((heard_s > t0 + 0.3) & (heard_s < t1)), "the ground heard a vehicle during the outage"


def test_every_vehicle_fails_safe_within_its_timeout_and_flies_wings_level(outage_run):
    cfg, link, result = outage_run
    t0, t1 = OUTAGE[0], OUTAGE[0] + OUTAGE[1]
    ts = result.timeseries
    t = ts["t_s"]
    for i, name in enumerate(link.names):
        assert result.summary["link"]["vehicles"][name]["failsafe_engaged"] == 1
        sp = np.array(link.setpoint_times[i])
        last_before = sp[sp <= t0 + 0.5].max()
        engaged_at = last_before + FAILSAFE_TIMEOUT_S
        assert t0 - GUIDANCE_PERIOD_S <= last_before <= t0 + 0.5
        # the chosen action, FS_LONG_ACTN 0: wings level on the last heading, from the failsafe
        # until the link returns
        during = (t > engaged_at + 1.5) & (t < t1)
        assert during.sum() > 50
        phi = ts["euler_rad"][during, i, 0]
        psi = np.unwrap(ts["euler_rad"][during, i, 2])
        assert np.max(np.abs(phi)) < np.radians(2.0), f"{name} not wings level in its failsafe"
        assert np.ptp(psi) < np.radians(2.0), f"{name} turned in its failsafe"


def test_the_link_returns_and_every_vehicle_is_guided_and_live_again(outage_run):
    cfg, link, result = outage_run
    t1 = OUTAGE[0] + OUTAGE[1]
    s = result.summary
    for i, name in enumerate(link.names):
        sp = np.array(link.setpoint_times[i])
        first_after = sp[sp >= t1].min()
        assert first_after - t1 <= RECOVERY_S, (
            f"{name}: first setpoint {first_after - t1:.2f} s after the link returned"
        )
        assert s["link"]["vehicles"][name]["mode"] == "GUIDED"
        states = [b for _t, _a, _e, b in _transitions(s, name)]
        assert states[-1] == "LIVE" and "STALE" in states or "FAILSAFE" in states
        assert all(tt < t1 + RECOVERY_S + 1.0 for tt, *_ in _transitions(s, name)[1:])


def test_the_outage_keeps_the_fleet_clear_and_every_command_intact(outage_run):
    cfg, link, result = outage_run
    assert result.summary["true_min_separation_m"] >= _safety_m(cfg)
    sent = _ground_sent(result)
    assert link.vehicle_parsed and all(frame in sent for _name, frame in link.vehicle_parsed)
    # the cluster re-forms after the outage: its end-of-phase shape within 1 m
    assert result.summary["phases"][1]["shape_error_m_at_end"]["median"] <= 1.0


# -- bit errors ------------------------------------------------------------------------------------
@pytest.fixture(
    scope="module",
    params=[(1e-4, 2, 1), (1e-3, 2, 1), (1e-4, 0, 1), (1e-3, 0, 1), (1e-3, 0, 2), (1e-3, 0, 3)],
    ids=[
        "ber1e-4-crc",
        "ber1e-3-crc",
        "ber1e-4-nocrc",
        "ber1e-3-nocrc",
        "ber1e-3-nocrc-seed2",
        "ber1e-3-nocrc-seed3",
    ],
)
def ber_run(repo_root, request):
    ber, crc, seed = request.param
    cfg = _fleet(repo_root, 30.0, link={"ber": ber, "crc_bytes": crc}, seed=seed)
    link = WatchedLink(cfg, radio=True)
    return ber, crc, cfg, link, run_lockstep(cfg, link=link)


def test_no_corrupted_frame_is_ever_accepted(ber_run):
    ber, crc, cfg, link, result = ber_run
    s = result.summary
    radios = s["link"]["radio"]["radios"]
    if crc:  # the MU-2's CRC drops what bit errors touched
        assert sum(r["drops"]["bit_errors"] for r in radios.values()) > 0
        assert sum(r["corrupted_packets"] for r in radios.values()) == 0
    else:  # no radio CRC: corrupted packets reach the MAVLink parsers, whose checksum drops them
        assert sum(r["corrupted_packets"] for r in radios.values()) > 0
        bad = (
            "crc_errors",
            "truncated_frames",
            "garbage_bytes",
            "unknown_msgids",
            "bad_flags",
            "bad_payload",
        )
        vehicles = sum(v[k] for v in s["link"]["vehicles"].values() for k in bad)
        ground = sum(s["link"]["ground"]["counters"][k] for k in bad)
        assert vehicles > 0 and ground > 0
    sent = _ground_sent(result)
    assert link.vehicle_parsed, "no command got through at all"
    bad = [name for name, frame in link.vehicle_parsed if frame not in sent]
    assert not bad, f"{len(bad)} commands accepted that the ground never sent"
    assert link.ground_parsed and all(f in link.vehicle_written for f in link.ground_parsed)


def test_bit_errors_keep_the_fleet_clear(ber_run):
    ber, crc, cfg, link, result = ber_run
    assert result.summary["true_min_separation_m"] >= _safety_m(cfg)


# -- a GPS dropout on one vehicle ------------------------------------------------------------------
DROPOUT = ("B", 35.0, 10.0)


@pytest.fixture(scope="module")
def dropout_run(repo_root):
    name, at, dur = DROPOUT
    cfg = _fleet(repo_root, 60.0, [{"kind": "gps_dropout", "vehicle": name, "at_s": at, "duration_s": dur}])
    link = WatchedLink(cfg, radio=True)
    return cfg, link, run_lockstep(cfg, link=link)


def test_the_vehicle_without_gps_goes_stale_and_comes_back(dropout_run):
    cfg, link, result = dropout_run
    name, at, dur = DROPOUT
    stale_after = result.summary["link"]["ground"].get("stale_after_s", 2.5)
    tr = _transitions(result.summary, name)
    stale = [t for t, _a, e, b in tr if b == "STALE"]
    live_again = [t for t, _a, e, b in tr if b == "LIVE" and t > at]
    assert len(stale) == 1 and at < stale[0] <= at + stale_after + GUIDANCE_PERIOD_S
    assert live_again and live_again[0] <= at + dur + GUIDANCE_PERIOD_S + 0.5
    for other in link.names:
        if other != name:
            assert [b for *_x, b in _transitions(result.summary, other)] == ["LIVE"], f"{other} left LIVE"


def test_no_fix_is_reported_in_the_dropout_and_the_others_keep_clear(dropout_run):
    cfg, link, result = dropout_run
    name, at, dur = DROPOUT
    sysid = cfg.vehicles[[v.name for v in cfg.vehicles].index(name)].sysid
    codec = wire.WireCodec(0, 0)
    fixes = []
    for t, frame in read_tlog(result.files["telemetry.tlog"]):
        for m in codec.parse(frame):
            if m.get_type() == "GLOBAL_POSITION_INT" and m.get_srcSystem() == sysid:
                fixes.append((t - LOCKSTEP_EPOCH_S, m.time_boot_ms / 1000.0))
    fixes = np.array(fixes)
    in_window = (fixes[:, 1] > at) & (fixes[:, 1] < at + dur - 0.2)  # by its time of validity
    assert not np.any(in_window), "a fix from inside the dropout was reported"
    assert np.any(fixes[:, 1] >= at + dur)  # and they come back
    assert _min_sep_between(result, at, at + dur + 5.0) >= _safety_m(cfg)
    assert result.summary["true_min_separation_m"] >= _safety_m(cfg)
    assert all(v["failsafe_engaged"] == 0 for v in result.summary["link"]["vehicles"].values())


# -- a radio queue overflow ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def overflow_runs(repo_root):
    cfg = _fleet(repo_root, 60.0, guidance_rate_hz=4.0)  # positions stay at 1 Hz
    on = run_lockstep(cfg, link=MavlinkLink(cfg, radio=True))
    off = run_lockstep(cfg, link=MavlinkLink(cfg, radio=True, ground_changes={"radio_backoff": False}))
    return cfg, on, off


def test_without_the_back_off_the_ground_radio_overflows(overflow_runs):
    _cfg, _on, off = overflow_runs
    gcs = off.summary["link"]["radio"]["radios"]["gcs"]
    assert gcs["drops"]["host_overflow"] > 1000
    assert off.summary["link"]["ground"]["backoff"]["setpoint_bursts_held_back"] == 0


def test_the_back_off_on_txbuf_keeps_the_queue_and_the_formation(overflow_runs):
    cfg, on, off = overflow_runs
    s = on.summary
    back = s["link"]["ground"]["backoff"]
    assert back["low_txbuf_reports"] > 0 and back["setpoint_bursts_held_back"] > 0
    assert 0 < back["max_slowdown_s"] <= 2.0
    gcs = s["link"]["radio"]["radios"]["gcs"]
    assert gcs["drops"]["host_overflow"] == 0
    assert gcs["queue_max_bytes"] < off.summary["link"]["radio"]["radios"]["gcs"]["queue_max_bytes"]
    assert all(v["failsafe_engaged"] == 0 for v in s["link"]["vehicles"].values())
    assert s["true_min_separation_m"] >= _safety_m(cfg)
    # the guidance's own part of the shape error (the fixes' shape, without the GPS floor): what a
    # queue that held setpoints back would ruin. Measured at seed 1: 0.83 / 0.23 m (the 3-D
    # shape error 1.44 / 0.64 m, of which the GPS floor 0.66 / 0.76 m)
    assert all(p["guidance_residual_m_at_end"]["median"] <= 1.0 for p in s["phases"])
    # the gap between setpoints never reaches the failsafe timeout
    assert all(v["max_setpoint_gap_s"] < FAILSAFE_TIMEOUT_S for v in s["link"]["per_vehicle"].values())
