"""Onboard guidance on the vehicle (firmware_model/firmware/onboard.py) with MAVLink bytes.

One vehicle of a real ``VehicleBatch`` flies the field itself: its neighbours' reports are the
GLOBAL_POSITION_INT frames another vehicle's codec packs, the formation change comes as the
three COMMAND_LONGs of ``link.wire.formation`` from a ground codec. The law is a recording
stand-in with the ``OnboardLaw`` signature (the real one, ``hil/onboard_law.py``, is the
station's field code: tests/hil/test_onboard_guidance.py flies it).
"""

from __future__ import annotations

import numpy as np
import pytest

from firmware_model.firmware.endpoint import EndpointParams, VehicleEndpoint
from firmware_model.firmware.mode import Mode
from firmware_model.firmware.onboard import OnboardLaw, OnboardParams
from firmware_model.vehicle import InitialCondition, VehicleBatch, VehicleParams
from link import wire
from link.wire import mavlink

ORIGIN = (35.0, 139.0, 0.0)
ME, NEIGHBOUR = 1, 2


class RecordingLaw:
    """An OnboardLaw that records its inputs and asks for a fixed setpoint."""

    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def setpoint(self, now_s, change, own_pos, own_vel, nb_pos, nb_vel):
        self.calls.append((now_s, change, np.array(own_pos), np.array(nb_pos), np.array(nb_vel)))
        return 13.0, 0.1, 0.02, 0.5


def change(index: int = 0, at_s: float = 0.0) -> wire.FormationChange:
    return wire.FormationChange(
        index=index,
        at_s=at_s,
        mu=0.0,
        rho_d=5.0,
        T=(1.0, 0.0),
        euler_deg=(0.0, 0.0, 0.0),
        centre_ned_m=(0.0, 0.0, -100.0),
        centre_vel_ned_mps=(12.5, 0.0, 0.0),
        epoch_s=at_s,
    )


class Air:
    """The vehicle, a ground codec and a neighbour's codec on one in-memory channel."""

    def __init__(self, action: int = 2, hold_s: float | None = None, fleet=(ME, NEIGHBOUR)) -> None:
        params = VehicleParams(origin_lla=ORIGIN)
        self.batch = VehicleBatch([InitialCondition(pos_ned_m=(0.0, 0.0, -100.0), heading_rad=0.0)], params)
        self.law = RecordingLaw()
        self.ep = VehicleEndpoint(
            self.batch,
            0,
            ME,
            params=EndpointParams(failsafe_action=action, initial_mode="GUIDED", origin_lla=ORIGIN),
            onboard_law=self.law,
            onboard_params=OnboardParams(rate_hz=10.0, neighbour_timeout_s=3.0, neighbour_hold_s=hold_s),
            fleet_sysids=fleet,
            now_s=0.0,
        )
        self.gcs = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID, 2)
        self.nb = wire.WireCodec(NEIGHBOUR, wire.VEHICLE_COMPID, 2)
        self.acks: list = []

    def send_change(self, c: wire.FormationChange) -> None:
        for command, params in c.command_params():
            msg = self.gcs.mav.command_long_encode(ME, 1, command, 0, *params)
            self.ep.receive(self.gcs.pack(msg), self.batch.time_s)

    def neighbour_report(self, fix_time_s: float, pos_ned, vel_ned, codec=None) -> None:
        codec = self.nb if codec is None else codec
        lat, lon, alt = wire.ned_to_geodetic(pos_ned, ORIGIN)
        gp = wire.GlobalPosition(fix_time_s, lat, lon, alt, alt, tuple(vel_ned), 0.0)
        self.ep.receive(codec.pack(gp.encode(codec.mav)), self.batch.time_s)

    def run(self, duration_s: float, report_every_s: float | None = None) -> None:
        for _ in range(int(round(duration_s / self.batch.dt_s))):
            t = self.batch.time_s
            if report_every_s is not None and abs((t / report_every_s) - round(t / report_every_s)) < 1e-6:
                self.neighbour_report(t, (t * 12.5 + 8.0, 0.0, -100.0), (12.5, 0.0, 0.0))
            for m in self.gcs.parse(self.ep.poll(t)):
                if m.get_type() == "COMMAND_ACK":
                    self.acks.append(m)
            self.batch.tick()


