"""The one-command bench: `gcs --fleet F` in real time spawns firmware-model (and
link-emu for radio fleets), flies, stops every child, and writes summary.json.

Real processes, real MAVLink bytes over loopback UDP and ptys. Bounds against lockstep are the
ones stated in docs/guide/bench.md: the ideal fleet passes the same checks as
the ideal lockstep run; the radio fleet keeps the slotted schedule's rates and has no failsafe.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import psutil
import pytest

pytestmark = [pytest.mark.e2e, pytest.mark.realtime]

ROOT = Path(__file__).resolve().parents[2]
GCS = [sys.executable, "-m", "hil.cli.gcs"]


def _run(args, tmp_path, timeout=240):
    out = tmp_path / "out"
    proc = subprocess.run(
        GCS + args + ["--out", str(out)], capture_output=True, text=True, timeout=timeout, cwd=tmp_path
    )
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else None
    return proc, summary


def _descendants(pid: int) -> dict[int, str]:
    """pid -> command line of every descendant of ``pid``."""
    out = {}
    try:
        for k in psutil.Process(pid).children(recursive=True):
            try:
                out[k.pid] = " ".join(k.cmdline())
            except psutil.Error:
                pass
    except psutil.NoSuchProcess:
        pass
    return out


def _ptys(pids) -> dict[str, int]:
    """The /dev/pts/N devices the processes hold open (psutil lists regular files only), each
    with its node's creation time (st_ctime_ns): a number freed is soon another process's pty
    (another test's, on a parallel worker), a new node with a new time."""
    paths: dict[str, int] = {}
    for pid in pids:
        try:
            fds = os.listdir(f"/proc/{pid}/fd")
        except OSError:
            continue
        for fd in fds:
            try:
                target = os.readlink(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue
            if target.startswith("/dev/pts/") and target not in paths:
                try:
                    paths[target] = os.stat(target).st_ctime_ns
                except OSError:
                    continue
    return paths


def _alive(pids) -> list[int]:
    """Those of ``pids`` still running (a zombie is not: it holds nothing but its exit code)."""
    out = []
    for pid in pids:
        try:
            if psutil.Process(pid).status() != psutil.STATUS_ZOMBIE:
                out.append(pid)
        except psutil.NoSuchProcess:
            pass
    return out


class Bench:
    """``gcs`` as a subprocess, watched: every descendant and pty it ever had is recorded."""

    def __init__(self, args, tmp_path) -> None:
        self.out = tmp_path / "out"
        self.proc = subprocess.Popen(
            GCS + args + ["--out", str(self.out)],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            cwd=tmp_path,
        )
        self.kids: dict[int, str] = {}
        self.ptys: dict[str, int] = {}
        self.chunks: list[str] = []
        self.reader = threading.Thread(
            target=lambda: self.chunks.append(self.proc.stdout.read()), daemon=True
        )
        self.reader.start()

    def watch(self, seconds: float, until=lambda b: False) -> None:
        end = time.monotonic() + seconds
        while self.proc.poll() is None and time.monotonic() < end and not until(self):
            kids = _descendants(self.proc.pid)
            self.kids.update(kids)
            self.ptys = {**_ptys([self.proc.pid, *kids]), **self.ptys}  # the first sight's time
            time.sleep(0.3)

    def finish(self, timeout: float = 240) -> tuple[int, str, dict | None]:
        self.watch(timeout)
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()
        self.reader.join(timeout=10)
        self.proc.stdout.close()
        path = self.out / "summary.json"
        return (
            self.proc.returncode,
            "".join(self.chunks),
            json.loads(path.read_text()) if path.exists() else None,
        )

    def assert_nothing_left(self) -> None:
        assert self.kids, "the bench started no process"
        assert _alive(self.kids) == [], {p: self.kids[p] for p in _alive(self.kids)}
        assert not [p for p, t in self.ptys.items() if _ctime_ns(p) == t], (
            self.ptys
        )  # a pty goes with its master


def _ctime_ns(path: str) -> int | None:
    """The node's creation time, None once it is gone."""
    try:
        return os.stat(path).st_ctime_ns
    except OSError:
        return None


def test_the_ideal_fleet_passes_the_lockstep_checks_in_real_time(tmp_path):
    b = Bench(["--fleet", str(ROOT / "examples" / "paper-ideal.toml"), "--speedup", "2", "--check"], tmp_path)
    code, out, s = b.finish()
    assert code in (0, 1), out[-3000:]
    assert s["runner"] == "realtime" and s["bench"]["spawned"] == ["A", "B", "C"]
    # the lockstep run's phase-end figures, within 0.1 m (docs/guide/bench.md: the 20 m
    # ring ends 0.966 m off in lockstep, so its 1.0 m check passes or fails by a few cm)
    for ph, lockstep in zip(s["phases"], (0.0155, 0.6011, 0.9661)):
        err = (
            ph["max_abs_radius_error_m_at_end"]
            if ph["rho_d"] > 0
            else ph["max_distance_from_centre_m_at_end"]
        )
        assert abs(err - lockstep) < 0.1, (ph["index"], err)
    assert (code == 0) == all(c["pass"] for c in s["checks"])
    # ideal avionics report the truth at the guidance rate, as the lockstep station has it
    assert s["link"]["achieved_guidance_rate_hz"] == pytest.approx(50.0, rel=0.05)
    assert s["link"]["report_age_at_use_s"]["all"]["p95_s"] < 0.1  # 50 Hz reports, not 5 Hz fixes (0.18 s)
    assert s["true_min_separation_m"] > 0.5  # lockstep: 0.638 m
    assert s["bench"]["exit_codes_of_children"] == {"firmware-model": 0}
    b.assert_nothing_left()


def test_the_radio_fleet_keeps_the_slotted_schedule_in_real_time(tmp_path):
    b = Bench(
        ["--fleet", str(ROOT / "examples" / "paper.toml"), "--speedup", "4", "--transport", "pty"], tmp_path
    )
    code, out, s = b.finish()
    assert code == 0, out[-3000:]
    bench, link = s["bench"], s["link"]
    assert bench["radio"] and bench["slotted"] and bench["transport"] == "pty"
    assert link["achieved_guidance_rate_hz"] == pytest.approx(1.0, rel=0.05)
    assert sum(v.get("failsafe_engaged", 0) for v in link["vehicles"].values()) == 0
    ch = link["radio"]["channel"]
    assert 0.5 < ch["utilisation_over_run"] < 0.8  # lockstep: 0.669
    for name, lat in bench["setpoint_latency_s"].items():
        assert 0.3 < lat < 0.8, (name, lat)  # lockstep: 0.475 s p50 (the 174 B burst at 4800 bps)
    # the truth side channel measured a separation, between two different vehicles
    assert s["true_min_separation_m"] > 0 and len(set(s["true_min_separation_pair"])) == 2
    assert b.ptys  # it flew over ptys ...
    b.assert_nothing_left()  # ... and none is left


def test_sigterm_ends_every_child_and_writes_the_summary(tmp_path):
    b = Bench(["--fleet", str(ROOT / "examples" / "paper.toml"), "--transport", "pty"], tmp_path)
    b.watch(120, until=lambda b: (b.out / "telemetry.tlog").exists())
    b.watch(3.0)
    names = {("firmware_model" in c) or ("link_emu" in c) for c in b.kids.values()}
    assert names == {True} and len(b.kids) == 2
    b.proc.send_signal(signal.SIGTERM)
    code, out, s = b.finish(60)
    assert code == 130, out[-3000:]
    assert s["bench"]["interrupted"] is True
    b.assert_nothing_left()


def test_a_killed_bench_leaves_no_child_flying(tmp_path):
    """SIGKILL gives the bench no chance to stop its children (their own process groups): each
    sees its stdin close and stops on its own (hil.cli.common.stop_on_stdin_eof)."""
    b = Bench(["--fleet", str(ROOT / "examples" / "paper-radio.toml")], tmp_path)
    b.watch(120, until=lambda b: (b.out / "telemetry.tlog").exists())
    b.watch(2.0)
    assert len(b.kids) == 2
    b.proc.kill()
    b.finish(10)
    end = time.monotonic() + 15
    while _alive(b.kids) and time.monotonic() < end:
        time.sleep(0.2)
    b.assert_nothing_left()


def test_a_child_that_dies_ends_the_run_with_its_last_words(tmp_path):
    b = Bench(["--fleet", str(ROOT / "examples" / "paper-radio.toml")], tmp_path)
    b.watch(120, until=lambda b: (b.out / "telemetry.tlog").exists())
    b.watch(2.0)
    fm = [p for p, c in b.kids.items() if "firmware_model" in c]
    assert len(fm) == 1
    os.kill(fm[0], signal.SIGKILL)
    code, out, s = b.finish(60)
    assert code == 4, out[-3000:]
    assert "firmware-model exited with code -9" in out
    assert "firmware-model" in s["bench"]["child_died"]
    b.assert_nothing_left()


def test_the_radio_bench_matches_lockstep_within_the_stated_bounds(tmp_path):
    """docs/guide/bench.md, "Real time against lockstep": the first phase of examples/paper-radio.toml (30 s,
    seed 1) on the bench at 4x and in lockstep: shape error and centroid offset at its end within
    0.1 m, no failsafe, no collision, setpoint latency within 0.1 s of lockstep's 0.475 s."""
    from hil.fleet import load_fleet
    from hil.lockstep.simulation import run_lockstep

    fleet = ROOT / "examples" / "paper-radio.toml"
    lock = run_lockstep(load_fleet(fleet, seed=1)).summary
    b = Bench(["--fleet", str(fleet), "--seed", "1", "--speedup", "4", "--duration", "31"], tmp_path)
    code, out, s = b.finish()
    assert code == 0, out[-3000:]
    assert s["position_view"] == "truth"
    ph, ref = s["phases"][0], lock["phases"][0]
    assert ph["complete"], ph
    assert abs(ph["shape_error_m_at_end"]["max"] - ref["shape_error_m_at_end"]["max"]) < 0.1, (ph, ref)
    assert abs(ph["centroid_offset_m_at_end"] - ref["centroid_offset_m_at_end"]) < 0.1, (ph, ref)
    assert sum(v.get("failsafe_engaged", 0) for v in s["link"]["vehicles"].values()) == 0
    assert s["link"]["radio"]["channel"]["collided_transmissions"] == 0
    for lat in s["bench"]["setpoint_latency_s"].values():
        assert abs(lat - 0.475) < 0.1
    b.assert_nothing_left()


def test_the_onboard_bench_matches_lockstep_within_the_stated_bounds(tmp_path):
    """docs/guide/bench.md, "Onboard guidance on the bench": examples/paper-radio-onboard.toml
    (seed 1, its whole schedule: three formation changes) on the bench at 4x and in lockstep.
    Each firmware-model vehicle flies the field itself from the neighbours' reports link-emu's
    mesh relays; the station only commands the formation. Bounds: shape error at every phase end
    within 0.15 m of lockstep's, centroid offset and true minimum separation within 0.1 m; every
    vehicle holds every change, none late, each acknowledged in the report slot lockstep's was
    or the next, and sent once (no retry); every neighbour report heard (within 2 of lockstep's
    count), none timed out; no failsafe, no collision."""
    from hil.fleet import load_fleet
    from hil.lockstep.simulation import run_lockstep

    fleet = ROOT / "examples" / "paper-radio-onboard.toml"
    lock = run_lockstep(load_fleet(fleet, seed=1)).summary
    b = Bench(["--fleet", str(fleet), "--seed", "1", "--speedup", "4"], tmp_path)
    code, out, s = b.finish()
    assert code == 0, out[-3000:]
    assert "every vehicle holds every change; 0 late" in out
    assert "A LIVE GUIDED" in out and "held 3/3" in out and "lat -s" not in out  # the status lines
    link, ref = s["link"], lock["link"]
    # the vehicles took the formation changes (a vehicle without onboard guidance refuses them)
    for name, counters in link["vehicles"].items():
        assert counters["unsupported_commands"] == 0, (name, counters)
        assert counters["failsafe_engaged"] == 0, (name, counters)
    form, ref_form = link["onboard"]["formation"], ref["onboard"]["formation"]
    assert form["unacknowledged"] == [] and form["late"] == 0, form
    for name, d in form["vehicles"].items():
        # A's slot opens as the burst that carries a part ends: its ACK makes that slot or the next
        for k, t in ref_form["vehicles"][name]["held_at_s"].items():
            assert -0.25 < d["held_at_s"][k] - t < 1.25, (name, k, d["held_at_s"][k], t)
        assert d["parts_sent"] == ref_form["vehicles"][name]["parts_sent"], (name, d)
    # each flew the field from its neighbours' overheard reports, as in lockstep
    for name, v in link["onboard"]["vehicles"].items():
        r = ref["onboard"]["vehicles"][name]
        assert v["changes_held"] == 3 and v["neighbour_dropouts"] == 0 and v["no_neighbours"] == 0, v
        assert abs(v["neighbour_reports"] - r["neighbour_reports"]) <= 2, (name, v, r)
        assert abs(v["updates"] - r["updates"]) <= 0.02 * r["updates"], (name, v, r)
    assert len(s["phases"]) == len(lock["phases"]) == 3
    for ph, rp in zip(s["phases"], lock["phases"]):
        assert ph["complete"], ph
        assert abs(ph["shape_error_m_at_end"]["max"] - rp["shape_error_m_at_end"]["max"]) < 0.15, (ph, rp)
        assert abs(ph["centroid_offset_m_at_end"] - rp["centroid_offset_m_at_end"]) < 0.1, (ph, rp)
    assert abs(s["true_min_separation_m"] - lock["true_min_separation_m"]) < 0.1
    assert s["true_min_separation_m"] > form["separation_alarm_m"]  # the safety distance
    assert link["radio"]["channel"]["collided_transmissions"] == 0
    b.assert_nothing_left()
