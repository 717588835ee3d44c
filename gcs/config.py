"""What the ground station is told before it flies: its configuration, as plain data.

The station never reads the fleet file itself: the composition layer (``hil/fleet/``)
validates the file and hands the station a :class:`StationConfig`. Nothing here knows an
airframe or a sensor; what the station needs to know about the vehicles (span, position error,
speed envelope) arrives as :class:`VehicleFacts`, the vehicle's own published description
(``firmware_model/description.py`` for an emulated vehicle, the fleet file for a real one).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from gcs.guidance import GuidanceParams
from gcs.potential import Pattern
from gcs.safety import GpsErrorModel


@dataclass(frozen=True)
class Phase:
    """One phase of the formation schedule: the pattern flown from ``start_s`` on."""

    start_s: float
    pattern: Pattern


@dataclass(frozen=True)
class VehicleFacts:
    """What a vehicle publishes about itself, for the station's preflight and safety checks.

    Every field is in SI units; the sources are the vehicle's (an emulated vehicle's come from
    its airframe and sensor parameter tables).
    """

    wingspan_m: float  # the airframe's span: two vehicles closer than this touch
    gps_accuracy_m: float  # the position error as the vehicle states it (the EB-85A's 2.6 m)
    gps_relative_m: float  # the part of it that differs between two vehicles of one fleet
    airspeed_min_mps: float
    airspeed_trim_mps: float
    airspeed_max_mps: float
    # How the vehicle follows a setpoint (its command shaper's limits): what the station's
    # link-designed guidance (``[guidance] law = "link"``, gcs/predictor.py) predicts it with.
    accel_max_mps2: float  # the airspeed reference rises at most this fast
    decel_max_mps2: float  # ... and falls at most this fast (the slow side: little thrust below trim)
    bank_max_deg: float  # the coordinated-turn bank limit
    roll_rate_max_dps: float  # the bank's rate limit
    heading_gain_per_s: float  # heading error -> turn rate gain of the vehicle's own heading loop
    # the speed it is told (SET_ATTITUDE_TARGET thrust, DO_CHANGE_SPEED) is an airspeed: over
    # the ground it flies that times the ratio the station estimates (ArduPlane: True)
    speed_is_airspeed: bool = True
    # The GPS error model behind gps_accuracy_m, for the safety distance (gcs/safety.py): total
    # 1-sigma per axis (north, east, down), the variance fraction every receiver of the fleet
    # shares, and the correlation of two receivers' own parts. None: no GPS error (ideal
    # sensors: the vehicle reports its truth).
    gps_sigma_ned_m: tuple[float, float, float] | None = None
    gps_common_fraction: float = 0.0
    gps_own_correlation: float = 0.0
    gps_resolution_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # a fix's quantization step per axis
    position_report_error_m: float = 0.0  # the largest error of a position report itself (its resolution)

    def gps_error_model(self) -> GpsErrorModel | None:
        """The GPS error model for ``gcs.safety.safety_distance`` (None: no GPS error)."""
        if self.gps_sigma_ned_m is None:
            return None
        sn, se, sd = self.gps_sigma_ned_m
        rn, re_, rd = self.gps_resolution_ned_m
        return GpsErrorModel(
            (float(sn), float(se), float(sd)),
            self.gps_common_fraction,
            self.gps_own_correlation,
            (float(rn), float(re_), float(rd)),
        )


@dataclass(frozen=True)
class StationVehicle:
    """One vehicle as the station knows it."""

    name: str
    sysid: int
    offset_m: tuple[float, float, float]  # where the fleet file places it at t = 0, NED from the centre
    heading_deg: float
    url: str | None  # the station's transport URL for it (the fleet file's ``gcs_url``), if any
    # what its SET_ATTITUDE_TARGET means (link.wire.COMMAND_PROFILES): "paper" (U in thrust,
    # heading flown) or "ardupilot" (roll and pitch flown, airspeed by DO_CHANGE_SPEED)
    command_profile: str = "paper"
    # its MAVLink network (an index into StationConfig.networks; 0 when the fleet names none):
    # the station keys the vehicle by (network, sysid), gcs.ground_vehicle.vehicle_key
    network: int = 0


@dataclass(frozen=True)
class StationLink:
    """The fleet's ``[link]`` table as the station uses it."""

    mode: str  # "direct" (no bytes: lockstep only) | "mavlink" | "radio"
    mavlink_version: int
    position_rate_hz: float | None  # the vehicles' GLOBAL_POSITION_INT rate; None: one per fix
    vehicle_heartbeat_rate_hz: float
    ground_heartbeat_rate_hz: float
    reports: str = "stream"  # "polled": the ground polls each report (gcs/report_polls.py)


@dataclass(frozen=True)
class StationConfig:
    """Everything the station needs to fly a fleet."""

    name: str
    source: str  # where it came from (the fleet file's path), for messages
    duration_s: float
    origin_lla: tuple[float, float, float]
    centre0_m: tuple[float, float, float]
    phases: tuple[Phase, ...]
    guidance_rate_hz: float
    guidance: GuidanceParams
    vehicles: tuple[StationVehicle, ...]
    link: StationLink
    facts: tuple[VehicleFacts, ...]  # one per vehicle, in ``vehicles`` order
    # "ground": the station evaluates the field and sends setpoints; "onboard": every vehicle
    # evaluates it and the station commands the formation (gcs/formation_commander.py)
    guidance_where: str = "ground"
    # the fleet's [[network]] names, in order (a vehicle's ``network`` indexes them); (): one
    # network, unnamed
    networks: tuple[str, ...] = ()

    def phase_index_at(self, t_s: float) -> int:
        return phase_index_at(self.phases, t_s)

    def pattern_at(self, t_s: float) -> Pattern:
        return self.phases[self.phase_index_at(t_s)].pattern


def phase_index_at(phases: Sequence[Phase], t_s: float) -> int:
    """Index of the schedule phase in force at ``t_s`` (a change at t belongs to the new phase)."""
    idx = 0
    for k, ph in enumerate(phases):
        if ph.start_s <= t_s + 1e-12:
            idx = k
    return idx


def phase_indices_at(phases: Sequence[Phase], t_s: npt.ArrayLike) -> np.ndarray:
    """:func:`phase_index_at` of every time in ``t_s`` (int64), by the same comparisons: a
    run's time series is tens of thousands of rows, one Python call each would be 10-100 ms."""
    t = np.asarray(t_s, dtype=float)
    idx = np.zeros(t.shape, dtype=np.int64)
    for k, ph in enumerate(phases):
        idx[ph.start_s <= t + 1e-12] = k
    return idx