def test_the_law_is_the_seam():
    assert isinstance(RecordingLaw(), OnboardLaw)


def test_a_formation_change_is_acknowledged_part_by_part_and_named():
    air = Air()
    air.send_change(change(3, at_s=1.0))
    air.run(0.02)
    assert [(a.command, a.result, a.result_param2) for a in air.acks] == [
        (c, mavlink.MAV_RESULT_ACCEPTED, 3) for c in wire.FORMATION_COMMANDS
    ]
    held = air.ep.onboard.changes[3]
    assert held == change(3, at_s=1.0).on_wire()
    assert air.ep.onboard.in_force(0.5) is None and air.ep.onboard.in_force(1.0) == held


def test_a_malformed_part_is_denied_and_holds_nothing():
    air = Air()
    msg = air.gcs.mav.command_long_encode(ME, 1, wire.FORMATION_COMMANDS[0], 0, 2.5, 0, 0, 0, 0, 0, 0)
    air.ep.receive(air.gcs.pack(msg), 0.0)
    air.run(0.02)
    assert air.acks[-1].result == mavlink.MAV_RESULT_DENIED
    assert air.ep.onboard.changes == {}


def test_without_onboard_guidance_the_parts_are_unsupported():
    params = VehicleParams(origin_lla=ORIGIN)
    batch = VehicleBatch([InitialCondition(pos_ned_m=(0.0, 0.0, -100.0), heading_rad=0.0)], params)
    ep = VehicleEndpoint(batch, 0, ME, now_s=0.0)
    gcs = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID, 2)
    for command, params7 in change().command_params():
        ep.receive(gcs.pack(gcs.mav.command_long_encode(ME, 1, command, 0, *params7)), 0.0)
    acks = [m for m in gcs.parse(ep.poll(0.0)) if m.get_type() == "COMMAND_ACK"]
    assert [a.result for a in acks] == [mavlink.MAV_RESULT_UNSUPPORTED] * 3


def test_it_flies_its_own_field_with_the_neighbour_predicted_to_now():
    air = Air()
    air.send_change(change())
    air.run(2.0, report_every_s=1.0)
    calls = air.law.calls
    assert len(calls) >= 15  # 10 Hz from the first report on
    assert air.batch.setpoint(0) == pytest.approx((13.0, 0.1, 0.02, 0.5))  # its output is the setpoint
    assert air.ep.mode.state is Mode.GUIDED  # each output restarts the command-loss timer
    t, _c, _own, nb, nb_vel = calls[-1]
    # the neighbour reported at 1.0 s from x = 20.5 m at 12.5 m/s: predicted to now
    assert nb.shape == (1, 3)
    assert nb[0, 0] == pytest.approx(20.5 + 12.5 * (t - 1.0), abs=0.02)
    assert nb_vel[0] == pytest.approx((12.5, 0.0, 0.0), abs=0.01)


def test_a_silent_neighbour_leaves_the_sum_and_losing_all_of_them_loiters():
    air = Air(action=2)  # FS_LONG_ACTN 2: LOITER
    air.send_change(change())
    air.run(1.5, report_every_s=1.0)  # reports at 0 and 1 s
    n_live = len(air.law.calls)
    air.run(2.4)  # silent: the 1 s report is 2.9 s old, still in the sum
    assert len(air.law.calls) > n_live
    assert air.ep.onboard.counters["neighbour_dropouts"] == 0
    n_before = len(air.law.calls)
    air.run(0.3)  # 3.2 s: dropped, no output any more
    assert air.ep.onboard.counters["neighbour_dropouts"] == 1
    stopped = len(air.law.calls)
    assert stopped - n_before <= 2  # the evaluations at 3.9 and 4.0 s (age 3.0 s: still in)
    assert air.ep.mode.state is Mode.GUIDED  # the timer (2 s) has not run out yet
    air.run(2.1)
    assert len(air.law.calls) == stopped
    assert air.ep.mode.state is Mode.LOITER and air.ep.failsafe
    assert air.ep.counters["failsafe_engaged"] == 1


