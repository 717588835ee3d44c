"""The firmware-model command line: --help, bad arguments, signals, fleet files over ptys."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hil.cli.firmware_model import build_parser
from link import wire
from link.transports import open_transport
from tests.e2e.procs import read_lines

pytestmark = pytest.mark.e2e

FIRMWARE_MODEL = Path(sys.executable).with_name("firmware-model")
CMD = [str(FIRMWARE_MODEL)] if FIRMWARE_MODEL.exists() else [sys.executable, "-m", "hil.cli.firmware_model"]


def run(*args: str, timeout: float = 30.0) -> subprocess.CompletedProcess:
    return subprocess.run(CMD + list(args), capture_output=True, text=True, timeout=timeout)


def spawn(*args: str) -> subprocess.Popen:
    return subprocess.Popen(CMD + list(args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def summary_of(stderr: str) -> dict:
    for line in stderr.splitlines():
        if line.startswith("firmware-model: summary "):
            return json.loads(line.removeprefix("firmware-model: summary "))
    raise AssertionError(f"no summary in stderr: {stderr!r}")


def heartbeats(transport, want: int, timeout_s: float = 10.0) -> list:
    codec = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID)
    got = []
    end = time.monotonic() + timeout_s
    while len(got) < want and time.monotonic() < end:
        got += [m for m in codec.parse(transport.read(0.05)) if m.get_type() == "HEARTBEAT"]
    return got


def test_help_explains_every_option():
    out = run("--help")
    assert out.returncode == 0
    text = out.stdout
    for action in build_parser()._actions:
        for opt in action.option_strings:
            assert opt in text
        if action.option_strings and action.dest != "help":
            assert action.help and len(action.help) > 20, action.option_strings
    for word in ("udpout:", "udpin:", "serial:", "pty:", "SIGINT", "failsafe"):
        assert word in text or word.lower() in text.lower()


@pytest.mark.parametrize("args,option", [
    (["--speedup", "0"], "--speedup"),
    (["--speedup", "fast"], "--speedup"),
    (["--sysid", "0"], "--sysid"),
    (["--sysid", "300"], "--sysid"),
    (["--mavlink", "3"], "--mavlink"),
    (["--heading", "nan"], "--heading"),
    (["--position", "1", "2"], "--position"),
    (["--failsafe-timeout", "-1"], "--failsafe-timeout"),
    (["--avionics", "perfect"], "--avionics"),
    (["--loop-rate", "5000"], "--loop-rate"),
    (["--rt-priority", "0"], "--rt-priority"),  # refused by VehicleParams, named as the option
    (["--connect", "tcp:127.0.0.1:5760"], "--connect"),
    (["--connect", "udpin:127.0.0.1:{port}"], "--connect"),
    (["--fleet", "x.toml", "--sysid", "2"], "--sysid"),
    (["--bogus"], "--bogus"),
])
def test_bad_arguments_one_line_exit_2(args, option):
    out = run(*args)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and option in lines[0], out.stderr
    assert out.stdout == ""


def test_bad_fleet_file_names_file_and_key(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text('[[vehicle]]\nname = "A"\nsysid = 1\n\n[[vehicle]]\nname = "B"\nsysid = 1\n')
    out = run("--fleet", str(f))
    assert out.returncode == 2
    (line,) = out.stderr.strip().splitlines()
    assert str(f) in line and "[[vehicle]] #2 sysid" in line and "duplicate" in line
    out = run("--fleet", str(tmp_path / "missing.toml"))
    assert out.returncode == 2 and "cannot read" in out.stderr


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_is_a_clean_exit(sig):
    gcs = open_transport("udpin:127.0.0.1:0")
    try:
        proc = spawn("--connect", "udpout:" + gcs.endpoint.removeprefix("udp:"), "--sysid", "9")
        (line,) = read_lines(proc, 1)
        assert line.startswith("vehicle9 udp:127.0.0.1:")
        assert [m.get_srcSystem() for m in heartbeats(gcs, 2)] == [9, 9]  # ticking for 1 s
        proc.send_signal(sig)
        _out, err = proc.communicate(timeout=15)
        assert proc.returncode == 0, err
        assert "Traceback" not in err
        s = summary_of(err)
        assert s["vehicles"] == 1 and s["ticks"] > 0
    finally:
        gcs.close()


def test_fleet_file_over_ptys_mavlink1(tmp_path):
    """Three vehicles from a fleet file (the lead's format, extra keys ignored), one pty each."""
    f = tmp_path / "fleet.toml"
    f.write_text("""
[fleet]
name = "three"
duration_s = 30.0
seed = 4
origin = { lat_deg = 36.0, lon_deg = 140.0, alt_m = 20.0 }

[formation]
rho_d = 5.0
course_deg = 45.0
centre_m = [0.0, 0.0, -80.0]

[vehicles]
loop_rate_hz = 50.0

[[vehicle]]
name = "A"
sysid = 11
position_m = [5.0, 0.0, 0.0]

[[vehicle]]
name = "B"
sysid = 12
position_m = [0.0, 5.0, 0.0]
heading_deg = 90.0

[[vehicle]]
name = "C"
sysid = 13
position_m = [0.0, -5.0, -10.0]
""")
    proc = spawn("--fleet", str(f), "--connect", "pty:", "--mavlink", "1", "--speedup", "2")
    try:
        lines = read_lines(proc, 3)
        names = [ln.split()[0] for ln in lines]
        devices = [ln.split()[1] for ln in lines]
        assert names == ["A", "B", "C"] and all(d.startswith("/dev/") for d in devices)
        assert len(set(devices)) == 3
        fixes = {}
        for sysid, dev in zip((11, 12, 13), devices):
            t = open_transport(f"serial:{dev}?baud=57600")
            codec = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID)
            got = []
            end = time.monotonic() + 10.0
            while time.monotonic() < end and not (
                    any(m.get_type() == "HEARTBEAT" for m in got)
                    and any(m.get_type() == "GLOBAL_POSITION_INT" for m in got)):
                got += codec.parse(t.read(0.05))
            t.close()
            hb = next(m for m in got if m.get_type() == "HEARTBEAT")
            assert hb.get_srcSystem() == sysid and hb.get_msgbuf()[0] == 0xFE  # MAVLink 1
            fixes[sysid] = next(m for m in got if m.get_type() == "GLOBAL_POSITION_INT")
        # position_m is an offset from centre_m; altitudes relative to the origin (20 m MSL)
        assert abs(fixes[11].relative_alt / 1000 - 80.0) < 10.0
        assert abs(fixes[13].relative_alt / 1000 - 90.0) < 10.0
        assert abs(fixes[11].alt / 1000 - 100.0) < 10.0
        assert abs(fixes[11].lat / 1e7 - 36.0) < 0.01 and abs(fixes[11].lon / 1e7 - 140.0) < 0.01
        assert abs(fixes[11].hdg / 100 - 45.0) < 10.0  # heading defaults to the formation course
        assert abs(fixes[12].hdg / 100 - 90.0) < 10.0
        proc.send_signal(signal.SIGTERM)
        _out, err = proc.communicate(timeout=15)
        assert proc.returncode == 0, err
        s = summary_of(err)
        assert s["vehicles"] == 3 and re.fullmatch(r"2(\.0)?", str(s["speedup"]))
        assert abs(s["period_wall_ms"] - 1000.0 / 50.0 / 2.0) < 1e-9  # 50 Hz loop at 2x
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
