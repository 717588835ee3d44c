"""The ground station's handshake with its vehicles: heartbeat, the mode switch, the position
stream request and the clock probes, every retried command a ``gcs.command_retry.CommandRetry``.

Sent (sysid 255, compid 190, ``wire.GCS_SYSID`` / ``GCS_COMPID``), by :meth:`Handshake.poll`:

- HEARTBEAT at ``heartbeat_rate_hz`` (MAV_TYPE_GCS), to every vehicle (key 0 of ``poll``). With
  per-vehicle signing keys, where no key is common, each heartbeat goes to one vehicle, in turn,
  on its link ID and signed with its key: the channel carries one heartbeat per beat as before,
  and each vehicle hears the station every n beats;
- COMMAND_LONG MAV_CMD_DO_SET_MODE (CUSTOM_MODE_ENABLED, ``wire.CUSTOM_MODE_GUIDED``) to each
  heard vehicle that the mode rule (``gcs/ground_alarms.py``) wants in GUIDED and that is not
  (the first time: once every vehicle has reported a position, ``GroundParams.engage_together``),
  every ``mode_retry_s``, until its COMMAND_ACK (ACCEPTED) or HEARTBEAT shows guided;
- optionally COMMAND_LONG MAV_CMD_SET_MESSAGE_INTERVAL for GLOBAL_POSITION_INT
  (``request_position_rate_hz``), until acknowledged; vehicle i's first request goes out at
  i / n of the position period, and retries at whole periods, so vehicles that apply it on
  receipt report at staggered phases and do not key their radios up together;
- under polled reports (``gcs/report_polls.py``) the same command for HEARTBEAT instead
  (``vehicle_heartbeat_interval_s``), sent by :meth:`Handshake.heartbeat_phase` with each poll
  until answered: the vehicle's heartbeat then keeps its slot's phase. The station's own
  heartbeat goes with the polls then too (the endpoint calls :meth:`Handshake.heartbeat` only
  in a poll's burst), never on its own clock between the slots;
- when the clock offset is estimated: COMMAND_LONG MAV_CMD_REQUEST_MESSAGE(ATTITUDE) to each
  heard vehicle, every ``mode_retry_s``, until ``clock_probes`` answers (the clock probes of
  ``gcs/ground_intake.py``); a refusal stops them (the offset then comes from positions).

Heard, by :meth:`Handshake.on_command_ack`: a COMMAND_ACK finds its command by id in the
vehicle's ``commands`` (these three and the speed command of ``gcs/speed_command.py``); one
addressed to another ground station is counted (``acks_for_others``) and shown to the mode rule
(an operator's mode change explains a takeover). Sans-IO: ``now_s`` is given.
"""

from __future__ import annotations

import math

from gcs.command_retry import CommandRetry
from gcs.ground_alarms import ModeRule
from gcs.ground_params import GroundParams
from gcs.ground_vehicle import VehicleLink
from link import wire
from link.wire import mavlink

_EPS_S = 1e-9


def gcs_heartbeat(mav) -> object:
    """The station's HEARTBEAT (MAV_TYPE_GCS, active)."""
    return mav.heartbeat_encode(
        mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
    )


