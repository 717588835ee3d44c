"""The SH7145F's 10-bit A/D converter (paper Table 3: "10bit A/D converter x 8ch").

Owns the conversion of the IMU board's analog voltages (``imu.py``) into the integer counts the
autopilot firmware reads. Batched over n vehicles and any number of channels::

    code = floor(v / LSB * (1 + gain_err) + offset_err + 1/2) + r,   r uniform in {-1, 0, +1}
    counts = clip(code, 0, 2**bits - 1)

so an ideal converter (no errors) rounds to the nearest code (first transition at 1/2 LSB), an
input below 0 V reads 0 and one above the reference reads 1023.

Errors. hardware.md gives about +-4 LSB total error, assumed from a sibling SH part. We split
it into a fixed per-channel, per-vehicle offset (uniform within +-2 LSB), a fixed gain error
(uniform within +-1 LSB at full scale) and a random error of +-1 LSB per conversion (uniform
integer); the worst case adds to the +-4 LSB. All three are assumptions.

With the 3.3 V reference (assumed: the IMU board's supply) one count is 3.3/1024 = 3.22 mV,
i.e. 1.61 deg/s of IDG-300 rate (2.0 mV/(deg/s)) and 10.7 mg of ADXL330 acceleration
(300 mV/g): at this scale quantization dominates both sensors' noise (hardware.md).

Sans-IO: a pure function of the voltages, the parameters, a small per-vehicle error state
drawn once (:func:`adc_init`) and a seeded numpy Generator. The random codes are drawn from the
Generator in blocks of ``RANDOM_BLOCK`` conversions (same distribution, fewer calls), and
the per-sample arithmetic runs as a small numba-compiled loop (the same operations).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from link.validate import Check

RANDOM_BLOCK = 256  # conversions of random error drawn per Generator call


@dataclass(frozen=True)
class AdcParams:
    """SH7145F A/D converter. Each default says whether it is confirmed or assumed."""

    bits: int = 10  # confirmed: paper Table 3, hardware.md
    vref_v: float = 3.3  # assumed: reference not confirmed; the IMU board runs at 3.3 V
    offset_error_lsb: float = 2.0  # assumed: fixed offset, uniform in +-this (part of +-4 LSB)
    gain_error_lsb: float = 1.0  # assumed: fixed gain error at full scale, uniform in +-this
    random_error_lsb: int = 1  # assumed: per-conversion error, uniform integer in [-r, r]

    def __post_init__(self) -> None:
        check = Check(self, "AdcParams.")
        check.rule(1 <= self.bits <= 16, f"bits must be in 1..16; got {self.bits}", "bits")
        check.positive("vref_v")
        check.non_negative("offset_error_lsb", "gain_error_lsb", "random_error_lsb")
        check.rule(
            int(self.random_error_lsb) == self.random_error_lsb,
            f"random_error_lsb must be a non-negative integer; got {self.random_error_lsb}",
            "random_error_lsb",
        )

    @property
    def max_count(self) -> int:
        return 2**self.bits - 1

    @property
    def lsb_v(self) -> float:
        """Volts per count (3.3 V / 1024 = 3.22 mV by default)."""
        return self.vref_v / 2**self.bits

    @property
    def max_error_lsb(self) -> float:
        """Worst-case total error before clipping (4 LSB by default)."""
        return self.offset_error_lsb + self.gain_error_lsb + self.random_error_lsb


@dataclass
class AdcState:
    """Fixed per-vehicle, per-channel errors, drawn once."""

    offset_lsb: np.ndarray  # (n, channels)
    gain_error: np.ndarray  # (n, channels) relative gain error
    scale: np.ndarray  # (n, channels) counts per volt, gain error included
    bias: np.ndarray  # (n, channels) offset + 1/2 (rounding) - r (random-code shift)
    _codes: np.ndarray | None = None  # (RANDOM_BLOCK, n, channels) random codes in 0..2r
    _codes_i: int = RANDOM_BLOCK


def adc_init(params: AdcParams, n: int, channels: int, rng: np.random.Generator) -> AdcState:
    """Draw the fixed offset and gain errors of ``channels`` A/D channels on n vehicles."""
    if n < 1 or channels < 1:
        raise ValueError(f"adc_init needs n >= 1 and channels >= 1; got n={n}, channels={channels}")
    offset = rng.uniform(-params.offset_error_lsb, params.offset_error_lsb, (n, channels))
    gain_err = rng.uniform(-params.gain_error_lsb, params.gain_error_lsb, (n, channels)) / params.max_count
    scale = (1.0 + gain_err) / params.lsb_v
    bias = offset + 0.5 - params.random_error_lsb
    return AdcState(offset, gain_err, scale, bias)


@njit(cache=True)
def _convert_kernel(volts, scale, bias, codes, max_count, out):
    n, ch = volts.shape
    for i in range(n):
        for c in range(ch):
            k = np.int64(np.floor(volts[i, c] * scale[i, c] + bias[i, c])) + codes[i, c]
            out[i, c] = min(max(k, 0), max_count)


def adc_convert(
    volts: np.ndarray, params: AdcParams, state: AdcState, rng: np.random.Generator
) -> np.ndarray:
    """Convert (n, channels) volts to int64 counts in [0, 2**bits - 1] (see module docstring).

    floor(x + k) = floor(x) + k: the random code k in 0..2r is added after the floor, the -r
    shift is in ``state.bias``.
    """
    volts = np.asarray(volts, dtype=np.float64)
    r = params.random_error_lsb
    if r:
        if state._codes_i >= RANDOM_BLOCK or state._codes is None or state._codes.shape[1:] != volts.shape:
            state._codes = rng.integers(0, 2 * r + 1, (RANDOM_BLOCK,) + volts.shape)
            state._codes_i = 0
        codes = state._codes[state._codes_i]
        state._codes_i += 1
    else:
        codes = np.zeros(volts.shape, dtype=np.int64)
    out = np.empty(volts.shape, dtype=np.int64)
    _convert_kernel(volts, state.scale, state.bias, codes, params.max_count, out)
    return out


def ideal_counts(volts: np.ndarray, params: AdcParams) -> np.ndarray:
    """Counts of an error-free converter: nearest code, clipped (for tests and calibration)."""
    counts = np.floor(np.asarray(volts) / params.lsb_v + 0.5).astype(np.int64)
    return np.minimum(np.maximum(counts, 0), params.max_count)
