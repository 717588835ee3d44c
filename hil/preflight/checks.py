"""The preflight's pass/fail record (:class:`Check`) and the thresholds and tables its checks share."""

from __future__ import annotations

from dataclasses import dataclass

MIN_MARGIN_DEG = 30.0  # the loop's design margin (gcs.preflight.loop_margin's default)
REPORT_AGE_UPDATES = 1000  # guidance updates over which each vehicle's report age is averaged

#: ``avionics`` kind -> (the servo gains it runs, whether an estimator feeds the servo, what applies)
AUTOPILOT_ANALYSIS = {
    "ideal": (
        "float",
        False,
        "truth-fed float servo: the rank tests and the discrete design's eigenvalues apply as they are; "
        "no estimator (state feedback on truth)",
    ),
    "fixed-servo": (
        "fixed-point",
        False,
        "truth-fed fixed-point servo: the rank tests apply; the closed loop is computed with the "
        "SH7145F's quantised gains (PWM quantisation is outside the linear analysis); no estimator",
    ),
    "emulated": (
        "fixed-point",
        True,
        "SH7145F avionics: the rank tests apply; the closed loop with the quantised gains, and the "
        "estimator's observability and convergence (servo and observer by separation of their "
        "linear parts; sensor quantisation is outside the linear analysis)",
    ),
}


#: command profile (``link.wire.COMMAND_PROFILES``) -> what it changes for the loop analysis
PROFILE_NOTES = {
    "paper": "",
    "ardupilot": "flies the commanded roll and pitch: its heading loop is the station's, closed through the link "
    "at the guidance rate, which the loop model (the vehicle's own heading gain as its lag) does not "
    "include",
}


@dataclass(frozen=True)
class Check:
    """One pass/fail line: ``value`` against ``threshold`` by ``relation``."""

    name: str
    value: float | int | None
    threshold: float | int | None
    relation: str  # how value must compare with threshold: "==", "<", "<=", ">="
    unit: str
    detail: str

    @property
    def passed(self) -> bool:
        v, t = self.value, self.threshold
        if v is None or t is None:
            return False
        return {"==": v == t, "<": v < t, "<=": v <= t, ">=": v >= t}[self.relation]

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "value": self.value,
            "threshold": self.threshold,
            "pass": self.passed,
            "relation": self.relation,
            "unit": self.unit,
            "detail": self.detail,
        }
