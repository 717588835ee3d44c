"""``gcs check``: the preflight that flies nothing, as a command (``hil/preflight_check.py``).

    gcs check [--fleet FILE] [--seed N] [--heading-log TLOG] [--json]

Prints the servo rank tests and closed-loop eigenvalues of the fleet's vehicles, each phase's
stationary sets of the field and mu*, each phase's equilibrium spacing against the safety
distance, the link budget's verdict and the guidance loop's margin, then one line per check.
``--json`` prints one JSON document instead (``{"fleet", "pass", "checks", "vehicles",
"phases", "link", "loop"}``) and nothing else on stdout. Exit code 0 when every check passes,
1 when any fails, 2 for a bad fleet file or argument (one line, ``hil/cli/common.py``).

``--heading-log TLOG`` identifies each vehicle's heading response from a flight log (a run
folder's ``telemetry.tlog``: the station's SET_ATTITUDE_TARGET and the vehicles'
GLOBAL_POSITION_INT; ``gcs/heading_id.py`` states the model), prints the fitted constants and
the fit's quality per vehicle, and closes the guidance loop's margin on the identified response
of the slowest vehicle instead of the assumed first-order lag. A missing file, a log without
those messages, a fleet vehicle absent from it or one whose roll the log never varies is one
line and exit 2.
"""

from __future__ import annotations

from hil.cli.common import CliParser, seed
from hil.exit_codes import ExitCode


def add_check_arguments(ap: CliParser) -> None:
    ap.add_argument(
        "--fleet",
        metavar="FILE",
        help="fleet file (TOML, hil/fleet/); default: the embedded paper scenario",
    )
    ap.add_argument(
        "--seed",
        type=seed,
        metavar="N",
        help="over the fleet's [fleet] seed (it also breaks the equilibrium's symmetry)",
    )
    ap.add_argument(
        "--heading-log",
        metavar="TLOG",
        help="identify each vehicle's heading response from this flight log (telemetry.tlog) and "
        "use it in the guidance loop's margin (gcs/heading_id.py)",
    )
    ap.add_argument("--json", action="store_true", help="print one JSON document instead of the table")


def check_main(args) -> int:
    """Load the fleet (a bad one raises FleetError: one line and exit 2), check, print."""
    import json

    from hil.fleet import load_fleet
    from hil.preflight_check import format_report, run_preflight

    fleet = load_fleet(args.fleet, seed=args.seed)
    heading = None
    if getattr(args, "heading_log", None):
        heading = _identify(args.heading_log, fleet)
    doc = run_preflight(fleet, heading_fits=heading)
    print(json.dumps(doc, indent=2) if args.json else format_report(doc), flush=True)
    return ExitCode.OK if doc["pass"] else ExitCode.CHECKS_FAILED


def _identify(path: str, fleet) -> dict:
    """Vehicle name -> its ``gcs.heading_id.HeadingFit`` from the log at ``path``; a bad file or
    log raises the one-line usage error (exit 2)."""
    from gcs.heading_id import HeadingLogError, identify
    from hil.cli.common import fail

    prog = "gcs check"
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        raise fail(prog, f"--heading-log {path}: {exc.strerror or exc}") from None
    not_roll = [v.name for v in fleet.vehicles if v.command_profile != "ardupilot"]
    if not_roll:
        raise fail(
            prog,
            f"--heading-log: vehicles {', '.join(not_roll)} fly command profile 'paper' (a heading, "
            "not the roll): the log's commanded roll is not their input",
        )
    try:
        fits = identify(data, [v.sysid for v in fleet.vehicles])
    except HeadingLogError as exc:
        raise fail(prog, f"--heading-log {path}: {exc}") from None
    return {v.name: fits[v.sysid] for v in fleet.vehicles}
