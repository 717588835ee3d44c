"""What the ground station hears from its vehicles: telemetry, clocks and route binding, sans-IO.

Heard (``gcs/ground_endpoint.py`` parses the bytes and hands each vehicle's frame here):

- HEARTBEAT (compid 1): armed / guided / failsafe (``wire.decode_heartbeat``) -> link state
  (``gcs/link_state.py``) and the mode rule (``gcs/ground_alarms.py``);
- GLOBAL_POSITION_INT -> a position report for ``FormationGuidance.report``: local NED from
  lat/lon/alt (``wire.geodetic_to_ned``, the fleet origin), NED velocity from vx/vy/vz;
- STATUSTEXT (kept for the log), and RADIO_STATUS (the ground radio's, sysid 51: kept for the
  summary, and its ``txbuf`` slows the setpoint stream down as ArduPilot does,
  ``gcs/stream_slowdown.py``);
- ATTITUDE: a clock probe's answer (below).

Time of validity of a report (:class:`ClockOffsets`). It is the message's ``time_boot_ms`` (the
fix time, on the vehicle's clock) mapped to the station clock by a per-vehicle offset, *not*
the receive time:

- known offset (``GroundParams.clock_offset_s``): the lockstep run, where vehicles and station
  share the virtual clock (offset 0), so the report age is exact;
- estimated (``clock_offset_s = None``, real time): offset = running minimum over samples of
  (receive time - time_boot). Every sample is at least the true offset plus the fastest link
  transit, so the minimum over all of them is the tightest estimate. GLOBAL_POSITION_INT
  samples also hold the fix's age when sent (GPS latency, and with a rate-driven stream a
  per-vehicle phase: measured 0.08 s apart for two vehicles of one clock, 1 m along track at
  12.5 m/s), so the ground adds clock probes: it asks each vehicle for ATTITUDE (COMMAND_LONG
  REQUEST_MESSAGE, ``clock_probes`` answers, retried every ``mode_retry_s``:
  ``gcs/ground_handshake.py``), whose ``time_boot_ms`` is the vehicle's clock when it answers.
  Report ages are thus *under*-estimated by the fastest transit (~0 on loopback, ~0.15 s
  through the MU-2). The formation clock is tied to the first vehicle that reports (its offset
  is the formation epoch: the fleet file's t = 0 is the vehicles' start), so for vehicles on
  one clock the bias is common to reports and centre; what remains is an uncompensated delay of
  the commands. A reboot (time_boot going back, confirmed by the reports after it) restarts the
  estimate.

Plausibility: every GLOBAL_POSITION_INT passes ``gcs/plausibility.py`` (range, jump against the
vehicle's maximum airspeed, time_boot_ms monotonic with a reboot told apart from a forgery). A
refused report is counted by reason (``rejected_positions_by_reason``), raises the alarm
``position_rejected``, and is not followed: the last accepted report stays the one dead-reckoned
and the stale timeout runs from it. ATTITUDE clock probes more than the gate's tolerance ahead
of the clock offset are refused the same way (``rejected_probes``). A confirmed new timeline (a
reboot) restarts the clock-offset estimate (with a known offset that vehicle's is estimated from
then on), freezes the formation epoch if it was that vehicle's, and ends a takeover (alarm
``reboot``).

Identities (:class:`RouteBinding`, ``link/peer_binding.py``). When the runner says where bytes
came from (``receive(data, now_s, source)``: the real-time station passes (port, address)),
each vehicle's sysid is bound to the source of its first binding frame: its first HEARTBEAT, or
with signing on its first correctly signed frame (``wire.signing_verdict``). Frames of that
sysid from any other source are counted per vehicle and kind (``foreign_frames_by_type``),
dropped before any handler, and raise the alarm ``foreign_source``; frames before the first
binding frame are counted (``unbound_frames_by_type``) and dropped. The binding moves to a new
source only after the bound one has been silent for ``link.peer_binding.REBIND_AFTER_S`` (a
restarted vehicle process on a new port; alarm ``rebind``). Without a source (lockstep, one
byte stream) nothing is bound.
"""

from __future__ import annotations

import math

import numpy as np

