"""An attacker during a signed flight, in lockstep.

The paper scenario over the MAVLink pipe with the fleet's key, flown twice: alone, and with an
attacker (``tests/support/attacker.py``) injecting, at 10 Hz from t = 2 s to the end, unsigned,
badly signed and replayed commands to every vehicle and positions and heartbeats to the ground.
None is accepted: each is refused by kind (``signing_unsigned``, ``signing_bad_signature``,
``signing_replay``), every vehicle stays in GUIDED, and the formation's figures are those of the
run without the attacker. The bound is zero: a refused frame leaves no trace in any state
(``link/signing/frames.py``: only a correctly signed frame changes the verifier's table), and the
lockstep run is deterministic, so the two runs' time series are equal to the last bit.
Without the key the same attacker does take the formation apart: it puts a vehicle in LOITER.
"""

from __future__ import annotations

import os
import tomllib

import numpy as np
import pytest

from hil.fleet import parse_fleet
from hil.lockstep.simulation import run_lockstep
from tests.support.attacker import AttackedMavlinkLink

DURATION_S = 12.0  # the 5 m ring and the start of the cluster phase (at 10 s)


def _document(repo_root) -> dict:
    """The paper scenario's first 12 s over the MAVLink pipe, as a fleet document."""
    data = tomllib.loads((repo_root / "examples" / "paper-ideal.toml").read_text())
    data["fleet"]["duration_s"] = DURATION_S
    data["schedule"] = [c for c in data.get("schedule", []) if c["at_s"] < DURATION_S]
    data.setdefault("link", {})["mode"] = "mavlink"
    return data


def _fleet(repo_root, tmp_path, signed: bool):
    data = _document(repo_root)
    if signed:
        key = tmp_path / "fleet.key"
        if not key.exists():
            key.write_text(os.urandom(32).hex() + "\n")
            key.chmod(0o600)
        data["signing"] = {"key_file": "fleet.key"}
    return parse_fleet(data, str(tmp_path / "fleet.toml"))


