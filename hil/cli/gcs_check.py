"""``gcs check``: the preflight that flies nothing, as a command (``hil/preflight_check.py``).

    gcs check [--fleet FILE] [--seed N] [--json]

Prints the servo rank tests and closed-loop eigenvalues of the fleet's vehicles, each phase's
stationary sets of the field and mu*, each phase's equilibrium spacing against the safety
distance, the link budget's verdict and the guidance loop's margin, then one line per check.
``--json`` prints one JSON document instead (``{"fleet", "pass", "checks", "vehicles",
"phases", "link", "loop"}``) and nothing else on stdout. Exit code 0 when every check passes,
1 when any fails, 2 for a bad fleet file or argument (one line, ``hil/cli/common.py``).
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
    ap.add_argument("--json", action="store_true", help="print one JSON document instead of the table")


def check_main(args) -> int:
    """Load the fleet (a bad one raises FleetError: one line and exit 2), check, print."""
    import json

    from hil.fleet import load_fleet
    from hil.preflight_check import format_report, run_preflight

    fleet = load_fleet(args.fleet, seed=args.seed)
    doc = run_preflight(fleet)
    print(json.dumps(doc, indent=2) if args.json else format_report(doc), flush=True)
    return ExitCode.OK if doc["pass"] else ExitCode.CHECKS_FAILED
