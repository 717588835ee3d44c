"""``gcs check``: the preflight that flies nothing, from the servo to the guidance loop's stiffness.

For one validated fleet file (:func:`run_preflight`) it answers five questions, each with the
module that owns the answer, and returns one JSON-ready document whose ``checks`` say pass or
fail (:func:`format_report` is its human table):

1. **Vehicles** (Eqs. 9-16, ``firmware_model.firmware.servo_design``): per channel the Eq. 15 rank test
   ``rank [[A, B], [C, 0]] = n + p``, the controllability rank of the Eq. 14 augmented pair,
   the observability rank of ``(A, C)`` (information: the servo feeds back the whole state),
   and the discrete closed loop at the loop rate (largest |z|, its ``max Re s = ln|z| / dt``).
   What applies depends on the autopilot kind (``firmware_model.vehicle.AUTOPILOTS``,
   :data:`AUTOPILOT_ANALYSIS`): "ideal" runs the float gains on truth; "fixed-servo" the
   SH7145F's quantised gains (``servo_fixed``'s per-row Q formats) on truth, so its closed loop
   is computed with those; "emulated" adds the fixed-point estimator, whose observability rank
   over its measurement schedule (gyro every tick, accelerometer attitude every 5th, GPS speed
   and course per fix) and the spectral radius of its one-fix error transition are checked
   too (the closed loop is servo and observer together by the separation principle of their
   linear parts; sensor and PWM quantisation are outside this linear analysis).
2. **Field per phase** (Eqs. 1-8, ``gcs.field_analysis``): the stationary sets of the phase's
   pattern for one vehicle, mu* (and the subcritical fold), the regime; the check is that the
   field has a stable (minimum) set.
3. **Spacing per phase** (``gcs.preflight.equilibrium``, chained from the start offsets as
   ``gcs.preflight.forecast`` does, symmetry broken with the fleet's seed): the equilibrium's
   smallest spacing against the safety distance, the largest wingspan plus the largest GPS
   relative error of the fleet's ``VehicleFacts`` (``firmware_model/description.py``: 0.93 m and
   the EB-85A's own part, 0.54 m CEP with the default common/own split, 2.6 m when
   ``[gps] common_fraction = 0``).
4. **Link budget** (``link.budget.compute`` on the fleet's ``[link]`` keys at its guidance
   rate, as ``link-emu budget --fleet`` does): channel utilisation against the budget's
   ``max_utilisation`` (its verdict FITS). It applies only with ``[link] mode = "radio"``;
   otherwise the figures over the fleet's radio are shown for information.
5. **Guidance loop** (``gcs.preflight.loop_margin``): phase margin and crossover at the link's
   delay and hold, and the largest stiffness with 30 deg of margin, against the stiffest phase
   (``FieldAnalysis.stiffness_per_s``: C_h at mu = 0).

Where the loop's numbers come from (:func:`loop_delays`):

- **hold** = 1 / ``[guidance] rate_hz``: each command is held for one guidance period;
- **command latency**: 0 with ``[link] mode`` "direct" (setpoints handed over in the event
  that computes them, ``hil/lockstep/links.py``) and "mavlink" (``link.ideal.IdealLink``: zero
  delay); with "radio" the budget's fixed latency of SET_ATTITUDE_TARGET, the frame last in the
  ground's guidance burst (``link.budget.latency_table``: UART in, flush gap, carrier sense,
  air time, UART out; 0.490 s for the paper's MU-2 at 1 Hz). Its M/G/1 queueing term is left
  out: the lockstep's vehicles report in slots after the ground's burst, which then finds the
  channel free (measured p50 0.475 s);
- **report age**, per vehicle, from the report's time of validity to the guidance update that
  uses it: 0 for ``position_source = "truth"`` over the direct link; otherwise the report is a
  GPS-rate position (the ideal fixes of truth, or the emulated firmware's navigation filter,
  both refreshed once per fix, ``gps.rate_hz`` = 5 Hz, paper Table 6), which is on average half
  a fix period old when sent, plus the wait from sending to use. The vehicles send when the
  lockstep link makes them (``hil.compose.report_schedule``: "slotted" after the ground's burst
  when the position rate is the guidance rate over the radio, laid out from the budget's
  channel times, ``link.stream_phases``; "staggered" otherwise; one report per fix when no rate
  is set), each report arrives the budget's GLOBAL_POSITION_INT downlink latency later (0
  without a radio), and the station uses the latest arrived one at its next update
  (:func:`report_ages_s`). For the paper's MU-2 at 1 Hz: 0.69, 0.53 and 0.36 s, mean 0.53 s
  (``gcs --fleet examples/paper.toml --lockstep`` measures 0.70, 0.50 and 0.33 s, mean 0.51 s,
  ``summary.json`` link.per_vehicle.*.report_age_at_use_s). The loop is evaluated at the
  fleet's mean report age; the vehicle with the oldest reports is shown beside it;
- **heading gain**: the smallest ``VehicleFacts.heading_gain_per_s`` (the slowest vehicle).

Prediction. ``[guidance] law = "link"`` predicts each vehicle over its report age, the
configured ``command_latency_s`` and half the hold (``gcs/predictor.py``). That span is
reported (``prediction_span_s``, and the margin an exact prediction would give), but not
credited in the check: flown on examples/paper-radio.toml (link law, ideal avionics, seeds 1-2,
``tools/paper_radio_seeds.py --set formation.C_h=...``), C_h = 2 gave a minimum separation of
0.02 m with 66 % of ticks saturated and C_h = 1 left the 20 m ring 4.9 m off shape with 49 %
saturated, the paper law's fate at those stiffnesses; at C_h = 0.5 the two laws do alike
(README). The look-ahead of the paper law (``lead_s``, phase lead) is not in the loop model
either, which is conservative.

Sans-IO: nothing here reads a clock or prints; the command line is ``hil/cli/gcs_check.py``.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass

import numpy as np

from firmware_model.firmware.estimator_fixed import INTERNAL_STATES, design_observer
from firmware_model.firmware.servo_design import design_servo, rank_test
from firmware_model.firmware.servo_stacked import stacked_fixed_servo, stacked_servo
from firmware_model.vehicle import AUTOPILOTS
from firmware_model.world.airframe import load_airframe
from gcs.field_analysis import analyse_pattern
from gcs.potential import pattern_rho
from gcs.preflight import equilibrium, loop_margin
from hil.compose import report_schedule, station_config
from hil.summary import jsonable
from link import budget as bud
from link.text_table import text_table

__all__ = [
    "AUTOPILOT_ANALYSIS",
    "PROFILE_NOTES",
    "MIN_MARGIN_DEG",
    "Check",
    "LoopDelays",
    "loop_delays",
    "report_ages_s",
    "run_preflight",
    "format_report",
]

MIN_MARGIN_DEG = 30.0  # the loop's design margin (gcs.preflight.loop_margin's default)
REPORT_AGE_UPDATES = 1000  # guidance updates over which each vehicle's report age is averaged

#: ``avionics`` kind -> (the servo gains it runs, whether an estimator feeds the servo, what applies)
AUTOPILOT_ANALYSIS = {
    "ideal": (
        "float",
        False,
        "truth-fed float servo: the rank tests and the discrete design's eigenvalues apply as they are; "
        "no estimator (state feedback on truth)",
    ),
    "fixed-servo": (
        "fixed-point",
        False,
        "truth-fed fixed-point servo: the rank tests apply; the closed loop is computed with the "
        "SH7145F's quantised gains (PWM quantisation is outside the linear analysis); no estimator",
    ),
    "emulated": (
        "fixed-point",
        True,
        "SH7145F avionics: the rank tests apply; the closed loop with the quantised gains, and the "
        "estimator's observability and convergence (servo and observer by separation of their "
        "linear parts; sensor quantisation is outside the linear analysis)",
    ),
}


#: command profile (``link.wire.COMMAND_PROFILES``) -> what it changes for the loop analysis
PROFILE_NOTES = {
    "paper": "",
    "ardupilot": "flies the commanded roll and pitch: its heading loop is the station's, closed through the link "
    "at the guidance rate, which the loop model (the vehicle's own heading gain as its lag) does not "
    "include",
}


@dataclass(frozen=True)
class Check:
    """One pass/fail line: ``value`` against ``threshold`` by ``relation``."""

    name: str
    value: float | int | None
    threshold: float | int | None
    relation: str  # how value must compare with threshold: "==", "<", "<=", ">="
    unit: str
    detail: str

    @property
    def passed(self) -> bool:
        v, t = self.value, self.threshold
        if v is None or t is None:
            return False
        return {"==": v == t, "<": v < t, "<=": v <= t, ">=": v >= t}[self.relation]

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "value": self.value,
            "threshold": self.threshold,
            "pass": self.passed,
            "relation": self.relation,
            "unit": self.unit,
            "detail": self.detail,
        }


# -- 1. vehicles -------------------------------------------------------------------------------------
def _controllability_rank(A: np.ndarray, B: np.ndarray) -> int:
    """Rank of ``[B, AB, ..., A^(n-1) B]`` (python-control's ``ctrb``)."""
    import control  # here, not at the top: importing python-control takes about 1.6 s

    return int(np.linalg.matrix_rank(control.ctrb(A, B)))


def _observability_rank(A: np.ndarray, C: np.ndarray) -> int:
    """Rank of ``[C; CA; ...; C A^(n-1)]`` (python-control's ``obsv``)."""
    import control  # here, not at the top: importing python-control takes about 1.6 s

    return int(np.linalg.matrix_rank(control.obsv(A, C)))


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


# -- 2 and 3. phases -----------------------------------------------------------------------------------
def safety_distance_m(facts) -> tuple[float, float, float]:
    """(safety, wingspan, GPS relative error): the largest span + the largest relative error."""
    span = max(f.wingspan_m for f in facts)
    relative = max(f.gps_relative_m for f in facts)
    return span + relative, span, relative


def phase_analysis(fleet, config) -> tuple[list[dict], list[Check]]:
    safety, span, relative = safety_distance_m(config.facts)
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
                    "gps_relative_m": relative,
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
                    f"wingspan {span:g} m + GPS relative error {relative:.2f} m",
                )
            )
    return phases, checks


