"""LOITER and RTL flown by the firmware's navigation (firmware_model/firmware/loiter.py), in the batch model.

The vehicle is a real ``VehicleBatch`` with its endpoint; a ground codec switches modes over
in-memory MAVLink, and the flight is measured on the truth. No sockets, no clock.

Tolerances (stated): with ideal avionics the circle settles 0.8 m outside WP_LOITER_RAD (the
field's residual against the heading loop's lag), so |r - R| <= 1.5 m; with the emulated
EB-85A the firmware navigates on its own position report, whose error (2.6 m CEP-class, gps.py)
the truth radius inherits, so |r - R| <= 8 m.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_model.firmware.endpoint import EndpointParams, VehicleEndpoint
from firmware_model.firmware.loiter import LoiterTarget, loiter_heading
from firmware_model.vehicle import InitialCondition, VehicleBatch, VehicleParams
from link import wire
from link.wire import mavlink
from tests.firmware_model.test_endpoint import SYSID, Gcs

TOLERANCE_M = {"ideal": 1.5, "emulated": 8.0}
CAPTURE_S = 30.0  # entered at its centre, the vehicle spirals out onto the circle within this


@pytest.fixture(scope="module")
def design():
    return VehicleBatch([InitialCondition()], VehicleParams()).design


def make(design, avionics="ideal", start=(0.0, 0.0, -100.0), heading_deg=30.0, params=None):
    fleet = VehicleBatch(
        [InitialCondition(start, math.radians(heading_deg))],
        VehicleParams(avionics=avionics),
        rng=np.random.default_rng(3),
        design=design,
    )
    ep = VehicleEndpoint(fleet, 0, SYSID, 2, params)
    return fleet, ep, Gcs(fleet, ep)


def fly(gcs: Gcs, fleet, seconds: float, centre) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(time since start, distance from centre, height) of the truth, every tick."""
    t0 = fleet.time_s
    rows = []
    gcs.run(
        seconds,
        every_tick=lambda t: rows.append(
            (t - t0, math.hypot(*(fleet.truth.pos_ned_m[0, :2] - centre)), -fleet.truth.pos_ned_m[0, 2])
        ),
    )
    return tuple(np.array(c) for c in zip(*rows))


@pytest.mark.parametrize("avionics", ["ideal", "emulated"])
def test_loiter_flies_a_circle_of_wp_loiter_rad_for_120_s(design, avionics):
    fleet, ep, gcs = make(design, avionics)
    gcs.run(1.0)  # a first fix
    ack, _ = gcs.command(
        mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, wire.CUSTOM_MODE_LOITER
    )
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    centre = np.array(ep.nav.target.centre_ne_m)
    assert np.hypot(*(centre - fleet.truth.pos_ned_m[0, :2])) < TOLERANCE_M[avionics]  # where it was entered
    height0 = -fleet.truth.pos_ned_m[0, 2]
    t, r, h = fly(gcs, fleet, 120.0, centre)
    R = EndpointParams().loiter_radius_m
    late = t >= CAPTURE_S
    err = r[late] - R
    print(
        f"\n{avionics}: LOITER R = {R:g} m, t {CAPTURE_S:g}..120 s: r - R within "
        f"{err.min():+.2f} .. {err.max():+.2f} m; height {h.min() - height0:+.2f} .. {h.max() - height0:+.2f} m"
    )
    assert np.all(np.abs(err) <= TOLERANCE_M[avionics])
    assert np.all(np.abs(h - height0) <= 3.0)
    hb = gcs.of("HEARTBEAT", gcs.run(1.0))[-1]
    status = wire.decode_heartbeat(hb)
    assert hb.custom_mode == wire.CUSTOM_MODE_LOITER and status.mode_name == "LOITER"
    assert not status.guided and not status.failsafe  # the station sees "not GUIDED"