class Handshake:
    """Heartbeats and the retried commands of the module docstring, for every vehicle.

    Parameters
    ----------
    vehicles : list of VehicleLink
        Their ``commands`` get the mode, stream and probe retries.
    params : GroundParams
    codec : link.wire.WireCodec
        Its ``mav`` encodes; its ``signing`` decides the heartbeat's destinations.
    pack : callable (msg, now_s, link_id=None) -> bytes
        The endpoint's frame writer (signing, tlog, counters).
    rule : ModeRule
    counters : dict
        The endpoint's counters (``acks_for_others``, ``ignored_messages``).
    now_s : float
        Station time at start: the first heartbeat and requests are due then.
    """

    def __init__(
        self,
        vehicles: list[VehicleLink],
        params: GroundParams,
        codec,
        pack,
        rule: ModeRule,
        counters: dict,
        now_s: float,
    ) -> None:
        self.vehicles = vehicles
        self.params = p = params
        self.codec = codec
        self.pack = pack
        self.rule = rule
        self.counters = counters
        n = len(vehicles)
        period = None if p.request_position_rate_hz is None else 1.0 / p.request_position_rate_hz
        # stream retries at whole position periods, so a vehicle re-phased by a retry keeps its slot
        stream_retry_s = None if period is None else period * max(1, round(p.mode_retry_s / period))
        self.probing = p.clock_offset_s is None and p.clock_probes > 0
        for v in vehicles:
            v.mode = CommandRetry(mavlink.MAV_CMD_DO_SET_MODE, v.sysid, p.mode_retry_s, first_s=now_s)
            v.stream = CommandRetry(  # under polled reports: HEARTBEAT's phase (heartbeat_phase)
                mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                v.sysid,
                stream_retry_s,
                first_s=now_s + (v.index / n) * period if period else math.inf,
                keep_phase=True,
            )
            v.probe = CommandRetry(
                mavlink.MAV_CMD_REQUEST_MESSAGE,
                v.sysid,
                p.mode_retry_s,
                first_s=now_s,
                count_confirmation=False,  # each probe asks for a new sample: not a retransmission
            )
            for retry in (v.mode, v.stream, v.probe):
                v.commands[retry.command] = retry  # where its COMMAND_ACK finds it
        self.next_heartbeat_s = now_s
        self.heartbeats_sent = 0
        self._answered = {
            mavlink.MAV_CMD_DO_SET_MODE: self._mode_answered,
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: self._stream_answered,
            mavlink.MAV_CMD_REQUEST_MESSAGE: self._probe_answered,
        }
        # MAV_CMD id -> (v, msg, result, now_s): another service's commands (the formation
        # commander's changes, gcs/formation_commander.py), answered through the same retries
        self.answers: dict = {}

    # -- out -------------------------------------------------------------------------------------
    def vehicle_due_s(self, v: VehicleLink, all_reported: bool) -> float:
        """The next time a request to ``v`` is due (inf: none); the station's heartbeat is
        ``next_heartbeat_s``. The endpoint keeps these in its timer heap (``gcs/due_index.py``)."""
        t = math.inf
        if self.rule.wants_guided(v, all_reported):
            t = v.mode.next_s
        if v.heard_s is not None:
            t = min(t, v.stream.next_s)  # inf: not requested, or answered
            if self.probing and v.probe_samples < self.params.clock_probes:
                t = min(t, v.probe.next_s)
        return t

    def heartbeat(self, now_s: float, out: dict) -> None:
        """The station's HEARTBEAT into ``out`` ({destination: bytearray}) if one is due."""
        if now_s + _EPS_S < self.next_heartbeat_s:
            return
        signing = self.codec.signing
        hb = gcs_heartbeat(self.codec.mav)
        if signing is not None and signing.per_vehicle:  # no common key: one vehicle per beat, in turn
            v = self.vehicles[self.heartbeats_sent % len(self.vehicles)]
            out.setdefault(v.key, bytearray()).extend(self.pack(hb, now_s, v.sysid))
        else:
            out.setdefault(0, bytearray()).extend(self.pack(hb, now_s))
        self.heartbeats_sent += 1
        period = 1.0 / self.params.heartbeat_rate_hz
        self.next_heartbeat_s += period
        if self.next_heartbeat_s <= now_s:  # fell behind (a stall): do not burst
            self.next_heartbeat_s = now_s + period

    def requests(self, now_s: float, all_reported: bool, out: dict, vehicles=None) -> None:
        """The mode, stream and probe requests due by ``now_s`` to every heard vehicle of
        ``vehicles`` (default: all; the endpoint passes those its timer heap says are due, in
        index order), into ``out`` ({vehicle key: bytearray}, ``gcs.ground_vehicle.vehicle_key``). The retries' due times are compared
        here, not by a call per retry."""
        mav = self.codec.mav
        due_s = now_s + _EPS_S  # CommandRetry.due
        wants_guided = self.rule.wants_guided
        probing, probes = self.probing, self.params.clock_probes
        for v in self.vehicles if vehicles is None else vehicles:
            if v.heard_s is None:
                continue  # never heard: nothing to address, and no radio time wasted on it
            if due_s >= v.mode.next_s and wants_guided(v, all_reported):
                msg = v.mode.send(
                    mav,
                    now_s,
                    float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                    float(wire.CUSTOM_MODE_GUIDED),
                )
                out.setdefault(v.key, bytearray()).extend(self.pack(msg, now_s))
            if due_s >= v.stream.next_s:
                interval_us = 1e6 / self.params.request_position_rate_hz
                msg = v.stream.send(
                    mav, now_s, float(mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT), float(interval_us)
                )
                out.setdefault(v.key, bytearray()).extend(self.pack(msg, now_s))
            if probing and v.probe_samples < probes and due_s >= v.probe.next_s:
                msg = v.probe.send(mav, now_s, float(mavlink.MAVLINK_MSG_ID_ATTITUDE))
                out.setdefault(v.key, bytearray()).extend(self.pack(msg, now_s))

    def heartbeat_phase(self, v: VehicleLink, now_s: float, out: dict) -> None:
        """Under polled reports: SET_MESSAGE_INTERVAL(HEARTBEAT, ``vehicle_heartbeat_interval_s``)
        to ``v`` into ``out``, until it is answered (the endpoint calls this in ``v``'s slot)."""
        interval_s = self.params.vehicle_heartbeat_interval_s
        if interval_s is None or v.stream.result is not None:
            return
        msg = v.stream.send(
            self.codec.mav, now_s, float(mavlink.MAVLINK_MSG_ID_HEARTBEAT), float(round(interval_s * 1e6))
        )
        out.setdefault(v.key, bytearray()).extend(self.pack(msg, now_s))

    # -- in --------------------------------------------------------------------------------------
    def on_command_ack(self, v: VehicleLink, msg, now_s: float) -> None:
        """A COMMAND_ACK from ``v``: to its command (by id), or to another ground station."""
        if msg.target_system not in (0, wire.GCS_SYSID):
            self.counters["acks_for_others"] += 1
            self.rule.on_ack_for_other_gcs(v, msg, now_s)
            return
        retry = v.commands.get(msg.command)
        if retry is None:
            self.counters["ignored_messages"] += 1
            return
        was_pending = retry.pending
        result = retry.answer(msg)
        answered = self._answered.get(retry.command)
        if answered is not None:
            answered(v, result, was_pending, now_s)
        elif retry.command in self.answers:
            self.answers[retry.command](v, msg, result, now_s)

    def _mode_answered(self, v: VehicleLink, result: int, was_pending: bool, now_s: float) -> None:
        if result == mavlink.MAV_RESULT_ACCEPTED and was_pending:
            self.rule.engage(v, now_s)  # our GUIDED request (not someone else's as sysid 255)

    def _stream_answered(self, v: VehicleLink, result: int, was_pending: bool, now_s: float) -> None:
        v.stream.stop()  # accepted, or refused: either way there is nothing to retry

    def _probe_answered(self, v: VehicleLink, result: int, was_pending: bool, now_s: float) -> None:
        if result != mavlink.MAV_RESULT_ACCEPTED:
            v.probe_samples = self.params.clock_probes  # refused: stop asking, use positions
