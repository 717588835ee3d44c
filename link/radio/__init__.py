"""The MU-2-429 radio link model (sans-IO): parameters, modem, channel, metrics, network.

Entry point: :class:`RadioNetwork` with ``receive`` / ``poll`` / ``next_event_s``.
"""

from link.radio.modem import TRANSITIONS, RadioState, RadioStateError
from link.radio.network import RadioNetwork
from link.radio.params import PRESETS, RadioParams, params_from_mapping

__all__ = [
    "RadioNetwork",
    "RadioParams",
    "RadioState",
    "RadioStateError",
    "TRANSITIONS",
    "PRESETS",
    "params_from_mapping",
]
