"""The link budget report (same as ``link-emu budget``): wire sizes, utilisation, largest
guidance rate and fleet, latency per message type, verdict.

    python tools/budget.py --fleet hil/fleets/paper-ideal.toml
    python tools/budget.py --vehicles 3 --rate 1.5 --mavlink 1
    python tools/budget.py --simulate 120          # also measure it on the emulator

Options and the fleet's ``[link]`` keys: ``python tools/budget.py --help`` and hil/fleet/.
"""

from __future__ import annotations

import sys

from hil.cli.link_emu import budget_main


def main(argv: list[str] | None = None) -> int:
    return budget_main(sys.argv[1:] if argv is None else list(argv))


if __name__ == "__main__":
    sys.exit(main())
