"""Every numeric option of gcs, firmware-model and link-emu has a stated range: checked at parse
time (one line, exit 2) and shown in ``--help`` (``hil/cli/common.py``)."""

from __future__ import annotations

import argparse

import pytest

from hil.cli import firmware_model, gcs, link_emu
from hil.cli.common import SPEEDUP_RANGE, UsageError


def _parsers():
    """(program and subcommand, parser) of every command line."""
    out = [("firmware-model", firmware_model.build_parser())]
    for prog, build in (("gcs", gcs.build_parser), ("link-emu", link_emu.build_parser)):
        top = build()
        sub = next(a for a in top._actions if isinstance(a, argparse._SubParsersAction))
        out += [(f"{prog} {name}", p) for name, p in sub.choices.items()]
    return out


PARSERS = _parsers()


def _numeric(parser):
    """The options that take a number: a type other than str, text URLs and NAME=URL pairs."""
    for action in parser._actions:
        if action.option_strings and action.type is not None and action.choices is None:
            if action.type.__name__ in ("int", "float"):
                yield action


@pytest.mark.parametrize("prog, parser", PARSERS, ids=[p for p, _ in PARSERS])
def test_every_numeric_option_states_its_range_in_help(prog, parser):
    numeric = list(_numeric(parser))
    assert numeric, prog
    text = parser.format_help()
    for action in numeric:
        span = getattr(action.type, "range_text", "")
        assert span, f"{prog} {action.option_strings[0]} has no stated range"
        bounded = ".." in span or ("<" in span and ">" in span)
        assert bounded, f"{prog} {action.option_strings[0]}: an open range {span!r}"
        assert f"[range {span}]" in " ".join(text.split()), f"{prog} {action.option_strings[0]}"


@pytest.mark.parametrize("prog, parser", PARSERS, ids=[p for p, _ in PARSERS])
def test_values_outside_the_ranges_are_refused_at_parse_time(prog, parser):
    for action in _numeric(parser):
        for bad in ("nan", "inf", "-1e300", "1e300"):
            with pytest.raises(argparse.ArgumentTypeError):
                action.type(bad)


def test_speedup_range_is_the_stated_one():
    lo, hi = SPEEDUP_RANGE
    for _prog, parser in PARSERS:
        for action in parser._actions:
            if "--speedup" in action.option_strings:
                assert action.type(str(hi)) == hi and action.type(str(lo)) == lo
                with pytest.raises(argparse.ArgumentTypeError):
                    action.type(str(hi * 1.01))
    with pytest.raises(UsageError, match="must be a finite number within 0.1..32; got '1e9'"):
        gcs.build_parser().parse_args(["fly", "--speedup", "1e9"])
