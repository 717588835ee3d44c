"""ArduPlane SITL vehicles for the bench: ``[[vehicle]] autopilot = "arduplane-sitl"``.

Each such vehicle is one ArduPlane SITL process the bench starts and stops (``children.py``:
its process group is ended however the run ends), with

- its own scratch directory (the process's working directory: eeprom.bin, logs/, the
  parameter file below), inside the bench's temporary directory;
- its own instance number ``-I N`` (the first ``N`` whose SITL ports, ``5760 + 10 N`` and
  ``5501 + 10 N`` and up, are free);
- its link to the bench, a TCP client: the bench listens on an ephemeral loopback port
  (``tcpin:127.0.0.1:0``) and gives it as ``--serial0 tcpclient:127.0.0.1:PORT`` (the station's
  link; through the radio, SERIAL1, below), and it serves only a connection from the SITL process
  it started (``hil.bench.truth_monitor.owned_by``; another process's is closed and counted as
  refused). Every other serial port is ``none``. SITL's own ``tcp:`` listeners (its defaults:
  SERIAL0, 1 and 2 on TCP ``5760``, ``5762``, ``5763 + 10 N``) bind every interface
  (``AP_HAL_SITL/UARTDriver.cpp`` binds INADDR_ANY), which would let any host on the network
  command the plane. What the bench cannot close: SITL's RC input, UDP ``5501 + 10 N``, also on
  every interface (``SITL_State.cpp``), with no option to bind it to loopback;
- its own sysid: ``SYSID_THISMAV`` (4.6; ``MAV_SYSID`` from 4.7: both are written) in a parameter file laid over the plane model's defaults
  (``--defaults @ROMFS/models/plane.parm,FILE``), with ``TKOFF_ALT`` for the bring-up;
- its own home (``--home LAT,LON,ALT,HDG``): the fleet origin moved by the vehicle's
  ``position_m`` north and east, on the ground, facing its ``heading_deg``.

Through the radio model (``[link] mode = "radio"``): SERIAL0 is the vehicle's telemetry radio,
``--serial0 udpclient:HOST:PORT`` to its ``link-emu`` endpoint, with every SR0_* stream rate 0
(``MAV1_*`` from 4.7) and TERRAIN_ENABLE 0 (else ArduPlane sends some 30 message types and its terrain requests over
the 4800 bps channel: what goes on air is the station's polls' answers, heartbeats and command
answers). SERIAL1 (the bench's TCP link above, MAVLink 2) is the side channel, off the air: the
bring-up runs over it (a bench convenience: a real plane's bring-up goes over its radio), and
SIM_STATE, the truth, comes over it while the formation flies.

The binary is ``gcs --sitl PATH`` or the ``ARDUPLANE_SITL`` environment variable: the bench
never builds ArduPilot (its source is public; build it yourself: README, "ArduPlane SITL").
Then ``run_bringup`` brings the fleet to the formation's start (``gcs.bringup``) over the
same TCP transports the station then flies it through, and returns the engagement.
"""

from __future__ import annotations

import os
import socket
import time
from dataclasses import dataclass
from pathlib import Path

from hil.bench.spawn import BenchError

SITL_ENV = "ARDUPLANE_SITL"
SERIAL0_BASE_PORT = 5760  # SITL's SERIAL0 (tcp:0): 5760 + 10 x instance
# the SR0_* stream groups of ArduPlane (GCS_MAVLINK_Parameters): 0 on a radio's SERIAL0
SR0_STREAMS = (
    "RAW_SENS",
    "EXT_STAT",
    "RC_CHAN",
    "RAW_CTRL",
    "POSITION",
    "EXTRA1",
    "EXTRA2",
    "EXTRA3",
    "PARAMS",
    "ADSB",
)
SERIAL_NO_FORWARD_OLD = 1 << 10  # SERIALn_OPTIONS "don't forward MAVLink" (4.6; 4.7 converts it)
MAV_NO_FORWARD = 1 << 1  # MAVn_OPTIONS NO_FORWARD (4.7): a private channel
SIM_BASE_PORT = 5501  # the simulator's own ports: 5501 + 10 x instance and up
INSTANCE_MAX = 60
DEFAULTS_ROMFS = "@ROMFS/models/plane.parm"  # the default plane model's parameters, in the binary
BRINGUP_TIMEOUT_S = 300.0  # assumed: GPS + EKF (~30 s) + takeoff and climb (~60 s) + the hold


