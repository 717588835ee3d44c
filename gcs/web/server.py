"""The web view's server: :class:`WebFeed`, aiohttp in a thread and event loop of its own.

The station's loop calls :meth:`WebFeed.publish` once per guidance update with a plain dict
(``message.py``). That call never waits: the dict goes into a bounded deque that drops its
oldest entry when full (counted in ``dropped``), and the server's loop is woken through
``call_soon_threadsafe`` only when it is not already due to drain. The server's thread turns
each message into text once, and hands it to every page; each page has its own bounded
drop-oldest queue too, so a slow page skips updates instead of holding the others or the
station back.

Routes:

- ``GET /``: the page (``static/index.html``), ``GET /static/NAME``: its modules and style;
- ``GET /ws``: the page's feed, a ``hello`` then one ``update`` per guidance update; what the
  page sends on it goes to ``on_control`` when one is given (the replay's controls), else
  nowhere;
- ``GET /api/hello``, ``GET /api/latest``: the same as JSON documents (for scripts and tests);
- ``GET /v1/ws/mavlink[?filter=REGEX]``: mavlink2rest's WebSocket, one MAVLink message per
  text frame, ``{"header": ..., "message": ...}``, filtered by message name;
- ``GET /v1/mavlink/vehicles/{sysid}/components/{compid}/messages/{NAME}``: mavlink2rest's
  latest message, ``{"message": ..., "status": {"time": {"counter", "first_update",
  "last_update", "frequency"}}}``.

Nothing is served from elsewhere, and the page loads nothing from elsewhere: the field may have
no internet.
"""

from __future__ import annotations

import asyncio
import json
import math
import re
import threading
import time
from collections import deque
from datetime import UTC, datetime
from pathlib import Path

from link.validate import ParamError

STATIC = Path(__file__).parent / "static"
QUEUE_LEN = 16  # messages held for the server thread: 0.3 s at 50 Hz
PAGE_QUEUE_LEN = 4  # per page: a page that falls further behind skips to the newest
MAVLINK_QUEUE_LEN = 256  # per mavlink2rest client, MAVLink messages
CONTENT_TYPES = {".html": "text/html", ".js": "text/javascript", ".css": "text/css", ".png": "image/png"}


class WebError(ParamError):
    """A bad ``--web`` address, or one that cannot be served: the one line to print."""


