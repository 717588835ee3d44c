"""The parameter protocol of the vehicle endpoint and every parameter's effect (firmware_model/firmware/params.py).

In memory: a ground codec talks to the endpoint of one vehicle of a real ``VehicleBatch``; each
parameter is set over the wire and the vehicle is flown to show the knob changed what it does.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_model.firmware.endpoint import EndpointParams, VehicleEndpoint
from firmware_model.firmware.params import BY_NAME, PARAMS, REAL32
from firmware_model.vehicle import InitialCondition, VehicleBatch, VehicleParams
from link import wire
from link.wire import mavlink
from tests.firmware_model.test_endpoint import SYSID, Gcs


@pytest.fixture(scope="module")
def design():
    return VehicleBatch([InitialCondition()], VehicleParams()).design


def make(design, params: EndpointParams | None = None, avionics: str = "ideal"):
    fleet = VehicleBatch(
        [
            InitialCondition((0.0, 0.0, -100.0), math.radians(30.0)),
            InitialCondition((0.0, 50.0, -100.0), 0.0),
        ],
        VehicleParams(avionics=avionics),
        rng=np.random.default_rng(1),
        design=design,
    )
    ep = VehicleEndpoint(fleet, 0, SYSID, 2, params)
    return fleet, ep, Gcs(fleet, ep)


def param_set(gcs: Gcs, name: str, value: float, ptype: int | None = None):
    """PARAM_SET; returns (PARAM_VALUE answers, STATUSTEXTs) of the same poll."""
    if ptype is None:
        ptype = PARAMS[BY_NAME[name]].mav_type if name in BY_NAME else REAL32
    gcs.send(gcs.mav.param_set_encode(SYSID, 1, name.encode(), float(value), ptype))
    got = gcs.run(0.0)
    return gcs.of("PARAM_VALUE", got), gcs.of("STATUSTEXT", got)


def set_ok(gcs: Gcs, name: str, value: float) -> None:
    values, texts = param_set(gcs, name, value)
    assert len(values) == 1 and values[0].param_id == name, (values, texts)
    assert math.isclose(values[0].param_value, value, rel_tol=1e-6, abs_tol=1e-6), (values, texts)
    assert not texts


def refused(gcs: Gcs, name: str, value: float, ptype: int | None = None) -> tuple[float, str]:
    """A PARAM_SET that must be refused: the echoed (unchanged) value and the reason given."""
    before = gcs.ep.counters["param_sets_refused"]
    values, texts = param_set(gcs, name, value, ptype)
    assert len(values) == 1 and gcs.ep.counters["param_sets_refused"] == before + 1
    assert len(texts) == 1 and texts[0].severity == mavlink.MAV_SEVERITY_WARNING
    return values[0].param_value, texts[0].text


def speed_ref(fleet, i=0) -> float:
    return float(fleet.shaper.U_ref[i])


# -- the protocol --------------------------------------------------------------------------------
def test_request_list_sends_every_parameter_once_paced(design):
    fleet, ep, gcs = make(design)
    gcs.send(gcs.mav.param_request_list_encode(SYSID, 1))
    got = gcs.run(2.0)
    values = [(t, m) for t, m in got if m.get_type() == "PARAM_VALUE"]
    assert [m.param_index for _, m in values] == list(range(len(PARAMS)))
    assert [m.param_id for _, m in values] == [p.name for p in PARAMS]
    assert all(
        m.param_count == len(PARAMS) and m.param_type == p.mav_type for (_, m), p in zip(values, PARAMS)
    )
    times = np.array([t for t, _ in values])
    assert np.all(np.diff(times) >= 1.0 / EndpointParams().param_rate_hz - fleet.dt_s / 2)


def test_request_read_by_name_and_index_and_unknown(design):
    fleet, ep, gcs = make(design)
    gcs.send(gcs.mav.param_request_read_encode(SYSID, 1, b"WP_LOITER_RAD", -1))
    (by_name,) = gcs.of("PARAM_VALUE", gcs.run(0.0))
    assert by_name.param_value == 60.0 and by_name.param_index == BY_NAME["WP_LOITER_RAD"]
    gcs.send(gcs.mav.param_request_read_encode(SYSID, 1, b"", BY_NAME["FS_LONG_TIMEOUT"]))
    (by_index,) = gcs.of("PARAM_VALUE", gcs.run(0.0))
    assert by_index.param_id == "FS_LONG_TIMEOUT" and by_index.param_value == 2.0
    gcs.send(gcs.mav.param_request_read_encode(SYSID, 1, b"NO_SUCH_PARAM", -1))
    gcs.send(gcs.mav.param_request_read_encode(SYSID, 1, b"", len(PARAMS)))
    assert gcs.of("PARAM_VALUE", gcs.run(0.0)) == [] and ep.counters["param_unknown"] == 2
    gcs.send(gcs.mav.param_request_read_encode(SYSID + 1, 1, b"WP_LOITER_RAD", -1))  # another vehicle's
    assert gcs.of("PARAM_VALUE", gcs.run(0.0)) == [] and ep.counters["other_sysid"] == 1


def test_bad_sets_are_refused_by_echoing_the_current_value(design):
    fleet, ep, gcs = make(design)
    value, why = refused(gcs, "ROLL_LIMIT_DEG", 75.0)  # out of range
    assert value == pytest.approx(30.0) and "5..60" in why
    value, why = refused(gcs, "FS_LONG_ACTN", 1.5)  # not an integer
    assert value == 0.0 and "integer" in why
    value, _ = refused(gcs, "FS_LONG_ACTN", 1.0, ptype=mavlink.MAV_PARAM_TYPE_UINT32)  # wrong type
    assert value == 0.0 and ep.failsafe_action == 0
    value, _ = refused(gcs, "FS_LONG_TIMEOUT", float("nan"))
    assert value == 2.0
    value, why = refused(gcs, "SCHED_LOOP_RATE", 50.0)  # read-only
    assert value == 100.0 and "read-only" in why
    value, why = refused(gcs, "GPS_RATE_MS", 100.0)
    assert value == 200.0 and "read-only" in why
    value, why = refused(gcs, "WP_LOITER_RAD", 10.0)  # |R| below the minimum
    assert value == 60.0 and "30" in why
    set_ok(gcs, "AIRSPEED_MAX", 14.0)
    value, why = refused(gcs, "AIRSPEED_CRUISE", 15.0)  # above AIRSPEED_MAX
    assert value == 12.5 and "MIN..MAX 9..14" in why
    values, texts = param_set(gcs, "NO_SUCH_PARAM", 1.0)
    assert values == [] and "Unknown parameter" in texts[0].text and ep.counters["param_unknown"] == 1
    assert ep.counters["param_sets"] == 1  # only AIRSPEED_MAX was applied


def test_real32_is_accepted_for_integer_parameters(design):
    """Tools that send every value as REAL32 (pymavlink's default) can still set an INT8."""
    fleet, ep, gcs = make(design)
    values, texts = param_set(gcs, "FS_LONG_ACTN", 2.0, ptype=REAL32)
    assert values[0].param_value == 2.0 and values[0].param_type == mavlink.MAV_PARAM_TYPE_INT8 and not texts
    assert ep.failsafe_action == 2


# -- every parameter changes what the vehicle does ----------------------------------------------------
def _guided_then_silent(gcs: Gcs, fleet, psi=0.5):
    gcs.guided()
    gcs.setpoint(psi=psi, U=12.5)
    return fleet.time_s


def test_fs_long_timeout(design):
    fleet, ep, gcs = make(design)
    set_ok(gcs, "FS_LONG_TIMEOUT", 1.0)
    t_last = _guided_then_silent(gcs, fleet)
    gcs.run(0.95)
    assert not ep.failsafe
    got = gcs.run(0.1)
    (text,) = gcs.of("STATUSTEXT", got)
    assert ep.failsafe and "no setpoint 1s" in text.text
    assert 1.0 < ep.mode.since_s - t_last <= 1.0 + fleet.dt_s + 1e-9


@pytest.mark.parametrize(
    "action,mode,custom",
    [
        (0, "FAILSAFE", wire.CUSTOM_MODE_CRUISE),
        (1, "RTL", wire.CUSTOM_MODE_RTL),
        (2, "LOITER", wire.CUSTOM_MODE_LOITER),
    ],
)
def test_fs_long_actn(design, action, mode, custom):
    fleet, ep, gcs = make(design)
    set_ok(gcs, "FS_LONG_ACTN", action)
    gcs.run(1.0)  # a GPS fix to navigate with
    _guided_then_silent(gcs, fleet)
    got = gcs.run(3.5)
    assert ep.mode.state.name == mode and ep.failsafe
    hb = gcs.of("HEARTBEAT", got)[-1]
    assert hb.custom_mode == custom and hb.system_status == mavlink.MAV_STATE_CRITICAL
    assert not wire.decode_heartbeat(hb).guided
    # a setpoint resumes only the wings-level hold; LOITER and RTL stay until a mode change
    gcs.setpoint(psi=0.0)
    gcs.run(0.5)
    assert ep.mode.state.name == ("GUIDED" if action == 0 else mode)
    if action:
        gcs.guided()
        assert ep.mode.state.name == "GUIDED" and not ep.failsafe


def test_sched_loop_rate_and_gps_rate_are_the_vehicle_s(design):
    fleet, ep, gcs = make(design)
    for name, expected in (
        ("SCHED_LOOP_RATE", fleet.params.loop_rate_hz),
        ("GPS_RATE_MS", 1000 / fleet.params.gps_rate_hz),
    ):
        gcs.send(gcs.mav.param_request_read_encode(SYSID, 1, name.encode(), -1))
        (v,) = gcs.of("PARAM_VALUE", gcs.run(0.0))
        assert v.param_value == expected
    gpis = gcs.of("GLOBAL_POSITION_INT", gcs.run(2.0))
    assert abs(len(gpis) - 2.0 * 1000 / 200) <= 1  # one per fix every GPS_RATE_MS


def test_sr0_position(design):
    fleet, ep, gcs = make(design)
    assert abs(len(gcs.of("GLOBAL_POSITION_INT", gcs.run(2.0))) - 10) <= 1  # 0: per fix, 5 Hz
    set_ok(gcs, "SR0_POSITION", 2.0)
    assert len(gcs.of("GLOBAL_POSITION_INT", gcs.run(3.0))) in (6, 7)
    set_ok(gcs, "SR0_POSITION", -1.0)
    assert gcs.of("GLOBAL_POSITION_INT", gcs.run(2.0)) == []
    # SET_MESSAGE_INTERVAL and the parameter are one setting
    gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 250_000)
    gcs.send(gcs.mav.param_request_read_encode(SYSID, 1, b"SR0_POSITION", -1))
    assert gcs.of("PARAM_VALUE", gcs.run(0.0))[0].param_value == pytest.approx(4.0)


