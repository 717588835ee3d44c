"""What a fleet file asks the bench to start, and how the pieces connect.

A vehicle with a URL (``[[vehicle]] gcs_url`` or ``gcs --connect NAME=URL``) is connected, not
spawned: a real airframe, or an emulator someone else started. A vehicle with ``autopilot =
"arduplane-sitl"`` is one ArduPlane SITL process the bench starts (``sitl.py``), reached over
its TCP SERIAL0 as a connected vehicle is, or, when ``[link] mode = "radio"``, through the
radio model like a spawned vehicle (its SERIAL0 a UDP client of its link-emu endpoint; the
bring-up and the truth on its SERIAL1). Every other vehicle is flown by
one ``firmware-model`` process for the whole fleet (one process: the vehicles share its clock
and the GPS model's fleet-common error, as in lockstep). When ``[link] mode = "radio"``, the
spawned and SITL vehicles talk to the station through one ``link-emu`` (the MU-2-429 model),
else directly:

===========  ==================================================================================
transport    radio: station -- link-emu gcs endpoint -- radio model -- vehicle endpoints -- firmware-model
udp          link-emu's UDP server sockets; the station and firmware-model attach with udpout:
pty          link-emu's ptys; both sides open them as serial ports (serial:/dev/pts/N)
===========  ==================================================================================

Without the radio: udp, the station listens on one ``udpin:127.0.0.1:0`` socket that every
spawned vehicle sends to (told apart by sysid); pty, firmware-model makes one pty per vehicle
and the station opens each.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

TRANSPORTS = ("udp", "pty")


@dataclass(frozen=True)
class BenchPlan:
    spawned: tuple[str, ...]  # vehicle names flown by the spawned firmware-model
    connected: dict[str, str]  # vehicle name -> URL, connected as given
    radio: bool  # a link-emu between the station and the spawned and SITL vehicles
    transport: str  # "udp" | "pty"
    sitl: tuple[str, ...] = ()  # vehicle names flown by ArduPlane SITL processes the bench starts

    @property
    def spawns(self) -> bool:
        return bool(self.spawned)


def plan(config, connect: dict[str, str], transport: str) -> BenchPlan:
    """The bench for ``config`` (a ``hil.fleet.FleetConfig``) and ``--connect``."""
    if transport not in TRANSPORTS:
        raise ValueError(f"transport must be one of {TRANSPORTS}; got {transport!r}")
    connected, spawned, sitl = {}, [], []
    for v in config.vehicles:
        url = connect.get(v.name) or v.gcs_url
        if v.autopilot == "arduplane-sitl" and not url:
            sitl.append(v.name)
        elif url:
            connected[v.name] = url
        else:
            spawned.append(v.name)
    radio = config.link.mode == "radio" and bool(spawned or sitl)
    return BenchPlan(tuple(spawned), connected, radio, transport, tuple(sitl))


def station_url(endpoint: str) -> str:
    """The transport URL that attaches to a printed endpoint (``udp:H:P`` or a device path)."""
    if endpoint.startswith("udp:"):
        return "udpout:" + endpoint[len("udp:") :]
    if endpoint.startswith("/"):
        return "serial:" + endpoint
    raise ValueError(f"cannot attach to endpoint {endpoint!r}")


def tool(name: str) -> list[str]:
    """The command line that runs one of the project's programs with this interpreter."""
    module = {"firmware-model": "hil.cli.firmware_model", "link-emu": "hil.cli.link_emu"}[name]
    return [sys.executable, "-m", module]
