"""The live web view's server and messages (``gcs/web``, ``hil/web_view.py``), over real
sockets on loopback: the page and its modules are served, a page's WebSocket gets the
``hello`` and then the station's ``update`` messages, the MAVLink messages are in
mavlink2rest's form on its WebSocket and REST routes, and a stalled server never makes the
station's publish wait (the queue drops its oldest messages instead)."""

from __future__ import annotations

import asyncio
import json
import threading
import time
import urllib.error
import urllib.request

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from gcs.realtime_station import RealtimeParams, RealtimeStation, open_ports
from gcs.shape import shape_error
from gcs.web import WebError, WebFeed, hello_message, parse_address, update_message
from gcs.web.message import mavlink2rest
from hil.compose import station_config
from hil.fleet import load_fleet
from hil.web_view import start_web


@pytest.fixture
def station(tmp_path, repo_root):
    cfg = station_config(load_fleet(repo_root / "examples" / "paper-ideal.toml"))
    ports = open_ports(cfg, {v.name: "udpin:127.0.0.1:0" for v in cfg.vehicles})
    st = RealtimeStation(cfg, ports, RealtimeParams(status_every_s=0.0), tmp_path, stream=None)
    try:
        yield st
    finally:
        st.tlog.close()
        st.close()


def _step(station, t_s: float):
    rel = np.array([[6.0, 1.0, 0.0], [-3.0, 4.0, -0.5], [-2.0, -5.0, 0.5]])
    centre = station.station.centre_at(t_s)
    station.station.report_all(t_s, centre + rel, np.tile([12.5, 0.0, 0.0], (3, 1)))
    return station.station.guidance(t_s)


def _heartbeat(sysid: int = 2):
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    msg = mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_FIXED_WING,
        mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
        0x99,
        15,
        mavlink.MAV_STATE_ACTIVE,
        3,
    )
    return mav.decode(bytearray(msg.pack(mav)))


def _get(url: str) -> tuple[int, str, str]:
    try:
        with urllib.request.urlopen(url, timeout=5) as r:
            return r.status, r.headers.get("Content-Type", ""), r.read().decode()
    except urllib.error.HTTPError as exc:
        body = exc.read().decode()
        exc.close()
        return exc.code, "", body


async def _ws_messages(url: str, n: int, timeout_s: float = 10.0) -> list:
    import aiohttp

    out = []
    async with aiohttp.ClientSession() as s, s.ws_connect(url) as ws:
        while len(out) < n:
            m = await asyncio.wait_for(ws.receive(), timeout_s)
            out.append(json.loads(m.data))
    return out


def test_parse_address_is_loopback_unless_a_host_is_given():
    assert parse_address("8080") == ("127.0.0.1", 8080)
    assert parse_address("0.0.0.0:0") == ("0.0.0.0", 0)
    assert parse_address("[::1]:9000") == ("::1", 9000)
    for bad in ("x", "127.0.0.1:70000", "host:"):
        with pytest.raises(WebError):
            parse_address(bad)


def test_the_update_carries_what_the_station_flew(station):
    step = _step(station, 3.0)
    msg = update_message(station, step, 3.1, 7)
    assert msg["type"] == "update" and msg["seq"] == 7 and msg["phase"] == 0 and msg["t_form_s"] == 3.0
    assert msg["next_change"] == {"at_s": 10.0, "rho_d": 0.0, "in_s": 7.0}
    np.testing.assert_allclose([v["rel_ned_m"] for v in msg["vehicles"]], step.rel_pos_m)
    np.testing.assert_allclose([v["ned_m"] for v in msg["vehicles"]], step.rel_pos_m + step.centre_ned_m)
    want = shape_error(step.rel_pos_m, step.pattern, station.shape_targets[0])
    np.testing.assert_allclose([v["shape_err_m"] for v in msg["vehicles"]], want)
    np.testing.assert_allclose([v["rho_err_m"] for v in msg["vehicles"]], step.rho_m - 5.0)
    assert [v["name"] for v in msg["vehicles"]] == ["A", "B", "C"]
    assert [v["link"] for v in msg["vehicles"]] == ["UNKNOWN"] * 3
    extra = update_message(
        station, step, 3.1, 8, {"setpoint_latency_s": [0.01, None, 0.02], "link": {"collisions": 4}}
    )
    assert [v["setpoint_latency_s"] for v in extra["vehicles"]] == [0.01, None, 0.02]
    assert extra["link"]["collisions"] == 4 and extra["link"]["channel_utilisation"] is None
    # the last phase has no next change
    assert update_message(station, _step(station, 25.0), 25.0, 9)["next_change"] is None


def test_hello_describes_the_schedule_and_the_pattern(station):
    hello = hello_message(station.config)
    assert [p["rho_d"] for p in hello["phases"]] == [5.0, 0.0, 20.0]
    assert [p["start_s"] for p in hello["phases"]] == [0.0, 10.0, 20.0]
    assert hello["phases"][0]["T"] == [1.0, 0.0]
    np.testing.assert_allclose(hello["phases"][0]["R"], np.eye(3))
    assert hello["vehicles"] == [
        {"name": "A", "sysid": 1},
        {"name": "B", "sysid": 2},
        {"name": "C", "sysid": 3},
    ]
    assert hello["safety_m"] > 0