def test_rtl_flies_home_and_loiters_there(design):
    fleet, ep, gcs = make(design, start=(400.0, -300.0, -100.0), heading_deg=0.0)
    gcs.run(1.0)
    gcs.send(gcs.mav.set_mode_encode(SYSID, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, wire.CUSTOM_MODE_RTL))
    acks = gcs.of("COMMAND_ACK", gcs.run(0.0))
    assert (
        acks[-1].command == mavlink.MAVLINK_MSG_ID_SET_MODE and acks[-1].result == mavlink.MAV_RESULT_ACCEPTED
    )
    assert ep.nav.target.centre_ne_m == (0.0, 0.0)  # home: the fleet origin, as HOME_POSITION says
    t, r, h = fly(gcs, fleet, 150.0, np.zeros(2))
    R = EndpointParams().loiter_radius_m
    arrive = t[np.argmax(r <= R + 5.0)]
    # 500 m at 12.5 m/s is 40 s straight; the turn towards home and the capture add the rest
    assert arrive < 60.0
    err = r[t >= arrive + CAPTURE_S] - R
    print(
        f"\nRTL from 500 m: within R + 5 m after {arrive:.1f} s; then r - R {err.min():+.2f} .. {err.max():+.2f} m"
    )
    assert np.all(np.abs(err) <= TOLERANCE_M["ideal"])
    assert gcs.of("HEARTBEAT", gcs.run(1.0))[-1].custom_mode == wire.CUSTOM_MODE_RTL


def test_hold_as_mavsdk_asks_it_after_offboard_is_loiter(design):
    """MAVSDK's offboard.stop() on an ArduPilot plane sets Hold = LOITER (12) with DO_SET_MODE."""
    fleet, ep, gcs = make(design)
    gcs.run(1.0)
    gcs.guided()
    gcs.setpoint(psi=0.3)
    ack, _ = gcs.command(
        mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, wire.CUSTOM_MODE_LOITER
    )
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and ep.mode.state.name == "LOITER"
    before = ep.counters["setpoint_not_guided"]
    gcs.setpoint(psi=2.0)  # refused outside GUIDED, as ArduPlane does
    assert ep.counters["setpoint_not_guided"] == before + 1 and fleet.setpoint(0)[3] != pytest.approx(2.0)
    gcs.guided()
    assert ep.nav is None and ep.guided


def test_position_modes_are_refused_without_a_fix(design):
    fleet, ep, gcs = make(design, avionics="emulated")  # the EB-85A's first fix comes later
    assert fleet.latest_fix(0) is None
    ack, got = gcs.command(
        mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, wire.CUSTOM_MODE_RTL
    )
    assert ack.result == mavlink.MAV_RESULT_DENIED and ep.mode.state.name == "CRUISE"
    assert "no GPS fix" in gcs.of("STATUSTEXT", got)[0].text


def test_the_field_points_home_from_afar_along_the_tangent_on_the_circle_and_out_from_inside():
    target = LoiterTarget((0.0, 0.0), 60.0)
    far = loiter_heading((6000.0, 0.0), target, 12.5, 2.0)
    assert abs(math.remainder(far - math.pi, 2 * math.pi)) < math.radians(4)  # due south, home
    on = loiter_heading((60.0, 0.0), target, 12.5, 2.0)
    lead = 12.5 / (60.0 * 2.0)
    assert on == pytest.approx(math.pi / 2 + lead)  # east (clockwise) plus the turn's lead
    ccw = loiter_heading((60.0, 0.0), LoiterTarget((0.0, 0.0), -60.0), 12.5, 2.0)
    assert ccw == pytest.approx(-math.pi / 2 - lead)
    inside = loiter_heading((1.0, 0.0), target, 12.5, 2.0)
    assert 0.0 < inside < math.pi / 2  # outward-ish, turning clockwise
    with pytest.raises(ValueError, match="radius"):
        LoiterTarget((0.0, 0.0), 10.0)
