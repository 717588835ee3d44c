"""The bench's reports from its side channels: the truth's alarms, link-emu's statistics.

``read_truth`` feeds the truth side channel to the separation monitor and raises an alarm for a
separation below the safety distance, a foreign datagram or an implausible time
(``truth_monitor.py``); ``drain_radio_stats`` reads link-emu's statistics lines, and
``radio_alarms`` raises one for the datagrams its ports dropped from foreign senders
(``link/relay.py``); ``collect`` takes the children's final words. The alarms go to the
session's ``AlarmLog`` (``alarms.py``).
"""

from __future__ import annotations

import json
import queue

from hil.bench.children import Children
from hil.bench.truth_monitor import SeparationMonitor


def read_truth(session, truth, monitor: SeparationMonitor, now: float) -> None:
    for _ in range(64):
        data = truth.read(0.0)
        if not data:
            break
        was = (monitor.alarms, monitor.foreign_datagrams, monitor.time_jumps)
        monitor.feed(data, now, truth.last_source)
        if monitor.alarms > was[0]:
            t, sep = monitor.last_alarm
            session.alarms.alarm(
                "separation",
                t,
                f"[{t:7.2f} s] ALARM separation {sep:.2f} m below the safety distance "
                f"{monitor.safety_m:.2f} m",
            )
        if monitor.foreign_datagrams > was[1]:
            src = truth.last_source
            session.alarms.alarm(
                "truth-foreign",
                now,
                f"[{now:7.2f} s] ALARM truth channel: a datagram from {src[0]}:{src[1]} dropped "
                f"(bound to {monitor.sender.source[0]}:{monitor.sender.source[1]})"
                if monitor.sender.source is not None and isinstance(src, tuple)
                else f"[{now:7.2f} s] ALARM truth channel: a datagram before the firmware-model's dropped",
            )
        if monitor.time_jumps > was[2]:
            session.alarms.alarm(
                "truth-time",
                now,
                f"[{now:7.2f} s] ALARM truth channel: a frame with an implausible time_boot_ms refused",
            )


def drain_radio_stats(session, kids: Children) -> None:
    for c in kids.all:
        if c.name != "link-emu":
            continue
        while True:  # its statistics are JSON lines on stdout, after the endpoint line
            try:
                line = c.stdout.get_nowait()
            except queue.Empty:
                break
            if line is None:
                break
            try:
                doc = json.loads(line)
            except ValueError:
                continue
            if "stats" in doc:
                session.radio_stats = doc["stats"]
                radio_alarms(session, doc["stats"])
            elif "final" in doc:
                session.radio_final = doc
                radio_alarms(session, doc["final"])


def radio_alarms(session, stats: dict) -> None:
    """An alarm for each datagram link-emu dropped from a foreign sender since its last
    statistics (``link/relay.py``: every port is bound to its one peer)."""
    foreign = stats.get("relay", {}).get("foreign_datagrams", {})
    now = session.station.now_s if session.station is not None else 0.0
    for port, n in sorted(foreign.items()):
        new = int(n) - session.radio_foreign.get(port, 0)
        if new > 0 and session.alarms is not None:
            session.radio_foreign[port] = int(n)
            session.alarms.alarm(
                "radio-foreign",
                now,
                f"[{now:7.2f} s] ALARM link-emu port {port}: {new} datagram(s) from a foreign sender dropped",
                count=new,
            )


def collect(session, kids: Children) -> None:
    """The children's final words: link-emu's final statistics, firmware-model's summary."""
    drain_radio_stats(session, kids)
    for c in kids.all:
        if c.name != "firmware-model":
            continue
        for line in list(c.stderr_tail):
            if line.startswith("firmware-model: summary "):
                try:
                    session.firmware_summary = json.loads(line[len("firmware-model: summary ") :])
                except ValueError:
                    pass
