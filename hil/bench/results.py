"""``summary.json`` of a bench run, and the lines that close it on the screen.

``bench_summary`` is the lockstep schema's summary, from the truth when every vehicle is
emulated (``truth_rows``, fed as the run goes by ``attach_views``); ``bench_facts`` adds the
bench's own figures (with the radio's, the air log's summary: which packets collided);
``copy_air_log`` puts link-emu's air log in the run folder; ``final_note`` shows the result, with an ``ATTACKED`` line when foreign
traffic was refused.
"""

from __future__ import annotations

import csv
import shutil

from hil.bench.truth_monitor import SeparationMonitor
from hil.exit_codes import ExitCode
from hil.fault_report import fault_lines, fault_report
from hil.summary import formation_line
from link.radio.air_log import summarise as summarise_air_log


def attach_views(session, st, monitor: SeparationMonitor, all_truth: bool) -> None:
    """The summary's figures as the station's rows go by (``gcs/update_record.py`` hands its
    older rows on): the station's view, and with every vehicle emulated the truth's at the
    same updates. A row reaches the truth view half a record after its update, when the
    truth samples at or before it have long arrived."""
    from hil.summary import StationView

    station_view = StationView(session.config, st.shape_targets)
    st.updates.sinks.append(station_view.feed_block)
    truth_view = None
    if all_truth and monitor.index:
        truth_view = StationView(session.config, st.shape_targets)

        def feed_truth(block) -> None:
            rows = truth_rows(session.config, monitor, block.t_form_s, block.station_s, block.centre_ned_m)
            if rows is None:
                truth_view.incomplete = True  # a vehicle without truth yet: no truth view
                return
            truth_view.feed(block.t_form_s, rows[1], rows[0])

        truth_view.incomplete = False
        st.updates.sinks.append(feed_truth)
    session.views = (station_view, truth_view)


def bench_facts(session, summary: dict, record, monitor: SeparationMonitor, codes) -> None:
    """The bench's own part of ``summary.json``: how it ran, the radio's and the vehicles'
    statistics, the faults' report."""
    cfg = session.config
    summary["bench"] = {
        "transport": session.transport,
        "radio": session.plan.radio,
        "spawned": list(session.plan.spawned),
        "connected": session.plan.connected,
        "slotted": session.schedule.slotted,
        "report_phases_s": list(session.schedule.phases_s),
        "speedup": session.speedup,
        "exit_codes_of_children": codes,
        "child_died": session.dead_child,
        "interrupted": session.stop_requested,
        "setpoint_latency_s": dict(zip(session.plan.spawned, monitor.setpoint_latency_s)),
    }
    if session.radio_final is not None:
        radio = summary["link"]["radio"] = session.radio_final.get("final", session.radio_final)
        # over the station's run (link-emu's clock starts at the bench's epoch too)
        ch = radio.get("channel", {})
        if "busy_s" in ch and record.station_run_s > 0:
            ch["utilisation_over_run"] = ch["busy_s"] / (record.station_run_s)
        if session.air_log is not None and session.air_log.exists():
            with open(session.air_log, newline="") as fh:  # which packets collided, with what
                radio["air"] = summarise_air_log(csv.DictReader(fh))
    if session.firmware_summary is not None:
        summary["link"]["vehicles"] = {
            n: {k: v for k, v in c.items() if k != "sysid"}
            for n, c in zip(
                session.firmware_summary.get("names", []), session.firmware_summary.get("counters", [])
            )
        }
        onboard = session.firmware_summary.get("onboard") or []
        if any(onboard) and "onboard" in summary["link"]:  # as the lockstep run has them
            summary["link"]["onboard"]["vehicles"] = dict(
                zip(session.firmware_summary.get("names", []), onboard)
            )
        summary["firmware_timing"] = {
            k: session.firmware_summary.get(k)
            for k in ("ticks", "sim_time_s", "lateness_ms", "period_jitter_ms", "overruns", "slips")
        }
    if cfg.faults:
        summary["faults"] = fault_report(cfg, summary)


def copy_air_log(session) -> None:
    """link-emu's air log into the run folder as ``air.csv`` (radio fleets)."""
    if session.air_log is not None and session.air_log.exists():
        session.out_dir.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(session.air_log, session.out_dir / "air.csv")


