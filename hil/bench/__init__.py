"""The one-command bench: ``gcs --fleet F`` (real time) starts the vehicles and the radio it needs.

- ``children.py``: the spawned processes (``firmware-model``, ``link-emu``): start, read their
  endpoint lines, watch them, end them all;
- ``plan.py``: what a fleet file asks to be spawned and how the pieces connect;
- ``truth_monitor.py``: the true minimum separation from the emulators' side channel, and its alarm;
- ``screen.py``: the live status screen (rich), or one plain line per second;
- ``alarms.py``: every alarm counted by kind, its lines rate-limited;
- ``spawn.py``: the children's command lines and endpoint lines, the station's ports;
- ``reports.py``: the truth channel's and link-emu's alarms, the children's final statistics;
- ``results.py``: ``summary.json`` of the run (from the truth when every vehicle is emulated)
  and the closing lines on the screen;
- ``view.py``: what the screen shows, as plain data;
- ``session.py``: the run itself, from the plan to ``summary.json`` and the exit code.
"""