@pytest.fixture(scope="module")
def runs(repo_root, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("attack")
    cfg = _fleet(repo_root, tmp, signed=True)
    alone = run_lockstep(cfg)
    attacked = run_lockstep(cfg, link=AttackedMavlinkLink(cfg))
    return alone, attacked


def _figures(summary: dict) -> dict:
    return {
        "min_separation_m": summary["min_separation_m"],
        "phases": [
            (p["max_abs_radius_error_m_at_end"], p["max_distance_from_centre_m_at_end"], p["settle_s"])
            for p in summary["phases"]
        ],
        "saturated_fraction": summary["saturated_fraction"],
    }


def test_no_attack_frame_is_accepted_and_each_is_counted_by_kind(runs):
    _alone, attacked = runs
    link = attacked.summary["link"]
    sent = link["attacker"]
    n = len(link["vehicles"])
    assert sent["rounds"] == 101  # 10 Hz at 2.0, 2.1, ..., 12.0 s
    assert (
        min(
            sent[f"{kind}_to_{dest}"]
            for kind in ("unsigned", "bad_signature", "replay")
            for dest in ("vehicles", "ground")
        )
        > 0
    )
    vehicles, ground = link["vehicles"], link["ground"]["counters"]
    # every vehicle hears everything on the air (one medium): each injected frame once per vehicle
    for kind in ("unsigned", "bad_signature", "replay"):
        assert sum(v[f"signing_{kind}"] for v in vehicles.values()) == n * sent[f"{kind}_to_vehicles"], kind
        assert ground[f"signing_{kind}"] == sent[f"{kind}_to_ground"], kind
    for v in vehicles.values():
        assert v["mode"] == "GUIDED" and v["signing_too_old"] == 0
        assert v["failsafe_engaged"] == 0 and v["param_sets"] == 0
    print("\nattack on a signed flight (12 s, 3 vehicles, 10 Hz from t = 2 s):")
    for kind in ("unsigned", "bad_signature", "replay"):
        print(
            f"  {kind:14s} sent to vehicles {sent[f'{kind}_to_vehicles']:5d} (refused "
            f"{sum(v[f'signing_{kind}'] for v in vehicles.values()):5d} = x{n}), to the ground "
            f"{sent[f'{kind}_to_ground']:4d} (refused {ground[f'signing_{kind}']:4d}); accepted 0"
        )


def test_the_attacked_flight_is_the_flight_without_the_attacker(runs):
    alone, attacked = runs
    assert _figures(attacked.summary) == _figures(alone.summary)
    for key in ("pos_ned_m", "vel_ned_mps"):
        assert np.array_equal(attacked.timeseries[key], alone.timeseries[key]), key
    a, b = alone.summary["link"], attacked.summary["link"]
    for name in a["per_vehicle"]:
        assert a["per_vehicle"][name]["setpoints_applied"] == b["per_vehicle"][name]["setpoints_applied"]
        assert a["vehicles"][name]["signing_ok"] == b["vehicles"][name]["signing_ok"]
    assert [c["pass"] for c in attacked.summary["checks"]] == [c["pass"] for c in alone.summary["checks"]]


def test_without_the_key_the_same_attacker_takes_the_formation_apart(repo_root, tmp_path):
    cfg = _fleet(repo_root, tmp_path, signed=False)
    attacked = run_lockstep(cfg, link=AttackedMavlinkLink(cfg))
    modes = {v["mode"] for v in attacked.summary["link"]["vehicles"].values()}
    assert modes != {"GUIDED"}  # the unsigned mode changes were obeyed
    err = attacked.summary["phases"][0]["max_abs_radius_error_m_at_end"]
    assert err > 5.0
    print(f"\nunsigned fleet, same attacker: modes {sorted(modes)}, radius error at 10 s {err:.1f} m")


def test_with_per_vehicle_keys_a_lost_key_commands_only_its_own_vehicle(repo_root, tmp_path):
    """Per-vehicle keys ([[vehicle]] signing_key_file): the attacker signs its forgeries with
    vehicle A's key, as if A's airframe had been captured. A obeys them (its key is lost); B and C
    refuse every one, stay in GUIDED, and the station refuses the positions forged for them."""
    data = _document(repo_root)
    keys = {}  # one per vehicle, no fleet key
    for i, v in enumerate(data["vehicle"]):
        path = tmp_path / f"{v['name']}.key"
        keys[v["name"]] = bytes(range(40 + i, 72 + i))
        path.write_text(keys[v["name"]].hex() + "\n")
        path.chmod(0o600)
        v["signing_key_file"] = path.name
    cfg = parse_fleet(data, str(tmp_path / "fleet.toml"))
    alone = run_lockstep(cfg).summary["link"]
    assert all(v["mode"] == "GUIDED" and v["signing_bad_signature"] == 0 for v in alone["vehicles"].values())
    s = run_lockstep(cfg, link=AttackedMavlinkLink(cfg, key=keys["A"])).summary
    vehicles, ground = s["link"]["vehicles"], s["link"]["ground"]
    assert (
        vehicles["A"]["param_sets"] > 0
    )  # the lost key's vehicle obeys the attacker (FS_LONG_TIMEOUT = 60 s)
    forged = s["link"]["attacker"]["bad_signature_to_vehicles"]
    for name in ("B", "C"):
        v = vehicles[name]
        assert v["mode"] == "GUIDED" and v["param_sets"] == 0 and v["failsafe_engaged"] == 0, (name, v)
        assert v["signing_bad_signature"] == forged, name  # every frame signed with A's key, on link 0
        assert v["signing_ok"] > 0
    assert ground["counters"]["signing_bad_signature"] > 0  # B's and C's forged positions
    assert ground["vehicles"]["B"]["link_state"] == ground["vehicles"]["C"]["link_state"] == "LIVE"
