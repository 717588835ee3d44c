"""Before flight: what the schedule's patterns will ask of the fleet.

The paper's cluster is physically tight (ERRATA "Scenario"): three vehicles at rho_d = 0 with
C_h = C_r = L_r = 2 settle on a triangle with sides of about 1.0 m, for 0.93 m-span aircraft
whose GPS is good to 2.6 m. A ground station should say so before flight. For every phase we
find the equilibrium the field alone would settle on (massless vehicles, ``r' = v - v_centre``,
integrated from the fleet's start offsets) and warn when its spacing is below the vehicles'
stated position accuracy or their wingspan.

The span and the position accuracy are the vehicles' own published facts
(``gcs.config.VehicleFacts``), never constants of the station: an emulated vehicle describes
itself (``firmware_model/description.py``), a real one is described in the fleet file.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs.config import StationConfig
from gcs.potential import velocity_field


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
    v_centre = pattern.centre_velocity_ned_mps
    for _ in range(steps):
        rel = rel + dt_s * (velocity_field(rel, pattern) - v_centre)
    return rel


def forecast(config: StationConfig) -> list[PhaseForecast]:
    """The field's equilibrium spacing per phase, with a warning where it is unsafe."""
    accuracy_m = max(f.gps_accuracy_m for f in config.facts)
    span_m = max(f.wingspan_m for f in config.facts)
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
        if spacing < accuracy_m:
            warns.append(
                f"phase {k} (from {ph.start_s:g} s, rho_d={ph.pattern.rho_d:g}): the field settles the vehicles "
                f"{spacing:.2f} m apart, below their stated {accuracy_m:g} m position accuracy"
                + (f" and within {spacing / span_m:.1f} wingspans ({span_m:g} m)" if spacing < 2 * span_m else "")
            )
        out.append(PhaseForecast(k, ph.start_s, spacing, tuple(warns)))
    return out
