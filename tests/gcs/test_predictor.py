"""The station's vehicle model (gcs/predictor.py) against the emulated vehicle it predicts.

A report is taken from the vehicle's truth, commands are sent, and the vehicle flies on through
the command latency and the hold; the predictor, given only the report, the commands with
their effect times and the vehicle's published facts, must land near where the vehicle went.
The errors stated are what the model leaves out: the servo's own lag, the bank's transient.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from firmware_model.vehicle import VehicleBatch
from gcs.predictor import CommandHistory, FollowModel, predict, state_from_reports
from hil.compose import initial_conditions, station_config, vehicle_params
from hil.fleet import load_fleet

FLEET = Path(__file__).resolve().parents[2] / "examples" / "paper-radio.toml"


def _fleet():
    cfg = load_fleet(FLEET, overrides={"vehicles.avionics": "ideal", "link.mode": "direct"})
    vehicles = VehicleBatch(initial_conditions(cfg), vehicle_params(cfg), np.random.default_rng(1))
    return cfg, vehicles


def _fly(vehicles, seconds):
    for _ in range(int(round(seconds / vehicles.dt_s))):
        vehicles.tick()


def _hold(vehicles):
    t = vehicles.truth
    U = np.hypot(t.vel_ned_mps[:, 0], t.vel_ned_mps[:, 1])
    psi = np.arctan2(t.vel_ned_mps[:, 1], t.vel_ned_mps[:, 0])
    vehicles.set_setpoints(U, np.zeros(vehicles.n), np.full(vehicles.n, math.radians(-0.447)), psi)
    return U, psi


@pytest.mark.parametrize("dU, dpsi_deg", [(0.0, 0.0), (-0.25, 30.0), (0.25, -60.0), (-1.0, 90.0)])
def test_prediction_over_latency_and_hold_follows_the_vehicle(dU, dpsi_deg):
    cfg, vehicles = _fleet()
    model = FollowModel.from_facts(station_config(cfg).facts)
    U0, psi0 = _hold(vehicles)
    _fly(vehicles, 2.0)
    t = vehicles.truth
    t_report = vehicles.time_s
    pos, vel = t.pos_ned_m.copy(), t.vel_ned_mps.copy()
    latency, hold = 0.49, 1.0
    hist = CommandHistory(vehicles.n)
    U_cmd = np.hypot(vel[:, 0], vel[:, 1]) + dU
    psi_cmd = np.arctan2(vel[:, 1], vel[:, 0]) + math.radians(dpsi_deg)
    hist.add(t_report + latency, U_cmd, psi_cmd)
    _fly(vehicles, latency)  # the command is in flight: the vehicle keeps its previous setpoint
    vehicles.set_setpoints(U_cmd, np.zeros(vehicles.n), np.full(vehicles.n, math.radians(-0.447)), psi_cmd)
    _fly(vehicles, hold)
    state = state_from_reports(
        np.full(vehicles.n, t_report), pos, vel, np.full(vehicles.n, np.nan), np.zeros_like(vel), model
    )
    pred = predict(model, np.full(vehicles.n, t_report), *state, t_report + latency + hold, hist)
    err = np.linalg.norm(pred.pos_ned_m[:, :2] - vehicles.truth.pos_ned_m[:, :2], axis=1)
    travelled = np.linalg.norm(vehicles.truth.pos_ned_m[:, :2] - pos[:, :2], axis=1)
    # dead reckoning (the paper law's report handling) for comparison
    dr = pos[:, :2] + vel[:, :2] * (latency + hold)
    err_dr = np.linalg.norm(dr - vehicles.truth.pos_ned_m[:, :2], axis=1)
    assert travelled.min() > 15.0  # it really flew 1.5 s at ~12.5 m/s
    # measured: 0.0003 m straight, 0.30-0.32 m for the turns. At a turn's onset the model
    # leads the vehicle (it has no servo lag: the bank builds ~0.3 s later than the shaped
    # reference), so over a turn's first 1.5 s it is no better than dead reckoning (0.14-0.23 m)
    assert err.max() < 0.4, (err, err_dr)


def test_a_steady_turn_is_predicted_far_better_than_dead_reckoning():
    cfg, vehicles = _fleet()
    model = FollowModel.from_facts(station_config(cfg).facts)
    U0, psi0 = _hold(vehicles)
    psi_cmd = psi0 + math.radians(170.0)  # a long turn: the vehicles are in it for seconds
    theta = np.full(vehicles.n, math.radians(-0.447))
    vehicles.set_setpoints(U0, np.zeros(vehicles.n), theta, psi_cmd)
    _fly(vehicles, 3.0)
    prev_t, prev_vel = vehicles.time_s, vehicles.truth.vel_ned_mps.copy()
    _fly(vehicles, 1.0)
    t_report, pos, vel = vehicles.time_s, vehicles.truth.pos_ned_m.copy(), vehicles.truth.vel_ned_mps.copy()
    hist = CommandHistory(vehicles.n)
    hist.add(t_report - 3.0, U0, psi_cmd)
    horizon = 1.49
    _fly(vehicles, horizon)
    n = vehicles.n
    state = state_from_reports(np.full(n, t_report), pos, vel, np.full(n, prev_t), prev_vel, model)
    pred = predict(model, np.full(n, t_report), *state, t_report + horizon, hist)
    err = np.linalg.norm(pred.pos_ned_m[:, :2] - vehicles.truth.pos_ned_m[:, :2], axis=1)
    err_dr = np.linalg.norm(pos[:, :2] + vel[:, :2] * horizon - vehicles.truth.pos_ned_m[:, :2], axis=1)
    assert err_dr.min() > 2.0  # dead reckoning misses the turn by metres
    assert err.max() < 0.25 * err_dr.min(), (err, err_dr)


def test_turn_rate_is_estimated_from_two_reports():
    model = FollowModel(9.0, 17.0, 3.0, 0.25, math.radians(30), math.radians(15), 2.0)
    vel_prev = np.array([[12.5, 0.0, 0.0]])
    r = 0.3
    vel = np.array([[12.5 * math.cos(r * 0.5), 12.5 * math.sin(r * 0.5), 0.0]])
    _, _, _, rate, _ = state_from_reports(
        np.array([1.5]), np.zeros((1, 3)), vel, np.array([1.0]), vel_prev, model
    )
    assert rate[0] == pytest.approx(r)
    # clipped to the coordinated turn at the bank limit
    vel_fast = np.array([[0.0, 12.5, 0.0]])
    _, _, _, rate, _ = state_from_reports(
        np.array([1.5]), np.zeros((1, 3)), vel_fast, np.array([1.0]), vel_prev, model
    )
    assert rate[0] == pytest.approx(9.80665 * math.tan(math.radians(30)) / 12.5)


def test_from_facts_takes_the_most_conservative_vehicle():
    cfg = load_fleet(FLEET)
    facts = station_config(cfg).facts
    m = FollowModel.from_facts(facts)
    assert m.decel_mps2 == min(f.decel_max_mps2 for f in facts) > 0
    assert m.U_min_mps < m.U_max_mps
