"""Fixed-point runtime of the discrete Davison servo (Eq. 16) as the SH7145F runs it, and its PWM.

Same law and contract as ``servo.FloatServo`` (velocity form of the discrete design in
``servo_design.py``)::

    u[k] = u[k-1] - K1 (x[k] - x[k-1]) - K2 dt e[k-1],   e = y - y_d (Eq. 11)

with anti-windup (``u[k-1]`` is the value after saturation at the actuator limits) and the
heading error wrapped to (-pi, pi] before it enters the integral (ERRATA "Heading error"), but
on integers (``fixed_point.py``):

- states x, outputs y, references y_d and errors e: Q16.16 (int32 range); angles are Q16.16
  radians and the wrap is the integer :func:`fixed_point.wrap_pi_q16`;
- commands u: Q12.20; the limits are the Q12.20 values of the airframe's limits;
- gains: **one Q format per gain row** (per actuator) of each matrix, K1 and K2*dt separately:
  the most fractional bits such that the row's largest |gain| fits with
  ``ceil(log2(columns))`` bits of headroom. That headroom makes every accumulation
  overflow-free for *any* int32-range operands: a difference of two int32 values is below
  2**32 in magnitude, so each product is below 2**32 * 2**(31 - h) and the sum of ``columns``
  of them below 2**63 (``DMULS.L`` products, ``MAC.L``-style 64-bit sums);
- each sum of products is brought to Q12.20 by one rounding right shift (half an LSB of
  error, 2**-21), the two terms are subtracted from u[k-1] with int32 saturation.

Fixed vs float. Per tick the fixed update differs from the float update applied to the same
(quantized) operands by at most two roundings, 2 * 2**-21 = 2**-20 in u. Against a float servo
fed the unquantized signals, the difference also contains the gain quantization (at most
half an LSB of each row's Q) times the signals and K1 times the Q16 quantization of x (at most
2**-17 per element); in the unsaturated velocity form the K1 part telescopes, so it does not
accumulate. ``tests/firmware_model/test_servo_fixed.py`` checks both bounds.

PWM (:class:`PwmOutput`). The 16-bit MTU at Pphi/16 (Pphi = 24.576 MHz assumed, hardware.md)
ticks every 0.651 us, 30,720 counts per 20 ms frame. A pulse of 1000..2000 us (1536..3072
counts, assumed standard RC) spans each surface's whole range, the negative limit at 1000 us
and the positive limit at 2000 us (for the throttle: -0.35 N below trim at 1000 us, +5.45 N
at 2000 us). So every surface has 1536 PWM steps over its range: 4.6e-4 rad of elevator,
1.0e-3 rad of aileron and rudder, 3.8e-3 N of thrust per count. The count is formed from the
saturated Q12.20 command by one integer multiply and a rounding shift; :meth:`PwmOutput.to_si`
is the deflection the airframe sees.

Speed. :meth:`FixedPointServo.update_with_pwm` runs the servo update, the PWM conversion and
the conversion back to Q16 in one numba-compiled pass (:func:`_servo_pwm_kernel`), with the
same integer operations as :meth:`FixedPointServo.update` + :meth:`PwmOutput.counts` +
:meth:`PwmOutput.to_q16` (bit-identical; tested).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from firmware_model.firmware.fixed_point import (
    INT32_MAX,
    INT32_MIN,
    OUT_FRAC,
    PI_Q16,
    STATE_FRAC,
    TWO_PI_Q16,
    frac_bits_for,
    sat32,
    to_q,
    wrap_pi_q16,
)
from firmware_model.firmware.servo_design import ChannelServo
from link.validate import Check


def _row_formats(K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-row fractional bits and the quantized gains (rows x cols), overflow-safe headroom."""
    rows, cols = K.shape
    headroom = max(1, math.ceil(math.log2(cols)))
    fracs = np.array(
        [frac_bits_for(float(np.max(np.abs(K[i]))), headroom_bits=headroom) for i in range(rows)]
    )
    Kq = np.stack([to_q(K[i], int(fracs[i])) for i in range(rows)])
    return fracs, Kq


