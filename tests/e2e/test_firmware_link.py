"""firmware-model end to end: a real process, real bytes over loopback UDP and over a pty.

For each transport one ``firmware-model`` process flies one flight, recorded by a module-scoped
fixture, and the tests below check what the recording shows. A ground-station client (the wire
contract's codec over the project's transports) does what a GCS does:

1. waits for the vehicle's HEARTBEAT, switches it to GUIDED (COMMAND_LONG DO_SET_MODE, ACK);
2. streams SET_ATTITUDE_TARGET, heading 90 deg at trim thrust, interleaving garbage bytes,
   bad-CRC copies, truncated copies and setpoints addressed to another sysid (heading 270);
3. once the GLOBAL_POSITION_INT track holds 90 deg, stops the stream until the failsafe shows
   (HEARTBEAT system_status CRITICAL and a STATUSTEXT), then resumes it until it clears;
4. stops the process with SIGINT and reads its summary (counters) from stderr.

The turn must finish within the time the parameters predict (:func:`predicted_turn_window_s`):
the command shaper's braking-curve turn at the bank and roll-rate limits, the servo's slowest
closed-loop pole, one GPS period, one setpoint period and a real-time scheduling allowance.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from scipy.integrate import quad

from firmware_model.firmware.servo_design import LAT_POLES
from firmware_model.vehicle import VehicleParams
from link import wire
from link.transports import open_transport
from link.units import GRAVITY_MPS2
from link.wire import mavlink
from tests.e2e.procs import read_lines

pytestmark = pytest.mark.e2e

SPEEDUP = 4.0
SYSID = 3
FAILSAFE_TIMEOUT_S = 2.0  # the default, in simulated seconds
SETPOINT_WALL_HZ = 10.0  # = 2.5 Hz of simulated time at SPEEDUP 4: the radio-limited regime
TARGET_DEG = 90.0
TOL_DEG = 5.0
SCHEDULING_ALLOWANCE_S = 0.5  # simulated seconds: process start-up skew, pipe/socket latency
FIRMWARE_MODEL = Path(sys.executable).with_name("firmware-model")


# -- the prediction ---------------------------------------------------------------------------
def predicted_turn_window_s(dpsi_rad: float, tol_rad: float, params: VehicleParams) -> tuple[float, float]:
    """(earliest, latest) simulated time for the GPS track to come within ``tol`` of a heading step.

    Derived from the parameters, following the shaper's documented law (command_shaper.py):
    the heading reference turns at ``r_des(e) = min(r_max, k e, sqrt(2 a e))`` of the remaining
    error e, with ``r_max = g tan(phi_max) / U`` and ``a = g roll_rate / U``; getting from
    ``dpsi`` to ``tol`` takes ``integral de / r_des(e)``, plus at most ``r_max / a`` to roll in.
    Then the servo settles in 4 / |slowest pole|, and the fix that shows it is up to one GPS
    period later. The earliest possible time is the whole step at the turn-rate limit.
    """
    sp = params.shaper
    U = wire.AIRSPEED_TRIM_MPS
    r_max = GRAVITY_MPS2 * math.tan(math.radians(sp.phi_max_deg)) / U
    a = GRAVITY_MPS2 * math.radians(sp.roll_rate_dps) / U
    k = sp.k_psi_per_s

    def r_des(e: float) -> float:
        return min(r_max, k * e, math.sqrt(2.0 * a * e))

    kinks = sorted(x for x in (r_max / k, r_max**2 / (2 * a), 2 * a / k**2) if tol_rad < x < dpsi_rad)
    t_ref = quad(lambda e: 1.0 / r_des(e), tol_rad, dpsi_rad, points=kinks or None)[0] + r_max / a
    t_servo = 4.0 / min(abs(p) for p in LAT_POLES)
    t_gps = 1.0 / params.gps_rate_hz
    earliest = (dpsi_rad - tol_rad) / r_max
    return earliest, t_ref + t_servo + t_gps


# -- process and client helpers -----------------------------------------------------------------
def spawn(*args: str) -> subprocess.Popen:
    cmd = (
        [str(FIRMWARE_MODEL)] if FIRMWARE_MODEL.exists() else [sys.executable, "-m", "hil.cli.firmware_model"]
    )
    return subprocess.Popen(cmd + list(args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def stop(proc: subprocess.Popen, sig: int = signal.SIGINT) -> tuple[int, dict, str]:
    proc.send_signal(sig)
    try:
        _out, err = proc.communicate(timeout=15)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    summary = {}
    for line in err.splitlines():
        if line.startswith("firmware-model: summary "):
            summary = json.loads(line.removeprefix("firmware-model: summary "))
    return proc.returncode, summary, err


class Client:
    """A ground station: codec 255/190 over a transport, recording (wall, sim estimate, msg)."""

    def __init__(self, transport, datagrams: bool) -> None:
        self.t = transport
        self.datagrams = datagrams
        self.codec = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID)
        self.other = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID)  # for frames we corrupt
        self.mav = self.codec.mav
        self.log: list[tuple[float, float, object]] = []
        self.sim_ref: tuple[float, float] | None = None  # (wall, sim) at the last GLOBAL_POSITION_INT
        self.next_hb = 0.0
        self.sent_valid_setpoints = 0
        self.sent_bad_frames = 0
        self.sent_garbage_bytes = 0
        self.sent_other_sysid = 0
        self._k = 0

    def sim_now(self) -> float:
        """Simulated time now, from the last fix's time_boot_ms and the wall time since."""
        if self.sim_ref is None:
            return 0.0
        wall, sim = self.sim_ref
        return sim + (time.monotonic() - wall) * SPEEDUP

    def write(self, data: bytes) -> None:
        self.t.write(data)

    def pump(self, duration_s: float, until=None, setpoints: bool = False) -> bool:
        """Read and record for ``duration_s`` (wall); send GCS heartbeats and optional setpoints."""
        end = time.monotonic() + duration_s
        next_sp = time.monotonic()
        while time.monotonic() < end:
            now = time.monotonic()
            if now >= self.next_hb:
                self.write(
                    self.codec.pack(
                        self.mav.heartbeat_encode(
                            mavlink.MAV_TYPE_GCS,
                            mavlink.MAV_AUTOPILOT_INVALID,
                            0,
                            0,
                            mavlink.MAV_STATE_ACTIVE,
                        )
                    )
                )
                self.next_hb = now + 1.0
            if setpoints and now >= next_sp:
                self.send_setpoint()
                next_sp += 1.0 / SETPOINT_WALL_HZ
            data = self.t.read(0.01)
            if data:
                for m in self.codec.parse(data):
                    w = time.monotonic()
                    if m.get_type() == "GLOBAL_POSITION_INT":
                        self.sim_ref = (w, m.time_boot_ms / 1000.0)
                    self.log.append((w, self.sim_now(), m))
            if until is not None and until():
                return True
        return False

    def setpoint_frame(self, codec, heading_deg: float, target: int) -> bytes:
        q = wire.euler_to_quaternion(0.0, 0.0, math.radians(heading_deg))
        return codec.pack(
            codec.mav.set_attitude_target_encode(
                int(self.sim_now() * 1000),
                target,
                1,
                wire.TYPEMASK_BODY_RATES_IGNORE,
                list(q),
                0,
                0,
                0,
                wire.airspeed_to_thrust(wire.AIRSPEED_TRIM_MPS),
            )
        )

    def send_setpoint(self) -> None:
        """One valid setpoint, every other time wrapped in bad input of one kind or another."""
        k = self._k
        self._k += 1
        good = self.setpoint_frame(self.codec, TARGET_DEG, SYSID)
        kind = k % 4
        if kind == 1:  # garbage, then the frame
            junk = (
                bytes((0x55 + i * 37) % 256 for i in range(23))
                .replace(b"\xfd", b"\x00")
                .replace(b"\xfe", b"\x00")
            )
            self._emit(junk, good)
            self.sent_garbage_bytes += len(junk)
        elif kind == 2:  # a copy with a flipped payload bit, then the frame
            bad = bytearray(self.setpoint_frame(self.other, TARGET_DEG, SYSID))
            bad[20] ^= 0x10
            self._emit(bytes(bad), good)
            self.sent_bad_frames += 1
        elif kind == 3:  # half a frame, then the frame; and a setpoint for another vehicle
            self._emit(self.setpoint_frame(self.other, TARGET_DEG, SYSID)[:27], good)
            self.sent_bad_frames += 1
            self.write(self.setpoint_frame(self.codec, 270.0, SYSID + 1))
            self.sent_other_sysid += 1
        else:
            self.write(good)
        self.sent_valid_setpoints += 1

    def _emit(self, bad: bytes, good: bytes) -> None:
        if self.datagrams and self._k % 2:  # separate datagrams ...
            self.write(bad)
            self.write(good)
        else:  # ... or one datagram / one stream write
            self.write(bad + good)

    # -- views of the log ------------------------------------------------------------------------
    def msgs(self, kind: str, after_wall: float = 0.0) -> list:
        return [(w, s, m) for w, s, m in self.log if m.get_type() == kind and w >= after_wall]


