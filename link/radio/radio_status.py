"""RADIO_STATUS (msg 109) frames a modem injects towards its own host, as SiK radios do.

SiK (ArduPilot/SiK ``tdm.c``: ``if (seen_mavlink ...) MAVLink_report()``) writes one status
frame to its host each time it has seen a HEARTBEAT from that host, from system 51 ('3')
component 68 ('D'), in the MAVLink version the host uses. Fields (common.xml): ``rssi`` and
``remrssi`` (SiK RSSI units, dBm ~= value / 1.9 - 127), ``txbuf`` (% of the modem buffer
free), ``noise``, ``remnoise``, ``rxerrors`` (receive errors), ``fixed`` (packets FEC fixed).
The frames never go on air. pymavlink is used as a pure codec.
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

RADIO_SYSID = 51  # confirmed: SiK '3'
RADIO_COMPID = 68  # confirmed: SiK 'D'


@dataclass(frozen=True)
class RadioStatus:
    rssi: int
    remrssi: int
    txbuf: int
    noise: int
    remnoise: int
    rxerrors: int
    fixed: int


class RadioStatusEncoder:
    """Encodes RADIO_STATUS frames with a running sequence number."""

    def __init__(self) -> None:
        self._mav = mavlink2.MAVLink(None, srcSystem=RADIO_SYSID, srcComponent=RADIO_COMPID)

    def encode(self, status: RadioStatus, mavlink_version: int = 2) -> bytes:
        msg = self._mav.radio_status_encode(
            min(255, max(0, status.rssi)),
            min(255, max(0, status.remrssi)),
            min(100, max(0, status.txbuf)),
            min(255, max(0, status.noise)),
            min(255, max(0, status.remnoise)),
            status.rxerrors & 0xFFFF,
            status.fixed & 0xFFFF,
        )
        return msg.pack(self._mav, force_mavlink1=(mavlink_version == 1))