class FixedPointServo:
    """One channel's servo for n vehicles, on integers (x (n, nx) Q16, y_ref (n, p) Q16, u Q20).

    ``wrap_outputs`` marks outputs that are angles to wrap (psi), ``wrap_states`` marks states
    whose differences are wrapped (psi again), exactly as for ``FloatServo``. Works for any
    number of outputs and inputs, so a block-diagonal stack of channels is one servo.
    """

    STATE_FRAC = STATE_FRAC
    OUT_FRAC = OUT_FRAC

    def __init__(
        self,
        servo: ChannelServo,
        n: int,
        wrap_outputs: tuple[bool, ...] = (False, False),
        wrap_states: tuple[bool, ...] | None = None,
    ) -> None:
        ch = servo.channel
        self.servo = servo
        self.n = n
        nx, p = len(ch.states), len(ch.outputs)
        if len(wrap_outputs) != p:
            raise ValueError(f"wrap_outputs needs {p} flags; got {len(wrap_outputs)}")
        if wrap_states is not None and len(wrap_states) != nx:
            raise ValueError(f"wrap_states needs {nx} flags; got {len(wrap_states)}")
        self.k1_frac, self.K1q = _row_formats(servo.K1)
        self.k2_frac, self.K2dtq = _row_formats(servo.K2 * servo.dt_s)
        self._K1qT = self.K1q.T.copy()
        self._K2qT = self.K2dtq.T.copy()
        s1 = STATE_FRAC + self.k1_frac - OUT_FRAC
        s2 = STATE_FRAC + self.k2_frac - OUT_FRAC
        if np.any(s1 < 1) or np.any(s2 < 1):
            raise ValueError(f"{ch.name}: gain formats leave no rounding shift (s1={s1}, s2={s2})")
        self._s1, self._s2 = s1.astype(np.int64), s2.astype(np.int64)
        self._h1 = np.int64(1) << (self._s1 - 1)
        self._h2 = np.int64(1) << (self._s2 - 1)
        out_idx = [ch.states.index(name) for name in ch.outputs]
        contiguous = out_idx == list(range(out_idx[0], out_idx[0] + p))
        self._out = slice(out_idx[0], out_idx[0] + p) if contiguous else np.array(out_idx)
        self._wrap_out = [i for i, w in enumerate(wrap_outputs) if w]
        self._wrap_state = [] if wrap_states is None else [i for i, w in enumerate(wrap_states) if w]
        self._out_idx = np.array(out_idx, dtype=np.int64)
        self._wrap_out_mask = np.array(wrap_outputs, dtype=np.bool_)
        self._wrap_state_mask = (
            np.zeros(nx, dtype=np.bool_) if wrap_states is None else np.array(wrap_states, dtype=np.bool_)
        )
        self.u_min_q = to_q(ch.u_min, OUT_FRAC)
        self.u_max_q = to_q(ch.u_max, OUT_FRAC)
        self.x_prev = np.zeros((n, nx), dtype=np.int64)
        self.e_prev = np.zeros((n, p), dtype=np.int64)
        self.u_prev = np.zeros((n, len(ch.inputs)), dtype=np.int64)

    # conversions at the boundary (design-time / logging helpers, not the runtime path)
    @staticmethod
    def state_q(x) -> np.ndarray:
        return to_q(x, STATE_FRAC)

    @staticmethod
    def output_si(u_q) -> np.ndarray:
        return np.asarray(u_q, dtype=np.int64) * (1.0 / 2**OUT_FRAC)

    def reset(self, x_q: np.ndarray, y_ref_q: np.ndarray, u_q: np.ndarray | None = None) -> None:
        """Start from state x with zero error history and input u (default trim, 0)."""
        self.x_prev = np.array(x_q, dtype=np.int64, copy=True)
        self.e_prev = self.error(self.x_prev, y_ref_q)
        self.u_prev = np.zeros_like(self.u_prev) if u_q is None else np.array(u_q, dtype=np.int64, copy=True)

    def error(self, x_q: np.ndarray, y_ref_q: np.ndarray) -> np.ndarray:
        e = x_q[:, self._out] - y_ref_q
        for i in self._wrap_out:
            e[:, i] = wrap_pi_q16(e[:, i])
        return e

    def update(self, x_q: np.ndarray, y_ref_q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One loop tick. Returns (u_cmd before saturation, u applied), each (n, m) Q12.20."""
        dx = x_q - self.x_prev
        for i in self._wrap_state:
            dx[:, i] = wrap_pi_q16(dx[:, i])
        a = (dx @ self._K1qT + self._h1) >> self._s1
        b = (self.e_prev @ self._K2qT + self._h2) >> self._s2
        u_cmd = sat32(self.u_prev - a - b)
        u = np.minimum(np.maximum(u_cmd, self.u_min_q), self.u_max_q)
        self.x_prev = x_q.copy()
        self.e_prev = self.error(x_q, y_ref_q)
        self.u_prev = u
        return u_cmd, u

    def update_with_pwm(
        self, x_q: np.ndarray, ref_si: np.ndarray, ref_bias: np.ndarray, pwm: PwmOutput
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Fused tick: y_ref_q = floor(ref_si * 2**16 + ref_bias), then :meth:`update`, then the
        PWM counts and their Q16 value. Returns (u_cmd Q20, PWM counts, applied u Q16, and
        for logging/the airframe: u_cmd in SI, ``pwm.to_si(counts)``)."""
        n, m = self.u_prev.shape
        u_cmd = np.empty((n, m), dtype=np.int64)
        counts = np.empty((n, m), dtype=np.int64)
        u16 = np.empty((n, m), dtype=np.int64)
        u_cmd_si = np.empty((n, m))
        surf_si = np.empty((n, m))
        _servo_pwm_kernel(
            x_q,
            ref_si,
            ref_bias,
            self.x_prev,
            self.e_prev,
            self.u_prev,
            self._K1qT,
            self._s1,
            self._h1,
            self._K2qT,
            self._s2,
            self._h2,
            self._out_idx,
            self._wrap_state_mask,
            self._wrap_out_mask,
            self.u_min_q,
            self.u_max_q,
            pwm.scale_q,
            pwm._bias,
            pwm._shift,
            pwm.c_min,
            pwm.c_max,
            pwm._si_per_count_q,
            pwm._q16_bias,
            pwm.u_min,
            pwm.si_per_count,
            u_cmd,
            counts,
            u16,
            u_cmd_si,
            surf_si,
        )
        return u_cmd, counts, u16, u_cmd_si, surf_si


@njit(cache=True)
def _servo_pwm_kernel(
    x,
    ref_si,
    ref_bias,
    x_prev,
    e_prev,
    u_prev,
    K1T,
    s1,
    h1,
    K2T,
    s2,
    h2,
    out_idx,
    wrap_state,
    wrap_out,
    u_min,
    u_max,
    pscale,
    pbias,
    pshift,
    cmin,
    cmax,
    spc,
    q16bias,
    surf_min,
    si_per_count,
    u_cmd,
    counts,
    u16,
    u_cmd_si,
    surf_si,
):
    """FixedPointServo.update + PwmOutput.counts + PwmOutput.to_q16 (+ the SI views) for n
    vehicles, in place on the servo's state arrays (same operations, same order)."""
    n, nx = x.shape
    m = u_prev.shape[1]
    p = e_prev.shape[1]
    dx = np.empty(nx, dtype=np.int64)
    for i in range(n):
        for j in range(nx):
            d = x[i, j] - x_prev[i, j]
            if wrap_state[j]:
                d = PI_Q16 - (PI_Q16 - d) % TWO_PI_Q16
            dx[j] = d
        for r in range(m):
            a = np.int64(0)
            for j in range(nx):
                a += dx[j] * K1T[j, r]
            a = (a + h1[r]) >> s1[r]
            b = np.int64(0)
            for j in range(p):
                b += e_prev[i, j] * K2T[j, r]
            b = (b + h2[r]) >> s2[r]
            c = min(max(u_prev[i, r] - a - b, INT32_MIN), INT32_MAX)
            u_cmd[i, r] = c
            u = min(max(c, u_min[r]), u_max[r])
            u_prev[i, r] = u
            k = (u * pscale[r] + pbias[r]) >> pshift
            k = min(max(k, cmin), cmax)
            counts[i, r] = k
            u16[i, r] = (k * spc[r] + q16bias[r]) >> 14
            u_cmd_si[i, r] = c * (1.0 / 1048576.0)  # 2**-OUT_FRAC
            surf_si[i, r] = surf_min[r] + (k - cmin) * si_per_count[r]
        for j in range(nx):
            x_prev[i, j] = x[i, j]
        for j in range(p):
            e = x[i, out_idx[j]] - np.int64(np.floor(ref_si[i, j] * 65536.0 + ref_bias[j]))
            if wrap_out[j]:
                e = PI_Q16 - (PI_Q16 - e) % TWO_PI_Q16
            e_prev[i, j] = e


@dataclass(frozen=True)
class PwmParams:
    """Servo PWM from the SH7145F's 16-bit MTU."""

    pphi_hz: float = 24.576e6  # assumed peripheral clock (hardware.md)
    prescaler: int = 16  # Pphi/16: 0.651 us per count (hardware.md)
    frame_s: float = 0.020  # assumed: standard 50 Hz RC servo frame (30,720 counts)
    pulse_min_us: float = 1000.0  # assumed: negative limit (throttle: minimum)
    pulse_max_us: float = 2000.0  # assumed: positive limit (throttle: maximum)

    def __post_init__(self) -> None:
        check = Check(self, "PwmParams.")
        check.positive("pphi_hz", "prescaler", "frame_s", finite=False)
        check.rule(
            0 < self.pulse_min_us < self.pulse_max_us,
            f"needs 0 < pulse_min_us < pulse_max_us; got {self.pulse_min_us}, {self.pulse_max_us}",
            "pulse_min_us",
            "pulse_max_us",
        )
        check.rule(
            self.frame_counts <= 65535,
            f"frame of {self.frame_counts} counts overflows the 16-bit timer",
            "frame_s",
            "pphi_hz",
            "prescaler",
        )
        check.rule(
            self.pulse_max_us * 1e-6 <= self.frame_s, "pulse_max_us does not fit in frame_s", "pulse_max_us"
        )

    @property
    def tick_s(self) -> float:
        return self.prescaler / self.pphi_hz

    @property
    def frame_counts(self) -> int:
        return int(round(self.frame_s / self.tick_s))

    @property
    def count_min(self) -> int:
        return int(round(self.pulse_min_us * 1e-6 / self.tick_s))

    @property
    def count_max(self) -> int:
        return int(round(self.pulse_max_us * 1e-6 / self.tick_s))


class PwmOutput:
    """Saturated Q12.20 commands -> timer compare counts -> the SI deflections the airframe sees."""

    def __init__(self, u_min: np.ndarray, u_max: np.ndarray, params: PwmParams | None = None) -> None:
        self.params = params or PwmParams()
        p = self.params
        self.u_min = np.asarray(u_min, dtype=float)
        self.u_max = np.asarray(u_max, dtype=float)
        if self.u_min.shape != self.u_max.shape or np.any(self.u_max <= self.u_min):
            raise ValueError("PwmOutput needs u_min < u_max per surface")
        self.c_min, self.c_max = p.count_min, p.count_max
        span = self.c_max - self.c_min
        self.steps = span
        self.si_per_count = (self.u_max - self.u_min) / span
        counts_per_unit = span / (self.u_max - self.u_min)
        self.scale_frac = frac_bits_for(float(np.max(counts_per_unit)), headroom_bits=1)
        self.scale_q = to_q(counts_per_unit, self.scale_frac)
        self._umin_q = to_q(self.u_min, OUT_FRAC)
        self._shift = OUT_FRAC + self.scale_frac
        # counts = c_min + round((u - u_min) * scale): fold c_min, -u_min*scale and 1/2 LSB
        self._bias = (self.c_min << self._shift) - self._umin_q * self.scale_q + (1 << (self._shift - 1))
        # firmware's knowledge of what it applied, Q16: u_min + (counts - c_min) * span/steps
        self._si_per_count_q = to_q(self.si_per_count, 30)
        self._q16_bias = (to_q(self.u_min, STATE_FRAC) << 14) - self.c_min * self._si_per_count_q + (1 << 13)

    def counts(self, u_q: np.ndarray) -> np.ndarray:
        """Compare counts of the (already saturated) Q12.20 commands, clamped to the pulse range."""
        c = (u_q * self.scale_q + self._bias) >> self._shift
        return np.minimum(np.maximum(c, self.c_min), self.c_max)

    def to_si(self, counts: np.ndarray) -> np.ndarray:
        """Deflections from trim (SI) that these pulse widths command."""
        return self.u_min + (counts - self.c_min) * self.si_per_count

    def to_q16(self, counts: np.ndarray) -> np.ndarray:
        """The same deflections in Q16.16, in integer arithmetic (what the estimator is told)."""
        return (counts * self._si_per_count_q + self._q16_bias) >> 14
