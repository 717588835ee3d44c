"""The real-time ground station: ``gcs --fleet FILE`` without ``--lockstep``.

A thin IO shell (DESIGN "Sans-IO cores, thin runners") around two sans-IO cores: the
``GroundEndpoint`` (``gcs/ground_endpoint.py``: bytes <-> reports, setpoints, heartbeats, the
mode switch) and the ``FormationGuidance`` (``gcs/formation.py``: Eqs. 1-8 and 4-5). It owns the
clock, the transports and the terminal, nothing else.

Clock. Station time is ``(time.monotonic() - t0) * speedup`` (``--speedup K`` to match
``firmware-model --speedup K``); every rate and timeout is in station (simulated) seconds. The
formation schedule runs on the vehicles' clock: its t = 0 is the first reporting vehicle's boot
(``GroundEndpoint.formation_time``), since the fleet file places the vehicles at t = 0. With
``RealtimeParams.rt_priority`` (``--rt-priority N``) the loop runs under SCHED_FIFO while it
flies (``link.loop.fifo_priority``): another process on the same cores, such as a browser
drawing the live view, then waits for the loop instead of the loop for it.

Transports (``link.transports.open_transport``), one per distinct URL:

- each vehicle's ``[[vehicle]] gcs_url`` from the fleet file, or ``--connect NAME=URL``;
- or one ``--listen URL`` shared by every vehicle without its own: frames are told apart by
  their sysid. On a ``udpin:`` socket (shared or not) each vehicle's address is the one its
  sysid is bound to (``gcs/ground_intake.py`` "Identities": its first HEARTBEAT, or first signed
  frame; frames of that sysid from elsewhere are counted, dropped and raise an alarm, printed
  as an ``ALARM`` line) and the ground sends that vehicle's frames there (it sets the
  transport's ``peer`` before writing); broadcasts (the heartbeat) go to every bound address.
  Frames for a vehicle not bound yet on a udpin socket are counted (``unrouted_bytes``) and
  dropped.
- Reads are budgeted per turn and transport, in bytes parsed and wall time as well as in reads
  (:data:`READ_BYTES_PER_TURN`, :data:`READ_WALL_S_PER_TURN`, :data:`READS_PER_TURN`), so that
  a flood of bytes waits in (or overflows) the kernel buffer instead of starving guidance; a
  datagram larger than any vehicle sends (:data:`MAX_DATAGRAM_BYTES`) is dropped unparsed and
  counted (``oversize_datagrams``).

(``firmware-model`` reads ``[[vehicle]] firmware_url``, its own end of the same link.)

Mirrors (``--mirror URL``, ``gcs/mirror.py``): more transports that get a copy of every frame
the ground accepted from the fleet, as mavlink-router shares a link; what arrives from them is
refused and counted (an ``ALARM`` line for the first of each message name) unless
``--mirror-allow-commands``, and then routed to the vehicle it targets like the station's own.

Each turn: wait (``link.loop``) until the next guidance update, the ground's next event, or bytes;
feed bytes to the GroundEndpoint; at each guidance update (``[guidance] rate_hz``) hand the new
reports to the station and, once every vehicle has reported, send the setpoints; write what
``GroundEndpoint.poll`` returns; once per wall second print one status line per vehicle.

Outputs: ``telemetry.tlog`` in ``--out`` as the run goes (every frame received and sent,
wall-clock stamps), and :meth:`RealtimeStation.record`, what the station saw, from which the
composition layer writes ``summary.json`` in the lockstep run's schema (``hil/summary.py``).
"""

from __future__ import annotations

import math
import selectors
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from gcs.config import StationConfig
from gcs.formation import FormationGuidance
from gcs.ground_endpoint import RADIO_SYSID, GroundEndpoint, GroundParams
from gcs.ground_vehicle import NETWORK_STRIDE, vehicle_key
from gcs.shape import centroid_offset, shape_components, shape_targets
from gcs.tlog import TlogWriter
from gcs.update_record import UpdateRecord
from link.loop import SpeedupClock, TickStats, fifo_priority, open_selector, wait
from link.validate import Check, ParamError

