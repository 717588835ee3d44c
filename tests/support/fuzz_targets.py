"""Fuzz targets: the four places network or file input reaches, each with the bar it must keep
while being fed garbage.

Sans-IO harnesses around the real cores; randomness is a ``numpy.random.Generator`` passed in,
time is each harness's own virtual clock. Driven by the seeded Hypothesis tests
(``tests/hil/test_fuzz_targets.py``) and by the soak (``tools/fuzz_soak.py``, >= 1 000 000
inputs each, atheris or this module's :class:`Mutator`). Test scaffolding, not part of the
product: the fleet target's corpus is the repository's ``examples/*.toml``, from the root its
caller names (:func:`make_target`), and its one file per input goes in a temporary directory.

=============  ===========================================  ====================================
target         input (one datagram / chunk / file)          the bar, checked by ``serve()``
=============  ===========================================  ====================================
``vehicle``    ``VehicleEndpoint.receive``                  a DO_SET_MODE GUIDED is ACKed
               (``firmware_model/firmware/endpoint.py``)             ACCEPTED, a setpoint is applied (the
                                                            fleet's heading is the one sent), a
                                                            GPS fix is sent (GLOBAL_POSITION_INT)
``station``    ``GroundEndpoint.receive``                   the genuine vehicles' heartbeats are
               (``gcs/ground_endpoint.py``)                 counted, their positions handled
                                                            (accepted or refused by a gate, never
                                                            lost), a setpoint goes to each
``radio``      ``RadioNetwork.receive`` from any radio      a genuine frame written by the ground
               (``link/radio``, what ``link-emu`` runs)     reaches every vehicle and one from a
                                                            vehicle reaches the ground, intact
``fleet``      ``load_fleet`` on a file                     only ``FleetError`` (one line), and a
               (``hil/fleet/``)                      valid file still loads, unchanged
=============  ===========================================  ====================================

Every harness also keeps the first bar: no exception escapes ``feed`` (a ``FleetError`` is the
fleet loader's answer, not an escape). A failure of the bar raises :class:`ServiceLost`.

Inputs (:class:`Mutator`): a third random bytes, two thirds mutations of a valid frame or file
from a corpus: bit flips, byte sets, insertions, deletions, truncation, splices, repeated
chunks, rewritten length and flag bytes, the signed flag set with a junk signature, and for
frames *structure-aware* mutation: random field values (NaN, inf, extremes, random ints and
strings) packed into a valid frame with a correct CRC, so the handlers behind the parser are
reached, not only the parser.
"""

from __future__ import annotations

import math
import struct
import tempfile
from collections.abc import Sequence
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from link import wire
from link.wire import mavlink

# messages the structured mutator builds: everything the endpoints handle, and some they do not
FUZZ_MESSAGES = (
    "HEARTBEAT",
    "SET_ATTITUDE_TARGET",
    "COMMAND_LONG",
    "COMMAND_INT",
    "SET_MODE",
    "PARAM_REQUEST_LIST",
    "PARAM_REQUEST_READ",
    "PARAM_SET",
    "GLOBAL_POSITION_INT",
    "ATTITUDE",
    "COMMAND_ACK",
    "STATUSTEXT",
    "RADIO_STATUS",
    "SYS_STATUS",
    "AUTOPILOT_VERSION",
    "HOME_POSITION",
    "PARAM_VALUE",
    "LOCAL_POSITION_NED",
)
_FLOATS = (math.nan, math.inf, -math.inf, 0.0, -0.0, 1e38, -1e38, 1e-45, 1.0, -1.0, 15.0, 7.0, 0.5)
_INT_RANGES = {
    "int8_t": (-128, 127),
    "uint8_t": (0, 255),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}


class ServiceLost(AssertionError):
    """A target stopped serving valid traffic after garbage (the bar every target keeps)."""


def _class_of(name: str):
    return getattr(mavlink, f"MAVLink_{name.lower()}_message")


