"""``campaign.json``: what a campaign folder holds and how it was made.

Keys: ``base_fleet`` (``source`` as named, ``sha256`` of its content, ``text``: the content),
``variations`` (keys, spec as written, values or distribution), ``sample``, ``sample_seed``,
``seeds`` (as ``1-100,200``), ``runs`` (how many), ``varied_keys`` (the table's varied columns),
``command`` (the argument list), ``package`` (name, version), ``git`` (commit and whether the
tree had local changes, when the package runs from a git checkout), ``machine`` (hostname, cpu
count, python, platform), ``cluster`` (scheduler address, workers, threads), ``started_utc``,
``finished_utc`` and ``outcome`` (runs skipped, flown, failed, interrupted, wall time, rows). A
resumed campaign keeps the earlier invocations under ``history`` (their command, cluster, times
and outcome).

A folder holds one campaign: the same base fleet (by content) and the same varied keys. Seeds,
values and the sample may change between invocations; the table then holds the union.
"""

from __future__ import annotations

import json
import os
import platform
import socket
import subprocess
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path

from hil.campaign.spec import compact_seeds

CAMPAIGN_JSON = "campaign.json"
PACKAGE = "formation-hil"
HISTORY_KEYS = ("command", "cluster", "started_utc", "finished_utc", "outcome")


class CampaignMismatch(ValueError):
    """The output folder holds another campaign (another base fleet or other varied keys)."""


def utc_now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def package_version() -> str | None:
    try:
        return metadata.version(PACKAGE)
    except metadata.PackageNotFoundError:
        return None


def git_state(where: Path | None = None) -> dict | None:
    """The commit of the checkout this package runs from, and whether it has local changes."""
    where = where or Path(__file__).resolve().parent
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=where, capture_output=True, text=True, timeout=10
        )
        if commit.returncode != 0:
            return None
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=where,
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return {
        "commit": commit.stdout.strip(),
        "dirty": bool(dirty.stdout.strip()) if dirty.returncode == 0 else None,
    }


def machine() -> dict:
    return {
        "hostname": socket.gethostname(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
    }


def read_record(out_dir: str | Path) -> dict | None:
    path = Path(out_dir) / CAMPAIGN_JSON
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise CampaignMismatch(f"{path}: unreadable ({exc}); use another --out") from None


def check_same_campaign(
    previous: dict | None, out_dir: str | Path, base_sha256: str, varied: list[str]
) -> None:
    """Refuse to add to a folder of another campaign (the table's rows would not be comparable)."""
    if previous is None:
        return
    where = Path(out_dir) / CAMPAIGN_JSON
    was = previous.get("base_fleet", {})
    if was.get("sha256") != base_sha256:
        raise CampaignMismatch(
            f"{where}: this folder holds a campaign of another base fleet "
            f"({was.get('source')}, sha256 {str(was.get('sha256'))[:12]}); "
            "use another --out"
        )
    if list(previous.get("varied_keys", [])) != list(varied):
        raise CampaignMismatch(
            f"{where}: this folder's campaign varies {', '.join(previous.get('varied_keys', [])) or 'nothing'}"
            f", not {', '.join(varied) or 'nothing'}; use another --out"
        )


def write_record(out_dir: str | Path, record: dict) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / CAMPAIGN_JSON
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(record, indent=2, default=str) + "\n")
    os.replace(tmp, path)
    return path


def new_record(
    *, base, variations, sample, sample_seed, seeds, n_runs, varied, command, previous: dict | None
) -> dict:
    """The record of an invocation, before it flies (``cluster`` and ``outcome`` come later)."""
    history = list((previous or {}).get("history", []))
    if previous is not None:
        history.append({k: previous.get(k) for k in HISTORY_KEYS})
    return {
        "base_fleet": {"source": base.source, "sha256": base.sha256, "text": base.text},
        "variations": [v.describe() for v in variations],
        "sample": sample,
        "sample_seed": sample_seed,
        "seeds": compact_seeds(seeds),
        "runs": n_runs,
        "varied_keys": list(varied),
        "command": list(command),
        "package": {"name": PACKAGE, "version": package_version()},
        "git": git_state(),
        "machine": machine(),
        "cluster": None,
        "started_utc": utc_now(),
        "finished_utc": None,
        "outcome": None,
        "history": history,
    }