def final_note(session, summary: dict, code: int) -> None:
    link = summary["link"]
    radio = link.get("radio", {}).get("channel", {}) if isinstance(link.get("radio"), dict) else {}
    lines = [
        f"gcs: stopped at {summary['station_s']:.1f} s; {link.get('guidance_updates', 0)} guidance updates"
        + (f" at {link['achieved_guidance_rate_hz']:.2f} Hz" if link.get("achieved_guidance_rate_hz") else "")
    ]
    for ph in summary["phases"]:
        se = ph.get("shape_error_m_at_end", {})
        nan = {"max": float("nan")}
        lines.append(
            f"  phase {ph['index']} rho_d {ph['rho_d']:g}: max|radius err| {ph['max_abs_radius_error_m_at_end']:.3f} m, "
            f"shape err max {se.get('max', float('nan')):.3f} m (3-D; in plane "
            f"{se.get('in_plane', nan)['max']:.3f}, out of plane {se.get('out_of_plane', nan)['max']:.3f}), centroid offset "
            f"{ph.get('centroid_offset_m_at_end', float('nan')):.3f} m"
        )
    if summary.get("true_min_separation_m") is not None:
        lines.append(
            f"  true min separation {summary['true_min_separation_m']:.3f} m "
            f"(safety {session.safety_m:.2f} m, {summary['truth']['separation_alarms']} alarms)"
        )
    if radio:
        lines.append(
            f"  radio: channel {radio.get('utilisation_over_run', radio.get('utilisation', 0)):.1%}, "
            f"{radio.get('collided_transmissions', 0)} collisions"
        )
    kinds = summary.get("alarms", {}).get("by_kind", {})
    if kinds.get("view-separation"):
        lines.append(
            f"  separation alarms from the station's own view: {kinds['view-separation']} "
            "(two vehicles' reported positions within their error bound of the safety distance)"
        )
    # every other kind but the truth's separation alarm is foreign traffic refused
    foreign = {k: n for k, n in kinds.items() if k not in ("separation", "view-separation") and n}
    if foreign:
        lines.append(
            "  ATTACKED: foreign traffic refused ("
            + ", ".join(f"{k} {n}" for k, n in foreign.items())
            + "); every port stayed bound to its own peer"
        )
    if link.get("onboard"):
        lines.append(f"  {formation_line(link['onboard'])}")
    fs = sum(v.get("failsafe_engaged", 0) for v in link.get("vehicles", {}).values())
    lines.append(f"  failsafes {fs}")
    lines += [f"  {ln}" for ln in fault_lines(summary.get("faults", []))]
    for c in summary["checks"]:
        lines.append(f"  [{'PASS' if c['pass'] else 'FAIL'}] {c['name']}: {c['value']:.3f}")
    lines.append(
        f"wrote {session.out_dir}/ (summary.json, telemetry.tlog); exit {code}: {ExitCode(code).meaning}"
    )
    for ln in lines:
        session.screen.note(ln)


def truth_rows(config, monitor: SeparationMonitor, t_s, station_s, centre_ned_m):
    """The truth's positions relative to the centre (k, n, 3) and radius errors (k, n) at the
    updates of station times ``station_s``; None while a vehicle has no truth sample."""
    import numpy as np

    from gcs.potential import pattern_rho

    pos = monitor.truth_at(station_s)
    if pos is None:
        return None
    rel = pos - np.asarray(centre_ned_m)[:, None, :]
    err = np.empty(rel.shape[:2])
    for k, t in enumerate(t_s):
        pattern = config.phases[config.phase_index_at(float(t))].pattern
        err[k] = pattern_rho(rel[k], pattern) - pattern.rho_d
    return rel, err


def bench_summary(config, record, monitor: SeparationMonitor, views=(None, None)) -> dict:
    """``summary.json`` of a bench run, in the lockstep schema.

    When every vehicle is emulated, the phase figures (radius, shape and centroid errors) are
    the TRUTH's at each guidance update, from the side channel, as lockstep's are: the station's
    own view hides the GPS error the receivers share (the centroid offset), so it cannot be
    compared with lockstep. The station's view is kept beside it (``station_view``). With a
    connected vehicle there is no truth for it, and the station's view is the summary's.
    ``views``: the station's and the truth's ``hil.summary.StationView`` that the record's
    older rows went to during the run (``attach_views``); the truth's is None
    without truth for every vehicle.
    """
    import dataclasses

    from hil.summary import summarise_station_view

    station_view, truth_view = views
    truth = monitor.summary() if monitor.index else None
    station = summarise_station_view(config, record, truth=truth, view=station_view)
    if truth_view is None or truth_view.incomplete or (record.t_s.size == 0 and truth_view.rows_in == 0):
        return station
    rows = truth_rows(config, monitor, record.t_s, record.station_s, record.centre_ned_m)
    if rows is None:
        return station
    truth_record = dataclasses.replace(record, pos_form_m=rows[0], radius_error_m=rows[1])
    out = summarise_station_view(config, truth_record, truth=truth, view=truth_view)
    out["position_view"] = "truth"
    out["truth"]["truth_at_extrapolated"] = dict(monitor.extrapolated)
    out["station_view"] = {
        k: station[k]
        for k in ("phases", "min_separation_m", "min_separation_at_s", "min_separation_pair", "checks")
    }
    return out
