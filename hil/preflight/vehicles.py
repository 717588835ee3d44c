"""Preflight question 1, the vehicles (Eqs. 9-16): rank tests, controllability and
observability (the matrices of python-control's ``ctrb``/``obsv``, built here the same way:
importing python-control costs about 1.6 s, the matrices microseconds), the discrete closed
loop, the estimator.

See ``hil/preflight_check.py`` for what applies per autopilot kind.
"""

from __future__ import annotations

import dataclasses
import math
import sys

import numpy as np

from firmware_model.firmware.estimator_fixed import INTERNAL_STATES, design_observer
from firmware_model.firmware.servo_design import design_servo, rank_test
from firmware_model.firmware.servo_stacked import stacked_fixed_servo, stacked_servo
from firmware_model.vehicle import AUTOPILOTS
from firmware_model.world.airframe import load_airframe
from hil.preflight.checks import AUTOPILOT_ANALYSIS, PROFILE_NOTES, Check


def ctrb(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``[B, AB, ..., A^(n-1) B]``, each block A times the previous (as ``control.ctrb``)."""
    A, B = np.atleast_2d(np.asarray(A, dtype=float)), np.asarray(B, dtype=float).reshape(len(A), -1)
    n, m = A.shape[0], B.shape[1]
    out = np.zeros((n, n * m))
    out[:, :m] = B
    for k in range(1, n):
        out[:, k * m : (k + 1) * m] = np.dot(A, out[:, (k - 1) * m : k * m])
    return out


def obsv(A: np.ndarray, C: np.ndarray) -> np.ndarray:
    """``[C; CA; ...; C A^(n-1)]``, each block the previous times A (as ``control.obsv``)."""
    A = np.atleast_2d(np.asarray(A, dtype=float))
    C = np.asarray(C, dtype=float).reshape(-1, len(A))
    n, p = A.shape[0], C.shape[0]
    out = np.zeros((n * p, n))
    out[:p, :] = C
    for k in range(1, n):
        out[k * p : (k + 1) * p, :] = np.dot(out[(k - 1) * p : k * p, :], A)
    return out


def _controllability_rank(A: np.ndarray, B: np.ndarray) -> int:
    """Rank of the controllability matrix (:func:`ctrb`)."""
    return int(np.linalg.matrix_rank(ctrb(A, B)))


def _observability_rank(A: np.ndarray, C: np.ndarray) -> int:
    """Rank of the observability matrix (:func:`obsv`)."""
    return int(np.linalg.matrix_rank(obsv(A, C)))


def _loop_figures(z: np.ndarray, dt_s: float) -> dict:
    r = float(np.max(np.abs(z)))
    return {"max_abs_z": r, "max_real_s_per_s": math.log(r) / dt_s if r > 0 else -math.inf, "stable": r < 1.0}


def _channel(servo) -> dict:
    ch = servo.channel
    n, p, m = ch.A.shape[0], ch.C.shape[0], ch.B.shape[1]
    rank, needed = rank_test(ch)
    Aa = np.block([[ch.A, np.zeros((n, p))], [ch.C, np.zeros((p, p))]])  # Eq. 14
    Ba = np.vstack([ch.B, np.zeros((p, m))])
    return {
        "states": n,
        "outputs": p,
        "rank_eq15": rank,
        "n_plus_p": needed,
        "controllability_rank_eq14": _controllability_rank(Aa, Ba),
        "observability_rank": _observability_rank(ch.A, ch.C),
        "poles_s": servo.poles_s.tolist(),
        **_loop_figures(servo.closed_loop_z, servo.dt_s),
    }


def _autopilot_summary(kind: str) -> str:
    """The first line of the autopilot's module docstring (the AUTOPILOTS table's class)."""
    doc = sys.modules[AUTOPILOTS[kind].__module__].__doc__ or ""
    return doc.strip().splitlines()[0] if doc.strip() else AUTOPILOTS[kind].__name__


def vehicle_analysis(fleet) -> tuple[dict, list[Check]]:
    """The servo (and estimator) analysis every vehicle of the fleet shares (one airframe, one
    avionics kind and loop rate per fleet, ``hil/fleet/``)."""
    kind, rate = fleet.avionics, fleet.loop_rate_hz
    gains, has_observer, applies = AUTOPILOT_ANALYSIS[kind]
    airframe = load_airframe()
    design = design_servo(rate, airframe)
    channels = {"longitudinal": _channel(design.lon), "lateral": _channel(design.lat)}
    if gains == "float":
        closed = {
            "gains": "float",
            **_loop_figures(
                np.concatenate([design.lon.closed_loop_z, design.lat.closed_loop_z]), design.dt_s
            ),
        }
    else:
        stacked = stacked_servo(design)
        fixed = stacked_fixed_servo(design, 1)
        K1 = fixed.K1q / 2.0 ** fixed.k1_frac[:, None]
        K2 = fixed.K2dtq / 2.0 ** fixed.k2_frac[:, None] / stacked.dt_s
        quantised = dataclasses.replace(stacked, K1=K1, K2=K2)
        closed = {
            "gains": "fixed-point",
            "max_gain_quantisation": float(
                max(np.max(np.abs(K1 - stacked.K1)), np.max(np.abs(K2 - stacked.K2)))
            ),
            **_loop_figures(quantised.closed_loop_z, design.dt_s),
        }
    observer = None
    if has_observer:
        ob = design_observer(design, airframe, fleet.gps.rate_hz)
        H = np.vstack([ob.H_gyro, ob.H_accel, ob.H_gps])
        radius = ob.closed_loop_radius()
        period = ob.period_ticks * ob.dt_s
        observer = {
            "states": len(INTERNAL_STATES),
            "state_names": list(INTERNAL_STATES),
            "measurements": "gyro p, q every tick; accelerometer theta, phi every "
            f"{ob.accel_decimation}th tick; GPS speed and course per fix",
            "observability_rank": _observability_rank(ob.Ad, H),
            "observability_rank_gyro_only": _observability_rank(ob.Ad, ob.H_gyro),
            "fix_period_s": period,
            "error_spectral_radius_per_fix": radius,
            "slowest_time_constant_s": -period / math.log(radius) if 0 < radius < 1 else None,
            "converges": radius < 1.0,
        }
    shared = {
        "avionics": kind,
        "loop_rate_hz": rate,
        "autopilot": _autopilot_summary(kind),
        "applies": applies,
        "servo": channels,
        "closed_loop": closed,
        "observer": observer,
    }
    names = ", ".join(v.name for v in fleet.vehicles)
    checks = []
    for key, ch in channels.items():
        checks.append(
            Check(
                f"vehicles {names}: servo Eq. 15 rank, {key}",
                ch["rank_eq15"],
                ch["n_plus_p"],
                "==",
                "",
                f"rank [[A, B], [C, 0]] must be n + p = {ch['states']} + {ch['outputs']}",
            )
        )
        checks.append(
            Check(
                f"vehicles {names}: Eq. 14 controllability rank, {key}",
                ch["controllability_rank_eq14"],
                ch["n_plus_p"],
                "==",
                "",
                "the augmented pair must be controllable for the poles to be placed",
            )
        )
    checks.append(
        Check(
            f"vehicles {names}: servo closed loop at {rate:g} Hz, max |z| ({closed['gains']} gains)",
            closed["max_abs_z"],
            1.0,
            "<",
            "",
            f"max Re s = {closed['max_real_s_per_s']:.2f} 1/s",
        )
    )
    if observer is not None:
        checks.append(
            Check(
                f"vehicles {names}: estimator observability rank",
                observer["observability_rank"],
                observer["states"],
                "==",
                "",
                observer["measurements"],
            )
        )
        checks.append(
            Check(
                f"vehicles {names}: estimator error, spectral radius per fix",
                observer["error_spectral_radius_per_fix"],
                1.0,
                "<",
                "",
                "the periodic Kalman gains' one-fix error transition must converge",
            )
        )
    vehicles = [
        {
            "name": v.name,
            "sysid": v.sysid,
            "command_profile": v.command_profile,
            "command_profile_note": PROFILE_NOTES.get(v.command_profile, ""),
            **shared,
        }
        for v in fleet.vehicles
    ]
    return {"shared": shared, "vehicles": vehicles}, checks
