"""Report tables laid out by rich and returned as text (link/text_table.py)."""

from __future__ import annotations

import pytest

from link.text_table import text_table


def test_columns_are_aligned_numbers_right_and_the_text_is_plain():
    lines = text_table(("name", "n"), [("[fleet] :smile:", 7), ("x", 1234)], right=(1,))
    assert lines == [
        "  name                n",
        "  [fleet] :smile:     7",
        "  x                1234",
    ]  # no markup, no emoji, no colour, no trailing blanks


def test_a_long_row_is_never_wrapped():
    long = "ring r=5 m (min); " * 20
    lines = text_table(("a", "sets"), [(1, long.strip())], indent=0)
    assert len(lines) == 2 and lines[1].endswith(long.strip())


def test_a_row_of_the_wrong_width_is_refused():
    with pytest.raises(ValueError, match="2 cells in a table of 3 columns"):
        text_table(("a", "b", "c"), [(1, 2)])
