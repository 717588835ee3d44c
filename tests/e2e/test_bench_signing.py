"""The one-command bench with a signing key: ``gcs --fleet F`` where F names
``[signing] key_file`` spawns ``firmware-model --fleet F``, and the key reaches it through the
fleet file (and ``--signing-key``): every frame on the wire is signed and accepted, nothing is
refused, every vehicle is flown in GUIDED, and the station's timestamp is kept beside the key."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

pytestmark = [pytest.mark.e2e, pytest.mark.realtime]

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.e2e
def test_a_signed_bench_flies_with_every_frame_signed(tmp_path):
    key = tmp_path / "fleet.key"
    key.write_text(bytes(range(32)).hex() + "\n")
    key.chmod(0o600)
    text = (ROOT / "examples" / "paper-ideal.toml").read_text()
    data = tomllib.loads(text)
    assert data["fleet"]["duration_s"] > 6.0
    fleet = tmp_path / "signed.toml"
    fleet.write_text(text + '\n[signing]\nkey_file = "fleet.key"\n')
    out = tmp_path / "out"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "hil.cli.gcs",
            "--fleet",
            str(fleet),
            "--speedup",
            "4",
            "--duration",
            "6",
            "--quiet",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    ground = summary["link"]["ground"]["counters"]
    assert ground["signing_ok"] > 0
    refused = ("signing_unsigned", "signing_bad_signature", "signing_replay", "signing_too_old")
    assert all(ground[k] == 0 for k in refused), ground
    vehicles = summary["link"]["vehicles"]
    assert len(vehicles) == 3
    for counters in vehicles.values():
        assert counters["signing_ok"] > 0 and counters["setpoints_applied"] > 0
        assert all(counters[k] == 0 for k in refused), counters
    stored = tmp_path / "fleet.key.gcs-timestamp"
    assert stored.exists() and int(stored.read_text()) > 0  # monotonic across the next restart


def test_a_bench_with_per_vehicle_keys_signs_each_vehicle_with_its_own(tmp_path):
    """[[vehicle]] signing_key_file: each vehicle's stream is signed with its key, the station's
    heartbeat goes once per vehicle, and every vehicle takes only its own stream (the others'
    frames on the shared socket are ``signing_other_link``, never a bad signature)."""
    text = (ROOT / "examples" / "paper-ideal.toml").read_text()
    for i, name in enumerate("ABC"):
        key = tmp_path / f"{name}.key"
        key.write_text(bytes(range(i, i + 32)).hex() + "\n")
        key.chmod(0o600)
        text = text.replace(f'name = "{name}"\n', f'name = "{name}"\nsigning_key_file = "{name}.key"\n', 1)
    fleet = tmp_path / "per-vehicle.toml"
    fleet.write_text(text)
    out = tmp_path / "out"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "hil.cli.gcs",
            "--fleet",
            str(fleet),
            "--speedup",
            "4",
            "--duration",
            "6",
            "--quiet",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    refused = ("signing_unsigned", "signing_bad_signature", "signing_replay", "signing_too_old")
    ground = summary["link"]["ground"]["counters"]
    assert ground["signing_ok"] > 0 and all(ground[k] == 0 for k in refused), ground
    for name, counters in summary["link"]["vehicles"].items():
        assert counters["signing_ok"] > 0 and counters["setpoints_applied"] > 0, name
        assert all(counters[k] == 0 for k in refused), (name, counters)
    assert summary["link"]["ground"]["vehicles"]["A"]["guided_now"]
    assert (tmp_path / "A.key.gcs-timestamp").exists()  # no fleet key: beside the first vehicle's
