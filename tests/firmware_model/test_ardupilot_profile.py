"""Command profile "ardupilot" (link/wire/, "Command profiles") on the emulated vehicle.

The vehicle banks to the commanded roll and pitches to the commanded pitch (the paper profile,
given the same setpoint, holds its heading and stays level: the test fails if the roll is
dropped); its endpoint reads SET_ATTITUDE_TARGET bit by bit as ArduPlane does and takes the
airspeed from MAV_CMD_DO_CHANGE_SPEED; the ground's SET_ATTITUDE_TARGET + DO_CHANGE_SPEED reach it
through real frames. In-memory bytes, the fleet's own clock.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_model.firmware.endpoint import VehicleEndpoint
from firmware_model.vehicle import InitialCondition, VehicleBatch, VehicleParams
from gcs.ground_endpoint import GroundEndpoint
from link import wire
from link.units import GRAVITY_MPS2
from link.wire import mavlink

SYSID = 3


def fleet(profile: str, n: int = 1) -> VehicleBatch:
    return VehicleBatch(
        [InitialCondition((0.0, 20.0 * k, -100.0), 0.0) for k in range(n)],
        VehicleParams(command_profiles=(profile,) * n),
    )


def fly(f: VehicleBatch, seconds: float, every_tick=None) -> None:
    for _ in range(int(round(seconds / f.dt_s))):
        if every_tick is not None:
            every_tick()
        f.tick()


@pytest.mark.parametrize("phi_deg", [20.0, -15.0])
def test_ardupilot_banks_to_the_commanded_roll_and_turns_coordinated(phi_deg):
    """The same setpoint (roll phi_deg, heading unchanged, trim speed and pitch) to both
    profiles: "ardupilot" banks to it and turns at g tan(phi) / U; "paper" stays wings level."""
    out = {}
    for profile in ("ardupilot", "paper"):
        f = fleet(profile)
        U, _, theta, psi = f.setpoint(0)
        f.set_setpoint(0, U, math.radians(phi_deg), theta, psi)
        fly(f, 6.0)
        psi0 = float(f.truth.euler_rad[0, 2])
        fly(f, 1.0)
        turn = math.remainder(float(f.truth.euler_rad[0, 2]) - psi0, 2 * math.pi)  # rad in 1 s
        phi = math.degrees(float(f.truth.euler_rad[0, 0]))
        out[profile] = (phi, turn, float(f.truth.airspeed_mps[0]))
    phi, turn, U = out["ardupilot"]
    assert phi == pytest.approx(phi_deg, abs=0.1)
    # heading follows from the coordinated turn of that bank: psi_dot = g tan(phi) / U
    assert turn == pytest.approx(GRAVITY_MPS2 * math.tan(math.radians(phi_deg)) / U, rel=0.01)
    assert abs(out["paper"][0]) < 0.5 and abs(out["paper"][1]) < 1e-3  # the roll dropped: level, no turn


def test_ardupilot_pitches_to_the_commanded_pitch_within_its_limit():
    f = fleet("ardupilot")
    U, phi, _, psi = f.setpoint(0)
    f.set_setpoint(0, U, phi, math.radians(40.0), psi)  # beyond the firmware's 15 deg
    fly(f, 4.0)
    assert math.degrees(float(f.shaper.theta_ref[0])) == pytest.approx(f.params.shaper.pitch_max_deg)


class Ground:
    """A ground codec talking to one vehicle's endpoint, ticking the fleet itself."""

    def __init__(self, f: VehicleBatch) -> None:
        self.f = f
        self.ep = VehicleEndpoint(f, 0, SYSID)
        self.codec = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID)
        self.mav = self.codec.mav

    def send(self, msg) -> list:
        self.ep.receive(self.codec.pack(msg), self.f.time_s)
        return self.codec.parse(self.ep.poll(self.f.time_s))

    def command(self, command: int, *params: float):
        p = list(params) + [0.0] * (7 - len(params))
        got = self.send(self.mav.command_long_encode(SYSID, 1, command, 0, *p))
        return [m for m in got if m.get_type() == "COMMAND_ACK" and m.command == command][-1], got

    def guided(self) -> None:
        ack, _ = self.command(
            mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, wire.CUSTOM_MODE_GUIDED
        )
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED

    def target(self, phi_deg: float, theta_deg: float, psi_deg: float, mask: int, thrust: float):
        q = wire.euler_to_quaternion(*(math.radians(a) for a in (phi_deg, theta_deg, psi_deg)))
        return self.send(self.mav.set_attitude_target_encode(0, SYSID, 1, mask, q, 0.0, 0.0, 0.0, thrust))


def test_do_change_speed_only_in_guided_and_within_the_envelope():
    g = Ground(fleet("ardupilot"))
    ack, _ = g.command(mavlink.MAV_CMD_DO_CHANGE_SPEED, *wire.change_speed_params(14.0))
    assert ack.result == mavlink.MAV_RESULT_FAILED  # CRUISE: refused, as ArduPlane outside GUIDED/AUTO
    g.guided()
    ack, got = g.command(mavlink.MAV_CMD_DO_CHANGE_SPEED, *wire.change_speed_params(14.0))
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and g.f.setpoint(0)[0] == 14.0
    assert any(m.get_type() == "STATUSTEXT" and m.text.startswith("Set airspeed 14") for m in got)
    ack, _ = g.command(mavlink.MAV_CMD_DO_CHANGE_SPEED, *wire.change_speed_params(wire.AIRSPEED_MAX_MPS + 1))
    assert ack.result == mavlink.MAV_RESULT_FAILED and g.f.setpoint(0)[0] == 14.0
    ack, _ = g.command(mavlink.MAV_CMD_DO_CHANGE_SPEED, 0.0, wire.SPEED_DEFAULT, -1.0)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and g.f.setpoint(0)[0] == g.f.trim_speed_mps
    ack, _ = g.command(mavlink.MAV_CMD_DO_CHANGE_SPEED, 1.0, 14.0, -1.0)  # ground speed: nothing to set
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED


