"""The ArduPlane SITL formation's figures against the direct-link targets, from a run folder.

    .venv/bin/python tools/sitl_figures.py OUT_DIR

Reads ``OUT_DIR/summary.json`` (a bench run of ``examples/arduplane-sitl.toml``) and
``OUT_DIR/sitl_truth.csv`` (every SITL's SIM_STATE as the station read it: station time, sysid,
true NED position, true roll; ``hil/bench/session.py``), and prints, per phase:

- the 3-D shape error at the phase end, median and worst vehicle (target <= 2.0 / 4.0 m);
- the roll's excursion about its mean over the last 10 s of the phase, per vehicle (target
  within +-10 deg: no roll limit cycle);

and the true minimum separation (SIM_STATE) against the safety distance of the planes' facts.
A run through the radio model (``examples/arduplane-sitl-radio.toml``: the summary has the
radio's statistics) is held to the radio's targets instead: shape error median <= 5.0 m at each
phase end (the roll band is printed, not judged), and no collision on the channel (printed with
the transmissions and the polls answered).
Exit 0 when every target is met, 1 when one is missed, 2 when the files are missing.
"""

from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path

SHAPE_MEDIAN_M = 2.0
RADIO_SHAPE_MEDIAN_M = 5.0  # through the MU-2 model
SHAPE_WORST_M = 4.0
ROLL_BAND_DEG = 10.0
ROLL_WINDOW_S = 10.0


def roll_excursions(rows, names_by_sysid: dict[int, str], start_s: float, end_s: float) -> dict[str, float]:
    """Vehicle -> the largest |roll - mean roll| (deg) over [end - 10 s, end] (NaN: no samples)."""
    lo = max(start_s, end_s - ROLL_WINDOW_S)
    out = {}
    for sid, name in names_by_sysid.items():
        rolls = [math.degrees(r) for t, s, r in rows if s == sid and lo <= t <= end_s]
        if not rolls:
            out[name] = math.nan
            continue
        mean = sum(rolls) / len(rolls)
        out[name] = max(abs(r - mean) for r in rolls)
    return out


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    out = Path(args[0])
    try:
        summary = json.loads((out / "summary.json").read_text())
        with open(out / "sitl_truth.csv") as fh:
            rows = [
                (float(r["station_s"]), int(r["sysid"]), float(r["roll_rad"])) for r in csv.DictReader(fh)
            ]
    except (OSError, ValueError, KeyError) as exc:
        print(f"sitl_figures: {out}: {exc}", file=sys.stderr)
        return 2
    names = summary["vehicles"]
    sysids = sorted({s for _, s, _ in rows})
    names_by_sysid = dict(zip(sysids, names)) if len(sysids) == len(names) else {s: str(s) for s in sysids}
    radio = (summary.get("link") or {}).get("radio")
    radio = radio if isinstance(radio, dict) and "channel" in radio else None
    ok = True
    for ph in summary["phases"]:
        shape = ph.get("shape_error_m_at_end") or {}
        med, worst = shape.get("median"), shape.get("max")
        exc = roll_excursions(rows, names_by_sysid, ph["start_s"], ph["end_s"])
        roll_ok = all(not math.isnan(v) and v <= ROLL_BAND_DEG for v in exc.values())
        rolls = ", ".join(f"{n} {v:.1f}" for n, v in exc.items())
        if radio is None:
            shape_ok = med is not None and abs(med) <= SHAPE_MEDIAN_M and abs(worst) <= SHAPE_WORST_M
            ok &= roll_ok and shape_ok
            target = f"<= {SHAPE_MEDIAN_M:g} / {SHAPE_WORST_M:g} m"
            roll_verdict = f" [{'met' if roll_ok else 'MISSED'}: <= {ROLL_BAND_DEG:g} deg]"
        else:
            shape_ok = med is not None and abs(med) <= RADIO_SHAPE_MEDIAN_M
            ok &= shape_ok
            target = f"median <= {RADIO_SHAPE_MEDIAN_M:g} m"
            roll_verdict = ""
        print(
            f"phase {ph['index']} (rho_d {ph['rho_d']:g} m, {ph['start_s']:g}-{ph['end_s']:g} s): "
            f"shape error at end median {_f(med)} m, worst {_f(worst)} m "
            f"[{'met' if shape_ok else 'MISSED'}: {target}]; "
            f"roll about its mean over the last {ROLL_WINDOW_S:g} s: {rolls} deg{roll_verdict}"
        )
    sep, safety = summary.get("true_min_separation_m"), summary.get("truth", {}).get("safety_distance_m")
    if safety is None:
        safety = summary.get("safety_distance_m")
    sep_ok = sep is not None and safety is not None and sep >= safety
    ok &= sep_ok
    print(
        f"true min separation (SIM_STATE) {_f(sep)} m against the safety distance {_f(safety)} m "
        f"[{'met' if sep_ok else 'MISSED'}]"
    )
    if radio is not None:
        ch = radio["channel"]
        collided = ch.get("collided_transmissions", 0)
        ok &= collided == 0
        ground = (summary.get("link") or {}).get("ground") or {}
        polls = ground.get("report_polls") or {}
        heard = {
            n: (v.get("rx_frames_by_type") or {}).get("GLOBAL_POSITION_INT", 0)
            for n, v in (ground.get("vehicles") or {}).items()
        }
        answered = ", ".join(f"{n} {heard.get(n, '?')}/{k}" for n, k in polls.items())
        print(
            f"radio: channel {ch.get('utilisation_over_run', ch.get('utilisation', 0.0)):.1%}, "
            f"{collided} of {ch.get('transmissions', 0)} transmissions collided "
            f"[{'met' if collided == 0 else 'MISSED'}: no collision]; reports received / polls sent: "
            f"{answered or 'n/a'}"
        )
        air = radio.get("air")
        if air and air.get("collided"):  # the air log (OUT/air.csv): what collided
            frames = ", ".join(f"{k} {n}" for k, n in air["collided_by_frame"].items())
            print(f"  collided packets held: {frames}")
        rephased = ground.get("heartbeats_rephased")
        if rephased:
            print("  heartbeats re-phased: " + ", ".join(f"{n} {k}" for n, k in rephased.items()))
    return 0 if ok else 1


def _f(x) -> str:
    return "n/a" if x is None else f"{abs(x):.2f}" if isinstance(x, float) else str(x)


if __name__ == "__main__":
    sys.exit(main())