class Mutator:
    """Random and mutated inputs from a corpus of valid ones (sans-IO; ``rng`` injected)."""

    def __init__(
        self,
        corpus: list[bytes],
        rng: np.random.Generator,
        structured: bool = True,
        max_len: int = 600,
        tokens: tuple[bytes, ...] = (),
    ) -> None:
        if not corpus:
            raise ValueError("the corpus must hold at least one valid input")
        self.corpus = [bytes(c) for c in corpus]
        self.tokens = tuple(tokens)  # for text inputs: inserted or written over a span
        self.rng = rng
        self.structured = structured
        self.max_len = max_len
        self._codec = wire.WireCodec(1, 1)

    # -- values ----------------------------------------------------------------------------------
    def _int(self, kind: str) -> int:
        lo, hi = _INT_RANGES[kind]
        r = self.rng.random()
        if r < 0.3:
            return int(self.rng.choice([lo, hi, 0, 1, lo + 1, hi - 1]))
        if r < 0.6:
            return (
                int(self.rng.integers(0, min(hi, 300) + 1)) if lo >= 0 else int(self.rng.integers(-300, 301))
            )
        return int(lo + int(self.rng.random() * (hi - lo)))

    def _float(self) -> float:
        r = self.rng.random()
        if r < 0.4:
            return float(self.rng.choice(_FLOATS))
        if r < 0.7:
            return float(self.rng.uniform(-300.0, 300.0))
        return float(np.float32(self.rng.standard_normal() * 10.0 ** self.rng.integers(-5, 30)))

    def _value(self, kind: str, length: int):
        if kind == "char":
            n = int(self.rng.integers(0, max(length, 1) + 1))
            return bytes(self.rng.integers(0, 256, n, dtype=np.uint8))
        one = (lambda: self._float()) if kind in ("float", "double") else (lambda: self._int(kind))
        return [one() for _ in range(length)] if length else one()

    def structured_frame(self) -> bytes:
        """A valid frame (correct CRC) of a message with random field values and ids."""
        name = FUZZ_MESSAGES[int(self.rng.integers(len(FUZZ_MESSAGES)))]
        cls = _class_of(name)
        ids = (
            int(self.rng.choice([1, 2, 3, 7, 51, 255, 0, int(self.rng.integers(256))])),
            int(self.rng.choice([1, 190, 68, 0, int(self.rng.integers(256))])),
        )
        codec = self._codec
        codec.mav.srcSystem, codec.mav.srcComponent = ids  # one codec for every identity: bounded
        args = []
        for fname in cls.fieldnames:
            i = cls.ordered_fieldnames.index(fname)
            args.append(self._value(cls.fieldtypes[cls.fieldnames.index(fname)], cls.array_lengths[i]))
        try:
            msg = cls(*args)
            return codec.pack(msg)
        except (struct.error, OverflowError, ValueError, TypeError):
            return self.pick()

    # -- bytes -------------------------------------------------------------------------------------
    def pick(self) -> bytes:
        return self.corpus[int(self.rng.integers(len(self.corpus)))]

    def random_bytes(self) -> bytes:
        n = int(self.rng.integers(0, 300))
        data = bytearray(self.rng.integers(0, 256, n, dtype=np.uint8))
        if n and self.rng.random() < 0.5:  # magic bytes, so frame candidates start
            for _ in range(int(self.rng.integers(1, 4))):
                data[int(self.rng.integers(n))] = int(self.rng.choice([0xFD, 0xFE]))
        return bytes(data)

    def mutate(self, data: bytes) -> bytes:
        b = bytearray(data)
        for _ in range(int(self.rng.integers(1, 4))):
            op = int(self.rng.integers(13 if self.tokens else 11))
            n = len(b)
            if op == 0 and n:  # flip bits
                for _ in range(int(self.rng.integers(1, 9))):
                    b[int(self.rng.integers(n))] ^= 1 << int(self.rng.integers(8))
            elif op == 1 and n:  # set a byte
                b[int(self.rng.integers(n))] = int(
                    self.rng.choice([0, 0xFF, 0xFD, 0xFE, 0x7F, 0x80, int(self.rng.integers(256))])
                )
            elif op == 2:  # insert random bytes
                at = int(self.rng.integers(n + 1))
                b[at:at] = bytes(self.rng.integers(0, 256, int(self.rng.integers(1, 16)), dtype=np.uint8))
            elif op == 3 and n:  # delete a span
                at = int(self.rng.integers(n))
                del b[at : at + int(self.rng.integers(1, 16))]
            elif op == 4 and n:  # truncate
                del b[int(self.rng.integers(n)) :]
            elif op == 5:  # splice another corpus item in
                other = self.pick()
                at = int(self.rng.integers(len(b) + 1))
                b[at:at] = other[int(self.rng.integers(len(other) + 1)) :]
            elif op == 6 and n:  # repeat a chunk
                at = int(self.rng.integers(n))
                b[at:at] = b[at : at + int(self.rng.integers(1, 64))] * int(self.rng.integers(1, 5))
            elif op == 7 and n > 1:  # a frame's length byte
                b[1] = int(self.rng.integers(256))
            elif op == 8 and n > 2:  # incompat flags: signed, unknown
                b[2] = int(self.rng.choice([0x01, 0x02, 0x80, 0xFF, int(self.rng.integers(256))]))
            elif op == 9 and n > 2 and b[0] == 0xFD:  # signed flag + a junk signature block
                b[2] |= 0x01
                b += bytes(self.rng.integers(0, 256, 13, dtype=np.uint8))
            elif op == 10:  # another input appended
                b += self.pick()
            elif op == 11:  # a token inserted
                at = int(self.rng.integers(n + 1))
                b[at:at] = self.tokens[int(self.rng.integers(len(self.tokens)))]
            elif op == 12 and n:  # a token over a span
                at = int(self.rng.integers(n))
                b[at : at + int(self.rng.integers(1, 12))] = self.tokens[
                    int(self.rng.integers(len(self.tokens)))
                ]
        return bytes(b[: self.max_len])

    def next(self) -> bytes:
        r = self.rng.random()
        if r < 1 / 3:
            return self.random_bytes()
        if self.structured and r < 0.6:
            frame = self.structured_frame()
            return frame if self.rng.random() < 0.7 else self.mutate(frame)
        return self.mutate(self.pick())


