"""``gcs check``'s analysis (hil/preflight_check.py) on the example fleets: the paper's cluster is
unsafe, paper-radio's clears the safety distance, the budget's verdict is the budget module's,
and the loop figures are ``gcs.preflight.loop_margin``'s at the delays the fleet implies."""

from __future__ import annotations

import json
import math
from functools import cache

import numpy as np
import pytest

from firmware_model.description import POSITION_REPORT_ERROR_M
from firmware_model.vehicle import AUTOPILOTS
from gcs.preflight import forecast, loop_margin
from hil.cli.gcs import build_parser
from hil.cli.gcs_check import check_main
from hil.compose import station_config
from hil.fleet import load_fleet
from hil.lockstep.simulation import run_lockstep
from hil.preflight_check import (
    AUTOPILOT_ANALYSIS,
    budget_config,
    format_report,
    loop_delays,
    report_ages_s,
    run_preflight,
    vehicle_analysis,
)
from link import budget as bud
from tests.conftest import ROOT

EXAMPLES = ROOT / "examples"


@cache
def _check(name: str | None, seed: int | None = None, overrides: tuple = ()) -> dict:
    path = None if name is None else EXAMPLES / name
    return run_preflight(load_fleet(path, seed=seed, overrides=dict(overrides)))


def check(name, seed=None, **overrides) -> dict:
    return _check(name, seed, tuple(sorted(overrides.items())))


def named(doc: dict, prefix: str) -> dict:
    (c,) = [c for c in doc["checks"] if c["name"].startswith(prefix)]
    return c


def test_the_paper_cluster_is_reported_unsafe():
    doc = check("paper.toml")
    cluster = doc["phases"][1]
    assert cluster["pattern"]["rho_d"] == 0.0
    eq = cluster["equilibrium"]
    assert eq["min_spacing_m"] == pytest.approx(1.04, abs=0.01)  # ERRATA: about 1.0 m
    assert eq["wingspan_m"] == pytest.approx(0.93)
    # span + the 95 % radius of two EB-85A receivers' relative error (gcs/safety.py)
    assert eq["safety_distance_m"] == pytest.approx(0.93 + eq["gps_relative_m"])
    assert eq["safety_distance_m"] == pytest.approx(3.15, abs=0.01)
    assert "95% radius" in eq["safety_derivation"] and "0.650" in eq["safety_derivation"]
    assert eq["safe"] is False
    c = named(doc, "phase 1 (rho_d 0 m): equilibrium spacing")
    assert c["pass"] is False and c["value"] < c["threshold"]
    assert doc["pass"] is False
    assert [ph["equilibrium"]["safe"] for ph in doc["phases"]] == [True, False, True]


@pytest.mark.parametrize("name", [None, "paper-ideal.toml"])
def test_ideal_sensors_clear_the_paper_cluster_by_centimetres(name):
    # vehicles that report their truth need only their span plus their reports' resolution;
    # the paper's 1.04 m cluster clears 0.95 m by 9 cm
    eq = check(name)["phases"][1]["equilibrium"]
    assert eq["safety_distance_m"] == pytest.approx(0.93 + 2 * POSITION_REPORT_ERROR_M)
    assert "no GPS error" in eq["safety_derivation"]
    assert eq["min_spacing_m"] - eq["safety_distance_m"] == pytest.approx(0.09, abs=0.01)
    assert eq["safe"] is True


def test_the_spacing_is_the_preflight_forecasts():
    fleet = load_fleet(EXAMPLES / "paper.toml", seed=0)  # forecast breaks the symmetry with seed 0
    doc = run_preflight(fleet)
    want = [f.equilibrium_min_spacing_m for f in forecast(station_config(fleet))]
    assert [ph["equilibrium"]["min_spacing_m"] for ph in doc["phases"]] == pytest.approx(want, abs=1e-9)


def test_paper_radio_clears_the_safety_distance_at_the_default_split_only():
    doc = check("paper-radio.toml")
    cluster = doc["phases"][1]["equilibrium"]
    assert cluster["min_spacing_m"] == pytest.approx(4.78, abs=0.01)  # examples/paper-radio.toml's comment
    assert cluster["safety_distance_m"] == pytest.approx(3.15, abs=0.01)  # 0.93 + 2.22 (default split)
    assert all(ph["equilibrium"]["safe"] for ph in doc["phases"])
    assert doc["pass"] is True
    # the pessimistic corner of the budget (80 % common) and independent receivers: the
    # cluster's 4.78 m is inside the bound, and gcs check says so
    for split, want in ((0.8, 5.70), (0.0, 11.58)):
        worst = check("paper-radio.toml", **{"gps.common_fraction": split})
        eq = worst["phases"][1]["equilibrium"]
        assert eq["safety_distance_m"] == pytest.approx(want, abs=0.02), split
        assert eq["safe"] is False and worst["pass"] is False, split