def test_mavlink_messages_in_mavlink2rest_form():
    got = mavlink2rest(_heartbeat(2))
    assert got["header"]["system_id"] == 2 and got["header"]["component_id"] == 1
    assert got["message"] == {
        "type": "HEARTBEAT",
        "mavtype": {"type": "MAV_TYPE_FIXED_WING"},
        "autopilot": {"type": "MAV_AUTOPILOT_ARDUPILOTMEGA"},
        "base_mode": {"bits": 0x99},
        "custom_mode": 15,
        "system_status": {"type": "MAV_STATE_ACTIVE"},
        "mavlink_version": 3,
    }


def test_the_page_and_its_feeds_over_real_sockets(station):
    feed = start_web(station, "127.0.0.1:0")
    try:
        base = feed.url
        status, ctype, html = _get(base)
        assert status == 200 and ctype.startswith("text/html") and "/static/app.js" in html
        assert "http" not in html.replace(base, "")  # nothing loaded from elsewhere
        for name in ("app.js", "views.js"):
            status, ctype, js = _get(base + "static/" + name)
            assert status == 200 and ctype.startswith("text/javascript")
            assert "http://" not in js and "https://" not in js
        assert _get(base + "static/..%2Fserver.py")[0] == 404
        assert _get(base + "api/latest")[0] == 404  # no update yet

        step = _step(station, 3.0)
        station._messages = [_heartbeat(1)]  # what the station received since the last update

        async def page_and_update():
            task = asyncio.ensure_future(_ws_messages(base + "ws", 2))
            mav = asyncio.ensure_future(_ws_messages(base + "v1/ws/mavlink?filter=HEART", 1))
            while len(feed.pages) < 1 or len(feed.mav_clients) < 1:
                await asyncio.sleep(0.01)
            for hook in station.update_hooks:
                hook(station, step, 3.0)
            return await task, await mav

        (hello, update), (heartbeat,) = asyncio.run(page_and_update())
        assert hello["type"] == "hello" and hello["fleet"] == "paper-ideal"
        assert update["type"] == "update" and update["seq"] == 1
        assert update["mavlink"] == [mavlink2rest(_heartbeat(1))]
        assert heartbeat == mavlink2rest(_heartbeat(1))
        status, _, body = _get(base + "api/latest")
        assert status == 200 and json.loads(body) == update
        status, _, body = _get(base + "v1/mavlink/vehicles/1/components/1/messages/HEARTBEAT")
        rest = json.loads(body)
        assert status == 200 and rest["message"]["mavtype"] == {"type": "MAV_TYPE_FIXED_WING"}
        assert rest["status"]["time"]["counter"] == 1
        assert _get(base + "v1/mavlink/vehicles/9/components/1/messages/HEARTBEAT")[0] == 404
    finally:
        feed.close()
    assert not any(t.name == "gcs-web" for t in threading.enumerate())


def test_a_stalled_server_never_makes_publish_wait(station):
    feed = WebFeed("127.0.0.1", 0, hello_message(station.config), queue_len=4).start()
    try:
        feed._loop.call_soon_threadsafe(time.sleep, 0.5)  # the server's loop is stuck for 0.5 s
        time.sleep(0.05)
        worst = 0.0
        for k in range(100):
            t0 = time.perf_counter()
            feed.publish({"type": "update", "seq": k, "mavlink": []})
            worst = max(worst, time.perf_counter() - t0)
        assert worst < 0.01  # it returned at once, every time
        assert feed.published == 100 and feed.dropped == 96  # the oldest went; the newest 4 are kept
        deadline = time.monotonic() + 5
        while feed.latest_text is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert json.loads(feed.latest_text)["seq"] == 99
    finally:
        feed.close()


def test_a_taken_port_is_one_line(station):
    feed = start_web(station, "127.0.0.1:0")
    try:
        with pytest.raises(WebError, match="cannot serve on 127.0.0.1"):
            WebFeed("127.0.0.1", feed.port, {}).start()
    finally:
        feed.close()


def test_the_page_rate_passes_a_jittery_50_hz_and_thins_a_faster_station(station):
    clock = [0.0]
    feed = start_web(station, "127.0.0.1:0", clock=lambda: clock[0])
    try:
        step = _step(station, 3.0)
        hook = station.update_hooks[0]
        sent = []
        feed.publish = lambda msg: sent.append(msg["seq"])
        jitter = [0.0, 0.019, 0.0395, 0.0601, 0.0799, 0.1]  # 50 Hz, +-1 ms
        for t in jitter:
            clock[0] = t
            hook(station, step, t)
        assert sent == [1, 2, 3, 4, 5, 6]
        sent.clear()
        for k in range(100):  # 100 Hz (--speedup 2): every other one
            clock[0] = 1.0 + k * 0.01
            hook(station, step, clock[0])
        assert len(sent) == 50
    finally:
        feed.close()