from gcs.ground_alarms import AlarmLog, ModeRule
from gcs.ground_params import GroundParams
from gcs.ground_vehicle import PositionReport, VehicleLink
from gcs.link_state import LinkEvent, LinkState
from gcs.stream_slowdown import StreamSlowdown
from link import wire
from link.peer_binding import ACCEPT, BOUND, FOREIGN, REBOUND
from link.wire import mavlink

RADIO_SYSID = 51  # SiK-style RADIO_STATUS source (link/radio/radio_status.py; confirmed SiK '3')
RADIO_STATUS_FIELDS = ("rssi", "remrssi", "txbuf", "noise", "remnoise", "rxerrors", "fixed")


class RouteBinding:
    """Each vehicle's sysid bound to the source of its first binding frame (module docstring)."""

    def __init__(self, alarms: AlarmLog, counters: dict) -> None:
        self.alarms = alarms
        self.counters = counters

    @staticmethod
    def binding_frame(msg) -> bool:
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

    def admit(self, v: VehicleLink, msg, kind: str, source, now_s: float) -> bool:
        """True if the frame of ``v`` from ``source`` may be acted on."""
        b = v.binding
        previous = b.source
        verdict = b.offer(source, kind, self.binding_frame(msg), now_s)
        if verdict is ACCEPT or verdict is BOUND:
            return True
        if verdict is REBOUND:
            self.alarms.raise_(v, "rebind", f"address {previous} silent; bound to {source}", now_s)
            return True
        if verdict is FOREIGN:
            self.counters["foreign_source_frames"] += 1
            self.alarms.raise_(
                v,
                "foreign_source",
                f"{kind} from {source}, not its address {b.source}: dropped "
                f"({sum(b.foreign.values())} so far)",
                now_s,
            )
        else:
            self.counters["unbound_frames"] += 1
        return False


class ClockOffsets:
    """Vehicle boot clocks -> the station clock, and the formation epoch (module docstring)."""

    def __init__(self, params: GroundParams, alarms: AlarmLog, counters: dict) -> None:
        self.params = params
        self.alarms = alarms
        self.counters = counters
        self.epoch_s: float | None = params.clock_offset_s  # station time of the formation's t = 0
        self._epoch_vehicle: int | None = None
        self._epoch_frozen = False  # the epoch vehicle rebooted: the formation clock stays put

    def fix_epoch(self, epoch_s: float) -> None:
        """The formation's t = 0 is station time ``epoch_s``, not the first reporter's boot."""
        self.epoch_s = float(epoch_s)
        self._epoch_frozen = True

    def formation_time(self, now_s: float) -> float:
        return now_s - (self.epoch_s or 0.0)

    def known(self, v: VehicleLink) -> float | None:
        """The vehicle's known clock offset (GroundParams.clock_offset_s until it reboots), or None."""
        return self.params.clock_offset_s if v.offset_known else None

    def sample(self, v: VehicleLink, sample: float, probe: bool) -> None:
        """One offset sample (receive time - time_boot): the running minimum."""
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

    def on_attitude(self, v: VehicleLink, msg, now_s: float) -> None:
        """ATTITUDE: a clock probe's answer (or a stream someone asked for)."""
        if self.known(v) is not None:
            return
        sample = now_s - msg.time_boot_ms / 1000.0
        if v.offset_s is not None and sample < v.offset_s - v.gate.params.clock_tolerance_s:
            self.counters["rejected_probes"] += 1  # a time from the future: not a clock sample
            self.alarms.raise_(
                v,
                "probe_rejected",
                f"ATTITUDE time_boot {msg.time_boot_ms / 1000.0:.3f} s "
                f"ahead of the clock by {v.offset_s - sample:.3f} s",
                now_s,
            )
            return
        self.sample(v, sample, probe=True)

    def new_timeline(self, v: VehicleLink, boot_s: float, now_s: float) -> None:
        """A confirmed reboot (gcs/plausibility.py): a new clock, and the operator's hold ends."""
        v.new_timelines += 1
        v.offset_known = False
        v.offset_s = v.offset_from = None
        v.probe_samples = 0
        if self._epoch_vehicle == v.index:
            self._epoch_frozen = True
        v.taken_over = None
        self.alarms.raise_(
            v, "reboot", f"time_boot_ms restarted at {boot_s:.3f} s: clock offset re-estimated", now_s
        )


