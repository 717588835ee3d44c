"""FixedPointServo against FloatServo (same law, Eq. 16 velocity form), and the PWM output.

Bounds (servo_fixed.py docstring). Per tick, the fixed update differs from the float update
applied to the same operands by the two rounding shifts only (<= 2**-20 in u). End to end, in
an unsaturated run the difference is bounded by the gain quantization times the signals, K1
times the Q16 quantization of x at the two ends (the velocity form telescopes), the integral of
K2*dt times the quantization of e, and the accumulated roundings.
"""

import math

import numpy as np
import pytest

from firmware_model.firmware.fixed_point import OUT_FRAC, STATE_FRAC, to_q
from firmware_model.firmware.servo import FloatServo
from firmware_model.firmware.servo_design import design_servo
from firmware_model.firmware.servo_fixed import FixedPointServo, PwmOutput, PwmParams
from firmware_model.firmware.servo_stacked import stacked_servo
from firmware_model.world.airframe import load_airframe
from link.units import wrap_pi

LSB_X = 2.0**-STATE_FRAC
LSB_U = 2.0**-OUT_FRAC


@pytest.fixture(scope="module")
def design():
    return design_servo(100.0, load_airframe())


class StackedFloat:
    """The two FloatServos (lon, lat) seen through the stacked servo's state/output order."""

    def __init__(self, design, n):
        from firmware_model.firmware.estimator_fixed import SERVO_STATES

        self.lon = FloatServo(design.lon, n)
        self.lat = FloatServo(design.lat, n, wrap_outputs=(False, True), wrap_states=(False,) * 4 + (True,))
        self.ilon = [SERVO_STATES.index(s) for s in design.lon.channel.states]
        self.ilat = [SERVO_STATES.index(s) for s in design.lat.channel.states]

    def reset(self, x, ref):
        self.lon.reset(x[:, self.ilon], ref[:, :2])
        self.lat.reset(x[:, self.ilat], ref[:, 2:])

    @property
    def x_prev(self):
        out = np.zeros((self.lon.x_prev.shape[0], 9))
        out[:, self.ilon] = self.lon.x_prev
        out[:, self.ilat] = self.lat.x_prev
        return out

    @property
    def e_prev(self):
        return np.hstack([self.lon.e_prev, self.lat.e_prev])

    def update(self, x, ref):
        c1, u1 = self.lon.update(x[:, self.ilon], ref[:, :2])
        c2, u2 = self.lat.update(x[:, self.ilat], ref[:, 2:])
        return np.hstack([c1, c2]), np.hstack([u1, u2])


def channel_setup(design, which):
    if which == "lon":
        return design.lon, (False, False), None
    if which == "lat":
        return design.lat, (False, True), (False,) * 4 + (True,)
    sv = stacked_servo(design)
    return sv, (False, False, False, True), tuple(s == "psi" for s in sv.channel.states)


def ou(rng, shape, sigma, tau_ticks=50.0):
    """Mean-reverting (first-order Gauss-Markov) signals of stationary std sigma, axis 0 = time."""
    a = math.exp(-1.0 / tau_ticks)
    w = rng.normal(0.0, sigma * math.sqrt(1 - a * a), shape)
    out = np.empty(shape)
    out[0] = rng.normal(0.0, sigma, shape[1:])
    for k in range(1, shape[0]):
        out[k] = a * out[k - 1] + w[k]
    return out


def trajectory(servo, rng, N, step_sigma, ref_sigma, psi_cross=False):
    ch = servo.channel
    nx, p = len(ch.states), len(ch.outputs)
    n = 4
    x = np.cumsum(rng.normal(0.0, step_sigma, (N, n, nx)), axis=0)
    if "psi" in ch.states:
        j = ch.states.index("psi")
        start = math.pi - 0.05 if psi_cross else 0.3
        x[:, :, j] = start + np.cumsum(rng.normal(0.004, step_sigma, (N, n)), axis=0)
        x[:, :, j] = wrap_pi(x[:, :, j])
    out_idx = [ch.states.index(o) for o in ch.outputs]
    ref = x[:, :, out_idx] + rng.normal(0.0, ref_sigma, (N, n, p))
    if "psi" in ch.outputs:
        k = ch.outputs.index("psi")
        ref[:, :, k] = wrap_pi(ref[:, :, k])
    return x, ref


