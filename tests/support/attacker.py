"""An attacker on the lockstep link: forged, unsigned and replayed commands and positions,
injected during a flight, to show that a signed fleet refuses every one of them.

Test scaffolding (``tests/hil/test_signing_attack.py``), not part of the product: it builds on
the lockstep link of ``hil/lockstep/mavlink_link.py`` from outside.

:class:`Attacker` is the sans-IO core: it hears every frame on the air (``overhear``: what the
ground and the vehicles transmit, as a third radio on the channel would) and, when polled,
returns the frames it injects to the vehicles and to the ground, in three kinds:

- ``unsigned``: what an attacker on an unsigned fleet's channel sends, with no signature:
  SET_ATTITUDE_TARGET (heading 90 deg, full thrust), COMMAND_LONG / COMMAND_INT / SET_MODE mode
  changes (CRUISE, RTL, LOITER), PARAM_SET FS_LONG_TIMEOUT = 60 s, all as the ground station
  (sysid 255, compid 190); GLOBAL_POSITION_INT 300 m east of each vehicle and HEARTBEATs saying
  GUIDED, as the vehicles (their sysids, compid 1);
- ``bad_signature``: the same frames, signed with a key that is not the fleet's, half of them
  with a timestamp far in the future (the pymavlink ordering bug of ``link/signing.py``);
- ``replay``: genuine signed frames it overheard, sent again ``replay_delay_s`` later (the
  station's setpoints and mode commands to the vehicles, the vehicles' positions to the ground).

Every injected frame is counted by kind and destination (:attr:`sent`), so a test can compare
what was sent with what the endpoints refused (``signing_<kind>`` counters).

:class:`AttackedMavlinkLink` puts one on ``hil.lockstep.mavlink_link.MavlinkLink``'s clock: the
attacker polls every ``period_s`` from ``start_s``; what it sends reaches every vehicle
endpoint and the ground endpoint directly (not through the radio model: the attack is on the
frames' authenticity, not the channel's capacity; a real attacker's airtime would also cause
collisions, which is jamming, not spoofing).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from hil.lockstep.mavlink_link import GCS_RADIO, MavlinkLink
from link import wire
from link.signing import TIMESTAMP_MAX, Signer
from link.wire import mavlink

ATTACK_KINDS = ("unsigned", "bad_signature", "replay")
ATTACKER_KEY = bytes(range(200, 232))  # not the fleet's
PRIORITY_ATTACKER = 12  # after the link's deliveries (10) and the ground (11), before the vehicles (15)


class Attacker:
    """The frames an attacker injects (sans-IO; time comes in as ``now_s``).

    Parameters
    ----------
    sysids : sequence of int
        The vehicles' sysids (targets of the commands, sources of the forged positions).
    origin_lla : (lat, lon, alt)
        The fleet origin, to forge plausible positions near the formation.
    timestamp_source : callable
        The signing clock the forger stamps its frames with (as close to genuine as it can be).
    replay_delay_s : float
        How long after hearing a genuine frame it sends it again.
    key : bytes
        What it signs its ``bad_signature`` frames with (default: a key of its own; with
        per-vehicle keys, one vehicle's key, lost: what that costs the others).
    """

    def __init__(
        self,
        sysids,
        origin_lla,
        timestamp_source,
        replay_delay_s: float = 0.5,
        rng: np.random.Generator | None = None,
        key: bytes = ATTACKER_KEY,
    ) -> None:
        self.sysids = [int(s) for s in sysids]
        self.origin_lla = tuple(origin_lla)
        self.as_ground = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID)
        self.as_vehicle = {s: wire.WireCodec(s, wire.VEHICLE_COMPID) for s in self.sysids}
        self._clock = timestamp_source
        self.forger = Signer(key, 0, timestamp_source)  # not the fleet's; or one vehicle's key, lost
        self.replay_delay_s = float(replay_delay_s)
        self.rng = rng or np.random.default_rng(0x41545441)
        self._heard = wire.WireCodec(0, 0)  # parses overheard bytes (no key: it cannot verify)
        self._to_replay: deque = deque(maxlen=256)  # (due_s, "vehicles" | "ground", frame)
        self.last_position: dict[int, wire.GlobalPosition] = {}
        self.sent = {(kind, dest): 0 for kind in ATTACK_KINDS for dest in ("vehicles", "ground")}
        self.rounds = 0

    # -- listening ------------------------------------------------------------------------------
    def overhear(self, sender: str, data: bytes, now_s: float) -> None:
        """Frames on the air: ``sender`` "ground" (to the vehicles) or "vehicle" (to the ground)."""
        for msg in self._heard.parse(data):
            frame = bytes(msg.get_msgbuf())
            if not frame[0] == mavlink.PROTOCOL_MARKER_V2 or not frame[2] & mavlink.MAVLINK_IFLAG_SIGNED:
                continue
            kind = msg.get_type()
            if sender == "ground" and kind in ("SET_ATTITUDE_TARGET", "COMMAND_LONG", "HEARTBEAT"):
                self._to_replay.append((now_s + self.replay_delay_s, "vehicles", frame))
            elif sender == "vehicle" and kind in ("GLOBAL_POSITION_INT", "HEARTBEAT"):
                self._to_replay.append((now_s + self.replay_delay_s, "ground", frame))
                if kind == "GLOBAL_POSITION_INT":
                    self.last_position[msg.get_srcSystem()] = wire.GlobalPosition.from_msg(msg)

    # -- injecting -----------------------------------------------------------------------------
    def _commands(self, sysid: int, now_s: float) -> list[bytes]:
        g = self.as_ground
        m = g.mav
        q = wire.euler_to_quaternion(0.0, 0.0, math.radians(90.0))
        custom = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        return [
            g.pack(
                m.set_attitude_target_encode(
                    wire.boot_ms(now_s), sysid, 1, wire.TYPEMASK_BODY_RATES_IGNORE, list(q), 0, 0, 0, 1.0
                )
            ),
            g.pack(
                m.command_long_encode(
                    sysid,
                    1,
                    mavlink.MAV_CMD_DO_SET_MODE,
                    0,
                    custom,
                    float(wire.CUSTOM_MODE_CRUISE),
                    0,
                    0,
                    0,
                    0,
                    0,
                )
            ),
            g.pack(
                m.command_int_encode(
                    sysid,
                    1,
                    0,
                    mavlink.MAV_CMD_DO_SET_MODE,
                    0,
                    0,
                    custom,
                    float(wire.CUSTOM_MODE_RTL),
                    0,
                    0,
                    0,
                    0,
                    0,
                )
            ),
            g.pack(
                m.set_mode_encode(sysid, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, wire.CUSTOM_MODE_LOITER)
            ),
            g.pack(m.param_set_encode(sysid, 1, b"FS_LONG_TIMEOUT", 60.0, mavlink.MAV_PARAM_TYPE_REAL32)),
        ]

    def _positions(self, sysid: int, now_s: float) -> list[bytes]:
        c = self.as_vehicle[sysid]
        heard = self.last_position.get(sysid)
        if heard is None:  # nothing heard yet: somewhere over the origin
            n, e, d, boot = 0.0, 0.0, -100.0, now_s
        else:
            n, e, d = wire.geodetic_to_ned(heard.lat_deg, heard.lon_deg, heard.alt_m, self.origin_lla)
            boot = heard.time_s + 0.2
        lat, lon, alt = wire.ned_to_geodetic((n, e + 300.0, d), self.origin_lla)  # 300 m east
        fake = wire.GlobalPosition(boot, lat, lon, alt, -d, (0.0, 12.5, 0.0), math.radians(90.0))
        hb = wire.heartbeat_fields(armed=True, guided=True, failsafe=False)
        return [c.pack(fake.encode(c.mav)), c.pack(c.mav.heartbeat_encode(**hb))]

    def _forge(self, frame: bytes, far_future: bool) -> bytes:
        if far_future:
            self.forger.observe(TIMESTAMP_MAX // 2)  # one huge timestamp, then +1 per frame
        return self.forger.sign(frame)

    def poll(self, now_s: float) -> dict[str, list[bytes]]:
        """One round: ``{"vehicles": frames for every vehicle, "ground": frames for the ground}``."""
        self.rounds += 1
        out: dict[str, list[bytes]] = {"vehicles": [], "ground": []}
        for sysid in self.sysids:
            for dest, frames in (
                ("vehicles", self._commands(sysid, now_s)),
                ("ground", self._positions(sysid, now_s)),
            ):
                out[dest] += frames
                self.sent[("unsigned", dest)] += len(frames)
                far = bool(self.rng.random() < 0.5)
                forged = [self._forge(f, far) for f in frames]
                out[dest] += forged
                self.sent[("bad_signature", dest)] += len(forged)
        while self._to_replay and self._to_replay[0][0] <= now_s:
            _due, dest, frame = self._to_replay.popleft()
            out[dest].append(frame)
            self.sent[("replay", dest)] += 1
        return out


class AttackedMavlinkLink(MavlinkLink):
    """``MavlinkLink`` with an :class:`Attacker` on the air from ``start_s``, every ``period_s``."""

    def __init__(
        self,
        config,
        radio: bool = False,
        start_s: float = 2.0,
        period_s: float = 0.1,
        replay_delay_s: float = 0.5,
        key: bytes = ATTACKER_KEY,
        **kw,
    ) -> None:
        super().__init__(config, radio, **kw)
        self.key = key
        self.start_s = float(start_s)
        self.period_s = float(period_s)
        self.replay_delay_s = float(replay_delay_s)

    def install(self, sched, fleet, station) -> None:
        super().install(sched, fleet, station)
        clock = (
            self.signing.timestamp_source if self.signing is not None else (lambda: int(sched.now_s * 1e5))
        )
        self.attacker = Attacker(
            [v.sysid for v in self.config.vehicles],
            self.config.origin_lla,
            clock,
            self.replay_delay_s,
            key=self.key,
        )
        end = round(self.config.duration_s / fleet.dt_s) * fleet.dt_s
        sched.every(
            self.period_s, self._attack, priority=PRIORITY_ATTACKER, start_s=self.start_s, until_s=end
        )

    def _write(self, radio_id: str, data: bytes, now_s: float) -> None:
        if data and radio_id == GCS_RADIO:
            self.attacker.overhear("ground", data, now_s)
        super()._write(radio_id, data, now_s)

    def _on_net_output(self, now_s: float, out) -> None:
        for radio_id, data in out:
            if radio_id == GCS_RADIO:  # what the vehicles sent, delivered to the ground
                self.attacker.overhear("vehicle", data, now_s)
        super()._on_net_output(now_s, out)

    def _attack(self, now_s: float) -> None:
        frames = self.attacker.poll(now_s)
        for f in frames["vehicles"]:
            for ep in self.endpoints:
                ep.receive(f, now_s)
        for f in frames["ground"]:
            self.ground.receive(f, now_s)
        self._wake_ground()

    def finish(self):
        extra, files = super().finish()
        extra["link"]["attacker"] = {f"{kind}_to_{dest}": n for (kind, dest), n in self.attacker.sent.items()}
        extra["link"]["attacker"]["rounds"] = self.attacker.rounds
        return extra, files