@pytest.mark.parametrize("hold_s", [None, 6.0])
def test_a_lost_neighbour_stays_in_the_sum_predicted_until_its_hold(hold_s):
    """neighbour_timeout_s calls a neighbour lost; neighbour_hold_s (default: the timeout) is how
    long it stays in the repulsion sum, predicted from its last report, while another is heard."""
    third = wire.WireCodec(3, wire.VEHICLE_COMPID, 2)
    air = Air(hold_s=hold_s, fleet=(ME, NEIGHBOUR, 3))
    air.send_change(change())
    rows, times = {}, {}
    for k in range(9):  # NEIGHBOUR reports every second; 3 at 0 and 1 s, then falls silent
        t = air.batch.time_s
        air.neighbour_report(t, (t * 12.5 + 8.0, 0.0, -100.0), (12.5, 0.0, 0.0))
        if k <= 1:
            air.neighbour_report(t, (t * 12.5 - 8.0, 0.0, -100.0), (12.5, 0.0, 0.0), codec=third)
        air.run(1.0)
        times[k], rows[k] = air.law.calls[-1][0], air.law.calls[-1][3]
    assert air.ep.onboard.counters["neighbour_dropouts"] == 1  # lost at 4 s either way
    assert len(rows[2]) == 2  # 2.9 s unheard: in
    if hold_s is None:
        assert len(rows[4]) == 1  # 4.9 s: lost and out of the sum
    else:
        assert len(rows[4]) == 2 and len(rows[6]) == 2  # lost, still in the sum until 7 s
        t = times[6]  # the last evaluation of second 6 (t ~ 6.9 s)
        silent = rows[6][1]  # the silent one, predicted from its report at 1 s
        assert silent[0] == pytest.approx(1.0 * 12.5 - 8.0 + 12.5 * (t - 1.0), abs=0.05)  # predicted
        assert len(rows[7]) == 1  # 7.9 s: past the hold, out
    assert air.ep.mode.state is Mode.GUIDED and air.ep.onboard.counters["no_neighbours"] == 0


def test_a_hold_shorter_than_the_timeout_is_refused():
    with pytest.raises(ValueError, match="shorter than neighbour_timeout_s"):
        OnboardParams(neighbour_timeout_s=3.0, neighbour_hold_s=2.0)


def test_no_formation_in_force_no_output():
    air = Air()
    air.send_change(change(0, at_s=5.0))
    air.run(1.5, report_every_s=1.0)
    assert air.law.calls == []
    assert air.ep.onboard.counters["no_formation"] > 0


def test_an_older_report_does_not_replace_a_newer_one():
    air = Air()
    air.neighbour_report(2.0, (30.0, 0.0, -100.0), (12.5, 0.0, 0.0))
    air.neighbour_report(1.0, (10.0, 0.0, -100.0), (12.5, 0.0, 0.0))
    table = air.ep.onboard.neighbours
    assert table.fix_time[0] == pytest.approx(2.0)
    assert air.ep.onboard.counters["neighbour_stale_reports"] == 1
    own_echo = wire.WireCodec(ME, wire.VEHICLE_COMPID, 2)
    lat, lon, alt = wire.ned_to_geodetic((0.0, 0.0, -100.0), ORIGIN)
    gp = wire.GlobalPosition(3.0, lat, lon, alt, alt, (12.5, 0.0, 0.0), 0.0)
    air.ep.receive(own_echo.pack(gp.encode(own_echo.mav)), 0.0)  # its own report, echoed: not a neighbour
    assert air.ep.onboard.counters["neighbour_reports"] == 1