def run_pair(servo, wraps, x, ref, design=None, u0=None):
    wo, ws = wraps
    n = x.shape[1]
    if len(servo.channel.inputs) == 4:
        fs = StackedFloat(design, n)
    else:
        fs = FloatServo(servo, n, wrap_outputs=wo, wrap_states=ws)
    qs = FixedPointServo(servo, n, wrap_outputs=wo, wrap_states=ws)
    xq, rq = to_q(x, STATE_FRAC), to_q(ref, STATE_FRAC)
    if u0 is None:
        fs.reset(x[0], ref[0])
        qs.reset(xq[0], rq[0])
    else:
        fs.reset(x[0], ref[0], np.tile(u0, (n, 1)))
        qs.reset(xq[0], rq[0], np.tile(to_q(u0, OUT_FRAC), (n, 1)))
    rec = {k: [] for k in ("uf", "ucf", "uq", "ucq", "iota", "dxq", "eq", "ef", "dxf")}
    for k in range(1, x.shape[0]):
        e_prev_q, e_prev_f = qs.e_prev.copy(), fs.e_prev.copy()
        dxq = xq[k] - qs.x_prev
        dxf = x[k] - fs.x_prev
        for i in qs._wrap_state:
            dxq[:, i] = 205887 - (205887 - dxq[:, i]) % 411775
            dxf[:, i] = wrap_pi(dxf[:, i])
        ucq, uq = qs.update(xq[k], rq[k])
        ucf, uf = fs.update(x[k], ref[k])
        # exact value of the fixed products on their integer operands, minus the float products
        fixed_terms = (dxq @ qs._K1qT) * 2.0 ** -(STATE_FRAC + qs.k1_frac) + (e_prev_q @ qs._K2qT) * 2.0 ** -(
            STATE_FRAC + qs.k2_frac
        )
        float_terms = dxf @ servo.K1.T + e_prev_f @ (servo.K2 * servo.dt_s).T
        rec["iota"].append(fixed_terms - float_terms)
        for key, v in (
            ("uf", uf),
            ("ucf", ucf),
            ("uq", uq * LSB_U),
            ("ucq", ucq * LSB_U),
            ("eq", e_prev_q * LSB_X),
            ("ef", e_prev_f),
            ("dxq", dxq * LSB_X),
            ("dxf", dxf),
        ):
            rec[key].append(np.array(v, dtype=float))
    return qs, {k: np.array(v) for k, v in rec.items()}


@pytest.mark.parametrize("which", ["lon", "lat", "stacked"])
@pytest.mark.parametrize("saturating", [False, True])
def test_each_tick_is_the_float_update_up_to_two_roundings(design, which, saturating):
    servo, wo, ws = channel_setup(design, which)
    rng = np.random.default_rng(42 if saturating else 7)
    x, ref = trajectory(
        servo, rng, 600, 0.02 if saturating else 0.002, 0.5 if saturating else 0.002, psi_cross=True
    )
    qs, r = run_pair(servo, (wo, ws), x, ref, design)
    du_prev = np.vstack([np.zeros((1,) + r["uq"].shape[1:]), (r["uq"] - r["uf"])[:-1]])
    du_cmd = r["ucq"] - r["ucf"]
    # u_cmd_fixed = u_prev_fixed - fixed_terms - rounding, u_cmd_float = u_prev_float - float_terms
    assert np.max(np.abs(du_cmd - (du_prev - r["iota"]))) <= 2 * 2.0**-21 + 1e-12
    # saturation is 1-Lipschitz; the Q20 limits are within half an LSB of the float limits
    assert np.all(np.abs(r["uq"] - r["uf"]) <= np.abs(du_cmd) + 2.0**-21 + 1e-12)
    if saturating:
        lim = np.concatenate([servo.channel.u_min[None], servo.channel.u_max[None]])
        at_limit = np.isclose(r["uf"][..., None], lim.T[None, None], atol=0).any(-1)
        assert at_limit.mean() > 0.05  # the run really saturates


