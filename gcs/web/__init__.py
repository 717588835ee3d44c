"""The live web view of a real-time run: ``gcs … --web [HOST:]PORT``.

- ``message.py``: the JSON the page draws from, built by the station at each guidance update
  (one ``update`` message), and the ``hello`` sent once when a page connects (the fleet, the
  schedule, the pattern of each phase); MAVLink messages in it are in mavlink2rest's form.
- ``server.py``: :class:`WebFeed`, an aiohttp server in its own thread and event loop, fed
  through a bounded drop-oldest queue, so that a slow page or a stalled socket never delays
  the guidance loop; it serves the page (``static/``: plain HTML and JavaScript modules, no
  build step, nothing loaded from elsewhere) and the WebSocket feeds. ``gcs replay``
  (``hil/replay.py``) serves a finished run through the same server and page.

The schema is documented in ``docs/guide/web-view.md``.
"""

from gcs.web.message import SCHEMA, hello_message, safety_distance_m, update_message
from gcs.web.server import WebError, WebFeed, parse_address

__all__ = [
    "SCHEMA",
    "WebError",
    "WebFeed",
    "hello_message",
    "parse_address",
    "safety_distance_m",
    "update_message",
]