# -- the vehicle endpoint -------------------------------------------------------------------------
def _ground_codec(signing=None) -> wire.WireCodec:
    return wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID, signing=signing)


def vehicle_corpus(g: wire.WireCodec, s: int = 1) -> list[bytes]:
    """Valid frames a ground station sends a vehicle of sysid ``s`` (the seed corpus)."""
    m = g.mav
    custom = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    return [
        g.pack(m.heartbeat_encode(mavlink.MAV_TYPE_GCS, 8, 0, 0, 4)),
        g.pack(m.set_attitude_target_encode(0, s, 1, 7, [1.0, 0, 0, 0], 0, 0, 0, 0.5)),
        g.pack(m.command_long_encode(s, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, custom, 15, 0, 0, 0, 0, 0)),
        g.pack(m.command_int_encode(s, 1, 0, mavlink.MAV_CMD_DO_SET_MODE, 0, 0, custom, 7, 0, 0, 0, 0, 0)),
        g.pack(m.set_mode_encode(s, 1, 12)),
        g.pack(m.param_request_list_encode(s, 1)),
        g.pack(m.param_request_read_encode(s, 1, b"FS_LONG_TIMEOUT", -1)),
        g.pack(m.param_set_encode(s, 1, b"FS_LONG_ACTN", 1.0, mavlink.MAV_PARAM_TYPE_REAL32)),
        g.pack(m.command_long_encode(s, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 30, 1e5, 0, 0, 0, 0, 0)),
        g.pack(m.command_long_encode(s, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)),
        g.pack(m.command_long_encode(s, 1, mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, 0, 14, -1, 0, 0, 0, 0)),
    ]