def test_sr0_extra1_and_ext_stat(design):
    fleet, ep, gcs = make(design)
    got = gcs.run(2.0)
    assert gcs.of("ATTITUDE", got) == [] and len(gcs.of("SYS_STATUS", got)) in (2, 3)
    set_ok(gcs, "SR0_EXTRA1", 10.0)
    set_ok(gcs, "SR0_EXT_STAT", 0.0)
    got = gcs.run(2.0)
    assert len(gcs.of("ATTITUDE", got)) in (20, 21) and gcs.of("SYS_STATUS", got) == []


def test_airspeed_min_and_max_clamp_the_commanded_speed(design):
    fleet, ep, gcs = make(design)
    gcs.guided()
    set_ok(gcs, "AIRSPEED_MAX", 14.0)
    set_ok(gcs, "AIRSPEED_MIN", 11.0)
    gcs.setpoint(U=17.0)
    gcs.run(4.0, every_tick=lambda t: gcs.setpoint(U=17.0) if round(t * 100) % 50 == 0 else None)
    assert speed_ref(fleet) == pytest.approx(14.0)
    assert fleet.truth.airspeed_mps[0] == pytest.approx(14.0, abs=0.3)
    assert speed_ref(fleet, 1) == pytest.approx(fleet.trim_speed_mps, abs=0.01)  # the other vehicle: its own
    gcs.run(15.0, every_tick=lambda t: gcs.setpoint(U=9.0) if round(t * 100) % 50 == 0 else None)
    assert speed_ref(fleet) == pytest.approx(11.0)


