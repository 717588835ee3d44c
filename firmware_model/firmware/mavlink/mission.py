"""The mission protocol (MISSION_*) for the three mission types, as ArduPlane's
MissionItemProtocol answers it, for a vehicle that stores no item of any type.

The vehicle has no AUTO mode, no geofence and no rally points (its modes are CRUISE, GUIDED,
LOITER and RTL: ``firmware/mode.py``), so each list is empty and holds at most 0 items. It is
still served, because ground software asks for all three lists when it connects:
QGroundControl's InitialConnectStateMachine asks for the mission, then the fence, then the rally
points, each with its own timeout and retries. Every answer goes to the sender (its sysid and
compid), with the request's ``mission_type``:

======================= ==============================================================
message in              answer (ArduPilot ``MissionItemProtocol``)
======================= ==============================================================
MISSION_REQUEST_LIST    MISSION_COUNT 0 (mission, fence, rally); another type: MISSION_ACK UNSUPPORTED
MISSION_REQUEST_INT     MISSION_COUNT 0, then MISSION_ACK INVALID_SEQUENCE (every seq is out of
/ MISSION_REQUEST       range: ArduPilot "educates the GCS on the actual size")
MISSION_COUNT (upload)  0: MISSION_ACK ACCEPTED (an empty list is stored); n > 0: MISSION_ACK
                        NO_SPACE and the STATUSTEXT "Only 0 items are supported", as ArduPlane
                        refuses a list longer than its storage
MISSION_CLEAR_ALL       MISSION_ACK ACCEPTED
MISSION_ITEM_INT        MISSION_ACK DENIED (no upload is in progress)
/ MISSION_ITEM
MISSION_ACK             nothing (the ground's end of a download)
======================= ==============================================================

Over MAVLink 1, a fence or rally transfer is refused (STATUSTEXT "Need mavlink2 for item
transfer" and MISSION_ACK UNSUPPORTED), as ArduPilot requires MAVLink 2 for mission types
other than the mission. AUTOPILOT_VERSION says MISSION_INT (``telemetry.py``). It does not say
MISSION_FENCE or MISSION_RALLY, because the vehicle keeps neither, and QGroundControl therefore
skips those two steps of its connect.
"""

from __future__ import annotations

from firmware_model.firmware.mavlink.outbox import Outbox
from link.wire import mavlink

MISSION_TYPES = (
    mavlink.MAV_MISSION_TYPE_MISSION,
    mavlink.MAV_MISSION_TYPE_FENCE,
    mavlink.MAV_MISSION_TYPE_RALLY,
)
MAX_ITEMS = 0  # of each type: no AUTO mode to fly a mission, no fence, no rally points


class MissionService:
    """Serves the (empty) mission, fence and rally lists.

    Parameters
    ----------
    outbox : Outbox
    version : 1 or 2
        The wire version the vehicle sends (fence and rally need 2).
    counters : dict
        The endpoint's (``mission_requests``, ``mission_refused``).
    """

    def __init__(self, outbox: Outbox, version: int, counters: dict[str, int]) -> None:
        self.outbox = outbox
        self.version = version
        self.counters = counters

    def _type_ok(self, msg, now_s: float) -> bool:
        """The request's mission type is served over this wire version; else refused."""
        kind = int(getattr(msg, "mission_type", 0) or 0)
        if kind not in MISSION_TYPES:
            self._ack(msg, mavlink.MAV_MISSION_UNSUPPORTED)
            return False
        if kind != mavlink.MAV_MISSION_TYPE_MISSION and self.version == 1:
            self.outbox.statustext(mavlink.MAV_SEVERITY_WARNING, "Need mavlink2 for item transfer", now_s)
            self._ack(msg, mavlink.MAV_MISSION_UNSUPPORTED)
            return False
        return True

    def _count(self, msg) -> None:
        self.outbox.send(
            self.outbox.mav.mission_count_encode(
                msg.get_srcSystem(),
                msg.get_srcComponent(),
                MAX_ITEMS,
                int(getattr(msg, "mission_type", 0) or 0),
            )
        )

    def _ack(self, msg, result: int) -> None:
        if result != mavlink.MAV_MISSION_ACCEPTED:
            self.counters["mission_refused"] += 1
        self.outbox.send(
            self.outbox.mav.mission_ack_encode(
                msg.get_srcSystem(), msg.get_srcComponent(), result, int(getattr(msg, "mission_type", 0) or 0)
            )
        )

    # -- messages in ------------------------------------------------------------------------
    def on_request_list(self, msg, now_s: float) -> None:
        self.counters["mission_requests"] += 1
        if self._type_ok(msg, now_s):
            self._count(msg)

    def on_request_item(self, msg, now_s: float) -> None:
        """MISSION_REQUEST_INT / MISSION_REQUEST: no item exists at any seq."""
        self.counters["mission_requests"] += 1
        if self._type_ok(msg, now_s):
            self._count(msg)
            self._ack(msg, mavlink.MAV_MISSION_INVALID_SEQUENCE)

    def on_count(self, msg, now_s: float) -> None:
        """An upload of ``msg.count`` items."""
        self.counters["mission_requests"] += 1
        if not self._type_ok(msg, now_s):
            return
        if msg.count > MAX_ITEMS:
            self._ack(msg, mavlink.MAV_MISSION_NO_SPACE)
            self.outbox.statustext(
                mavlink.MAV_SEVERITY_WARNING, f"Only {MAX_ITEMS} items are supported", now_s
            )
            return
        self._ack(msg, mavlink.MAV_MISSION_ACCEPTED)  # count 0: the transfer is complete

    def on_clear_all(self, msg, now_s: float) -> None:
        self.counters["mission_requests"] += 1
        if self._type_ok(msg, now_s):
            self._ack(msg, mavlink.MAV_MISSION_ACCEPTED)

    def on_item(self, msg, now_s: float) -> None:
        """A MISSION_ITEM(_INT) outside an upload (none is ever in progress)."""
        self._ack(msg, mavlink.MAV_MISSION_DENIED)

    def on_ack(self, msg, now_s: float) -> None:
        """The ground's MISSION_ACK at the end of a download: nothing to do."""
