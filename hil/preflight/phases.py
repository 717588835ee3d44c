"""Preflight questions 2 and 3, per phase: the field's stationary sets (Eqs. 1-8,
``gcs.field_analysis``) and the equilibrium's spacing against the safety distance.
"""

from __future__ import annotations

import math

import numpy as np

from gcs.field_analysis import analyse_pattern
from gcs.potential import pattern_rho
from gcs.preflight import equilibrium
from gcs.safety import safety_distance
from hil.preflight.checks import Check


def safety_distance_m(facts) -> tuple[float, float, float]:
    """(safety, wingspan, relative error): the largest span + the 95 % radius of the worst
    pair's relative position error (``gcs.safety.safety_distance``: a bound, not a CEP)."""
    sd = safety_distance(facts)
    return sd.safety_m, sd.span_m, sd.relative_m


def phase_analysis(fleet, config) -> tuple[list[dict], list[Check]]:
    sd = safety_distance(config.facts)
    safety, span, relative = sd.safety_m, sd.span_m, sd.relative_m
    rel = np.array([v.offset_m for v in config.vehicles], dtype=float)
    ends = [ph.start_s for ph in config.phases[1:]] + [config.duration_s]
    phases, checks = [], []
    for k, (ph, end) in enumerate(zip(config.phases, ends)):
        p = ph.pattern
        a = analyse_pattern(p)
        rel = equilibrium(rel, p, seed=fleet.seed)
        n = rel.shape[0]
        if n >= 2:
            d = np.linalg.norm(rel[:, None, :] - rel[None, :, :], axis=2)
            spacing = float(np.min(d[np.triu_indices(n, 1)]))
        else:
            spacing = math.inf
        field = {
            "mu_star": a.mu_star,
            "mu_fold": a.mu_fold,
            "mu_margin": a.mu_margin,
            "regime": a.regime,
            "regime_text": a.describe_regime(),
            "curvature_at_rho_d": a.curvature_at_rho_d,
            "stiffness_per_s": a.stiffness_per_s,
            "flat": a.flat,
            "stationary_sets": [
                {
                    "rho_m": s.rho,
                    "kind": s.kind,
                    "shape": s.shape,
                    "curvature": s.curvature,
                    "stiffness_per_s": s.stiffness_per_s,
                    "extruded": s.extruded,
                    "text": s.describe(),
                }
                for s in a.sets
            ],
        }
        phases.append(
            {
                "index": k,
                "start_s": ph.start_s,
                "end_s": end,
                "pattern": {
                    "mu": p.mu,
                    "rho_d": p.rho_d,
                    "T": list(p.T),
                    "euler_deg": list(p.euler_deg),
                    "C_h": p.C_h,
                    "C_e": p.C_e,
                    "L_e": p.L_e,
                    "C_r": p.C_r,
                    "L_r": p.L_r,
                    "plane_hold": p.plane_hold,
                },
                "field": field,
                "equilibrium": {
                    "min_spacing_m": spacing,
                    "rho_m": pattern_rho(rel, p).tolist(),
                    "safety_distance_m": safety,
                    "wingspan_m": span,
                    "gps_relative_m": relative,  # 95 % radius of two vehicles' relative error
                    "relative_sigma_ned_m": list(sd.relative_sigma_ned_m),
                    "safety_derivation": sd.derivation(),
                    "safe": spacing >= safety,
                },
            }
        )
        checks.append(
            Check(
                f"phase {k} (rho_d {p.rho_d:g} m): field has a stable pattern",
                len(a.minima),
                1,
                ">=",
                "sets",
                a.describe_regime(),
            )
        )
        if n >= 2:  # one vehicle has no spacing to keep
            checks.append(
                Check(
                    f"phase {k} (rho_d {p.rho_d:g} m): equilibrium spacing >= safety distance",
                    spacing,
                    safety,
                    ">=",
                    "m",
                    f"wingspan {span:g} m + 95 % radius of two vehicles' relative position error {relative:.2f} m",
                )
            )
    return phases, checks