def test_attitude_target_is_read_as_arduplane_reads_it():
    g = Ground(fleet("ardupilot"))
    g.guided()
    U0 = g.f.setpoint(0)[0]
    g.target(10.0, 2.0, 45.0, wire.TYPEMASK_ARDUPILOT, 0.9)  # throttle ignored: thrust unread
    U, phi, theta, psi = g.f.setpoint(0)
    assert U == U0 and math.degrees(phi) == pytest.approx(10.0, abs=1e-4)
    assert math.degrees(theta) == pytest.approx(2.0, abs=1e-4) and math.degrees(psi) == pytest.approx(
        45.0, abs=1e-4
    )
    assert not np.isfinite(g.f.throttle_until_s[0]) or g.f.throttle_until_s[0] < g.f.time_s
    # attitude ignored but the roll-rate bit clear: ArduPlane still takes the roll from q
    g.target(-5.0, 7.0, 90.0, wire.TYPEMASK_ATTITUDE_IGNORE | 0b110 | wire.TYPEMASK_THROTTLE_IGNORE, 0.0)
    _, phi, theta, psi = g.f.setpoint(0)
    assert math.degrees(phi) == pytest.approx(-5.0, abs=1e-4)
    assert math.degrees(theta) == pytest.approx(2.0, abs=1e-4) and math.degrees(psi) == pytest.approx(
        45.0, abs=1e-4
    )
    # thrust not ignored: a throttle, forced for GUIDED_TIMEOUT, flown as the airspeed it holds
    g.target(0.0, 0.0, 0.0, wire.TYPEMASK_BODY_RATES_IGNORE, 0.06)
    assert g.f.sp_throttle[0] == pytest.approx(0.06) and g.f.setpoint(0)[0] == U0
    assert g.f.throttle_until_s[0] == pytest.approx(g.f.time_s + wire.GUIDED_TIMEOUT_S)
    held = float(g.f.throttle_airspeed_mps(0.06, g.f.sp_theta[0]))
    assert g.f._speed_command(g.f.time_s)[0] == pytest.approx(held)
    assert g.f._speed_command(g.f.time_s + wire.GUIDED_TIMEOUT_S + 0.01)[0] == U0  # lapsed: TECS's target
    assert g.ep.counters["setpoints_applied"] == 3


def test_throttle_speed_grows_with_throttle_and_trim_throttle_holds_trim():
    f = fleet("ardupilot")
    lo, hi = f._thrust_span
    trim_throttle = -lo / (hi - lo)  # dt = 0: the trim thrust
    assert float(f.throttle_airspeed_mps(trim_throttle, f.airframe.theta0_rad)) == pytest.approx(
        f.airframe.U0_mps
    )
    speeds = f.throttle_airspeed_mps(np.array([0.0, 0.1, 0.2]), f.airframe.theta0_rad)
    assert np.all(np.diff(speeds) > 0)
    with pytest.raises(ValueError, match="no throttle"):
        fleet("paper").set_forced_throttle(0, 0.5, 0.0)


def test_ground_sends_attitude_and_change_speed_that_the_vehicle_flies():
    """GroundEndpoint (profile ardupilot) -> bytes -> VehicleEndpoint: roll, pitch, and the
    airspeed by DO_CHANGE_SPEED when it moved by more than the deadband, at most per interval."""
    f = fleet("ardupilot")
    ep = VehicleEndpoint(f, 0, SYSID)
    ground = GroundEndpoint(
        [("A", SYSID)],
        (35.0, 139.0, 0.0),
        profiles=["ardupilot"],
        speed_deadband_mps=0.25,
        speed_interval_s=1.0,
    )
    g = Ground(f)
    g.ep = ep
    g.guided()

    class Step:
        def __init__(self, U, phi):
            self.commands = type(
                "C",
                (),
                {
                    "U_mps": np.array([U]),
                    "phi_rad": np.array([phi]),
                    "theta_rad": np.array([0.0]),
                    "psi_rad": np.array([0.0]),
                },
            )

    def exchange(U, phi, now):
        frames = ground.commands(Step(U, phi), now)[SYSID]
        ep.receive(frames, now)
        ground.receive(ep.poll(now), now)
        return ground.codec.parse(frames) if False else frames

    exchange(14.0, math.radians(12.0), 0.0)
    assert f.setpoint(0)[0] == 14.0 and math.degrees(f.setpoint(0)[1]) == pytest.approx(12.0, abs=1e-4)
    assert ground.speed.vehicles[0].acked and ground.speed.vehicles[0].commands == 1
    exchange(15.0, 0.0, 0.5)  # within the interval: not sent
    exchange(14.1, 0.0, 1.5)  # within the deadband of 14.0: not sent
    assert ground.speed.vehicles[0].commands == 1 and f.setpoint(0)[0] == 14.0
    exchange(15.0, 0.0, 2.0)
    assert ground.speed.vehicles[0].commands == 2 and f.setpoint(0)[0] == 15.0
    summary = ground.summary(2.0)["vehicles"]["A"]
    assert summary["command_profile"] == "ardupilot" and summary["speed_accepted"] == 2
