"""The live web view attached to a real-time station (``gcs … --web [HOST:]PORT``).

:func:`start_web` opens the server (``gcs/web/server.py``, its own thread and event loop) and
registers one hook on the station's guidance updates: it builds the ``update`` message
(``gcs/web/message.py``) and publishes it, at most :data:`MAX_PAGE_RATE_HZ` wall-clock times a
second (a station flown faster than real time would otherwise outrun every display). The
bench adds its own figures through ``extra`` (``hil/bench/view.py``: setpoint latency, the
channel, the separation it saw, its alarm lines).
"""

from __future__ import annotations

import time

MAX_PAGE_RATE_HZ = 50.0  # updates sent to the pages per wall second, at most


def start_web(
    station, address: str, duration_s: float | None = None, extra=None, safety_m=None, clock=time.monotonic
):
    """Serve the page for ``station`` (a ``gcs.realtime_station.RealtimeStation``) on
    ``address`` (``[HOST:]PORT``, loopback by default); returns the started ``WebFeed``
    (close it after the run). Raises ``gcs.web.WebError`` when the address is bad or taken."""
    from gcs.web import WebFeed, hello_message, parse_address, update_message

    host, port = parse_address(address)
    hello = hello_message(station.config, duration_s=duration_s, safety_m=safety_m)
    feed = WebFeed(host, port, hello).start()
    station.keep_messages = True
    # an update closer than 3/4 of a period to the last one sent is skipped: a 50 Hz station's
    # jitter passes, a faster one (--speedup) is thinned to MAX_PAGE_RATE_HZ
    min_gap_s = 0.75 / MAX_PAGE_RATE_HZ
    state = {"seq": 0, "last": -1.0}

    def hook(st, step, now_s: float) -> None:
        wall = clock()
        if wall - state["last"] < min_gap_s:
            return
        state["last"] = wall
        state["seq"] += 1
        feed.publish(update_message(st, step, now_s, state["seq"], extra() if extra is not None else None))

    station.update_hooks.append(hook)
    return feed
