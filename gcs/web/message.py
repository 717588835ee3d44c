"""The web view's messages: ``hello`` once per page, ``update`` once per guidance update.

Everything the page draws comes from these (the schema: ``docs/guide/web-view.md``):

- :func:`hello_message`: the fleet (names, sysids), the schedule (each phase's start, its
  pattern's ``rho_d``, selector ``T`` and plane rotation ``R`` of Eq. 7, so the page can draw
  the ring, line or cluster in 3-D), the origin and the repulsion's safety distance.
- :func:`update_message`: the station's view at one guidance update: formation and station
  time, the phase and the next change, the moving centre, each vehicle's dead-reckoned position
  relative to it (what Eqs. 1-8 were evaluated on), its radius and shape errors
  (``gcs/shape.py``), commands, link state, mode and report age; the latest alarms; and the
  MAVLink messages the station received since the previous update.
- :func:`mavlink2rest`: one pymavlink message as mavlink2rest and Blue Robotics'
  mavlink-server put it on their WebSocket: ``{"header": {"system_id", "component_id",
  "sequence"}, "message": {"type": NAME, field: value, ...}}``, an enum field as
  ``{"type": "ENUM_ENTRY"}``, a bitmask as ``{"bits": N}``, the field named ``type`` as
  ``mavtype``, char arrays as strings.

:func:`update_message` runs in the station's loop, so it only copies what the station already
computed (the one added cost is the shape error, O(n)); turning it into text is the server
thread's (``server.py``), as is the MAVLink conversion.
"""

from __future__ import annotations

import math
import time

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as _dialect  # its enums name every field's values

from gcs.safety import safety_distance
from gcs.shape import shape_error

SCHEMA = "formation-hil.web/1"


def safety_distance_m(config) -> float:
    """The fleet's safety distance (``gcs/safety.py``): the largest wingspan plus the 95 % radius
    of two receivers' relative error (two vehicles closer than this may touch)."""
    return safety_distance(config.facts).safety_m


def hello_message(config, duration_s: float | None = None, safety_m: float | None = None) -> dict:
    """The fleet and its schedule, sent once to each page that connects."""
    phases = []
    for k, ph in enumerate(config.phases):
        p = ph.pattern
        phases.append(
            {
                "index": k,
                "start_s": float(ph.start_s),
                "rho_d": float(p.rho_d),
                "T": [float(x) for x in p.T],
                "euler_deg": [float(x) for x in p.euler_deg],
                "R": p.dcm.tolist(),  # r' = R r (formation plane coordinates of NED r)
                "speed_mps": float(p.speed_mps),
                "course_deg": float(p.course_deg),
            }
        )
    return {
        "type": "hello",
        "schema": SCHEMA,
        "fleet": config.name,
        "source": str(config.source),
        "duration_s": float(duration_s if duration_s is not None else config.duration_s),
        "guidance_rate_hz": float(config.guidance_rate_hz),
        "origin_lla": [float(x) for x in config.origin_lla],
        "safety_m": float(safety_distance_m(config) if safety_m is None else safety_m),
        "phases": phases,
        "vehicles": [
            {"name": v.name, "sysid": int(v.sysid), **_network(config, v.network)} for v in config.vehicles
        ],
    }


def _network(config, index: int) -> dict:
    """``{"network": name}`` when the fleet names networks (a sysid is then unique only within
    its network: a vehicle is keyed by the pair), else nothing (the message as before)."""
    return {"network": config.networks[index]} if config.networks else {}


def _num(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def update_message(station, step, now_s: float, seq: int, extra: dict | None = None) -> dict:
    """The station's view at one guidance update (``station``: a
    ``gcs.realtime_station.RealtimeStation``; ``step``: the update's ``GuidanceStep``).

    ``extra``: what the runner adds (the bench: setpoint latency per vehicle, the channel's
    utilisation and collisions, the separation it saw, its alarms); its keys override."""
    cfg = station.config
    ground = station.ground
    ft = float(step.time_s)
    k = int(step.phase_index)
    nxt = next((ph for ph in cfg.phases if ph.start_s > ft + 1e-9), None)
    ages = ground.report_age_s(now_s)
    centre = step.centre_ned_m
    rel = step.rel_pos_m
    rho_err = step.rho_m - step.pattern.rho_d
    shape = shape_error(rel, step.pattern, station.shape_targets[k])
    ned = (rel + centre).tolist()
    rel_l = rel.tolist()
    U = step.commands.U_mps.tolist()
    psi = np.degrees(step.commands.psi_rad).tolist()
    vehicles = []
    for v in ground.vehicles:
        i = v.index
        vehicles.append(
            {
                "name": v.name,
                "sysid": v.sysid,
                **_network(cfg, v.network),
                "rel_ned_m": rel_l[i],
                "ned_m": ned[i],
                "rho_err_m": _num(rho_err[i]),
                "shape_err_m": _num(shape[i]),
                "U_mps": U[i],
                "psi_deg": psi[i],
                "link": v.state.name,
                "mode": None if v.status is None else v.status.mode_name,
                "age_s": _num(ages[i]),
                "setpoint_latency_s": None,
            }
        )
    msg = {
        "type": "update",
        "seq": seq,
        "wall_s": time.time(),
        "station_s": float(now_s),
        "t_form_s": ft,
        "phase": k,
        "rho_d": float(step.pattern.rho_d),
        "next_change": None
        if nxt is None
        else {"at_s": float(nxt.start_s), "rho_d": float(nxt.pattern.rho_d), "in_s": float(nxt.start_s - ft)},
        "centre_ned_m": centre.tolist(),
        "vehicles": vehicles,
        "link": {"channel_utilisation": None, "collisions": None, "min_separation_m": None},
        "alarms": list(station.alarm_lines),
        "mavlink": station.take_messages(),
    }
    if extra:
        for key, value in extra.items():
            if key == "setpoint_latency_s":
                for row, lat in zip(vehicles, value):
                    row["setpoint_latency_s"] = lat
            elif key == "link":
                msg["link"].update(value)
            else:
                msg[key] = value
    return msg


# -- MAVLink in mavlink2rest's form ------------------------------------------------------------


def _field_value(value, enum: str, display: str):
    if isinstance(value, bytes | bytearray):
        return bytes(value).split(b"\x00", 1)[0].decode("ascii", "replace")
    if isinstance(value, str):
        return value.rstrip("\x00")
    if display == "bitmask":
        return {"bits": int(value)}
    if enum:
        entry = _dialect.enums.get(enum, {}).get(int(value))
        return {"type": entry.name if entry is not None else str(int(value))}
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def mavlink2rest(msg) -> dict:
    """``msg`` (pymavlink) as mavlink2rest's ``{"header": ..., "message": ...}``."""
    body: dict = {"type": msg.get_type()}
    enums = getattr(msg, "fieldenums_by_name", {}) or {}
    displays = getattr(msg, "fielddisplays_by_name", {}) or {}
    for name in msg.get_fieldnames():
        key = "mavtype" if name == "type" else name
        body[key] = _field_value(getattr(msg, name), enums.get(name, ""), displays.get(name, ""))
    return {
        "header": {
            "system_id": msg.get_srcSystem(),
            "component_id": msg.get_srcComponent(),
            "sequence": msg.get_seq(),
        },
        "message": body,
    }