@pytest.mark.parametrize("which", ["lon", "lat"])
def test_unsaturated_difference_within_the_derived_bound(design, which):
    servo, wo, ws = channel_setup(design, which)
    rng = np.random.default_rng(3)
    N = 3000  # 30 s at 100 Hz
    nx, p = len(servo.channel.states), len(servo.channel.outputs)
    x = ou(rng, (N, 4, nx), 1e-3)
    out_idx = [servo.channel.states.index(o) for o in servo.channel.outputs]
    ref = x[:, :, out_idx] + ou(rng, (N, 4, p), 1e-4, tau_ticks=5.0)
    u0 = 0.5 * (servo.channel.u_min + servo.channel.u_max)  # mid-range: room both ways
    qs, r = run_pair(servo, (wo, ws), x, ref, u0=u0)
    assert np.all(r["uf"] == r["ucf"])  # unsaturated run
    K1q = qs.K1q * 2.0 ** -qs.k1_frac[:, None]
    K2q = qs.K2dtq * 2.0 ** -qs.k2_frac[:, None]
    dK1 = np.abs(K1q - servo.K1)
    dK2 = np.abs(K2q - servo.K2 * servo.dt_s)
    disp = np.cumsum(r["dxf"], axis=0)  # x[k] - x[0] (wrapped increments, no seam crossed)
    dx_q_err = np.abs(np.cumsum(r["dxq"], axis=0) - disp)  # |dq x[k]| + |dq x[0]| <= 2**-16
    assert np.max(dx_q_err) <= 2 * 2.0**-17 + 1e-12
    k = np.arange(1, N)[:, None, None]
    e_err = np.abs(r["eq"] - r["ef"])
    bound = (
        np.abs(disp) @ dK1.T
        + dx_q_err @ np.abs(K1q).T
        + np.cumsum(np.abs(r["ef"]) @ dK2.T + e_err @ np.abs(K2q).T, axis=0)
        + k * 2.0**-20
    )
    diff = np.abs(r["uq"] - r["uf"])
    assert np.all(diff <= bound + 1e-12)
    # Most of that is the servo integrating the Q16 quantization of its inputs (K2 dt * 2**-16
    # per tick, a random walk). Fed the same quantized inputs, the float law and the fixed one
    # differ only by the gain quantization and the roundings: far below one PWM step.
    xd, rd = to_q(x, STATE_FRAC) * LSB_X, to_q(ref, STATE_FRAC) * LSB_X
    qs2, r2 = run_pair(servo, (wo, ws), xd, rd, u0=u0)
    disp2 = np.cumsum(r2["dxf"], axis=0)
    bound2 = np.abs(disp2) @ dK1.T + np.cumsum(np.abs(r2["ef"]) @ dK2.T, axis=0) + k * 2.0**-20 + 1e-12
    diff2 = np.abs(r2["uq"] - r2["uf"])
    assert np.all(diff2 <= bound2)
    pwm_step = (servo.channel.u_max - servo.channel.u_min) / 1536
    assert np.all(diff2.max(axis=(0, 1)) < 0.1 * pwm_step)  # rounding walk: ~2**-21 sqrt(2 k)


def test_heading_error_wraps_in_integers(design):
    servo, wo, ws = channel_setup(design, "lat")
    qs = FixedPointServo(servo, 1, wrap_outputs=wo, wrap_states=ws)
    x = np.zeros((1, 5))
    x[0, 4] = -3.1  # psi just past -pi ...
    ref = np.array([[0.0, 3.1]])  # ... reference just short of +pi: error is +0.083, not -6.2
    e = qs.error(to_q(x, 16), to_q(ref, 16)) * LSB_X
    assert e[0, 1] == pytest.approx(wrap_pi(np.array(-6.2))[()], abs=2 * LSB_X)
    assert e[0, 1] == pytest.approx(2 * math.pi - 6.2, abs=2 * LSB_X)


def test_anti_windup_leaves_the_limit_at_once(design):
    servo, wo, ws = channel_setup(design, "lat")
    n = 1
    fs = FloatServo(servo, n, wrap_outputs=wo, wrap_states=ws)
    qs = FixedPointServo(servo, n, wrap_outputs=wo, wrap_states=ws)
    x = np.zeros((n, 5))
    fs.reset(x, np.zeros((n, 2)))
    qs.reset(to_q(x, 16), np.zeros((n, 2), dtype=np.int64))
    big = np.array([[0.0, 1.0]])  # 1 rad heading error held: aileron/rudder saturate
    for _ in range(200):
        _, uq = qs.update(to_q(x, 16), to_q(big, 16))
        _, uf = fs.update(x, big)
    assert np.array_equal(uq, np.where(uf > 0, qs.u_max_q, qs.u_min_q))
    # reverse the error: the command comes off the limit on the next ticks, no wound-up integral
    for _ in range(3):
        _, uq = qs.update(to_q(x, 16), to_q(-big, 16))
        _, uf = fs.update(x, -big)
    assert np.all(np.abs(uq) < qs.u_max_q)
    assert np.max(np.abs(uq * LSB_U - uf)) < 1e-5


