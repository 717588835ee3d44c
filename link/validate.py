"""The one way a parameter dataclass checks its values: errors that name the field.

Every core's frozen parameter dataclass (``gcs``, ``firmware_model``, ``link``) checks itself in
``__post_init__`` through :class:`Check`, so a refusal is a :class:`ParamError`, a ValueError
whose ``field`` is the dataclass field to fix (``fields``: every field the rule involves, the one
to fix first). The fleet file (``hil/fleet``) maps that field to its TOML key and line; nothing
has to guess the culprit from the message. This module sits in ``link`` because both ``gcs`` and
``firmware_model`` may import it and neither may import the other.

Messages read ``LABEL must be RULE (WHY); got VALUE``: LABEL is the field's name with the
dataclass's prefix (``RadioParams.ber``, ``endpoint.heartbeat_rate_hz``). :meth:`Check.number`
names the first rule the value breaks, in order: a number (not a bool), finite, then the
bounds; :meth:`Check.positive` and :meth:`Check.non_negative` say the whole rule at once
(``must be a finite number > 0``).
"""

from __future__ import annotations

import math
import numbers

__all__ = ["ParamError", "Check", "is_number"]


class ParamError(ValueError):
    """A parameter value a core refuses; ``field`` names it (None: no one field)."""

    def __init__(self, message: str, *fields: str | None) -> None:
        super().__init__(message)
        fields = tuple(f for f in fields if f is not None)
        self.fields: tuple[str, ...] = fields
        self.field: str | None = fields[0] if fields else None

    def __reduce__(self):  # a campaign worker's refusal crosses processes with its fields
        return type(self), (str(self), *self.fields)


def is_number(value) -> bool:
    """A real number (int, float, numpy's), not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _bounds(gt, ge, lt, le) -> str:
    """The bounds as a message says them: ``> 0``, ``within 0..5``, ``> 0 and <= 1``."""
    if ge is not None and le is not None and gt is None and lt is None:
        return f"within {ge:g}..{le:g}"
    pairs = ((">", gt), (">=", ge), ("<", lt), ("<=", le))
    return " and ".join(f"{op} {limit:g}" for op, limit in pairs if limit is not None)


class Check:
    """The checks of one parameter object: ``Check(self, "RadioParams.").positive("air_bps")``.

    ``prefix`` starts every message (the object's name as its users know it); ``path`` is
    prepended to the field names of a nested object (``Check(self.gyro, "ImuParams.", "gyro.")``);
    ``error`` is the ParamError subclass raised.
    """

    def __init__(self, owner, prefix: str = "", path: str = "", error: type[ParamError] = ParamError) -> None:
        self.owner, self.prefix, self.path, self.error = owner, prefix, path, error

    def fail(self, message: str, *fields: str):
        """Raise ``error(prefix + path + message)`` naming ``fields`` (given without the path)."""
        raise self.error(self.prefix + self.path + message, *(self.path + f for f in fields))

    def rule(self, ok: bool, message: str, *fields: str) -> None:
        """A rule across fields (or any other): refused with ``message`` when not ``ok``."""
        if not ok:
            self.fail(message, *fields)

    def number(
        self,
        name: str,
        *,
        gt: float | None = None,
        ge: float | None = None,
        lt: float | None = None,
        le: float | None = None,
        finite: bool = True,
        optional: bool = False,
        why: str = "",
        because: str = "",
        label: str | None = None,
    ) -> float | None:
        """The field ``name`` as a float, checked: a number, finite (unless ``finite=False``;
        NaN never passes), within the bounds; ``optional``: None passes (and is returned).

        ``why`` says what the field is, in every message; ``because`` adds why the bound holds;
        the bound's message of an ``optional`` field ends "or unset".
        ``label`` replaces the field's name at the start of the messages."""
        value = getattr(self.owner, name)
        if optional and value is None:
            return None
        head = label if label is not None else name
        note = f" ({why})" if why else ""
        unset = " or unset" if optional else ""
        if not is_number(value):
            self.fail(f"{head} must be a number{note}; got {value!r}", name)
        x = float(value)
        if math.isnan(x) or (finite and math.isinf(x)):
            self.fail(f"{head} must be finite{note}; got {value!r}", name)
        if (
            (gt is not None and not x > gt)
            or (ge is not None and not x >= ge)
            or (lt is not None and not x < lt)
            or (le is not None and not x <= le)
        ):
            reason = (
                f" ({why}; {because})" if why and because else note or (f" ({because})" if because else "")
            )
            self.fail(f"{head} must be {_bounds(gt, ge, lt, le)}{reason}{unset}; got {value!r}", name)
        return x

    def positive(self, *names: str, finite: bool = True) -> None:
        """Every field of ``names`` is a (finite) number > 0: one message for every failure."""
        for name in names:
            self._plain(name, 0.0, ">", finite)

    def non_negative(self, *names: str, finite: bool = True) -> None:
        """Every field of ``names`` is a (finite) number >= 0: one message for every failure."""
        for name in names:
            self._plain(name, 0.0, ">=", finite)

    def _plain(self, name: str, limit: float, op: str, finite: bool) -> None:
        value = getattr(self.owner, name)
        ok = is_number(value) and not math.isnan(value) and (not finite or math.isfinite(value))
        if not (ok and (value > limit if op == ">" else value >= limit)):
            kind = "a finite number" if finite else "a number"
            self.fail(f"{name} must be {kind} {op} {limit:g}; got {value!r}", name)

    def integer(self, name: str, *, ge: int | None = None, le: int | None = None, why: str = "") -> int:
        """The field ``name``, an integer (not a bool, not a float) within the bounds."""
        value = getattr(self.owner, name)
        ok = isinstance(value, numbers.Integral) and not isinstance(value, bool)
        if not ok or (ge is not None and value < ge) or (le is not None and value > le):
            rule = _bounds(None, ge, None, le)
            note = f" ({why})" if why else ""
            self.fail(f"{name} must be an integer{' ' + rule if rule else ''}{note}; got {value!r}", name)
        return int(value)

    def one_of(self, name: str, choices) -> None:
        """The field ``name`` is one of ``choices``."""
        value = getattr(self.owner, name)
        if value not in choices:
            self.fail(f"{name} must be one of {tuple(choices)}; got {value!r}", name)

    def vector(self, name: str, length: int, why: str) -> tuple[float, ...]:
        """The field ``name`` as a tuple of ``length`` finite floats."""
        value = getattr(self.owner, name)
        head = name
        try:
            items = tuple(value)
        except TypeError:
            self.fail(f"{head} must be a sequence of {length} numbers ({why}); got {value!r}", name)
        if len(items) != length:
            self.fail(
                f"{head} must have length {length} ({why}); got {len(items)} values {list(items)!r}", name
            )
        for item in items:
            if not is_number(item):
                self.fail(f"{head} must hold numbers ({why}); got {item!r}", name)
        if not all(math.isfinite(item) for item in items):
            self.fail(f"{head} must hold finite numbers ({why}); got {list(items)!r}", name)
        return tuple(float(item) for item in items)
