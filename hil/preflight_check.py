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
   smallest spacing against the safety distance (``gcs.safety.safety_distance``, derivation
   shown): the largest wingspan plus the 95 % radius (3-D) of two vehicles' relative position
   error, from the GPS error model of the fleet's ``VehicleFacts``
   (``firmware_model/description.py``): 0.93 m + 2.22 m = 3.15 m for the EB-85A at the default
   common/own split (the own parts of two receivers add, the common part cancels), 5.70 m at
   ``[gps] common_fraction = 0.8``, 11.58 m at 0; span + the reports' resolution (0.95 m) for
   vehicles that report their truth (ideal sensors).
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
- **heading gain**: the smallest ``VehicleFacts.heading_gain_per_s`` (the slowest vehicle), a
  first-order heading lag ``1 / gain``; or, with a heading response identified from a flight log
  (``gcs check --heading-log``, ``gcs/heading_id.py``), the station's heading loop
  ``[guidance] k_psi_per_s`` closed around each vehicle's identified roll lag and delay, the
  vehicle whose response allows the smallest stiffness taken.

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

from hil.compose import station_config
from hil.preflight.checks import AUTOPILOT_ANALYSIS, MIN_MARGIN_DEG, PROFILE_NOTES, REPORT_AGE_UPDATES, Check
from hil.preflight.link_budget import budget_config, link_analysis
from hil.preflight.loop import LoopDelays, loop_analysis, loop_delays, report_ages_s
from hil.preflight.phases import phase_analysis, safety_distance_m
from hil.preflight.report import format_report
from hil.preflight.vehicles import vehicle_analysis
from hil.summary import jsonable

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
    # the parts, re-exported from hil.preflight
    "REPORT_AGE_UPDATES",
    "budget_config",
    "link_analysis",
    "loop_analysis",
    "phase_analysis",
    "safety_distance_m",
    "vehicle_analysis",
]


# -- the document ------------------------------------------------------------------------------------
def run_preflight(fleet, heading_fits: dict | None = None) -> dict:
    """Every check of the module docstring for a validated ``hil.fleet.FleetConfig``: one
    JSON-ready document ``{"fleet", "pass", "checks", "vehicles", "phases", "link", "loop"}``.

    ``heading_fits``: vehicle name -> ``gcs.heading_id.HeadingFit`` identified from a flight log;
    the loop's margin is then closed on the slowest identified response (``loop_analysis``)."""
    config = station_config(fleet)
    vehicles, c1 = vehicle_analysis(fleet)
    if all(v.autopilot == "arduplane-sitl" for v in fleet.vehicles):
        c1 = []  # the servo and estimator are the emulated firmware's: no vehicle here flies them
    phases, c23 = phase_analysis(fleet, config)
    link, c4, rep = link_analysis(fleet)
    delays = loop_delays(fleet, rep)
    loop, c5 = loop_analysis(fleet, config, phases, delays, heading_fits)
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
