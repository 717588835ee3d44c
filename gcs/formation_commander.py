"""The ground as the formation's commander, not its pilot (onboard guidance), sans-IO.

With ``[guidance] where = "onboard"`` every vehicle evaluates the field itself
(``firmware_model/firmware/onboard.py``); the ground sends no setpoints. It sends the formation:
one ``link.wire.FormationChange`` per phase of the schedule (mu, rho_d, T, the Euler angles, the
virtual centre's state and epoch, the time the change takes effect), each as the three
COMMAND_LONGs MAV_CMD_USER_1..3 of the wire contract, and it still monitors every report
(the separation alarm, :meth:`FormationCommander.monitor`) and can take any vehicle over
(``GroundEndpoint.take_over``).

Delivery (:class:`FormationCommander`), to every vehicle heard: the changes in schedule order,
each part a ``gcs.command_retry.CommandRetry`` retried every ``retry_s`` until its COMMAND_ACK
ACCEPTED, at most one part per guidance period (the air time the budget gives it); a change is
held by the vehicle when all three of its parts are acknowledged. So every change is sent ahead
of its time, as soon as the link allows (the whole schedule is known at
take-off): the switch is made by each vehicle's clock at the change's ``at_s``, the same fleet
time for all, and the radio's latency does not skew it. A change acknowledged after its
``at_s`` is counted ``late``; a vehicle that has not acknowledged a change is listed in
:meth:`unacknowledged` (the screen and the summary show it).

The station asks a vehicle for GUIDED only once it holds the first change (``ready``), so no
vehicle sits in GUIDED without a formation to fly and reaches its command-loss failsafe.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from gcs.command_retry import CommandRetry
from link import wire
from link.wire import mavlink

_EPS_S = 1e-9


def formation_changes(phases, centre_at: Callable[[float], np.ndarray]) -> tuple[wire.FormationChange, ...]:
    """One change per schedule phase (``gcs.config.Phase``), the centre's state at its start
    (``centre_at(t_s)``: the station's moving centre), epoch = the phase start."""
    out = []
    for k, ph in enumerate(phases):
        p = ph.pattern
        out.append(
            wire.FormationChange(
                index=k,
                at_s=float(ph.start_s),
                mu=float(p.mu),
                rho_d=float(p.rho_d),
                T=tuple(float(x) for x in p.T),
                euler_deg=tuple(float(x) for x in p.euler_deg),
                centre_ned_m=tuple(float(x) for x in centre_at(ph.start_s)),
                centre_vel_ned_mps=tuple(float(x) for x in p.centre_velocity_ned_mps),
                epoch_s=float(ph.start_s),
            )
        )
    return tuple(out)


class _Delivery:
    """One vehicle's progress through the changes: a retry per (change, part)."""

    def __init__(self, v, n_changes: int, retry_s: float) -> None:
        self.v = v
        self.parts = {
            (k, c): CommandRetry(c, v.sysid, retry_s, first_s=math.inf)
            for k in range(n_changes)
            for c in wire.FORMATION_COMMANDS
        }
        self.acked: set[tuple[int, int]] = set()  # (change, part) acknowledged
        self.held_s: dict[int, float] = {}  # change index -> when its last part was acknowledged
        self.refusals = 0

    def sent(self) -> int:
        return sum(r.sent for r in self.parts.values())


class FormationCommander:
    """Sends the formation's changes to every vehicle and watches the fleet (module docstring).

    Air time. The uplink has room for one part per guidance period (the fleet's ``[link]``
    uplink ``COMMAND_LONG = "guidance"`` under onboard guidance, and its ACK in each report's
    slot: ``link-emu budget``), so the commander sends at most one part per ``period_s``: the
    part due first of the earliest change, over every vehicle. A part unanswered for
    ``retry_s`` is due again.

    Parameters
    ----------
    vehicles : list of gcs.ground_vehicle.VehicleLink
        Their ``commands`` get a retry per part's command id (the COMMAND_ACKs find them by id;
        the change is the ACK's ``result_param2``).
    changes : sequence of link.wire.FormationChange
        In schedule order (:func:`formation_changes`).
    retry_s : float
        A part's retry period.
    period_s : float
        At most one part per period (the guidance period).
    pack : callable (msg, now_s) -> bytes
        The endpoint's frame writer.
    mav : the codec's pymavlink encoder
    alarms : gcs.ground_alarms.AlarmLog
    safety_m : float
        The separation alarm's distance (wingspan + GPS relative error).
    """

    def __init__(
        self, vehicles, changes, retry_s: float, period_s: float, pack, mav, alarms, safety_m: float
    ) -> None:
        self.changes = tuple(changes)
        if not self.changes:
            raise ValueError("a formation commander needs at least one change")
        self.vehicles = vehicles
        self.retry_s = float(retry_s)
        self.period_s = float(period_s)
        self.pack = pack
        self.mav = mav
        self.alarms = alarms
        self.safety_m = float(safety_m)
        self.deliveries = [_Delivery(v, len(self.changes), retry_s) for v in vehicles]
        for d in self.deliveries:
            for (k, c), retry in d.parts.items():
                if k == 0:
                    d.v.commands[c] = retry  # where the handshake finds a part's COMMAND_ACK
        self.next_send_s = -math.inf
        self.late = 0
        self.min_reported_m: float | None = None
        self.separation_alarms = 0
        self._in_alarm = False

    # -- out ------------------------------------------------------------------------------------
    def ready(self, v) -> bool:
        """``v`` holds the first change: the station may ask it for GUIDED."""
        return 0 in self.deliveries[v.index].held_s

    def _next_part(self):
        """(due time, change, vehicle's delivery, part) of the part to send next, or None."""
        best = None
        for d in self.deliveries:
            if d.v.heard_s is None:
                continue
            for (k, c), retry in d.parts.items():
                if (k, c) in d.acked:
                    continue
                due = retry.sent_s + self.retry_s if retry.sent else -math.inf
                key = (k, due, d.v.index, c)
                if best is None or key < best[0]:
                    best = (key, due, k, d, c)
        return None if best is None else best[1:]

    def next_event_s(self) -> float:
        nxt = self._next_part()
        return math.inf if nxt is None else max(nxt[0], self.next_send_s)

    def requests(self, now_s: float, out: dict) -> None:
        """The part due by ``now_s``, if the period allows one, into ``out`` ({vehicle key: bytearray})."""
        if now_s + _EPS_S < self.next_send_s:
            return
        nxt = self._next_part()
        if nxt is None or now_s + _EPS_S < nxt[0]:
            return
        _due, k, d, c = nxt
        params = dict(self.changes[k].command_params())[c]
        msg = d.parts[(k, c)].send(self.mav, now_s, *params)
        out.setdefault(d.v.key, bytearray()).extend(self.pack(msg, now_s))
        self.next_send_s = now_s + self.period_s

    # -- in -------------------------------------------------------------------------------------
    def answered(self, v, msg, result: int, now_s: float) -> None:
        """A COMMAND_ACK for one part (the handshake found it by command id): the vehicle
        names the change in ``result_param2`` (MAVLink 2; without it, change 0)."""
        d = self.deliveries[v.index]
        k = int(getattr(msg, "result_param2", 0))
        command = int(msg.command)
        retry = d.parts.get((k, command))
        if retry is None or (k, command) in d.acked:
            return
        if k != 0:  # change 0's retries are the ones the handshake answered already
            retry.answer(msg)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            d.refusals += 1
            return
        d.acked.add((k, command))
        if any((k, c) not in d.acked for c in wire.FORMATION_COMMANDS):
            return
        d.held_s[k] = now_s
        if k > 0 and now_s > self.changes[k].at_s + _EPS_S:
            self.late += 1
            self.alarms.raise_(
                v, "formation_late", f"change {k} held after its {self.changes[k].at_s:g} s", now_s
            )

    # -- monitoring -----------------------------------------------------------------------------
    def monitor(self, now_s: float) -> None:
        """The separation alarm from the reports (each dead-reckoned to ``now_s``): one alarm
        when the smallest reported pairwise distance falls below ``safety_m``."""
        pos = []
        for v in self.vehicles:
            r = v.report
            if r is not None:
                pos.append(r.pos_ned_m + r.vel_ned_mps * max(0.0, now_s - r.time_station_s))
        if len(pos) < 2:
            return
        p = np.array(pos)
        d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=2)
        d = float(np.min(d[np.triu_indices(len(p), 1)]))
        self.min_reported_m = d if self.min_reported_m is None else min(self.min_reported_m, d)
        if d < self.safety_m and not self._in_alarm:
            self._in_alarm = True
            self.separation_alarms += 1
            self.alarms.raise_station(
                "separation", f"reported separation {d:.2f} m < {self.safety_m:.2f} m", now_s
            )
        elif d > self.safety_m * 1.1:
            self._in_alarm = False

    # -- what the screen and the summary show ------------------------------------------------------
    def unacknowledged(self) -> list[tuple[str, int]]:
        """(vehicle name, change index) of every change some vehicle does not hold yet."""
        return [(d.v.name, k) for d in self.deliveries for k in range(len(self.changes)) if k not in d.held_s]

    def summary(self) -> dict:
        return {
            "changes": len(self.changes),
            "change_times_s": [c.at_s for c in self.changes],
            "vehicles": {
                d.v.name: {
                    "held_at_s": {str(k): t for k, t in sorted(d.held_s.items())},
                    "parts_sent": d.sent(),
                    "refusals": d.refusals,
                }
                for d in self.deliveries
            },
            "unacknowledged": [list(x) for x in self.unacknowledged()],
            "late": self.late,
            "separation_alarm_m": self.safety_m,
            "separation_alarms": self.separation_alarms,
            "min_reported_separation_m": self.min_reported_m,
        }
