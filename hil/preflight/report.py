"""The preflight document of ``hil.preflight_check.run_preflight`` as a readable table."""

from __future__ import annotations

from link.text_table import text_table


def _num(x, fmt: str = ".3g", none: str = "-") -> str:
    return none if x is None else format(x, fmt)


def format_report(doc: dict) -> str:
    """The document of :func:`run_preflight` as readable text, its tables laid out by rich
    (``link.text_table``)."""
    f = doc["fleet"]
    L: list[str] = []
    add = L.append
    add(
        f"gcs check: fleet {f['name']} ({f['source']}): {f['vehicles']} vehicles, avionics {f['avionics']} at "
        f"{f['loop_rate_hz']:g} Hz, guidance {f['guidance_rate_hz']:g} Hz (law {f['law']}, positions "
        f"{f['position_source']}), link {f['link_mode']}"
    )
    add("")
    v0 = doc["vehicles"][0]
    add("Vehicles: the robust servo, Eqs. 9-16 (firmware_model/firmware/servo_design.py)")
    add(f"  autopilot {v0['avionics']!r}: {v0['autopilot']}")
    add(f"  applies: {v0['applies']}")
    L += text_table(
        (
            "vehicle",
            "sysid",
            "profile",
            "channel",
            "Eq.15 rank",
            "ctrb Eq.14",
            "obsv (A,C)",
            "max|z|",
            "max Re s",
        ),
        [
            (
                v["name"],
                v["sysid"],
                v["command_profile"],
                key,
                f"{ch['rank_eq15']} = {ch['n_plus_p']}",
                f"{ch['controllability_rank_eq14']}/{ch['n_plus_p']}",
                f"{ch['observability_rank']}/{ch['states']}",
                f"{ch['max_abs_z']:.4f}",
                f"{ch['max_real_s_per_s']:.2f}",
            )
            for v in doc["vehicles"]
            for key, ch in v["servo"].items()
        ],
        right=(1, 4, 5, 6, 7, 8),
    )
    for profile in dict.fromkeys(v["command_profile"] for v in doc["vehicles"]):
        note = next(v["command_profile_note"] for v in doc["vehicles"] if v["command_profile"] == profile)
        if note:
            who = ", ".join(v["name"] for v in doc["vehicles"] if v["command_profile"] == profile)
            add(f"  command profile {profile!r} ({who}): {note}")
    cl = v0["closed_loop"]
    add(
        f"  closed loop as flown ({cl['gains']} gains, both channels): max|z| {cl['max_abs_z']:.5f}, max Re s "
        f"{cl['max_real_s_per_s']:.3f} 1/s: {'stable' if cl['stable'] else 'UNSTABLE'}"
    )
    ob = v0["observer"]
    if ob is not None:
        add(
            f"  estimator ({ob['states']} states; {ob['measurements']}): observability rank "
            f"{ob['observability_rank']}/{ob['states']} (gyro alone {ob['observability_rank_gyro_only']}), "
            f"error spectral radius per {ob['fix_period_s']:g} s fix {ob['error_spectral_radius_per_fix']:.4f} "
            f"(slowest time constant {_num(ob['slowest_time_constant_s'], '.1f')} s): "
            f"{'converges' if ob['converges'] else 'DIVERGES'}"
        )
    add("")
    add(
        "Phases: the field's stationary sets for one vehicle (Eqs. 6-7, gcs/field_analysis.py) and the "
        "equilibrium spacing with repulsion (Eq. 8, gcs/preflight.py)"
    )
    rows = []
    for ph in doc["phases"]:
        p, fl, eq = ph["pattern"], ph["field"], ph["equilibrium"]
        rows.append(
            (
                ph["index"],
                f"{ph['start_s']:g}s",
                f"{p['rho_d']:g}",
                f"{p['mu']:g}",
                _num(fl["mu_star"], ".3g"),
                fl["regime"],
                _num(eq["min_spacing_m"], ".2f", "inf") + "m",
                f"{eq['safety_distance_m']:.2f}m",
                "SAFE" if eq["safe"] else "UNSAFE",
                "; ".join(s["text"] for s in fl["stationary_sets"]) or fl["regime_text"],
            )
        )
    L += text_table(
        ("phase", "from", "rho_d", "mu", "mu*", "regime", "spacing", "safety", "", "stationary sets"),
        rows,
        right=(0, 1, 2, 3, 4, 6, 7),
    )
    e0 = doc["phases"][0]["equilibrium"]
    add(f"  {e0['safety_derivation']} (the fleet's worst pair, gcs/safety.py); mu* = C_h L_e / (2 C_e)")
    for ph in doc["phases"]:
        fl = ph["field"]
        fold = f", subcritical fold at mu = {fl['mu_fold']:.4g}" if fl["mu_fold"] is not None else ""
        rho = ", ".join(f"{r:.2f}" for r in ph["equilibrium"]["rho_m"])
        add(f"  phase {ph['index']}: {fl['regime_text']}{fold}; equilibrium rho {rho} m")
    add("")
    lk = doc["link"]
    add(
        f"Link budget (link/budget.py): {lk['n_vehicles']} vehicles at {lk['guidance_rate_hz']:g} Hz over "
        f"{lk['air_bps']:g} bps" + ("" if lk["applies"] else f" (n/a: {lk['reason']})")
    )
    add(
        f"  utilisation {lk['utilisation'] * 100:.1f} % of the channel (zero overhead "
        f"{lk['utilisation_zero_overhead'] * 100:.1f} %), design limit {lk['max_utilisation'] * 100:.0f} %: "
        f"{lk['verdict']}; largest guidance rate {lk['max_rate_design_hz']:.3f} Hz at the limit"
    )
    gc = lk.get("ground_connect")
    if gc:
        times = ", ".join(
            f"{n} vehicle{'s' if n != '1' else ''} {t:.1f} s"
            for n, t in gc["connect_s"].items()
            if t is not None
        )
        late = sorted({s for steps in gc["timed_out"].values() for s in steps})
        add(
            f"  QGroundControl's connect over this channel: {times} from the first HEARTBEAT "
            f"(measured through link-emu, {gc['fleet']}, tools/qgc_connect.py); steps timed out: "
            f"{', '.join(late) or 'none'}"
        )
    add("")
    lp = doc["loop"]
    add(f"Guidance loop (gcs/preflight.py loop_margin, {lp['min_margin_deg']:g} deg design margin)")
    add(f"  hold {lp['hold_s']:.3f} s (1 / guidance rate)")
    add(f"  command latency {lp['command_latency_s']:.3f} s: {lp['command_latency_source']}")
    ages = ", ".join(f"{k} {v:.3f}" for k, v in lp["report_age_per_vehicle_s"].items())
    add(f"  report age {lp['report_age_s']:.3f} s mean ({ages} s): {lp['report_age_source']}")
    hr = lp.get("heading_response")
    if hr is None:
        add(f"  vehicle lag {lp['lag_s']:.2f} s (1 / heading gain {lp['heading_gain_per_s']:g} 1/s)")
    else:
        add(f"  heading response identified from the flight log: {hr['model']}")
        for name, v in hr["vehicles"].items():
            add(
                f"    {name} (sysid {v['sysid']}): {v['text']}; largest stiffness {v['max_stiffness_per_s']:.3f} 1/s"
            )
        add(
            f"  the loop closed on {hr['used']}'s (the slowest of the fits with R^2 >= {hr['min_r2']:g}): "
            f"the station's heading loop k_psi "
            f"{hr['k_psi_per_s']:g} 1/s around its roll lag and delay, in place of the assumed "
            f"{1.0 / lp['heading_gain_per_s']:.2f} s first-order heading lag"
        )
    if lp["stiffness_per_s"] is None:
        add("  no phase has a stable pattern with positive stiffness: no loop to close")
    else:
        add(
            f"  delay {lp['delay_s']:.3f} s = report age + command latency + hold / 2 (no prediction credited)"
        )
        rows = []
        for ph in doc["phases"]:
            m = ph.get("loop")
            if m is None:
                rows.append((ph["index"], "-", "", ""))
                continue
            rows.append(
                (
                    ph["index"],
                    f"{m['stiffness_per_s']:.3g}/s",
                    f"{m['crossover_rad_s']:.3f}rad/s",
                    f"{m['phase_margin_deg']:+.1f}°" + ("" if m["stable"] else " UNSTABLE"),
                )
            )
        L += text_table(("phase", "stiffness", "crossover", "margin"), rows, right=(0, 1, 2, 3))
        add(
            f"  largest stiffness with {lp['min_margin_deg']:g} deg: {lp['max_stiffness_per_s']:.3f} 1/s; "
            f"the stiffest phase ({lp['stiffest_phase']}) has {lp['stiffness_per_s']:.3g} 1/s"
        )
        w = lp["worst_vehicle"]
        add(
            f"  oldest reports ({w['name']}, {w['report_age_s']:.3f} s): delay {w['delay_s']:.3f} s, margin "
            f"{w['phase_margin_deg']:+.1f} deg, largest stiffness {w['max_stiffness_per_s']:.3f} 1/s"
        )
        ex = lp["if_prediction_exact"]
        if ex is not None:
            add(
                f"  law link predicts over {lp['prediction_span_s']:.3f} s (not credited); were it exact: delay "
                f"{ex['delay_s']:.3f} s, margin {ex['phase_margin_deg']:+.1f} deg, largest stiffness "
                f"{ex['max_stiffness_per_s']:.3f} 1/s"
            )
    add("")
    add("Checks")
    for c in doc["checks"]:
        value = _num(c["value"], ".4g")
        threshold = _num(c["threshold"], ".4g")
        unit = f" {c['unit']}" if c["unit"] else ""
        add(
            f"  [{'PASS' if c['pass'] else 'FAIL'}] {c['name']}: {value}{unit} (needs {c['relation']} {threshold}{unit}"
            + (f"; {c['detail']})" if c["detail"] else ")")
        )
    failed = sum(1 for c in doc["checks"] if not c["pass"])
    add(
        f"result: {'PASS' if doc['pass'] else 'FAIL'} ({len(doc['checks']) - failed} of {len(doc['checks'])} "
        f"checks pass)"
    )
    return "\n".join(L)
