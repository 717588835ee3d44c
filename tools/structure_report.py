"""The tree's shape, as the structure guide counts it: modules over 500 lines of code, classes
over 250 lines, and the README's length.

    .venv/bin/python tools/structure_report.py            # the working tree
    .venv/bin/python tools/structure_report.py --rev REV  # a commit, read through git

"Lines of code" are a module's lines that are neither blank nor only a comment (docstrings
count: they are read). A class's lines run from its ``class`` line to its last statement.
Repeated blocks are counted by the separate ``duplicates`` tool where it is installed.
"""

from __future__ import annotations

import argparse
import ast
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("gcs", "firmware_model", "link", "hil")
MODULE_LIMIT = 500
CLASS_LIMIT = 250


def _sources(rev: str | None) -> dict[str, str]:
    if rev is None:
        return {
            str(p.relative_to(ROOT)): p.read_text() for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")
        }
    names = subprocess.run(
        ["git", "ls-tree", "-r", "--name-only", rev, *PACKAGES],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    return {
        n: subprocess.run(
            ["git", "show", f"{rev}:{n}"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout
        for n in names
        if n.endswith(".py")
    }


def code_lines(text: str) -> int:
    return sum(1 for line in text.splitlines() if line.strip() and not line.strip().startswith("#"))


def classes(text: str) -> list[tuple[str, int]]:
    tree = ast.parse(text)
    return [
        (node.name, node.end_lineno - node.lineno + 1)
        for node in ast.walk(tree)
        if isinstance(node, ast.ClassDef) and node.end_lineno is not None
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rev", help="a git revision (default: the working tree)")
    args = parser.parse_args(argv)
    sources = _sources(args.rev)
    big_modules = sorted(
        ((code_lines(t), n) for n, t in sources.items() if code_lines(t) > MODULE_LIMIT), reverse=True
    )
    big_classes = sorted(
        (
            (size, f"{n}:{name}")
            for n, t in sources.items()
            for name, size in classes(t)
            if size > CLASS_LIMIT
        ),
        reverse=True,
    )
    if args.rev is None:
        readme = (ROOT / "README.md").read_text()
    else:
        readme = subprocess.run(
            ["git", "show", f"{args.rev}:README.md"], cwd=ROOT, capture_output=True, text=True
        ).stdout
    print(f"modules over {MODULE_LIMIT} lines of code: {len(big_modules)}")
    for size, name in big_modules:
        print(f"  {size:5d}  {name}")
    print(f"classes over {CLASS_LIMIT} lines: {len(big_classes)}")
    for size, name in big_classes:
        print(f"  {size:5d}  {name}")
    print(f"README.md: {len(readme.splitlines())} lines")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
