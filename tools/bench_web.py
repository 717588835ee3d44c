"""The live web view's two targets, measured on a real bench (``gcs --web``) in headless Chromium.

    python tools/bench_web.py [--duration 30] [--pairs 2] [--json]
    python tools/bench_web.py --vehicles 100 --rate-hz 10 --pairs 1   # the 100-vehicle target

1. **Update-to-page latency** (target <= 150 ms on loopback): the page's receive time
   (``Date.now()`` in its WebSocket handler) minus the station's ``wall_s`` stamp, taken when the
   station built the message at its guidance update. One machine, one clock. The first 3 s after
   the page opens are left out (its load).
2. **The station's guidance timing with the page open** (target: p99 loop lateness within 5 %
   of the same bench without ``--web``): ``summary.json`` link.lateness_s.p99_s of runs with and
   without the page, alternated in ``--pairs`` pairs so that the machine's load falls on both.

Each run is the default 3-vehicle bench at 50 Hz guidance for ``--duration`` seconds; with
``--vehicles N`` it is a fleet of N ideal vehicles on one ring at ``--rate-hz`` (the fleet of
``tools/bench_station.py``, no radio), for the target of at least 10 updates a second on the
page for 100 vehicles. Chromium
is Debian's (``/usr/bin/chromium``), driven by Playwright's Python API, as in
``tests/e2e/test_web_view.py``. ``--client ws`` watches with a plain WebSocket reader instead
(the server's own cost), ``--client ws-deflate`` with one that asks for permessage-deflate as
Chromium does; ``--browser-nice N`` runs the browser at a lower priority (``nice -n N``), and
``--rt-priority N`` passes ``gcs --rt-priority N`` (the guidance loop under SCHED_FIFO) to both
runs of each pair. Each run also reports the CPU the station's process, the vehicles' processes
and the browser used (psutil, sampled every 0.5 s), and the machine's load average.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.e2e.test_web_view import CHROMIUM_ARGS  # noqa: E402

GCS = [sys.executable, "-m", "hil.cli.gcs"]


def _q(values, q):
    v = sorted(values)
    return v[min(len(v) - 1, int(q * len(v)))] if v else None


class CpuSampler:
    """CPU seconds used by the station's process, its children (the vehicles) and the browser
    (this process's chromium children), sampled every ``every_s`` in a thread."""

    def __init__(self, pid: int, every_s: float = 0.5) -> None:
        import psutil

        self.psutil = psutil
        self.station = psutil.Process(pid)
        self.seen: dict[tuple[str, int], float] = {}
        self.load: list[float] = []
        self.t0 = time.monotonic()
        self.wall_s = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(every_s,), daemon=True)
        self._thread.start()

    def _cpu(self, who: str, p) -> None:
        try:
            t = p.cpu_times()
            self.seen[(who, p.pid)] = t.user + t.system
        except (self.psutil.NoSuchProcess, self.psutil.AccessDenied):
            pass

    def _run(self, every_s: float) -> None:
        me = self.psutil.Process()
        while not self._stop.is_set():
            self._cpu("station", self.station)
            try:
                for c in self.station.children(recursive=True):
                    self._cpu("vehicles", c)
            except self.psutil.NoSuchProcess:
                pass
            for c in me.children(recursive=True):
                try:
                    if "chrom" in c.name():
                        self._cpu("browser", c)
                except self.psutil.NoSuchProcess:
                    pass
            self.load.append(os.getloadavg()[0])
            self.wall_s = time.monotonic() - self.t0
            self._stop.wait(every_s)

    def stop(self) -> dict:
        self._stop.set()
        self._thread.join(5.0)
        out = {}
        for who in ("station", "vehicles", "browser"):
            cpu = sum(v for (w, _pid), v in self.seen.items() if w == who)
            out[f"{who}_cpu_pct"] = 100.0 * cpu / max(self.wall_s, 1e-9)
        out["load_avg"] = statistics.median(self.load) if self.load else float("nan")
        return out


