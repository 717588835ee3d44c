"""The live web view (``gcs --web``) in a real browser: Debian's Chromium, headless, driven by
Playwright's Python API against the system browser (no browser download of Playwright's own).

A real bench (the station, three emulated vehicles in a firmware-model process, MAVLink over
loopback UDP) serves the page; the test opens it, waits for the three vehicles in the DOM
table, and checks that the positions in it change at least 5 times a second, that the canvases
were drawn, and that the update-to-page latency (the page's receive time minus the station's
send stamp, one clock) is within the 150 ms target. It saves a screenshot
(``WEB_VIEW_SCREENSHOT=PATH`` to keep one, e.g. ``docs/web-view.png``).

Skipped, with the reason, when Playwright or a Chromium binary is missing (``make install``
and ``.ci/run`` install both).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import urllib.request
from contextlib import contextmanager
from pathlib import Path

import pytest

from tests.e2e.procs import Lines

pytestmark = [pytest.mark.e2e, pytest.mark.realtime]

GCS = [sys.executable, "-m", "hil.cli.gcs"]
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


def _chromium() -> str:
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        pytest.skip("Playwright's Python package is not installed (pip install playwright)")
    for path in ("/usr/bin/chromium", shutil.which("chromium") or "", shutil.which("chromium-browser") or ""):
        if path and os.access(path, os.X_OK):
            return path
    pytest.skip("no Chromium binary (apt-get install chromium; make install does it as root)")


@contextmanager
def _browser_page(pw, chromium: str, tmp_path: Path, url: str):
    """Headless Chromium (its own profile) and one page, with the list of every request the page
    made outside ``url`` (the page must load nothing from elsewhere)."""
    ctx = pw.chromium.launch_persistent_context(
        str(tmp_path / "profile"),
        executable_path=chromium,
        headless=True,
        args=CHROMIUM_ARGS,
        viewport={"width": 1600, "height": 1000},
    )
    try:
        page = ctx.new_page()
        blocked: list[str] = []
        page.on("request", lambda r: None if r.url.startswith(url) else blocked.append(r.url))
        yield page, blocked
    finally:
        ctx.close()


def _latest(url: str) -> dict | None:
    try:
        with urllib.request.urlopen(url + "api/latest", timeout=2) as r:
            return json.loads(r.read())
    except OSError:
        return None


# Over `ms` milliseconds, how often the first row's north cell changed (polled every 10 ms).
COUNT_CHANGES = """(ms) => new Promise((done) => {
  const cell = () => document.querySelector('#vehicles tbody tr td.north').textContent;
  let last = cell(), changes = 0;
  const t0 = performance.now();
  const id = setInterval(() => {
    const now = cell();
    if (now !== last) { changes += 1; last = now; }
    if (performance.now() - t0 >= ms) { clearInterval(id); done(changes); }
  }, 10);
})"""


def test_page_shows_the_bench_live(tmp_path):
    chromium = _chromium()
    from playwright.sync_api import sync_playwright

    proc = subprocess.Popen(
        GCS + ["--web", "127.0.0.1:0", "--duration", "60", "--no-figures", "--out", str(tmp_path / "out")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
    )
    lines = Lines(proc)
    try:
        deadline = time.monotonic() + 90
        url = None
        while url is None and time.monotonic() < deadline:
            for line in lines.first(len([x for x in lines.lines if x is not None]) + 1, 90):
                if line.startswith("web http://"):
                    url = line.split()[1]
        assert url is not None and url.startswith("http://127.0.0.1:"), "the bench printed no web URL"
        while time.monotonic() < deadline:  # until the station has flown a guidance update
            latest = _latest(url)
            if latest is not None and all(v["mode"] for v in latest["vehicles"]):
                break
            time.sleep(0.2)
        else:
            raise AssertionError("the station published no update with every vehicle's mode")

        with sync_playwright() as pw, _browser_page(pw, chromium, tmp_path, url) as (page, blocked):
            page.goto("about:blank")  # the browser and its renderer up: then the page is opened
            t0 = time.monotonic()
            page.goto(url)
            page.wait_for_function(
                "() => [...document.querySelectorAll('#vehicles tbody tr td.north')]"
                ".filter((td) => td.textContent.endsWith(' m')).length === 3",
                timeout=10_000,
            )
            shown_s = time.monotonic() - t0
            names = page.eval_on_selector_all("#vehicles tbody tr", "rows => rows.map(r => r.dataset.name)")
            assert names == ["A", "B", "C"]
            assert shown_s <= 2.0, f"the page showed the three vehicles {shown_s:.2f} s after opening"
            changes = page.evaluate(COUNT_CHANGES, 2000)
            assert changes / 2.0 >= 5.0, f"positions changed {changes} times in 2 s"
            stats = page.evaluate(
                "() => { const l = [...window.__web.latencies_ms].sort((a, b) => a - b);"
                " return {n: l.length, p50: l[Math.floor(l.length / 2)],"
                " p95: l[Math.floor(l.length * 0.95)], updates: window.__web.updates}; }"
            )
            assert stats["n"] > 50
            assert stats["p50"] <= 150.0, f"update-to-page latency {stats}"
            for row in page.eval_on_selector_all(
                "#vehicles tbody tr", "rows => rows.map(r => [...r.cells].map(c => c.textContent))"
            ):
                assert row[2] not in ("", "–") and row[3] in ("LIVE", "STALE", "UNKNOWN", "FAILSAFE")
            # the canvases hold a drawing (not one colour)
            drawn = page.evaluate(
                "() => ['plan', 'side', 'ground'].map((id) => { const c = document.getElementById(id);"
                " const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;"
                " let n = 0; for (let i = 3; i < d.length; i += 4) if (d[i]) n++; return n; })"
            )
            assert all(n > 500 for n in drawn), drawn
            shot = Path(os.environ.get("WEB_VIEW_SCREENSHOT") or tmp_path / "web-view.png")
            page.screenshot(path=str(shot))
            assert shot.stat().st_size > 10_000
            assert blocked == [], f"the page asked for something not served by the station: {blocked}"
            print(
                f"web view: three vehicles {shown_s:.2f} s after opening; {changes / 2.0:.1f} position "
                f"changes/s; latency p50 {stats['p50']:.1f} ms p95 {stats['p95']:.1f} ms"
            )
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        lines.all(10)
        proc.stderr.close()
        proc.stdout.close()


def _north_cells(page) -> list[str]:
    return page.eval_on_selector_all("#vehicles tbody tr td.north", "tds => tds.map(td => td.textContent)")


def test_the_replay_slider_moves_the_view(tmp_path):
    """``gcs replay`` of a short lockstep run made here, paused at its start: the page shows the
    replay's bar; moving the time slider seeks the replay, and the vehicles' table, the clock
    and the drawings move to that time; play runs it on."""
    chromium = _chromium()
    from playwright.sync_api import sync_playwright

    from tests.support.run_folder import lockstep_run_folder_cli

    run_dir = lockstep_run_folder_cli(tmp_path)
    proc = subprocess.Popen(
        GCS + ["replay", str(run_dir), "--web", "127.0.0.1:0", "--paused"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
    )
    lines = Lines(proc)
    try:
        first = lines.first(1, 60)
        assert first and first[0].startswith("web http://127.0.0.1:"), first
        url = first[0].split()[1]
        with sync_playwright() as pw, _browser_page(pw, chromium, tmp_path, url) as (page, blocked):
            page.goto(url)
            page.wait_for_function(
                "() => [...document.querySelectorAll('#vehicles tbody tr td.north')]"
                ".filter((td) => td.textContent.endsWith(' m')).length === 3",
                timeout=10_000,
            )
            assert page.is_visible("#replay-slider") and page.text_content("#replay-play") == "play"
            assert page.evaluate("() => window.__web.replay.t_s") == 0.0
            before = _north_cells(page)
            plan_before = page.evaluate("() => document.getElementById('plan').toDataURL()")
            page.locator("#replay-slider").fill("3")  # the slider moved to 3 s
            page.wait_for_function(
                "() => window.__web.replay && Math.abs(window.__web.replay.t_s - 3) < 1e-6",
                timeout=10_000,
            )
            page.wait_for_function(
                "() => document.querySelector('#clock').textContent.includes('station 3.00 s')",
                timeout=10_000,
            )
            latest = _latest(url)
            assert latest["station_s"] == 3.0 and latest["replay"]["paused"] is True
            want = [f"{v['ned_m'][0]:.1f} m" for v in latest["vehicles"]]
            page.wait_for_function(
                "(w) => JSON.stringify([...document.querySelectorAll('#vehicles tbody tr td.north')].map(td => td.textContent)) === JSON.stringify(w)",
                arg=want,
                timeout=10_000,
            )
            after = _north_cells(page)
            assert after == want and after != before
            assert "phase 1" in page.text_content("#clock")
            assert page.evaluate("() => document.getElementById('plan').toDataURL()") != plan_before
            page.click("#replay-play")  # play on from 3 s, into the 20 m ring at 4 s
            page.wait_for_function(
                "() => !window.__web.replay.paused && window.__web.replay.t_s > 4.8", timeout=10_000
            )
            assert page.text_content("#replay-play") == "pause"
            assert "phase 2" in page.text_content("#clock")
            shot = Path(os.environ.get("WEB_REPLAY_SCREENSHOT") or tmp_path / "web-replay.png")
            page.screenshot(path=str(shot))
            assert shot.stat().st_size > 10_000
            assert blocked == [], f"the page asked for something not served by the replay: {blocked}"
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        try:
            assert proc.wait(timeout=30) == 130
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            lines.all(10)
            proc.stderr.close()
            proc.stdout.close()
