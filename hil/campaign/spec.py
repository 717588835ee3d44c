"""What a campaign flies: variations of one base fleet file, times seeds, as a list of runs.

A variation is written ``KEY=SPEC`` (``gcs sweep --set``, or an entry of a campaign file's
``[set]`` table)::

    KEY    a dotted fleet key as hil.fleet.apply_overrides takes it: guidance.rate_hz,
           link.ber, vehicle.0.position_m (array tables take a 0-based index);
           KEY+KEY2 gives several keys one value together, e.g.
           link.downlink.HEARTBEAT+link.ground.HEARTBEAT=0.5,1 for both radios' heartbeats
    SPEC   V1,V2,...          these values, each a TOML value (2, 0.5, 1e-3, true, "text",
                              [1, 0]) or a bare word (emulated)
           A:B:linN           N evenly spaced values from A to B, both included
           A:B:logN           N log-spaced values from A to B (A, B > 0)
           uniform(A,B)       a distribution, drawn --sample N times instead of a grid:
           loguniform(A,B)    uniform in log (A, B > 0)
           normal(MU,SIGMA)
           randint(A,B)       an integer, A and B included
           choice(V1,V2,...)  one of the values, equally likely

Seeds are ``1-100``, ``1,5,9`` or both (``1-10,20``); by default the base fleet's own seed.
Seeds are integers within 0..:data:`MAX_SEED` (2**32 - 1).

A campaign's size, its flights (grid points times samples times seeds), is counted from the
specs before any list is built (:func:`campaign_size`): ``gcs sweep`` refuses one larger than
its ``--max-flights`` (:data:`DEFAULT_MAX_FLIGHTS`, at most :data:`MAX_FLIGHTS`) with one line,
so that ``--seeds 1-1000000`` answers at once instead of filling the memory with a task graph.
Seed ranges and ``A:B:linN`` ranges given a ``limit`` are refused as they are parsed when they
alone exceed it.

The runs are the cartesian product of the value lists and ranges (the first variation varies
slowest), times the ``--sample`` points of the distributions, times the seeds (fastest). Each
distributed key has its own generator, seeded by ``--sample-seed`` and the key's name, so adding
a key or raising N keeps the points already drawn. Generated values (ranges, draws) are rounded
to 12 significant digits, so that ``1e-4:1e-2:log3`` is 0.0001, 0.001, 0.01; the value in the
table is the value flown.

A run's id is a hash of the base fleet's content, its variation's values and its seed: the
same flight has the same id in every command, which is how a campaign resumes and how Dask
tells a retried task from a new one.

A campaign file (TOML) holds the same, with paths relative to the file::

    fleet = "paper.toml"             # the base fleet file
    seeds = "1-20"                   # or [1, 5, 9], or 7
    sample = 100                     # optional: points drawn from the distributions
    sample_seed = 0
    out = "out/ber-sweep"
    [set]
    "guidance.rate_hz" = [0.5, 1.0]    # a list: these values
    "link.ber" = "1e-5:1e-3:log3"      # a string: SPEC as above
    "formation.C_r" = "uniform(1, 3)"

``[set]`` keys may also be written as TOML tables (``[set.guidance] rate_hz = [...]``).
Command-line options add to or replace what the file says. Errors are :class:`SpecError`,
naming where (``--set``, ``--seeds``, the file and key) and what is wrong.

:class:`BaseFleet` is the base fleet file's content; ``BaseFleet.config(overrides, seed)`` is the
FleetConfig a run flies, the same as ``hil.fleet.load_fleet(FILE, seed=, overrides=)``;
``BaseFleet.variation(overrides)`` checks a variation once and hands out that FleetConfig for
each of its seeds (``[fleet] seed`` sets only the config's ``seed`` and its copy in ``raw``).
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import re
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from hil.fleet import DEFAULT_FLEET, FleetConfig, apply_overrides, load_fleet, parse_fleet

MAX_SEED = 2**32 - 1  # numpy's legacy seeding range, and what every tool takes
DEFAULT_MAX_FLIGHTS = 10_000  # a day of 2-core flights of the paper's 30 s scenario
MAX_FLIGHTS = 1_000_000  # the largest campaign whose run list and table stay in memory (~1 GB)
NICE_DIGITS = 12  # significant digits of generated values (ranges, draws)
RESERVED_KEYS = {"fleet.seed": "use --seeds (the seed of each run)"}
CAMPAIGN_FILE_KEYS = ("fleet", "seeds", "sample", "sample_seed", "out", "set")
_RANGE = re.compile(r"^\s*([^:]+):([^:]+):(lin|log)(\d+)\s*$")
_DISTRIBUTION = re.compile(r"^\s*(uniform|loguniform|normal|randint|choice)\s*\((.*)\)\s*$", re.S)


class SpecError(ValueError):
    """A bad variation, seed list or campaign file: ``WHERE: PROBLEM``."""


# -- values ---------------------------------------------------------------------------------------
def _split(text: str) -> list[str]:
    """``a,[1,2],"x,y"`` -> ``["a", "[1,2]", '"x,y"']``: commas outside brackets and quotes."""
    parts, depth, quote, start = [], 0, None, 0
    for i, c in enumerate(text):
        if quote:
            if c == quote:
                quote = None
        elif c in "\"'":
            quote = c
        elif c in "[{(":
            depth += 1
        elif c in "]})":
            depth -= 1
        elif c == "," and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    parts.append(text[start:])
    return [p.strip() for p in parts]


def parse_value(text: str) -> Any:
    """One value: a TOML value (``2``, ``1e-3``, ``true``, ``"x"``, ``[1, 0]``) or a bare word."""
    text = text.strip()
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _number(text: str, where: str) -> float:
    value = parse_value(text)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SpecError(f"{where}: {text.strip()!r} is not a finite number")
    return value


def nice(value: float) -> float:
    """``value`` rounded to :data:`NICE_DIGITS` significant digits (0.0009999999999999998 -> 0.001)."""
    return float(f"{value:.{NICE_DIGITS}g}")


def _range(lo_text: str, hi_text: str, kind: str, n_text: str, where: str, limit: int | None = None) -> tuple:
    lo, hi, n = _number(lo_text, where), _number(hi_text, where), int(n_text)
    if n < 1:
        raise SpecError(f"{where}: {kind}{n} needs at least one value")
    if limit is not None and n > limit:
        raise SpecError(
            f"{where}: {kind}{n} is {n} values, more than the {limit} flights allowed (--max-flights)"
        )
    if kind == "log":
        if lo <= 0 or hi <= 0:
            raise SpecError(f"{where}: a log range needs A, B > 0; got {lo:g}:{hi:g}")
        raw = np.logspace(math.log10(lo), math.log10(hi), n) if n > 1 else np.array([lo])
    else:
        raw = np.linspace(lo, hi, n) if n > 1 else np.array([lo])
    values = [nice(float(v)) for v in raw]
    values[0], values[-1] = (float(lo), float(hi)) if n > 1 else (float(lo), float(lo))  # the ends as written
    if isinstance(lo, int) and isinstance(hi, int) and all(v.is_integer() for v in values):
        return tuple(int(v) for v in values)  # 50:200:lin4 -> 50, 100, 150, 200 (integer keys too)
    return tuple(values)


@dataclass(frozen=True)
class Distribution:
    """A random variation: ``name(args)``, drawn with a generator of its own."""

    name: str
    args: tuple

    def draw(self, rng: np.random.Generator, n: int) -> list:
        a = self.args
        if self.name == "uniform":
            return [nice(float(v)) for v in rng.uniform(a[0], a[1], n)]
        if self.name == "loguniform":
            return [nice(float(v)) for v in np.exp(rng.uniform(math.log(a[0]), math.log(a[1]), n))]
        if self.name == "normal":
            return [nice(float(v)) for v in rng.normal(a[0], a[1], n)]
        if self.name == "randint":
            return [int(v) for v in rng.integers(a[0], a[1], n, endpoint=True)]
        return [a[int(i)] for i in rng.integers(0, len(a), n)]  # choice


def _distribution(name: str, body: str, where: str) -> Distribution:
    parts = [p for p in _split(body) if p]
    if name == "choice":
        if not parts:
            raise SpecError(f"{where}: choice() needs at least one value")
        return Distribution(name, tuple(parse_value(p) for p in parts))
    if len(parts) != 2:
        raise SpecError(f"{where}: {name}() takes two numbers; got {len(parts)}")
    a, b = (_number(p, where) for p in parts)
    if name == "randint":
        if not (float(a).is_integer() and float(b).is_integer()) or a > b:
            raise SpecError(f"{where}: randint(A,B) needs integers A <= B; got {a:g}, {b:g}")
        return Distribution(name, (int(a), int(b)))
    if name == "normal":
        if b <= 0:
            raise SpecError(f"{where}: normal(MU,SIGMA) needs SIGMA > 0; got {b:g}")
    elif a >= b:
        raise SpecError(f"{where}: {name}(A,B) needs A < B; got {a:g}, {b:g}")
    elif name == "loguniform" and a <= 0:
        raise SpecError(f"{where}: loguniform(A,B) needs A > 0; got {a:g}")
    return Distribution(name, (float(a), float(b)))


# -- variations -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Variation:
    """One ``KEY[+KEY2...]=SPEC``: a list of values (a grid axis) or a distribution."""

    keys: tuple[str, ...]
    spec: str  # as written, for campaign.json
    values: tuple | None = None
    distribution: Distribution | None = None

    def describe(self) -> dict:
        out: dict = {"keys": list(self.keys), "spec": self.spec}
        if self.values is not None:
            out["values"] = list(self.values)
        else:
            out["distribution"] = {"name": self.distribution.name, "args": list(self.distribution.args)}
        return out


def _check_keys(keys_text: str, where: str) -> tuple[str, ...]:
    keys = tuple(k.strip() for k in keys_text.split("+"))
    for k in keys:
        if not k or not all(part for part in k.split(".")) or any(c.isspace() for c in k):
            raise SpecError(
                f"{where}: {keys_text.strip()!r} is not a dotted fleet key (e.g. guidance.rate_hz)"
            )
        if k in RESERVED_KEYS:
            raise SpecError(f"{where}: {k} cannot be varied: {RESERVED_KEYS[k]}")
    if len(set(keys)) != len(keys):
        raise SpecError(f"{where}: {keys_text.strip()!r} names a key twice")
    return keys


def parse_spec(keys: tuple[str, ...], spec: Any, where: str, limit: int | None = None) -> Variation:
    """A variation from its keys and its SPEC: a string (the grammar above), a list, or a value;
    a range of more than ``limit`` values is refused before it is built."""
    if isinstance(spec, list):
        if not spec:
            raise SpecError(f"{where}: an empty list of values")
        return Variation(keys, json.dumps(spec), values=tuple(spec))
    if not isinstance(spec, str):
        return Variation(keys, json.dumps(spec), values=(spec,))
    text = spec.strip()
    if not text:
        raise SpecError(f"{where}: no values")
    m = _RANGE.match(text)
    if m:
        return Variation(keys, text, values=_range(*m.groups(), where, limit))
    m = _DISTRIBUTION.match(text)
    if m:
        return Variation(keys, text, distribution=_distribution(m.group(1), m.group(2), where))
    parts = _split(text)
    if any(not p for p in parts):
        raise SpecError(f"{where}: an empty value in {text!r}")
    return Variation(keys, text, values=tuple(parse_value(p) for p in parts))


def parse_set(text: str, limit: int | None = None) -> Variation:
    """``--set KEY[+KEY2...]=SPEC`` -> a Variation (a range of more than ``limit`` values refused)."""
    keys_text, sep, spec = text.partition("=")
    if not sep:
        raise SpecError(f"argument --set: expected KEY=SPEC (e.g. guidance.rate_hz=0.5,1,2); got {text!r}")
    where = f"argument --set {keys_text.strip()}"
    return parse_spec(_check_keys(keys_text, "argument --set"), spec, where, limit)


def parse_seeds(spec: Any, where: str = "argument --seeds", limit: int | None = None) -> tuple[int, ...]:
    """``"1-100"``, ``"1,5,9"``, ``"1-10,20"``, an int or a list of ints -> the seeds (ordered, unique).

    Each seed is within 0..MAX_SEED; more than ``limit`` seeds are refused before the list is built."""
    items: list = spec if isinstance(spec, list) else [spec]
    seeds: list[int] = []
    count = 0
    for item in items:
        if isinstance(item, bool) or not isinstance(item, (int, str)):
            raise SpecError(f"{where}: expected seeds like 1-100 or 1,5,9; got {item!r}")
        for part in _split(item) if isinstance(item, str) else [str(item)]:
            m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", part)
            if not m:
                raise SpecError(f"{where}: expected seeds like 1-100 or 1,5,9 (integers >= 0); got {part!r}")
            lo, hi = int(m.group(1)), int(m.group(2) or m.group(1))
            if hi < lo:
                raise SpecError(f"{where}: the range {part.strip()!r} is empty")
            if hi > MAX_SEED:
                raise SpecError(f"{where}: seeds are within 0..{MAX_SEED}; got {part.strip()!r}")
            count += hi - lo + 1
            if limit is not None and count > limit:
                raise SpecError(
                    f"{where}: more than {limit} seeds, the most flights allowed "
                    f"(--max-flights); {part.strip()!r} alone is {hi - lo + 1}"
                )
            seeds.extend(range(lo, hi + 1))
    if not seeds:
        raise SpecError(f"{where}: no seeds")
    return tuple(dict.fromkeys(seeds))


def compact_seeds(seeds) -> str:
    """``(1, 2, 3, 7, 9, 10)`` -> ``"1-3,7,9-10"`` (the grammar of :func:`parse_seeds`)."""
    parts: list[str] = []
    seeds = list(seeds)
    i = 0
    while i < len(seeds):
        j = i
        while j + 1 < len(seeds) and seeds[j + 1] == seeds[j] + 1:
            j += 1
        parts.append(str(seeds[i]) if i == j else f"{seeds[i]}-{seeds[j]}")
        i = j + 1
    return ",".join(parts)


# -- the campaign file --------------------------------------------------------------------------
@dataclass(frozen=True)
class CampaignFile:
    """What a campaign file says (paths resolved against its folder); None: not said."""

    path: str
    fleet: str | None
    variations: tuple[Variation, ...]
    seeds: tuple[int, ...] | None
    sample: int | None
    sample_seed: int | None
    out: str | None


def _flatten_set(table: dict, prefix: str = "") -> list[tuple[str, Any]]:
    out = []
    for k, v in table.items():
        key = f"{prefix}{k}"
        out.extend(_flatten_set(v, f"{key}.") if isinstance(v, dict) else [(key, v)])
    return out


def read_campaign_file(path: str | Path, limit: int | None = None) -> CampaignFile:
    """Read and check a campaign file (see the module docstring); seed lists and ranges of more
    than ``limit`` values are refused before they are built."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise SpecError(f"{path}: cannot read: {exc.strerror}") from None
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise SpecError(f"{path}: not a TOML file: {exc}") from None
    unknown = [k for k in data if k not in CAMPAIGN_FILE_KEYS]
    if unknown:
        raise SpecError(f"{path}: {unknown[0]}: unknown key (known: {', '.join(CAMPAIGN_FILE_KEYS)})")

    def integer(key: str, lo: int, hi: int) -> int | None:
        v = data.get(key)
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi):
            raise SpecError(f"{path}: {key}: must be an integer within {lo}..{hi}; got {v!r}")
        return v

    def text(key: str) -> str | None:
        v = data.get(key)
        if v is not None and not isinstance(v, str):
            raise SpecError(f"{path}: {key}: must be a string; got {v!r}")
        return v

    fleet, out = text("fleet"), text("out")
    table = data.get("set", {})
    if not isinstance(table, dict):
        raise SpecError(f"{path}: set: must be a table of KEY = values")
    variations = tuple(
        parse_spec(_check_keys(k, f"{path}: [set]"), v, f"{path}: [set] {k}", limit)
        for k, v in _flatten_set(table)
    )
    return CampaignFile(
        path=str(path),
        fleet=str(path.parent / fleet) if fleet is not None else None,
        variations=variations,
        seeds=parse_seeds(data["seeds"], f"{path}: seeds", limit) if "seeds" in data else None,
        sample=integer("sample", 1, MAX_FLIGHTS),
        sample_seed=integer("sample_seed", 0, MAX_SEED),
        out=str(path.parent / out) if out is not None else None,
    )


