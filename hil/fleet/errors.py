"""A bad fleet file as one line: ``FILE:LINE: KEY: PROBLEM``.

:class:`FleetError` is what every program prints before exiting with code 2. This module also
holds what that line is made of: the key's name in the file's own words (:func:`key_name`,
``[[vehicle]] #2 sysid``), its line (:class:`Lines`, a scan of the document text; tomllib gives
no positions), and the house wording of the schema's (pydantic's) refusals (:func:`problem`).
Only the first error is reported.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

from hil.fleet.schema import ARRAY_TABLES, KNOWN, RETIRED, SIGNING_HINT

KeyPath = tuple  # a key path: ("vehicle", 1, "sysid"), ("fleet", "origin", "lat_deg"), ("formation",)


class FleetError(ValueError):
    """A bad fleet file: ``FILE:LINE: KEY: PROBLEM`` (``:LINE`` and ``KEY:`` omitted when unknown).

    ``source`` is the file, ``key`` the key as the file names it, ``line`` an int or None,
    ``problem`` what is wrong."""

    def __init__(self, source: str, key: str, problem: str, line: int | None = None) -> None:
        self.source, self.key, self.problem, self.line = source, key, problem, line
        where = f"{source}:{line}" if line is not None else source
        super().__init__(f"{where}: {key}: {problem}" if key else f"{where}: {problem}")


class Fail(Exception):
    """A refusal at a key path, before the file and line are known (``hil.fleet.load`` adds them)."""

    def __init__(self, path: KeyPath, problem: str) -> None:
        super().__init__(problem)
        self.path, self.problem = path, problem


def key_name(path: KeyPath) -> str:
    """``("vehicle", 1, "sysid")`` -> ``[[vehicle]] #2 sysid``; ``("link", "ber")`` -> ``[link] ber``."""
    if not path:
        return ""
    table, rest = path[0], list(path[1:])
    if table in ARRAY_TABLES:
        head = f"[[{table}]]"
        if rest and isinstance(rest[0], int):
            head += f" #{rest.pop(0) + 1}"
    else:
        head = f"[{table}]"
    names = [str(p) for p in rest if not isinstance(p, int)]
    return f"{head} {'.'.join(names)}" if names else head


# -- lines: a scan of the document text -------------------------------------------------------------
_HEADER = re.compile(r"^\s*(\[\[?)\s*([A-Za-z0-9_\-.\"' ]+?)\s*\]\]?\s*(#.*)?$")
_KEY_LINE = re.compile(r"^\s*[\"']?([A-Za-z0-9_\-]+)[\"']?\s*[=.]")


@dataclass
class _Section:
    name: str | None  # None: the root, before any header
    array: bool
    line: int | None  # 1-based header line
    keys: dict[str, int]  # first-level key -> its first line


class Lines:
    """Where a key is in a document's text (best effort): its line, else its table's header."""

    def __init__(self, text: str | None) -> None:
        self.sections: list[_Section] = []
        if text is None:
            return
        self.sections.append(_Section(None, False, None, {}))
        for n, raw in enumerate(text.splitlines(), start=1):
            m = _HEADER.match(raw)
            if m:
                name = ".".join(p.strip().strip("\"'") for p in m.group(2).split("."))
                self.sections.append(_Section(name, m.group(1) == "[[", n, {}))
                continue
            k = _KEY_LINE.match(raw)
            if k:
                self.sections[-1].keys.setdefault(k.group(1), n)

    def of(self, path: KeyPath) -> int | None:
        sections = self.sections
        if not sections or not path:
            return None
        table, rest = path[0], list(path[1:])
        index = rest.pop(0) if rest and isinstance(rest[0], int) else None
        names = [p for p in rest if not isinstance(p, int)]
        if index is not None:
            found = [s for s in sections if s.name == table and s.array]
            section = found[index] if index < len(found) else None
        else:
            section = next((s for s in sections if s.name == table and not s.array), None)
            if names:  # a sub-table header, e.g. [fleet.origin]
                sub = next((s for s in sections if s.name == f"{table}.{names[0]}" and not s.array), None)
                if sub is not None:
                    return sub.keys.get(names[1], sub.line) if len(names) > 1 else sub.line
        if section is None:
            return sections[0].keys.get(table)  # an inline table or dotted key at the root
        if names and names[0] in section.keys:
            return section.keys[names[0]]
        return section.line