def test_airspeed_cruise_is_the_failsafe_and_loiter_speed(design):
    fleet, ep, gcs = make(design)
    set_ok(gcs, "AIRSPEED_CRUISE", 14.0)
    _guided_then_silent(gcs, fleet)
    gcs.run(2.5)
    assert ep.failsafe and fleet.setpoint(0)[0] == 14.0
    gcs.command(mavlink.MAV_CMD_DO_SET_MODE, 1, wire.CUSTOM_MODE_LOITER)
    gcs.run(5.0)
    assert ep.mode.state.name == "LOITER" and fleet.setpoint(0)[0] == 14.0
    assert fleet.truth.airspeed_mps[0] == pytest.approx(14.0, abs=0.3)


def _max_bank_deg(gcs: Gcs, fleet, psi: float, seconds: float) -> float:
    gcs.setpoint(psi=psi)
    banks = []
    gcs.run(seconds, every_tick=lambda t: banks.append(abs(fleet.shaper.phi_ref[0])))
    return math.degrees(max(banks))


def test_roll_limit_deg(design):
    fleet, ep, gcs = make(design)
    gcs.guided()
    assert _max_bank_deg(gcs, fleet, math.radians(30 + 120), 6.0) > 25.0  # the default 30 deg
    fleet, ep, gcs = make(design)
    gcs.guided()
    set_ok(gcs, "ROLL_LIMIT_DEG", 10.0)
    assert 9.0 < _max_bank_deg(gcs, fleet, math.radians(30 + 120), 10.0) <= 10.0 + 1e-6
    assert math.degrees(fleet.shaper.phi_max[1]) == pytest.approx(30.0)  # per vehicle


