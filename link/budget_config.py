"""The link budget's inputs: MAVLink wire sizes and :class:`BudgetConfig`, the fleet's ``[link]`` keys.

Part of the bandwidth/latency budget of the paper's link: 429 MHz MU-2 radios, 4800 bps 2FSK, half duplex, one channel for the fleet (``link/budget.py`` holds the traffic model and
re-exports these names). Wire sizes: MAVLink 1 = 8 + payload; MAVLink 2 = 12 + payload with
extension fields truncated as zeros (``mavlink_extensions`` counts them), + 13 when signed;
sizes come from pymavlink's dialects, so a message of the installed ``common.xml`` is priced
without a table here.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from pymavlink.dialects.v10 import common as mavlink1
from pymavlink.dialects.v20 import common as mavlink2

from link.radio.params import RadioParams
from link.validate import Check, ParamError, is_number

GUIDANCE = "guidance"
V1_OVERHEAD, V2_OVERHEAD, SIGNATURE = 8, 12, 13
# Extension bytes newer common.xml defines that an older installed pymavlink may lack.
KNOWN_EXTENSION_BYTES = {"SET_ATTITUDE_TARGET": 12}  # thrust_body[3] (hardware.md)
DEFAULT_UPLINK = {"SET_ATTITUDE_TARGET": GUIDANCE}
DEFAULT_DOWNLINK = {"GLOBAL_POSITION_INT": GUIDANCE, "HEARTBEAT": 1.0}
DEFAULT_GROUND = {"HEARTBEAT": 1.0}


class BudgetError(ParamError):
    """Bad budget input; the message names the key (``field``: the BudgetConfig field)."""


def message_class(dialect, name: str):
    return getattr(dialect, f"MAVLink_{name.lower()}_message", None)


def frame_bytes(name: str, mavlink_version: int = 2, signing: bool = False, extensions: bool = False) -> int:
    """Wire size of one frame of message ``name`` (see the module docstring for the rules)."""
    cls2 = message_class(mavlink2, name)
    if cls2 is None:
        raise BudgetError(f"unknown MAVLink message {name!r}")
    cls1 = message_class(mavlink1, name)
    base = cls1.unpacker.size if cls1 is not None else cls2.unpacker.size
    if mavlink_version == 1:
        if cls1 is None:
            raise BudgetError(f"message {name!r} does not exist in MAVLink 1")
        if signing:
            raise BudgetError("signing: MAVLink 1 frames cannot be signed", "signing")
        return V1_OVERHEAD + base
    if mavlink_version != 2:
        raise BudgetError(f"mavlink_version: must be 1 or 2, got {mavlink_version!r}", "mavlink_version")
    ext = max(cls2.unpacker.size - base, KNOWN_EXTENSION_BYTES.get(name.upper(), 0))
    return V2_OVERHEAD + base + (ext if extensions else 0) + (SIGNATURE if signing else 0)


@dataclass
class BudgetConfig:
    """Inputs of the budget (the fleet's ``[link]`` keys, documented in hil/fleet/)."""

    n_vehicles: int = 3
    guidance_rate_hz: float = 1.0
    mavlink_version: int = 2
    signing: bool = False
    mavlink_extensions: bool = False
    max_utilisation: float = 0.8  # assumed design limit: headroom for retries, jitter, collisions
    uplink: dict = field(default_factory=lambda: dict(DEFAULT_UPLINK))
    downlink: dict = field(default_factory=lambda: dict(DEFAULT_DOWNLINK))
    ground: dict = field(default_factory=lambda: dict(DEFAULT_GROUND))
    radio: RadioParams = field(default_factory=RadioParams)
    # onboard guidance ([guidance] where = "onboard"): the vehicles fly the field, so the
    # "guidance" rate is their report rate (the reports are what the loop closes on) and the
    # uplink carries no setpoints; the report names it so
    onboard: bool = False

    def __post_init__(self) -> None:
        check = Check(self, error=BudgetError)
        check.integer("n_vehicles", ge=1)
        check.number("guidance_rate_hz", gt=0, label="guidance_rate_hz:")
        check.number("max_utilisation", gt=0, le=1, label="max_utilisation:")
        for key in ("uplink", "downlink", "ground"):
            table = getattr(self, key)
            check.rule(isinstance(table, dict), f"{key}: must be a table of message = rate_hz", key)
            for name, rate in table.items():
                check.rule(
                    rate == GUIDANCE or (is_number(rate) and rate > 0),
                    f'{key}.{name}: rate must be > 0 Hz or "guidance", got {rate!r}',
                    key,
                )
                try:
                    frame_bytes(name, self.mavlink_version, self.signing, self.mavlink_extensions)
                except BudgetError as exc:
                    if exc.field is not None:  # mavlink_version, signing: the setting, not the table
                        raise
                    check.fail(f"{key}.{name}: {exc}", key)

    @classmethod
    def from_table(
        cls,
        budget: dict,
        radio: RadioParams,
        n_vehicles: int,
        where: str = "[link]",
        base: BudgetConfig | None = None,
    ) -> BudgetConfig:
        """The budget of ``budget``'s keys (over ``base``'s values, else the defaults); a
        refusal is a BudgetError whose message starts with ``where``."""
        kwargs = dict(budget)
        try:
            if base is not None:
                return replace(base, n_vehicles=n_vehicles, radio=radio, **kwargs)
            return cls(n_vehicles=n_vehicles, radio=radio, **kwargs)
        except (BudgetError, TypeError) as exc:
            raise BudgetError(f"{where} {exc}") from None

    def frame(self, name: str) -> int:
        return frame_bytes(name, self.mavlink_version, self.signing, self.mavlink_extensions)

    def rate(self, value, guidance_hz: float | None = None) -> float:
        return (guidance_hz or self.guidance_rate_hz) if value == GUIDANCE else float(value)


def with_radio(cfg: BudgetConfig, **changes) -> BudgetConfig:
    return replace(cfg, radio=cfg.radio.replace(**changes))
