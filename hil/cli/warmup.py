"""``gcs warmup``'s arguments and run: fill the kernel and design caches (``hil/warmup.py``)."""

from __future__ import annotations

from hil.cli.common import number
from hil.warmup import WARMUP_DURATION_S, warm_up


def add_warmup_arguments(ap) -> None:
    ap.add_argument(
        "--duration",
        type=number(float, ge=0.5, le=60.0),
        default=WARMUP_DURATION_S,
        metavar="S",
        help=f"simulated seconds of each warm-up flight (default {WARMUP_DURATION_S:g})",
    )
    ap.add_argument("--quiet", "-q", action="store_true", help="print nothing")


def warmup_main(args) -> int:
    total = warm_up(report=(lambda _line: None) if args.quiet else print, duration_s=args.duration)
    if not args.quiet:
        print(f"warm-up: done in {total:.1f} s (numba cache and design cache are warm)")
    return 0
