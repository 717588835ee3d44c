"""The autopilot seam: what every emulated autopilot offers the vehicle, and the table of them.

An autopilot is the part of the SH7145F loop (paper Fig. 5) between the shaped references and
the control surfaces: sensors, estimator and the Davison servo (Eqs. 9-16). The vehicle
(``vehicle.VehicleBatch``) calls it once per loop tick, for its n vehicles at once::

    reset(truth)                          # start at trim on this truth
    step(truth, ref, now_s) -> (surf_cmd, surf)
        ref (n, 4): [U_mps total airspeed, theta_rad perturbation from theta0, phi_rad, psi_rad]
        surf_cmd (n, 4): [de, dt, da, dr] the servo law's value before saturation
        surf (n, 4): what the autopilot outputs (saturated)
    estimate (n, 9)      # [u, w, q, theta, v, p, r, phi, psi] it used (perturbation.py order)
    latest_fix           # its latest position report (a gps.GpsFix), or None
    reads_truth          # True: fed truth, no GPS of its own (latest_fix stays None); the
                         # vehicle then publishes ideal fixes of truth (vehicle.py)

The arrays returned by ``step`` may be owned by the autopilot and overwritten by the next call.

Variants, chosen by ``VehicleParams.avionics`` from the table ``vehicle.AUTOPILOTS`` (no if/elif
anywhere); their names are :data:`AVIONICS_KINDS`:

    "ideal"        autopilot_ideal.IdealAutopilot       truth-fed float servo (the paper's simulation)
    "fixed-servo"  autopilot_fixed_servo.FixedServoAutopilot  truth-fed SH7145F fixed point + PWM
    "emulated"     autopilot_avionics.AvionicsAutopilot  EB-85A GPS, IDG-300/ADXL330 via the
                                                         10-bit A/D, fixed-point estimator and servo

Every variant is built with one signature, ``(design, airframe, n, rng, origin_lla)``: the
servo design, the airframe, the number of vehicles, the Generator its models draw from (its
own child of the vehicle's) and the fleet origin (WGS-84, for the GPS). A variant ignores what
it does not use. The variants share components (``perturbation.py``, ``servo.py``,
``servo_stacked.py``, ``servo_fixed.py``, ...), never one another's internals.

Import cost: naming the kinds (the fleet file's validation, ``firmware_model.AVIONICS_KINDS``)
must not load numba and scipy, so this module holds only the contract and the names; the table
of classes lives with its one user, ``vehicle.py``, which imports them at module level
(``tests/firmware_model/test_autopilot_table.py`` checks that the table's keys are these names).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, runtime_checkable

if TYPE_CHECKING:  # annotations only: importing them here would load numba at package import
    import numpy as np

    from firmware_model.firmware.servo_design import ServoDesign
    from firmware_model.sensors.gps import GpsFix
    from firmware_model.world.airframe import Airframe
    from firmware_model.world.truth import TruthState


@runtime_checkable
class Autopilot(Protocol):
    """The per-tick contract of an emulated autopilot for n vehicles (module docstring)."""

    estimate: np.ndarray
    latest_fix: GpsFix | None
    reads_truth: bool

    def reset(self, truth: TruthState) -> None: ...

    def step(self, truth: TruthState, ref: np.ndarray, now_s: float) -> tuple[np.ndarray, np.ndarray]: ...


class AutopilotFactory(Protocol):
    """What ``vehicle.AUTOPILOTS`` holds: the one constructor signature of every variant."""

    def __call__(
        self,
        design: ServoDesign,
        airframe: Airframe,
        n: int,
        rng: np.random.Generator,
        origin_lla: tuple[float, float, float],
    ) -> Autopilot: ...


#: The values of ``VehicleParams.avionics`` / a fleet's ``avionics``, in table order.
AVIONICS_KINDS = ("ideal", "fixed-servo", "emulated")
