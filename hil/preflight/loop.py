"""Preflight question 5, the guidance loop: its delays (hold, command latency, report age)
and its phase margin and largest stiffness (``gcs.preflight.loop_margin``).

Where the numbers come from is in ``hil/preflight_check.py``'s docstring.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gcs.preflight import loop_margin
from hil.compose import report_schedule
from hil.preflight.checks import MIN_MARGIN_DEG, REPORT_AGE_UPDATES, Check
from hil.preflight.link_budget import budget_config
from link import budget as bud
from link.units import GRAVITY_MPS2
from link.wire import GUIDED_HEADING_P_DEG_PER_RAD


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


def onboard_loop_delays(fleet, rep: bud.BudgetReport | None) -> LoopDelays:
    """Onboard guidance (``[guidance] where = "onboard"``): each vehicle evaluates the field at
    ``onboard_rate_hz`` (the hold) and applies its output at its next loop tick (no command
    latency); its own fix is dead-reckoned to now, so the loop's delay is its neighbours' report
    age alone: each report half a GPS fix period old when sent, the downlink's latency (link
    budget), and held until the next report, taken at the vehicle's next evaluation."""
    names = [v.name for v in fleet.vehicles]
    n = len(names)
    hold = 1.0 / fleet.onboard_rate_hz
    fix_period = 1.0 / fleet.gps.rate_hz
    radio = fleet.link.mode == "radio"
    down = rep.latency.get("GLOBAL_POSITION_INT down", {}).get("fixed_s", 0.0) if rep is not None else 0.0
    rate = fleet.link.position_rate_hz
    phases = None
    if rate is None:
        ages = np.full(n, 0.5 * fix_period + down)
        what = f"one GLOBAL_POSITION_INT per {fleet.gps.rate_hz:g} Hz fix"
    else:
        sched = report_schedule(fleet, radio)
        phases = list(sched.phases_s)
        ages = report_ages_s(phases, 1.0 / rate, down, hold, 0.5 * fix_period)
        what = f"GLOBAL_POSITION_INT at {rate:g} Hz"
    return LoopDelays(
        hold,
        0.0,
        f"onboard: the vehicle's own output, applied at its next loop tick ({1.0 / fleet.loop_rate_hz:g} s)",
        dict(zip(names, (float(a) for a in ages))),
        f"onboard: the neighbours' reports ({what}, the fix half a {fleet.gps.rate_hz:g} Hz period old, "
        f"{down:.3f} s downlink) at the vehicles' {fleet.onboard_rate_hz:g} Hz evaluation; the own fix is "
        "dead-reckoned to now",
        None if phases is None else [float(x) for x in phases],
    )


