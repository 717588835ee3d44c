"""Davison robust servo design (Eqs. 11-16) for both channels, with python-control.

The servo (Eq. 16) is ``u = -K1 x - K2 integral(e)``, ``e = y - y_d`` (Eq. 11), designed on
the augmented system of Eq. 14, which is stabilisable exactly when the rank condition of Eq. 15
holds: ``rank [[A, B], [C, 0]] = n + p``. :func:`rank_test` computes it per channel
(longitudinal: 6 = 4 + 2, lateral: 7 = 5 + 2).

Pole set (ERRATA "Controller"). The paper places every pole "at -10". scipy's YT algorithm
(behind ``control.place``) refuses a pole repeated more than rank(B) = 2 times, so we place a
documented cluster near -10, each value at most twice::

    longitudinal (6): -10, -10, -10.5, -10.5, -11, -11
    lateral      (7): -10, -10, -10.5, -10.5, -11, -11, -11.5

The spread (10 %) keeps the closed-loop time constants the paper's (about 0.1 s) while keeping
the YT problem well conditioned.

Discrete implementation. The autopilot runs at a fixed loop rate (default 100 Hz). We design
the discrete servo directly: the airframe is discretised with a zero-order hold (the actuator
holds u for one loop period), the integrator is the forward sum
``sigma[k+1] = sigma[k] + dt * e[k]``, and the continuous poles p map to z = exp(p dt), placed
on the discrete augmented system::

    [x; sigma][k+1] = [[Ad, 0], [dt C, I]] [x; sigma][k] + [Bd; 0] u[k]
    u[k] = -K1 x[k] - K2 sigma[k]

so the discrete loop's closed-loop eigenvalues are exactly exp(p dt) (reported by
:func:`servo_report`, together with the continuous Eq. 14 design for comparison and the
eigenvalues that the continuous gains would give if simply run at the loop rate).

Each placement's gain matrix is kept in the design cache (``link/design_cache.py``),
keyed by a hash of (A, B, poles) and the versions of python-control, scipy and numpy: a start
with a warm cache reads the very gains ``control.place`` returned and imports neither control
nor scipy (importing control alone costs about 1.6 s; each YT placement about 0.25 s). The
placed eigenvalues are checked on every call, cached or not.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from firmware_model.world.airframe import Airframe, LinearChannel, load_airframe, zoh
from link.design_cache import cached_arrays, library_versions, source_digest

LON_POLES = (-10.0, -10.0, -10.5, -10.5, -11.0, -11.0)
LAT_POLES = (-10.0, -10.0, -10.5, -10.5, -11.0, -11.0, -11.5)


@dataclass(frozen=True)
class ChannelServo:
    """A designed servo for one channel, ready to run at ``dt_s``."""

    channel: LinearChannel
    dt_s: float
    poles_s: np.ndarray  # continuous pole set (1/s)
    K1: np.ndarray  # (2, n) state feedback, discrete design
    K2: np.ndarray  # (2, 2) integral feedback, discrete design
    Ad: np.ndarray  # ZOH discretised airframe
    Bd: np.ndarray
    K1_continuous: np.ndarray  # Eq. 14 design, for the report
    K2_continuous: np.ndarray

    @property
    def closed_loop_z(self) -> np.ndarray:
        """Eigenvalues of the discrete closed loop (airframe + servo) at ``dt_s``."""
        return np.linalg.eigvals(_discrete_closed_loop(self, self.K1, self.K2))


@dataclass(frozen=True)
class ServoDesign:
    lon: ChannelServo
    lat: ChannelServo
    loop_rate_hz: float

    @property
    def dt_s(self) -> float:
        return 1.0 / self.loop_rate_hz


def rank_test(channel: LinearChannel) -> tuple[int, int]:
    """Eq. 15: returns (rank [[A, B], [C, 0]], n + p). The servo exists iff they are equal."""
    n = channel.A.shape[0]
    p = channel.C.shape[0]
    m = channel.B.shape[1]
    M = np.block([[channel.A, channel.B], [channel.C, np.zeros((p, m))]])
    return int(np.linalg.matrix_rank(M)), n + p


def _augmented_continuous(ch: LinearChannel) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 14: d/dt [xdot; e] = [[A, 0], [C, 0]] [xdot; e] + [B; 0] udot."""
    n, p, m = ch.A.shape[0], ch.C.shape[0], ch.B.shape[1]
    Aa = np.block([[ch.A, np.zeros((n, p))], [ch.C, np.zeros((p, p))]])
    Ba = np.vstack([ch.B, np.zeros((p, m))])
    return Aa, Ba


def _discrete_closed_loop(servo: ChannelServo, K1: np.ndarray, K2: np.ndarray) -> np.ndarray:
    ch = servo.channel
    p = ch.C.shape[0]
    dt = servo.dt_s
    top = np.hstack([servo.Ad - servo.Bd @ K1, -servo.Bd @ K2])
    bottom = np.hstack([dt * ch.C, np.eye(p)])
    return np.vstack([top, bottom])


