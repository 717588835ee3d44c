"""Columns of a text report, laid out by ``rich.table`` and returned as plain text.

The reports that print tables (``link/budget.py``'s link budget, ``hil/preflight_check.py``'s
``gcs check``) give their header and rows here and get lines back: rich measures and pads the
columns, the callers still get a string (no colour, no markup, no terminal needed). It lives in
``link/``, the lowest layer, so that both can use it.
"""

from __future__ import annotations

from collections.abc import Sequence
from io import StringIO

RENDER_WIDTH = 1000  # characters: wide enough that rich never wraps a report's row


def text_table(
    header: Sequence[str],
    rows: Sequence[Sequence[object]],
    *,
    right: Sequence[int] = (),
    indent: int = 2,
) -> list[str]:
    """The table as lines of text: a header line, then one line per row.

    Parameters
    ----------
    header : sequence of str
        The column titles.
    rows : sequence of sequences
        The cells, already formatted as the report wants its figures (``str(cell)`` is shown).
    right : sequence of int
        Indices of the columns aligned right (numbers); the others are aligned left.
    indent : int
        Spaces in front of every line.
    """
    from rich.console import Console  # rich: only when a report is drawn
    from rich.table import Table
    from rich.text import Text

    table = Table(box=None, padding=(0, 2, 0, 0), pad_edge=False, show_edge=False, header_style="")
    for k, title in enumerate(header):
        table.add_column(Text(title), justify="right" if k in right else "left", no_wrap=True)
    for row in rows:
        if len(row) != len(header):
            raise ValueError(f"a row of {len(row)} cells in a table of {len(header)} columns: {row!r}")
        table.add_row(*(Text(str(cell)) for cell in row))  # Text: no markup, no emoji codes
    out = StringIO()
    console = Console(
        file=out, width=RENDER_WIDTH, color_system=None, force_terminal=False, highlight=False, emoji=False
    )
    console.print(table)
    pad = " " * indent
    return [pad + line.rstrip() for line in out.getvalue().splitlines()]
