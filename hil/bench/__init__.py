"""The one-command bench: ``gcs --fleet F`` (real time) starts the vehicles and the radio it needs.

- ``children.py``: the spawned processes (``firmware-model``, ``link-emu``): start, read their
  endpoint lines, watch them, end them all;
- ``plan.py``: what a fleet file asks to be spawned and how the pieces connect;
- ``truth_monitor.py``: the true minimum separation from the emulators' side channel, and its alarm;
- ``screen.py``: the live status screen (rich), or one plain line per second;
- ``session.py``: the run itself, from the plan to ``summary.json`` and the exit code.
"""
