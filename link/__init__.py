"""link: the bottom layer both sides share, and the MU-2-429 radio between them.

Owns the wire contract (``wire.py``) and the numeric conventions both sides use (``units.py``),
transports as URL schemes (``transports/``), the sans-IO radio channel model (``radio/``), the
instant link (``ideal.py``), MAVLink 2 signing (``signing.py``), the discrete-event scheduler
(``scheduler.py``) and the real-time loop the three runners share (``loop.py``), the real-time
relay (``relay.py``), the budget (``budget.py``), the report-stream phase rules
(``stream_phases.py``) and the disk cache of offline designs both sides keep
(``design_cache.py``). It imports nothing from ``gcs``, ``firmware_model`` or ``hil``. The
``link-emu`` command line is the composition layer's (``hil/cli/link_emu.py``). See
link/README.md.
"""
