"""Preflight question 4, the link budget (``link.budget.compute`` on the fleet's ``[link]`` keys),
and what connecting ground software costs on that channel: QGroundControl's connect sequence,
measured through link-emu's radio model by ``tools/qgc_connect.py`` and kept in
``qgc_connect.json`` beside this module (shown when the fleet's radio has the measured bit rate)."""

from __future__ import annotations

import json
from pathlib import Path

from hil.preflight.checks import Check
from link import budget as bud

CONNECT_RECORD = Path(__file__).with_name("qgc_connect.json")


def connect_record(air_bps: float) -> dict | None:
    """The measured connect figures for a channel of ``air_bps`` (None: none measured there)."""
    try:
        doc = json.loads(CONNECT_RECORD.read_text())
    except (OSError, ValueError):
        return None
    return doc if float(doc.get("air_bps", -1)) == float(air_bps) else None


def budget_config(fleet) -> bud.BudgetConfig:
    """The budget of the fleet's ``[link]`` keys at the fleet's guidance rate (built with it)."""
    return fleet.link.budget


def link_analysis(fleet) -> tuple[dict, list[Check], bud.BudgetReport]:
    cfg = budget_config(fleet)
    rep = bud.compute(cfg)
    applies = fleet.link.mode == "radio"
    doc = {
        "mode": fleet.link.mode,
        "applies": applies,
        "reason": "the station's guidance and the reports share the radio channel"
        if applies
        else f"[link] mode = {fleet.link.mode!r}: no radio between station and vehicles; the figures are "
        "what these rates would cost over the fleet's radio",
        "air_bps": cfg.radio.air_bps,
        "uart_baud": cfg.radio.uart_baud,
        "n_vehicles": cfg.n_vehicles,
        "guidance_rate_hz": cfg.guidance_rate_hz,
        "utilisation": rep.utilisation,
        "utilisation_zero_overhead": rep.utilisation_zero_overhead,
        "max_utilisation": cfg.max_utilisation,
        "headroom": rep.headroom,
        "verdict": rep.verdict,
        "max_rate_hz": rep.max_rate_hz,
        "max_rate_design_hz": rep.max_rate_design_hz,
        "latency_s": rep.latency,
        "ground_connect": connect_record(cfg.radio.air_bps),
    }
    checks = []
    if applies:
        checks.append(
            Check(
                "link budget: channel utilisation within the design limit",
                rep.utilisation,
                cfg.max_utilisation,
                "<=",
                "",
                f"verdict {rep.verdict}; {cfg.n_vehicles} vehicles at "
                f"{cfg.guidance_rate_hz:g} Hz, {cfg.radio.air_bps:g} bps",
            )
        )
    return doc, checks, rep
