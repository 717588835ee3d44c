"""A small finished run folder for the replay's tests (``hil/replay.py``): the paper scenario
over a MAVLink link (so it writes ``telemetry.tlog``), shortened to 6 s with its phase changes
at 2 s and 4 s, flown in lockstep in-process or by the command line."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DURATION_S = 6.0
CHANGES_S = (2.0, 4.0)


def short_fleet_file(folder: Path) -> Path:
    """The fleet file: examples/paper-ideal.toml, 6 s, changes at 2 s and 4 s, [link] mavlink."""
    text = (ROOT / "examples" / "paper-ideal.toml").read_text()
    for old, new in (
        ("duration_s = 30.0", f"duration_s = {DURATION_S}"),
        ("at_s = 10.0", f"at_s = {CHANGES_S[0]}"),
        ("at_s = 20.0", f"at_s = {CHANGES_S[1]}"),
    ):
        assert old in text, old
        text = text.replace(old, new)
    path = Path(folder) / "short-mavlink.toml"
    path.write_text(text + '\n[link]\nmode = "mavlink"\n')
    return path


def lockstep_run_folder(folder: Path) -> Path:
    """Fly the short fleet in lockstep in this process; returns the run folder."""
    from hil.fleet import load_fleet
    from hil.lockstep.simulation import run_lockstep
    from hil.summary import write_outputs

    folder = Path(folder)
    out = folder / "run"
    result = run_lockstep(load_fleet(short_fleet_file(folder)))
    write_outputs(result, out, figures=False)
    return out


def lockstep_run_folder_cli(folder: Path) -> Path:
    """The same run made by ``gcs --lockstep`` in a process of its own."""
    folder = Path(folder)
    out = folder / "run"
    subprocess.run(
        [sys.executable, "-m", "hil.cli.gcs", "--fleet", str(short_fleet_file(folder)), "--lockstep"]
        + ["--no-figures", "--quiet", "--out", str(out)],
        check=True,
        cwd=folder,
        timeout=300,
    )
    return out
