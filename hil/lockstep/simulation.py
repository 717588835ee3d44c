"""The lockstep simulation: n emulated vehicles and the ground station on one virtual clock.

Events on the scheduler (``scheduler.py``), in this order at equal times::

    guidance update (rate_hz)   reports -> station (Eqs. 1-8, 4-5) -> uplink -> setpoints
    vehicle loop tick (loop_rate_hz)  the autopilot loop of every vehicle (firmware_model.vehicle)
    record                      one row of the time series

The link between station and vehicles is a seam (:class:`DirectLink` here: the paper's
simulation, where guidance arrives instantly and the station sees truth or the emulated GPS
fixes). A MAVLink-and-radio link (``mavlink_link.py``, chosen by the fleet's ``[link] mode``)
implements the same calls and schedules its own deliveries on the same clock, so the loop does
not change when bytes and the radio are added. The seam::

    install(sched, fleet, station)          optional: put the link's own events on the clock
    deliver_reports(station, fleet, now)    before each guidance update
    deliver_commands(fleet, step, now)      after it
    finish() -> (summary fields, {file name: bytes})   optional: merged into the result

Deterministic: one seed (the fleet file's ``[fleet] seed``) makes every random stream.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from firmware_model.vehicle import VehicleBatch, InitialCondition, VehicleParams
from hil.fleet_file import FleetConfig
from link.scheduler import PRIORITY_GUIDANCE, PRIORITY_VEHICLE, Scheduler
from hil.lockstep.recorder import Recorder
from gcs.formation import FormationGuidance, GuidanceStep


def build_fleet(config: FleetConfig, rng: np.random.Generator) -> VehicleBatch:
    """The emulated vehicles of a fleet file, placed around the formation centre at t = 0."""
    centre = np.asarray(config.centre0_m)
    initial = [
        InitialCondition(
            pos_ned_m=tuple(centre + np.asarray(v.offset_m)),
            heading_rad=float(np.deg2rad(v.heading_deg)),
        )
        for v in config.vehicles
    ]
    v0 = config.vehicles[0]
    params = VehicleParams(
        loop_rate_hz=v0.loop_rate_hz, avionics=v0.avionics, origin_lla=config.origin_lla, wind=config.wind
    )
    return VehicleBatch(initial, params, rng)


class DirectLink:
    """The paper's simulation link: instant guidance, reports from truth or the GPS fixes."""

    def __init__(self, position_source: str) -> None:
        self.position_source = position_source

    def deliver_reports(self, station: FormationGuidance, fleet: VehicleBatch, now_s: float) -> None:
        if self.position_source == "truth":
            t = fleet.truth
            station.report_all(now_s, t.pos_ned_m, t.vel_ned_mps)
            return
        fix = fleet.latest_fixes  # one fix record for all vehicles (they share the GPS epoch)
        if fix is not None:
            station.report_all(fix.time_s, fix.pos_ned_m, fix.vel_ned_mps)

    def deliver_commands(self, fleet: VehicleBatch, step: GuidanceStep, now_s: float) -> None:
        c = step.commands
        fleet.set_setpoints(c.U_mps, c.phi_rad, c.theta_rad, c.psi_rad)

    def install(self, sched: Scheduler, fleet: VehicleBatch, station: FormationGuidance) -> None:
        """Nothing to schedule: deliveries are instant."""

    def finish(self) -> tuple[dict, dict[str, bytes]]:
        return {}, {}


def _servo_summary(fleet: VehicleBatch) -> dict:
    """Eq. 15 rank tests, pole sets and discrete closed-loop eigenvalues of the servo flown."""
    from firmware_model.servo_design import servo_report

    rep = servo_report(fleet.design)
    keep = ("rank_eq15", "n_plus_p", "poles_s", "closed_loop_z", "max_abs_z")
    return {"loop_rate_hz": rep["loop_rate_hz"], **{ch: {k: rep[ch][k] for k in keep} for ch in ("longitudinal", "lateral")}}


@dataclass
class LockstepResult:
    config: FleetConfig
    timeseries: dict[str, np.ndarray]
    summary: dict
    files: dict[str, bytes] = field(default_factory=dict)  # extra outputs of the link (telemetry.tlog)


def run_lockstep(config: FleetConfig, link=None) -> LockstepResult:
    """Fly the fleet file's schedule to its end; returns the time series and the summary."""
    wall0 = time.perf_counter()
    rng = np.random.default_rng(config.seed)
    fleet = build_fleet(config, rng)
    station = FormationGuidance(config)
    if link is None:
        from hil.lockstep.mavlink_link import link_for

        link = link_for(config)
    sched = Scheduler()
    install = getattr(link, "install", None)
    if install is not None:
        install(sched, fleet, station)
    n_ticks = int(round(config.duration_s / fleet.dt_s))
    recorder = Recorder(config, fleet, station, n_ticks + 1)
    state = {"step": None}

    def guidance(now: float) -> None:
        link.deliver_reports(station, fleet, now)
        if station.ready:
            step = station.guidance(now)
            link.deliver_commands(fleet, step, now)
            state["step"] = step

    def tick(now: float) -> None:
        fleet.tick()
        # one row per tick: truth at the tick's end, with the references and surfaces that
        # were applied over the tick and the guidance in force during it
        recorder.record(fleet.time_s, state["step"])

    end = n_ticks * fleet.dt_s
    sched.every(1.0 / config.guidance_rate_hz, guidance, priority=PRIORITY_GUIDANCE, until_s=end)
    sched.at(0.0, lambda now: recorder.record(now, state["step"]), priority=PRIORITY_GUIDANCE + 1)
    sched.every(fleet.dt_s, tick, priority=PRIORITY_VEHICLE, until_s=end - 0.5 * fleet.dt_s)
    setup_s = time.perf_counter() - wall0
    t_run = time.perf_counter()
    sched.run_until(end)
    run_s = time.perf_counter() - t_run
    ts = recorder.finish()
    from hil.summary import summarise

    summary = summarise(config, ts, fleet)
    summary["sim_s"] = float(end)
    summary["wall_s"] = run_s
    summary["setup_s"] = setup_s
    summary["realtime_factor"] = float(end / run_s) if run_s > 0 else None
    summary["events_run"] = sched.events_run
    summary["servo"] = _servo_summary(fleet)
    extra, files = link.finish() if hasattr(link, "finish") else ({}, {})
    summary.update(extra)
    return LockstepResult(config, ts, summary, dict(files))
