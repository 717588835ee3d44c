"""link: the MU-2-429 radio link between the ground station and the vehicles.

Owns the wire contract (``wire.py``), transports as URL schemes (``transports/``), the
sans-IO radio channel model (``radio/``), the instant link (``ideal.py``), the real-time
relay (``relay.py``), the budget (``budget.py``), the fleet keys link/ reads (``fleet.py``)
and the ``link-emu`` CLI (``cli.py``). See link/README.md.
"""