def merge_variations(first: tuple[Variation, ...], then: tuple[Variation, ...]) -> tuple[Variation, ...]:
    """The file's variations with the command line's added; a command-line key replaces the file's."""
    replaced = {k for v in then for k in v.keys}
    merged = [v for v in first if not set(v.keys) & replaced] + list(then)
    seen: set[str] = set()
    for v in merged:
        if set(v.keys) & seen:
            raise SpecError(f"argument --set: {min(set(v.keys) & seen)} is varied twice")
        seen.update(v.keys)
    return tuple(merged)


# -- the base fleet ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class BaseFleet:
    """The base fleet file's content, as the user named it (``source``) and by its SHA-256."""

    source: str
    text: str
    sha256: str

    @classmethod
    def read(cls, path: str | Path | None) -> BaseFleet:
        """Read and check a fleet file (None: the embedded default); raises FleetError."""
        load_fleet(path)  # the file's own errors, with their lines
        if path is None:
            blob = (resources.files("hil") / "fleets" / DEFAULT_FLEET).read_bytes()
            source = f"<embedded {DEFAULT_FLEET}>"
        else:
            blob, source = Path(path).read_bytes(), str(path)
        return cls(source, blob.decode("utf-8"), hashlib.sha256(blob).hexdigest())

    @cached_property
    def data(self) -> dict:
        return tomllib.loads(self.text)

    def config(self, overrides: dict[str, Any], seed: int | None = None) -> FleetConfig:
        """The base fleet with ``overrides`` (and ``seed``) applied, checked: the same FleetConfig as
        ``load_fleet(source, seed=seed, overrides=overrides)``."""
        changes = dict(overrides)
        if seed is not None:
            changes["fleet.seed"] = seed
        return parse_fleet(apply_overrides(self.data, changes, source=self.source), self.source)

    def variation(self, overrides: dict[str, Any]) -> Callable[[int], FleetConfig]:
        """``seed -> self.config(overrides, seed)``, with the variation parsed and checked once
        (raises as ``config`` does): the validation is a campaign flight's largest set-up cost
        after the vehicles' own. A seed outside 0..MAX_SEED goes through ``config``, which
        refuses it as a single flight would."""
        checked = self.config(overrides)

        def at(seed: int) -> FleetConfig:
            if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
                return self.config(overrides, seed)
            raw = copy.deepcopy(checked.raw)  # each flight's own document, as a parse gives it
            raw.setdefault("fleet", {})["seed"] = seed
            return replace(checked, seed=seed, raw=raw)

        return at