# -- 4. link budget ------------------------------------------------------------------------------------
def budget_config(fleet) -> bud.BudgetConfig:
    """The budget of the fleet's ``[link]`` keys at the fleet's guidance rate (built with it)."""
    return fleet.link.budget


def link_analysis(fleet) -> tuple[dict, list[Check], bud.BudgetReport]:
    cfg = budget_config(fleet)
    rep = bud.compute(cfg)
    applies = fleet.link.mode == "radio"
    doc = {
        "mode": fleet.link.mode,
        "applies": applies,
        "reason": "the station's guidance and the reports share the radio channel"
        if applies
        else f"[link] mode = {fleet.link.mode!r}: no radio between station and vehicles; the figures are "
        "what these rates would cost over the fleet's radio",
        "air_bps": cfg.radio.air_bps,
        "uart_baud": cfg.radio.uart_baud,
        "n_vehicles": cfg.n_vehicles,
        "guidance_rate_hz": cfg.guidance_rate_hz,
        "utilisation": rep.utilisation,
        "utilisation_zero_overhead": rep.utilisation_zero_overhead,
        "max_utilisation": cfg.max_utilisation,
        "headroom": rep.headroom,
        "verdict": rep.verdict,
        "max_rate_hz": rep.max_rate_hz,
        "max_rate_design_hz": rep.max_rate_design_hz,
        "latency_s": rep.latency,
    }
    checks = []
    if applies:
        checks.append(
            Check(
                "link budget: channel utilisation within the design limit",
                rep.utilisation,
                cfg.max_utilisation,
                "<=",
                "",
                f"verdict {rep.verdict}; {cfg.n_vehicles} vehicles at "
                f"{cfg.guidance_rate_hz:g} Hz, {cfg.radio.air_bps:g} bps",
            )
        )
    return doc, checks, rep