def _course_deg(m) -> float:
    return m.hdg / 100.0


def fly(kind: str) -> dict:
    """Run the scenario of the module docstring over ``kind`` ('udp' or 'pty'); return the record."""
    rec: dict = {"kind": kind}
    if kind == "udp":
        gcs_t = open_transport("udpin:127.0.0.1:0")
        connect = "udpout:" + gcs_t.endpoint.removeprefix("udp:")
        proc = spawn("--sysid", str(SYSID), "--connect", connect, "--speedup", str(SPEEDUP), "--seed", "5")
        rec["printed"] = read_lines(proc, 1)
    else:
        proc = spawn("--sysid", str(SYSID), "--connect", "pty:", "--speedup", str(SPEEDUP), "--seed", "5")
        rec["printed"] = read_lines(proc, 1)
        device = rec["printed"][0].split()[1]
        gcs_t = open_transport(f"serial:{device}?baud=115200")
    c = Client(gcs_t, datagrams=kind == "udp")
    rec["client"] = c
    try:
        assert c.pump(20.0, until=lambda: c.msgs("HEARTBEAT") and c.sim_ref), (
            "no HEARTBEAT/fix from the vehicle"
        )
        rec["first_heartbeat"] = c.msgs("HEARTBEAT")[0][2]
        # 1. GUIDED
        t_mode = time.monotonic()
        c.write(
            c.codec.pack(
                c.mav.command_long_encode(
                    SYSID,
                    1,
                    mavlink.MAV_CMD_DO_SET_MODE,
                    0,
                    mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                    wire.CUSTOM_MODE_GUIDED,
                    0,
                    0,
                    0,
                    0,
                    0,
                )
            )
        )
        assert c.pump(5.0, until=lambda: c.msgs("COMMAND_ACK", t_mode)), "no COMMAND_ACK to DO_SET_MODE"
        rec["mode_ack"] = c.msgs("COMMAND_ACK", t_mode)[0][2]
        # 2. the turn, with bad input interleaved
        rec["t_cmd_sim"] = c.sim_now()
        rec["t_cmd_wall"] = time.monotonic()
        earliest, latest = predicted_turn_window_s(
            math.radians(TARGET_DEG), math.radians(TOL_DEG), VehicleParams()
        )
        rec["window_s"] = (earliest, latest + 1.0 / (SETPOINT_WALL_HZ / SPEEDUP) + SCHEDULING_ALLOWANCE_S)

        def held() -> bool:
            fixes = [m for _, _, m in c.msgs("GLOBAL_POSITION_INT", rec["t_cmd_wall"])]
            return len(fixes) >= 4 and all(abs(_course_deg(m) - TARGET_DEG) < TOL_DEG for m in fixes[-4:])

        wall_budget = (rec["window_s"][1] + 2.0) / SPEEDUP + 1.0
        rec["held"] = c.pump(wall_budget, until=held, setpoints=True)
        # 3. failsafe: stop the stream
        rec["t_last_sp_sim"] = c.sim_now()
        rec["t_stop_wall"] = time.monotonic()

        def failsafe_seen() -> bool:
            hbs = c.msgs("HEARTBEAT", rec["t_stop_wall"])
            return bool(hbs) and hbs[-1][2].system_status == mavlink.MAV_STATE_CRITICAL

        rec["failsafe"] = c.pump((FAILSAFE_TIMEOUT_S + 3.0) / SPEEDUP + 1.0, until=failsafe_seen)
        rec["t_resume_wall"] = time.monotonic()

        def cleared() -> bool:
            hbs = c.msgs("HEARTBEAT", rec["t_resume_wall"])
            return bool(hbs) and hbs[-1][2].system_status == mavlink.MAV_STATE_ACTIVE

        rec["cleared"] = c.pump(3.0, until=cleared, setpoints=True)
        c.pump(0.3, setpoints=True)
        rec["rc"], rec["summary"], rec["stderr"] = stop(proc, signal.SIGINT)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        gcs_t.close()
    return rec