class VehicleTarget:
    """One emulated vehicle (ideal avionics, sysid 1) and its endpoint."""

    name = "vehicle"
    SYSID = 1

    def __init__(self, rng: np.random.Generator, design=None) -> None:
        from firmware_model.firmware.endpoint import VehicleEndpoint
        from firmware_model.vehicle import InitialCondition, VehicleBatch, VehicleParams

        self.rng = rng
        self.batch = VehicleBatch(
            [InitialCondition((0.0, 0.0, -100.0), 0.0)],
            VehicleParams(),
            rng=np.random.default_rng(int(rng.integers(2**32))),
            design=design,
        )
        self.ep = VehicleEndpoint(self.batch, 0, self.SYSID)
        self.gcs = _ground_codec()
        self.inputs = 0
        self.rounds = 0
        self.tx_bytes = 0

    def corpus(self) -> list[bytes]:
        return vehicle_corpus(self.gcs, self.SYSID)

    def feed(self, data: bytes) -> None:
        self.inputs += 1
        now = self.batch.time_s
        self.ep.receive(data, now)
        self.tx_bytes += len(self.ep.poll(now))

    def serve(self) -> None:
        """Valid traffic after the garbage: mode ACKed, setpoint applied, a fix sent."""
        self.rounds += 1
        g, m, s = self.gcs, self.gcs.mav, self.SYSID
        now = self.batch.time_s
        heading = float(self.rng.uniform(-3.0, 3.0))
        q = wire.euler_to_quaternion(0.0, 0.0, heading)
        valid = (
            g.pack(
                m.command_long_encode(
                    s,
                    1,
                    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                    0,
                    float(mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT),
                    0,
                    0,
                    0,
                    0,
                    0,
                    0,
                )
            )
            + g.pack(
                m.command_long_encode(
                    s,
                    1,
                    mavlink.MAV_CMD_DO_SET_MODE,
                    0,
                    float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                    float(wire.CUSTOM_MODE_GUIDED),
                    0,
                    0,
                    0,
                    0,
                    0,
                )
            )
            + g.pack(
                m.set_attitude_target_encode(
                    wire.boot_ms(now), s, 1, wire.TYPEMASK_BODY_RATES_IGNORE, list(q), 0, 0, 0, 0.5
                )
            )
        )
        before = self.ep.counters["setpoints_applied"]
        self.ep.receive(valid, now)
        got = self.gcs.parse(self.ep.poll(now))
        acks = [x for x in got if x.get_type() == "COMMAND_ACK" and x.command == mavlink.MAV_CMD_DO_SET_MODE]
        if not acks or acks[-1].result != mavlink.MAV_RESULT_ACCEPTED:
            raise ServiceLost(f"vehicle: DO_SET_MODE GUIDED not ACKed ACCEPTED (got {acks})")
        if self.ep.counters["setpoints_applied"] != before + 1:
            raise ServiceLost("vehicle: a valid setpoint in GUIDED was not applied")
        psi = self.batch.setpoint(0)[3]
        if abs(math.remainder(psi - heading, 2 * math.pi)) > 1e-5:
            raise ServiceLost(f"vehicle: heading setpoint {psi!r} is not the {heading!r} sent")
        fixes = 0
        for _ in range(int(round(0.25 / self.batch.dt_s))):
            self.batch.tick()
            fixes += sum(
                x.get_type() == "GLOBAL_POSITION_INT" for x in self.gcs.parse(self.ep.poll(self.batch.time_s))
            )
        if not fixes:
            raise ServiceLost("vehicle: no GLOBAL_POSITION_INT sent in 0.25 s (5 Hz GPS)")

    def stats(self) -> dict:
        c = self.ep.counters
        return {
            "inputs": self.inputs,
            "rounds": self.rounds,
            "frames_ok": c["frames_ok"],
            "crc_errors": c["crc_errors"],
            "garbage_bytes": c["garbage_bytes"],
            "statustexts_kept": len(self.ep.statustexts),
            "tx_bytes": self.tx_bytes,
            "parser_pending_bytes": self.ep.codec.parser.pending_bytes,
        }


