"""How the emulated vehicles are built and where they start: parameter records only.

Kept apart from ``vehicle.py`` (the batch of vehicles and its loop) so that the fleet file's
schema (``hil/fleet/``) and the command lines read these defaults and limits from their
one home without importing the airframe, the servo design and their numerical libraries.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from firmware_model.autopilots.seam import AVIONICS_KINDS
from firmware_model.firmware.command_shaper import ShaperParams
from firmware_model.sensors.gps import DEFAULT_ORIGIN_LLA, GpsParams
from firmware_model.world.wind import WindParams
from link.validate import Check
from link.wire import COMMAND_PROFILES, GUIDED_TIMEOUT_S

#: The autopilot loop rates the model accepts: never below the GPS's fix rate (each fix needs a
#: tick), at most 2000 Hz (assumed: far above what the SH7145F's 49 MHz SH-2 could run).
LOOP_RATE_RANGE_HZ = (GpsParams.rate_hz, 2000.0)


@dataclass(frozen=True)
class InitialCondition:
    """Where a vehicle starts: local NED position (m), heading (rad), airspeed (m/s)."""

    pos_ned_m: tuple[float, float, float] = (0.0, 0.0, -100.0)
    heading_rad: float = 0.0
    airspeed_mps: float | None = None  # None: trim speed


@dataclass(frozen=True)
class VehicleParams:
    """How the emulated vehicles are built. Defaults are the paper's conditions."""

    loop_rate_hz: float = 100.0  # autopilot loop rate (assumed; the paper gives none)
    # one of AVIONICS_KINDS, the keys of autopilot.AUTOPILOTS: "ideal": truth-fed float servo
    # (the paper); "fixed-servo": truth-fed fixed-point servo and PWM (the arithmetic alone);
    # "emulated": the SH7145F avionics (sensors, estimator, servo)
    avionics: str = "ideal"
    shaper: ShaperParams = field(default_factory=ShaperParams)
    origin_lla: tuple[float, float, float] = DEFAULT_ORIGIN_LLA  # fleet origin, WGS-84
    gps_rate_hz: float = GpsParams.rate_hz  # EB-85A update rate (paper, Table 6)
    gps: GpsParams = field(default_factory=GpsParams)  # the EB-85A of the emulated avionics
    # (error model, its common/own split and the fleet seed of the common part: gps.py)
    wind: WindParams | None = None  # None: still air (the paper)
    # What each vehicle makes of its setpoints (link.wire.COMMAND_PROFILES, "Command profiles"),
    # one per vehicle in batch order; () = every vehicle "paper". "ardupilot": it banks to the
    # commanded roll and pitches to the commanded pitch, its airspeed target is set apart
    # (DO_CHANGE_SPEED), and a throttle in SET_ATTITUDE_TARGET is flown as a throttle.
    command_profiles: tuple[str, ...] = ()
    # "ardupilot": a forced throttle lapses this long after the setpoint that carried it
    # (ArduPlane's fixed 3 s, ModeGuided::update); the airspeed target flies again
    guided_timeout_s: float = GUIDED_TIMEOUT_S
    # GPS dropouts (the fleet's [[fault]] gps_dropout): (vehicle index, start s, end s); in a
    # window the vehicle's GPS gives no new fix, so it reports none (its latest fix is held)
    gps_dropouts: tuple[tuple[int, float, float], ...] = ()

    def __post_init__(self) -> None:
        check = Check(self)
        lo, hi = LOOP_RATE_RANGE_HZ
        check.number("loop_rate_hz", ge=lo, le=hi)
        bad = [p for p in self.command_profiles if p not in COMMAND_PROFILES]
        check.rule(
            isinstance(self.command_profiles, tuple) and not bad,
            f"command_profiles must be a tuple of {COMMAND_PROFILES}; got {self.command_profiles!r}",
            "command_profiles",
        )
        check.positive("guided_timeout_s")
        check.one_of("avionics", AVIONICS_KINDS)
        check.number("gps_rate_hz", gt=0, le=self.loop_rate_hz, why="at most loop_rate_hz")
        check.rule(
            isinstance(self.gps, GpsParams), f"gps must be a GpsParams; got {type(self.gps).__name__}", "gps"
        )
        check.rule(  # the ideal fixes and the receiver share one rate
            self.gps.rate_hz == self.gps_rate_hz,
            f"gps.rate_hz ({self.gps.rate_hz!r}) must equal gps_rate_hz ({self.gps_rate_hz!r})",
            "gps_rate_hz",
        )