class TelemetryIntake:
    """The handlers of HEARTBEAT, GLOBAL_POSITION_INT, STATUSTEXT and RADIO_STATUS; the reports."""

    def __init__(
        self,
        vehicles: list[VehicleLink],
        params: GroundParams,
        clocks: ClockOffsets,
        rule: ModeRule,
        alarms: AlarmLog,
        slowdown: StreamSlowdown,
        counters: dict,
    ) -> None:
        self.vehicles = vehicles
        self.params = params
        self.clocks = clocks
        self.rule = rule
        self.alarms = alarms
        self.slowdown = slowdown
        self.counters = counters
        self.radio_status: dict | None = None
        self.radio_status_count = 0

    def on_heartbeat(self, v: VehicleLink, msg, now_s: float) -> None:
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
            self.rule.engage(v, now_s)
        else:
            self.rule.left_guided(v, status, now_s)

    def on_global_position(self, v: VehicleLink, msg, now_s: float) -> None:
        pos = wire.GlobalPosition.from_msg(msg)
        boot = pos.time_s
        c = self.clocks.known(v)
        verdict = v.gate.check(
            boot,
            pos.lat_deg,
            pos.lon_deg,
            pos.alt_m,
            pos.vel_ned_mps,
            now_s,
            c if c is not None else v.offset_s,
            offset_known=c is not None,
        )
        if not verdict.accepted:
            v.rejected[verdict.reason] += 1
            self.counters["rejected_positions"] += 1
            self.alarms.raise_(
                v,
                "position_rejected",
                f"{verdict.reason}: lat {pos.lat_deg:.7f} lon {pos.lon_deg:.7f} "
                f"alt {pos.alt_m:.1f} m time_boot {boot:.3f} s: not followed",
                now_s,
            )
            return
        if verdict.new_timeline:
            self.clocks.new_timeline(v, boot, now_s)
            c = self.clocks.known(v)
        if c is not None:
            v.offset_s, v.offset_from = c, "known"
        else:
            self.clocks.sample(v, now_s - boot, probe=False)
        ned = verdict.pos_ned_m
        v.report = PositionReport(
            boot + v.offset_s, now_s, boot, np.array(ned), np.array(pos.vel_ned_mps, dtype=float)
        )
        v.report_new = True
        v.last_position_rx_s = now_s
        self.counters["positions"] += 1
        v.link.fire(LinkEvent.POSITION, now_s)

    def on_statustext(self, v: VehicleLink, msg, now_s: float) -> None:
        text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("ascii", "replace")
        v.statustexts.append((now_s, int(msg.severity), text.rstrip("\x00")))

    def on_radio_status(self, msg) -> None:
        """The ground radio's RADIO_STATUS: kept, and its txbuf slows the setpoints down."""
        self.radio_status_count += 1
        self.radio_status = {k: int(getattr(msg, k)) for k in RADIO_STATUS_FIELDS}
        if self.params.radio_backoff:
            self.slowdown.on_txbuf(self.radio_status["txbuf"])

    def check_stale(self, v: VehicleLink, now_s: float) -> None:
        if v.link.state is LinkState.LIVE and now_s - v.last_position_rx_s > self.params.stale_after_s:
            v.link.fire(LinkEvent.TIMEOUT, now_s)

    def check_all_stale(self, now_s: float, vehicles=None) -> None:
        """The stale timeout of every vehicle of ``vehicles`` (default: all; the endpoint passes
        those its timer heap says are due)."""
        stale_after_s = self.params.stale_after_s
        for v in self.vehicles if vehicles is None else vehicles:
            if v.link.state is LinkState.LIVE and now_s - v.last_position_rx_s > stale_after_s:
                v.link.fire(LinkEvent.TIMEOUT, now_s)

    def stale_due_s(self, v: VehicleLink) -> float:
        """When ``v``'s live link goes stale unless a position comes (inf: it is not live)."""
        if v.link.state is LinkState.LIVE:
            return v.last_position_rx_s + self.params.stale_after_s + 1e-9
        return math.inf

    def feed_station(self, station) -> int:
        """Hand every report new since the last call to ``station`` (formation time); returns how many."""
        epoch = self.clocks.epoch_s or 0.0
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