def place(A: np.ndarray, B: np.ndarray, poles) -> np.ndarray:
    """``control.place``, quiet about YT's robustness-criterion iterations (not an error)."""
    import control

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Convergence was not reached")
        return np.asarray(control.place(A, B, poles))


def _place(A: np.ndarray, B: np.ndarray, poles) -> np.ndarray:
    """:func:`place`, from the design cache when it holds these (A, B, poles).

    The placed eigenvalues are checked either way: a miss of more than 1e-6 raises.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    poles_arr = np.asarray(poles)
    key = (A, B, poles_arr, library_versions("control", "scipy", "numpy"), source_digest(__name__))
    K = cached_arrays("place", key, lambda: {"K": place(A, B, poles)})["K"]
    got = np.sort_complex(np.linalg.eigvals(A - B @ K))
    want = np.sort_complex(np.asarray(poles, dtype=complex))
    if np.max(np.abs(got - want)) > 1e-6 * max(1.0, np.max(np.abs(want))):
        raise ValueError(f"pole placement missed: wanted {want}, got {got}")
    return K


def design_channel(ch: LinearChannel, poles_s, loop_rate_hz: float) -> ChannelServo:
    """Design K1, K2 for one channel at the given loop rate (see module docstring)."""
    rank, needed = rank_test(ch)
    if rank != needed:
        raise ValueError(
            f"{ch.name}: Eq. 15 rank test fails (rank {rank} != n + p = {needed}); "
            "no robust servo exists for these outputs"
        )
    poles_s = np.asarray(poles_s, dtype=float)
    n, p = ch.A.shape[0], ch.C.shape[0]
    if poles_s.shape != (n + p,):
        raise ValueError(f"{ch.name}: need {n + p} poles, got {poles_s.shape[0]}")
    if loop_rate_hz <= 0:
        raise ValueError(f"loop_rate_hz must be > 0; got {loop_rate_hz}")
    dt = 1.0 / loop_rate_hz

    Aa, Ba = _augmented_continuous(ch)
    Kc = _place(Aa, Ba, poles_s)

    Ad, Bd = zoh(ch.A, ch.B, dt)
    Ada = np.block([[Ad, np.zeros((n, p))], [dt * ch.C, np.eye(p)]])
    Bda = np.vstack([Bd, np.zeros((p, Bd.shape[1]))])
    Kd = _place(Ada, Bda, np.exp(poles_s * dt))
    return ChannelServo(
        channel=ch,
        dt_s=dt,
        poles_s=poles_s,
        K1=Kd[:, :n].copy(),
        K2=Kd[:, n:].copy(),
        Ad=Ad,
        Bd=Bd,
        K1_continuous=Kc[:, :n].copy(),
        K2_continuous=Kc[:, n:].copy(),
    )


def design_servo(loop_rate_hz: float = 100.0, airframe: Airframe | None = None) -> ServoDesign:
    """Both channels' servos for the paper's airframe at ``loop_rate_hz`` (memoised)."""
    return _design_cached(float(loop_rate_hz), airframe or load_airframe())


@lru_cache(maxsize=16)
def _design_cached(loop_rate_hz: float, af: Airframe) -> ServoDesign:
    return ServoDesign(
        lon=design_channel(af.lon, LON_POLES, loop_rate_hz),
        lat=design_channel(af.lat, LAT_POLES, loop_rate_hz),
        loop_rate_hz=float(loop_rate_hz),
    )


def servo_report(design: ServoDesign) -> dict:
    """Rank tests, pole sets, gains and discrete closed-loop eigenvalues, as plain data."""
    out: dict = {"loop_rate_hz": design.loop_rate_hz}
    for key, servo in (("longitudinal", design.lon), ("lateral", design.lat)):
        rank, needed = rank_test(servo.channel)
        z = servo.closed_loop_z
        z_emulated = np.linalg.eigvals(_discrete_closed_loop(servo, servo.K1_continuous, servo.K2_continuous))
        out[key] = {
            "rank_eq15": rank,
            "n_plus_p": needed,
            "poles_s": servo.poles_s.tolist(),
            "K1": servo.K1.tolist(),
            "K2": servo.K2.tolist(),
            "K1_continuous": servo.K1_continuous.tolist(),
            "K2_continuous": servo.K2_continuous.tolist(),
            "closed_loop_z": [[float(v.real), float(v.imag)] for v in sorted(z, key=abs)],
            "closed_loop_s_equiv": sorted(float(v.real) for v in np.log(z.astype(complex)) / servo.dt_s),
            "max_abs_z": float(np.max(np.abs(z))),
            "continuous_gains_at_loop_rate_max_abs_z": float(np.max(np.abs(z_emulated))),
        }
    return out


def main(argv: list[str] | None = None) -> int:
    """Print the servo design report: ``python -m firmware_model.firmware.servo_design [--rate HZ]``."""
    import argparse
    import json

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=100.0, help="autopilot loop rate, Hz (default 100)")
    args = ap.parse_args(argv)
    print(json.dumps(servo_report(design_servo(args.rate)), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
