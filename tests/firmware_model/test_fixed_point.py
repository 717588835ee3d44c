"""Q-format helpers (fixed_point.py): saturation, rounding bounds, integer angle functions."""

import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from firmware_model.firmware.fixed_point import (
    ASIN_MAX_ERROR_RAD,
    ATAN2_MAX_ERROR_RAD,
    HALF_PI_Q16,
    INT32_MAX,
    INT32_MIN,
    PI_Q16,
    TWO_PI_Q16,
    asin_q16,
    asin_q16_nb,
    atan2_q16,
    atan2_q16_nb,
    frac_bits_for,
    from_q,
    matmul_q,
    mul_q,
    rshift_round,
    sat32,
    sat_add,
    sat_sub,
    to_q,
    wrap_pi_q16,
)
from link.units import wrap_pi

int32s = st.integers(INT32_MIN, INT32_MAX)
fracs = st.integers(0, 30)


def exact_round_half_up(num: int, shift: int) -> int:
    """floor(num / 2**shift + 1/2) in exact rational arithmetic."""
    return math.floor(Fraction(num, 2**shift) + Fraction(1, 2))


@given(st.lists(int32s, min_size=1, max_size=8), st.lists(int32s, min_size=1, max_size=8))
def test_sat_add_and_sub_are_the_clipped_exact_results(a, b):
    k = min(len(a), len(b))
    a, b = np.array(a[:k], dtype=np.int64), np.array(b[:k], dtype=np.int64)
    for got, exact in (
        (sat_add(a, b), [x + y for x, y in zip(a.tolist(), b.tolist())]),
        (sat_sub(a, b), [x - y for x, y in zip(a.tolist(), b.tolist())]),
    ):
        want = [min(max(v, INT32_MIN), INT32_MAX) for v in exact]
        assert got.tolist() == want


@given(st.integers(-(2**62), 2**62), st.integers(1, 40))
def test_rshift_round_is_round_half_up(num, shift):
    assert int(rshift_round(np.int64(num), shift)) == exact_round_half_up(num, shift)


@given(st.integers(-(2**40), 2**40), st.integers(0, 20))
def test_rshift_round_nonpositive_shift_is_exact_left_shift(num, shift):
    assert int(rshift_round(np.int64(num), -shift)) == num * 2**shift


@given(st.floats(-30000.0, 30000.0, allow_nan=False), st.integers(0, 16))
def test_to_q_round_trip_error_is_half_an_lsb(x, f):
    q = to_q(x, f)
    assert q.dtype == np.int64
    assert abs(float(from_q(q, f)) - x) <= 2.0 ** -(f + 1) + 1e-12 * abs(x)


@given(st.floats(-1e12, 1e12, allow_nan=False), fracs)
def test_to_q_saturates_to_int32(x, f):
    q = int(to_q(x, f))
    assert INT32_MIN <= q <= INT32_MAX
    if x * 2.0**f > INT32_MAX + 1:
        assert q == INT32_MAX
    if x * 2.0**f < INT32_MIN - 1:
        assert q == INT32_MIN


@given(int32s, int32s, st.integers(0, 30), st.integers(0, 30), st.integers(0, 30))
def test_mul_q_rounds_to_half_an_lsb_or_saturates(a, b, fa, fb, fout):
    got = int(mul_q(np.int64(a), fa, np.int64(b), fb, fout))
    shift = fa + fb - fout
    exact = Fraction(a * b, 2 ** (fa + fb))  # the true product
    if shift > 0:
        want = exact_round_half_up(a * b, shift)
    else:
        want = a * b * 2 ** (-shift)
    want = min(max(want, INT32_MIN), INT32_MAX)
    assert got == want
    if INT32_MIN < want < INT32_MAX:
        assert abs(Fraction(got, 2**fout) - exact) <= Fraction(1, 2 ** (fout + 1))


@given(
    st.lists(int32s, min_size=6, max_size=6), st.lists(st.integers(-(2**27), 2**27), min_size=6, max_size=6)
)
def test_matmul_q_is_one_rounding_of_the_exact_sum(x, m):
    x = np.array(x, dtype=np.int64).reshape(2, 3)
    M = np.array(m, dtype=np.int64).reshape(3, 2)
    got = matmul_q(x, 16, M, 27, 16)
    for i in range(2):
        for j in range(2):
            s = sum(int(x[i, k]) * int(M[k, j]) for k in range(3))
            want = min(max(exact_round_half_up(s, 27), INT32_MIN), INT32_MAX)
            assert int(got[i, j]) == want


