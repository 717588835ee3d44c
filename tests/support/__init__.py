"""Test scaffolding that is not part of the product: harnesses the tests and ``tools/`` drive.

- ``fuzz_targets.py``: the four places network or file input reaches, each with the bar it keeps
  under garbage (``tests/hil/test_fuzz_targets.py``, ``tools/fuzz_soak.py``);
- ``attacker.py``: forged, unsigned and replayed frames on the lockstep link
  (``tests/hil/test_signing_attack.py``).

Imported as ``tests.support.*`` from the repository root (pytest's ``pythonpath = ["."]``; the
tools put the root on ``sys.path``); nothing under ``gcs``, ``firmware_model``, ``link`` or ``hil``
imports it, and the wheel does not ship it.
"""
