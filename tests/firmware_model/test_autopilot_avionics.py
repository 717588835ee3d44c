"""AvionicsAutopilot closing the loop on the Eq. 17 airframe (dynamics.py, ZOH-discrete).

The references are shaped as the firmware shapes them (command_shaper.py); the ideal float
twin (autopilot_ideal.py) flies the same manoeuvre for comparison.
"""

import math

import numpy as np
import pytest

from firmware_model.autopilots.avionics import AvionicsAutopilot, AvionicsParams
from firmware_model.autopilots.ideal import IdealAutopilot
from firmware_model.firmware.command_shaper import CommandShaper, ShaperParams
from firmware_model.firmware.perturbation import perturbation_states
from firmware_model.firmware.servo_design import design_servo
from firmware_model.sensors.gps import GpsFix, GpsParams
from firmware_model.vehicle import VehicleParams
from firmware_model.world.airframe import load_airframe
from firmware_model.world.dynamics import AirframeDynamics

AF = load_airframe()
DESIGN = design_servo(100.0, AF)
ORIGIN = VehicleParams().origin_lla


def fly(kind, T, setpoints, n=3, seed=1, params=None):
    """Fly T seconds; ``setpoints(t) -> (U, psi)``. Returns per-tick logs."""
    dyn = AirframeDynamics(AF, n, 0.01, np.tile([0.0, 0.0, -100.0], (n, 1)), np.linspace(0, 1, n))
    if kind == "avionics":
        ap = AvionicsAutopilot(DESIGN, AF, n, np.random.default_rng(seed), ORIGIN, params=params)
    else:
        ap = IdealAutopilot(DESIGN, AF, n)
    ap.reset(dyn.truth)
    sh = CommandShaper(n, 0.01, ShaperParams())
    sh.reset(
        dyn.truth.airspeed_mps.copy(), dyn.truth.euler_rad[:, 1].copy(), dyn.truth.euler_rad[:, 2].copy()
    )
    ref = np.zeros((n, 4))
    psi0 = dyn.truth.euler_rad[:, 2].copy()
    log = {"x": [], "surf": [], "cmd": [], "est": [], "fix_seq": []}
    for _k in range(int(round(T * 100))):
        t = dyn.time_s
        U, dpsi = setpoints(t)
        sh.update(np.full(n, U), np.full(n, AF.theta0_rad), psi0 + dpsi)
        ref[:] = np.stack([sh.U_ref, sh.theta_ref - AF.theta0_rad, sh.phi_ref, sh.psi_ref], axis=1)
        cmd, surf = ap.step(dyn.truth, ref, t)
        dyn.step(surf)
        log["x"].append(perturbation_states(dyn.truth, AF))
        log["surf"].append(np.array(surf))
        log["cmd"].append(np.array(cmd))
        log["est"].append(np.array(ap.estimate))
        fix = getattr(ap, "latest_fix", None)
        log["fix_seq"].append(-1 if fix is None else fix.fix_seq)
    out = {k: np.array(v) for k, v in log.items()}
    out["psi0"] = psi0
    out["ap"] = ap
    return out


def heading_step(t):
    return AF.U0_mps, (math.radians(90.0) if t >= 1.0 else 0.0)


def speed_step(t):
    return (14.5 if t >= 1.0 else AF.U0_mps), 0.0


@pytest.fixture(scope="module")
def heading_runs():
    return fly("avionics", 20.0, heading_step), fly("ideal", 20.0, heading_step)


def test_heading_step_is_stable_and_tracks(heading_runs):
    av, ideal = heading_runs
    psi = av["x"][:, :, 8] - av["psi0"]
    psi = np.remainder(psi + math.pi, 2 * math.pi) - math.pi
    target = math.radians(90.0)
    assert np.abs(psi[-1] - target).max() < math.radians(1.5)
    assert np.abs(psi[-300:] - target).max() < math.radians(2.0)  # settled for the last 3 s
    assert psi.max() < target + math.radians(5.0)  # no large overshoot
    phi = av["x"][:, :, 7]
    assert np.abs(phi).max() < math.radians(40.0)  # bank stays near the 30 deg shaper limit
    assert np.abs(phi[-200:]).max() < math.radians(3.0)  # wings level again
    # the emulated avionics fly close to the paper's ideal-sensor float servo
    psi_i = np.remainder(ideal["x"][:, :, 8] - ideal["psi0"] + math.pi, 2 * math.pi) - math.pi
    assert np.abs(psi - psi_i).max() < math.radians(4.0)
    assert np.abs(av["x"][-1, :, 0]).max() < 0.2  # speed held


