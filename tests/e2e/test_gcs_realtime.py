"""The real-time ground station end to end: ``gcs`` and ``firmware-model`` as real processes
on loopback UDP, both at ``--speedup 4``.

The main flight: ``gcs --listen udpin:127.0.0.1:0`` (one socket for the three vehicles, told
apart by sysid) prints its endpoint; ``firmware-model --fleet F --connect udpout:...`` flies the
paper fleet's three vehicles for 33 simulated seconds (the 30 s schedule plus start-up); then
the ground sees them go stale and is stopped with SIGINT. What must show: every vehicle goes
GUIDED, the first phase's ring converges (the paper's 1 m threshold at its end, from the
ground's view), the status lines are readable, and telemetry.tlog parses with pymavlink.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from tests.e2e.procs import Lines

pytestmark = [pytest.mark.e2e, pytest.mark.realtime]

SPEEDUP = "4"
BIN = Path(sys.executable).parent
GCS = str(BIN / "gcs")
FIRMWARE = str(BIN / "firmware-model")
RING_TOL_M = 1.0  # the paper scenario's check (hil/summary.py)


@pytest.fixture(scope="module")
def flight(tmp_path_factory, repo_root):
    fleet = str(repo_root / "examples" / "paper-ideal.toml")  # no connect keys: URLs on the command lines
    out = tmp_path_factory.mktemp("gcs-rt") / "run"
    # the with block closes the two pipes and reaps the process however the fixture ends
    with subprocess.Popen(
        [
            GCS,
            "--fleet",
            fleet,
            "--listen",
            "udpin:127.0.0.1:0",
            "--speedup",
            SPEEDUP,
            "--duration",
            "240",
            "--out",
            str(out),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    ) as gcs:
        lines = Lines(gcs)
        try:
            endpoints = lines.first(3, 60)
            port = endpoints[0].rsplit(":", 1)[1]
            fm = subprocess.run(
                [
                    FIRMWARE,
                    "--fleet",
                    fleet,
                    "--connect",
                    f"udpout:127.0.0.1:{port}",
                    "--speedup",
                    SPEEDUP,
                    "--duration",
                    "33",
                ],
                capture_output=True,
                text=True,
                timeout=90,
                check=False,
            )
            time.sleep(1.5)  # 6 station seconds: the stale timeout (1.5 s) passes
            gcs.send_signal(signal.SIGINT)
            gcs.wait(timeout=30)
            stdout, stderr = lines.all(), gcs.stderr.read()
        finally:
            if gcs.poll() is None:
                gcs.kill()
            lines.all()  # the reader thread is done with stdout before the with block closes it
    summary = json.loads((out / "summary.json").read_text())
    fm_summary = json.loads(fm.stderr.split("firmware-model: summary ", 1)[1])
    return {
        "gcs_rc": gcs.returncode,
        "endpoints": endpoints,
        "stdout": stdout,
        "stderr": stderr,
        "fm": fm,
        "fm_summary": fm_summary,
        "summary": summary,
        "out": out,
    }


def test_both_programs_exit_cleanly(flight):
    assert flight["gcs_rc"] == 130, flight["stderr"]  # ExitCode.INTERRUPTED (SIGINT), hil/exit_codes.py
    assert flight["fm"].returncode == 0, flight["fm"].stderr
    assert flight["stderr"] == ""
    names = [line.split()[0] for line in flight["endpoints"]]
    assert (
        names == ["A", "B", "C"] and len({line.split()[1] for line in flight["endpoints"]}) == 1
    )  # one shared socket


def test_every_vehicle_goes_guided_and_flies_the_setpoints(flight):
    s = flight["summary"]
    for name, v in s["link"]["ground"]["vehicles"].items():
        assert v["engaged_guided_at_s"] is not None, name
        assert v["mode_acks"] == {"MAV_RESULT_ACCEPTED": 1}
        assert f"{name}({v['sysid']}) GUIDED (mode switch" in flight["stdout"]
    for c in flight["fm_summary"]["counters"]:
        assert c["setpoints_applied"] > 300, c  # 50 Hz guidance over ~30 s, less the start-up
        assert c["failsafe_engaged"] == 0
        assert c["other_sysid"] == 0  # demultiplexed: nobody got another vehicle's setpoints
        assert c["crc_errors"] == c["garbage_bytes"] == 0


def test_the_first_ring_converges(flight):
    s = flight["summary"]
    ph0 = s["phases"][0]
    assert ph0["rho_d"] == 5.0 and ph0["complete"]
    assert ph0["max_abs_radius_error_m_at_end"] < RING_TOL_M, ph0
    assert s["link"]["guidance_updates"] > 300 and s["link"]["achieved_guidance_rate_hz"] > 10.0


def test_one_clock_gives_one_offset(flight):
    vs = flight["summary"]["link"]["ground"]["vehicles"].values()
    assert {v["clock_offset_from"] for v in vs} <= {"probe", "position"}
    assert all(v["clock_probe_requests"] >= 3 for v in vs)
    offsets = [v["clock_offset_s"] for v in vs]
    assert max(offsets) - min(offsets) < 0.01  # one firmware-model process: one clock (loopback jitter)
    assert flight["summary"]["formation_epoch_s"] == offsets[0]


def test_the_ground_sees_the_vehicles_go_stale_when_they_stop(flight):
    for name, v in flight["summary"]["link"]["ground"]["vehicles"].items():
        assert [(a, b) for _, a, _, b in v["transitions"]] == [("UNKNOWN", "LIVE"), ("LIVE", "STALE")], name
        assert v["link_state"] == "STALE"


def test_the_status_lines_are_one_per_vehicle_and_readable(flight):
    lines = [line for line in flight["stdout"].splitlines() if "| " in line]
    assert lines, flight["stdout"]
    sys.stdout.write("\n".join(lines[-9:]) + "\n")  # shown with pytest -s
    live = [line for line in lines if " LIVE " in line and " GUIDED " in line]
    assert {line.split("| ")[1].split()[0] for line in live} == {"A(1)", "B(2)", "C(3)"}
    for line in live:
        for field in ("t_form", "phase", "rho_d", "age", "rho_err", "U", "psi"):
            assert f" {field} " in line, line
    assert "wrote" in flight["stdout"].splitlines()[-1]


def test_the_tlog_parses_with_mavutil(flight):
    s = flight["summary"]
    path = flight["out"] / "telemetry.tlog"
    conn = mavutil.mavlink_connection(str(path))
    counts: dict = {}
    sources: dict = {}
    last_t = 0.0
    try:
        while (m := conn.recv_match()) is not None:
            kind = m.get_type()
            assert kind != "BAD_DATA"
            counts[kind] = counts.get(kind, 0) + 1
            sources.setdefault(kind, set()).add(m.get_srcSystem())
            assert m._timestamp >= last_t - 1e-6  # wall-clock stamps, in order
            last_t = m._timestamp
    finally:
        conn.close()
    assert sum(counts.values()) == s["link"]["telemetry_tlog_records"]
    assert sources["HEARTBEAT"] == {1, 2, 3, 255}
    assert sources["GLOBAL_POSITION_INT"] == {1, 2, 3}
    g = s["link"]["ground"]
    assert counts == {
        k: g["rx_frames_by_type"].get(k, 0) + g["tx_frames_by_type"].get(k, 0)
        for k in set(g["rx_frames_by_type"]) | set(g["tx_frames_by_type"])
    }
    assert counts["SET_ATTITUDE_TARGET"] == 3 * s["link"]["guidance_updates"]
    assert counts["COMMAND_ACK"] == 3 * (1 + 3)  # the mode switch and three clock probes each
    assert abs(last_t - time.time()) < 600  # real time, not the lockstep epoch


def test_duration_alone_stops_it_and_nothing_heard_is_reported(tmp_path, repo_root):
    out = tmp_path / "idle"
    t = time.monotonic()
    r = subprocess.run(
        [
            GCS,
            "--fleet",
            str(repo_root / "examples" / "paper-ideal.toml"),
            "--listen",
            "udpin:127.0.0.1:0",
            "--speedup",
            SPEEDUP,
            "--duration",
            "6",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert r.returncode == 3, r.stderr  # ExitCode.NO_VEHICLE: no vehicle ever reported (hil/exit_codes.py)
    assert "no vehicle ever reported a position" in r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert 6.0 <= s["station_s"] < 7.0 and time.monotonic() - t < 30
    assert {v["link_state"] for v in s["link"]["ground"]["vehicles"].values()} == {"UNKNOWN"}
    assert s["link"]["guidance_updates"] == 0 and set(s["link"]["ground"]["tx_frames_by_type"]) == {
        "HEARTBEAT"
    }
    assert (
        abs(s["link"]["ground"]["tx_frames_by_type"]["HEARTBEAT"] - (s["station_s"] + 1)) <= 1
    )  # 1 Hz from t = 0
    assert s["link"]["ports"][0]["unrouted_bytes"] > 0  # heartbeats with no vehicle to send them to
    assert (out / "telemetry.tlog").stat().st_size > 0


def test_per_vehicle_transports_without_demultiplexing(tmp_path, repo_root):
    fleet = str(repo_root / "examples" / "paper-ideal.toml")
    with subprocess.Popen(
        [
            FIRMWARE,
            "--fleet",
            fleet,
            "--connect",
            "udpin:127.0.0.1:0",
            "--speedup",
            SPEEDUP,
            "--duration",
            "200",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    ) as fm:
        fm_lines = Lines(fm)
        try:
            args = []
            for line in fm_lines.first(3, 60):
                name, endpoint = line.split()
                args += ["--connect", f"{name}=udpout:{endpoint.split(':', 1)[1]}"]
            out = tmp_path / "per-vehicle"
            r = subprocess.run(
                [
                    GCS,
                    "--fleet",
                    fleet,
                    *args,
                    "--speedup",
                    SPEEDUP,
                    "--duration",
                    "12",
                    "--out",
                    str(out),
                    "--quiet",
                ],
                capture_output=True,
                text=True,
                timeout=90,
                check=False,
            )
        finally:
            fm.send_signal(signal.SIGINT)
            fm.wait(timeout=30)
            fm_lines.all()
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert len(s["link"]["ports"]) == 3 and all(p["unrouted_bytes"] == 0 for p in s["link"]["ports"])
    for v in s["link"]["ground"]["vehicles"].values():
        assert v["engaged_guided_at_s"] is not None and v["rx_frames_by_type"]["GLOBAL_POSITION_INT"] > 10
    assert s["link"]["guidance_updates"] > 20


@pytest.mark.parametrize(
    "args,needle",
    [
        (["--transport", "serial"], "argument --transport: invalid choice"),  # without URLs the bench starts
        (["--connect", "Z=udpin:127.0.0.1:0"], "no vehicle named 'Z'"),
        (["--listen", "udpin:127.0.0.1:0", "--connect", "A"], "expected NAME=URL"),
        (["--listen", "bogus:thing"], "unknown transport scheme"),
        (
            ["--listen", "udpin:127.0.0.1:0", "--speedup", "0"],
            "--speedup: must be a finite number within 0.1..32",
        ),
        (["--listen", "udpin:127.0.0.1:0", "--lockstep"], "apply only without --lockstep"),
        (["--rt-priority", "5", "--lockstep"], "apply only without --lockstep"),
        (["--rt-priority", "100"], "--rt-priority: must be an integer within 1..99"),
    ],
)
def test_bad_arguments_are_one_line_and_exit_2(tmp_path, repo_root, args, needle):
    out = tmp_path / "never"
    r = subprocess.run(
        [GCS, "--fleet", str(repo_root / "examples" / "paper-ideal.toml"), *args, "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert not out.exists()  # nothing was started