def test_integers_in_and_out_and_q_formats(design):
    for which in ("lon", "lat", "stacked"):
        servo, wo, ws = channel_setup(design, which)
        qs = FixedPointServo(servo, 2, wrap_outputs=wo, wrap_states=ws)
        x = to_q(np.full((2, len(servo.channel.states)), 0.01), 16)
        qs.reset(x, np.zeros((2, len(servo.channel.outputs)), dtype=np.int64))
        u_cmd, u = qs.update(x + 5, np.zeros((2, len(servo.channel.outputs)), dtype=np.int64))
        assert u_cmd.dtype == np.int64 and u.dtype == np.int64
        for K, Kq, f in ((servo.K1, qs.K1q, qs.k1_frac), (servo.K2 * servo.dt_s, qs.K2dtq, qs.k2_frac)):
            h = max(1, math.ceil(math.log2(K.shape[1])))
            for i in range(K.shape[0]):
                top = np.max(np.abs(K[i])) * 2.0 ** f[i]
                assert top < 2 ** (31 - h) <= 2 * top  # the most bits that fit, per row
                assert np.max(np.abs(Kq[i] * 2.0 ** -f[i] - K[i])) <= 2.0 ** -(f[i] + 1)


def test_pwm_resolution_and_round_trip():
    af = load_airframe()
    p = PwmParams()
    assert p.tick_s * 1e6 == pytest.approx(0.651, abs=1e-3)
    assert p.frame_counts == 30720
    assert (p.count_min, p.count_max) == (1536, 3072)
    pwm = PwmOutput(af.surface_min, af.surface_max, p)
    assert pwm.steps == 1536
    assert pwm.si_per_count == pytest.approx([0.7 / 1536, 5.8 / 1536, 1.58 / 1536, 1.58 / 1536])
    u = np.linspace(af.surface_min, af.surface_max, 5001)
    c = pwm.counts(to_q(u, OUT_FRAC))
    assert c.dtype == np.int64
    assert c.min() == 1536 and c.max() == 3072
    assert np.all(np.diff(c, axis=0) >= 0)
    # half a step, plus the Q12.20 rounding of the command and of the counts-per-unit scale
    assert np.all(np.abs(pwm.to_si(c) - u) <= 0.501 * pwm.si_per_count)
    assert np.all(np.abs(pwm.to_q16(c) * LSB_X - pwm.to_si(c)) <= LSB_X)
    assert np.array_equal(pwm.counts(to_q(af.surface_min[None], OUT_FRAC))[0], [1536] * 4)
    assert np.array_equal(pwm.counts(to_q(af.surface_max[None], OUT_FRAC))[0], [3072] * 4)


def test_fused_kernel_is_bit_identical(design):
    af = load_airframe()
    servo, wo, ws = channel_setup(design, "stacked")
    rng = np.random.default_rng(5)
    x, ref = trajectory(servo, rng, 400, 0.01, 0.3, psi_cross=True)
    pwm = PwmOutput(af.surface_min, af.surface_max)
    bias = np.array([0.5 - 12.5 * 2**16, 0.5, 0.5, 0.5])
    ref_si = ref + np.array([12.5, 0, 0, 0])
    a = FixedPointServo(servo, 4, wrap_outputs=wo, wrap_states=ws)
    b = FixedPointServo(servo, 4, wrap_outputs=wo, wrap_states=ws)
    xq = to_q(x, 16)
    r0 = np.floor(ref_si[0] * 65536.0 + bias).astype(np.int64)
    a.reset(xq[0], r0)
    b.reset(xq[0], r0)
    for k in range(1, x.shape[0]):
        rq = np.floor(ref_si[k] * 65536.0 + bias).astype(np.int64)
        uc, u = a.update(xq[k], rq)
        c = pwm.counts(u)
        uc2, c2, u16, uc_si, surf_si = b.update_with_pwm(xq[k], ref_si[k], bias, pwm)
        assert np.array_equal(uc, uc2) and np.array_equal(c, c2) and np.array_equal(pwm.to_q16(c), u16)
        assert np.array_equal(uc_si, uc * LSB_U) and np.array_equal(surf_si, pwm.to_si(c))
    assert np.array_equal(a.e_prev, b.e_prev) and np.array_equal(a.u_prev, b.u_prev)
