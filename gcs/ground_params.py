"""How the ground's MAVLink endpoint behaves: :class:`GroundParams` (defaults and their sources).

Read by every service of ``gcs/ground_endpoint.py``: the handshake (heartbeat rate, retries,
stream request, clock probes: ``gcs/ground_handshake.py``), the intake (stale timeout, clock
offset: ``gcs/ground_intake.py``) and the setpoints (slotted schedule, radio back-off:
``gcs/ground_setpoints.py``). :meth:`GroundParams.for_link` derives them from a fleet's
``[link]`` table, the same in lockstep and real time.
"""

from __future__ import annotations

from dataclasses import dataclass

from gcs.config import StationLink
from link.validate import Check

STALE_PERIODS = 2.5  # assumed: a slow position stream is stale after this many missed periods


@dataclass(frozen=True)
class GroundParams:
    """How the ground's MAVLink endpoint behaves (defaults and their sources)."""

    stale_after_s: float = 1.5  # assumed: 7 missed 5 Hz fixes; the runner raises it for slow streams
    heartbeat_rate_hz: float = 1.0  # confirmed: MAVLink microservice convention, 1 Hz
    mode_retry_s: float = 1.0  # assumed: the brief's 1 Hz retry (MAVSDK retries commands at ~1 s)
    mavlink_version: int = 2  # confirmed: what the vehicles speak by default (link/wire/)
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
    # True: polled position reports (gcs/report_polls.py): the ground asks each vehicle for its
    # GLOBAL_POSITION_INT in its own slot of the guidance period, and asks for no report stream
    poll_reports: bool = False
    # under polled reports: the interval each vehicle is asked to send its HEARTBEAT at
    # (SET_MESSAGE_INTERVAL, with its poll until answered; None: not asked). ArduPilot counts
    # the interval from the command's receipt and keeps that clock (GCS_MAVLINK::
    # set_ap_message_interval, deferred messages), so a whole number of guidance periods puts
    # every heartbeat in the vehicle's slot, after its report, instead of at its boot's phase
    vehicle_heartbeat_interval_s: float | None = None
    radio_backoff: bool = True
    backoff_gap_max_s: float = 1.5

    def __post_init__(self) -> None:
        check = Check(self, "ground.")
        check.positive("stale_after_s", "heartbeat_rate_hz", "mode_retry_s", "backoff_gap_max_s")
        check.one_of("mavlink_version", (1, 2))
        check.number("clock_offset_s", optional=True)
        check.number("request_position_rate_hz", gt=0, optional=True)
        check.number("vehicle_heartbeat_interval_s", gt=0, optional=True)
        check.integer("clock_probes", ge=0)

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