# What one loop turn reads from one transport, at most: the reading is budgeted so that bytes
# arriving faster than they can be parsed (a flood, a babbling peer) wait in the kernel buffer
# (or are dropped there) instead of starving the guidance updates. Parsing costs ~0.4 ms per KB.
READS_PER_TURN = 64  # datagrams or chunks read
READ_BYTES_PER_TURN = 16 * 1024  # bytes handed to the parser: ~6 ms, and ~50 vehicles' frames
READ_WALL_S_PER_TURN = 0.004  # wall seconds spent reading and parsing
# A datagram from a vehicle is one loop tick's frames (a few MAVLink frames of at most 280 B
# each, signed), or a radio's delivery of at most its UART out buffer (1024 B, link-emu): one
# larger than this is not from a vehicle, and is dropped before parsing (and counted).
MAX_DATAGRAM_BYTES = 2048
ALARM_LINES_KEEP = 10  # the latest alarm lines, for the web view (gcs/web)
MESSAGES_KEEP = 2048  # received messages held between two guidance updates for the web view


class RealtimeError(ParamError):
    """A bad argument for the real-time station: the one line to print before exiting with 2."""


@dataclass(frozen=True)
class RealtimeParams:
    """How the real-time station runs."""

    speedup: float = 1.0  # station seconds per wall second
    duration_s: float | None = None  # stop after this many station seconds; None: until stopped
    status_every_s: float = 1.0  # wall seconds between status blocks (0: none)
    # The bench (hil/bench) gives the station and the vehicles it spawns one epoch: station
    # time 0 is time.monotonic() = start_wall_s, and the vehicles' boot clock is the station's
    # (clock_offset_s = 0, as in lockstep). None: now, and the offset is estimated.
    start_wall_s: float | None = None
    clock_offset_s: float | None = None
    # the slotted schedule (gcs.ground_endpoint.GroundParams.slotted), as the vehicles fly it
    slotted: bool = False
    # ask the vehicles for the fleet's position rate (False: they were started with it)
    request_position_rate: bool = True
    # the loop under SCHED_FIFO at this priority while it flies (link.loop.fifo_priority);
    # None: the default scheduler
    rt_priority: int | None = None

    def __post_init__(self) -> None:
        check = Check(self, error=RealtimeError)
        check.number("speedup", gt=0, label="argument --speedup:")
        check.number("duration_s", gt=0, optional=True, label="argument --duration:")
        check.number("status_every_s", ge=0)
        if self.rt_priority is not None and not 1 <= self.rt_priority <= 99:
            raise RealtimeError(f"argument --rt-priority: {self.rt_priority} is not within 1..99")


@dataclass
class Port:
    """One open transport and the vehicles behind it, all of one MAVLink network."""

    url: str
    transport: object  # link.transports.Transport
    names: list[str]
    sysids: list[int]
    peers: dict[int, tuple] = field(default_factory=dict)  # vehicle key -> its bound address (udpin)
    network: int = 0  # the MAVLink network of its vehicles (an index: StationConfig.networks)
    unrouted_bytes: int = 0
    oversize_datagrams: int = 0  # larger than MAX_DATAGRAM_BYTES: dropped unparsed
    oversize_bytes: int = 0
    parsed_bytes: int = 0  # handed to the ground endpoint
    last_turn_bytes: int = 0  # of them in the latest turn that read this port
    max_turn_bytes: int = 0  # the most in one turn
    budget_stops: int = 0  # turns whose read budget (bytes or time) left data for the next

    def __post_init__(self) -> None:
        if self.demux:  # replies go to the bound addresses, never to whoever sent last
            self.transport.follow_sender = False

    @property
    def keys(self) -> list[int]:
        """Its vehicles' keys (``gcs.ground_vehicle.vehicle_key``), in ``sysids`` order."""
        return [vehicle_key(self.network, s) for s in self.sysids]

    @property
    def demux(self) -> bool:
        """A server socket: replies must be addressed per vehicle (to its bound address)."""
        return self.transport.scheme == "udpin"


