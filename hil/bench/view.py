"""What the bench's screen shows (``screen.py``), as plain data: the run and one row per vehicle."""

from __future__ import annotations

import math

from hil.bench.truth_monitor import SeparationMonitor


def bench_view(session, monitor: SeparationMonitor) -> dict:
    """What the screen shows, as plain data."""
    import numpy as np

    from gcs.shape import shape_components

    st = session.station
    now = st.now_s
    ft = st.ground.formation_time(now)
    k = session.config.phase_index_at(ft)
    ages = st.ground.report_age_s(now)
    step = st.last_step
    shape = height = None
    if step is not None:
        in_plane, height = shape_components(step.rel_pos_m, step.pattern, st.shape_targets[step.phase_index])
        shape = np.hypot(in_plane, height)  # 3-D; its out-of-plane part beside it
    ch = (session.radio_stats or {}).get("channel", {})
    rows = []
    spawned = list(session.plan.spawned)
    commander = st.ground.commander  # onboard guidance: the formation's delivery, not setpoints
    for v in st.ground.vehicles:
        i = v.index
        lat = monitor.setpoint_latency_s[spawned.index(v.name)] if v.name in spawned else None
        held = None if commander is None else len(commander.deliveries[i].held_s)
        rows.append(
            {
                "name": v.name,
                "link": v.state.name,
                "mode": "-" if v.status is None else v.status.mode_name,
                "age_s": float(ages[i]) if np.isfinite(ages[i]) else None,
                "rho_err_m": None if step is None else float(step.rho_m[i] - step.pattern.rho_d),
                "shape_err_m": None if shape is None else float(shape[i]),
                "shape_h_m": None if height is None else float(height[i]),
                "U_mps": None if step is None else float(step.commands.U_mps[i]),
                "phi_deg": None if step is None else math.degrees(float(step.commands.phi_rad[i])),
                "psi_deg": None if step is None else math.degrees(float(step.commands.psi_rad[i])),
                "setpoint_latency_s": lat,
                "changes_held": held,  # onboard: formation changes it has acknowledged
            }
        )
    return {
        "fleet": session.config.name,
        "run": {
            "station_s": now,
            "t_form_s": ft,
            "phase": k,
            "rho_d": session.config.phases[k].pattern.rho_d,
            "duration_s": session.duration_s,
            "speedup": session.speedup,
            # over the run (link-emu's own figure counts its idle life before time 0)
            "channel_utilisation": ch["busy_s"] / now if "busy_s" in ch and now > 0 else None,
            "collisions": ch.get("collided_transmissions"),
            "min_separation_m": None if math.isinf(monitor.min_m) else monitor.min_m,
            "safety_m": session.safety_m,
            "alarms": monitor.alarms,
            "changes": None if commander is None else len(commander.changes),
        },
        "vehicles": rows,
        "alarm_lines": list(session.alarms.lines) if session.alarms is not None else [],
    }


def web_extras(session, monitor: SeparationMonitor) -> dict:
    """What the bench adds to each web ``update`` message (``gcs/web/message.py``): each
    vehicle's setpoint latency (the truth side channel), the channel's utilisation and
    collisions (link-emu's statistics), the least separation so far, and the bench's alarm lines."""
    st = session.station
    spawned = list(session.plan.spawned)
    lat = [
        monitor.setpoint_latency_s[spawned.index(v.name)] if v.name in spawned else None
        for v in st.ground.vehicles
    ]
    ch = (session.radio_stats or {}).get("channel", {})
    now = st.now_s
    link = {
        "channel_utilisation": ch["busy_s"] / now if "busy_s" in ch and now > 0 else None,
        "collisions": ch.get("collided_transmissions"),
        "min_separation_m": None if math.isinf(monitor.min_m) else monitor.min_m,
    }
    out: dict = {"setpoint_latency_s": lat, "link": link}
    if session.alarms is not None:
        out["alarms"] = [*st.alarm_lines, *list(session.alarms.lines)[-10:]]
    return out