# -- 5. guidance loop ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class LoopDelays:
    """The guidance loop's delay inputs (module docstring, "Where the loop's numbers come from")."""

    hold_s: float
    command_latency_s: float
    command_latency_source: str
    report_age_s: dict[str, float]  # per vehicle name
    report_age_source: str
    send_phases_s: list[float] | None  # the vehicles' report stream phases, when rate-driven

    @property
    def mean_report_age_s(self) -> float:
        return float(np.mean(list(self.report_age_s.values())))


def report_ages_s(
    send_phases_s,
    report_period_s: float,
    latency_s: float,
    guidance_period_s: float,
    age_at_send_s: float,
    updates: int = REPORT_AGE_UPDATES,
) -> np.ndarray:
    """Mean age at use of each vehicle's reports: sent at ``phase + k period``, arriving
    ``latency_s`` later, the station taking the latest arrived one at each update ``j P``
    (deliveries before guidance at equal times, as in the lockstep), plus ``age_at_send_s``."""
    phases = np.asarray(send_phases_s, dtype=float)
    start = int(math.ceil((phases.max() + latency_s + report_period_s) / guidance_period_s)) + 1
    t = (start + np.arange(updates)) * guidance_period_s
    ages = np.empty(phases.size)
    for i, phase in enumerate(phases):
        k = np.floor((t - latency_s - phase) / report_period_s + 1e-9)  # the latest arrived send
        ages[i] = float(np.mean(t - (phase + k * report_period_s))) + age_at_send_s
    return ages


