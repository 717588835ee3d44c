"""``gcs warmup``: fill the caches a first flight would otherwise fill, so that it starts warm.

Two caches make a start fast, and both are empty after an install:

- numba's, of the compiled kernels (``@njit(cache=True)``: guidance, the airframe, the ideal
  and fixed-point servos, the sensors, the estimator); a kernel missing from it is compiled
  by the first flight that calls it, 10-40 s for the emulated avionics;
- the design cache (``link/design_cache.py``): servo gains, ZOH matrices, observer gains, the
  GPS's geodetic fit, the station's shape targets.

:func:`warm_up` flies the embedded paper scenario for a few simulated seconds once per
autopilot kind and station link (``AVIONICS_KINDS`` x ``LINK_MODES``), which calls every
kernel with the argument types a flight uses, then relaxes the whole scenario's shape targets.
``make install`` runs it; it is safe to run again (a warm cache makes it quick). The first
flight of a fleet of another airframe, loop rate or schedule still designs its own servos
and targets once, but compiles nothing.
"""

from __future__ import annotations

import time
import tomllib
from collections.abc import Callable
from importlib import resources

from firmware_model import AVIONICS_KINDS

LINK_MODES = ("direct", "mavlink", "radio")
WARMUP_DURATION_S = 2.0  # simulated: every kernel has run by then (the GPS's first fix is at 0.2 s)
DEFAULT_FLEET = "paper-ideal.toml"


def _embedded_fleet() -> dict:
    with (resources.files("hil") / "fleets" / DEFAULT_FLEET).open("rb") as fh:
        return tomllib.load(fh)


def variants(duration_s: float = WARMUP_DURATION_S) -> list[tuple[str, str, dict]]:
    """(avionics, link mode, fleet document) of each warm-up flight: the embedded fleet without
    its schedule, shortened to ``duration_s``."""
    out = []
    for avionics in AVIONICS_KINDS:
        for mode in LINK_MODES:
            doc = _embedded_fleet()
            doc["fleet"]["duration_s"] = float(duration_s)
            doc["fleet"]["name"] = f"warmup-{avionics}-{mode}"
            doc.pop("schedule", None)
            doc["vehicles"]["avionics"] = avionics
            doc["link"] = {"mode": mode}
            if avionics == "emulated":
                doc["guidance"]["position_source"] = "gps"
            out.append((avionics, mode, doc))
    return out


def warm_up(report: Callable[[str], None] = print, duration_s: float = WARMUP_DURATION_S) -> float:
    """Fly every variant, then relax the embedded scenario's shape targets; returns seconds."""
    from hil.fleet import load_fleet, parse_fleet
    from hil.lockstep.simulation import run_lockstep

    t0 = time.perf_counter()
    for avionics, mode, doc in variants(duration_s):
        t = time.perf_counter()
        run_lockstep(parse_fleet(doc, source=f"<warm-up {avionics} {mode}>"))
        report(f"warm-up: {avionics:<11} {mode:<7} {time.perf_counter() - t:6.2f} s")
    t = time.perf_counter()
    run_lockstep(load_fleet(None))
    report(f"warm-up: the embedded fleet      {time.perf_counter() - t:6.2f} s")
    return time.perf_counter() - t0