def resolve_urls(
    config, connect: dict[str, str], listen: str | None, network_listen: dict[int, str] | None = None
) -> dict[str, str]:
    """Vehicle name -> URL: ``--connect`` over ``[[vehicle]] gcs_url`` over its network's
    ``[[network]] listen`` (``network_listen``: network index -> URL) over ``--listen``."""
    network_listen = network_listen or {}
    names = [v.name for v in config.vehicles]
    for name in connect:
        if name not in names:
            raise RealtimeError(
                f"argument --connect: no vehicle named {name!r} in {config.source} "
                f"(vehicles: {', '.join(names)})"
            )
    urls = {}
    for v in config.vehicles:
        url = connect.get(v.name) or v.url or network_listen.get(v.network) or listen
        if not url:
            raise RealtimeError(
                f"{config.source}: [[vehicle]] {v.name}: no connect URL; give it a gcs_url, "
                f"or --connect {v.name}=URL, or --listen URL for every vehicle"
            )
        urls[v.name] = url
    return urls


def group_by_url(config, vehicles, urls: dict[str, str]) -> list[tuple[str, list]]:
    """(URL, its vehicles) for each distinct URL; a URL is one network's (RealtimeError if the
    vehicles of two networks would share one transport: their sysids could not be told apart).
    A server socket on port 0 ("any port") is opened once per network: each network gets its own."""
    groups: dict[tuple[str, int | None], list] = {}
    for v in vehicles:
        url = urls[v.name]
        any_port = url.startswith("udpin:") and url.endswith(":0")
        groups.setdefault((url, v.network if any_port else None), []).append(v)
    for (url, _), vs in groups.items():
        nets = sorted({v.network for v in vs})
        if len(nets) > 1:
            names = [config.networks[k] if k < len(config.networks) else str(k) for k in nets]
            raise RealtimeError(
                f"{config.source}: {url} would carry the vehicles of networks {', '.join(names)}: "
                "one transport is one MAVLink network (give each network its own listen URL)"
            )
    return [(url, vs) for (url, _), vs in groups.items()]


def open_url_ports(config, vehicles, urls: dict[str, str]) -> list[Port]:
    """Open one transport per distinct URL of ``vehicles`` (``group_by_url``; raises
    ``link.transports.TransportError``, or RealtimeError if a URL would carry two networks);
    what was opened is closed again when one fails."""
    from link.transports import open_transport

    ports: list[Port] = []
    try:
        for url, vs in group_by_url(config, vehicles, urls):
            ports.append(
                Port(
                    url,
                    open_transport(url),
                    [v.name for v in vs],
                    [v.sysid for v in vs],
                    network=vs[0].network,
                )
            )
    except Exception:
        for p in ports:
            p.transport.close()
        raise
    return ports


def open_ports(config, urls: dict[str, str]) -> list[Port]:
    """Open one transport per distinct URL of the fleet's vehicles (``open_url_ports``)."""
    return open_url_ports(config, config.vehicles, urls)