def test_the_budget_verdict_is_the_budget_modules():
    fleet = load_fleet(EXAMPLES / "paper.toml")
    rep = bud.compute(budget_config(fleet))
    link = check("paper.toml")["link"]
    assert link["applies"] is True
    assert (link["utilisation"], link["verdict"]) == (pytest.approx(rep.utilisation), rep.verdict)
    assert link["utilisation"] == pytest.approx(0.703, abs=0.001)  # paper.toml's header
    c = named(check("paper.toml"), "link budget")
    assert c["pass"] is True and c["threshold"] == 0.8


def test_a_rate_the_channel_cannot_carry_fails_the_budget_check():
    doc = check("paper.toml", **{"guidance.rate_hz": 1.25})
    c = named(doc, "link budget")
    assert c["value"] == pytest.approx(0.952, abs=0.001)  # paper.toml's header: 95.2 % at 1.25 Hz
    assert c["pass"] is False and doc["link"]["verdict"].startswith("MARGINAL")


def test_without_a_radio_the_budget_is_shown_but_not_checked():
    doc = check("paper-ideal.toml")
    assert doc["link"]["applies"] is False and doc["link"]["verdict"] == "DOES NOT FIT"  # 50 Hz over the MU-2
    assert not [c for c in doc["checks"] if c["name"].startswith("link budget")]


@pytest.mark.parametrize("name", ["paper-ideal.toml", "paper.toml", "paper-radio.toml"])
def test_loop_figures_are_loop_margins_at_the_fleets_delays(name):
    fleet = load_fleet(EXAMPLES / name)
    loop = check(name)["loop"]
    facts = station_config(fleet).facts
    assert loop["hold_s"] == pytest.approx(1.0 / fleet.guidance_rate_hz)
    if fleet.link.mode == "radio":
        rep = bud.compute(budget_config(fleet))
        assert loop["command_latency_s"] == pytest.approx(rep.latency["SET_ATTITUDE_TARGET up"]["fixed_s"])
    else:
        assert loop["command_latency_s"] == 0.0
    age = float(np.mean(list(loop["report_age_per_vehicle_s"].values())))
    assert loop["report_age_s"] == pytest.approx(age)
    k = max(ph.pattern.C_h for ph in fleet.phases)  # mu = 0 in every phase: the stiffness is C_h
    m = loop_margin(
        k, age, loop["command_latency_s"], loop["hold_s"], min(f.heading_gain_per_s for f in facts)
    )
    assert loop["stiffness_per_s"] == pytest.approx(k)
    assert loop["delay_s"] == pytest.approx(age + loop["command_latency_s"] + 0.5 * loop["hold_s"])
    assert (
        loop["delay_s"],
        loop["phase_margin_deg"],
        loop["crossover_rad_s"],
        loop["max_stiffness_per_s"],
    ) == (
        pytest.approx(m.delay_s),
        pytest.approx(m.phase_margin_deg),
        pytest.approx(m.crossover_rad_s),
        pytest.approx(m.max_stiffness_per_s),
    )
    c = named(check(name), "guidance loop")
    assert c["pass"] is (k <= m.max_stiffness_per_s)


def test_the_radio_fleets_loop_margins():
    paper, radio = check("paper.toml")["loop"], check("paper-radio.toml")["loop"]
    # paper-radio.toml's design: about 1.5 s of delay, C_h = 0.5 keeps ~35 deg, 0.55 is the limit
    assert radio["delay_s"] == pytest.approx(1.5, abs=0.05)
    assert radio["phase_margin_deg"] == pytest.approx(35.0, abs=2.0)
    assert radio["max_stiffness_per_s"] == pytest.approx(0.55, abs=0.02)
    assert named(check("paper-radio.toml"), "guidance loop")["pass"] is True
    # the paper's C_h = 2 at the same delay: no margin at all
    assert paper["phase_margin_deg"] < -60 and paper["stable"] is False
    assert named(check("paper.toml"), "guidance loop")["pass"] is False
    # the link law's prediction is shown, not credited
    assert radio["predicted_s"] == 0.0 and radio["prediction_span_s"] == pytest.approx(
        radio["delay_s"], abs=0.05
    )
    assert radio["if_prediction_exact"]["phase_margin_deg"] > radio["phase_margin_deg"]