# -- the schema's refusals in the house wording -------------------------------------------------------
def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _value_at(data: Any, loc: tuple) -> Any:
    for part in loc:
        try:
            data = data[part]
        except (KeyError, IndexError, TypeError):
            return None
    return data


def unknown(where: tuple, key: str) -> str:
    """The problem of an unknown ``key`` in the table at ``where`` (no array indices)."""
    retired = RETIRED.get((*where, key))
    if retired:
        return retired
    known = KNOWN.get(where)
    if where == ():
        return f"unknown table (known: {', '.join(known)})"
    if where == ("signing",):
        return f"unknown key (known: {', '.join(known)}); {SIGNING_HINT}"
    return f"unknown key (known: {', '.join(known)})" if known else "unknown key"


_TYPE_WORDS = {
    "float_type": "a number",
    "int_type": "an integer",
    "bool_type": "true or false",
    "string_type": "a string",
    "dict_type": "a table",
    "model_type": "a table",
    "model_attributes_type": "a table",
    "list_type": "a list",
    "tuple_type": "a list",
}
_BOUNDS = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<", "less_than_equal": "<="}


def first_error(errors: list[dict]) -> dict:
    """The error to report: the first, except that a missing key's misspelling (an unknown key
    beside it) is named instead."""
    first = errors[0]
    if first["type"] == "missing":
        parent = tuple(first["loc"][:-1])
        first = next(
            (e for e in errors if e["type"] == "extra_forbidden" and tuple(e["loc"][:-1]) == parent), first
        )
    return first


def problem(err: dict, data: dict) -> tuple[KeyPath, str]:
    """One pydantic error -> (key path, problem in the house style)."""
    loc, kind, ctx, got = tuple(err["loc"]), err["type"], err.get("ctx") or {}, err.get("input")
    if kind == "extra_forbidden":
        return loc, unknown(tuple(p for p in loc[:-1] if not isinstance(p, int)), loc[-1])
    if kind == "missing":
        if loc == ("vehicle",):
            return loc, "at least one [[vehicle]] table is required"
        return loc, "is required"
    if len(loc) >= 2 and isinstance(loc[-1], int) and not (len(loc) == 2 and loc[0] in ARRAY_TABLES):
        # an element of a vector: name the vector and show it whole
        return loc[:-1], f"must hold finite numbers; got {_short(_value_at(data, loc[:-1]))}"
    if kind in ("too_long", "too_short"):
        n = ctx.get("max_length") if kind == "too_long" else ctx.get("min_length")
        if loc == ("vehicle",):
            return loc, "at least one [[vehicle]] table is required"
        return loc, f"must be a list of {n} numbers; got {_short(got)}"
    if kind == "finite_number":
        return loc, f"must be finite; got {_short(got)}"
    if kind in _TYPE_WORDS:
        if loc in (("schedule",), ("vehicle",)) and kind == "list_type":
            return loc, f"must be an array of tables ([[{loc[0]}]])"
        return loc, f"must be {_TYPE_WORDS[kind]}; got {_short(got)}"
    if kind in _BOUNDS:
        limit = next(iter(v for k, v in ctx.items() if k in ("gt", "ge", "lt", "le")), "?")
        return loc, f"must be {_BOUNDS[kind]} {limit:g}; got {_short(got)}"
    if kind == "literal_error":
        return loc, f"must be one of {ctx.get('expected', '?')}; got {_short(got)}"
    if kind == "value_error":
        return loc, str(ctx.get("error", err["msg"]))
    return loc, f"{err['msg']}; got {_short(got)}"