def loop_delays(fleet, budget_report: bud.BudgetReport | None = None) -> LoopDelays:
    """Hold, command latency and report ages of the fleet's guidance loop (module docstring)."""
    names = [v.name for v in fleet.vehicles]
    n = len(names)
    mode = fleet.link.mode
    hold = 1.0 / fleet.guidance_rate_hz
    fix_period = 1.0 / fleet.gps.rate_hz
    radio = mode == "radio"
    rep = (
        budget_report if budget_report is not None else (bud.compute(budget_config(fleet)) if radio else None)
    )
    if radio:
        latency = rep.latency["SET_ATTITUDE_TARGET up"]["fixed_s"]
        latency_source = (
            "link budget: SET_ATTITUDE_TARGET's fixed latency, last frame of the ground's burst "
            "(UART, flush gap, carrier sense, air time; no queueing in the slotted schedule)"
        )
        down = rep.latency.get("GLOBAL_POSITION_INT down", {}).get("fixed_s", 0.0)
    else:
        latency = 0.0
        latency_source = f"[link] mode {mode!r}: setpoints delivered without delay"
        down = 0.0
    phases = None
    if mode == "direct" and fleet.position_source == "truth":
        ages = np.zeros(n)
        age_source = "direct link, position_source truth: the station reads truth at each update"
    elif mode == "direct":
        ages = np.full(n, 0.5 * fix_period)
        age_source = f"direct link, position_source gps: the latest {fleet.gps.rate_hz:g} Hz fix, half a fix period old"
    elif fleet.link.position_rate_hz is None:
        ages = np.full(n, 0.5 * fix_period + down)
        age_source = (
            f"one GLOBAL_POSITION_INT per {fleet.gps.rate_hz:g} Hz fix: half a fix period old, plus "
            f"{down:.3f} s downlink"
        )
    else:
        rate = fleet.link.position_rate_hz
        period = 1.0 / rate
        sched = report_schedule(fleet, radio)  # the lockstep link's own schedule ("slotted")
        phases = list(sched.phases_s)
        ages = report_ages_s(phases, period, down, hold, 0.5 * fix_period)
        schedule = "slotted after the ground's burst" if sched.slotted else "staggered"
        age_source = (
            f"GLOBAL_POSITION_INT at {rate:g} Hz, {schedule}; the fix it carries half a "
            f"{fleet.gps.rate_hz:g} Hz period old; {down:.3f} s downlink (link budget); used at the "
            f"next {fleet.guidance_rate_hz:g} Hz update"
        )
    return LoopDelays(
        hold,
        float(latency),
        latency_source,
        dict(zip(names, (float(a) for a in ages))),
        age_source,
        None if phases is None else [float(x) for x in phases],
    )


def _margin_doc(m) -> dict:
    return {
        "delay_s": m.delay_s,
        "crossover_rad_s": m.crossover_rad_s,
        "phase_margin_deg": m.phase_margin_deg,
        "max_stiffness_per_s": m.max_stiffness_per_s,
        "stable": m.stable,
    }


