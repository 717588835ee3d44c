"""Adaptive flow control on the ground radio's RADIO_STATUS ``txbuf``, as ArduPilot does it.

A SiK-style modem tells its own host how full its transmit buffer is: RADIO_STATUS ``txbuf``,
the percentage of the buffer free (``link/radio/radio_status.py``; the emulated MU-2 injects one
after each HEARTBEAT its host writes). ArduPilot turns it into a slowdown of every stream it
sends (``GCS_MAVLINK::handle_radio_status``, libraries/GCS_MAVLink/GCS_Common.cpp), and this is
that rule, applied by the ground station to its setpoint stream, so that a station commanding
faster than the link carries holds its setpoints back instead of overflowing the ground radio's
host buffer (where they would be lost or reach the vehicles truncated):

=============  ====================================  ================================
``txbuf``      and                                    slowdown
=============  ====================================  ================================
< 20 %         slowdown < 2 s                         + 60 ms ("very low on space")
< 50 %         slowdown < 2 s                         + 20 ms
> 95 %         slowdown > 200 ms                      - 40 ms ("plenty of space")
> 90 %         slowdown > 0                           - 20 ms (to no less than 0)
=============  ====================================  ================================

The slowdown is added to the stream's interval: with the guidance period P, a setpoint burst
goes out only when P + slowdown has passed since the last one (:meth:`StreamSlowdown.due`);
the updates in between are computed and not sent. Heartbeats and mode commands are not held
back. Sans-IO: time comes in as ``now_s``.
"""

from __future__ import annotations

from dataclasses import dataclass

# ArduPilot's constants (GCS_Common.cpp, handle_radio_status)
SLOWDOWN_MAX_S = 2.0
VERY_LOW_TXBUF = 20
LOW_TXBUF = 50
GOOD_TXBUF = 90
PLENTY_TXBUF = 95
STEP_VERY_LOW_S = 0.060
STEP_LOW_S = 0.020
STEP_PLENTY_S = 0.040
STEP_GOOD_S = 0.020
FAST_FLOOR_S = 0.200
_EPS_S = 1e-9


@dataclass
class StreamSlowdown:
    """The slowdown of the setpoint stream, from the RADIO_STATUS frames heard."""

    slowdown_s: float = 0.0
    max_slowdown_s: float = 0.0
    reports: int = 0  # RADIO_STATUS frames taken into account
    low_reports: int = 0  # ... with txbuf < 50 %
    held_back: int = 0  # setpoint bursts not sent because of the slowdown
    last_sent_s: float | None = None

    def on_txbuf(self, txbuf: int) -> None:
        """One RADIO_STATUS: ``txbuf`` is the percentage of the modem's buffer free."""
        self.reports += 1
        s = self.slowdown_s
        if txbuf < VERY_LOW_TXBUF and s < SLOWDOWN_MAX_S:
            s += STEP_VERY_LOW_S
        elif txbuf < LOW_TXBUF and s < SLOWDOWN_MAX_S:
            s += STEP_LOW_S
        elif txbuf > PLENTY_TXBUF and s > FAST_FLOOR_S:
            s -= STEP_PLENTY_S
        elif txbuf > GOOD_TXBUF and s != 0.0:
            s = max(0.0, s - STEP_GOOD_S)
        if txbuf < LOW_TXBUF:
            self.low_reports += 1
        self.slowdown_s = round(s, 6)  # whole milliseconds, as ArduPilot's uint16 counter
        self.max_slowdown_s = max(self.max_slowdown_s, self.slowdown_s)

    def due(self, now_s: float, period_s: float, gap_max_s: float = float("inf")) -> bool:
        """Whether a burst of the stream of period ``period_s`` may go at ``now_s``; if so, it is
        counted as sent. Without a slowdown every burst is due; with one, a burst is held back
        unless holding it would leave a gap longer than ``gap_max_s`` until the next (the
        vehicles' command-loss timeout, less a margin: the back-off never trips a failsafe)."""
        last = self.last_sent_s
        if (
            self.slowdown_s > 0.0
            and last is not None
            and now_s + _EPS_S < last + period_s + self.slowdown_s
            and now_s + period_s - last <= gap_max_s + _EPS_S
        ):
            self.held_back += 1
            return False
        self.last_sent_s = now_s
        return True

    def summary(self) -> dict:
        return {
            "slowdown_s": self.slowdown_s,
            "max_slowdown_s": self.max_slowdown_s,
            "radio_status_reports": self.reports,
            "low_txbuf_reports": self.low_reports,
            "setpoint_bursts_held_back": self.held_back,
        }
