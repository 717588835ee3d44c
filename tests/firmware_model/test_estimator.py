"""Fixed-point estimator (estimator_fixed.py) on a simulated truth.

Truth: the Eq. 17 airframe (``dynamics.py``, ZOH-discrete) flown by the ideal float servo
through the command shaper; the estimator sees it only through the emulated sensors.
"""

import math

import numpy as np
import pytest

from firmware_model.autopilots.ideal import IdealAutopilot
from firmware_model.firmware.command_shaper import CommandShaper, ShaperParams
from firmware_model.firmware.estimator_fixed import (
    IFACE_TO_INTERNAL,
    NX,
    AttitudeConstants,
    EstimatorParams,
    FixedPointEstimator,
    accel_attitude_q16,
    design_observer,
)
from firmware_model.firmware.fixed_point import to_q
from firmware_model.firmware.perturbation import perturbation_states
from firmware_model.firmware.servo_design import design_servo
from firmware_model.sensors.adc import AdcParams, adc_convert, adc_init
from firmware_model.sensors.gps import GpsModel, GpsParams
from firmware_model.sensors.imu import ImuParams, imu_init, imu_sample, stack_truth
from firmware_model.world.airframe import load_airframe
from firmware_model.world.dynamics import AirframeDynamics

AF = load_airframe()
DESIGN = design_servo(100.0, AF)
LSB = 2.0**-16


class Rig:
    """Truth flown by the ideal autopilot; the estimator under test rides along."""

    def __init__(self, n=3, seed=1, gps=None, est_params=None, use_kernel=True, init_error=None):
        self.n = n
        self.dyn = AirframeDynamics(AF, n, 0.01, np.tile([0.0, 0.0, -100.0], (n, 1)), np.zeros(n))
        self.ap = IdealAutopilot(DESIGN, AF, n)
        self.ap.reset(self.dyn.truth)
        self.shaper = CommandShaper(n, 0.01, ShaperParams())
        self.shaper.reset(
            self.dyn.truth.airspeed_mps.copy(), self.dyn.truth.euler_rad[:, 1].copy(), np.zeros(n)
        )
        r = np.random.default_rng(seed)
        self.imu_p, self.adc_p = ImuParams(), AdcParams()
        self.rng_imu, self.rng_adc, rng_gps = r.spawn(3)
        self.imu = imu_init(self.imu_p, n, self.rng_imu)
        self.adc = adc_init(self.adc_p, n, 5, self.rng_adc)
        self.gps = GpsModel(gps or GpsParams(), n, rng_gps)
        self.est = FixedPointEstimator(
            DESIGN, AF, n, self.imu_p, self.adc_p, GpsParams().rate_hz, est_params, use_kernel=use_kernel
        )
        total = np.zeros((n, 5), dtype=np.int64)
        for _ in range(64):
            total += self.sample()
        self.est.calibrate(total, 64, stack_truth(self.dyn.truth))
        x0 = perturbation_states(self.dyn.truth, AF)
        if init_error is not None:
            x0 = x0 + init_error
        self.est.reset(x0)
        self.gps.restart(0.0)
        self.sp = {"U": np.full(n, AF.U0_mps), "theta": np.full(n, AF.theta0_rad), "psi": np.zeros(n)}
        self.ref = np.zeros((n, 4))

    def sample(self):
        v = imu_sample(self.dyn.truth, self.imu_p, self.imu, self.rng_imu, 0.01)
        return adc_convert(v.volts, self.adc_p, self.adc, self.rng_adc)

    def tick(self):
        t = self.dyn.time_s
        s = self.shaper
        s.update(self.sp["U"], self.sp["theta"], self.sp["psi"])
        self.ref[:] = np.stack([s.U_ref, s.theta_ref - AF.theta0_rad, s.phi_ref, s.psi_ref], axis=1)
        counts = self.sample()
        fix = self.gps.poll(self.dyn.truth, t)
        self.est.step(counts, fix, t)
        _, surf = self.ap.step(self.dyn.truth, self.ref, t)
        self.dyn.step(surf)
        self.est.set_applied(to_q(self.dyn.u_applied, 16))
        return counts, fix

    def error(self):
        x = perturbation_states(self.dyn.truth, AF)
        e = self.est.estimate - x
        e[:, 8] = np.remainder(e[:, 8] + math.pi, 2 * math.pi) - math.pi
        return e


