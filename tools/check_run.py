"""Run-folder checker: do a run's tlog, time series and summary agree?

    .venv/bin/python tools/check_run.py OUT_DIR

Reads ``OUT_DIR/summary.json`` (``hil/summary.py``), ``timeseries.npz`` and, when the run flew
through MAVLink (``summary["link"]``), ``telemetry.tlog`` (``gcs.tlog.read_tlog``), and checks:

- **tlog**: readable, no partial last record (a writer killed mid-record), time stamps never
  going back, its span within the run's (lockstep: simulated seconds from
  ``gcs.tlog.LOCKSTEP_EPOCH_S``; real time: wall seconds, station seconds / speedup);
  record count = ``link.telemetry_tlog_records``; frames by type, split into sent (the ground's
  own sysid 255 / compid 190) and received, = ``link.frames.tx`` / ``link.frames.rx`` and the
  ground's ``rx_frames_by_type`` / ``tx_frames_by_type``;
- **guidance**: SET_ATTITUDE_TARGET frames in the tlog = the ground's ``setpoints_sent`` summed
  over vehicles <= ``link.guidance_updates`` x vehicles; lockstep: ``guidance_updates`` =
  at most floor(``sim_s`` x ``guidance_rate_hz``) + 1 (one at t = 0; fewer when the station
  waits for every vehicle's first report);
- **time series**: every array's first axis is ``len(t_s)``, ``t_s`` increasing, the vehicle
  names those of the summary, ``t_s`` inside [0, ``sim_s``] (lockstep: ending at ``sim_s``;
  real time: at most ``guidance_updates`` rows);
- **summary**: positions the ground accepted <= GLOBAL_POSITION_INT frames received.

Prints one line per problem (``check_run: FILE: PROBLEM``) and exits 1, or one line saying
what agreed and exits 0. Missing or unreadable files are problems too (exit 1).
"""

from __future__ import annotations

import json
import math
import sys
from collections import Counter
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from gcs.tlog import LOCKSTEP_EPOCH_S, read_tlog  # noqa: E402
from link import wire  # noqa: E402

TIME_SLACK_S = 1.0  # assumed: start-up and shutdown around the run's own span (real time)
NON_SERIES = ("names", "surf_limits", "phase_start_s")  # timeseries.npz keys without a time axis


def check_run(out_dir) -> tuple[list[str], list[str]]:
    """(problems, facts): one string per disagreement, and what was checked (for the OK line)."""
    out = Path(out_dir)
    problems: list[str] = []
    facts: list[str] = []

    def bad(name: str, text: str) -> None:
        problems.append(f"{out / name}: {text}")

    summary = _load_summary(out, bad)
    if summary is None:
        return problems, facts
    series = _load_series(out, bad)
    if series is not None:
        _check_series(summary, series, bad, facts)
    link = summary.get("link")
    if link is None:
        if (out / "telemetry.tlog").exists():
            bad("telemetry.tlog", "present, but summary.json has no link section")
        return problems, facts
    _check_tlog(out, summary, link, bad, facts)
    return problems, facts


def _load_summary(out: Path, bad) -> dict | None:
    path = out / "summary.json"
    try:
        summary = json.loads(path.read_text())
    except FileNotFoundError:
        bad("summary.json", "missing")
        return None
    except (OSError, ValueError) as exc:
        bad("summary.json", f"unreadable: {exc}")
        return None
    for key in ("vehicles", "sim_s", "runner"):
        if key not in summary:
            bad("summary.json", f"no {key!r}")
            return None
    return summary


def _load_series(out: Path, bad) -> dict | None:
    try:
        with np.load(out / "timeseries.npz", allow_pickle=False) as npz:
            return {k: npz[k] for k in npz.files}
    except FileNotFoundError:
        bad("timeseries.npz", "missing")
    except (OSError, ValueError) as exc:
        bad("timeseries.npz", f"unreadable: {exc}")
    return None


def _check_series(summary: dict, ts: dict, bad, facts: list[str]) -> None:
    name = "timeseries.npz"
    if "t_s" not in ts:
        bad(name, "no t_s")
        return
    t = ts["t_s"]
    rows = len(t)
    for key, arr in ts.items():
        if key not in NON_SERIES and (arr.ndim == 0 or arr.shape[0] != rows):
            bad(name, f"{key} has {arr.shape[0] if arr.ndim else 0} rows, t_s has {rows}")
    if rows > 1 and not np.all(np.diff(t) > 0):
        bad(name, "t_s is not increasing")
    names = [str(n) for n in ts.get("names", [])]
    if names and names != [str(n) for n in summary["vehicles"]]:
        bad(name, f"vehicles {names} but summary.json has {summary['vehicles']}")
    sim_s = float(summary["sim_s"])
    if rows:
        if t[0] < -1e-9 or t[-1] > sim_s + 1e-6:
            bad(name, f"t_s spans {t[0]:.6f}..{t[-1]:.6f} s, outside the run's 0..{sim_s:.6f} s")
        if summary["runner"] == "lockstep" and not math.isclose(float(t[-1]), sim_s, abs_tol=1e-6):
            bad(name, f"t_s ends at {t[-1]:.6f} s, summary.json sim_s is {sim_s:.6f} s")
    link = summary.get("link") or {}
    updates = link.get("guidance_updates")
    if summary["runner"] == "realtime" and updates is not None and rows > updates:
        bad(name, f"{rows} rows, more than the {updates} guidance updates of summary.json")
    facts.append(f"{rows} time-series rows")


