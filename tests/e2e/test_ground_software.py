"""Real ground software against a ``firmware-model`` subprocess: MAVProxy and MAVSDK-Python.

Skipped unless installed (they are not dependencies of the product): MAVProxy's ``mavproxy.py``
on PATH, MAVSDK-Python with the gRPC API (``mavsdk<4``, whose wheel bundles ``mavsdk_server``).
Checked by hand with MAVProxy 1.8.75 and mavsdk 3.17.4 in a separate venv.
"""

from __future__ import annotations

import asyncio
import os
import shutil
import signal
import subprocess
import time

import pytest

from link.transports import open_transport
from tests.e2e.procs import Lines
from tests.e2e.test_firmware_cli import spawn

pytestmark = pytest.mark.e2e


def _free_udp_port() -> int:
    t = open_transport("udpin:127.0.0.1:0")
    port = int(t.endpoint.rsplit(":", 1)[1])
    t.close()
    return port


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        proc.communicate(timeout=15)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()


def _mavproxy(master: str, tmp_path) -> subprocess.Popen:
    """MAVProxy on ``master``, its state in ``tmp_path``, driven through stdin, read on stdout."""
    return subprocess.Popen(
        [shutil.which("mavproxy.py"), f"--master={master}", "--nowait", f"--state-basedir={tmp_path}"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=tmp_path,
        env=dict(os.environ, TERM="dumb"),
    )


@pytest.mark.skipif(shutil.which("mavproxy.py") is None, reason="MAVProxy is not installed")
def test_mavproxy_shows_parameters_and_modes(tmp_path):
    port = _free_udp_port()
    mpx = _mavproxy(f"udp:127.0.0.1:{port}", tmp_path)
    fm = spawn("--connect", f"udpout:127.0.0.1:{port}", "--speedup", "1")
    lines = Lines(mpx)
    try:
        end = time.monotonic() + 60
        while time.monotonic() < end and not any(
            "Received" in x and "parameters" in x for x in lines.lines if x
        ):
            time.sleep(0.2)
        for cmd in (
            "param show FS_LONG*",
            "param set WP_LOITER_RAD 80",
            "param show WP_LOITER_RAD",
            "mode LOITER",
            "status SYS_STATUS",
        ):
            mpx.stdin.write(cmd + "\n")
            mpx.stdin.flush()
            time.sleep(1.5)
        time.sleep(2.0)
    finally:
        _stop(fm)
        mpx.send_signal(signal.SIGTERM)  # its stdout is read by Lines: wait, do not communicate
        try:
            mpx.wait(timeout=15)
        except subprocess.TimeoutExpired:
            mpx.kill()
            mpx.wait()
        mpx.stdin.close()
    text = lines.all(timeout_s=10)
    mpx.stdout.close()
    assert "Received 16 parameters" in text, text[-3000:]
    assert "FS_LONG_TIMEOUT  2.0" in text and "WP_LOITER_RAD    80.0" in text, text[-3000:]
    assert "Mode LOITER" in text and "onboard_control_sensors_health" in text, text[-3000:]
    assert "fence breach" not in text


def _mavsdk_available() -> bool:
    try:
        import mavsdk.offboard  # noqa: F401  (the gRPC API of mavsdk < 4)
    except Exception:  # noqa: BLE001 - absent, or the native v4 binding without this module
        return False
    return True


@pytest.mark.skipif(not _mavsdk_available(), reason="MAVSDK-Python (gRPC API, mavsdk<4) is not installed")
def test_mavsdk_offboard_start_set_attitude_stop():
    from mavsdk import System
    from mavsdk.offboard import Attitude

    port = _free_udp_port()
    fm = spawn("--connect", f"udpout:127.0.0.1:{port}")

    async def fly():
        drone = System()
        await drone.connect(system_address=f"udpin://127.0.0.1:{port}")
        async for state in drone.core.connection_state():
            if state.is_connected:
                break
        await drone.offboard.set_attitude(Attitude(0.0, 0.0, 30.0, 0.5))
        await drone.offboard.start()
        for _ in range(3):
            await drone.offboard.set_attitude(Attitude(5.0, 0.0, 40.0, 0.5))
            await asyncio.sleep(0.5)
        await drone.offboard.stop()  # Hold = LOITER on an ArduPilot plane
        await asyncio.sleep(1.5)
        async for mode in drone.telemetry.flight_mode():
            return str(mode)

    try:
        mode = asyncio.run(asyncio.wait_for(fly(), 60))
    finally:
        _stop(fm)
    assert mode == "HOLD"


@pytest.mark.realtime
@pytest.mark.skipif(shutil.which("mavproxy.py") is None, reason="MAVProxy is not installed")
def test_mavproxy_on_a_mirror_sees_every_vehicle_and_its_command_is_refused(tmp_path):
    """``gcs --mirror udpout:...`` to MAVProxy: it detects vehicles 1, 2 and 3, and a mode change
    typed there is refused and counted (the vehicle stays GUIDED)."""
    import json
    import sys

    port = _free_udp_port()
    mpx = _mavproxy(f"udpin:127.0.0.1:{port}", tmp_path)
    out = tmp_path / "out"
    bench = subprocess.Popen(
        [sys.executable, "-m", "hil.cli.gcs", "--mirror", f"udpout:127.0.0.1:{port}", "--duration", "25"]
        + ["--no-figures", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=tmp_path,
    )
    lines = Lines(mpx)
    bench_lines = Lines(bench)
    try:
        end = time.monotonic() + 90
        want = {f"Detected vehicle {k}:1" for k in (1, 2, 3)}
        while time.monotonic() < end and not all(any(w in x for x in lines.lines if x) for w in want):
            time.sleep(0.2)
        for cmd in ("vehicle 2", "mode RTL"):
            mpx.stdin.write(cmd + "\n")
            mpx.stdin.flush()
            time.sleep(2.0)
        bench.wait(timeout=120)
    finally:
        _stop(bench)
        mpx.stdin.write("exit\n")
        _stop(mpx)
    text = lines.all()
    assert all(w in text for w in want), text[-3000:]
    assert "DO_SET_MODE: ACCEPTED" not in text  # the station's own ACKs are not copied
    summary = json.loads((out / "summary.json").read_text())
    mirror = summary["link"]["mirrors"][0]
    assert mirror["refused"].get("COMMAND_LONG", 0) >= 1 and mirror["copied_frames"] > 1000
    assert "command_refused: COMMAND_LONG refused" in bench_lines.all()