# -- the station endpoint -------------------------------------------------------------------------
class StationTarget:
    """The ground endpoint of three vehicles (sysids 1, 2, 3) on a known clock offset."""

    name = "station"
    ORIGIN = (35.0, 139.0, 100.0)
    SPEED_MPS = 12.5

    def __init__(self, rng: np.random.Generator) -> None:
        from gcs.ground_endpoint import GroundEndpoint, GroundParams

        self.rng = rng
        self.now_s = 0.0
        self.ground = GroundEndpoint(
            [("A", 1), ("B", 2), ("C", 3)], self.ORIGIN, GroundParams(clock_offset_s=0.0), now_s=0.0
        )
        self.vehicles = {s: wire.WireCodec(s, wire.VEHICLE_COMPID) for s in (1, 2, 3)}
        self.inputs = 0
        self.rounds = 0
        self.handled_positions = 0

    def _position(self, sysid: int, t: float) -> bytes:
        c = self.vehicles[sysid]
        n, e, d = self.SPEED_MPS * t, 20.0 * sysid, -100.0
        lat, lon, alt = wire.ned_to_geodetic((n, e, d), self.ORIGIN)
        return c.pack(
            wire.GlobalPosition(t, lat, lon, alt, -d, (self.SPEED_MPS, 0.0, 0.0), 0.0).encode(c.mav)
        )

    def _heartbeat(self, sysid: int) -> bytes:
        c = self.vehicles[sysid]
        return c.pack(
            c.mav.heartbeat_encode(**wire.heartbeat_fields(armed=True, guided=True, failsafe=False))
        )

    def corpus(self) -> list[bytes]:
        out = []
        for s in (1, 2, 3):
            c = self.vehicles[s]
            out += [
                self._heartbeat(s),
                self._position(s, 1.0),
                c.pack(c.mav.command_ack_encode(176, 0, 0, 0, 255, 190)),
                c.pack(c.mav.statustext_encode(2, b"Failsafe: no setpoint 2s")),
                c.pack(c.mav.attitude_encode(1000, 0.1, 0.0, 1.0, 0, 0, 0)),
            ]
        radio = wire.WireCodec(51, 68)
        out.append(radio.pack(radio.mav.radio_status_encode(200, 190, 80, 10, 5, 3, 1)))
        return out

    def feed(self, data: bytes) -> None:
        self.inputs += 1
        self.ground.receive(data, self.now_s)
        self.ground.poll(self.now_s)

    def serve(self) -> None:
        """The genuine vehicles' traffic is handled, and a setpoint goes to each."""
        self.rounds += 1
        self.now_s += 0.2
        c = self.ground.counters
        heartbeats = c["heartbeats"]
        handled = c["positions"] + c.get("rejected_positions", 0)
        data = b"".join(self._heartbeat(s) + self._position(s, self.now_s) for s in (1, 2, 3))
        self.ground.receive(data, self.now_s)
        if c["heartbeats"] != heartbeats + 3:
            raise ServiceLost(f"station: {c['heartbeats'] - heartbeats} of 3 genuine heartbeats counted")
        now_handled = c["positions"] + c.get("rejected_positions", 0)
        if now_handled != handled + 3:
            raise ServiceLost(f"station: {now_handled - handled} of 3 genuine positions handled")
        self.handled_positions += 3
        n = len(self.ground.vehicles)
        zeros = np.zeros(n)
        step = SimpleNamespace(
            commands=SimpleNamespace(
                U_mps=np.full(n, self.SPEED_MPS), phi_rad=zeros, theta_rad=zeros, psi_rad=zeros
            )
        )
        out = self.ground.commands(step, self.now_s)
        for s in (1, 2, 3):
            msgs = wire.WireCodec(s, 1).parse(out.get(s, b""))
            if not any(m.get_type() == "SET_ATTITUDE_TARGET" and m.target_system == s for m in msgs):
                raise ServiceLost(f"station: no setpoint for sysid {s}")

    def stats(self) -> dict:
        c = self.ground.counters
        return {
            "inputs": self.inputs,
            "rounds": self.rounds,
            "frames_ok": c["frames_ok"],
            "positions": c["positions"],
            "rejected_positions": c.get("rejected_positions", 0),
            "unknown_sysid": c["unknown_sysid"],
            "garbage_bytes": c["garbage_bytes"],
            "link_history_kept": sum(len(v.link.history) for v in self.ground.vehicles),
            "statustexts_kept": sum(len(v.statustexts) for v in self.ground.vehicles),
            "parser_pending_bytes": self.ground.codec.parser.pending_bytes,
        }