@dataclass(frozen=True)
class SitlVehicle:
    name: str
    sysid: int
    instance: int
    home_lla: tuple[float, float, float]
    heading_deg: float
    scratch: Path
    link: object  # the bench's tcpin transport the SITL connects to (the station's, or the side channel)
    radio_url: str | None = None  # SERIAL0 to link-emu (udpclient:HOST:PORT); None: SERIAL0 is the link

    @property
    def url(self) -> str:
        """Where the SITL connects: the bench's listening loopback socket."""
        return self.link.endpoint

    @property
    def serial_args(self) -> list[str]:
        """SITL's --serialN: the bench's link (and the radio), every other port none."""
        back = "tcpclient:" + self.link.endpoint.removeprefix("tcp:")
        if self.radio_url is None:
            return ["--serial0", back, "--serial1", "none", "--serial2", "none"]
        return ["--serial0", self.radio_url, "--serial1", back, "--serial2", "none"]


def sitl_binary(path: str | None) -> Path:
    """The SITL binary: ``path`` (``--sitl``), else ``$ARDUPLANE_SITL``; BenchError if neither
    names an executable file."""
    given = path or os.environ.get(SITL_ENV)
    if not given:
        raise BenchError(
            'the fleet has autopilot = "arduplane-sitl" vehicles: give the ArduPlane SITL binary '
            f"with --sitl PATH or {SITL_ENV}=PATH (build/sitl/bin/arduplane of an ArduPilot build)"
        )
    p = Path(given)
    if not p.is_file() or not os.access(p, os.X_OK):
        raise BenchError(f"ArduPlane SITL binary {given}: not an executable file")
    return p