def test_observer_design_is_stable_and_consistent():
    ob = design_observer(DESIGN, AF, 5.0)
    assert ob.period_ticks == 20 and ob.accel_decimation == 5
    assert ob.closed_loop_radius() < 0.999
    assert np.allclose(ob.M_delay[0], ob.L_gps)
    assert ob.L_gyro.shape == (20, NX, 2) and ob.L_imu.shape == (4, NX, 4)
    # the roll measurement row carries the V r_hat compensation
    assert ob.H_accel[1, 8] == pytest.approx(-AF.U0_mps / 9.80665)


def test_kernel_and_numpy_reference_give_the_same_integers():
    a = Rig(seed=4, use_kernel=True, init_error=np.array([0.5, 0, 0, 0.02, 0.3, 0, 0, 0.05, 0.2]))
    b = Rig(seed=4, use_kernel=False, init_error=np.array([0.5, 0, 0, 0.02, 0.3, 0, 0, 0.05, 0.2]))
    for rig in (a, b):
        rig.sp["psi"][:] = math.radians(60)
        rig.sp["U"][:] = 14.0
    for _ in range(600):
        a.tick()
        b.tick()
        assert np.array_equal(a.est.xe, b.est.xe)
    assert a.est.gps_used == b.est.gps_used > 20


def test_converges_from_a_wrong_start_and_tracks_a_turn_and_speed_change():
    init_error = np.array([1.0, 0.2, 0.05, 0.03, 0.5, 0.05, 0.1, 0.08, 0.3])  # u w q theta v p r phi psi
    rig = Rig(seed=2, init_error=init_error)
    rig.sp["psi"][:] = math.radians(120)
    errs = []
    for k in range(2000):
        if k == 800:
            rig.sp["U"][:] = 14.5
        rig.tick()
        errs.append(rig.error())
    e = np.abs(np.array(errs))
    late = e[1500:]  # 15..20 s: the turn's end and the speed change are behind
    limits = {0: 0.25, 3: 0.01, 4: 0.08, 6: 0.05, 7: 0.02, 8: 0.02}  # u, theta, v, r, phi, psi
    for i, lim in limits.items():
        assert late[:, :, i].max() < lim, (i, late[:, :, i].max())
    rms = np.sqrt((late**2).mean(axis=(0, 1)))
    assert rms[3] < 0.005 and rms[7] < 0.01 and rms[8] < 0.01  # theta, phi, psi (rad)
    assert rms[0] < 0.1  # u (m/s)
    assert e[0, :, 8].max() > 0.25  # it really started 0.3 rad off in heading


def test_accelerometer_roll_needs_the_centripetal_compensation():
    """In a steady coordinated turn the raw accelerometer reads (nearly) zero roll."""
    rig = Rig(seed=3)
    rig.sp["psi"][:] = math.radians(179)
    for _ in range(600):  # roll in, then a steady turn at the bank limit
        rig.tick()
    tr = rig.dyn.truth
    x = perturbation_states(tr, AF)
    phi = x[:, 7]
    assert np.all(phi > math.radians(25))  # a real turn
    c = AttitudeConstants.for_airframe(AF)
    f = to_q(tr.specific_force_body_mps2, 16)
    x_int = to_q(x[:, IFACE_TO_INTERNAL], 16)  # the truth as an "estimate"
    zero = np.zeros(rig.n, dtype=np.int64)
    comp = accel_attitude_q16(f, x_int, zero, c) * LSB
    raw = accel_attitude_q16(f, x_int, zero, c, compensate=False) * LSB
    assert np.all(np.abs(comp[:, 1] - phi) < 0.01)
    assert np.all(np.abs(raw[:, 1]) < 0.2 * phi)
    assert np.all(np.abs(comp[:, 0] - x[:, 3]) < 0.01)  # pitch
    # through the real sensor chain and the observer's own u, q, r estimates
    seen = []
    for _ in range(100):
        rig.tick()
        seen.append(rig.est.last_accel_attitude_q[:, 1] * LSB - perturbation_states(rig.dyn.truth, AF)[:, 7])
    assert np.abs(np.mean(seen, axis=0)).max() < 0.03