@pytest.fixture(scope="module", params=["udp", "pty"])
def flight(request):
    return fly(request.param)


# -- the tests ------------------------------------------------------------------------------------
def test_vehicle_identifies_itself_and_goes_guided(flight):
    name, endpoint = flight["printed"][0].split()
    assert name == f"vehicle{SYSID}"
    if flight["kind"] == "pty":
        assert endpoint.startswith("/dev/")
    hb = flight["first_heartbeat"]
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (SYSID, mavlink.MAV_COMP_ID_AUTOPILOT1)
    assert hb.type == mavlink.MAV_TYPE_FIXED_WING and hb.get_msgbuf()[0] == 0xFD  # MAVLink 2
    ack = flight["mode_ack"]
    assert ack.command == mavlink.MAV_CMD_DO_SET_MODE and ack.result == mavlink.MAV_RESULT_ACCEPTED
    c = flight["client"]
    guided = [m for w, _, m in c.msgs("HEARTBEAT", flight["t_cmd_wall"]) if w < flight["t_stop_wall"]]
    assert guided and all(wire.decode_heartbeat(m).guided for m in guided)


def test_track_turns_to_90_deg_within_the_predicted_time(flight):
    c = flight["client"]
    assert flight["held"], "the track did not settle on 90 deg"
    earliest, latest = flight["window_s"]
    fixes = [m for _, _, m in c.msgs("GLOBAL_POSITION_INT", flight["t_cmd_wall"])]
    first_in = next(m for m in fixes if abs(_course_deg(m) - TARGET_DEG) < TOL_DEG)
    t_turn = first_in.time_boot_ms / 1000.0 - flight["t_cmd_sim"]
    assert 0.8 * earliest <= t_turn <= latest, (t_turn, earliest, latest)
    last = fixes[-1]
    speed = math.hypot(last.vx, last.vy) / 100.0
    assert abs(speed - wire.AIRSPEED_TRIM_MPS) < 1.0  # trim thrust -> trim speed
    assert last.vy > 0 and abs(last.vx) < 0.15 * last.vy  # east, from both hdg and vx, vy
    # the setpoints for another sysid (heading 270) never turned this one back
    assert all(abs(_course_deg(m) - TARGET_DEG) < TOL_DEG for m in fixes[-4:])