def _port_free(port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_instances(count: int, start: int = 0) -> list[int]:
    """``count`` instance numbers whose SERIAL0 and simulator ports are free."""
    out = []
    for i in range(start, INSTANCE_MAX):
        ports = [SERIAL0_BASE_PORT + 10 * i + k for k in range(4)] + [
            SIM_BASE_PORT + 10 * i + k for k in range(3)
        ]
        if all(_port_free(p) for p in ports):
            out.append(i)
            if len(out) == count:
                return out
    raise BenchError(f"no {count} free SITL instances (ports {SERIAL0_BASE_PORT}+10 N) below {INSTANCE_MAX}")


def home_of(fleet, spec) -> tuple[float, float, float]:
    """The vehicle's home: the origin moved by its position_m north and east, on the ground."""
    from link.wire.units import ned_to_geodetic

    n, e, _ = spec.offset_m
    return ned_to_geodetic((n, e, 0.0), fleet.origin_lla)


def param_file_text(sysid: int, takeoff_alt_m: float, radio: bool = False) -> str:
    lines = [
        f"SYSID_THISMAV {sysid}",  # ArduPlane 4.6 and older
        f"MAV_SYSID {sysid}",  # its name from 4.7 (each release ignores the other's name)
        f"TKOFF_ALT {takeoff_alt_m:g}",
    ]
    if radio:  # SERIAL0 is the 4800 bps radio: nothing on it but what is asked (module docstring)
        lines += [f"SR0_{s} 0" for s in SR0_STREAMS]  # ArduPlane 4.6 and older
        lines += [f"MAV1_{s} 0" for s in SR0_STREAMS]  # their names from 4.7 (MAVn: SERIAL channel n - 1)
        lines += ["TERRAIN_ENABLE 0", "SERIAL1_PROTOCOL 2"]
        # SERIAL0 private (no forwarding): no TIMESYNC every 10 s and no broadcast PARAM_VALUE
        # on the radio (GCS_MAVLINK::update_send, GCS::send_to_active_channels skip private
        # channels; flown: 16 and 12 of 38 collisions in 240 s). 4.6's SERIAL0_OPTIONS bit 10,
        # which 4.7 moves into MAV1_OPTIONS (NO_FORWARD, bit 1) at first boot
        lines += [f"SERIAL0_OPTIONS {SERIAL_NO_FORWARD_OLD}", f"MAV1_OPTIONS {MAV_NO_FORWARD}"]
    return "\n".join([*lines, ""])


def radio_param_sets() -> tuple[tuple[tuple[str, ...], float], ...]:
    """SERIAL0's stream rates, 0, set in the bring-up (``gcs.bringup.BringupParams.param_sets``):
    each by its 4.6 name (SR0_*) and its 4.7 name (MAV1_*)."""
    return tuple(((f"SR0_{s}", f"MAV1_{s}"), 0.0) for s in SR0_STREAMS)


def sitl_argv(binary: Path, v: SitlVehicle, param_file: Path) -> list[str]:
    lat, lon, alt = v.home_lla
    return [
        str(binary),
        "--model",
        "plane",
        "--speedup",
        "1",
        "-I",
        str(v.instance),
        "--home",
        f"{lat:.8f},{lon:.8f},{alt:.2f},{v.heading_deg % 360.0:.1f}",
        "--defaults",
        f"{DEFAULTS_ROMFS},{param_file}",
        *v.serial_args,
    ]


def start_sitl(
    kids,
    binary: Path,
    fleet,
    names: list[str],
    tmp: Path,
    takeoff_alt_m: float,
    radio_urls: dict[str, str] | None = None,
) -> list[SitlVehicle]:
    """Start one SITL process per named vehicle (module docstring); returns them in order.

    ``radio_urls``: each vehicle's SERIAL0 to its link-emu endpoint (``udpclient:HOST:PORT``)."""
    from hil.bench.truth_monitor import owned_by
    from link.transports import TransportError, open_transport

    specs = [v for v in fleet.vehicles if v.name in names]
    instances = free_instances(len(specs))
    out: list[SitlVehicle] = []
    try:
        for spec, inst in zip(specs, instances):
            scratch = tmp / f"sitl-{spec.name}"
            scratch.mkdir()
            pf = scratch / "bench.parm"
            radio_url = None if radio_urls is None else radio_urls[spec.name]
            pf.write_text(param_file_text(spec.sysid, takeoff_alt_m, radio=radio_url is not None))
            link = open_transport("tcpin:127.0.0.1:0")
            v = SitlVehicle(
                spec.name, spec.sysid, inst, home_of(fleet, spec), spec.heading_deg, scratch, link, radio_url
            )
            out.append(v)
            if len(out) > 1:  # boot phases 1/n s apart: their 1 Hz heartbeats, before the station
                time.sleep(1.0 / len(specs))  # phases them, do not key up together on a radio
            child = kids.start(f"sitl-{spec.name}", sitl_argv(binary, v, pf), cwd=str(scratch))
            link.vouch = lambda addr, pid=child.proc.pid: owned_by(pid, addr, "tcp")
    except (TransportError, OSError) as exc:
        for v in out:
            v.link.close()
        raise BenchError(f"SITL: {exc}") from None
    return out


def hold_points(fleet, names: list[str], alt_agl_m: float) -> dict[str, tuple[float, float, float]]:
    """Each vehicle's hold point: above its home (its start offset from the fleet file) at the
    takeoff altitude plus its own ``position_m`` down offset (so holds may be stacked)."""
    from link.wire.units import ned_to_geodetic

    out = {}
    for spec in fleet.vehicles:
        if spec.name in names:
            n, e, d = spec.offset_m
            lat, lon, _ = ned_to_geodetic((n, e, 0.0), fleet.origin_lla)
            out[spec.name] = (lat, lon, fleet.origin_lla[2] + alt_agl_m - d)
    return out


def run_bringup(
    transports: dict[str, object],
    vehicles: list[SitlVehicle],
    params,
    holds: dict[str, tuple[float, float, float]] | None,
    kids,
    note=print,
    timeout_s: float = BRINGUP_TIMEOUT_S,
    stop=lambda: False,
):
    """Drive ``gcs.bringup`` over the open transports until every vehicle is READY.

    Returns the :class:`gcs.bringup.Bringup` (its ``engagement()`` is where they are). Raises
    BenchError on the timeout or when a SITL process dies."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from gcs.bringup import Bringup, VehicleBringup

    class _Sink:
        def write(self, data):  # pymavlink's file: unused, the caller writes the bytes
            return len(data)

    mav = mavlink.MAVLink(_Sink(), srcSystem=255, srcComponent=190)
    parsers = {v.name: mavlink.MAVLink(None, srcSystem=255, srcComponent=190) for v in vehicles}
    for p in parsers.values():
        p.robust_parsing = True
    bring = Bringup(
        [VehicleBringup(v.name, v.sysid, None if holds is None else holds[v.name]) for v in vehicles],
        params,
        mav,
    )
    by_sysid = {v.sysid: v.name for v in vehicles}
    t0 = time.monotonic()
    last = {}
    heartbeat = mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    next_hb = 0.0
    while not bring.ready:
        now = time.monotonic() - t0
        if now > timeout_s:
            raise BenchError(f"bring-up: not ready after {timeout_s:g} s: {bring.states()}")
        if stop():
            raise BenchError("bring-up: stopped")
        dead = kids.dead()
        if dead is not None:
            raise BenchError(f"bring-up: {dead.died()}")
        for name, t in transports.items():
            data = t.read(0.02)
            if not data:
                continue
            for msg in parsers[name].parse_buffer(data) or []:
                if msg.get_type() != "BAD_DATA":
                    bring.on_message(msg, now)
        if now >= next_hb:
            next_hb = now + 1.0
            for t in transports.values():
                t.write(heartbeat.pack(mav))
        for sysid, msgs in bring.commands(now).items():
            t = transports[by_sysid[sysid]]
            for m in msgs:
                t.write(m.pack(mav))
        states = bring.states()
        if states != last:
            note("bring-up: " + ", ".join(f"{k} {s}" for k, s in states.items()) + f" ({now:.0f} s)")
            last = states
    return bring


def engagement_centre_ned(bring, origin_lla) -> tuple[float, float, float]:
    """The formation's centre at the engagement: the vehicles' centroid, NED from the origin."""
    from link.wire.units import geodetic_to_ned

    pts = [geodetic_to_ned(*lla, origin_lla) for lla in bring.engagement()]
    n = len(pts)
    return tuple(sum(p[k] for p in pts) / n for k in range(3))


class SimStateTap:
    """A SITL vehicle's transport, read through: every SIM_STATE frame in the bytes the station
    reads is also handed to ``on_state(sysid, lla, vel_ned, roll_rad)`` (the truth channel).

    Everything else is the wrapped transport's (the station's selector, writes, stats)."""

    def __init__(self, transport, on_state) -> None:
        from pymavlink.dialects.v20 import ardupilotmega as mavlink

        self._t = transport
        self._on_state = on_state
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self.frames = 0

    def __getattr__(self, name):
        return getattr(self._t, name)

    def read(self, timeout_s: float = 0.0, max_bytes: int | None = None) -> bytes:
        data = self._t.read(timeout_s, max_bytes)
        if data:
            for msg in self._parser.parse_buffer(data) or []:
                if msg.get_type() == "SIM_STATE":
                    self.frames += 1
                    # ArduPilot sends degrees x 1e7 in both lat and lat_int (SIM::sim_state_send)
                    lat = (msg.lat_int or msg.lat) * 1e-7
                    lon = (msg.lon_int or msg.lon) * 1e-7
                    self._on_state(
                        msg.get_srcSystem(), (lat, lon, float(msg.alt)), (msg.vn, msg.ve, msg.vd), msg.roll
                    )
        return data
