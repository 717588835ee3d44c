"""The ground station's MAVLink face: ``GroundEndpoint``, sans-IO, for every vehicle of a fleet.

Owns what the ground says and hears on the wire; every field meaning and scaling is the wire
contract's (``link/wire.py``), used, never redefined. It never touches a socket or a clock: the
runner (``hil/lockstep/mavlink_link.py`` on the virtual clock, ``gcs/realtime_station.py`` on
``time.monotonic()``) feeds it bytes with ``receive(data, now_s)`` and sends what ``poll`` and
``commands`` return. ``now_s`` is the station clock.

Heard (from any vehicle, one byte stream or many; frames are told apart by their sysid):

- HEARTBEAT (compid 1): armed / guided / failsafe (``wire.decode_heartbeat``) -> link state
  (``gcs/link_state.py``) and the mode switch's progress.
- GLOBAL_POSITION_INT -> a position report for ``FormationGuidance.report``: local NED from
  lat/lon/alt (``wire.geodetic_to_ned``, the fleet origin), NED velocity from vx/vy/vz.
- COMMAND_ACK to DO_SET_MODE / SET_MESSAGE_INTERVAL, STATUSTEXT (kept for the log), and
  RADIO_STATUS (the ground radio's, sysid 51: kept for the summary, and its ``txbuf`` slows the
  setpoint stream down as ArduPilot does, ``gcs/stream_slowdown.py``).
- ATTITUDE: a clock probe's answer (below).
- Everything else valid is counted as ignored; frames from sysids the fleet does not list are
  counted as ``unknown_sysid``; bad bytes are counted by cause (``wire.FrameParser``) and
  dropped. Nothing on the wire raises.

Time of validity of a report. It is the message's ``time_boot_ms`` (the fix time, on the
vehicle's clock) mapped to the station clock by a per-vehicle offset, *not* the receive time:

- known offset (``GroundParams.clock_offset_s``): the lockstep run, where vehicles and station
  share the virtual clock (offset 0), so the report age is exact;
- estimated (``clock_offset_s = None``, real time): offset = running minimum over samples of
  (receive time - time_boot). Every sample is at least the true offset plus the fastest link
  transit, so the minimum over all of them is the tightest estimate. GLOBAL_POSITION_INT
  samples also hold the fix's age when sent (GPS latency, and with a rate-driven stream a
  per-vehicle phase: measured 0.08 s apart for two vehicles of one clock, 1 m along track at
  12.5 m/s), so the ground adds clock probes: it asks each vehicle for ATTITUDE (COMMAND_LONG
  REQUEST_MESSAGE, ``clock_probes`` answers, retried every ``mode_retry_s``), whose
  ``time_boot_ms`` is the vehicle's clock when it answers. Report ages are thus
  *under*-estimated by the fastest transit (~0 on loopback, ~0.15 s through the MU-2). The
  formation clock is tied to the first vehicle that reports (its offset is the formation
  epoch: the fleet file's t = 0 is the vehicles' start), so for vehicles on one clock the bias
  is common to reports and centre; what remains is an uncompensated delay of the commands. A
  reboot (time_boot going back, confirmed by the reports after it: "Plausibility" below) restarts
  the estimate.

Sent (sysid 255, compid 190, ``wire.GCS_SYSID`` / ``GCS_COMPID``):

- HEARTBEAT at ``heartbeat_rate_hz`` (MAV_TYPE_GCS), to every vehicle (key 0 of ``poll``);
- COMMAND_LONG MAV_CMD_DO_SET_MODE (CUSTOM_MODE_ENABLED, ``wire.CUSTOM_MODE_GUIDED``) to each
  heard vehicle that the mode rule below wants in GUIDED and that is not (the first time: once
  every vehicle has reported a position, ``GroundParams.engage_together``), every
  ``mode_retry_s``, until its COMMAND_ACK (ACCEPTED) or HEARTBEAT shows guided;
- optionally COMMAND_LONG MAV_CMD_SET_MESSAGE_INTERVAL for GLOBAL_POSITION_INT
  (``request_position_rate_hz``), until acknowledged; vehicle i's first request goes out at
  i / n of the position period, and retries at whole periods, so vehicles that apply it on
  receipt report at staggered phases and do not key their radios up together;
- when the clock offset is estimated: COMMAND_LONG MAV_CMD_REQUEST_MESSAGE(ATTITUDE) to each
  heard vehicle, every ``mode_retry_s``, until ``clock_probes`` answers (the clock probes above);
- ``commands(step, now_s)``: one SET_ATTITUDE_TARGET per vehicle, ``target_system`` = its
  sysid, compid 1, ``type_mask`` = body rates ignored (7, as MAVSDK), ``q`` from
  (phi, theta, psi) by ``wire.euler_to_quaternion``, ``thrust`` = ``wire.airspeed_to_thrust(U)``
  (command profile "paper"). To a vehicle of profile "ardupilot" (``link/wire.py``, "Command
  profiles"; ``StationVehicle.command_profile``): ``type_mask`` = ``wire.TYPEMASK_ARDUPILOT``
  (body rates and throttle ignored: ArduPlane flies roll and pitch, TECS the throttle),
  ``thrust`` 0, and, in the same write, COMMAND_LONG MAV_CMD_DO_CHANGE_SPEED
  (``wire.change_speed_params(U)``) when ``gcs/speed_command.py`` says it is due (U moved by
  more than ``[guidance] speed_deadband_mps``, or the last is unacknowledged; at most once per
  ``speed_interval_s``).
  Setpoints go to every vehicle of the step, guided or not yet (PX4 wants the stream before the
  switch; ArduPlane and the emulated firmware refuse them until GUIDED).

Which vehicles it expects comes from the fleet's ``[[vehicle]]`` sysids (:meth:`from_config`).

Signing (``signing=``, a ``link.signing.LinkSigning``): everything sent is signed, one stream
per destination (link ID = target sysid, 0 for the broadcast heartbeat; with per-vehicle keys,
where no key is common, each heartbeat goes to one vehicle, in turn, on its link ID and signed
with its key: the channel carries one heartbeat per beat as before, and each vehicle hears the
station every n beats); what is received must
be correctly signed (RADIO_STATUS excepted) or it is dropped before any handler and counted
(``signing_<kind>`` in ``counters``). Each message :meth:`receive` returns carries its verdict
(``wire.signing_verdict(msg).kind == "ok"``: signed), for binding a route on the first signed
frame. The real-time station persists its timestamp next to the key (``link/signing.py``).

Identities (issue 9, item 3; ``link/peer_binding.py``). When the runner says where bytes came
from (``receive(data, now_s, source)``: the real-time station passes (port, address)), each
vehicle's sysid is bound to the source of its first binding frame: its first HEARTBEAT, or with
signing on its first correctly signed frame (``wire.signing_verdict``). Frames of that sysid
from any other source are counted per vehicle and kind (``foreign_frames_by_type``), dropped
before any handler, and raise the alarm ``foreign_source``; frames before the first binding
frame are counted (``unbound_frames_by_type``) and dropped. The binding moves to a new source
only after the bound one has been silent for ``link.peer_binding.REBIND_AFTER_S`` (a restarted
vehicle process on a new port; alarm ``rebind``). Without a source (lockstep, one byte stream)
nothing is bound. The runner routes a vehicle's frames to its bound address
(:meth:`bound_source`).

The mode rule (issue 9, item 2): the station wants every vehicle in GUIDED unless a person has
taken it over. It re-requests GUIDED from any heard vehicle whose latest HEARTBEAT (or the ACK
of its own request) shows another mode, except:

- **taken over**: an engaged vehicle left GUIDED for a mode an operator chose *and the change
  is explained*: a COMMAND_ACK (ACCEPTED) to a mode change (DO_SET_MODE, SET_MODE) addressed to
  another ground station (target sysid 251..254: ground software by convention, not ours),
  overheard within
  ``TAKEOVER_WINDOW_S`` before the HEARTBEAT that shows the new mode (ArduPilot acknowledges to
  the GCS that asked, and a shared radio carries that to every station), or the station's own
  operator said so (:meth:`take_over`, for a CLI or the fleet's tooling). It lasts until the
  vehicle is back in GUIDED (handed back), reboots (a new clock timeline, below), or
  :meth:`hand_back`. Alarm ``taken_over``;
- **the wings-level command-loss failsafe** (HEARTBEAT CRITICAL with CRUISE, FS_LONG_ACTN 0) of
  an engaged vehicle: the next setpoint resumes it, no mode switch is needed.

So a vehicle never engaged is engaged whatever it reports; a restarted vehicle (back in CRUISE),
one whose GUIDED was a forged HEARTBEAT, and one switched to CRUISE by an unexplained command (a
third process, or a command from sysid 255 that was not ours) are asked again (alarm
``mode_lost``). A vehicle whose failsafe chose LOITER or RTL (FS_LONG_ACTN 2 / 1: CRITICAL with
LOITER / RTL) is recovering, not taken over: it is asked for GUIDED again as long as it is heard,
so as soon as its link is live again. Limits: an operator's change the station cannot hear
explained (another GCS on a separate link) is fought until the station is told
(:meth:`take_over`); an unsigned forger commanding as another GCS sysid is indistinguishable
from an operator (with signing the vehicle refuses its command in the first place).

Plausibility (issue 9, item 4): every GLOBAL_POSITION_INT passes ``gcs/plausibility.py`` (range,
jump against the vehicle's maximum airspeed, time_boot_ms monotonic with a reboot told apart from
a forgery). A refused report is counted by reason (``rejected_positions_by_reason``), raises the
alarm ``position_rejected``, and is not followed: the last accepted report stays the one
dead-reckoned and the stale timeout runs from it. ATTITUDE clock probes more than the gate's
tolerance ahead of the clock offset are refused the same way (``rejected_probes``). A confirmed
new timeline (a reboot) restarts the clock-offset estimate (with a known offset that vehicle's
is estimated from then on), freezes the formation epoch if it was that vehicle's, and ends a
takeover (alarm ``reboot``).

Alarms are counted by kind (``alarm_counts``); one line per vehicle and kind at most every
``ALARM_PERIOD_S`` goes to :meth:`take_alarms` (the real-time station prints them), and the
latest ``ALARMS_KEEP`` lines to the summary.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass, field

import numpy as np

from gcs.config import StationConfig, StationLink
from gcs.guidance import GuidanceParams
from gcs.link_state import LinkEvent, LinkState, LinkStateMachine
from gcs.plausibility import PlausibilityParams, ReportGate
from gcs.speed_command import SpeedCommands
from gcs.stream_slowdown import StreamSlowdown
from link import wire
from link.peer_binding import ACCEPT, BOUND, FOREIGN, REBOUND, PeerBinding
from link.wire import mavlink

RADIO_SYSID = 51  # SiK-style RADIO_STATUS source (link/radio/radio_status.py; confirmed SiK '3')
STALE_PERIODS = 2.5  # assumed: a slow position stream is stale after this many missed periods
STATUSTEXT_KEEP = 20  # per vehicle, for the summary
TAKEOVER_WINDOW_S = 3.0  # assumed: an operator's mode ACK explains a HEARTBEAT this much later (1 Hz)
ALARM_PERIOD_S = 1.0  # one alarm line per vehicle and kind at most this often (all are counted)
ALARMS_KEEP = 32  # latest alarm lines kept for the summary
_MODE_COMMANDS = (mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAVLINK_MSG_ID_SET_MODE)  # what a mode ACK answers

GROUND_COUNTERS = (
    "unknown_sysid",  # valid frames from a sysid the fleet does not list
    "ignored_messages",  # valid frames the ground has no use for
    "acks_for_others",  # COMMAND_ACKs addressed to another ground station
    "positions",
    "rejected_positions",  # GLOBAL_POSITION_INT refused by the plausibility gates (by reason per vehicle)
    "rejected_probes",  # ATTITUDE clock probes ahead of the clock offset
    "foreign_source_frames",  # frames of a bound vehicle's sysid from another source, dropped
    "unbound_frames",  # frames of a vehicle before its first binding frame, dropped
    "heartbeats",
    "tx_frames",
    "tx_bytes",
)


@dataclass(frozen=True)
class GroundParams:
    """How the ground's MAVLink endpoint behaves (defaults and their sources)."""

    stale_after_s: float = 1.5  # assumed: 7 missed 5 Hz fixes; the runner raises it for slow streams
    heartbeat_rate_hz: float = 1.0  # confirmed: MAVLink microservice convention, 1 Hz
    mode_retry_s: float = 1.0  # assumed: the brief's 1 Hz retry (MAVSDK retries commands at ~1 s)
    mavlink_version: int = 2  # confirmed: what the vehicles speak by default (link/wire.py)
    clock_offset_s: float | None = None  # vehicle boot clock -> station clock; None: estimate it
    request_position_rate_hz: float | None = None  # ask vehicles for this GLOBAL_POSITION_INT rate
    clock_probes: int = 3  # assumed: ATTITUDE answers per vehicle for the offset estimate (0: none)
    # True: GUIDED is asked of the vehicles only once every one of them has reported a position,
    # which is when the station can guide them all (gcs.formation.FormationGuidance.ready): a
    # vehicle switched earlier sits in GUIDED with no setpoint and reaches its command-loss
    # failsafe (measured over the MU-2 at 1 Hz: 6 failsafes in 20 seeds, all in the first 4 s).
    engage_together: bool = True
    # True: the slotted schedule (link/stream_phases.py). The ground transmits only in its
    # guidance burst: what poll() produces is held and handed over by take_held(), which the
    # runner calls at every guidance update and sends with that update's setpoints; and
    # setpoints go only to vehicles that are guided, so that the burst that carries the mode
    # switch is no longer than the budget's (the setpoints start at the next update).
    slotted: bool = False
    # ArduPilot's adaptive flow control (gcs/stream_slowdown.py): the ground radio's RADIO_STATUS
    # txbuf slows the setpoint stream down when the modem's buffer fills, never to a gap longer
    # than backoff_gap_max_s (assumed: three quarters of the emulated firmware's 2 s command-loss
    # timeout, EndpointParams.failsafe_timeout_s)
    radio_backoff: bool = True
    backoff_gap_max_s: float = 1.5

    def __post_init__(self) -> None:
        for name in ("stale_after_s", "heartbeat_rate_hz", "mode_retry_s", "backoff_gap_max_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ValueError(f"ground.{name} must be a finite number > 0; got {v!r}")
        if self.mavlink_version not in (1, 2):
            raise ValueError(f"ground.mavlink_version must be 1 or 2; got {self.mavlink_version!r}")
        c = self.clock_offset_s
        if c is not None and not (isinstance(c, (int, float)) and math.isfinite(c)):
            raise ValueError(f"ground.clock_offset_s must be a finite number or None; got {c!r}")
        r = self.request_position_rate_hz
        if r is not None and not (isinstance(r, (int, float)) and math.isfinite(r) and r > 0):
            raise ValueError(f"ground.request_position_rate_hz must be > 0 or None; got {r!r}")
        if (
            isinstance(self.clock_probes, bool)
            or not isinstance(self.clock_probes, int)
            or self.clock_probes < 0
        ):
            raise ValueError(f"ground.clock_probes must be an integer >= 0; got {self.clock_probes!r}")

    @classmethod
    def for_link(cls, link: StationLink, **changes) -> GroundParams:
        """The ground's parameters for a fleet's link, the same in lockstep and real time.

        Heartbeat rate and MAVLink version come from the ``[link]`` table; the stale timeout
        is raised for slow position streams to ``STALE_PERIODS`` missed report periods (never
        below the default). ``changes`` set the runner's own fields (the clock offset, the
        position-rate request).
        """
        rate = link.position_rate_hz
        stale = cls.stale_after_s if rate is None else max(cls.stale_after_s, STALE_PERIODS / rate)
        return cls(
            stale_after_s=stale,
            heartbeat_rate_hz=link.ground_heartbeat_rate_hz,
            mavlink_version=link.mavlink_version,
            **changes,
        )


@dataclass
class PositionReport:
    """One decoded GLOBAL_POSITION_INT, ready for the station."""

    time_station_s: float  # time of validity on the station clock
    received_s: float
    boot_s: float  # time_boot_ms / 1000 on the vehicle's clock
    pos_ned_m: np.ndarray  # (3,)
    vel_ned_mps: np.ndarray  # (3,)


@dataclass
class VehicleLink:
    """Everything the ground knows about one vehicle's link."""

    index: int
    name: str
    sysid: int
    link: LinkStateMachine
    status: wire.VehicleStatus | None = None
    heard_s: float | None = None  # last valid frame of any kind
    last_heartbeat_s: float | None = None
    last_position_rx_s: float | None = None
    report: PositionReport | None = None
    report_new: bool = False
    offset_s: float | None = None  # station time - vehicle boot time (known, or the running minimum)
    offset_from: str | None = None  # "known" | "probe" | "position": the sample that set it
    probe_samples: int = 0
    probe_requests: int = 0
    probe_next_s: float = 0.0
    engaged: bool = False  # seen guided (ACK ACCEPTED or HEARTBEAT) at least once
    engaged_s: float | None = None
    guided_now: bool = False  # the latest word (HEARTBEAT, or our mode request's ACK): in GUIDED
    mode_request_open: bool = False  # a GUIDED request of ours awaits its answer
    reengagements: int = 0  # back in GUIDED after having left it
    mode_lost: int = 0  # left GUIDED without an explanation (asked again)
    taken_over: str | None = None  # why a person has it (the mode rule): not asked for GUIDED
    takeovers: int = 0
    foreign_mode_ack: tuple | None = None  # (now_s, gcs sysid) of an ACCEPTED mode change for another GCS
    gate: ReportGate | None = None
    binding: PeerBinding = field(default_factory=PeerBinding)
    rejected: Counter = field(default_factory=Counter)  # plausibility reason -> refused reports
    new_timelines: int = 0  # confirmed reboots (time_boot_ms restarted)
    offset_known: bool = True  # GroundParams.clock_offset_s applies (until a reboot)
    alarm_s: dict = field(default_factory=dict)  # alarm kind -> last line's time (rate limit)
    mode_next_s: float = 0.0
    mode_requests: int = 0
    mode_acks: Counter = field(default_factory=Counter)  # MAV_RESULT -> count
    stream_done: bool = False
    stream_next_s: float = 0.0
    stream_requests: int = 0
    stream_result: int | None = None
    setpoints_sent: int = 0
    rx_types: Counter = field(default_factory=Counter)
    statustexts: deque = field(
        default_factory=lambda: deque(maxlen=STATUSTEXT_KEEP)
    )  # (now_s, severity, text)

    @property
    def state(self) -> LinkState:
        return self.link.state


def _gcs_heartbeat(mav) -> object:
    return mav.heartbeat_encode(
        mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
    )


class GroundEndpoint:
    """The ground's end of the MAVLink link to the vehicles ``(name, sysid)``, in fleet order.

    Parameters
    ----------
    vehicles : sequence of (name, sysid)
        Index i is the station's vehicle i.
    origin_lla : (lat_deg, lon_deg, alt_m)
        The fleet origin: local NED is relative to it.
    params : GroundParams
    now_s : float
        Station time at start (first heartbeat due then).
    tlog : gcs.tlog.TlogWriter, optional
        Every frame received and sent is appended, stamped with the station time.
    facts : sequence of gcs.config.VehicleFacts, optional
        One per vehicle: the plausibility gates' bounds (maximum airspeed, GPS error); None:
        the wire's speed envelope and the EB-85A's error (``gcs.plausibility.PlausibilityParams``).
    """

    def __init__(
        self,
        vehicles,
        origin_lla,
        params: GroundParams | None = None,
        now_s: float = 0.0,
        tlog=None,
        profiles=None,
        speed_deadband_mps: float = GuidanceParams.speed_deadband_mps,
        speed_interval_s: float = GuidanceParams.speed_interval_s,
        signing=None,
        facts=None,
    ) -> None:
        self.params = p = params or GroundParams()
        vehicles = list(vehicles)
        if not vehicles:
            raise ValueError("GroundEndpoint needs at least one vehicle")
        sysids = [int(s) for _, s in vehicles]
        if len(set(sysids)) != len(sysids):
            raise ValueError(f"vehicle sysids must be unique; got {sysids}")
        self.origin_lla = tuple(float(v) for v in origin_lla)
        self.counters: dict[str, int] = {k: 0 for k in GROUND_COUNTERS}
        # signing (link.signing.LinkSigning): sign all, accept only correctly signed (+ RADIO_STATUS)
        self.codec = wire.WireCodec(
            wire.GCS_SYSID, wire.GCS_COMPID, p.mavlink_version, self.counters, signing=signing
        )
        self.mav = self.codec.mav
        self.tlog = tlog
        now_s = float(now_s)
        self.start_s = now_s
        self.vehicles = [
            VehicleLink(i, str(name), int(sysid), LinkStateMachine(now_s))
            for i, (name, sysid) in enumerate(vehicles)
        ]
        self.by_sysid = {v.sysid: v for v in self.vehicles}
        n = len(self.vehicles)
        # command profiles (link.wire.COMMAND_PROFILES), one per vehicle; None: all "paper"
        self.profiles = tuple(profiles) if profiles is not None else ("paper",) * n
        if len(self.profiles) != n or any(q not in wire.COMMAND_PROFILES for q in self.profiles):
            raise ValueError(f"profiles must be {n} of {wire.COMMAND_PROFILES}; got {profiles!r}")
        self.speed = SpeedCommands(n, speed_deadband_mps, speed_interval_s)
        period = None if p.request_position_rate_hz is None else 1.0 / p.request_position_rate_hz
        self._probing = p.clock_offset_s is None and p.clock_probes > 0
        for v in self.vehicles:
            v.mode_next_s = now_s
            v.probe_next_s = now_s
            v.stream_done = period is None
            v.stream_next_s = now_s + (v.index / n) * period if period else math.inf
        # stream retries at whole position periods, so a vehicle re-phased by a retry keeps its slot
        self._stream_retry_s = None if period is None else period * max(1, round(p.mode_retry_s / period))
        self._next_heartbeat_s = now_s
        self._held: dict[int, bytearray] = {}  # poll()'s output for the next burst (slotted)
        self.epoch_s: float | None = p.clock_offset_s  # station time of the formation's t = 0
        self._epoch_vehicle: int | None = None
        self.tx_types: Counter = Counter()
        self.rx_types: Counter = Counter()
        self.radio_status: dict | None = None
        self.radio_status_count = 0
        self.slowdown = StreamSlowdown()
        self._heartbeats_sent = 0
        # the setpoint stream's period (the guidance period, from_config); None: no back-off
        self.setpoint_period_s: float | None = None
        self.now_s = now_s
        if facts is not None and len(facts) != n:
            raise ValueError(f"facts must be one per vehicle ({n}); got {len(facts)}")
        for v in self.vehicles:
            gate = PlausibilityParams() if facts is None else PlausibilityParams.for_vehicle(facts[v.index])
            v.gate = ReportGate(gate, self.origin_lla)
        self.alarm_counts: Counter = Counter()  # alarm kind -> how many (every one, lines or not)
        self.alarms: deque = deque(maxlen=ALARMS_KEEP)  # (now_s, vehicle, kind, text): the latest lines
        self._new_alarms: deque = deque(maxlen=ALARMS_KEEP)  # lines not yet taken by take_alarms()
        self._epoch_frozen = False  # the epoch vehicle rebooted: the formation clock stays put

    @classmethod
    def from_config(
        cls,
        config: StationConfig,
        params: GroundParams | None = None,
        now_s: float = 0.0,
        tlog=None,
        signing=None,
    ) -> GroundEndpoint:
        """The vehicles of a station configuration, in its (the fleet file's) order."""
        g = config.guidance
        ground = cls(
            [(v.name, v.sysid) for v in config.vehicles],
            config.origin_lla,
            params,
            now_s,
            tlog,
            profiles=[v.command_profile for v in config.vehicles],
            speed_deadband_mps=g.speed_deadband_mps,
            speed_interval_s=g.speed_interval_s,
            signing=signing,
            facts=config.facts,
        )
        ground.setpoint_period_s = 1.0 / config.guidance_rate_hz
        return ground

    # -- clocks --------------------------------------------------------------------------------
    def fix_epoch(self, epoch_s: float) -> None:
        """The formation's t = 0 is station time ``epoch_s``, not the first reporter's boot
        (the bench: the station and the vehicles it spawned share one epoch)."""
        self.epoch_s = float(epoch_s)
        self._epoch_frozen = True

    def formation_time(self, now_s: float) -> float:
        """The formation schedule's time at station time ``now_s`` (see the module docstring)."""
        return now_s - (self.epoch_s or 0.0)

    # -- bytes in --------------------------------------------------------------------------------
    def receive(self, data: bytes, now_s: float, source=None) -> list:
        """Parse ``data`` (from any vehicle) and act on every complete frame.

        ``source``: where the bytes came from (hashable, e.g. ``(port index, address)``), for
        the identity binding (module docstring, "Identities"); None: one trusted stream.
        Returns the valid messages decoded (pymavlink objects; dropped ones included). Bad
        input is counted in ``counters``, never raised.
        """
        now_s = float(now_s)
        self.now_s = max(self.now_s, now_s)
        msgs = self.codec.parse(data)
        touched: dict[int, VehicleLink] = {}
        for msg in msgs:
            if self.tlog is not None:
                self.tlog.write(now_s, bytes(msg.get_msgbuf()))
            kind = msg.get_type()
            self.rx_types[kind] += 1
            src = msg.get_srcSystem()
            v = self.by_sysid.get(src)
            if v is None:
                if kind == "RADIO_STATUS" and src == RADIO_SYSID:
                    self._on_radio_status(msg)
                elif src == wire.GCS_SYSID:
                    self.counters["ignored_messages"] += 1  # our own echo, or another ground
                else:
                    self.counters["unknown_sysid"] += 1
                continue
            if source is not None and not self._from_bound_source(v, msg, kind, source, now_s):
                continue
            v.heard_s = now_s
            v.rx_types[kind] += 1
            handler = _HANDLERS.get(msg.get_msgId())
            if handler is None or msg.get_srcComponent() != wire.VEHICLE_COMPID:
                self.counters["ignored_messages"] += 1
                continue
            handler(self, v, msg, now_s)
            touched[v.index] = v
        # the vehicles this datagram spoke for; every other vehicle's timeout is poll()'s (each
        # turn), so a datagram costs O(its frames), not O(fleet): the station carries more vehicles
        for v in touched.values():
            self._check_stale(v, now_s)
        return msgs

    @staticmethod
    def _binding_frame(msg) -> bool:
        """May ``msg`` bind its sysid to its source? Signed: a correctly signed frame; else a
        vehicle's HEARTBEAT."""
        verdict = wire.signing_verdict(msg)
        if verdict is not None:
            return verdict.kind == "ok"
        return (
            msg.get_msgId() == mavlink.MAVLINK_MSG_ID_HEARTBEAT
            and msg.get_srcComponent() == wire.VEHICLE_COMPID
            and msg.type != mavlink.MAV_TYPE_GCS
        )

    def _from_bound_source(self, v: VehicleLink, msg, kind: str, source, now_s: float) -> bool:
        """The identity binding (module docstring): True if the frame may be acted on."""
        b = v.binding
        previous = b.source
        verdict = b.offer(source, kind, self._binding_frame(msg), now_s)
        if verdict is ACCEPT or verdict is BOUND:
            return True
        if verdict is REBOUND:
            self._alarm(v, "rebind", f"address {previous} silent; bound to {source}", now_s)
            return True
        if verdict is FOREIGN:
            self.counters["foreign_source_frames"] += 1
            self._alarm(
                v,
                "foreign_source",
                f"{kind} from {source}, not its address {b.source}: dropped "
                f"({sum(b.foreign.values())} so far)",
                now_s,
            )
        else:
            self.counters["unbound_frames"] += 1
        return False

    def bound_source(self, sysid: int):
        """The source a vehicle's sysid is bound to (what the runner routes its frames to), or None."""
        v = self.by_sysid.get(sysid)
        return None if v is None else v.binding.source

    # -- alarms and the operator ---------------------------------------------------------------
    def _alarm(self, v: VehicleLink, kind: str, text: str, now_s: float) -> None:
        self.alarm_counts[kind] += 1
        last = v.alarm_s.get(kind)
        if last is not None and now_s - last < ALARM_PERIOD_S:
            return
        v.alarm_s[kind] = now_s
        line = (round(now_s, 6), f"{v.name}({v.sysid})", kind, text)
        self.alarms.append(line)
        self._new_alarms.append(line)

    def take_alarms(self) -> list:
        """Alarm lines (now_s, vehicle, kind, text) raised since the last call (at most ALARMS_KEEP)."""
        out = list(self._new_alarms)
        self._new_alarms.clear()
        return out

    def take_over(self, index: int, reason: str, now_s: float | None = None) -> None:
        """The station's operator has vehicle ``index``: the station stops asking it for GUIDED."""
        v = self.vehicles[index]
        if v.taken_over is None:
            v.takeovers += 1
        v.taken_over = str(reason)
        self._alarm(v, "taken_over", v.taken_over, self.now_s if now_s is None else float(now_s))

    def hand_back(self, index: int) -> None:
        """Vehicle ``index`` is the station's again: GUIDED is asked for if it is not in it."""
        v = self.vehicles[index]
        v.taken_over = None
        v.mode_next_s = min(v.mode_next_s, self.now_s)

    def _wants_guided(self, v: VehicleLink, all_reported: bool) -> bool:
        """The mode rule (module docstring): should GUIDED be asked of ``v`` now?"""
        if v.heard_s is None or v.guided_now or v.taken_over is not None:
            return False
        if not v.engaged:
            return all_reported or not self.params.engage_together
        s = v.status
        # the wings-level command-loss failsafe: the next setpoint resumes it
        return not (s is not None and s.failsafe and s.custom_mode == wire.CUSTOM_MODE_CRUISE)

    def _on_heartbeat(self, v: VehicleLink, msg, now_s: float) -> None:
        if msg.type == mavlink.MAV_TYPE_GCS:
            self.counters["ignored_messages"] += 1
            return
        self.counters["heartbeats"] += 1
        status = wire.decode_heartbeat(msg)
        v.status = status
        v.last_heartbeat_s = now_s
        if status.failsafe:
            event = LinkEvent.HEARTBEAT_FAILSAFE
        elif v.last_position_rx_s is None:  # never a position: nothing to fly it with, nothing to age
            event = LinkEvent.HEARTBEAT_UNREPORTED
        else:
            event = LinkEvent.HEARTBEAT
        v.link.fire(event, now_s)
        if status.guided:
            self._engage(v, now_s)
        else:
            self._left_guided(v, status, now_s)

    def _left_guided(self, v: VehicleLink, status: wire.VehicleStatus, now_s: float) -> None:
        """A HEARTBEAT in another mode than GUIDED: taken over, or asked again (the mode rule)."""
        was_guided, v.guided_now = v.guided_now, False
        if not v.engaged or v.taken_over is not None or status.failsafe:
            return  # never engaged: engage it; a failsafe: recovery, not a takeover
        ack = v.foreign_mode_ack
        if ack is not None and now_s - ack[0] <= TAKEOVER_WINDOW_S:
            v.foreign_mode_ack = None
            v.takeovers += 1
            v.taken_over = f"mode {status.mode_name} set by GCS {ack[1]}"
            self._alarm(v, "taken_over", v.taken_over, now_s)
        elif was_guided:
            v.mode_lost += 1
            self._alarm(
                v, "mode_lost", f"left GUIDED for {status.mode_name}, unexplained: GUIDED asked again", now_s
            )

    def _offset_sample(self, v: VehicleLink, sample: float, probe: bool) -> None:
        if probe:
            v.probe_samples += 1
        if v.offset_s is None or sample < v.offset_s:
            v.offset_s = sample
            v.offset_from = "probe" if probe else "position"
        if (
            self.params.clock_offset_s is None
            and not self._epoch_frozen
            and (self._epoch_vehicle is None or self._epoch_vehicle == v.index)
        ):
            self._epoch_vehicle = v.index
            self.epoch_s = v.offset_s

    def _known_offset(self, v: VehicleLink) -> float | None:
        """The vehicle's known clock offset (GroundParams.clock_offset_s until it reboots), or None."""
        return self.params.clock_offset_s if v.offset_known else None

    def _on_attitude(self, v: VehicleLink, msg, now_s: float) -> None:
        if self._known_offset(v) is None:  # a clock probe's answer (or a stream someone asked for)
            sample = now_s - msg.time_boot_ms / 1000.0
            if v.offset_s is not None and sample < v.offset_s - v.gate.params.clock_tolerance_s:
                self.counters["rejected_probes"] += 1  # a time from the future: not a clock sample
                self._alarm(
                    v,
                    "probe_rejected",
                    f"ATTITUDE time_boot {msg.time_boot_ms / 1000.0:.3f} s "
                    f"ahead of the clock by {v.offset_s - sample:.3f} s",
                    now_s,
                )
                return
            self._offset_sample(v, sample, probe=True)

    def _new_timeline(self, v: VehicleLink, boot_s: float, now_s: float) -> None:
        """A confirmed reboot (gcs/plausibility.py): a new clock, and the operator's hold ends."""
        v.new_timelines += 1
        v.offset_known = False
        v.offset_s = v.offset_from = None
        v.probe_samples = 0
        if self._epoch_vehicle == v.index:
            self._epoch_frozen = True
        v.taken_over = None
        self._alarm(
            v, "reboot", f"time_boot_ms restarted at {boot_s:.3f} s: clock offset re-estimated", now_s
        )

    def _on_global_position(self, v: VehicleLink, msg, now_s: float) -> None:
        pos = wire.GlobalPosition.from_msg(msg)
        boot = pos.time_s
        c = self._known_offset(v)
        verdict = v.gate.check(
            boot,
            pos.lat_deg,
            pos.lon_deg,
            pos.alt_m,
            pos.vel_ned_mps,
            now_s,
            c if c is not None else v.offset_s,
        )
        if not verdict.accepted:
            v.rejected[verdict.reason] += 1
            self.counters["rejected_positions"] += 1
            self._alarm(
                v,
                "position_rejected",
                f"{verdict.reason}: lat {pos.lat_deg:.7f} lon {pos.lon_deg:.7f} "
                f"alt {pos.alt_m:.1f} m time_boot {boot:.3f} s: not followed",
                now_s,
            )
            return
        if verdict.new_timeline:
            self._new_timeline(v, boot, now_s)
            c = self._known_offset(v)
        if c is not None:
            v.offset_s, v.offset_from = c, "known"
        else:
            self._offset_sample(v, now_s - boot, probe=False)
        ned = verdict.pos_ned_m
        v.report = PositionReport(
            boot + v.offset_s, now_s, boot, np.array(ned), np.array(pos.vel_ned_mps, dtype=float)
        )
        v.report_new = True
        v.last_position_rx_s = now_s
        self.counters["positions"] += 1
        v.link.fire(LinkEvent.POSITION, now_s)

    def _on_command_ack(self, v: VehicleLink, msg, now_s: float) -> None:
        if msg.target_system not in (0, wire.GCS_SYSID):
            self.counters["acks_for_others"] += 1
            if (
                msg.command in _MODE_COMMANDS
                and msg.result == mavlink.MAV_RESULT_ACCEPTED
                and wire.SYSID_MAX < msg.target_system < wire.GCS_SYSID
            ):
                v.foreign_mode_ack = (now_s, int(msg.target_system))  # an operator's mode change
                s = v.status
                if v.engaged and v.taken_over is None and s is not None and not s.guided and not s.failsafe:
                    self._left_guided(v, s, now_s)  # its HEARTBEAT came first
            return
        if msg.command == mavlink.MAV_CMD_DO_SET_MODE:
            v.mode_acks[int(msg.result)] += 1
            if msg.result == mavlink.MAV_RESULT_ACCEPTED and v.mode_request_open:
                self._engage(v, now_s)  # our GUIDED request (not someone else's as sysid 255)
        elif msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            v.stream_result = int(msg.result)
            v.stream_done = True  # accepted, or refused: either way there is nothing to retry
        elif msg.command == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            self.speed.acknowledged(v.index, msg.result == mavlink.MAV_RESULT_ACCEPTED)
        elif msg.command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            if msg.result != mavlink.MAV_RESULT_ACCEPTED:
                v.probe_samples = self.params.clock_probes  # refused: stop asking, use positions
        else:
            self.counters["ignored_messages"] += 1

    def _on_statustext(self, v: VehicleLink, msg, now_s: float) -> None:
        text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("ascii", "replace")
        v.statustexts.append((now_s, int(msg.severity), text.rstrip("\x00")))

    def _on_radio_status(self, msg) -> None:
        self.radio_status_count += 1
        self.radio_status = {
            k: int(getattr(msg, k))
            for k in ("rssi", "remrssi", "txbuf", "noise", "remnoise", "rxerrors", "fixed")
        }
        if self.params.radio_backoff:
            self.slowdown.on_txbuf(self.radio_status["txbuf"])

    def _engage(self, v: VehicleLink, now_s: float) -> None:
        if v.engaged and not v.guided_now:
            v.reengagements += 1
        v.guided_now = True
        v.mode_request_open = False
        v.taken_over = None  # back in GUIDED: handed back
        if not v.engaged:
            v.engaged = True
            v.engaged_s = now_s

    def _check_stale(self, v: VehicleLink, now_s: float) -> None:
        if v.link.state is LinkState.LIVE and now_s - v.last_position_rx_s > self.params.stale_after_s:
            v.link.fire(LinkEvent.TIMEOUT, now_s)

    # -- reports out -----------------------------------------------------------------------------
    def feed_station(self, station) -> int:
        """Hand every report new since the last call to ``station`` (formation time); returns how many."""
        epoch = self.epoch_s or 0.0
        k = 0
        for v in self.vehicles:
            if v.report_new:
                r = v.report
                station.report(v.index, r.time_station_s - epoch, r.pos_ned_m, r.vel_ned_mps)
                v.report_new = False
                k += 1
        return k

    def report_age_s(self, now_s: float) -> np.ndarray:
        """(n,) age of each vehicle's latest report at station time ``now_s`` (NaN: none yet)."""
        return np.array(
            [now_s - v.report.time_station_s if v.report is not None else math.nan for v in self.vehicles]
        )

    # -- bytes out -------------------------------------------------------------------------------
    def _pack(self, msg, now_s: float, link_id: int | None = None) -> bytes:
        frame = self.codec.pack(msg, link_id)
        if self.tlog is not None:
            self.tlog.write(now_s, frame)
        self.tx_types[msg.get_type()] += 1
        self.counters["tx_frames"] += 1
        self.counters["tx_bytes"] += len(frame)
        return frame

    def next_event_s(self) -> float:
        """Earliest station time at which :meth:`poll` has something to do."""
        t = self._next_heartbeat_s
        all_reported = all(v.last_position_rx_s is not None for v in self.vehicles)
        for v in self.vehicles:
            if self._wants_guided(v, all_reported):
                t = min(t, v.mode_next_s)
            if not v.stream_done and v.heard_s is not None:
                t = min(t, v.stream_next_s)
            if self._probing and v.probe_samples < self.params.clock_probes and v.heard_s is not None:
                t = min(t, v.probe_next_s)
            if v.link.state is LinkState.LIVE:
                t = min(t, v.last_position_rx_s + self.params.stale_after_s + 1e-9)
        return max(t, self.now_s)

    def poll(self, now_s: float) -> dict[int, bytes]:
        """Heartbeat, mode-switch and stream-request retries due by ``now_s``; stale checks.

        Returns ``{0: bytes for every vehicle, sysid: bytes for that vehicle}`` (keys with
        nothing to send are left out).
        """
        now_s = float(now_s)
        self.now_s = max(self.now_s, now_s)
        p = self.params
        out: dict[int, bytearray] = {}
        if now_s + 1e-9 >= self._next_heartbeat_s:
            signing = self.codec.signing
            if signing is not None and signing.per_vehicle:  # no common key: one vehicle per beat, in turn
                v = self.vehicles[self._heartbeats_sent % len(self.vehicles)]
                out.setdefault(v.sysid, bytearray()).extend(
                    self._pack(_gcs_heartbeat(self.mav), now_s, v.sysid)
                )
            else:
                out.setdefault(0, bytearray()).extend(self._pack(_gcs_heartbeat(self.mav), now_s))
            self._heartbeats_sent += 1
            period = 1.0 / p.heartbeat_rate_hz
            self._next_heartbeat_s += period
            if self._next_heartbeat_s <= now_s:  # fell behind (a stall): do not burst
                self._next_heartbeat_s = now_s + period
        all_reported = all(v.last_position_rx_s is not None for v in self.vehicles)
        for v in self.vehicles:
            self._check_stale(v, now_s)
            if v.heard_s is None:
                continue  # never heard: nothing to address, and no radio time wasted on it
            if now_s + 1e-9 >= v.mode_next_s and self._wants_guided(v, all_reported):
                msg = self.mav.command_long_encode(
                    v.sysid,
                    wire.VEHICLE_COMPID,
                    mavlink.MAV_CMD_DO_SET_MODE,
                    min(v.mode_requests, 255),
                    float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                    float(wire.CUSTOM_MODE_GUIDED),
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                )
                out.setdefault(v.sysid, bytearray()).extend(self._pack(msg, now_s))
                v.mode_requests += 1
                v.mode_request_open = True
                v.mode_next_s = now_s + p.mode_retry_s
            if not v.stream_done and now_s + 1e-9 >= v.stream_next_s:
                interval_us = 1e6 / p.request_position_rate_hz
                msg = self.mav.command_long_encode(
                    v.sysid,
                    wire.VEHICLE_COMPID,
                    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                    min(v.stream_requests, 255),
                    float(mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT),
                    float(interval_us),
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                )
                out.setdefault(v.sysid, bytearray()).extend(self._pack(msg, now_s))
                v.stream_requests += 1
                while v.stream_next_s <= now_s + 1e-9:
                    v.stream_next_s += self._stream_retry_s
            if self._probing and v.probe_samples < p.clock_probes and now_s + 1e-9 >= v.probe_next_s:
                msg = self.mav.command_long_encode(
                    v.sysid,
                    wire.VEHICLE_COMPID,
                    mavlink.MAV_CMD_REQUEST_MESSAGE,
                    0,
                    float(mavlink.MAVLINK_MSG_ID_ATTITUDE),
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                )
                out.setdefault(v.sysid, bytearray()).extend(self._pack(msg, now_s))
                v.probe_requests += 1
                v.probe_next_s = now_s + p.mode_retry_s
        if p.slotted:
            for k, b in out.items():
                self._held.setdefault(k, bytearray()).extend(b)
            return {}
        return {k: bytes(b) for k, b in out.items()}

    def take_held(self) -> dict[int, bytes]:
        """What poll() held for the guidance burst (``GroundParams.slotted``), and forget it."""
        held = {k: bytes(b) for k, b in self._held.items() if b}
        self._held.clear()
        return held

    def commands(self, step, now_s: float) -> dict[int, bytes]:
        """One SET_ATTITUDE_TARGET per vehicle for a ``gcs.formation.GuidanceStep``: {sysid: frame}."""
        now_s = float(now_s)
        period = self.setpoint_period_s
        if (
            self.params.radio_backoff
            and period is not None
            and not self.slowdown.due(now_s, period, self.params.backoff_gap_max_s)
        ):
            return {}  # held back: the ground radio's buffer is filling (gcs/stream_slowdown.py)
        c = step.commands
        out = {}
        for v in self.vehicles:
            if self.params.slotted and not v.engaged:
                continue  # refused until guided: no channel time for it in the slotted burst
            i = v.index
            q = wire.euler_to_quaternion(float(c.phi_rad[i]), float(c.theta_rad[i]), float(c.psi_rad[i]))
            if self.profiles[i] == "ardupilot":
                out[v.sysid] = self._ardupilot_commands(v, q, float(c.U_mps[i]), now_s)
                continue
            thrust = wire.airspeed_to_thrust(float(c.U_mps[i]))
            mask = wire.TYPEMASK_BODY_RATES_IGNORE
            msg = wire.Setpoint(now_s, v.sysid, wire.VEHICLE_COMPID, mask, q, thrust=thrust).encode(self.mav)
            out[v.sysid] = self._pack(msg, now_s)
            v.setpoints_sent += 1
        return out

    def _ardupilot_commands(self, v: VehicleLink, q, U_mps: float, now_s: float) -> bytes:
        """Profile "ardupilot": the attitude setpoint, and the airspeed when it is due."""
        msg = wire.Setpoint(now_s, v.sysid, wire.VEHICLE_COMPID, wire.TYPEMASK_ARDUPILOT, q).encode(self.mav)
        frames = self._pack(msg, now_s)
        v.setpoints_sent += 1
        if self.speed.due(v.index, U_mps, now_s):
            state = self.speed.vehicles[v.index]
            cmd = self.mav.command_long_encode(
                v.sysid,
                wire.VEHICLE_COMPID,
                mavlink.MAV_CMD_DO_CHANGE_SPEED,
                min(state.commands, 255),
                *wire.change_speed_params(U_mps),
            )
            frames += self._pack(cmd, now_s)
            self.speed.sent(v.index, U_mps, now_s)
        return frames

    # -- summary --------------------------------------------------------------------------------
    def summary(self, now_s: float) -> dict:
        """What the ground saw, per vehicle and in total (JSON-serialisable)."""
        vehicles = {}
        for v in self.vehicles:
            vehicles[v.name] = {
                "sysid": v.sysid,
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
                "mode_acks": {_result_name(k): n for k, n in v.mode_acks.items()},
                "stream_requests": v.stream_requests,
                "stream_result": None if v.stream_result is None else _result_name(v.stream_result),
                "setpoints_sent": v.setpoints_sent,
                "command_profile": self.profiles[v.index],
                **self.speed.summary(v.index),
                "clock_offset_s": v.offset_s,
                "clock_offset_from": v.offset_from,
                "clock_probe_requests": v.probe_requests,
                "rx_frames_by_type": dict(sorted(v.rx_types.items())),
                "statustexts": [list(s) for s in v.statustexts],
                "address": v.binding.summary(),
                "rejected_positions_by_reason": dict(sorted(v.rejected.items())),
                "new_timelines": v.new_timelines,
            }
        return {
            "vehicles": vehicles,
            "rx_frames_by_type": dict(sorted(self.rx_types.items())),
            "tx_frames_by_type": dict(sorted(self.tx_types.items())),
            "counters": dict(self.counters),
            "formation_epoch_s": self.epoch_s,
            "alarm_counts": dict(sorted(self.alarm_counts.items())),
            "alarms": [list(a) for a in self.alarms],
            "radio_status": self.radio_status,
            "radio_status_frames": self.radio_status_count,
            "backoff": self.slowdown.summary(),
        }


def _result_name(result: int) -> str:
    entry = mavlink.enums["MAV_RESULT"].get(int(result))
    return entry.name if entry is not None else str(result)


_HANDLERS = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: GroundEndpoint._on_heartbeat,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: GroundEndpoint._on_global_position,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: GroundEndpoint._on_attitude,
    mavlink.MAVLINK_MSG_ID_COMMAND_ACK: GroundEndpoint._on_command_ack,
    mavlink.MAVLINK_MSG_ID_STATUSTEXT: GroundEndpoint._on_statustext,
}