def test_the_report_age_model_matches_the_lockstep_measurement():
    fleet = load_fleet(EXAMPLES / "paper.toml")
    model = loop_delays(fleet).report_age_s
    link = run_lockstep(fleet).summary["link"]
    measured = {k: v["report_age_at_use_s"]["mean_s"] for k, v in link["per_vehicle"].items()}
    assert model.keys() == measured.keys()
    for name in model:
        assert model[name] == pytest.approx(measured[name], abs=0.05), (model, measured)
    assert loop_delays(fleet).send_phases_s == pytest.approx(link["stream_phases_s"])


@pytest.mark.parametrize(
    "overrides, age",
    [
        ({}, 0.0),  # direct, truth
        ({"guidance.position_source": "gps"}, 0.1),  # direct, the 5 Hz fixes: half a period
        ({"link.mode": "mavlink", "guidance.position_source": "gps"}, 0.1),  # one report per fix, no delay
    ],
)
def test_report_ages_without_a_radio(overrides, age):
    fleet = load_fleet(EXAMPLES / "paper-ideal.toml", overrides=overrides)
    d = loop_delays(fleet)
    assert list(d.report_age_s.values()) == pytest.approx([age] * 3)
    assert d.command_latency_s == 0.0 and d.hold_s == pytest.approx(0.02)


def test_report_ages_of_a_periodic_stream():
    # equal rates: a report sent 0.3 s into the period and 0.1 s in flight is used at the next update
    assert report_ages_s([0.3], 1.0, 0.1, 1.0, 0.0) == pytest.approx([0.7])
    # ... unless it arrives after it: then at the one after
    assert report_ages_s([0.95], 1.0, 0.1, 1.0, 0.0) == pytest.approx([1.05])
    # a report stream unrelated to the updates: on average half its period, plus its latency
    ages = report_ages_s([0.123], 1.0 / 3.0, 0.05, 1.0 / math.pi, 0.1, updates=20000)
    assert ages == pytest.approx([1.0 / 6.0 + 0.05 + 0.1], abs=0.01)


def test_every_autopilot_kind_says_what_applies():
    assert set(AUTOPILOT_ANALYSIS) == set(AUTOPILOTS)
    for kind in AUTOPILOTS:
        analysis, checks = vehicle_analysis(
            load_fleet(EXAMPLES / "paper-ideal.toml", overrides={"vehicles.avionics": kind})
        )
        v = analysis["vehicles"][0]
        gains, observer, _ = AUTOPILOT_ANALYSIS[kind]
        assert v["avionics"] == kind and v["closed_loop"]["gains"] == gains
        assert v["servo"]["longitudinal"]["rank_eq15"] == 6 and v["servo"]["lateral"]["rank_eq15"] == 7
        assert v["closed_loop"]["max_abs_z"] == pytest.approx(math.exp(-10 / 100), abs=1e-3)
        assert (v["observer"] is not None) is observer
        if observer:
            assert v["observer"]["observability_rank"] == v["observer"]["states"] == 11
            assert 0 < v["observer"]["error_spectral_radius_per_fix"] < 1
        assert checks and all(c.passed for c in checks)


def test_the_field_of_each_phase_and_its_bifurcation_value():
    doc = check("paper.toml")
    for ph in doc["phases"]:
        f = ph["field"]
        assert f["mu_star"] == pytest.approx(2.0 * 1.0 / (2 * 1.0))  # C_h L_e / (2 C_e)
        assert f["regime"] == "single" and f["stiffness_per_s"] == pytest.approx(2.0)
    assert [s["shape"] for s in doc["phases"][0]["field"]["stationary_sets"]] == ["axis", "ring"]
    assert [s["shape"] for s in doc["phases"][1]["field"]["stationary_sets"]] == ["point"]
    split = check("paper.toml", **{"schedule.1.mu": 1.5})  # the 20 m ring past mu* = 1
    f = split["phases"][2]["field"]
    assert f["regime"] == "split" and [s["kind"] for s in f["stationary_sets"]] == [
        "max",
        "min",
        "max",
        "min",
    ]


def test_the_document_is_plain_json():
    doc = check("paper.toml")
    text = json.dumps(doc, allow_nan=False)
    assert set(json.loads(text)) == {"fleet", "pass", "checks", "vehicles", "phases", "link", "loop"}
    for c in doc["checks"]:
        assert {"name", "value", "threshold", "pass"} <= set(c)


