"""The scripted fault scenarios (docs/guide/faults.md) in lockstep, over several seeds: one table.

    python tools/fault_scenarios.py [--seeds 1-5] [--json]

Each scenario is the paper's fleet over the MU-2 model (``examples/paper-radio.toml``, 60 s:
the 5 m ring and the cluster) with one fault; ``tests/hil/test_fault_scenarios.py`` asserts on
seed 1, this prints the figures at every seed asked for:

- ``outage``: a 5 s radio outage at 40 s (``[[fault]] radio_outage``);
- ``ber1e-4`` / ``ber1e-3``: bit errors with the MU-2's CRC; ``-nocrc``: without one
  (``crc_bytes = 0``), so corrupted frames reach the MAVLink parsers;
- ``gps``: vehicle B's GPS gives no fix for 10 s from 35 s (``[[fault]] gps_dropout``);
- ``overflow`` / ``overflow-nobackoff``: the station at 4 Hz on a link that carries 1 Hz, with
  and without the back-off on RADIO_STATUS txbuf (``gcs/stream_slowdown.py``);
- ``none``: the same 60 s without a fault.

Columns: true minimum separation (m; the safety distance is 1.47 m), the end-of-phase shape
errors (median, m), failsafes, the longest gap between setpoints (s), the first setpoint after
the fault's end (s), packets lost on air and why, corrupted packets delivered, frames the
parsers refused, and the ground radio's host-side overflow (bytes) and deepest queue (bytes).
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hil.fleet import parse_fleet  # noqa: E402
from hil.lockstep.mavlink_link import MavlinkLink  # noqa: E402
from hil.lockstep.simulation import run_lockstep  # noqa: E402

BAD = ("crc_errors", "truncated_frames", "garbage_bytes", "unknown_msgids", "bad_flags", "bad_payload")
SCENARIOS = {
    "none": {},
    "outage": {"fault": [{"kind": "radio_outage", "at_s": 40.0, "duration_s": 5.0}], "end_s": 45.0},
    "ber1e-4": {"link": {"ber": 1e-4}},
    "ber1e-3": {"link": {"ber": 1e-3}},
    "ber1e-4-nocrc": {"link": {"ber": 1e-4, "crc_bytes": 0}},
    "ber1e-3-nocrc": {"link": {"ber": 1e-3, "crc_bytes": 0}},
    "gps": {
        "fault": [{"kind": "gps_dropout", "vehicle": "B", "at_s": 35.0, "duration_s": 10.0}],
        "end_s": 45.0,
    },
    "overflow": {"rate": 4.0},
    "overflow-nobackoff": {"rate": 4.0, "ground": {"radio_backoff": False}},
}


def fleet(base: dict, scenario: dict, seed: int, duration_s: float = 60.0):
    data = copy.deepcopy(base)
    data["fleet"].update(duration_s=duration_s, seed=seed)
    data["schedule"] = [c for c in data.get("schedule", []) if c["at_s"] < duration_s]
    data["fault"] = scenario.get("fault", [])
    data["link"].update(scenario.get("link", {}))
    if "rate" in scenario:
        data["guidance"]["rate_hz"] = scenario["rate"]
        data["link"].setdefault("downlink", {})["GLOBAL_POSITION_INT"] = 1.0
    return parse_fleet(data, str(ROOT / "examples" / "paper-radio.toml"))


def figures(name: str, scenario: dict, seed: int, base: dict) -> dict:
    cfg = fleet(base, scenario, seed)
    link = MavlinkLink(cfg, radio=True, ground_changes=scenario.get("ground"))
    s = run_lockstep(cfg, link=link).summary
    L = s["link"]
    radios = L["radio"]["radios"]
    drops: dict[str, int] = {}
    for r in radios.values():
        for k, v in r["drops"].items():
            if k not in ("overflow", "host_overflow") and v:
                drops[k] = drops.get(k, 0) + v
    end = scenario.get("end_s")
    recovery = None
    if end is not None:
        firsts = [min((t for t in ts if t >= end), default=np.inf) for ts in link.setpoint_times]
        recovery = float(max(firsts) - end)
    gcs = radios["gcs"]
    return {
        "scenario": name,
        "seed": seed,
        "min_sep_m": round(s["true_min_separation_m"], 2),
        "shape_m": [round(p["shape_error_m_at_end"]["median"], 2) for p in s["phases"]],
        "failsafes": sum(v["failsafe_engaged"] for v in L["vehicles"].values()),
        "max_gap_s": round(max(v["max_setpoint_gap_s"] or 0 for v in L["per_vehicle"].values()), 2),
        "recovery_s": None if recovery is None else round(recovery, 2),
        "air_drops": drops,
        "corrupted": sum(r["corrupted_packets"] for r in radios.values()),
        "parser_refused": sum(v[k] for v in L["vehicles"].values() for k in BAD)
        + sum(L["ground"]["counters"][k] for k in BAD),
        "host_overflow_B": gcs["drops"]["host_overflow"],
        "gcs_queue_max_B": gcs["queue_max_bytes"],
        "held_back": L["ground"]["backoff"]["setpoint_bursts_held_back"],
    }


def seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b or a) + 1))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", default="1-3", help="seeds, e.g. 1-5 or 1,7,9 (default 1-3)")
    p.add_argument(
        "--scenarios", default=",".join(SCENARIOS), help="comma-separated, of: " + ", ".join(SCENARIOS)
    )
    p.add_argument("--json", action="store_true", help="one JSON object per run")
    args = p.parse_args(argv)
    base = tomllib.loads((ROOT / "examples" / "paper-radio.toml").read_text())
    for name in args.scenarios.split(","):
        for seed in seeds(args.seeds):
            row = figures(name, SCENARIOS[name], seed, base)
            if args.json:
                print(json.dumps(row))
            else:
                print(
                    f"{name:19s} seed {seed:2d}  sep {row['min_sep_m']:5.2f}  shape {row['shape_m']}  fs {row['failsafes']}"
                    f"  gap {row['max_gap_s']:4.2f}  recovery {row['recovery_s']}  drops {row['air_drops']}"
                    f"  corrupted {row['corrupted']}  refused {row['parser_refused']}"
                    f"  overflow {row['host_overflow_B']} B  queue {row['gcs_queue_max_B']} B  held {row['held_back']}"
                )
            sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
