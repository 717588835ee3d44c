"""The heading response identified from a tlog (gcs/heading_id.py): known constants recovered
from a log this test writes (gcs/tlog.py, real MAVLink frames), and bad input refused in one
line."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs.heading_id import HeadingLogError, HeadingResponse, identify
from gcs.preflight import loop_margin
from gcs.tlog import TlogWriter
from link import wire
from link.units import GRAVITY_MPS2
from link.wire.units import euler_to_quaternion

EPOCH_S = 1.7e9


def synthetic_log(
    lag_s: float,
    delay_s: float,
    gain: float = 1.0,
    sysids=(1,),
    seconds: float = 60.0,
    seed: int = 1,
    hold_roll: bool = False,
    send_setpoints: bool = True,
    send_positions: bool = True,
) -> bytes:
    """A station's tlog of ``seconds``: SET_ATTITUDE_TARGET at 10 Hz to each sysid (a roll that
    steps every 1-4 s within +-25 deg, seeded), and each vehicle's GLOBAL_POSITION_INT at 10 Hz
    from a plane whose roll lags the command by ``lag_s`` after ``delay_s`` and whose course
    turns at ``gain`` g tan(roll) / V, V = 20 m/s (integrated at 1 kHz)."""
    rng = np.random.default_rng(seed)
    w = TlogWriter(epoch_s=EPOCH_S)
    ground = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID)
    planes = {sid: wire.WireCodec(sid, wire.VEHICLE_COMPID) for sid in sysids}
    dt, speed = 1e-3, 20.0
    n = int(seconds / dt)
    steps = {}
    for sid in sysids:
        t, out = 0.0, []
        while t < seconds + 1:
            out.append((t, 0.0 if hold_roll else math.radians(rng.uniform(-25, 25))))
            t += rng.uniform(1.0, 4.0)
        steps[sid] = out
    roll = dict.fromkeys(sysids, 0.0)
    course = {sid: 0.3 * sid for sid in sysids}
    sent: dict[int, list[tuple[float, float]]] = {sid: [] for sid in sysids}
    step_i = dict.fromkeys(sysids, 0)
    held_i = dict.fromkeys(sysids, -1)
    alpha = 1.0 if lag_s <= 0 else 1.0 - math.exp(-dt / lag_s)
    for k in range(n + 1):
        t = k * dt
        if k % 100 == 0:  # the station's 10 Hz update
            for sid in sysids:
                while step_i[sid] + 1 < len(steps[sid]) and steps[sid][step_i[sid] + 1][0] <= t:
                    step_i[sid] += 1
                cmd = steps[sid][step_i[sid]][1]
                sent[sid].append((t, cmd))
                if send_setpoints:
                    sp = wire.Setpoint(t, sid, wire.VEHICLE_COMPID, 0, euler_to_quaternion(cmd, 0.0, 0.0))
                    w.write(t, ground.pack(sp.encode(ground.mav)))
        for sid in sysids:
            while held_i[sid] + 1 < len(sent[sid]) and sent[sid][held_i[sid] + 1][0] <= t - delay_s + 1e-9:
                held_i[sid] += 1
            cmd = sent[sid][held_i[sid]][1] if held_i[sid] >= 0 else 0.0
            roll[sid] += (cmd - roll[sid]) * alpha
            course[sid] += gain * GRAVITY_MPS2 * math.tan(roll[sid]) / speed * dt
        if k % 100 == 50 and send_positions:
            for sid in sysids:
                c = course[sid]
                fix = wire.GlobalPosition(
                    t, 35.0, 139.0, 100.0, 100.0, (speed * math.cos(c), speed * math.sin(c), 0.0), c
                )
                w.write(t, planes[sid].pack(fix.encode(planes[sid].mav)))
    return w.getvalue()


@pytest.mark.parametrize(("lag_s", "delay_s", "gain"), [(0.4, 0.25, 1.0), (0.1, 0.6, 0.9), (0.8, 0.0, 1.1)])
def test_the_fit_recovers_known_constants_from_a_written_log(lag_s, delay_s, gain):
    fit = identify(synthetic_log(lag_s, delay_s, gain), [1])[1]
    assert fit.lag_s == pytest.approx(lag_s, abs=0.03)
    assert fit.delay_s == pytest.approx(delay_s, abs=0.03)
    assert fit.gain == pytest.approx(gain, abs=0.02)
    assert abs(fit.bias_deg_s) < 0.05
    assert fit.r2 > 0.99 and fit.rms_deg_s < 0.3
    assert fit.samples > 500 and fit.roll_cmd_std_deg > 5.0


def test_each_vehicle_is_fitted_from_its_own_commands():
    data = synthetic_log(0.3, 0.2, sysids=(1, 2, 3))
    fits = identify(data, [3, 1])
    assert set(fits) == {3, 1}
    assert all(
        f.lag_s == pytest.approx(0.3, abs=0.03) and f.delay_s == pytest.approx(0.2, abs=0.03)
        for f in fits.values()
    )


@pytest.mark.parametrize(
    ("log", "sysids", "message"),
    [
        (lambda: synthetic_log(0.3, 0.2, seconds=10, send_setpoints=False), [1], "no SET_ATTITUDE_TARGET"),
        (lambda: synthetic_log(0.3, 0.2, seconds=10, send_positions=False), [1], "no GLOBAL_POSITION_INT"),
        (lambda: synthetic_log(0.3, 0.2, seconds=10), [2], "sysid 2: no SET_ATTITUDE_TARGET to it"),
        (lambda: synthetic_log(0.3, 0.2, seconds=20, hold_roll=True), [1], "hardly varies"),
        (lambda: synthetic_log(0.3, 0.2, seconds=4), [1], "usable reports"),
        (lambda: b"\x00" * 8 + b"\x42" * 20, [1], "not a tlog"),
    ],
)
def test_bad_logs_are_one_line_errors(log, sysids, message):
    with pytest.raises(HeadingLogError) as err:
        identify(log(), sysids)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_the_loop_margin_on_a_first_order_response_is_the_closed_form():
    class FirstOrder:
        lag_s = 0.5

        def __call__(self, w):
            return 1.0 / (1.0 + 1j * np.asarray(w) * self.lag_s)

    closed = loop_margin(0.5, 0.3, 0.1, 0.5, 2.0)
    numeric = loop_margin(0.5, 0.3, 0.1, 0.5, 2.0, heading_response=FirstOrder())
    assert numeric.phase_margin_deg == pytest.approx(closed.phase_margin_deg, abs=0.01)
    assert numeric.crossover_rad_s == pytest.approx(closed.crossover_rad_s, rel=1e-4)
    assert numeric.max_stiffness_per_s == pytest.approx(closed.max_stiffness_per_s, rel=1e-4)


def test_a_slower_identified_roll_costs_margin():
    fast = loop_margin(0.5, 0.1, 0.0, 0.1, 2.0, heading_response=HeadingResponse(0.05, 0.1, 1.0, 2.0))
    slow = loop_margin(0.5, 0.1, 0.0, 0.1, 2.0, heading_response=HeadingResponse(0.5, 0.4, 1.0, 2.0))
    assert slow.phase_margin_deg < fast.phase_margin_deg - 5.0
    assert slow.max_stiffness_per_s < fast.max_stiffness_per_s
    assert slow.lag_s == 0.5