def test_rll_rate_max(design):
    fleet, ep, gcs = make(design)
    gcs.guided()
    set_ok(gcs, "RLL_RATE_MAX", 4.0)
    gcs.setpoint(psi=math.radians(30 + 150))
    phis = []
    gcs.run(6.0, every_tick=lambda t: phis.append(fleet.shaper.phi_ref[0]))
    rate_dps = np.degrees(np.abs(np.diff(phis))) / fleet.dt_s
    assert rate_dps.max() <= 4.0 * 1.05  # phi = atan(U r / g): the rate limit is on r, small-angle
    assert rate_dps.max() > 3.0


@pytest.mark.parametrize(
    "name,value,command_deg", [("PTCH_LIM_MAX_DEG", 5.0, 12.0), ("PTCH_LIM_MIN_DEG", -3.0, -12.0)]
)
def test_pitch_limits(design, name, value, command_deg):
    fleet, ep, gcs = make(design)
    gcs.guided()
    set_ok(gcs, name, value)
    gcs.run(
        3.0,
        every_tick=lambda t: (
            gcs.setpoint(theta=math.radians(command_deg), psi=math.radians(30))
            if round(t * 100) % 50 == 0
            else None
        ),
    )
    assert math.degrees(fleet.shaper.theta_ref[0]) == pytest.approx(value)
    assert math.degrees(fleet.shaper.theta_ref[1]) != pytest.approx(value)


def test_wp_loiter_rad_sets_the_circle_and_its_direction(design):
    fleet, ep, gcs = make(design)
    set_ok(gcs, "WP_LOITER_RAD", -100.0)
    gcs.run(1.0)
    gcs.command(mavlink.MAV_CMD_DO_SET_MODE, 1, wire.CUSTOM_MODE_LOITER)
    centre = np.array(ep.nav.target.centre_ne_m)
    radii, bearings = [], []

    def watch(t):
        d = fleet.truth.pos_ned_m[0, :2] - centre
        radii.append(np.hypot(*d))
        bearings.append(math.atan2(d[1], d[0]))

    gcs.run(90.0, every_tick=watch)
    late = np.array(radii[int(50 / fleet.dt_s) :])
    assert np.all(np.abs(late - 100.0) <= 2.0), (late.min(), late.max())
    turn = np.diff(np.unwrap(bearings[int(50 / fleet.dt_s) :]))
    assert np.all(turn < 0)  # negative radius: counter-clockwise


def test_arming_check_reports_the_prearm_check(design):
    fleet, ep, gcs = make(design)
    prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
    st = gcs.of("SYS_STATUS", gcs.run(1.0))[-1]
    assert st.onboard_control_sensors_enabled & prearm and st.onboard_control_sensors_health & prearm
    set_ok(gcs, "ARMING_CHECK", 0)
    st = gcs.of("SYS_STATUS", gcs.run(1.0))[-1]
    assert st.onboard_control_sensors_present & prearm and not st.onboard_control_sensors_enabled & prearm
