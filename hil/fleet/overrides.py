"""Dotted overrides of a fleet document: ``{"guidance.rate_hz": 2.0, "vehicle.0.sysid": 5}``.

What ``--set KEY=VALUE`` and a campaign's variations apply before the document is validated.
A path is checked against the schema's tables and keys (``hil.fleet.schema.KNOWN``); array
tables take a 0-based index; missing tables are created. A bad path is a FleetError naming it.
"""

from __future__ import annotations

import copy
from typing import Any

from hil.fleet.errors import FleetError, KeyPath, key_name
from hil.fleet.schema import ARRAY_TABLES, FREE_TABLES, KNOWN, RETIRED, TOP_LEVEL


def override_path(data: dict, dotted: str, source: str) -> KeyPath:
    """``"vehicle.0.sysid"`` -> ``("vehicle", 0, "sysid")``, checked against the schema."""

    def bad(problem: str) -> FleetError:
        return FleetError(source, f"override {dotted}", problem)

    parts = dotted.split(".")
    table = parts[0]
    if table not in TOP_LEVEL:
        raise bad(f"unknown table {table!r} (known: {', '.join(TOP_LEVEL)})")
    rest: list = parts[1:]
    path: list = [table]
    if table in ARRAY_TABLES:
        items = data.get(table)
        n = len(items) if isinstance(items, list) else 0
        if not rest or not rest[0].isdigit() or int(rest[0]) >= n:
            raise bad(
                f"needs an index 0..{n - 1} of the file's [[{table}]] tables, then a key"
                if n
                else f"the file has no [[{table}]] table"
            )
        path.append(int(rest.pop(0)))
    known = KNOWN[(table,)]
    if not rest or rest[0] not in known:
        key = rest[0] if rest else ""
        raise bad(RETIRED.get((table, key)) or f"unknown key {key!r} (known: {', '.join(known)})")
    path.append(rest.pop(0))
    sub = (table, path[-1])
    if sub in KNOWN and rest:
        if rest[0] not in KNOWN[sub]:
            raise bad(f"unknown key {rest[0]!r} (known: {', '.join(KNOWN[sub])})")
        path.append(rest.pop(0))
    elif sub in FREE_TABLES and rest:
        path.append(rest.pop(0))
    if rest:
        raise bad(f"{'.'.join(map(str, path))} has no sub-key {rest[0]!r}")
    return tuple(path)


def apply_overrides(data: dict, overrides: dict[str, Any] | None, *, source: str = "<overrides>") -> dict:
    """A copy of ``data`` with dotted-key ``overrides`` applied, e.g. ``{"guidance.rate_hz": 2.0,
    "link.ber": 1e-3, "vehicle.0.sysid": 5}`` (array tables take a 0-based index). A path the
    schema does not know is a FleetError naming it; missing tables are created."""
    out = copy.deepcopy(data)
    for dotted, value in (overrides or {}).items():
        path = override_path(out, dotted, source)
        node: Any = out
        for depth, part in enumerate(path[:-1], start=1):
            child = node[part] if isinstance(part, int) else node.setdefault(part, {})
            if not isinstance(child, list if isinstance(path[depth], int) else dict):
                raise FleetError(source, f"override {dotted}", f"{key_name(path[:depth])} is not a table")
            node = child
        node[path[-1]] = value
    return out