def _ws_client(url: str, proc, compress: int = 0) -> dict:
    """A plain WebSocket reader in this process (no browser): the server's own cost; with
    ``compress`` (15) it asks for permessage-deflate, as Chromium does."""
    import asyncio

    import aiohttp

    async def read():
        lat = []
        async with aiohttp.ClientSession() as s, s.ws_connect(url + "ws", compress=compress) as ws:
            t_end = None
            async for m in ws:
                msg = json.loads(m.data)
                if msg["type"] != "update":
                    continue
                now = time.time()
                if t_end is None:
                    t_end = time.monotonic() + 3.0  # warm-up left out, as for the page
                    continue
                if time.monotonic() >= t_end:
                    lat.append((now - msg["wall_s"]) * 1e3)
                if proc.poll() is not None or len(lat) > 1900:
                    break
        return lat

    lat = asyncio.run(read())
    return {
        "page_shown_s": 0.0,
        "page_updates_hz": float("nan"),
        "latency_n": len(lat),
        "latency_p50_ms": _q(lat, 0.5),
        "latency_p95_ms": _q(lat, 0.95),
        "latency_p99_ms": _q(lat, 0.99),
        "latency_max_ms": max(lat) if lat else None,
    }


def run(
    duration_s: float,
    web: bool,
    out: Path,
    client: str = "chromium",
    browser_nice: int = 0,
    rt_priority: int | None = None,
    fleet: Path | None = None,
    n_vehicles: int = 3,
) -> dict:
    argv = GCS + ["--duration", str(duration_s), "--no-figures", "--force", "--out", str(out)]
    if fleet is not None:
        argv += ["--fleet", str(fleet)]
    if rt_priority is not None:
        argv += ["--rt-priority", str(rt_priority)]
    if web:
        argv += ["--web", "127.0.0.1:0"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
    page = {}
    sampler = CpuSampler(proc.pid)
    try:
        if web:
            url = None
            for line in proc.stdout:
                if line.startswith("web http://"):
                    url = line.split()[1]
                    break
            # read the rest: a station whose stdout pipe fills (one status line a second, 6 kB
            # of it at 100 vehicles) blocks in its write, and its run never ends
            threading.Thread(target=proc.stdout.read, daemon=True).start()
            if client == "chromium":
                page = _watch(url, proc, browser_nice, n_vehicles)
            else:
                page = _ws_client(url, proc, compress=15 if client == "ws-deflate" else 0)
        proc.wait(timeout=duration_s + 120) if web else proc.communicate(timeout=duration_s + 120)
    finally:
        cpu = sampler.stop()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    summary = json.loads((out / "summary.json").read_text())
    lateness = summary["link"]["lateness_s"]
    return {
        "web": web,
        "lateness_p99_ms": lateness["p99_s"] * 1e3,
        "lateness_p50_ms": lateness["p50_s"] * 1e3,
        "guidance_hz": summary["link"].get("achieved_guidance_rate_hz"),
        **cpu,
        **page,
    }


def _renice_browser(nice: int) -> None:
    """Lower the scheduling priority of this process's chromium children (``nice`` 1-19)."""
    import psutil

    for c in psutil.Process().children(recursive=True):
        try:
            if "chrom" in c.name():
                c.nice(nice)
        except psutil.NoSuchProcess:
            pass


def _watch(url: str, proc, browser_nice: int = 0, n_vehicles: int = 1) -> dict:
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as profile, sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            profile, executable_path="/usr/bin/chromium", headless=True, args=CHROMIUM_ARGS
        )
        try:
            page = ctx.new_page()
            t0 = time.monotonic()
            page.goto(url)
            if browser_nice:
                _renice_browser(browser_nice)  # after goto: the renderer of the page exists
            page.wait_for_function(  # every vehicle in the table
                f"() => document.querySelectorAll('#vehicles tbody tr').length >= {n_vehicles}",
                timeout=60_000,
            )
            shown_s = time.monotonic() - t0
            time.sleep(3.0)
            t1_ms = page.evaluate(
                "() => { window.__web.latencies_ms = []; window.__web.updates0 = window.__web.updates;"
                " return Date.now(); }"
            )
            while proc.poll() is None:
                got = page.evaluate(
                    "() => [window.__web.latencies_ms.length, window.__web.updates - window.__web.updates0]"
                )
                if got[0] > 1900:
                    break
                time.sleep(0.5)
            lat, n, last_ms = page.evaluate(
                "() => [window.__web.latencies_ms, window.__web.updates - window.__web.updates0,"
                " window.__web.last_ms]"
            )
            # over the window up to the last update the page got: the run's end (the station
            # stops updating, then exits) is not the page's rate
            rate = n / max(1e-9, (last_ms - t1_ms) / 1e3)
        finally:
            ctx.close()
    return {
        "page_shown_s": shown_s,
        "page_updates_hz": rate,
        "latency_n": len(lat),
        "latency_p50_ms": _q(lat, 0.5),
        "latency_p95_ms": _q(lat, 0.95),
        "latency_p99_ms": _q(lat, 0.99),
        "latency_max_ms": max(lat) if lat else None,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--pairs", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    ap.add_argument(
        "--client",
        choices=("chromium", "ws", "ws-deflate"),
        default="chromium",
        help="what watches: the page in headless Chromium, or a plain WebSocket reader (the "
        "server's cost alone), or one that asks for permessage-deflate as Chromium does",
    )
    ap.add_argument(
        "--browser-nice",
        type=int,
        default=0,
        metavar="N",
        help="run the browser at nice N (1-19), as `nice -n N chromium` would: the page's CPU "
        "then gives way to the station's loop",
    )
    ap.add_argument(
        "--rt-priority",
        type=int,
        default=None,
        metavar="N",
        help="pass --rt-priority N to every station (its guidance loop under SCHED_FIFO), with "
        "the page and without",
    )
    ap.add_argument("--vehicles", type=int, default=3, help="N > 3: a fleet of N ideal vehicles on one ring")
    ap.add_argument("--rate-hz", type=float, default=10.0, help="the guidance rate of the --vehicles fleet")
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-web-") as tmp:
        fleet = None
        if args.vehicles != 3:
            from tools.bench_station import fleet_text

            fleet = Path(tmp) / f"ring-{args.vehicles}.toml"
            fleet.write_text(fleet_text(args.vehicles, args.rate_hz)[0])
        for k in range(args.pairs):
            for web in (False, True) if k % 2 == 0 else (True, False):
                rows.append(
                    run(
                        args.duration,
                        web,
                        Path(tmp) / f"run{len(rows)}",
                        args.client,
                        args.browser_nice,
                        args.rt_priority,
                        fleet,
                        args.vehicles,
                    )
                )
    without = [r["lateness_p99_ms"] for r in rows if not r["web"]]
    with_ = [r["lateness_p99_ms"] for r in rows if r["web"]]
    doc = {
        "runs": rows,
        "lateness_p99_ms_without": statistics.median(without),
        "lateness_p99_ms_with": statistics.median(with_),
        "lateness_ratio": statistics.median(with_) / statistics.median(without),
        "latency_p95_ms": statistics.median(r["latency_p95_ms"] for r in rows if r["web"]),
        "latency_p50_ms": statistics.median(r["latency_p50_ms"] for r in rows if r["web"]),
        "browser_cpu_pct": statistics.median(r["browser_cpu_pct"] for r in rows if r["web"]),
        "station_cpu_pct_without": statistics.median(r["station_cpu_pct"] for r in rows if not r["web"]),
        "station_cpu_pct_with": statistics.median(r["station_cpu_pct"] for r in rows if r["web"]),
    }
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        for r in rows:
            extra = (
                f"; page shown {r['page_shown_s']:.2f} s, {r['page_updates_hz']:.1f} updates/s, latency "
                f"p50 {r['latency_p50_ms']:.1f} p95 {r['latency_p95_ms']:.1f} p99 {r['latency_p99_ms']:.1f} "
                f"max {r['latency_max_ms']:.1f} ms (n {r['latency_n']})"
                if r["web"]
                else ""
            )
            print(
                f"{'with page   ' if r['web'] else 'without web '} loop lateness p99 {r['lateness_p99_ms']:.3f} ms; "
                f"CPU station {r['station_cpu_pct']:.0f} %, vehicles {r['vehicles_cpu_pct']:.0f} %, browser "
                f"{r['browser_cpu_pct']:.0f} %, load {r['load_avg']:.1f}; guidance {r['guidance_hz'] or float('nan'):.2f} Hz{extra}"
            )
        print(
            f"p99 lateness: without {doc['lateness_p99_ms_without']:.3f} ms, with the page "
            f"{doc['lateness_p99_ms_with']:.3f} ms (ratio {doc['lateness_ratio']:.3f}); update-to-page latency "
            f"p50 {doc['latency_p50_ms']:.1f} ms, p95 {doc['latency_p95_ms']:.1f} ms; CPU: browser "
            f"{doc['browser_cpu_pct']:.0f} %, station {doc['station_cpu_pct_without']:.0f} -> "
            f"{doc['station_cpu_pct_with']:.0f} %"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
