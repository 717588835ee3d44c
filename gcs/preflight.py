"""Before flight: what the schedule's patterns will ask of the fleet.

The paper's cluster is physically tight (ERRATA "Scenario"): three vehicles at rho_d = 0 with
C_h = C_r = L_r = 2 settle on a triangle with sides of about 1.0 m, for 0.93 m-span aircraft
whose GPS is good to 2.6 m. A ground station should say so before flight. For every phase we
find the equilibrium the field alone would settle on (massless vehicles, ``r' = v - v_centre``,
integrated from the fleet's start offsets) and warn when its spacing is below the safety
distance: the wingspan plus the 95 % radius of two vehicles' relative position error
(``gcs.safety.safety_distance``).

The span and the position accuracy are the vehicles' own published facts
(``gcs.config.VehicleFacts``), never constants of the station: an emulated vehicle describes
itself (``firmware_model/description.py``), a real one is described in the fleet file.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs.config import StationConfig
from gcs.potential import velocity_field
from gcs.safety import safety_distance
from link.design_cache import cached_arrays, library_versions, source_digest


@dataclass(frozen=True)
class PhaseForecast:
    index: int
    start_s: float
    equilibrium_min_spacing_m: float
    warnings: tuple[str, ...]


def equilibrium(
    rel0: np.ndarray, pattern, dt_s: float = 0.05, steps: int = 2000, seed: int = 0
) -> np.ndarray:
    """Relax positions under the field (relative to the centre) to a stationary pattern."""
    rng = np.random.default_rng(seed)
    rel = np.asarray(rel0, dtype=float) + rng.normal(0.0, 1e-3, np.shape(rel0))  # break symmetry
    v_centre = pattern.centre_velocity_ned_mps
    for _ in range(steps):
        rel = rel + dt_s * (velocity_field(rel, pattern) - v_centre)
    return rel


# the modules whose code decides the field's equilibria (a part of the design cache's key)
FIELD_MODULES = (
    __name__,
    "gcs.potential",
    "gcs.potential.field",
    "gcs.potential.pattern",
    "gcs.potential.steering",
    "gcs.potential.repulsion",
)


def _equilibria(rel0: np.ndarray, patterns) -> np.ndarray:
    """(phases, n, 3): :func:`equilibrium` of each pattern in turn, each from the previous one's,
    the first from ``rel0``; kept in the design cache (``link/design_cache.py``): 2000 field
    evaluations per phase are most of a short flight's set-up."""

    def compute() -> dict[str, np.ndarray]:
        rel, out = rel0, []
        for pattern in patterns:
            rel = equilibrium(rel, pattern)
            out.append(rel)
        return {"rel": np.array(out).reshape(len(patterns), *np.shape(rel0))}

    key = (
        np.asarray(rel0, dtype=float),
        tuple(repr(p) for p in patterns),
        library_versions("numpy", "scipy"),
        source_digest(*FIELD_MODULES),
    )
    return cached_arrays("equilibria", key, compute)["rel"]


def forecast(config: StationConfig) -> list[PhaseForecast]:
    """The field's equilibrium spacing per phase, with a warning where it is unsafe."""
    sd = safety_distance(config.facts)
    span_m = sd.span_m
    rel0 = np.array([v.offset_m for v in config.vehicles], dtype=float)
    out = []
    for k, (ph, rel) in enumerate(
        zip(config.phases, _equilibria(rel0, [ph.pattern for ph in config.phases]))
    ):
        n = rel.shape[0]
        if n < 2:
            spacing = float("inf")
        else:
            d = np.linalg.norm(rel[:, None, :] - rel[None, :, :], axis=2)
            spacing = float(np.min(d[np.triu_indices(n, 1)]))
        warns = []
        if spacing < sd.safety_m:
            warns.append(
                f"phase {k} (from {ph.start_s:g} s, rho_d={ph.pattern.rho_d:g}): the field settles the vehicles "
                f"{spacing:.2f} m apart, below their {sd.safety_m:.2f} m safety distance ({sd.derivation()})"
                + (
                    f" and within {spacing / span_m:.1f} wingspans ({span_m:g} m)"
                    if spacing < 2 * span_m
                    else ""
                )
            )
        out.append(PhaseForecast(k, ph.start_s, spacing, tuple(warns)))
    return out


@dataclass(frozen=True)
class LoopMargin:
    """The guidance loop's stability margin at the link's delay and hold (``loop_margin``)."""

    stiffness_per_s: float  # C_h: the field's small-signal stiffness near rho_d
    delay_s: float  # the loop's pure delay: report age + command latency + hold / 2 (less what is predicted)
    lag_s: float  # the vehicle's own first-order lag (1 / its heading gain)
    crossover_rad_s: float
    phase_margin_deg: float
    max_stiffness_per_s: float  # the largest C_h with at least ``min_margin_deg``
    min_margin_deg: float

    @property
    def stable(self) -> bool:
        return self.phase_margin_deg > 0.0