def _check_tlog(out: Path, summary: dict, link: dict, bad, facts: list[str]) -> None:
    name = "telemetry.tlog"
    try:
        records = read_tlog((out / name).read_bytes())
    except FileNotFoundError:
        bad(name, "missing (the run flew through MAVLink)")
        return
    except (OSError, ValueError) as exc:
        bad(name, f"unreadable: {exc}")
        return
    if records.partial_tail_bytes:
        bad(name, f"ends in a partial record of {records.partial_tail_bytes} bytes")
    expect = link.get("telemetry_tlog_records")
    if expect is not None and expect != len(records):
        bad(name, f"{len(records)} records, summary.json link.telemetry_tlog_records says {expect}")
    # frames by type, sent and received
    codec = wire.WireCodec(0, 0)
    tx, rx = Counter(), Counter()
    undecoded = 0
    for _, frame in records:
        msgs = codec.parse(frame)
        if len(msgs) != 1:
            undecoded += 1
            continue
        m = msgs[0]
        ours = (m.get_srcSystem(), m.get_srcComponent()) == (wire.GCS_SYSID, wire.GCS_COMPID)
        (tx if ours else rx)[m.get_type()] += 1
    if undecoded:
        bad(name, f"{undecoded} records are not one valid MAVLink frame")
    frames = link.get("frames", {})
    ground = link.get("ground", {})
    for direction, got in (("tx", tx), ("rx", rx)):
        for where, want in (
            (f"link.frames.{direction}", frames.get(direction)),
            (f"link.ground.{direction}_frames_by_type", ground.get(f"{direction}_frames_by_type")),
        ):
            if want is not None and dict(got) != {k: int(v) for k, v in want.items()}:
                diff = {
                    k: (got.get(k, 0), want.get(k, 0))
                    for k in sorted(set(got) | set(want))
                    if got.get(k, 0) != want.get(k, 0)
                }
                bad(
                    name,
                    f"{direction} frames by type differ from summary.json {where} (tlog, summary): {diff}",
                )
    # time stamps
    times = np.array([t for t, _ in records])
    if len(times) > 1 and np.any(np.diff(times) < -1e-6):
        bad(name, "time stamps go back")
    sim_s = float(summary["sim_s"])
    if len(times):
        if summary["runner"] == "lockstep":
            lo, hi = LOCKSTEP_EPOCH_S - 1e-6, LOCKSTEP_EPOCH_S + sim_s + 1e-3
            if times[0] < lo or times[-1] > hi:
                bad(
                    name,
                    f"stamps {times[0] - LOCKSTEP_EPOCH_S:.6f}..{times[-1] - LOCKSTEP_EPOCH_S:.6f} s from the "
                    f"lockstep epoch, outside the run's 0..{sim_s:.6f} s",
                )
        else:
            span = float(times[-1] - times[0])
            run_wall = sim_s / float(summary.get("speedup") or 1.0)
            if span > run_wall + TIME_SLACK_S:
                bad(name, f"spans {span:.3f} s of wall time, the run {run_wall:.3f} s")
    # guidance updates
    updates = link.get("guidance_updates")
    n = len(summary["vehicles"])
    sent = sum(int(v.get("setpoints_sent", 0)) for v in ground.get("vehicles", {}).values())
    if ground.get("vehicles") and sent != tx.get("SET_ATTITUDE_TARGET", 0):
        bad(
            name,
            f"{tx.get('SET_ATTITUDE_TARGET', 0)} SET_ATTITUDE_TARGET frames, summary.json setpoints_sent "
            f"sums to {sent}",
        )
    if updates is not None:
        if tx.get("SET_ATTITUDE_TARGET", 0) > updates * n:
            bad(
                name,
                f"{tx['SET_ATTITUDE_TARGET']} SET_ATTITUDE_TARGET frames, more than {updates} guidance "
                f"updates x {n} vehicles",
            )
        rate = link.get("guidance_rate_hz")
        if summary["runner"] == "lockstep" and rate:
            most = math.floor(sim_s * float(rate) + 1e-6) + 1
            if updates > most:
                bad(
                    "summary.json",
                    f"link.guidance_updates is {updates}, a {sim_s:g} s lockstep run at "
                    f"{rate:g} Hz has at most {most}",
                )
    positions = ground.get("counters", {}).get("positions")
    if positions is not None and positions > rx.get("GLOBAL_POSITION_INT", 0):
        bad(
            "summary.json",
            f"{positions} positions accepted, {rx.get('GLOBAL_POSITION_INT', 0)} received in the tlog",
        )
    facts.append(f"{len(records)} tlog records ({sum(rx.values())} rx, {sum(tx.values())} tx)")
    if updates is not None:
        facts.append(f"{updates} guidance updates")


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1 or argv[0].startswith("-"):
        print("usage: check_run.py OUT_DIR", file=sys.stderr)
        return 2
    out = Path(argv[0])
    if not out.is_dir():
        print(f"check_run: {out}: not a folder", file=sys.stderr)
        return 1
    problems, facts = check_run(out)
    for line in problems:
        print(f"check_run: {line}")
    if problems:
        return 1
    print(f"check_run: {out}: consistent: " + ", ".join(facts))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