def test_speed_step_is_stable_and_tracks():
    av = fly("avionics", 16.0, speed_step)
    U = AF.U0_mps + av["x"][:, :, 0]
    assert np.abs(U[-1] - 14.5).max() < 0.25
    assert np.abs(U[-300:] - 14.5).max() < 0.35
    assert U.max() < 15.0
    psi = av["x"][:, :, 8] - av["psi0"]
    assert np.abs(psi).max() < math.radians(3.0)  # heading held through the speed change
    theta = av["x"][:, :, 3]
    assert np.abs(theta[-300:]).max() < math.radians(3.0)


def test_outputs_are_pwm_quantized_within_limits(heading_runs):
    av, _ = heading_runs
    ap = av["ap"]
    surf, cmd = av["surf"], av["cmd"]
    lo, hi = AF.surface_min, AF.surface_max
    assert np.all(surf >= lo - 1e-12) and np.all(surf <= hi + 1e-12)
    steps = (surf - lo) / ap.pwm.si_per_count
    assert np.max(np.abs(steps - np.rint(steps))) < 1e-6  # on the 1536-step PWM grid
    sat = (cmd < lo) | (cmd > hi)  # where the command was beyond a limit, the output sits on it
    assert np.all(np.isclose(surf[sat], np.broadcast_to(np.where(cmd > hi, hi, lo), cmd.shape)[sat]))
    inside = ~sat
    assert np.all(
        np.abs(surf[inside] - cmd[inside]) <= 0.51 * np.broadcast_to(ap.pwm.si_per_count, cmd.shape)[inside]
    )
    assert np.mean(sat) < 0.05  # the shaped references keep the surfaces off their limits


def test_estimate_and_latest_fix(heading_runs):
    av, _ = heading_runs
    ap = av["ap"]
    assert ap.estimate.shape == (3, 9)
    err = av["est"] - av["x"]
    err[:, :, 8] = np.remainder(err[:, :, 8] + math.pi, 2 * math.pi) - math.pi
    rms = np.sqrt((err[100:] ** 2).mean(axis=(0, 1)))
    assert rms[3] < 0.01 and rms[7] < 0.01 and rms[8] < 0.02  # theta, phi, psi (rad)
    seq = av["fix_seq"]
    assert seq[0] == -1  # nothing before the first fix's latency has passed
    first = int(np.argmax(seq >= 0))
    assert first == 10  # epoch 0.0 s + 0.1 s latency
    assert seq[-1] == 99  # one fix per 0.2 s: epoch 19.8 s is available at 19.9 s <= 19.99 s
    assert np.all(np.diff(seq[first:]) >= 0) and np.all(np.diff(seq[first:]) <= 1)
    assert isinstance(ap.latest_fix, GpsFix)
    assert ap.latest_fix.pos_ned_m.shape == (3, 3)


def test_seeded_runs_repeat_and_kernels_match_reference():
    a = fly("avionics", 3.0, heading_step, seed=9)
    b = fly("avionics", 3.0, heading_step, seed=9)
    c = fly("avionics", 3.0, heading_step, seed=9, params=AvionicsParams(use_kernels=False))
    d = fly("avionics", 3.0, heading_step, seed=10)
    assert np.array_equal(a["surf"], b["surf"])
    assert np.array_equal(a["surf"], c["surf"]) and np.array_equal(a["est"], c["est"])
    assert not np.array_equal(a["surf"], d["surf"])


def test_fleet_flies_with_emulated_avionics():
    from firmware_model.vehicle import InitialCondition, VehicleBatch, VehicleParams

    fleet = VehicleBatch(
        [InitialCondition((0.0, 0.0, -100.0), 0.0), InitialCondition((0.0, 20.0, -100.0), 0.5)],
        VehicleParams(avionics="emulated"),
        np.random.default_rng(3),
    )
    fleet.set_setpoints(np.full(2, 13.0), np.zeros(2), np.full(2, AF.theta0_rad), np.array([0.3, 0.2]))
    for _ in range(300):
        fleet.tick()
    fix = fleet.latest_fix(0)
    assert fix is not None and fix.fix_seq >= 10
    x = perturbation_states(fleet.truth, AF)
    assert np.all(np.abs(x[:, 7]) < math.radians(35))
    assert np.all(np.isfinite(fleet.surf))


