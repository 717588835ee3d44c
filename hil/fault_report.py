"""What each scripted fault did (the fleet's ``[[fault]]`` tables), from a run's
summary: ``summary["faults"]``, one entry per fault, the same for lockstep and the bench.

- ``radio_outage``: the packets lost on air to it (every radio's ``drops["outage"]``), and per
  vehicle its command-loss failsafes (``failsafe_engaged``) and what the ground saw of it in the
  window and after (its link-state changes, formation time).
- ``gps_dropout``: the vehicle's link-state changes from the dropout on (STALE when its reports
  stop, LIVE when they return), formation time.

Formation time is the station's clock less its formation epoch (``link.ground.formation_epoch_s``;
0 in lockstep). Nothing here judges: the tests and ``tools/fault_scenarios.py`` hold the bounds.
"""

from __future__ import annotations

AFTER_S = 10.0  # how long after a fault's end its link-state changes still belong to it


def fault_report(config, summary: dict) -> list[dict]:
    link = summary.get("link") or {}
    ground = link.get("ground") or {}
    epoch = ground.get("formation_epoch_s") or 0.0
    vehicles = ground.get("vehicles") or {}
    counters = link.get("vehicles") or {}
    radios = (link.get("radio") or {}).get("radios") or {}

    def changes(name: str, t0: float, t1: float) -> list[list]:
        out = []
        for t, _a, _e, b in (vehicles.get(name) or {}).get("transitions", []):
            t_form = t - epoch
            if t0 <= t_form <= t1 + AFTER_S:
                out.append([round(t_form, 3), b])
        return out

    report = []
    for f in config.faults:
        entry = {"kind": f.kind, "at_s": f.at_s, "end_s": f.end_s}
        if f.kind == "radio_outage":
            entry["packets_lost"] = sum((r.get("drops") or {}).get("outage", 0) for r in radios.values())
            entry["vehicles"] = {
                v.name: {
                    "failsafes": (counters.get(v.name) or {}).get("failsafe_engaged"),
                    "link_states": changes(v.name, f.at_s, f.end_s),
                }
                for v in config.vehicles
            }
        else:
            entry["vehicle"] = f.vehicle
            entry["link_states"] = changes(f.vehicle, f.at_s, f.end_s)
        report.append(entry)
    return report


def fault_lines(faults: list[dict]) -> list[str]:
    """One line per fault for the run's table."""
    lines = []
    for f in faults:
        head = f"fault {f['kind']} {f['at_s']:g}-{f['end_s']:g} s"
        if f["kind"] == "radio_outage":
            fs = ", ".join(f"{n} {v['failsafes']}" for n, v in f["vehicles"].items())
            states = "; ".join(
                f"{n} " + " ".join(f"{s}@{t:.1f}" for t, s in v["link_states"])
                for n, v in f["vehicles"].items()
                if v["link_states"]
            )
            lines.append(
                f"{head}: {f['packets_lost']} packets lost on air; failsafes {fs}"
                + (f"; ground: {states}" if states else "")
            )
        else:
            states = " ".join(f"{s}@{t:.1f}" for t, s in f["link_states"]) or "no change"
            lines.append(f"{head} on {f['vehicle']}: ground: {states}")
    return lines