# -- the radio model (link-emu) --------------------------------------------------------------------
class RadioTarget:
    """The MU-2-429 network of ``link-emu`` (a ground radio, the hub, and three vehicle radios)."""

    name = "radio"
    RADIOS = ("gcs", "V1", "V2", "V3")
    INPUT_GAP_S = 0.01  # model time between two garbage inputs

    def __init__(self, rng: np.random.Generator) -> None:
        from link.radio.network import RadioNetwork
        from link.radio.params import RadioParams

        self.rng = rng
        self.net = RadioNetwork(
            list(self.RADIOS), RadioParams(), rng=np.random.default_rng(int(rng.integers(2**32))), hub="gcs"
        )
        self.now_s = 0.0
        self.inputs = 0
        self.rounds = 0
        self.delivered_bytes = 0
        self.ground = _ground_codec()
        self.vehicle = wire.WireCodec(1, 1)

    def corpus(self) -> list[bytes]:
        g, m = self.ground, self.ground.mav
        v, vm = self.vehicle, self.vehicle.mav
        lat, lon, alt = wire.ned_to_geodetic((10.0, 20.0, -100.0), (35.0, 139.0, 100.0))
        return [
            g.pack(m.heartbeat_encode(mavlink.MAV_TYPE_GCS, 8, 0, 0, 4)),
            g.pack(m.set_attitude_target_encode(0, 1, 1, 7, [1.0, 0, 0, 0], 0, 0, 0, 0.5)),
            g.pack(m.command_long_encode(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 15, 0, 0, 0, 0, 0)),
            v.pack(vm.heartbeat_encode(**wire.heartbeat_fields(True, True, False))),
            v.pack(wire.GlobalPosition(1.0, lat, lon, alt, 100.0, (12.5, 0, 0), 0.0).encode(vm)),
        ]

    def _advance(self, until_s: float) -> list:
        out = []
        while True:
            t = self.net.next_event_s()
            if t > until_s:
                break
            self.now_s = max(self.now_s, t)
            out += self.net.poll(self.now_s)
        self.now_s = until_s
        out += self.net.poll(self.now_s)
        self.delivered_bytes += sum(len(d) for _, d in out)
        return out

    def feed(self, data: bytes) -> None:
        self.inputs += 1
        radio = self.RADIOS[int(self.rng.integers(len(self.RADIOS)))]
        if data:
            self.net.receive(radio, data, self.now_s)
        self._advance(self.now_s + self.INPUT_GAP_S)

    def serve(self) -> None:
        """After the queues drain, a genuine frame from the ground reaches every vehicle and
        one from V1 reaches the ground."""
        self.rounds += 1
        for _ in range(60):  # until every queued garbage byte is on the air or dropped (<= 10 min)
            if not any(self.net.modem(r).queue_bytes() for r in self.RADIOS):
                break
            self._advance(self.now_s + 10.0)
        else:
            raise ServiceLost("radio: the queues did not drain in 600 s of model time")
        self._advance(self.now_s + 5.0)  # the last packets' air time and UART out
        marker = float(self.rounds)
        up = self.ground.pack(self.ground.mav.command_long_encode(1, 1, 31000, 0, marker, 0, 0, 0, 0, 0, 0))
        down = self.vehicle.pack(
            self.vehicle.mav.command_ack_encode(31000, 0, int(self.rounds) % 256, 0, 255, 190)
        )
        self.net.receive("gcs", up, self.now_s)
        got = self._advance(self.now_s + 2.0)  # the uplink's air time (half duplex), then the reply
        self.net.receive("V1", down, self.now_s)
        got += self._advance(self.now_s + 10.0)
        by_radio: dict[str, bytes] = {}
        for radio, data in got:
            by_radio[radio] = by_radio.get(radio, b"") + bytes(data)
        for v in ("V1", "V2", "V3"):
            if up not in by_radio.get(v, b""):
                raise ServiceLost(f"radio: the ground's frame did not reach {v} intact")
        if down not in by_radio.get("gcs", b""):
            raise ServiceLost("radio: V1's frame did not reach the ground intact")

    def stats(self) -> dict:
        s = self.net.stats()
        drops: dict[str, int] = {}
        latency_keys = 0
        for r in self.RADIOS:
            for k, v in s["radios"][r]["drops"].items():
                drops[k] = drops.get(k, 0) + v
            latency_keys += len(s["radios"][r]["latency"])
        return {
            "inputs": self.inputs,
            "rounds": self.rounds,
            "model_s": round(self.now_s, 3),
            "delivered_bytes": self.delivered_bytes,
            "drops": drops,
            "latency_table_entries": latency_keys,
        }  # per message name: grows with invented ids


FLEET_TOKENS = (
    b"=",
    b"[",
    b"]",
    b"[[vehicle]]\n",
    b"[[schedule]]\n",
    b"[signing]\n",
    b'"',
    b"'",
    b"\n",
    b",",
    b"{",
    b"}",
    b"nan",
    b"inf",
    b"-inf",
    b"1e999",
    b"-1",
    b"0",
    b"300",
    b"1e-320",
    b"true",
    b"0x7f",
    b"sysid = 0\n",
    b"rate_hz = 0\n",
    b"duration_s = -1\n",
    b'key_file = "/dev/zero"\n',
    b'key = "00"\n',
    b'mode = "radio"\n',
    b"at_s = 1e308\n",
    b"\x00",
    b"\xff",
    b"\xc3\xa9",
    b"1979-05-27T07:32:00Z",
    b'"""',
    b"[fleet]\n",
    b"[link]\n",
    b"mavlink_version = 1\n",
)


