"""The layer picture, enforced: imports flow one way, and nothing imports in a circle.

    hil/                      composition: fleet file, lockstep, bench, CLIs
    gcs/   firmware_model/    the station and the vehicle, side by side; never each other
    link/                     wire contract, transports, radio, scheduler, real-time loop

Inside hil, the command lines (``hil/cli``) sit above what they start: nothing under
``hil/campaign`` or ``hil/bench`` imports ``hil/cli`` (the exit codes both sides share are
``hil/exit_codes.py``, below them). The tests' scaffolding (``tests/support``) is no part of the
product: no product module imports ``tests``.

Every import counts, at module level or inside a function (an import moved into a function to
dodge a circle is still a circle). ``lint-imports`` checks the same layers from the contracts in
pyproject.toml.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("link", "gcs", "firmware_model", "hil")
#: package -> the project packages it may import
ALLOWED = {
    "link": {"link"},
    "gcs": {"gcs", "link"},
    "firmware_model": {"firmware_model", "link"},
    "hil": {"hil", "gcs", "firmware_model", "link"},
}


def _modules() -> dict[str, Path]:
    mods = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            rel = path.relative_to(ROOT).with_suffix("")
            name = ".".join(rel.parts)
            mods[name.removesuffix(".__init__")] = path
    return mods


def _imports(mods: dict[str, Path]) -> dict[str, set[str]]:
    def resolve(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    edges: dict[str, set[str]] = {m: set() for m in mods}
    for m, path in mods.items():
        pkg = m if path.name == "__init__.py" else m.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parts = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                    base = ".".join(parts + ([base] if base else []))
                names = [base] + [f"{base}.{a.name}" for a in node.names]
            for nm in names:
                t = resolve(nm)
                if t and t != m:
                    edges[m].add(t)
    return edges


def test_imports_flow_downwards_only():
    edges = _imports(_modules())
    bad = sorted(
        f"{m} -> {t}"
        for m, ts in edges.items()
        for t in ts
        if t.split(".")[0] not in ALLOWED[m.split(".")[0]]
    )
    assert not bad, "imports against the layer picture:\n" + "\n".join(bad)


#: inside hil: package -> the hil packages it must not import (they sit above it)
BELOW_THE_CLI = {"hil.campaign": {"hil.cli"}, "hil.bench": {"hil.cli"}}


def _within(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def test_the_campaign_and_the_bench_do_not_import_the_command_lines():
    edges = _imports(_modules())
    bad = sorted(
        f"{m} -> {t}"
        for m, ts in edges.items()
        for low, above in BELOW_THE_CLI.items()
        if _within(m, low)
        for t in ts
        if any(_within(t, a) for a in above)
    )
    assert not bad, "imports from below the command lines up into them:\n" + "\n".join(bad)


def test_no_product_module_imports_the_tests_scaffolding():
    bad = []
    for m, path in _modules().items():
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level:
                names = [node.module or ""]
            bad += [f"{m} -> {nm}" for nm in names if nm.split(".")[0] == "tests"]
    assert not bad, "product modules importing the tests:\n" + "\n".join(sorted(bad))


def test_no_import_circles():
    edges = _imports(_modules())
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    circles: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            # a package __init__ re-exporting its own children is not a circle
            if len(comp) > 1 and not all(x == min(comp) or x.startswith(min(comp) + ".") for x in comp):
                circles.append(sorted(comp))

    for v in edges:
        if v not in index:
            visit(v)
    assert not circles, "import circles:\n" + "\n".join(" <-> ".join(c) for c in circles)