def _phase_margin_rad(k: float, delay_s: float, lag_s: float) -> tuple[float, float]:
    """Crossover and phase margin of L(s) = k e^{-s delay} / (s (1 + s lag))."""
    # |L(jw)| = k / (w sqrt(1 + (w lag)^2)) = 1  ->  w^2 (1 + w^2 lag^2) = k^2
    if lag_s > 0:
        w2 = (-1.0 + np.sqrt(1.0 + 4.0 * lag_s**2 * k**2)) / (2.0 * lag_s**2)
        w = float(np.sqrt(w2))
    else:
        w = float(k)
    return w, float(np.pi / 2 - w * delay_s - np.arctan(w * lag_s))


def _phase_margin_response(k: float, delay_s: float, response) -> tuple[float, float]:
    """Crossover and phase margin of L(s) = k e^{-s delay} H(s) / s for a heading response
    ``H(jw)`` given as a function (``gcs.heading_id.HeadingResponse``), evaluated on a log grid:
    the crossover is the highest frequency where |L| falls through 1 (H may peak above 1), the
    margin the smallest over every such crossing, the phase unwrapped from H(0) = 1."""
    w = _W_GRID
    h = response(w)
    mag = k * np.abs(h) / w
    phase = -np.pi / 2 - w * delay_s + np.unwrap(np.angle(h))
    above = mag >= 1.0
    cross = np.nonzero(above[:-1] & ~above[1:])[0]
    if cross.size == 0:
        return float(w[0]), float(np.pi + phase[0])
    margins = []
    for i in cross:  # interpolate each crossing in log |L| over log w
        f = np.log(mag[i]) / (np.log(mag[i]) - np.log(mag[i + 1]))
        wc = float(np.exp(np.log(w[i]) + f * (np.log(w[i + 1]) - np.log(w[i]))))
        margins.append((np.pi + phase[i] + f * (phase[i + 1] - phase[i]), wc))
    pm, wc = min(margins)
    return wc, float(pm)


_W_GRID = np.logspace(-4, 3, 4000)


def loop_margin(
    stiffness_per_s: float,
    report_age_s: float,
    command_latency_s: float,
    hold_s: float,
    heading_gain_per_s: float,
    predicted_s: float = 0.0,
    min_margin_deg: float = 30.0,
    heading_response=None,
) -> LoopMargin:
    """Phase margin of the formation's position loop at the link's delay and hold.

    Near its target the field is a proportional law: the desired velocity relative to the centre
    is ``-C_h`` times the position error (C_h in s^-1, ``gcs.potential`` Eq. 6: slope C_h near
    rho_d; the same C_h bounds the radial speed, in m/s). The loop the station closes is then
    ``L(s) = C_h e^{-s tau} / (s (1 + s / k))``: the kinematic integrator, the vehicle's heading
    (or speed) response with its gain k (``VehicleFacts.heading_gain_per_s``), and a pure delay
    ``tau`` = the report's age at use + the command's latency + half the hold (a zero-order hold
    of period T delays by T/2), less what the station predicts away (``predicted_s``: the
    link law predicts over all of it, leaving its model's error). Returns the crossover, the
    phase margin and the largest stiffness that keeps ``min_margin_deg``.

    Measured against it (tools/paper_radio_seeds.py, ideal avionics, paper law, 1 Hz radio):
    C_h = 2 and 1 have no margin and the fleet does not settle; C_h = 0.5 has about 34 deg and it
    settles (docs/results/paper-radio.md).

    ``heading_response``: a heading response identified from a flight log
    (``gcs.heading_id.HeadingResponse``: the station's heading loop closed around the vehicle's
    identified roll lag and delay) used in place of the first-order ``1 / (1 + s / k)``; the
    loop is then ``L(s) = C_h e^{-s tau} H(s) / s``, evaluated numerically
    (:func:`_phase_margin_response`), and ``lag_s`` is the identified roll lag.
    """
    for name, v in (("stiffness_per_s", stiffness_per_s), ("heading_gain_per_s", heading_gain_per_s)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a finite number > 0; got {v!r}")
    for name, v in (
        ("report_age_s", report_age_s),
        ("command_latency_s", command_latency_s),
        ("hold_s", hold_s),
        ("predicted_s", predicted_s),
    ):
        if not (np.isfinite(v) and v >= 0):
            raise ValueError(f"{name} must be a finite number >= 0; got {v!r}")
    delay = max(report_age_s + command_latency_s + 0.5 * hold_s - predicted_s, 0.0)
    if heading_response is None:
        lag = 1.0 / heading_gain_per_s

        def margin_at(k: float) -> tuple[float, float]:
            return _phase_margin_rad(k, delay, lag)
    else:
        lag = float(heading_response.lag_s)

        def margin_at(k: float) -> tuple[float, float]:
            return _phase_margin_response(k, delay, heading_response)

    w, pm = margin_at(stiffness_per_s)
    target = np.radians(min_margin_deg)
    lo, hi = 1e-4, 100.0
    for _ in range(80):  # the margin falls monotonically with k
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if margin_at(mid)[1] >= target else (lo, mid)
    return LoopMargin(
        float(stiffness_per_s),
        float(delay),
        float(lag),
        w,
        float(np.degrees(pm)),
        float(lo),
        float(min_margin_deg),
    )