# -- the fleet loader -------------------------------------------------------------------------------
class FleetTarget:
    """``load_fleet`` on fleet files mutated from valid ones (the repository's examples).

    Parameters
    ----------
    rng : numpy.random.Generator
    examples : sequence of Path
        The valid fleet files, the corpus; the first is the one every serve round reloads
        (:func:`fleet_examples` gives the repository's).
    """

    name = "fleet"

    def __init__(self, rng: np.random.Generator, examples: Sequence[Path]) -> None:
        from hil import fleet

        self.batch = fleet
        self.rng = rng
        self.examples = sorted(Path(p) for p in examples)
        if not self.examples:
            raise ValueError("the fleet target needs at least one valid fleet file")
        # one file per input, where tempfile says (TMPDIR=/dev/shm: in memory, ~4x faster than disk)
        self._dir = tempfile.TemporaryDirectory(prefix="fuzz-fleet-")
        self.path = Path(self._dir.name) / "fuzz.toml"
        self.valid = self.examples[0].read_bytes()
        self.reference = self._load(self.valid)
        self.inputs = 0
        self.rounds = 0
        self.outcomes = {"loaded": 0, "refused": 0}

    def corpus(self) -> list[bytes]:
        return [p.read_bytes() for p in self.examples]

    def mutator(self, rng: np.random.Generator) -> Mutator:
        return Mutator(self.corpus(), rng, structured=False, max_len=20000, tokens=FLEET_TOKENS)

    def _load(self, data: bytes):
        self.path.write_bytes(data)
        return self.batch.load_fleet(self.path)

    def feed(self, data: bytes) -> None:
        self.inputs += 1
        try:
            self._load(data)
        except self.batch.FleetError as exc:
            text = str(exc)
            if "\n" in text or not text:
                raise ServiceLost(f"fleet: the error is not one line: {text!r}") from None
            self.outcomes["refused"] += 1
            return
        self.outcomes["loaded"] += 1

    def serve(self) -> None:
        self.rounds += 1
        again = self._load(self.valid)
        if (again.vehicles, again.phases, again.link) != (
            self.reference.vehicles,
            self.reference.phases,
            self.reference.link,
        ):
            raise ServiceLost("fleet: a valid file loads differently after garbage")

    def stats(self) -> dict:
        return {"inputs": self.inputs, "rounds": self.rounds, **self.outcomes}

    def close(self) -> None:
        self._dir.cleanup()


def mutator_for(target, rng: np.random.Generator) -> Mutator:
    """The input generator of a target: its own (the fleet's text mutator) or frames."""
    own = getattr(target, "mutator", None)
    return own(rng) if own is not None else Mutator(target.corpus(), rng)


TARGETS = {"vehicle": VehicleTarget, "station": StationTarget, "radio": RadioTarget, "fleet": FleetTarget}


def fleet_examples(root: Path) -> list[Path]:
    """The repository's example fleet files, under ``root`` (the repository root)."""
    found = sorted((Path(root) / "examples").glob("*.toml"))
    if not found:
        raise FileNotFoundError(f"no examples/*.toml under {root}: give the repository root")
    return found


def make_target(name: str, rng: np.random.Generator, root: Path):
    """The target ``name`` of :data:`TARGETS`; ``root``, the repository root, gives the fleet
    target its corpus (the other targets build theirs from the wire contract)."""
    if name == "fleet":
        return FleetTarget(rng, fleet_examples(root))
    return TARGETS[name](rng)


def frame_with_crc(msgid: int, payload: bytes, sysid: int = 1, compid: int = 1, seq: int = 0) -> bytes:
    """A MAVLink 2 frame of ``msgid`` carrying ``payload`` (truncated to 255 bytes) with a correct
    CRC, so arbitrary payload bytes reach the handlers (a fuzzer cannot guess a CRC)."""
    entry = mavlink.mavlink_map.get(msgid)
    if entry is None:
        raise ValueError(f"unknown message id {msgid}")
    payload = bytes(payload[:255])
    header = struct.pack(
        "<BBBBBBBHB",
        0xFD,
        len(payload),
        0,
        0,
        seq & 0xFF,
        sysid & 0xFF,
        compid & 0xFF,
        msgid & 0xFFFF,
        msgid >> 16,
    )
    crc = mavlink.x25crc(header[1:] + payload)
    crc.accumulate(bytes([entry.crc_extra]))
    return header + payload + struct.pack("<H", crc.crc)


FUZZ_MSGIDS = tuple(_class_of(name).id for name in FUZZ_MESSAGES)