def loop_analysis(fleet, config, phases: list[dict], delays: LoopDelays) -> tuple[dict, list[Check]]:
    gain = min(f.heading_gain_per_s for f in config.facts)
    g = fleet.guidance
    age = delays.mean_report_age_s
    span = None
    if g.law == "link":
        span = age + g.command_latency_s + 0.5 * delays.hold_s
    stiff = [
        (ph["index"], ph["field"]["stiffness_per_s"])
        for ph in phases
        if ph["field"]["stiffness_per_s"] is not None and ph["field"]["stiffness_per_s"] > 0
    ]

    def margin(k: float, report_age: float, predicted: float = 0.0):
        return loop_margin(
            k,
            report_age,
            delays.command_latency_s,
            delays.hold_s,
            gain,
            predicted_s=predicted,
            min_margin_deg=MIN_MARGIN_DEG,
        )

    doc = {
        "law": g.law,
        "guidance_rate_hz": fleet.guidance_rate_hz,
        "hold_s": delays.hold_s,
        "command_latency_s": delays.command_latency_s,
        "command_latency_source": delays.command_latency_source,
        "report_age_s": age,
        "report_age_per_vehicle_s": delays.report_age_s,
        "report_age_source": delays.report_age_source,
        "report_send_phases_s": delays.send_phases_s,
        "heading_gain_per_s": gain,
        "lag_s": 1.0 / gain,
        "predicted_s": 0.0,
        "prediction_span_s": span,
        "configured_command_latency_s": g.command_latency_s,
        "min_margin_deg": MIN_MARGIN_DEG,
    }
    checks = []
    if not stiff:
        doc.update(
            stiffness_per_s=None,
            stiffest_phase=None,
            delay_s=None,
            crossover_rad_s=None,
            phase_margin_deg=None,
            max_stiffness_per_s=None,
            stable=None,
            worst_vehicle=None,
            if_prediction_exact=None,
        )
        checks.append(
            Check(
                "guidance loop: a phase with a stiffness to close the loop on",
                None,
                None,
                ">=",
                "1/s",
                "no phase's field has a minimum with positive stiffness",
            )
        )
        return doc, checks
    k_phase, k = max(stiff, key=lambda x: x[1])
    m = margin(k, age)
    worst_name = max(delays.report_age_s, key=delays.report_age_s.get)
    worst = margin(k, delays.report_age_s[worst_name])
    exact = margin(k, age, span) if span is not None else None
    doc.update(
        stiffness_per_s=k,
        stiffest_phase=k_phase,
        **_margin_doc(m),
        worst_vehicle={
            "name": worst_name,
            "report_age_s": delays.report_age_s[worst_name],
            **_margin_doc(worst),
        },
        if_prediction_exact=None if exact is None else _margin_doc(exact),
    )
    for ph in phases:
        s = ph["field"]["stiffness_per_s"]
        ph["loop"] = None if s is None or s <= 0 else {"stiffness_per_s": s, **_margin_doc(margin(s, age))}
    checks.append(
        Check(
            f"guidance loop: stiffest phase's stiffness <= largest with {MIN_MARGIN_DEG:g} deg margin",
            k,
            m.max_stiffness_per_s,
            "<=",
            "1/s",
            f"phase {k_phase}: margin {m.phase_margin_deg:+.1f} deg at {m.crossover_rad_s:.3f} rad/s, "
            f"delay {m.delay_s:.3f} s, lag {m.lag_s:.2f} s",
        )
    )
    return doc, checks


# -- the document ------------------------------------------------------------------------------------
def run_preflight(fleet) -> dict:
    """Every check of the module docstring for a validated ``hil.fleet.FleetConfig``: one
    JSON-ready document ``{"fleet", "pass", "checks", "vehicles", "phases", "link", "loop"}``."""
    config = station_config(fleet)
    vehicles, c1 = vehicle_analysis(fleet)
    phases, c23 = phase_analysis(fleet, config)
    link, c4, rep = link_analysis(fleet)
    delays = loop_delays(fleet, rep)
    loop, c5 = loop_analysis(fleet, config, phases, delays)
    checks = [c.to_dict() for c in (*c1, *c23, *c4, *c5)]
    doc = {
        "fleet": {
            "name": fleet.name,
            "source": fleet.source,
            "seed": fleet.seed,
            "vehicles": len(fleet.vehicles),
            "avionics": fleet.avionics,
            "loop_rate_hz": fleet.loop_rate_hz,
            "guidance_rate_hz": fleet.guidance_rate_hz,
            "law": fleet.guidance.law,
            "position_source": fleet.position_source,
            "link_mode": fleet.link.mode,
            "duration_s": fleet.duration_s,
        },
        "pass": all(c["pass"] for c in checks),
        "checks": checks,
        "vehicles": vehicles["vehicles"],
        "phases": phases,
        "link": link,
        "loop": loop,
    }
    return jsonable(doc)


# -- the human table -----------------------------------------------------------------------------------
def _num(x, fmt: str = ".3g", none: str = "-") -> str:
    return none if x is None else format(x, fmt)