def loop_delays(fleet, budget_report: bud.BudgetReport | None = None) -> LoopDelays:
    """Hold, command latency and report ages of the fleet's guidance loop (module docstring)."""
    if fleet.guidance_where == "onboard":
        rep = budget_report
        if rep is None and fleet.link.mode == "radio":
            rep = bud.compute(budget_config(fleet))
        return onboard_loop_delays(fleet, rep)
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
        # the guidance command's: SET_ATTITUDE_TARGET, or the course command of profile
        # "ardupilot-course" (a COMMAND_INT) when the uplink carries no setpoint
        command = "SET_ATTITUDE_TARGET" if "SET_ATTITUDE_TARGET up" in rep.latency else "COMMAND_INT"
        latency = rep.latency[f"{command} up"]["fixed_s"]
        latency_source = (
            f"link budget: {command}'s fixed latency, last frame of the ground's burst "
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


def _onboard_loops(fleet, phases, delays: LoopDelays, gain: float, k: float, k_phase: int):
    """Onboard guidance closes two loops (the figures above are the first, as the ground's are
    for its delay): the attraction (stiffness C_h, Eq. 6) acts on the vehicle's own fix,
    dead-reckoned to now, so its delay is half the vehicle's hold; the neighbours enter through
    the repulsion (Eq. 8) alone, whose stiffness at the closest equilibrium spacing d is
    ``C_r / L_r^2 exp(-d / L_r)`` (the slope of its gradient), at the neighbours' report age."""
    age = delays.mean_report_age_s
    own = loop_margin(k, 0.0, 0.0, delays.hold_s, gain, min_margin_deg=MIN_MARGIN_DEG)
    rep = []
    for ph in phases:
        pat, d = ph["pattern"], ph["equilibrium"]["min_spacing_m"]
        if d is not None and math.isfinite(d) and pat["C_r"] > 0 and pat["L_r"] > 0:
            rep.append((pat["C_r"] / pat["L_r"] ** 2 * math.exp(-d / pat["L_r"]), ph["index"], d))
    doc = {"own_state": {"stiffness_per_s": k, **_margin_doc(own)}}
    checks = [
        Check(
            f"onboard attraction loop (own fix): stiffness <= largest with {MIN_MARGIN_DEG:g} deg margin",
            k,
            own.max_stiffness_per_s,
            "<=",
            "1/s",
            f"phase {k_phase}: margin {own.phase_margin_deg:+.1f} deg, delay {own.delay_s:.3f} s (half the "
            f"{delays.hold_s:g} s hold; the own fix dead-reckoned to now)",
        )
    ]
    if rep:
        k_r, r_phase, d = max(rep)
        nb = loop_margin(k_r, age, 0.0, delays.hold_s, gain, min_margin_deg=MIN_MARGIN_DEG)
        doc["neighbours"] = {"stiffness_per_s": k_r, "phase": r_phase, "spacing_m": d, **_margin_doc(nb)}
        checks.append(
            Check(
                f"onboard repulsion loop (neighbours' reports): stiffness <= largest with {MIN_MARGIN_DEG:g} deg margin",
                k_r,
                nb.max_stiffness_per_s,
                "<=",
                "1/s",
                f"phase {r_phase}: C_r/L_r^2 exp(-d/L_r) at the {d:.2f} m spacing; margin "
                f"{nb.phase_margin_deg:+.1f} deg, delay {nb.delay_s:.3f} s (the neighbours' report age)",
            )
        )
    return doc, checks


def _margin_doc(m) -> dict:
    return {
        "delay_s": m.delay_s,
        "crossover_rad_s": m.crossover_rad_s,
        "phase_margin_deg": m.phase_margin_deg,
        "max_stiffness_per_s": m.max_stiffness_per_s,
        "stable": m.stable,
    }


# assumed: below this share of the course rate's variance explained, the log (a vehicle that
# hardly turned in it) does not identify the response the margin is then closed on
MIN_HEADING_FIT_R2 = 0.5


def identified_response(config, heading_fits: dict, delays: LoopDelays):
    """From the vehicles' heading responses identified from a flight log (name ->
    ``gcs.heading_id.HeadingFit``), the slowest one's: the vehicle whose response, closed by the
    station's heading loop ``k_psi``, allows the smallest stiffness at the loop's delay, among
    the fits of at least ``MIN_HEADING_FIT_R2`` (all of them if none is; either way a poor fit
    fails its own check). Returns ``(name, HeadingResponse, doc)``."""
    k_psi = config.guidance.k_psi_per_s
    age = delays.mean_report_age_s
    per, worst = {}, None
    good = {n for n, f in heading_fits.items() if f.r2 >= MIN_HEADING_FIT_R2} or set(heading_fits)
    for name, fit in heading_fits.items():
        resp = fit.heading_response(k_psi)
        m = loop_margin(
            1.0,
            age,
            delays.command_latency_s,
            delays.hold_s,
            1.0,
            min_margin_deg=MIN_MARGIN_DEG,
            heading_response=resp,
        )
        per[name] = {
            "sysid": fit.sysid,
            "lag_s": fit.lag_s,
            "delay_s": fit.delay_s,
            "gain": fit.gain,
            "bias_deg_s": fit.bias_deg_s,
            "r2": fit.r2,
            "rms_deg_s": fit.rms_deg_s,
            "samples": fit.samples,
            "duration_s": fit.duration_s,
            "roll_cmd_std_deg": fit.roll_cmd_std_deg,
            "roll_cmd_range_deg": list(fit.roll_cmd_range_deg),
            "max_stiffness_per_s": m.max_stiffness_per_s,
            "text": fit.describe(),
        }
        if name in good and (worst is None or m.max_stiffness_per_s < per[worst[0]]["max_stiffness_per_s"]):
            worst = (name, resp)
    doc = {
        "model": "phi = lag tau of phi_cmd(t - d); chi_dot = a g tan(phi) / V + c (gcs/heading_id.py)",
        "k_psi_per_s": k_psi,
        "vehicles": per,
        "used": worst[0],
        "min_r2": MIN_HEADING_FIT_R2,
    }
    return worst[0], worst[1], doc


def loop_analysis(
    fleet, config, phases: list[dict], delays: LoopDelays, heading_fits: dict | None = None
) -> tuple[dict, list[Check]]:
    """The guidance loop's margin (module docstring); ``heading_fits`` (name ->
    ``gcs.heading_id.HeadingFit``) replaces the assumed first-order heading lag with the slowest
    identified response (:func:`identified_response`)."""
    gain = min(f.heading_gain_per_s for f in config.facts)
    response, identified = None, None
    if heading_fits:
        _, response, identified = identified_response(config, heading_fits, delays)
    g = fleet.guidance
    if any(v.command_profile == "ardupilot" for v in config.vehicles):
        # ArduPlane flies the roll the ground sends: the heading loop is the ground's, at k_psi
        gain = min(gain, g.k_psi_per_s)
    if any(v.command_profile == "ardupilot-course" for v in config.vehicles):
        # ArduPlane holds the course: its GUIDED_P heading gain at the fastest cruise
        v_max = max(f.airspeed_trim_mps for f in config.facts)
        gain = min(gain, math.radians(GUIDED_HEADING_P_DEG_PER_RAD) * GRAVITY_MPS2 / v_max)
    age = delays.mean_report_age_s
    span = None
    if g.law == "link" and fleet.guidance_where == "ground":
        span = age + g.command_latency_s + 0.5 * delays.hold_s
    if g.law == "track":
        # the field moves the reference formation, not the airframe: the loop closed through the
        # vehicle is the tracking loop's, its stiffness the cross-track gain (gcs/reference_tracker.py)
        stiff = [(ph["index"], g.track_k_cross_per_s) for ph in phases]
    else:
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
            heading_response=response,
        )

    doc = {
        "where": fleet.guidance_where,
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
        "lag_s": 1.0 / gain if response is None else response.lag_s,
        "heading_response": identified,
        "predicted_s": 0.0,
        "prediction_span_s": span,
        "configured_command_latency_s": g.command_latency_s,
        "min_margin_deg": MIN_MARGIN_DEG,
    }
    checks = []
    if identified is not None:
        for name, v in identified["vehicles"].items():
            checks.append(
                Check(
                    f"heading response of {name} identified from the flight log: fit R^2",
                    v["r2"],
                    MIN_HEADING_FIT_R2,
                    ">=",
                    "",
                    v["text"],
                )
            )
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
        s = g.track_k_cross_per_s if g.law == "track" else ph["field"]["stiffness_per_s"]
        ph["loop"] = None if s is None or s <= 0 else {"stiffness_per_s": s, **_margin_doc(margin(s, age))}
    if fleet.guidance_where == "onboard":
        onboard_doc, onboard_checks = _onboard_loops(fleet, phases, delays, gain, k, k_phase)
        doc["onboard"] = onboard_doc
        return doc, [*checks, *onboard_checks]
    what = "the track law's cross-track gain" if g.law == "track" else "stiffest phase's stiffness"
    checks.append(
        Check(
            f"guidance loop: {what} <= largest with {MIN_MARGIN_DEG:g} deg margin",
            k,
            m.max_stiffness_per_s,
            "<=",
            "1/s",
            f"phase {k_phase}: margin {m.phase_margin_deg:+.1f} deg at {m.crossover_rad_s:.3f} rad/s, "
            f"delay {m.delay_s:.3f} s, lag {m.lag_s:.2f} s"
            + ("" if identified is None else f" (identified from the log: {identified['used']}'s response)"),
        )
    )
    return doc, checks
