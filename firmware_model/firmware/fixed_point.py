"""Q-format fixed-point arithmetic of the SH7145F autopilot, vectorised over numpy int64 arrays.

The SH-2 core of the SH7145F has no FPU (hardware.md, assumed). It does have ``MULS.W`` 16x16->32,
``DMULS.L`` 32x32->64 and ``MAC.L`` 32x32+64->64 (confirmed), so the estimator and the servo
(``estimator_fixed.py``, ``servo_fixed.py``) run in fixed point:

- a value is an integer ``q`` standing for ``q / 2**f`` ("Q f", f fractional bits);
- stored values are 32-bit (int32 semantics; held here in int64 numpy arrays and saturated to
  the int32 range with :func:`sat32` wherever the firmware stores them);
- a product of two Q values is formed in 64 bits (``DMULS.L``), sums of products are
  accumulated in 64 bits (``MAC.L`` without the S flag), and the result is brought back to the
  wanted Q by an arithmetic right shift *with rounding* (add half an LSB, then shift:
  round-half-up), then saturated to int32.

Conventions used by the autopilot (chosen per quantity; see the modules that use them):

=======================  ========  =========================================================
quantity                 format    why
=======================  ========  =========================================================
states, errors, refs,    Q16.16    +-32768 covers every state (m/s, rad, rad/s); the LSB,
sensor SI values                   1.5e-5, is far below every sensor's resolution
servo outputs            Q12.20    +-2048 for the unsaturated command; LSB 9.5e-7 keeps the
                                   velocity-form rounding walk far below one PWM step
servo gains K1, K2 dt    Q(f) per  f = most bits such that the row's largest |gain| fits
                         row       with ceil(log2(columns)) bits of headroom; stacked servo
                                   rows (de, dt, da, dr): K1 Q26, Q18, Q23, Q25 (406 N/rad is
                                   the largest gain), K2 dt Q33, Q24, Q28, Q30
observer prediction      Q(f) per  same rule per output column of [Ad; Bd] (15 terms):
                         column    Q25..Q27
observer gains           Q(f) per  same rule per gain matrix (gyro, gyro + accelerometer,
                         matrix    delayed GPS): Q31, Q30, Q32
=======================  ========  =========================================================

That headroom makes every accumulation overflow-free for *any* int32-range operands: a
difference of two int32 values is below 2**32, so each product is below 2**32 * 2**(31 - h)
and a sum of 2**h of them below 2**63.

(f may exceed 31 for gains below 1: the stored integer still fits int32.)

Everything here is a pure function of integer arrays; floats appear only in :func:`to_q` /
:func:`from_q` (conversion of design-time constants and of logged values) and at the
firmware's boundaries (guidance setpoints arrive as MAVLink floats; the NMEA fields are read
as the integers their text carries), never in the estimator or servo arithmetic.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

INT32_MIN = -(2**31)
INT32_MAX = 2**31 - 1

STATE_FRAC = 16  # Q16.16: states, errors, references, sensor SI values
OUT_FRAC = 20  # Q12.20: servo outputs (surface deflections, thrust)

# Angles in Q16.16 radians. 2*pi*2**16 = 411774.8 is not an integer; wrapping with the rounded
# period costs 0.2 LSB (3e-6 rad) per wrap, far below every sensor's resolution.
PI_Q16 = int(round(math.pi * 2**STATE_FRAC))  # 205887
TWO_PI_Q16 = int(round(2.0 * math.pi * 2**STATE_FRAC))  # 411775
HALF_PI_Q16 = int(round(0.5 * math.pi * 2**STATE_FRAC))  # 102944


def sat32(a: np.ndarray) -> np.ndarray:
    """Saturate to the int32 range (what a saturating store of a 32-bit register does)."""
    return np.minimum(np.maximum(a, INT32_MIN), INT32_MAX)


def frac_bits_for(max_abs: float, word_bits: int = 32, headroom_bits: int = 1) -> int:
    """Largest number of fractional bits f such that ``max_abs * 2**f`` fits a signed word.

    One bit of headroom by default: ``max_abs * 2**f < 2**(word_bits - 1 - headroom_bits)``.
    Raises ValueError if ``max_abs`` is not finite or does not fit even with f = 0.
    """
    if not math.isfinite(max_abs) or max_abs < 0:
        raise ValueError(f"max_abs must be finite and >= 0; got {max_abs}")
    limit = 2 ** (word_bits - 1 - headroom_bits)
    if max_abs == 0:
        return word_bits - 1 - headroom_bits
    f = int(math.floor(math.log2(limit / max_abs)))
    while max_abs * 2.0**f >= limit:  # guard the floor against log2 rounding
        f -= 1
    while max_abs * 2.0 ** (f + 1) < limit:
        f += 1
    if f < 0:
        raise ValueError(f"max_abs={max_abs} does not fit a {word_bits}-bit word")
    return f


def to_q(x, frac: int, saturate: bool = True) -> np.ndarray:
    """Float -> Q(frac) int64, rounded to nearest (half up), saturated to int32 by default."""
    q = np.floor(np.asarray(x, dtype=float) * float(2**frac) + 0.5)
    if saturate:
        q = np.minimum(np.maximum(q, INT32_MIN), INT32_MAX)
    return q.astype(np.int64)


def from_q(q, frac: int) -> np.ndarray:
    """Q(frac) integer -> float."""
    return np.asarray(q, dtype=np.int64) * (1.0 / 2**frac)


def rshift_round(a: np.ndarray, shift: int) -> np.ndarray:
    """Arithmetic right shift with rounding (half up): ``floor(a / 2**shift + 1/2)``.

    ``shift <= 0`` is an exact left shift. numpy's ``>>`` on signed integers is an arithmetic
    shift (floor division by a power of two), as SH-2 ``SHAR`` is.
    """
    if shift > 0:
        return (a + (1 << (shift - 1))) >> shift
    if shift == 0:
        return a
    return a << (-shift)


def sat_add(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """int32 saturating addition (exact sum in int64, then saturate)."""
    return sat32(np.asarray(a, dtype=np.int64) + np.asarray(b, dtype=np.int64))


def sat_sub(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """int32 saturating subtraction."""
    return sat32(np.asarray(a, dtype=np.int64) - np.asarray(b, dtype=np.int64))


def mul_q(a: np.ndarray, fa: int, b: np.ndarray, fb: int, fout: int) -> np.ndarray:
    """Q(fa) * Q(fb) -> Q(fout): 64-bit product, rounding shift, int32 saturation.

    Operands must be int32-range values (as the firmware's registers are); the 64-bit product
    of two of them is exact.
    """
    prod = np.asarray(a, dtype=np.int64) * np.asarray(b, dtype=np.int64)
    shift = fa + fb - fout
    if shift < 0:  # a left shift: saturate first, the shifted product could overflow 64 bits
        k = -shift
        shifted = prod << min(k, 62)
        return np.where(
            prod > (INT32_MAX >> k), INT32_MAX, np.where(prod < (INT32_MIN >> k), INT32_MIN, sat32(shifted))
        )
    return sat32(rshift_round(prod, shift))


def matmul_q(x: np.ndarray, fx: int, m_t: np.ndarray, fm: int, fout: int) -> np.ndarray:
    """Batched matrix-vector product ``x @ m_t`` in Q: ``(n, k) Q(fx) @ (k, p) Q(fm) -> Q(fout)``.

    ``m_t`` is the *transposed* gain matrix (k, p), stored ready for a row-batched product.
    The accumulation is the exact int64 sum of exact products (``MAC.L``); the caller keeps
    ``k * max|x| * max|m| < 2**63`` (documented where it is used), then one rounding shift.
    """
    return sat32(rshift_round(np.asarray(x, dtype=np.int64) @ m_t, fx + fm - fout))


def wrap_pi_q16(a: np.ndarray) -> np.ndarray:
    """Wrap Q16.16 radians to (-pi, pi] (with the rounded period ``TWO_PI_Q16``).

    Same form as ``link.units.wrap_pi``: ``pi - mod(pi - a, 2 pi)``; numpy's ``%`` on integers is the
    floor modulo, so the result lies in ``(PI_Q16 - TWO_PI_Q16, PI_Q16]``.
    """
    return PI_Q16 - (PI_Q16 - a) % TWO_PI_Q16


# atan on [0, 1]: t*(c1 + t*(c2 + c3*t)) is Rajan et al.'s (2006) cubic
# pi/4 t - t (t - 1)(0.2447 + 0.0663 t), max error 1.5e-3 rad (0.09 deg) on [0, 1].
_ATAN_C1 = int(round((math.pi / 4.0 + 0.2447) * 2**16))
_ATAN_C2 = int(round((0.0663 - 0.2447) * 2**16))
_ATAN_C3 = int(round(-0.0663 * 2**16))
ATAN2_MAX_ERROR_RAD = 1.6e-3  # the cubic's 1.5e-3 plus Q16 rounding


def _atan2_core(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    ay = np.abs(y)
    ax = np.abs(x)
    mx = np.maximum(ax, ay)
    mn = np.minimum(ax, ay)
    t = (mn << 16) // np.maximum(mx, 1)  # Q16 in [0, 1]
    a = ((((((_ATAN_C3 * t) >> 16) + _ATAN_C2) * t) >> 16) + _ATAN_C1) * t
    a = (a + (1 << 15)) >> 16
    a = np.where(ay > ax, HALF_PI_Q16 - a, a)
    a = np.where(x < 0, PI_Q16 - a, a)
    return np.where(y < 0, -a, a)


def atan2_q16(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Integer atan2 -> Q16.16 radians in (-pi, pi], for any common scale of y and x.

    Octant reduction to t = min(|y|,|x|)/max(|y|,|x|) in Q16 (one integer division), a cubic
    in t (three ``MULS``-size products), then the octant fix-ups. Max error
    ``ATAN2_MAX_ERROR_RAD``. Inputs must satisfy ``|y|, |x| < 2**47`` (Q16 values of
    int32 range do). atan2(0, 0) = 0.
    """
    return _atan2_core(np.asarray(y, dtype=np.int64), np.asarray(x, dtype=np.int64))


_SIXTH_Q16 = int(round(2**16 / 6.0))
_3_40_Q16 = int(round(2**16 * 3.0 / 40.0))
ASIN_MAX_ERROR_RAD = 2.0e-3  # for |s| <= 0.6 (|angle| <= 37 deg); see asin_q16


def _asin_core(s: np.ndarray) -> np.ndarray:
    s = np.minimum(np.maximum(s, -(1 << 16)), 1 << 16)
    s2 = (s * s) >> 16
    inner = _SIXTH_Q16 + ((_3_40_Q16 * s2) >> 16)  # 1/6 + 3 s^2/40
    return s + ((((inner * s2) >> 16) * s + (1 << 15)) >> 16)


def asin_q16(s: np.ndarray) -> np.ndarray:
    """Integer arcsine of a Q16 sine -> Q16 radians: ``s + s^3/6 + 3 s^5/40`` (Taylor).

    The input is clamped to [-1, 1]. Error below 5e-4 rad for |s| <= 0.5 (30 deg), below
    ``ASIN_MAX_ERROR_RAD`` for |s| <= 0.6 (measured 1.7e-3), growing to 0.25 rad at |s| = 1:
    meant for pitch, which the airframe keeps within about +-20 deg (error < 1e-4 rad there).
    """
    return _asin_core(np.asarray(s, dtype=np.int64))


# The same bodies compiled by numba, for the fused per-tick kernels (bit-identical: numba's
# int64 ``>>``, ``//`` and ``%`` have numpy's arithmetic-shift / floor semantics).
atan2_q16_nb = njit(cache=True)(_atan2_core)
asin_q16_nb = njit(cache=True)(_asin_core)
