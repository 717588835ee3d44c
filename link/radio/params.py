"""Parameters of the MU-2-429 radio modem model: one typed dataclass, every default sourced.

This module owns the numbers. ``confirmed`` means a datasheet, the paper or code that reads
the real part says so (see /work/shared/hardware.md); ``assumed`` means inferred from a sibling
part or a placeholder, so a better number is a one-line change here. Air rate and framing
overheads are parameters, so other radios can be modelled too (see :data:`PRESETS`: a SiK
3DR radio at 64 kbps, a generic 9600 bps modem).

Calibration of the framing overheads (assumed): the MU-4 manual gives about 75 ms for a 32-byte
packet at 4800 bps, i.e. an effective 3400 bps. With preamble 4 + sync 2 + header 4 + CRC 2 =
12 bytes of overhead and a 2 ms turnaround, (12 + 32) * 8 / 4800 + 0.002 = 75.3 ms.

Not reproduced (doubtful): the MU-4's "about 2300 bps with FEC". RS(255,247) adds only 8
parity bytes per 247-byte block (rate 0.97), so with ``fec=True`` the model's 32-byte packet
takes 88.7 ms (2890 bps). The MU-4 evidently codes more heavily; if that matters, raise
``fec_n - fec_k`` or ``header_bytes`` here.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields

from link.validate import Check

CHANNEL_0_HZ = 429.25e6  # confirmed: paper, 429.25-429.7375 MHz
CHANNEL_SPACING_HZ = 12.5e3  # derived: (429.7375 - 429.25) MHz / 39 = 12.5 kHz
N_CHANNELS = 40  # confirmed: paper


@dataclass(frozen=True)
class RadioParams:
    """One MU-2-429 modem and the air interface it shares. SI units throughout."""

    # --- air interface ------------------------------------------------------------------
    air_bps: float = 4800.0  # confirmed: paper / MU-2 datasheet, 2FSK 4800 bps over the air (fixed)
    channel: int = 0  # confirmed range 0..39 -> 429.25 + 0.0125 k MHz (paper); default assumed
    packet_max_bytes: int = 255  # confirmed: @DTnn carries at most 0xFF data bytes
    preamble_bytes: int = 4  # assumed: calibrated to the MU-4's ~75 ms per 32-byte packet
    sync_bytes: int = 2  # assumed (same calibration)
    header_bytes: int = 4  # assumed: length + group/equipment IDs (same calibration)
    crc_bytes: int = 2  # assumed: CRC-16 (same calibration)
    fec: bool = False  # confirmed option on the MU-2-R: Reed-Solomon RS(255,247); off assumed
    fec_n: int = 255  # confirmed: RS(255,247) code length (bytes)
    fec_k: int = 247  # confirmed: RS(255,247) data bytes per block; corrects (n-k)/2 = 4 bytes
    turnaround_s: float = 0.002  # assumed: TX->RX switch after each packet, deaf meanwhile
    carrier_sense_s: float = 0.005  # assumed: listen-before-talk window (ARIB STD-T67, unconfirmed)
    sense_delay_s: float = 0.002  # assumed: a carrier younger than this goes unseen -> collision
    backoff_slot_s: float = 0.010  # assumed: random backoff slot after a busy channel
    backoff_max_slots: int = 8  # assumed: backoff is uniform in 1..max slots (non-persistent CSMA)
    post_tx_backoff: bool = True  # assumed: a random backoff also follows the radio's own packet
    # when more is queued; without it two radios that collided stay in lock step and collide
    # again on every packet (a host re-issuing @DT after *DT=nn adds a similar random gap)
    tx_limit_s: float = 0.0  # assumed ARIB STD-T67 ~40 s burst limit; 0 = off (unconfirmed)
    tx_pause_s: float = 2.0  # assumed ARIB STD-T67 ~2 s pause after tx_limit_s (unconfirmed)

    # --- host side (UART) ---------------------------------------------------------------
    uart_baud: int = 19200  # confirmed: MU-2 family default (1200-57600 supported)
    uart_bits_per_byte: int = 10  # confirmed: 8N1 = start + 8 data + stop
    rtscts: bool = True  # confirmed the modem has RTS/CTS; assumed the host honours CTS
    modem_buffer_bytes: int = 1024  # assumed: host->air buffer inside the modem (not in datasheets)
    cts_off_free_bytes: int = 17  # assumed: CTS drops when at most this many bytes are free (SiK serial.c)
    cts_on_free_bytes: int = 34  # assumed: CTS returns when this many free again (SiK serial.c)
    host_queue_bytes: int = 4096  # assumed: host serial driver buffer (Linux UART_XMIT_SIZE, 1 page)
    uart_out_buffer_bytes: int = 1024  # assumed: air->host buffer inside the modem
    flush_gap_s: float = 0.005  # assumed: send what is buffered after this long with no new byte
    partial_flush_s: float = 0.050  # assumed: an incomplete MAVLink frame is sent raw after this
    frame_aware: bool = True  # confirmed for SiK in MAVLink mode; assumed for the MU-2 emulation

    # --- errors and link budget ---------------------------------------------------------
    ber: float = 0.0  # assumed: bit-error rate applied to every packet (0 = ideal channel)
    link_budget: bool = False  # add the distance-based bit errors below (free space)
    tx_power_dbm: float = 10.0  # confirmed: 10 mW (paper)
    antenna_gain_dbi: float = 0.0  # assumed: per end, quarter-wave whip
    extra_loss_db: float = 0.0  # assumed: cable/fade margin added to the free-space loss
    sensitivity_dbm: float = -113.0  # assumed: typical 429 MHz 2FSK receiver (not in hardware.md)
    ber_at_sensitivity: float = 1e-3  # assumed: the BER a sensitivity figure is quoted at
    noise_floor_dbm: float = -120.0  # assumed: reported as RADIO_STATUS.noise only
    nominal_range_m: float = 500.0  # assumed: distance used when radio positions are unknown

    # --- SiK-style status injection -----------------------------------------------------
    radio_status: bool = True  # inject RADIO_STATUS after each host HEARTBEAT (SiK tdm.c, confirmed)

    def __post_init__(self) -> None:
        check = Check(self, "RadioParams.")
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, bool) and isinstance(value, (int, float)):
                check.rule(math.isfinite(value), f"{f.name} must be a finite number, got {value!r}", f.name)
        check.positive(
            "air_bps",
            "uart_baud",
            "uart_bits_per_byte",
            "packet_max_bytes",
            "modem_buffer_bytes",
            "host_queue_bytes",
            "uart_out_buffer_bytes",
            "backoff_max_slots",
            "fec_n",
            "fec_k",
            "nominal_range_m",
            finite=False,
        )
        check.non_negative(
            "preamble_bytes",
            "sync_bytes",
            "header_bytes",
            "crc_bytes",
            "turnaround_s",
            "carrier_sense_s",
            "sense_delay_s",
            "backoff_slot_s",
            "tx_limit_s",
            "tx_pause_s",
            "flush_gap_s",
            "partial_flush_s",
            "cts_off_free_bytes",
            "cts_on_free_bytes",
            "extra_loss_db",
            finite=False,
        )
        check.rule(
            0 <= self.channel < N_CHANNELS,
            f"channel must be 0..{N_CHANNELS - 1}, got {self.channel}",
            "channel",
        )
        check.rule(
            self.packet_max_bytes <= 255,
            "packet_max_bytes must be <= 255 (the @DT length is one byte)",
            "packet_max_bytes",
        )
        check.rule(0 <= self.ber < 0.5, f"ber must be in [0, 0.5), got {self.ber!r}", "ber")
        check.rule(
            0 < self.ber_at_sensitivity < 0.5, "ber_at_sensitivity must be in (0, 0.5)", "ber_at_sensitivity"
        )
        check.rule(self.fec_k < self.fec_n, "fec_k must be < fec_n", "fec_k", "fec_n")
        check.rule(
            self.sense_delay_s <= self.carrier_sense_s,
            "sense_delay_s must not exceed carrier_sense_s",
            "sense_delay_s",
            "carrier_sense_s",
        )
        check.rule(
            self.cts_on_free_bytes >= self.cts_off_free_bytes,
            "cts_on_free_bytes must be >= cts_off_free_bytes",
            "cts_on_free_bytes",
            "cts_off_free_bytes",
        )
        check.rule(
            self.modem_buffer_bytes - self.cts_on_free_bytes >= self.packet_max_bytes,
            "modem_buffer_bytes must hold a full packet below the CTS thresholds "
            f"({self.modem_buffer_bytes} - {self.cts_on_free_bytes} < {self.packet_max_bytes})",
            "modem_buffer_bytes",
            "cts_on_free_bytes",
            "packet_max_bytes",
        )
        check.rule(
            not self.tx_limit_s or self.tx_limit_s >= self.max_air_time_s,
            "tx_limit_s must be 0 (off) or longer than one packet",
            "tx_limit_s",
        )

    # --- derived quantities -------------------------------------------------------------
    @property
    def frequency_hz(self) -> float:
        """Carrier frequency of ``channel``: 429.25 MHz + 12.5 kHz x channel."""
        return CHANNEL_0_HZ + CHANNEL_SPACING_HZ * self.channel

    @property
    def uart_byte_s(self) -> float:
        """Time one byte takes on the host UART (8N1: 10 bits)."""
        return self.uart_bits_per_byte / self.uart_baud

    @property
    def cts_off_level(self) -> int:
        """Modem buffer fill at which CTS is deasserted."""
        return self.modem_buffer_bytes - self.cts_off_free_bytes

    @property
    def cts_on_level(self) -> int:
        """Modem buffer fill at or below which CTS is asserted again."""
        return self.modem_buffer_bytes - self.cts_on_free_bytes

    def coded_bytes(self, n_bytes: int) -> int:
        """Bytes on air for ``n_bytes`` of header+payload+CRC, with RS parity when ``fec``."""
        if not self.fec or n_bytes == 0:
            return n_bytes
        return n_bytes + (self.fec_n - self.fec_k) * math.ceil(n_bytes / self.fec_k)

    def air_time_s(self, payload_bytes: int) -> float:
        """Carrier-on time of one packet: (preamble + sync + coded(header + payload + CRC)) x 8 / air_bps."""
        body = self.coded_bytes(self.header_bytes + payload_bytes + self.crc_bytes)
        return 8.0 * (self.preamble_bytes + self.sync_bytes + body) / self.air_bps

    @property
    def mean_backoff_s(self) -> float:
        """Mean of one random backoff: slot x (1 + max slots) / 2."""
        return self.backoff_slot_s * (1 + self.backoff_max_slots) / 2.0

    @property
    def max_air_time_s(self) -> float:
        return self.air_time_s(self.packet_max_bytes)

    def replace(self, **changes) -> RadioParams:
        """A copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)


