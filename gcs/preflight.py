"""Before flight: what the schedule's patterns will ask of the fleet.

The paper's cluster is physically tight (ERRATA "Scenario"): three vehicles at rho_d = 0 with
C_h = C_r = L_r = 2 settle on a triangle with sides of about 1.0 m, for 0.93 m-span aircraft
whose GPS is good to 2.6 m. A ground station should say so before flight. For every phase we
find the equilibrium the field alone would settle on (massless vehicles, ``r' = v - v_centre``,
integrated from the fleet's start offsets) and warn when its spacing is below the position
accuracy or the wingspan.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hil.fleet_file import FleetConfig
from gcs.potential import velocity_field

GPS_ACCURACY_M = 2.6  # EB-85A, paper Table 6
WINGSPAN_M = 0.93  # Savanna, paper Table 7


@dataclass(frozen=True)
class PhaseForecast:
    index: int
    start_s: float
    equilibrium_min_spacing_m: float
    warnings: tuple[str, ...]


def equilibrium(rel0: np.ndarray, pattern, dt_s: float = 0.05, steps: int = 2000, seed: int = 0) -> np.ndarray:
    """Relax positions under the field (relative to the centre) to a stationary pattern."""
    rng = np.random.default_rng(seed)
    rel = np.asarray(rel0, dtype=float) + rng.normal(0.0, 1e-3, np.shape(rel0))  # break symmetry
    chi = np.deg2rad(pattern.course_deg)
    v_centre = pattern.speed_mps * np.array([np.cos(chi), np.sin(chi), 0.0])
    for _ in range(steps):
        rel = rel + dt_s * (velocity_field(rel, pattern) - v_centre)
    return rel


def forecast(config: FleetConfig) -> list[PhaseForecast]:
    rel = np.array([v.offset_m for v in config.vehicles], dtype=float)
    out = []
    for k, ph in enumerate(config.phases):
        rel = equilibrium(rel, ph.pattern)
        n = rel.shape[0]
        if n < 2:
            spacing = float("inf")
        else:
            d = np.linalg.norm(rel[:, None, :] - rel[None, :, :], axis=2)
            spacing = float(np.min(d[np.triu_indices(n, 1)]))
        warns = []
        if spacing < GPS_ACCURACY_M:
            warns.append(
                f"phase {k} (from {ph.start_s:g} s, rho_d={ph.pattern.rho_d:g}): the field settles the vehicles "
                f"{spacing:.2f} m apart, below the EB-85A's {GPS_ACCURACY_M} m position accuracy"
                + (f" and within {spacing / WINGSPAN_M:.1f} wingspans ({WINGSPAN_M} m)" if spacing < 2 * WINGSPAN_M else "")
            )
        out.append(PhaseForecast(k, ph.start_s, spacing, tuple(warns)))
    return out
