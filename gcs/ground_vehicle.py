"""What the ground station knows of one vehicle's link: :class:`VehicleLink`, and its reports.

One record per vehicle of the fleet, shared by the services of ``gcs/ground_endpoint.py``: the
intake (``gcs/ground_intake.py``) writes its status, reports, clock offset and binding; the
handshake (``gcs/ground_handshake.py``) and the speed commands (``gcs/speed_command.py``) keep
their retried commands in ``commands`` (MAV_CMD id -> ``gcs.command_retry.CommandRetry``, so a
COMMAND_ACK finds its command by id); the mode rule (``gcs/ground_alarms.py``) keeps the
engagement and takeover fields. Plain data: no behaviour but a few read-only views.
"""

from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass, field

import numpy as np

from gcs.command_retry import CommandRetry
from gcs.link_state import LinkState, LinkStateMachine
from gcs.plausibility import PlausibilityParams, ReportGate
from link import wire
from link.peer_binding import PeerBinding

STATUSTEXT_KEEP = 20  # per vehicle, for the summary


@dataclass
class PositionReport:
    """One decoded GLOBAL_POSITION_INT, ready for the station."""

    time_station_s: float  # time of validity on the station clock
    received_s: float
    boot_s: float  # time_boot_ms / 1000 on the vehicle's clock
    pos_ned_m: np.ndarray  # (3,)
    vel_ned_mps: np.ndarray  # (3,)


NETWORK_STRIDE = 256  # a vehicle key's network part: key = network * 256 + sysid


def vehicle_key(network: int, sysid: int) -> int:
    """The station's key of vehicle ``sysid`` on MAVLink network ``network`` (an index from 0):
    ``network * 256 + sysid``. Network 0's keys are its sysids, so a station of one network is
    keyed as before; 0 stays the broadcast key (no vehicle has sysid 0)."""
    return network * NETWORK_STRIDE + sysid


@dataclass
class VehicleLink:
    """Everything the ground knows about one vehicle's link."""

    index: int
    name: str
    sysid: int
    link: LinkStateMachine
    network: int = 0  # its MAVLink network (an index; the key is vehicle_key(network, sysid))
    key: int = -1  # vehicle_key(network, sysid), set by vehicle_links
    status: wire.VehicleStatus | None = None
    heard_s: float | None = None  # last valid frame of any kind
    last_heartbeat_s: float | None = None
    last_position_rx_s: float | None = None
    report: PositionReport | None = None
    report_new: bool = False
    offset_s: float | None = None  # station time - vehicle boot time (known, or the running minimum)
    offset_from: str | None = None  # "known" | "probe" | "position": the sample that set it
    probe_samples: int = 0
    engaged: bool = False  # seen guided (ACK ACCEPTED or HEARTBEAT) at least once
    engaged_s: float | None = None
    guided_now: bool = False  # the latest word (HEARTBEAT, or our mode request's ACK): in GUIDED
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
    commands: dict[int, CommandRetry] = field(default_factory=dict)  # MAV_CMD id -> its retry
    # the handshake's retries (gcs/ground_handshake.py), also in commands: by what they ask
    mode: CommandRetry | None = None  # DO_SET_MODE GUIDED
    stream: CommandRetry | None = None  # SET_MESSAGE_INTERVAL for GLOBAL_POSITION_INT
    probe: CommandRetry | None = None  # REQUEST_MESSAGE ATTITUDE (the clock probes)
    setpoints_sent: int = 0
    rx_types: Counter = field(default_factory=Counter)
    statustexts: deque = field(
        default_factory=lambda: deque(maxlen=STATUSTEXT_KEEP)
    )  # (now_s, severity, text)

    @property
    def state(self) -> LinkState:
        return self.link.state

    @property
    def mode_requests(self) -> int:
        return self.mode.sent

    @property
    def mode_acks(self) -> Counter:  # MAV_RESULT -> count
        return self.mode.results

    @property
    def mode_request_open(self) -> bool:
        """A GUIDED request of ours awaits its answer."""
        return self.mode.pending

    @property
    def stream_requests(self) -> int:
        return self.stream.sent

    @property
    def stream_result(self) -> int | None:
        return self.stream.result

    @property
    def stream_done(self) -> bool:
        """Not requested, or answered (accepted or refused: either way nothing to retry)."""
        return self.stream.stopped

    @property
    def probe_requests(self) -> int:
        return self.probe.sent


def vehicle_links(vehicles, origin_lla, now_s: float, facts=None) -> list[VehicleLink]:
    """One record per ``(name, sysid)`` or ``(name, sysid, network)`` of ``vehicles`` (index i:
    the station's vehicle i; network default 0), each with its plausibility gate: bounds from
    ``facts`` (one ``gcs.config.VehicleFacts`` per vehicle), or None: the wire's speed envelope
    and the EB-85A's error. A sysid must be unique within its network."""
    vehicles = [tuple(v) if len(v) == 3 else (*v, 0) for v in vehicles]
    if not vehicles:
        raise ValueError("GroundEndpoint needs at least one vehicle")
    keys = [vehicle_key(int(net), int(s)) for _, s, net in vehicles]
    if len(set(keys)) != len(keys):
        if all(int(net) == 0 for *_, net in vehicles):
            raise ValueError(f"vehicle sysids must be unique; got {[int(s) for _, s, _ in vehicles]}")
        raise ValueError(
            f"vehicle sysids must be unique within a network; got {[(int(n), int(s)) for _, s, n in vehicles]}"
        )
    n = len(vehicles)
    if facts is not None and len(facts) != n:
        raise ValueError(f"facts must be one per vehicle ({n}); got {len(facts)}")
    out = []
    for i, (name, sysid, net) in enumerate(vehicles):
        gate = PlausibilityParams() if facts is None else PlausibilityParams.for_vehicle(facts[i])
        out.append(
            VehicleLink(
                i,
                str(name),
                int(sysid),
                LinkStateMachine(now_s),
                network=int(net),
                key=keys[i],
                gate=ReportGate(gate, origin_lla),
            )
        )
    return out