# -- the runs ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Run:
    """One flight of the campaign: the base fleet with ``overrides``, at ``seed``."""

    overrides: tuple[tuple[str, Any], ...]  # (dotted key, value), in the variations' order
    seed: int
    run_id: str
    point: int  # index of its variation (grid point or sample), for validation once per point


def run_id(base_sha256: str, overrides, seed: int) -> str:
    """The id of a flight: a hash of the base fleet's content, the sorted overrides and the seed."""
    blob = json.dumps(
        [base_sha256, sorted([k, v] for k, v in overrides), seed], separators=(",", ":"), sort_keys=True
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def sample_points(variations: tuple[Variation, ...], n: int, sample_seed: int) -> list[dict]:
    """``n`` points of the distributed variations; each key draws from its own seeded stream."""
    columns = []
    for v in variations:
        stream = np.random.SeedSequence([sample_seed, *v.keys[0].encode()])
        columns.append((v.keys, v.distribution.draw(np.random.default_rng(stream), n)))
    return [{k: vals[j] for keys, vals in columns for k in keys} for j in range(n)]


def campaign_size(variations: tuple[Variation, ...], sample: int | None, n_seeds: int) -> int:
    """The flights of a campaign, counted without building it: the grid's points (the product of
    the value lists' lengths) times the ``sample`` points, times the seeds (an upper bound: a
    flight that two points name alike flies once)."""
    size = (sample or 1) * n_seeds
    for v in variations:
        if v.values is not None:
            size *= len(v.values)
    return size


def points(variations: tuple[Variation, ...], sample: int | None, sample_seed: int = 0) -> list[dict]:
    """The variation points: the grid of value lists times the sample of the distributions."""
    axes = [v for v in variations if v.values is not None]
    dists = [v for v in variations if v.distribution is not None]
    if dists and not sample:
        raise SpecError(
            f"argument --set {'+'.join(dists[0].keys)}: {dists[0].spec} is a distribution; "
            "give --sample N (how many points to draw)"
        )
    if sample and not dists:
        raise SpecError("argument --sample: no --set is a distribution (uniform(A,B), loguniform(A,B), ...)")
    drawn = sample_points(tuple(dists), sample, sample_seed) if dists else [{}]
    out = []
    for combo in itertools.product(*[v.values for v in axes]):
        grid = {k: value for v, value in zip(axes, combo) for k in v.keys}
        for d in drawn:
            merged = {**grid, **d}
            out.append({k: merged[k] for v in variations for k in v.keys})  # the variations' order
    return out


def runs(base_sha256: str, variation_points: list[dict], seeds: tuple[int, ...]) -> list[Run]:
    """Every point times every seed (seeds fastest); a repeated flight appears once."""
    out, seen = [], set()
    for p, point in enumerate(variation_points):
        overrides = tuple(point.items())
        for seed in seeds:
            rid = run_id(base_sha256, overrides, seed)
            if rid not in seen:
                seen.add(rid)
                out.append(Run(overrides, seed, rid, p))
    return out
