"""The air log: one CSV line per packet on air, to see which transmissions collide and why.

``link-emu run --air-log FILE`` (and the bench, into its run folder as ``air.csv``) sets an
:class:`AirLog` as the channel's ``on_finish`` (``channel.py``). Columns:

``start_s, end_s``  carrier on and off, model seconds (the bench's fleet time with
                    ``--start-on-stdin``);
``radio``           the sending radio's name;
``bytes``           the packet's payload (what its air time is computed from);
``collided``        1 if another radio's carrier on the same channel overlapped it (the
                    channel's ``collided_transmissions`` counts these), else 0;
``frames``          the MAVLink messages in it, ``+``-joined; a frame split across packets is
                    ``NAME/k`` in its k-th piece after the first.

:func:`summarise` reads such a file back: collisions by sending radio and by message, and the
pairs of transmissions that overlapped. Sans-IO: the log writes to the text stream it is given.
"""

from __future__ import annotations

import csv
from collections import Counter
from collections.abc import Iterable, Sequence
from typing import TextIO

from link.radio.channel import Transmission

COLUMNS = ("start_s", "end_s", "radio", "bytes", "collided", "frames")


def frame_names(tx: Transmission) -> str:
    """The ``frames`` column of ``tx``."""
    return "+".join(m.name if m.frag == 0 else f"{m.name}/{m.frag}" for m in tx.marks)


class AirLog:
    """Writes one row per finished transmission to ``stream`` (CSV with a header)."""

    def __init__(self, names: Sequence[str], stream: TextIO) -> None:
        self.names = list(names)
        self.stream = stream
        self._writer = csv.writer(stream, lineterminator="\n")
        self._writer.writerow(COLUMNS)
        self.rows = 0

    def __call__(self, tx: Transmission, collided: bool) -> None:
        self._writer.writerow(
            (
                f"{tx.start_s:.6f}",
                f"{tx.end_s:.6f}",
                self.names[tx.src],
                len(tx.payload),
                int(collided),
                frame_names(tx),
            )
        )
        self.rows += 1


def summarise(rows: Iterable[dict]) -> dict:
    """Collisions in an air log's rows (``csv.DictReader`` of one): transmissions and collided
    ones by radio, collided ones by message, and each collided pair's (earlier, later) radios and
    first messages, counted."""
    txs = [
        (float(r["start_s"]), float(r["end_s"]), r["radio"], r["collided"] == "1", r["frames"]) for r in rows
    ]
    txs.sort()
    by_radio: Counter = Counter()
    collided_by_radio: Counter = Counter()
    collided_by_frame: Counter = Counter()
    pairs: Counter = Counter()
    for i, (_start, end, radio, collided, frames) in enumerate(txs):
        by_radio[radio] += 1
        if not collided:
            continue
        collided_by_radio[radio] += 1
        for name in frames.split("+") if frames else ["(none)"]:
            collided_by_frame[name.split("/")[0]] += 1
        for s2, _e2, r2, _c2, f2 in txs[i + 1 :]:
            if s2 >= end:
                break
            if r2 != radio:
                pairs[(f"{radio}:{_first(frames)}", f"{r2}:{_first(f2)}")] += 1
    return {
        "transmissions": len(txs),
        "collided": sum(collided_by_radio.values()),
        "by_radio": dict(by_radio),
        "collided_by_radio": dict(collided_by_radio),
        "collided_by_frame": dict(collided_by_frame.most_common()),
        "overlapping_pairs": {f"{a} then {b}": n for (a, b), n in pairs.most_common()},
    }


def _first(frames: str) -> str:
    return frames.split("+")[0].split("/")[0] if frames else "(none)"
