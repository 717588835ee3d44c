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
PAPER = (Path(__file__).resolve().parents[2] / "examples" / "paper-ideal.toml").read_text()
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


@pytest.mark.parametrize(
    "args,option",
    [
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
        (["--connect", "tcpx:127.0.0.1:5760"], "--connect"),
        (["--connect", "udpin:127.0.0.1:{port}"], "--connect"),
        (["--fleet", "x.toml", "--sysid", "2"], "--sysid"),
        (["--bogus"], "--bogus"),
    ],
)
def test_bad_arguments_one_line_exit_2(args, option):
    out = run(*args)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and option in lines[0], out.stderr
    assert out.stdout == ""


def test_bad_fleet_file_names_file_and_key(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text(PAPER.replace('name = "B"\nsysid = 2', 'name = "B"\nsysid = 1'))
    out = run("--fleet", str(f))
    assert out.returncode == 2 and out.stdout == ""
    (line,) = out.stderr.strip().splitlines()
    assert line.startswith(f"firmware-model: {f}:") and "[[vehicle]] #2 sysid" in line and "duplicate" in line
    out = run("--fleet", str(tmp_path / "missing.toml"))
    assert out.returncode == 2 and "cannot read" in out.stderr


def test_a_fleet_file_other_programs_refuse_is_refused(tmp_path):
    """The whole file is checked, not only what a vehicle reads: a bad [link] key is refused too."""
    f = tmp_path / "bad.toml"
    f.write_text(PAPER + "\n[link]\nber = 0.7\n")
    out = run("--fleet", str(f), "--connect", "pty:")
    assert out.returncode == 2 and out.stdout == ""
    (line,) = out.stderr.strip().splitlines()
    assert f"{f}:{len(f.read_text().splitlines())}: [link] ber: must be within 0..0.5" in line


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


FORMATION = """
[formation]
C_h = 2.0
C_e = 1.0
L_e = 1.0
C_r = 2.0
L_r = 2.0
mu = 0.0
rho_d = 5.0
T = [1.0, 0.0]
euler_deg = [0.0, 0.0, 0.0]
speed_mps = 12.5
course_deg = 45.0
centre_m = [0.0, 0.0, -80.0]
"""


def test_fleet_file_over_ptys_mavlink1(tmp_path):
    """Three vehicles from a fleet file (the one schema), one pty each."""
    f = tmp_path / "fleet.toml"
    f.write_text(
        """
[fleet]
name = "three"
duration_s = 30.0
seed = 4
origin = { lat_deg = 36.0, lon_deg = 140.0, alt_m = 20.0 }
"""
        + FORMATION
        + """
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
"""
    )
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
                and any(m.get_type() == "GLOBAL_POSITION_INT" for m in got)
            ):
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


def _fixes(url: str, want: int, timeout_s: float = 15.0) -> list:
    """The first ``want`` GLOBAL_POSITION_INT a vehicle sends on ``url``."""
    codec = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID)
    got = []
    end = time.monotonic() + timeout_s
    with open_transport(url) as t:
        while time.monotonic() < end and len(got) < want:
            got += [m for m in codec.parse(t.read(0.05)) if m.get_type() == "GLOBAL_POSITION_INT"]
    return got[:want]


def test_fleet_wind_is_flown_and_firmware_url_is_each_vehicles_own(tmp_path):
    """[wind] reaches the vehicles (a 10 m/s east wind drifts them east: vy ~ +10 m/s while they
    fly north at 12.5 m/s), and a vehicle's firmware_url beats the --connect template."""
    f = tmp_path / "windy.toml"
    f.write_text(
        PAPER.replace('name = "B"\n', 'name = "B"\nfirmware_url = "pty:"\n')
        + '\n[wind]\nsteady_ned_mps = [0.0, 10.0, 0.0]\nintensity = "none"\n'
    )
    gcs = open_transport("udpin:127.0.0.1:0")
    proc = spawn(
        "--fleet", str(f), "--connect", "udpout:" + gcs.endpoint.removeprefix("udp:"), "--speedup", "4"
    )
    try:
        lines = read_lines(proc, 3)
        endpoints = dict(line.split() for line in lines)
        assert endpoints["B"].startswith("/dev/") and endpoints["A"].startswith("udp:")
        fixes = _fixes(f"serial:{endpoints['B']}?baud=57600", 6)
        assert len(fixes) == 6
        late = fixes[-1]
        assert late.vx / 100 > 5.0 and abs(late.vy / 100 - 10.0) < 3.0, (late.vx, late.vy)
        proc.send_signal(signal.SIGTERM)
        _out, err = proc.communicate(timeout=15)
        assert proc.returncode == 0, err
    finally:
        gcs.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
