"""What the ground station saw, per vehicle and in total: :func:`ground_summary` (JSON-serialisable).

Read from a ``gcs.ground_endpoint.GroundEndpoint`` and its services: link states and their
history (``gcs/link_state.py``), the mode switch and takeovers (``gcs/ground_alarms.py``), the
retried commands (``gcs/ground_handshake.py``, ``gcs/speed_command.py``), clock offsets,
bindings and refused reports (``gcs/ground_intake.py``), frames, counters, alarms, the ground
radio's RADIO_STATUS and the setpoint back-off (``gcs/stream_slowdown.py``). The lockstep and
real-time runners write it into their summaries under ``link.ground``.
"""

from __future__ import annotations

from link.wire import mavlink


def result_name(result: int) -> str:
    """A MAV_RESULT's name (its number if the dialect has none)."""
    entry = mavlink.enums["MAV_RESULT"].get(int(result))
    return entry.name if entry is not None else str(result)


def vehicle_summary(ground, v, now_s: float) -> dict:
    """One vehicle's entry (``v``: a ``gcs.ground_vehicle.VehicleLink`` of ``ground``)."""
    networks = getattr(ground, "networks", ())
    return {
        "sysid": v.sysid,
        **({"network": networks[v.network]} if networks else {}),
        "link_state": v.state.name,
        "time_in_state_s": v.link.durations(now_s),
        "transitions": [(round(t, 6), a.name, e.name, b.name) for t, a, e, b in v.link.history],
        "transition_count": v.link.transitions,
        "mode": None if v.status is None else v.status.mode_name,
        "engaged_guided_at_s": v.engaged_s,
        "guided_now": v.guided_now,
        "reengagements": v.reengagements,
        "mode_lost": v.mode_lost,
        "taken_over": v.taken_over,
        "takeovers": v.takeovers,
        "mode_requests": v.mode_requests,
        "mode_acks": {result_name(k): n for k, n in v.mode_acks.items()},
        "stream_requests": v.stream_requests,
        "stream_result": None if v.stream_result is None else result_name(v.stream_result),
        "setpoints_sent": v.setpoints_sent,
        "command_profile": ground.profiles[v.index],
        **ground.speed.summary(v.index),
        "clock_offset_s": v.offset_s,
        "clock_offset_from": v.offset_from,
        "clock_probe_requests": v.probe_requests,
        "rx_frames_by_type": dict(sorted(v.rx_types.items())),
        "statustexts": [list(s) for s in v.statustexts],
        "address": v.binding.summary(),
        "rejected_positions_by_reason": dict(sorted(v.rejected.items())),
        "new_timelines": v.new_timelines,
    }


def ground_summary(ground, now_s: float) -> dict:
    """What ``ground`` (a ``GroundEndpoint``) saw, per vehicle and in total, at station time ``now_s``."""
    return {
        "vehicles": {v.name: vehicle_summary(ground, v, now_s) for v in ground.vehicles},
        "rx_frames_by_type": dict(sorted(ground.rx_types.items())),
        "tx_frames_by_type": dict(sorted(ground.tx_types.items())),
        "counters": dict(ground.counters),
        "formation_epoch_s": ground.epoch_s,
        "alarm_counts": dict(sorted(ground.alarm_counts.items())),
        "alarms": [list(a) for a in ground.alarms],
        "radio_status": ground.radio_status,
        "radio_status_frames": ground.radio_status_count,
        "backoff": ground.slowdown.summary(),
        **({} if ground.commander is None else {"formation": ground.commander.summary()}),
    }
