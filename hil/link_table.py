"""What link/ reads from a fleet file: the optional ``[link]`` table and vehicle names.

The fleet format belongs to ``hil/fleet_file.py``; this module reads only ``[[vehicle]]`` entries'
``name`` (and ``connect``, a transport URL, when present) and the ``[link]`` table, and
tolerates everything else. The ``[link]`` table is link/'s own, so unknown keys in it are
errors. Keys (all optional)::

    [link]
    preset = "mu2"              # "mu2" (default) | "sik" (64 kbps) | "9600": a radio to start from
    # any RadioParams field, e.g.
    air_bps = 4800
    uart_baud = 19200
    ber = 0.0
    fec = false
    channel = 0
    topology = "star"           # "star" (the ground radio is the hub) | "mesh"
    mode = "radio"              # read by gcs, not link/: "direct" | "mavlink" | "radio" (see gcs/ground_endpoint.py)
    # budget inputs (link/budget.py)
    mavlink_version = 2         # 1 or 2
    signing = false             # MAVLink 2 signing: +13 bytes per frame
    mavlink_extensions = false  # count MAVLink 2 extension fields (else truncated as zeros)
    guidance_rate_hz = 1.0      # the guidance update rate
    max_utilisation = 0.8       # design limit on channel utilisation for the verdict
    uplink = { SET_ATTITUDE_TARGET = "guidance" }          # ground -> each vehicle, rate_hz
    downlink = { GLOBAL_POSITION_INT = "guidance", HEARTBEAT = 1.0 }   # each vehicle -> ground
    ground = { HEARTBEAT = 1.0 }                           # the ground station's own, once

A message rate is a number (Hz) or the string ``"guidance"`` (the guidance rate).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from link.radio.params import PRESETS, RadioParams, field_names, params_from_mapping

BUDGET_KEYS = ("mavlink_version", "signing", "mavlink_extensions", "guidance_rate_hz",
               "max_utilisation", "uplink", "downlink", "ground")
OTHER_KEYS = ("preset", "topology", "mode")  # mode: how gcs --lockstep links station and vehicles (gcs/ground_endpoint.py)
TOPOLOGIES = ("star", "mesh")


class FleetLinkError(ValueError):
    """``FILE: [link] key: problem`` -- the one line a CLI prints before exiting with 2."""


@dataclass
class LinkConfig:
    source: str
    vehicle_names: list[str]
    vehicle_connect: dict[str, str]
    radio: RadioParams
    topology: str = "star"
    budget: dict = field(default_factory=dict)


def radio_from_table(table: dict, where: str) -> tuple[RadioParams, str, dict]:
    """Split a ``[link]``-style table into RadioParams, topology and budget keys."""
    known = set(field_names()) | set(BUDGET_KEYS) | set(OTHER_KEYS)
    for key in table:
        if key not in known:
            raise FleetLinkError(f"{where} {key}: unknown key (known: {', '.join(sorted(known))})")
    preset = table.get("preset", "mu2")
    if preset not in PRESETS:
        raise FleetLinkError(f"{where} preset: must be one of {', '.join(PRESETS)}, got {preset!r}")
    topology = table.get("topology", "star")
    if topology not in TOPOLOGIES:
        raise FleetLinkError(f"{where} topology: must be one of {', '.join(TOPOLOGIES)}, got {topology!r}")
    radio_keys = {k: v for k, v in table.items() if k in field_names()}
    try:
        base = params_from_mapping(PRESETS[preset])
        radio = params_from_mapping(radio_keys, base, where)
    except ValueError as exc:
        raise FleetLinkError(str(exc)) from None
    budget = {k: v for k, v in table.items() if k in BUDGET_KEYS}
    return radio, topology, budget


def load_link_config(path: str | Path) -> LinkConfig:
    """Read ``path``'s vehicle names and ``[link]`` table. Raises FleetLinkError."""
    source = str(path)
    try:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except OSError as exc:
        raise FleetLinkError(f"{source}: cannot read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise FleetLinkError(f"{source}: not valid TOML: {exc}") from None
    vehicles = doc.get("vehicle", [])
    if not isinstance(vehicles, list):
        raise FleetLinkError(f"{source}: [[vehicle]]: must be an array of tables")
    names, connect = [], {}
    for i, v in enumerate(vehicles):
        if not isinstance(v, dict):
            raise FleetLinkError(f"{source}: [[vehicle]] #{i + 1}: must be a table")
        name = str(v.get("name", f"V{i + 1}"))
        if name in names:
            raise FleetLinkError(f"{source}: [[vehicle]] name: {name!r} appears twice")
        names.append(name)
        if isinstance(v.get("connect"), str):
            connect[name] = v["connect"]
    table = doc.get("link", {})
    if not isinstance(table, dict):
        raise FleetLinkError(f"{source}: [link]: must be a table")
    radio, topology, budget = radio_from_table(table, f"{source}: [link]")
    return LinkConfig(source, names, connect, radio, topology, budget)