def test_bad_bytes_are_counted_and_do_not_stop_valid_traffic(flight):
    c = flight["client"]
    (counters,) = flight["summary"]["counters"]
    assert counters["sysid"] == SYSID
    assert counters["setpoints_applied"] == c.sent_valid_setpoints
    assert counters["garbage_bytes"] >= c.sent_garbage_bytes
    assert counters["crc_errors"] + counters["truncated_frames"] == c.sent_bad_frames
    assert counters["other_sysid"] == c.sent_other_sysid > 0
    assert c.sent_bad_frames >= 3 and c.sent_garbage_bytes > 0


def test_failsafe_engages_and_clears(flight):
    c = flight["client"]
    assert flight["failsafe"], "no HEARTBEAT with system_status CRITICAL after the stream stopped"
    fs_hb = [
        (w, s, m)
        for w, s, m in c.msgs("HEARTBEAT", flight["t_stop_wall"])
        if m.system_status == mavlink.MAV_STATE_CRITICAL
    ][0]
    status = wire.decode_heartbeat(fs_hb[2])
    assert status.failsafe and not status.guided and status.mode_name == "CRUISE"
    texts = [(w, s, m) for w, s, m in c.msgs("STATUSTEXT", flight["t_stop_wall"])]
    fs_texts = [t for t in texts if t[2].severity == mavlink.MAV_SEVERITY_CRITICAL]
    assert fs_texts and "Failsafe" in fs_texts[0][2].text
    delay = fs_texts[0][1] - flight["t_last_sp_sim"]
    assert (
        FAILSAFE_TIMEOUT_S - SCHEDULING_ALLOWANCE_S
        <= delay
        <= FAILSAFE_TIMEOUT_S + 1.0 + SCHEDULING_ALLOWANCE_S
    )
    # holding the last heading through the failsafe
    fixes = [
        m for w, _, m in c.msgs("GLOBAL_POSITION_INT", flight["t_stop_wall"]) if w < flight["t_resume_wall"]
    ]
    assert fixes and all(abs(_course_deg(m) - TARGET_DEG) < TOL_DEG for m in fixes)
    assert flight["cleared"], "the failsafe did not clear on new setpoints"
    cleared = [m for _, _, m in c.msgs("STATUSTEXT", flight["t_resume_wall"]) if "cleared" in m.text]
    assert cleared and cleared[0].severity == mavlink.MAV_SEVERITY_NOTICE
    last_hb = c.msgs("HEARTBEAT", flight["t_resume_wall"])[-1][2]
    assert wire.decode_heartbeat(last_hb).guided
    (counters,) = flight["summary"]["counters"]
    assert counters["failsafe_engaged"] == 1 and counters["failsafe_cleared"] == 1


def test_sigint_is_a_clean_exit(flight):
    assert flight["rc"] == 0, flight["stderr"]
    s = flight["summary"]
    assert s["ticks"] > 0 and s["slips"] == 0
    assert "Traceback" not in flight["stderr"]