def test_integer_sine_table_is_accurate():
    from firmware_model.firmware.nav_filter import SINE_MAX_ERROR, sincos_q16

    a = np.linspace(-7.0, 7.0, 4001)
    s, c = sincos_q16(np.floor(a * 2**16 + 0.5))
    assert np.abs(s / 2**16 - np.sin(a)).max() <= SINE_MAX_ERROR
    assert np.abs(c / 2**16 - np.cos(a)).max() <= SINE_MAX_ERROR


def fly_reports(params=None, T=20.0, seed=4):
    """Turning flight; per new report: (report - truth now, raw fix - truth at its validity,
    report velocity - truth velocity)."""
    n = 3
    dyn = AirframeDynamics(AF, n, 0.01, np.tile([0.0, 0.0, -100.0], (n, 1)), np.zeros(n))
    ap = AvionicsAutopilot(DESIGN, AF, n, np.random.default_rng(seed), ORIGIN, params=params)
    ap.reset(dyn.truth)
    sh = CommandShaper(n, 0.01, ShaperParams())
    sh.reset(dyn.truth.airspeed_mps.copy(), dyn.truth.euler_rad[:, 1].copy(), np.zeros(n))
    history, rep, raw, vel = {}, [], [], []
    last = None
    for k in range(int(round(T * 100))):
        t = dyn.time_s
        history[k] = dyn.truth.pos_ned_m.copy()
        sh.update(np.full(n, AF.U0_mps), np.full(n, AF.theta0_rad), np.full(n, 0.6 if t > 2.0 else 0.0))
        ref = np.stack([sh.U_ref, sh.theta_ref - AF.theta0_rad, sh.phi_ref, sh.psi_ref], axis=1)
        ap.step(dyn.truth, ref, t)
        f = ap.latest_fix
        if f is not None and f is not last:
            last = f
            rep.append(f.pos_ned_m - history[int(round(f.time_s * 100))])  # at its validity
            vel.append(f.vel_ned_mps - dyn.truth.vel_ned_mps)
            g = ap.latest_gps_fix
            raw.append(g.pos_ned_m - history[int(round(g.time_s * 100))])
        dyn.step(ap.pwm.to_si(ap.pwm_counts))
    return np.array(rep), np.array(raw), np.array(vel), ap


def test_position_report_smooths_the_gps_jitter_and_keeps_its_slow_error():
    # the independent error (common_fraction 0): its fix-to-fix jitter is what the filter smooths
    rep, raw, vel, ap = fly_reports(AvionicsParams(gps=GpsParams(common_fraction=0.0)))
    assert len(rep) == 100 and ap.nav.fixes_used == 100  # one report per fix (epochs 0..19.8 s)
    jitter_rep = np.std(np.diff(rep[10:], axis=0), axis=(0, 1))
    jitter_raw = np.std(np.diff(raw[10:], axis=0), axis=(0, 1))
    # the raw fix-to-fix error steps: about 0.18 m (N, E) and 0.27 m (D), plus quantization
    assert np.all(jitter_raw[:2] > 0.12) and jitter_raw[2] > 0.2
    assert np.all(jitter_rep < 0.35 * jitter_raw)
    # the slow error is kept: the report follows the GPS, not the truth
    assert np.abs(rep[-20:] - raw[-20:]).mean() < 1.0
    # dead-reckoning velocity (estimator attitude, heading and airspeed, rotated to NED)
    assert np.sqrt(np.mean(vel[10:] ** 2)) < 0.3


def test_raw_report_is_the_gps_fix():
    from firmware_model.firmware.nav_filter import PositionReportParams

    rep, raw, _, ap = fly_reports(AvionicsParams(report=PositionReportParams(filtered=False)), T=3.0)
    assert ap.latest_fix is ap.latest_gps_fix
    np.testing.assert_array_equal(rep[1:], raw[1:])  # the report taken at its own validity time
    with pytest.raises(ValueError, match="horizontal_time_constant_s"):
        PositionReportParams(horizontal_time_constant_s=0.0)