def test_the_table_carries_every_figure_in_its_own_column():
    doc = check("paper-radio.toml")
    rows = [ln.split() for ln in format_report(doc).splitlines() if ln.startswith("  ")]
    for v in doc["vehicles"]:
        for key, ch in v["servo"].items():
            assert [
                v["name"],
                str(v["sysid"]),
                v["command_profile"],
                key,
                *f"{ch['rank_eq15']} = {ch['n_plus_p']}".split(),
                f"{ch['controllability_rank_eq14']}/{ch['n_plus_p']}",
                f"{ch['observability_rank']}/{ch['states']}",
                f"{ch['max_abs_z']:.4f}",
                f"{ch['max_real_s_per_s']:.2f}",
            ] in rows
    for ph in doc["phases"]:
        p, fl, eq = ph["pattern"], ph["field"], ph["equilibrium"]
        sets = "; ".join(s["text"] for s in fl["stationary_sets"]) or fl["regime_text"]
        assert [
            str(ph["index"]),
            f"{ph['start_s']:g}s",
            f"{p['rho_d']:g}",
            f"{p['mu']:g}",
            f"{fl['mu_star']:.3g}",
            fl["regime"],
            f"{eq['min_spacing_m']:.2f}m",
            f"{eq['safety_distance_m']:.2f}m",
            "SAFE" if eq["safe"] else "UNSAFE",
            *sets.split(),
        ] in rows
        m = ph["loop"]
        assert [
            str(ph["index"]),
            f"{m['stiffness_per_s']:.3g}/s",
            f"{m['crossover_rad_s']:.3f}rad/s",
            f"{m['phase_margin_deg']:+.1f}°",
        ] in rows


@pytest.mark.parametrize("name, code", [("paper-radio.toml", 0), ("paper.toml", 1)])
def test_the_command_prints_the_table_and_exits_by_the_checks(name, code, capsys):
    args = build_parser().parse_args(["check", "--fleet", str(EXAMPLES / name)])
    assert check_main(args) == code
    out = capsys.readouterr().out
    assert out == format_report(check(name)) + "\n"
    assert ("result: PASS" in out) is (code == 0) and ("[FAIL]" in out) is (code == 1)
    assert ("UNSAFE" in out) is (name == "paper.toml")  # the paper's cluster


def test_controllability_and_observability_matrices_are_python_controls():
    """The check builds ctrb/obsv itself (python-control costs 1.6 s to import): the same
    matrices, bit for bit, for both channels' Eq. 14 systems and for random ones."""
    import control

    from firmware_model.world.airframe import load_airframe
    from hil.preflight.vehicles import ctrb, obsv

    af = load_airframe()
    rng = np.random.default_rng(5)
    cases = [(ch.A, ch.B, ch.C) for ch in (af.lon, af.lat)]
    cases += [
        (rng.normal(size=(n, n)), rng.normal(size=(n, m)), rng.normal(size=(p, n)))
        for n, m, p in ((3, 1, 1), (6, 2, 3))
    ]
    for A, B, C in cases:
        assert ctrb(A, B).tobytes() == np.asarray(control.ctrb(A, B)).tobytes()
        assert obsv(A, C).tobytes() == np.asarray(control.obsv(A, C)).tobytes()


def _fit(sysid: int, lag_s: float, delay_s: float, r2: float):
    from gcs.heading_id import HeadingFit

    return HeadingFit(sysid, lag_s, delay_s, 1.0, 0.0, r2, 0.5, 1000, 100.0, 3.0, (-10.0, 10.0))


def test_identified_heading_responses_replace_the_assumed_lag_and_a_poor_fit_fails():
    fleet = load_fleet("examples/arduplane-sitl.toml")
    assumed = run_preflight(fleet)["loop"]
    fits = {"A": _fit(1, 0.1, 0.2, 0.9), "B": _fit(2, 0.6, 0.5, 0.3), "C": _fit(3, 0.3, 0.3, 0.8)}
    doc = run_preflight(fleet, heading_fits=fits)
    loop = doc["loop"]
    hr = loop["heading_response"]
    # B's response is the slowest, but its fit explains too little: the margin is closed on C's
    assert hr["vehicles"]["B"]["max_stiffness_per_s"] < hr["vehicles"]["C"]["max_stiffness_per_s"]
    assert hr["used"] == "C" and loop["lag_s"] == 0.3
    assert loop["max_stiffness_per_s"] == hr["vehicles"]["C"]["max_stiffness_per_s"]
    assert loop["max_stiffness_per_s"] != assumed["max_stiffness_per_s"]
    fit_checks = {
        c["name"].split(" ")[3]: c["pass"] for c in doc["checks"] if c["name"].startswith("heading response")
    }
    assert fit_checks == {"A": True, "B": False, "C": True} and doc["pass"] is False