def format_report(doc: dict) -> str:
    """The document of :func:`run_preflight` as readable text, its tables laid out by rich
    (``link.text_table``)."""
    f = doc["fleet"]
    L: list[str] = []
    add = L.append
    add(
        f"gcs check: fleet {f['name']} ({f['source']}): {f['vehicles']} vehicles, avionics {f['avionics']} at "
        f"{f['loop_rate_hz']:g} Hz, guidance {f['guidance_rate_hz']:g} Hz (law {f['law']}, positions "
        f"{f['position_source']}), link {f['link_mode']}"
    )
    add("")
    v0 = doc["vehicles"][0]
    add("Vehicles: the robust servo, Eqs. 9-16 (firmware_model/firmware/servo_design.py)")
    add(f"  autopilot {v0['avionics']!r}: {v0['autopilot']}")
    add(f"  applies: {v0['applies']}")
    L += text_table(
        (
            "vehicle",
            "sysid",
            "profile",
            "channel",
            "Eq.15 rank",
            "ctrb Eq.14",
            "obsv (A,C)",
            "max|z|",
            "max Re s",
        ),
        [
            (
                v["name"],
                v["sysid"],
                v["command_profile"],
                key,
                f"{ch['rank_eq15']} = {ch['n_plus_p']}",
                f"{ch['controllability_rank_eq14']}/{ch['n_plus_p']}",
                f"{ch['observability_rank']}/{ch['states']}",
                f"{ch['max_abs_z']:.4f}",
                f"{ch['max_real_s_per_s']:.2f}",
            )
            for v in doc["vehicles"]
            for key, ch in v["servo"].items()
        ],
        right=(1, 4, 5, 6, 7, 8),
    )
    for profile in dict.fromkeys(v["command_profile"] for v in doc["vehicles"]):
        note = next(v["command_profile_note"] for v in doc["vehicles"] if v["command_profile"] == profile)
        if note:
            who = ", ".join(v["name"] for v in doc["vehicles"] if v["command_profile"] == profile)
            add(f"  command profile {profile!r} ({who}): {note}")
    cl = v0["closed_loop"]
    add(
        f"  closed loop as flown ({cl['gains']} gains, both channels): max|z| {cl['max_abs_z']:.5f}, max Re s "
        f"{cl['max_real_s_per_s']:.3f} 1/s: {'stable' if cl['stable'] else 'UNSTABLE'}"
    )
    ob = v0["observer"]
    if ob is not None:
        add(
            f"  estimator ({ob['states']} states; {ob['measurements']}): observability rank "
            f"{ob['observability_rank']}/{ob['states']} (gyro alone {ob['observability_rank_gyro_only']}), "
            f"error spectral radius per {ob['fix_period_s']:g} s fix {ob['error_spectral_radius_per_fix']:.4f} "
            f"(slowest time constant {_num(ob['slowest_time_constant_s'], '.1f')} s): "
            f"{'converges' if ob['converges'] else 'DIVERGES'}"
        )
    add("")
    add(
        "Phases: the field's stationary sets for one vehicle (Eqs. 6-7, gcs/field_analysis.py) and the "
        "equilibrium spacing with repulsion (Eq. 8, gcs/preflight.py)"
    )
    rows = []
    for ph in doc["phases"]:
        p, fl, eq = ph["pattern"], ph["field"], ph["equilibrium"]
        rows.append(
            (
                ph["index"],
                f"{ph['start_s']:g}s",
                f"{p['rho_d']:g}",
                f"{p['mu']:g}",
                _num(fl["mu_star"], ".3g"),
                fl["regime"],
                _num(eq["min_spacing_m"], ".2f", "inf") + "m",
                f"{eq['safety_distance_m']:.2f}m",
                "SAFE" if eq["safe"] else "UNSAFE",
                "; ".join(s["text"] for s in fl["stationary_sets"]) or fl["regime_text"],
            )
        )
    L += text_table(
        ("phase", "from", "rho_d", "mu", "mu*", "regime", "spacing", "safety", "", "stationary sets"),
        rows,
        right=(0, 1, 2, 3, 4, 6, 7),
    )
    e0 = doc["phases"][0]["equilibrium"]
    add(
        f"  safety distance = wingspan {e0['wingspan_m']:g} m + GPS relative error {e0['gps_relative_m']:.2f} m "
        "(the fleet's largest); mu* = C_h L_e / (2 C_e)"
    )
    for ph in doc["phases"]:
        fl = ph["field"]
        fold = f", subcritical fold at mu = {fl['mu_fold']:.4g}" if fl["mu_fold"] is not None else ""
        rho = ", ".join(f"{r:.2f}" for r in ph["equilibrium"]["rho_m"])
        add(f"  phase {ph['index']}: {fl['regime_text']}{fold}; equilibrium rho {rho} m")
    add("")
    lk = doc["link"]
    add(
        f"Link budget (link/budget.py): {lk['n_vehicles']} vehicles at {lk['guidance_rate_hz']:g} Hz over "
        f"{lk['air_bps']:g} bps" + ("" if lk["applies"] else f" (n/a: {lk['reason']})")
    )
    add(
        f"  utilisation {lk['utilisation'] * 100:.1f} % of the channel (zero overhead "
        f"{lk['utilisation_zero_overhead'] * 100:.1f} %), design limit {lk['max_utilisation'] * 100:.0f} %: "
        f"{lk['verdict']}; largest guidance rate {lk['max_rate_design_hz']:.3f} Hz at the limit"
    )
    add("")
    lp = doc["loop"]
    add(f"Guidance loop (gcs/preflight.py loop_margin, {lp['min_margin_deg']:g} deg design margin)")
    add(f"  hold {lp['hold_s']:.3f} s (1 / guidance rate)")
    add(f"  command latency {lp['command_latency_s']:.3f} s: {lp['command_latency_source']}")
    ages = ", ".join(f"{k} {v:.3f}" for k, v in lp["report_age_per_vehicle_s"].items())
    add(f"  report age {lp['report_age_s']:.3f} s mean ({ages} s): {lp['report_age_source']}")
    add(f"  vehicle lag {lp['lag_s']:.2f} s (1 / heading gain {lp['heading_gain_per_s']:g} 1/s)")
    if lp["stiffness_per_s"] is None:
        add("  no phase has a stable pattern with positive stiffness: no loop to close")
    else:
        add(
            f"  delay {lp['delay_s']:.3f} s = report age + command latency + hold / 2 (no prediction credited)"
        )
        rows = []
        for ph in doc["phases"]:
            m = ph.get("loop")
            if m is None:
                rows.append((ph["index"], "-", "", ""))
                continue
            rows.append(
                (
                    ph["index"],
                    f"{m['stiffness_per_s']:.3g}/s",
                    f"{m['crossover_rad_s']:.3f}rad/s",
                    f"{m['phase_margin_deg']:+.1f}°" + ("" if m["stable"] else " UNSTABLE"),
                )
            )
        L += text_table(("phase", "stiffness", "crossover", "margin"), rows, right=(0, 1, 2, 3))
        add(
            f"  largest stiffness with {lp['min_margin_deg']:g} deg: {lp['max_stiffness_per_s']:.3f} 1/s; "
            f"the stiffest phase ({lp['stiffest_phase']}) has {lp['stiffness_per_s']:.3g} 1/s"
        )
        w = lp["worst_vehicle"]
        add(
            f"  oldest reports ({w['name']}, {w['report_age_s']:.3f} s): delay {w['delay_s']:.3f} s, margin "
            f"{w['phase_margin_deg']:+.1f} deg, largest stiffness {w['max_stiffness_per_s']:.3f} 1/s"
        )
        ex = lp["if_prediction_exact"]
        if ex is not None:
            add(
                f"  law link predicts over {lp['prediction_span_s']:.3f} s (not credited); were it exact: delay "
                f"{ex['delay_s']:.3f} s, margin {ex['phase_margin_deg']:+.1f} deg, largest stiffness "
                f"{ex['max_stiffness_per_s']:.3f} 1/s"
            )
    add("")
    add("Checks")
    for c in doc["checks"]:
        value = _num(c["value"], ".4g")
        threshold = _num(c["threshold"], ".4g")
        unit = f" {c['unit']}" if c["unit"] else ""
        add(
            f"  [{'PASS' if c['pass'] else 'FAIL'}] {c['name']}: {value}{unit} (needs {c['relation']} {threshold}{unit}"
            + (f"; {c['detail']})" if c["detail"] else ")")
        )
    failed = sum(1 for c in doc["checks"] if not c["pass"])
    add(
        f"result: {'PASS' if doc['pass'] else 'FAIL'} ({len(doc['checks']) - failed} of {len(doc['checks'])} "
        f"checks pass)"
    )
    return "\n".join(L)
