"""The lockstep simulation: n emulated vehicles and the ground station on one virtual clock.

Events on the scheduler (``scheduler.py``), in this order at equal times::

    guidance update (rate_hz)   reports -> station (Eqs. 1-8, 4-5) -> uplink -> setpoints
    vehicle loop tick (loop_rate_hz)  the autopilot loop of every vehicle (firmware_model.vehicle)
    record                      one row of the time series

The link between station and vehicles is a declared seam (``links.StationLink``), picked from
a table by the fleet's ``[link] mode``: ``DirectLink`` (the paper's simulation: guidance
arrives instantly, the station sees truth or the emulated GPS fixes) or ``MavlinkLink``
(``mavlink_link.py``: MAVLink frames over a pipe or the radio model, with its own deliveries on
the same clock), so the loop does not change when bytes and the radio are added.

The station is given only its own configuration (``hil.compose.station_config``); the vehicles
their own (``hil.compose.vehicle_params``).

Deterministic: one seed (the fleet file's ``[fleet] seed``) makes every random stream.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from firmware_model.firmware.servo_design import servo_report
from firmware_model.vehicle import VehicleBatch
from gcs.formation import FormationGuidance
from hil.compose import initial_conditions, station_config, vehicle_params
from hil.fault_report import fault_report
from hil.lockstep.links import StationLink, link_for
from hil.lockstep.recorder import Recorder
from hil.summary import summarise
from link.scheduler import PRIORITY_GUIDANCE, PRIORITY_VEHICLE, Scheduler

if TYPE_CHECKING:
    from hil.fleet import FleetConfig


def build_vehicles(config: FleetConfig, rng: np.random.Generator) -> VehicleBatch:
    """The emulated vehicles of a fleet file, placed around the formation centre at t = 0."""
    return VehicleBatch(initial_conditions(config), vehicle_params(config), rng)


def _servo_summary(vehicles: VehicleBatch) -> dict:
    """Eq. 15 rank tests, pole sets and discrete closed-loop eigenvalues of the servo flown."""
    rep = servo_report(vehicles.design)
    keep = ("rank_eq15", "n_plus_p", "poles_s", "closed_loop_z", "max_abs_z")
    return {
        "loop_rate_hz": rep["loop_rate_hz"],
        **{ch: {k: rep[ch][k] for k in keep} for ch in ("longitudinal", "lateral")},
    }


@dataclass
class LockstepResult:
    config: FleetConfig
    timeseries: dict[str, np.ndarray]
    summary: dict
    files: dict[str, bytes] = field(default_factory=dict)  # extra outputs of the link (telemetry.tlog)


def run_lockstep(config: FleetConfig, link: StationLink | None = None) -> LockstepResult:
    """Fly the fleet file's schedule to its end; returns the time series and the summary."""
    wall0 = time.perf_counter()
    rng = np.random.default_rng(config.seed)
    vehicles = build_vehicles(config, rng)
    station = FormationGuidance(station_config(config))
    link = link_for(config) if link is None else link
    sched = Scheduler()
    link.install(sched, vehicles, station)
    n_ticks = int(round(config.duration_s / vehicles.dt_s))
    recorder = Recorder(config, vehicles, station, n_ticks + 1)
    state = {"step": None}

    def guidance(now: float) -> None:
        link.deliver_reports(station, vehicles, now)
        if station.ready:
            step = station.guidance(now)
            link.deliver_commands(vehicles, step, now)
            state["step"] = step

    def tick(now: float) -> None:
        vehicles.tick()
        # one row per tick: truth at the tick's end, with the references and surfaces that
        # were applied over the tick and the guidance in force during it
        recorder.record(vehicles.time_s, state["step"])

    end = n_ticks * vehicles.dt_s
    sched.every(1.0 / config.guidance_rate_hz, guidance, priority=PRIORITY_GUIDANCE, until_s=end)
    sched.at(0.0, lambda now: recorder.record(now, state["step"]), priority=PRIORITY_GUIDANCE + 1)
    sched.every(vehicles.dt_s, tick, priority=PRIORITY_VEHICLE, until_s=end - 0.5 * vehicles.dt_s)
    setup_s = time.perf_counter() - wall0
    t_run = time.perf_counter()
    sched.run_until(end)
    run_s = time.perf_counter() - t_run
    ts = recorder.finish()
    summary = summarise(config, ts, vehicles)
    summary["sim_s"] = float(end)
    summary["wall_s"] = run_s
    summary["setup_s"] = setup_s
    summary["realtime_factor"] = float(end / run_s) if run_s > 0 else None
    summary["events_run"] = sched.events_run
    summary["servo"] = _servo_summary(vehicles)
    extra, files = link.finish()
    summary.update(extra)
    if config.faults:
        summary["faults"] = fault_report(config, summary)
    return LockstepResult(config, ts, summary, dict(files))