@given(st.floats(1e-6, 1e9, allow_nan=False), st.integers(0, 4))
def test_frac_bits_for_is_the_largest_that_fits(max_abs, headroom):
    assume(max_abs < 2.0 ** (31 - headroom))
    f = frac_bits_for(max_abs, headroom_bits=headroom)
    limit = 2 ** (31 - headroom)
    assert max_abs * 2.0**f < limit
    assert max_abs * 2.0 ** (f + 1) >= limit


def test_frac_bits_for_rejects_what_cannot_fit():
    with pytest.raises(ValueError, match="max_abs"):
        frac_bits_for(float("nan"))
    with pytest.raises(ValueError, match="does not fit"):
        frac_bits_for(2.0**40)


def test_sat32_clips():
    a = np.array([INT32_MIN - 5, -1, 0, INT32_MAX + 7], dtype=np.int64)
    assert sat32(a).tolist() == [INT32_MIN, -1, 0, INT32_MAX]


@given(st.integers(-(2**31), 2**31 - 1))
def test_wrap_pi_q16_range_and_congruence(a):
    w = int(wrap_pi_q16(np.int64(a)))
    assert PI_Q16 - TWO_PI_Q16 < w <= PI_Q16
    assert (w - a) % TWO_PI_Q16 == 0


@given(st.floats(-50.0, 50.0, allow_nan=False))
def test_wrap_pi_q16_matches_float_wrap_away_from_the_seam(x):
    w_float = float(wrap_pi(np.array(x)))
    if abs(abs(w_float) - math.pi) < 1e-3:
        return  # within a few LSB of +-pi the two sides may choose differently
    w = float(from_q(wrap_pi_q16(to_q(x, 16)), 16))
    # rounded period: 0.19 LSB per wrap, |x| / 2 pi wraps
    assert abs(w - w_float) <= 2.0**-16 * (1 + 0.2 * (abs(x) / (2 * math.pi) + 1))


@settings(max_examples=400)
@given(st.floats(-math.pi, math.pi, allow_nan=False), st.floats(1e-3, 3e4, allow_nan=False))
def test_atan2_q16_error_bound(angle, radius):
    y, x = to_q(radius * math.sin(angle), 16), to_q(radius * math.cos(angle), 16)
    got = float(from_q(atan2_q16(y, x), 16))
    want = math.atan2(float(y), float(x))
    err = abs(math.remainder(got - want, 2 * math.pi))
    assert err <= ATAN2_MAX_ERROR_RAD
    assert -math.pi < got <= math.pi + 2**-16


def test_atan2_q16_axes_and_origin():
    one = 1 << 16
    y = np.array([0, one, 0, -one, 0])
    x = np.array([one, 0, -one, 0, 0])
    assert atan2_q16(y, x).tolist() == [0, HALF_PI_Q16, PI_Q16, -HALF_PI_Q16, 0]


@given(st.floats(-0.6, 0.6, allow_nan=False))
def test_asin_q16_error_bound(s):
    q = to_q(s, 16)
    got = float(from_q(asin_q16(q), 16))
    assert abs(got - math.asin(float(from_q(q, 16)))) <= ASIN_MAX_ERROR_RAD


def test_asin_q16_is_accurate_over_the_pitch_envelope():
    s = to_q(np.sin(np.radians(np.linspace(-20, 20, 4001))), 16)
    err = from_q(asin_q16(s), 16) - np.arcsin(from_q(s, 16))
    assert np.max(np.abs(err)) < 1e-4


def test_numba_twins_are_bit_identical():
    rng = np.random.default_rng(7)
    y = rng.integers(-(2**31), 2**31, 20000)
    x = rng.integers(-(2**31), 2**31, 20000)
    assert np.array_equal(atan2_q16(y, x), atan2_q16_nb(y, x))
    s = rng.integers(-(2**17), 2**17, 20000)
    assert np.array_equal(asin_q16(s), asin_q16_nb(s))
