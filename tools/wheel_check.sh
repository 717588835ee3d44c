#!/usr/bin/env bash
# The package as a user installs it: build the wheel, install it into a new venv outside the
# source tree, and fly the embedded default fleet in lockstep from there. Catches data files
# left out of the wheel and imports that only resolve from a checkout.
#
#     tools/wheel_check.sh            # uses python3; PYTHON=... to choose another
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
"$PYTHON" -m pip wheel -q --no-deps -w "$work/dist" . >/dev/null
"$PYTHON" -m venv "$work/venv"
"$work/venv/bin/pip" install -q "$work"/dist/*.whl
cd "$work"  # nothing of the checkout is importable from here
"$work/venv/bin/gcs" --lockstep --no-figures --quiet --out "$work/run"
test -s "$work/run/summary.json"
"$work/venv/bin/python" -c "import json,sys; s=json.load(open(sys.argv[1])); \
print('wheel check: gcs --lockstep from the installed wheel flew', s['fleet'], 'for', s['sim_s'], 's')" \
    "$work/run/summary.json"
