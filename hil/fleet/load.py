"""Reading a fleet file: the TOML text, the overrides, both passes, and errors with their lines.

:func:`load_fleet` reads a file (or the embedded default, ``hil/fleets/paper-ideal.toml``),
applies ``seed`` and dotted overrides, and validates; :func:`parse_fleet` validates a parsed
document. Pass 1 is the schema (``hil.fleet.schema``, pydantic), pass 2 the cores and the rules
across tables (``hil.fleet.build``); either's refusal becomes one :class:`FleetError` at its key
and line (none for a value an override gave: the file's line would be the wrong one).
"""

from __future__ import annotations

import re
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from hil.fleet.build import build
from hil.fleet.config import FleetConfig
from hil.fleet.errors import Fail, FleetError, KeyPath, Lines, first_error, key_name, problem
from hil.fleet.overrides import apply_overrides, override_path
from hil.fleet.schema import DEFAULT_FLEET, Document


def _parse(
    data: dict, source: str, text: str | None, overridden: set[KeyPath], base_dir: Path
) -> FleetConfig:
    lines = Lines(text)

    def error(path: KeyPath, what: str) -> FleetError:
        hidden = any(path[: len(o)] == o for o in overridden)  # the value came from an override
        return FleetError(source, key_name(path), what, None if hidden else lines.of(path))

    try:
        doc = Document.model_validate(data)
    except ValidationError as exc:
        raise error(*problem(first_error(exc.errors()), data)) from None
    try:
        return build(doc, data, source, base_dir)
    except Fail as fail:
        raise error(fail.path, fail.problem) from None


def parse_fleet(data: dict, source: str = "<fleet>") -> FleetConfig:
    """Validate a parsed fleet document (see ``hil.fleet`` for its tables)."""
    return _parse(data, source, None, set(), Path(source).parent)


def load_fleet(
    path: str | Path | None = None, *, seed: int | None = None, overrides: dict[str, Any] | None = None
) -> FleetConfig:
    """Read and validate a fleet file; ``None`` loads the embedded default (the paper scenario).

    ``seed`` replaces ``[fleet] seed``; ``overrides`` are dotted keys (``apply_overrides``).
    Raises :class:`FleetError`.
    """
    if path is None:
        ref = resources.files("hil") / "fleets" / DEFAULT_FLEET
        with ref.open("rb") as fh:
            blob = fh.read()
        source, base_dir = f"<embedded {DEFAULT_FLEET}>", Path.cwd()
    else:
        source, base_dir = str(path), Path(path).parent
        try:
            blob = Path(path).read_bytes()
        except OSError as exc:
            raise FleetError(source, "", f"cannot read: {exc.strerror}") from None
    try:
        text = blob.decode("utf-8")
        data = tomllib.loads(text)
    except UnicodeDecodeError:
        raise FleetError(source, "", "not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        message = str(exc)
        m = re.search(r"\s*\(at line (\d+), column (\d+)\)$", message)
        line = int(m.group(1)) if m else None
        if m:
            message = f"{message[: m.start()]} (column {m.group(2)})"
        raise FleetError(source, "", f"TOML syntax error: {message}", line) from None
    changes = dict(overrides or {})
    if seed is not None:
        changes["fleet.seed"] = seed
    overridden = {override_path(data, k, source) for k in changes}
    data = apply_overrides(data, changes, source=source)
    return _parse(data, source, text, overridden, base_dir)
