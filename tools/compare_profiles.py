"""Fly fleet files in lockstep under both command profiles and print their figures side by side.

    python tools/compare_profiles.py examples/paper-ideal.toml examples/paper.toml

Each fleet is flown as written with every vehicle's ``command_profile`` set to "paper" and
then to "ardupilot" (the loader's dotted override ``vehicles.command_profile`` and, for
vehicles that name one, ``vehicle.K.command_profile``; ``link/wire/``, "Command profiles").
Printed per run: the phase-end max |rho - rho_d| of each phase, the minimum separation, the
saturated fraction, and (over MAVLink) the DO_CHANGE_SPEED commands sent. Deterministic: the
fleet's seed.
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from hil.fleet import load_fleet  # noqa: E402
from hil.lockstep.simulation import run_lockstep  # noqa: E402
from link.wire import COMMAND_PROFILES  # noqa: E402


def profile_overrides(path: str, profile: str) -> dict:
    """Dotted overrides that give every vehicle of the fleet file ``profile``."""
    fleet = load_fleet(path)
    out = {"vehicles.command_profile": profile}
    for k, _ in enumerate(fleet.vehicles):
        if "command_profile" in fleet.raw["vehicle"][k]:
            out[f"vehicle.{k}.command_profile"] = profile
    return out


def figures(path: str, profile: str) -> dict:
    result = run_lockstep(load_fleet(path, overrides=profile_overrides(path, profile)))
    s = result.summary
    speed = None
    ground = s.get("link", {}).get("ground")
    if ground is not None:
        speed = sum(v.get("speed_commands", 0) for v in ground["vehicles"].values())
    return {
        "phase_end_m": [ph["max_abs_radius_error_m_at_end"] for ph in s["phases"]],
        "min_separation_m": s["min_separation_m"],
        "saturated_fraction": s["saturated_fraction"],
        "speed_commands": speed,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("fleets", nargs="+")
    args = ap.parse_args(argv)
    print(
        f"{'fleet':28s} {'profile':10s} {'phase-end max |rho - rho_d| (m)':34s} {'min sep':>8s} "
        f"{'saturated':>9s} {'DO_CHANGE_SPEED':>15s}"
    )
    for path in args.fleets:
        for profile in COMMAND_PROFILES:
            f = figures(path, profile)
            ends = " / ".join(f"{x:.3f}" for x in f["phase_end_m"])
            sc = "-" if f["speed_commands"] is None else str(f["speed_commands"])
            print(
                f"{path:28s} {profile:10s} {ends:34s} {f['min_separation_m']:8.3f} "
                f"{f['saturated_fraction']:9.3f} {sc:>15s}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