def parse_address(text: str, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """``[HOST:]PORT`` -> (host, port); loopback unless a host is given; PORT 0: any free one."""
    host, sep, port = str(text).rpartition(":")
    if not sep:
        host = default_host
    host = host.strip("[]") or default_host
    try:
        p = int(port)
    except ValueError:
        raise WebError(f"argument --web: {text!r} is not [HOST:]PORT") from None
    if not 0 <= p <= 65535:
        raise WebError(f"argument --web: port {p} is not in 0..65535")
    return host, p


def _finite(value):
    """``value`` with every non-finite float as None (JSON has no NaN or infinity)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def _dumps(msg: dict) -> str:
    try:
        return json.dumps(msg, separators=(",", ":"), allow_nan=False)
    except ValueError:
        return json.dumps(_finite(msg), separators=(",", ":"), allow_nan=False)


class _Page:
    """One connected WebSocket client and its drop-oldest queue."""

    def __init__(self, ws, maxlen: int, pattern=None) -> None:
        self.ws = ws
        self.queue: deque = deque(maxlen=maxlen)
        self.event = asyncio.Event()
        self.pattern = pattern  # mavlink2rest clients: a compiled message-name filter
        self.dropped = 0

    def put(self, text: str) -> None:
        if len(self.queue) == self.queue.maxlen:
            self.dropped += 1
        self.queue.append(text)
        self.event.set()


class WebFeed:
    """Serve the page and its feeds on ``host:port`` until :meth:`close`.

    Parameters
    ----------
    host, port : str, int
        Where to listen (port 0: any free port; :attr:`port` is the one bound).
    hello : dict
        The ``hello`` message (``message.hello_message``).
    on_control : callable, optional
        Called in the server's thread with each JSON object a page sends on ``/ws`` (the
        replay's seek, pause, play and speed, ``hil/replay.py``). Without it the feed is
        read-only: what a page sends is read and dropped.
    """

    def __init__(
        self, host: str, port: int, hello: dict, queue_len: int = QUEUE_LEN, on_control=None
    ) -> None:
        self.host, self.port = host, int(port)
        self.hello = hello
        self.on_control = on_control
        self.hello_text = json.dumps(hello)
        self._queue: deque = deque(maxlen=queue_len)
        self._lock = threading.Lock()
        self._wake_due = False
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._stopping: asyncio.Event | None = None
        self.pages: set[_Page] = set()
        self.mav_clients: set[_Page] = set()
        self.latest_text: str | None = None
        self.latest_mav: dict[tuple[int, int, str], dict] = {}
        self.published = 0
        self.dropped = 0  # messages the server thread never took (the station was faster)
        self.sent = 0  # update texts handed to pages

    # -- the station's side (any thread) ----------------------------------------------------------
    def publish(self, msg: dict) -> None:
        """Queue one message for the pages; never blocks on the network or the pages."""
        loop = self._loop
        if loop is None:
            return
        with self._lock:
            if len(self._queue) == self._queue.maxlen:
                self.dropped += 1
            self._queue.append(msg)
            self.published += 1
            wake = not self._wake_due
            self._wake_due = True
        if wake:
            try:
                loop.call_soon_threadsafe(self._drain)
            except RuntimeError:  # the loop has closed: the run is ending
                pass

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    def start(self) -> WebFeed:
        """Bind and serve in a daemon thread; returns when listening (raises WebError if not)."""
        self._thread = threading.Thread(target=self._run, name="gcs-web", daemon=True)
        self._thread.start()
        self._ready.wait(10.0)
        if self._error is not None:
            self._thread.join(5.0)
            raise WebError(f"argument --web: cannot serve on {self.host}:{self.port}: {self._error}")
        if not self._ready.is_set():
            raise WebError(f"argument --web: the server did not start on {self.host}:{self.port}")
        return self

    def close(self) -> None:
        """Close every page and stop the server's thread."""
        loop, self._loop = self._loop, None
        if loop is not None and self._stopping is not None:
            try:
                loop.call_soon_threadsafe(self._stopping.set)
            except RuntimeError:
                pass
        if self._thread is not None:
            self._thread.join(10.0)
            self._thread = None

    def __enter__(self) -> WebFeed:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def stats(self) -> dict:
        return {
            "url": self.url,
            "published": self.published,
            "dropped": self.dropped,
            "sent": self.sent,
            "pages": len(self.pages),
            "page_dropped": sum(p.dropped for p in self.pages),
        }

    # -- the server's thread ----------------------------------------------------------------------
    def _run(self) -> None:
        loop = asyncio.new_event_loop()
        asyncio.set_event_loop(loop)
        try:
            loop.run_until_complete(self._serve(loop))
        except BaseException as exc:  # noqa: BLE001 - reported to start(), which raises it
            self._error = exc
            self._ready.set()
        finally:
            loop.close()

    async def _serve(self, loop) -> None:
        from aiohttp import web

        app = web.Application()
        app.router.add_get("/", self._index)
        app.router.add_get("/static/{name}", self._static)
        app.router.add_get("/ws", self._ws)
        app.router.add_get("/api/hello", self._api_hello)
        app.router.add_get("/api/latest", self._api_latest)
        app.router.add_get("/v1/ws/mavlink", self._ws_mavlink)
        app.router.add_get(
            "/v1/mavlink/vehicles/{sysid}/components/{compid}/messages/{name}", self._api_mavlink
        )
        runner = web.AppRunner(app, access_log=None, handle_signals=False)
        await runner.setup()
        site = web.TCPSite(runner, self.host, self.port, reuse_address=True)
        try:
            await site.start()
        except BaseException:
            await runner.cleanup()
            raise
        sockets = site._server.sockets if site._server is not None else []  # noqa: SLF001
        if sockets:
            self.port = sockets[0].getsockname()[1]
        self._stopping = asyncio.Event()
        self._loop = loop
        self._ready.set()
        try:
            await self._stopping.wait()
        finally:
            for page in list(self.pages) + list(self.mav_clients):
                await page.ws.close()
            await runner.cleanup()

    def _drain(self) -> None:
        from gcs.web.message import mavlink2rest

        with self._lock:
            msgs = list(self._queue)
            self._queue.clear()
            self._wake_due = False
        for msg in msgs:
            mav = [mavlink2rest(m) for m in msg.get("mavlink", ())]
            msg["mavlink"] = mav
            text = _dumps(msg)
            self.latest_text = text
            for page in self.pages:
                page.put(text)
                self.sent += 1
            now = time.time()
            for item in mav:
                self._keep_mavlink(item, now)
                if self.mav_clients:
                    mtext = _dumps(item)
                    for c in self.mav_clients:
                        if c.pattern is None or c.pattern.search(item["message"]["type"]):
                            c.put(mtext)

    def _keep_mavlink(self, item: dict, now: float) -> None:
        h = item["header"]
        key = (h["system_id"], h["component_id"], item["message"]["type"])
        old = self.latest_mav.get(key)
        stamp = datetime.fromtimestamp(now, UTC).isoformat()
        if old is None:
            self.latest_mav[key] = {"message": item["message"], "count": 1, "first": now, "first_iso": stamp}
            old = self.latest_mav[key]
        else:
            old["message"] = item["message"]
            old["count"] += 1
        old["last"], old["last_iso"] = now, stamp

    async def _send_loop(self, page: _Page) -> None:
        while not page.ws.closed:
            await page.event.wait()
            page.event.clear()
            while page.queue and not page.ws.closed:
                await page.ws.send_str(page.queue.popleft())

    async def _client(self, request, pages: set, maxlen: int, first: str | None, pattern=None):
        from aiohttp import WSMsgType, web

        ws = web.WebSocketResponse(heartbeat=10.0, max_msg_size=4096)
        await ws.prepare(request)
        page = _Page(ws, maxlen, pattern)
        if first is not None:
            await ws.send_str(first)
        pages.add(page)
        sender = asyncio.ensure_future(self._send_loop(page))
        try:
            async for m in ws:  # live, the page sends nothing the station acts on: read-only
                if m.type == WSMsgType.ERROR:
                    break
                if m.type == WSMsgType.TEXT and self.on_control is not None and pages is self.pages:
                    self._control(m.data)
        finally:
            pages.discard(page)
            sender.cancel()
            try:
                await sender
            except (asyncio.CancelledError, ConnectionError):
                pass
        return ws

    def _control(self, text: str) -> None:
        try:
            msg = json.loads(text)
        except ValueError:
            return
        if isinstance(msg, dict):
            self.on_control(msg)

    async def _ws(self, request):
        return await self._client(request, self.pages, PAGE_QUEUE_LEN, self.hello_text)

    async def _ws_mavlink(self, request):
        from aiohttp import web

        flt = request.query.get("filter")
        try:
            pattern = re.compile(flt) if flt else None
        except re.error as exc:
            raise web.HTTPBadRequest(text=f"filter: {exc}") from None
        return await self._client(request, self.mav_clients, MAVLINK_QUEUE_LEN, None, pattern)

    async def _index(self, request):
        return self._file("index.html")

    async def _static(self, request):
        from aiohttp import web

        name = request.match_info["name"]
        if "/" in name or name.startswith(".") or not (STATIC / name).is_file():
            raise web.HTTPNotFound()
        return self._file(name)

    @staticmethod
    def _file(name: str):
        from aiohttp import web

        path = STATIC / name
        return web.Response(
            body=path.read_bytes(),
            content_type=CONTENT_TYPES.get(path.suffix, "application/octet-stream"),
            headers={"Cache-Control": "no-cache"},
        )

    async def _api_hello(self, request):
        from aiohttp import web

        return web.Response(text=self.hello_text, content_type="application/json")

    async def _api_latest(self, request):
        from aiohttp import web

        if self.latest_text is None:
            raise web.HTTPNotFound(text="no guidance update yet")
        return web.Response(text=self.latest_text, content_type="application/json")

    async def _api_mavlink(self, request):
        from aiohttp import web

        try:
            key = (int(request.match_info["sysid"]), int(request.match_info["compid"]))
        except ValueError:
            raise web.HTTPBadRequest(text="sysid and compid are numbers") from None
        got = self.latest_mav.get((*key, request.match_info["name"].upper()))
        if got is None:
            raise web.HTTPNotFound(text="no such message received")
        span = got["last"] - got["first"]
        return web.json_response(
            {
                "message": got["message"],
                "status": {
                    "time": {
                        "counter": got["count"],
                        "first_update": got["first_iso"],
                        "last_update": got["last_iso"],
                        "frequency": (got["count"] - 1) / span if span > 0 else 0.0,
                    }
                },
            }
        )