class RealtimeStation:
    """Fly ``config`` over ``ports`` in real time.

    Parameters
    ----------
    config : gcs.config.StationConfig
    ports : list of Port
    params : RealtimeParams
    out_dir : path
        Created if needed; ``telemetry.tlog`` is written as the run goes.
    stream : text file
        Where the status lines go (stdout).
    clock, wall : callables
        Monotonic seconds and Unix time (injectable for tests).
    """

    def __init__(
        self,
        config: StationConfig,
        ports: list[Port],
        params: RealtimeParams,
        out_dir,
        stream=sys.stdout,
        clock=time.monotonic,
        wall=time.time,
        signing=None,
        mirrors=(),
    ) -> None:
        self.config = config
        self.ports = ports
        self.params = params
        self.out_dir = Path(out_dir)
        self.stream = stream
        self.clock = clock
        self.settings = s = config.link  # checked when the fleet was loaded
        self.out_dir.mkdir(parents=True, exist_ok=True)
        _warm_up(config)  # before the clock starts: the first update must not wait for a compiler
        # each phase's target rho for the shape error (the field's equilibrium; gcs/shape.py)
        self.shape_targets = shape_targets([v.offset_m for v in config.vehicles], config.phases)
        self.model_clock = SpeedupClock(params.speedup, clock)  # station time 0 is now
        self.wall = wall
        self.wall0 = wall()
        self.tlog = TlogWriter.open(self.out_dir / "telemetry.tlog", self.wall0, 1.0 / params.speedup)
        polled = s.reports == "polled"
        gp = GroundParams.for_link(
            s,
            # polled reports: no stream is asked for, the ground polls (gcs/report_polls.py)
            request_position_rate_hz=s.position_rate_hz
            if params.request_position_rate and not polled
            else None,
            poll_reports=polled,
            vehicle_heartbeat_interval_s=1.0 / s.vehicle_heartbeat_rate_hz if polled else None,
            # polled: each report is answered on receipt, as a probe's ATTITUDE is, so the clock
            # offset comes from the reports; probes sent outside the slots were answered by every
            # plane at once (collisions through the MU-2 model, ArduPlane SITL)
            clock_probes=0 if polled else GroundParams.clock_probes,
            clock_offset_s=params.clock_offset_s,
            slotted=params.slotted,
        )
        self.ground = GroundEndpoint.from_config(config, gp, now_s=0.0, tlog=self.tlog, signing=signing)
        self.station = FormationGuidance(config)
        if params.start_wall_s is not None:
            self.start_at(params.start_wall_s)
        # the port of each vehicle key (gcs.ground_vehicle.vehicle_key: network * 256 + sysid;
        # the sysid on a station of one network)
        self.by_key = {key: p for p in ports for key in p.keys}
        # each demux port's vehicles heard since its routes were last updated, with their place
        # in its sysids: a turn updates the routes of those only, not of every vehicle behind it
        self._route_of = {key: (k, j) for k, p in enumerate(ports) if p.demux for j, key in enumerate(p.keys)}
        self._routes_pending: list[set] = [set() for _ in ports]
        self.sel = open_selector(p.transport.fileno() for p in ports)
        for k, p in enumerate(ports):
            self.sel.register(p.transport.fileno(), selectors.EVENT_READ, k)
        self._stop = False
        self.period_s = 1.0 / config.guidance_rate_hz
        self._next_guidance_s = 0.0
        # one row per guidance update, from the station's view (dead-reckoned reports), in
        # columns (gcs/update_record.py)
        self.updates = UpdateRecord(len(config.vehicles))
        self.last_step = None
        self.late_updates = 0
        self.guidance_timing = TickStats(period_s=self.period_s)  # station seconds
        self.now_s = 0.0
        self._seen_states = {v.name: (v.state.name, False) for v in self.ground.vehicles}
        # observers of each guidance update: hook(station, step, now_s), after the setpoints are
        # routed (the web view, gcs/web); they must return at once
        self.update_hooks: list = []
        self.alarm_lines: deque = deque(maxlen=ALARM_LINES_KEEP)  # {"t_s", "who", "kind", "text"}
        self.keep_messages = False  # hold the received messages for take_messages()
        self._messages: list = []
        # read-only copies of the vehicles' traffic for other ground software (gcs/mirror.py)
        self.mirrors = list(mirrors)
        for m in self.mirrors:
            self.add_reader(m.transport.fileno(), lambda now, m=m: self._read_mirror(m, now))

    def start_at(self, start_wall_s: float) -> None:
        """Make station time 0 the ``clock()`` time ``start_wall_s``: the bench's one epoch for
        the station and the vehicles it spawned (call it after construction, which warms up for
        up to seconds, and before :meth:`run`). The formation's t = 0 is then station time 0
        whoever reports first (a connected real airframe booted long before)."""
        self.model_clock.anchor(0.0, start_wall_s)
        self.wall0 = self.wall() - (self.clock() - start_wall_s)
        self.tlog.epoch_s = self.wall0
        self.ground.fix_epoch(0.0)

    def stop(self) -> None:
        """Return from :meth:`run` at the next turn (safe from a signal handler)."""
        self._stop = True

    def station_now(self) -> float:
        return self.model_clock.now_s()

    # -- IO ------------------------------------------------------------------------------------
    def _route(self, out: dict[int, bytes], box: dict) -> None:
        for key, data in out.items():
            if not data:
                continue
            if key == 0:
                for p in self.ports:
                    if p.demux:
                        if not p.peers:
                            p.unrouted_bytes += len(data)
                        for addr in dict.fromkeys(p.peers.values()):
                            box.setdefault((id(p), addr), (p, addr, bytearray()))[2].extend(data)
                    else:
                        box.setdefault((id(p), None), (p, None, bytearray()))[2].extend(data)
                continue
            p = self.by_key.get(key)
            if p is None:
                continue
            if p.demux:
                addr = p.peers.get(key)
                if addr is None:
                    p.unrouted_bytes += len(data)
                    continue
                box.setdefault((id(p), addr), (p, addr, bytearray()))[2].extend(data)
            else:
                box.setdefault((id(p), None), (p, None, bytearray()))[2].extend(data)

    @staticmethod
    def _flush(box: dict) -> None:
        for p, addr, data in box.values():
            if addr is not None:
                p.transport.peer = addr
            p.transport.write(bytes(data))

    def add_reader(self, fileobj, callback) -> None:
        """Also wait on ``fileobj`` and call ``callback(now_s)`` when it is readable."""
        self.sel.register(fileobj, selectors.EVENT_READ, ("extra", callback))

    def _read(self, ready, now: float) -> None:
        for key, _ in ready:
            if isinstance(key.data, tuple):
                key.data[1](now)
                continue
            p = self.ports[key.data]
            for vkey in self._read_port(key.data, p, now):
                where = self._route_of.get(vkey)
                if where is not None:
                    self._routes_pending[where[0]].add(where[1])
            if p.demux and self._routes_pending[key.data]:  # route to the addresses the ground has bound
                pending = self._routes_pending[key.data]
                order = sorted(pending)
                pending.clear()
                base = p.network * NETWORK_STRIDE
                for vkey in (base + p.sysids[j] for j in order):  # a binding changes only when heard
                    src = self.ground.bound_source(vkey)
                    if src is not None and src[0] == key.data:
                        p.peers[vkey] = src[1]
                    else:
                        p.peers.pop(vkey, None)
        alarms = self.ground.take_alarms()
        for when, who, kind, text in alarms:
            self._out(f"[{when:7.2f} s] ALARM {who} {kind}: {text}")
            self.alarm_lines.append({"t_s": when, "who": str(who), "kind": kind, "text": text})
        if alarms:
            self.stream.flush()

    def _read_port(self, index: int, p: Port, now: float) -> set:
        """Read ``p`` within the turn's budget: READS_PER_TURN reads, READ_BYTES_PER_TURN bytes
        parsed, READ_WALL_S_PER_TURN wall seconds; oversize datagrams are dropped unparsed.
        Returns the vehicle keys (``gcs.ground_vehicle.vehicle_key``) of the messages decoded."""
        heard: set = set()
        t = p.transport
        datagram = getattr(t, "datagram", False)
        budget = READ_BYTES_PER_TURN
        deadline = time.monotonic() + READ_WALL_S_PER_TURN
        parsed = 0
        for _ in range(READS_PER_TURN):
            data = t.read(0.0) if datagram else t.read(0.0, budget - parsed)
            if not data:
                break
            if datagram and len(data) > MAX_DATAGRAM_BYTES:
                p.oversize_datagrams += 1
                p.oversize_bytes += len(data)
            else:
                msgs = self.ground.receive(data, now, (index, t.last_source if p.demux else None), p.network)
                base = p.network * NETWORK_STRIDE
                heard.update(base + m.get_srcSystem() for m in msgs)
                if self.keep_messages and len(self._messages) < MESSAGES_KEEP:
                    self._messages.extend(msgs)
                if self.mirrors:
                    self._mirror_out(index, p, msgs)
                parsed += len(data)
            if parsed >= budget or time.monotonic() >= deadline:
                p.budget_stops += 1
                break
        p.parsed_bytes += parsed
        p.last_turn_bytes = parsed
        p.max_turn_bytes = max(p.max_turn_bytes, parsed)
        return heard

    # -- mirrors (gcs/mirror.py) ------------------------------------------------------------------
    def _mirror_out(self, index: int, p: Port, msgs: list) -> None:
        """Copy to every mirror the frames of ``msgs`` that the ground accepted as the fleet's:
        a vehicle's sysid of this port, from the address it is bound to; or the radio's status."""
        source = (index, p.transport.last_source) if p.demux else None
        for msg in msgs:
            src = msg.get_srcSystem()
            key = vehicle_key(p.network, src)
            if self.by_key.get(key) is p:
                if source is not None and self.ground.bound_source(key) != source:
                    continue
            elif not (src == RADIO_SYSID and msg.get_type() == "RADIO_STATUS"):
                continue
            if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_COMMAND_ACK:
                continue  # the answer to the station's command: ground software would take it for its own
            frame = bytes(msg.get_msgbuf())
            for m in self.mirrors:
                m.copy(frame)

    def _read_mirror(self, m, now: float) -> None:
        """Frames from a mirror: refused and counted (an alarm line for the first of each
        message name), or, with ``allow_commands``, routed to the vehicle they target."""
        from gcs.mirror import target_of

        before = set(m.refused)
        items = m.take()
        for kind in sorted(set(m.refused) - before):
            text = f"{kind} refused: a mirror is read-only (--mirror-allow-commands forwards it)"
            self._out(f"[{now:7.2f} s] ALARM mirror {m.url} command_refused: {text}")
            self.alarm_lines.append(
                {"t_s": now, "who": f"mirror {m.url}", "kind": "command_refused", "text": text}
            )
        if not items:
            return
        out: dict[int, bytearray] = {}
        for msg, frame in items:
            target = target_of(msg)  # a sysid: of the first network (key = sysid), or 0 for all
            if target == 0 or target in self.by_key:
                out.setdefault(target, bytearray()).extend(frame)
        box: dict = {}
        self._route({k: bytes(v) for k, v in out.items()}, box)
        self._flush(box)

    # -- the loop ---------------------------------------------------------------------------------
    def turn(self) -> None:
        nxt = min(self._next_guidance_s, self.ground.next_event_s())
        ready = wait(self.sel, self.model_clock.wait_s(nxt))
        now = self.station_now()
        self.now_s = now
        self._read(ready, now)
        box: dict = {}
        self._route(self.ground.poll(now), box)
        if now + 1e-9 >= self._next_guidance_s:
            self._guidance(now, box)
        self._flush(box)
        for m in self.mirrors:
            m.flush()

    def _guidance(self, now: float, box: dict) -> None:
        self.guidance_timing.started(now, now - self._next_guidance_s)
        self._next_guidance_s += self.period_s
        if self._next_guidance_s <= now:  # fell a whole period behind: skip, do not burst
            self.late_updates += 1
            self._next_guidance_s = now + self.period_s
        self.ground.feed_station(self.station)
        self._route(self.ground.take_held(), box)  # slotted: what the ground held goes in this burst
        if not self.station.ready:
            return
        ft = self.ground.formation_time(now)
        step = self.station.guidance(ft)
        self._route(self.ground.commands(step, now), box)
        self.last_step = step
        self.updates.add(
            ft,
            now,
            step.rho_m - step.pattern.rho_d,
            step.rel_pos_m,
            step.centre_ned_m,
            self.ground.report_age_s(now),
        )
        for hook in self.update_hooks:
            hook(self, step, now)

    def take_messages(self) -> list:
        """The MAVLink messages received since the last call (pymavlink objects; held only while
        ``keep_messages``, at most MESSAGES_KEEP between two calls)."""
        msgs, self._messages = self._messages, []
        return msgs

    def run(self, hook=None) -> StationRecord:
        """Fly until :meth:`stop` or ``duration_s``; returns what the station saw (:meth:`record`).
        ``hook()``, if given, is called after every turn (the bench's screen and watchdog)."""
        every = self.params.status_every_s
        next_status = self.clock() + every if every > 0 else math.inf
        self._print_endpoints()
        try:
            with fifo_priority(self.params.rt_priority):
                self._fly(hook, every, next_status)
        finally:
            self.now_s = self.station_now()
            self.tlog.close()
            for m in self.mirrors:
                refused = ", ".join(f"{k} {n}" for k, n in sorted(m.refused.items())) or "none"
                self._out(
                    f"mirror {m.url}: {m.copied_frames} frames copied; received {m.received_frames} "
                    f"({m.heartbeats} heartbeats); refused {sum(m.refused.values())} ({refused}); "
                    f"forwarded {sum(m.forwarded.values())}"
                )
            if self.mirrors:
                self.stream.flush()
        return self.record()

    def _fly(self, hook, every: float, next_status: float) -> None:
        """The loop of :meth:`run`: a turn at a time until stopped or at ``duration_s``."""
        while not self._stop:
            if self.params.duration_s is not None and self.station_now() >= self.params.duration_s:
                break
            self.turn()
            self._print_changes()
            if hook is not None:
                hook()
            if self.clock() >= next_status:
                self._print_status()
                next_status += every
                if next_status <= self.clock():
                    next_status = self.clock() + every

    def close(self) -> None:
        self.ground.codec.close()  # signing: persist the last timestamp (a crash is covered by the store's bound)
        self.sel.close()
        for p in self.ports:
            p.transport.close()
        for m in self.mirrors:
            m.transport.close()

    # -- the terminal -------------------------------------------------------------------------------
    def _out(self, line: str) -> None:
        self.stream.write(line + "\n")

    def _print_endpoints(self) -> None:
        for p in self.ports:
            for name in p.names:
                self._out(f"{name} {p.transport.endpoint}")
        for m in self.mirrors:
            self._out(
                f"mirror {m.url} {m.transport.endpoint}"
                + (" (commands forwarded)" if m.allow_commands else "")
            )
        self.stream.flush()

    def _print_changes(self) -> None:
        for v in self.ground.take_changed():  # not every vehicle every turn: O(what changed)
            seen = (v.state.name, v.engaged)
            if seen != self._seen_states[v.name]:
                old_state, old_engaged = self._seen_states[v.name]
                if v.engaged and not old_engaged:
                    self._out(
                        f"[{self.now_s:7.2f} s] {v.name}({v.sysid}) GUIDED (mode switch after "
                        f"{v.mode_requests} request{'s' if v.mode_requests != 1 else ''})"
                    )
                if v.state.name != old_state:
                    self._out(f"[{self.now_s:7.2f} s] {v.name}({v.sysid}) link {old_state} -> {v.state.name}")
                self._seen_states[v.name] = seen
                self.stream.flush()

    def status_lines(self) -> list[str]:
        """One line per vehicle: link state, mode, report age, radius error, shape error (the 3-D
        distance from the phase's target pattern about the centroid of the station's own reports,
        and its out-of-plane part ``h``; ``gcs/shape.py``), commanded U / psi; each line starts with the fleet's centroid offset (``c_off``)."""
        now = self.now_s
        ft = self.ground.formation_time(now)
        k = self.config.phase_index_at(ft)
        rho_d = self.config.phases[k].pattern.rho_d
        ages = self.ground.report_age_s(now)
        step = self.last_step
        if step is not None:
            in_plane, height = shape_components(
                step.rel_pos_m, step.pattern, self.shape_targets[step.phase_index]
            )
            c_off = f"{float(centroid_offset(step.rel_pos_m)):5.2f}m"
        else:
            c_off = "    -"
        lines = []
        for v in self.ground.vehicles:
            i = v.index
            mode = "-" if v.status is None else v.status.mode_name
            age = "   -  " if not math.isfinite(ages[i]) else f"{ages[i]:5.2f}s"
            if step is None:
                err = s_err = U = psi = "     -"
            else:
                err = f"{float(step.rho_m[i] - step.pattern.rho_d):+6.2f}m"
                s_err = f"{float(math.hypot(in_plane[i], height[i])):5.2f}m h {float(height[i]):+5.2f}m"
                U = f"{float(step.commands.U_mps[i]):5.2f}m/s"
                psi = f"{math.degrees(float(step.commands.psi_rad[i])):+6.1f}deg"
            lines.append(
                f"[{now:7.2f} s] t_form {ft:6.2f} phase {k} rho_d {rho_d:g} c_off {c_off} | "
                f"{v.name}({v.sysid}) {v.state.name:8s} {mode:7s} age {age} rho_err {err} "
                f"shape_err {s_err} U {U} psi {psi}"
            )
        return lines

    def _print_status(self) -> None:
        for line in self.status_lines():
            self._out(line)
        self.stream.flush()

    # -- what the run saw ---------------------------------------------------------------------
    def record(self) -> StationRecord:
        """The station's record of the run (the summary is the composition layer's:
        ``hil.summary.summarise_station_view`` gives it the lockstep run's schema)."""
        cfg = self.config
        names = [v.name for v in cfg.vehicles]
        u = self.updates
        rows = len(u)
        link = {
            "mode": cfg.link.mode,
            "mavlink_version": cfg.link.mavlink_version,
            "guidance_rate_hz": cfg.guidance_rate_hz,
            "guidance_updates": rows,
            "achieved_guidance_rate_hz": u.achieved_rate_hz(),
            "late_updates": self.late_updates,
            "lateness_s": self.guidance_timing.lateness.quantiles(suffix="_s"),
            "jitter_s": self.guidance_timing.jitter.quantiles(suffix="_s"),
            "position_rate_hz": cfg.link.position_rate_hz,
            "report_age_at_use_s": u.ages_summary(names),
            "frames": {
                "rx": self.ground.summary(self.now_s)["rx_frames_by_type"],
                "tx": dict(sorted(self.ground.tx_types.items())),
            },
            "ground": self.ground.summary(self.now_s),
            "ports": [
                {
                    "url": p.url,
                    "endpoint": p.transport.endpoint,
                    "vehicles": p.names,
                    "unrouted_bytes": p.unrouted_bytes,
                    "oversize_datagrams": p.oversize_datagrams,
                    "oversize_bytes": p.oversize_bytes,
                    "max_turn_bytes": p.max_turn_bytes,
                    "budget_stops": p.budget_stops,
                    "stats": vars(p.transport.stats),
                }
                for p in self.ports
            ],
            "telemetry_tlog_records": self.tlog.records,
        }
        if self.mirrors:
            link["mirrors"] = [m.summary() for m in self.mirrors]
        if self.ground.commander is not None:  # onboard guidance: the formation's delivery
            link["onboard"] = {"formation": self.ground.commander.summary()}
        return StationRecord(
            t_s=u.t_form_s,
            station_s=u.station_s,
            pos_form_m=u.rel_pos_m,
            centre_ned_m=u.centre_ned_m,
            radius_error_m=u.radius_error_m,
            speedup=self.params.speedup,
            station_run_s=self.now_s,
            formation_epoch_s=self.ground.epoch_s,
            link=link,
            target_rho_m=self.shape_targets,
            rows_flushed=u.flushed,
        )