def field_names() -> list[str]:
    return [f.name for f in fields(RadioParams)]


def params_from_mapping(
    values: dict, base: RadioParams | None = None, where: str = "radio parameters"
) -> RadioParams:
    """Build RadioParams from a mapping (a TOML table, CLI ``KEY=VALUE`` pairs).

    Raises ValueError naming ``where`` and the key for an unknown key or a bad value.
    """
    base = base or RadioParams()
    types = {f.name: f.type for f in fields(RadioParams)}
    changes = {}
    for key, value in values.items():
        if key not in types:
            raise ValueError(f"{where}: unknown radio parameter {key!r} (known: {', '.join(types)})")
        kind = types[key]
        try:
            if kind == "bool":
                if isinstance(value, str):
                    if value.lower() not in ("1", "0", "true", "false", "yes", "no", "on", "off"):
                        raise ValueError(value)
                    value = value.lower() in ("1", "true", "yes", "on")
                elif not isinstance(value, bool):
                    raise ValueError(value)
            elif kind == "int":
                if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                    raise ValueError(value)
                value = int(value)
            else:
                if isinstance(value, bool):
                    raise ValueError(value)
                value = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{where}: radio parameter {key!r} must be {kind}, got {value!r}") from None
        changes[key] = value
    try:
        return dataclasses.replace(base, **changes)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


PRESETS: dict[str, dict] = {
    # The paper's radio, defaults above.
    "mu2": {},
    # A 3DR/RFD SiK radio at its default air rate (64 kbps, 57600 baud UART; confirmed SiK
    # defaults), overheads assumed similar in bytes, shorter turnaround (assumed).
    "sik": {
        "air_bps": 64000.0,
        "uart_baud": 57600,
        "turnaround_s": 0.0005,
        "carrier_sense_s": 0.001,
        "sense_delay_s": 0.0005,
        "backoff_slot_s": 0.002,
    },
    # A generic 9600 bps narrowband modem (assumed), otherwise MU-2-like.
    "9600": {"air_bps": 9600.0},
}
