"""The bench's plain status line (stdout not a terminal, hil/bench/screen.py): every vehicle for a
small fleet; for a large one a tally and the vehicles that are not LIVE and GUIDED."""

from __future__ import annotations

from hil.bench.screen import PLAIN_VEHICLES_MAX, BenchScreen

RUN = {
    "station_s": 12.0,
    "t_form_s": 12.0,
    "phase": 0,
    "rho_d": 5.0,
    "duration_s": 120.0,
    "speedup": 1.0,
    "channel_utilisation": None,
    "collisions": None,
    "min_separation_m": 3.7,
    "safety_m": 0.95,
    "alarms": 0,
    "changes": None,
}


def view(n: int, odd: dict | None = None) -> dict:
    vehicles = []
    for k in range(n):
        v = {
            "name": f"V{k + 1}",
            "link": "LIVE",
            "mode": "GUIDED",
            "age_s": 0.1,
            "rho_err_m": 0.01 * (k % 3),
            "shape_err_m": 0.0,
            "shape_h_m": 0.0,
            "U_mps": 12.5,
            "phi_deg": 0.0,
            "psi_deg": 0.0,
            "setpoint_latency_s": 0.01,
        }
        v.update((odd or {}).get(v["name"], {}))
        vehicles.append(v)
    return {"fleet": "f", "run": RUN, "vehicles": vehicles, "alarm_lines": []}


def test_a_small_fleet_names_every_vehicle():
    line = BenchScreen.line(view(PLAIN_VEHICLES_MAX))
    assert all(f"V{k + 1} LIVE GUIDED" in line for k in range(PLAIN_VEHICLES_MAX))


def test_a_large_fleet_is_a_tally_and_its_exceptions():
    odd = {"V7": {"link": "STALE", "age_s": 2.4}, "V42": {"mode": "LOITER", "rho_err_m": -3.5}}
    line = BenchScreen.line(view(100, odd))
    assert "100 vehicles: LIVE 99 STALE 1; GUIDED 99 LOITER 1" in line
    assert "age max 2.40 s (V7)" in line and "|rho_err| max 3.50 m (V42)" in line
    assert "V7 STALE GUIDED" in line and "V42 LIVE LOITER" in line
    assert "V1 LIVE" not in line and len(line) < 600


def test_a_large_fleet_before_any_report():
    line = BenchScreen.line(view(20, {f"V{k + 1}": {"age_s": None, "rho_err_m": None} for k in range(20)}))
    assert "age max -;" in line and line.endswith("|rho_err| max -")
    assert "20 vehicles: LIVE 20; GUIDED 20" in line  # the view's rows are LIVE here


def test_the_exceptions_are_capped():
    line = BenchScreen.line(view(100, {f"V{k + 1}": {"link": "UNKNOWN", "mode": None} for k in range(100)}))
    assert "100 vehicles: UNKNOWN 100; None 100" in line
    assert f"V{PLAIN_VEHICLES_MAX} UNKNOWN" in line and f"V{PLAIN_VEHICLES_MAX + 1} UNKNOWN" not in line
    assert line.endswith(f"and {100 - PLAIN_VEHICLES_MAX} more not LIVE and GUIDED")