@dataclass
class StationRecord:
    """What a real-time station saw, one row per guidance update (formation time ``t_s``)."""

    t_s: np.ndarray  # (T,) formation time of each update
    station_s: np.ndarray  # (T,) station time of each update
    pos_form_m: np.ndarray  # (T, n, 3) dead-reckoned report positions relative to the centre
    centre_ned_m: np.ndarray  # (T, 3)
    radius_error_m: np.ndarray  # (T, n) rho - rho_d of the pattern in force
    speedup: float
    station_run_s: float  # station seconds the run lasted
    formation_epoch_s: float | None  # station time of the formation's t = 0
    link: dict  # the station's link figures (guidance rate, lateness, report ages, frames, ground)
    # per phase, the target rho of the shape error (gcs.shape.shape_targets); () if not computed
    target_rho_m: tuple[float, ...] = ()
    # the rows before these, handed to the record's sinks (gcs/update_record.py) and not held here
    rows_flushed: int = 0


def _warm_up(config) -> None:
    """One guidance evaluation on the start positions, so the compiled kernels (numba) are
    built before the clock matters rather than at the first update."""
    st = FormationGuidance(config)
    centre = np.asarray(config.centre0_m, dtype=float)
    pos = np.array([centre + np.asarray(v.offset_m) for v in config.vehicles])
    vel = np.tile(config.phases[0].pattern.centre_velocity_ned_mps, (len(pos), 1))
    st.report_all(0.0, pos, vel)
    st.guidance(0.0)