def test_gyro_bias_is_estimated():
    rig = Rig(seed=5)
    rig.est.zero_c16[:, 1] -= 1 << 16  # the q channel's zero 1 count low: reads +0.028 rad/s
    bias = AdcParams().lsb_v / (ImuParams().nominal_sensitivity()[1])
    assert bias == pytest.approx(0.0281, abs=1e-4)
    errs = []
    for _ in range(3000):
        rig.tick()
        errs.append(rig.error())
    assert np.abs(rig.est.gyro_bias[:, 1] - bias).max() < 0.007
    assert np.abs(np.array(errs)[-500:, :, 3]).max() < 0.01  # theta stays right


def run_delay_pair(compensate=True):
    """Two estimators on identical sensor data, one given each fix at its time of validity, the
    other 10 ticks late (latency 0.1 s)."""
    gps_p = GpsParams(velocity_sigma_mps=0.0, latency_s=0.0)  # constant speed: a_x stays 0
    err0 = np.array([0.5, 0, 0, 0, 0.2, 0, 0, 0, 0.2])
    now_rig = Rig(seed=6, gps=gps_p, init_error=err0)
    late = FixedPointEstimator(DESIGN, AF, now_rig.n, now_rig.imu_p, now_rig.adc_p, GpsParams().rate_hz)
    late.zero_c16 = now_rig.est.zero_c16.copy()
    late.reset(perturbation_states(now_rig.dyn.truth, AF) + err0)
    pending = []
    diffs = []
    for k in range(300):
        t = now_rig.dyn.time_s
        counts, fix = now_rig.tick()
        if fix is not None:
            pending.append((k + 10, fix))
        due = None
        if pending and pending[0][0] == k:
            due = pending.pop(0)[1]
        if due is not None and not compensate:
            due = type(due)(**{**due.__dict__, "time_s": t})  # pretend it is current
        late.step(counts, due, t)
        late.set_applied(now_rig.est.xe[:, NX:])
        diffs.append(np.abs(late.xe[:, :NX] - now_rig.est.xe[:, :NX]).max(axis=0))
    return np.array(diffs), late


def test_late_fixes_are_applied_as_if_on_time():
    diffs, late = run_delay_pair(compensate=True)
    assert late.gps_used > 10
    # after each arrival the late estimator is where the on-time one is, up to integer roundings
    arrivals = [k for k in range(10, 300) if (k - 10) % 20 == 0]
    at = diffs[arrivals[1:]]
    # u, psi: equal up to integer roundings. Each fix leaves a few LSB of rounding difference
    # (the one M_delay product against ten stepwise updates), which the filter forgets at the
    # rate of its GPS gain: the geometric sum is about 16 LSB / L_gps[u, u] (67 LSB for the old
    # 0.1/0.1 process noise, L = 0.24; 210 LSB = 3.2e-3 m/s for the default, L = 0.076),
    # against 0.5 m/s and 0.2 rad initial errors.
    tol = 16.0 / late.observer.L_gps[0, 0]
    assert at[:, [0, 3]].max() <= tol
    naive, _ = run_delay_pair(compensate=False)
    assert naive[arrivals[1:]][:, 3].max() > 4 * max(at[:, 3].max(), 1)


def test_fixes_later_than_one_period_are_dropped():
    rig = Rig(seed=7)
    fix = None
    for _ in range(30):
        _, f = rig.tick()
        fix = f or fix
    before = rig.est.gps_dropped_late
    rig.est.step(rig.sample(), fix, fix.time_s + 0.5)
    assert rig.est.gps_dropped_late == before + 1


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"accel_decimation": 3}, "accel_decimation"),
        ({"sigma_gyro_rps": 0.0}, "sigma_gyro_rps"),
        ({"gps_accel_smoothing": 0.3}, "gps_accel_smoothing"),
    ],
)
def test_bad_parameters_name_themselves(kwargs, name):
    with pytest.raises(ValueError, match=name):
        design_observer(DESIGN, AF, 5.0, EstimatorParams(**kwargs))


def test_gps_rate_must_divide_the_loop_rate():
    with pytest.raises(ValueError, match="gps_rate_hz"):
        design_observer(DESIGN, AF, 3.0)
