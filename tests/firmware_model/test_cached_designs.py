"""The designs kept in the design cache (link/design_cache.py) are the designs themselves: the
servo's gains equal python-control's placement, the ZOH matrices scipy's expm, the observer's
gains the Riccati recursion's, bit for bit, read back from a cache filled by another process."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

import numpy as np
import pytest

from firmware_model.firmware import servo_design
from firmware_model.firmware.estimator_design import _internal_model, _periodic_gains, design_observer
from firmware_model.world.airframe import load_airframe
from link import design_cache

AF = load_airframe()


@pytest.fixture(scope="module")
def filled(tmp_path_factory):
    """A cache folder filled by a separate process (as a previous run would have)."""
    folder = tmp_path_factory.mktemp("design-cache")
    code = (
        "from firmware_model.firmware.servo_design import design_servo\n"
        "from firmware_model.firmware.estimator_design import design_observer\n"
        "from firmware_model.world.airframe import load_airframe\n"
        "for rate in (100.0, 50.0):\n"
        "    design_observer(design_servo(rate), load_airframe(), 5.0)\n"
    )
    env = {**os.environ, design_cache.CACHE_ENV: str(folder)}
    subprocess.run([sys.executable, "-c", code], check=True, env=env)
    return folder


@pytest.fixture
def cache(filled, monkeypatch):
    monkeypatch.setenv(design_cache.CACHE_ENV, str(filled))
    monkeypatch.setattr(design_cache, "_memo", {})
    servo_design._design_cached.cache_clear()
    yield filled
    servo_design._design_cached.cache_clear()


@pytest.mark.parametrize("rate", [100.0, 50.0])
def test_servo_gains_from_the_cache_equal_control_place(cache, rate):
    import control
    import scipy.linalg

    assert list(cache.glob("place-*.npz")), "the other process filled the cache"
    design = servo_design.design_servo(rate)
    dt = 1.0 / rate
    for servo, poles in ((design.lon, servo_design.LON_POLES), (design.lat, servo_design.LAT_POLES)):
        ch = servo.channel
        n, m = ch.B.shape
        p = ch.C.shape[0]
        M = np.zeros((n + m, n + m))
        M[:n, :n], M[:n, n:] = ch.A, ch.B
        E = scipy.linalg.expm(M * dt)
        Ad, Bd = E[:n, :n], E[:n, n:]
        assert servo.Ad.tobytes() == Ad.tobytes() and servo.Bd.tobytes() == Bd.tobytes()
        Ada = np.block([[Ad, np.zeros((n, p))], [dt * ch.C, np.eye(p)]])
        Bda = np.vstack([Bd, np.zeros((p, m))])
        Kd = _control_place(control, Ada, Bda, np.exp(np.asarray(poles) * dt))
        np.testing.assert_array_equal(servo.K1, Kd[:, :n])
        np.testing.assert_array_equal(servo.K2, Kd[:, n:])
        Aa, Ba = (
            np.block([[ch.A, np.zeros((n, p))], [ch.C, np.zeros((p, p))]]),
            np.vstack([ch.B, np.zeros((p, m))]),
        )
        Kc = _control_place(control, Aa, Ba, np.asarray(poles))
        np.testing.assert_array_equal(servo.K1_continuous, Kc[:, :n])
        np.testing.assert_array_equal(servo.K2_continuous, Kc[:, n:])


def _control_place(control, A, B, poles):
    with warnings.catch_warnings():  # YT's robustness iterations, not an error
        warnings.filterwarnings("ignore", message="Convergence was not reached")
        return np.asarray(control.place(A, B, poles))


def test_observer_gains_from_the_cache_equal_the_recursion(cache):
    assert list(cache.glob("observer-*.npz"))
    design = servo_design.design_servo(100.0)
    ob = design_observer(design, AF, 5.0)
    # the recursion run here, now, on the same matrices
    fresh = _periodic_gains(
        ob.Ad,
        np.vstack([ob.H_gyro, ob.H_accel]),
        np.diag([0.03**2, 0.03**2, 0.2**2, 0.2**2]),
        ob.H_gyro,
        np.eye(2) * 0.03**2,
        ob.H_gps,
        np.diag([0.15**2, 0.02**2]),
        _qd(ob.dt_s),
        ob.period_ticks,
        ob.accel_decimation,
        400,
    )
    for name, value in fresh.items():
        np.testing.assert_array_equal(getattr(ob, name), value, err_msg=name)
    np.testing.assert_array_equal(ob.Ad, _internal_model(design)[0])


def _qd(dt):
    from firmware_model.firmware.estimator_design import _I, NX, EstimatorParams

    p = EstimatorParams()
    q = np.zeros(NX)
    q[[_I["u"], _I["w"], _I["v"]]] = p.accel_noise_mps2**2
    q[[_I["p"], _I["q"], _I["r"]]] = p.angular_accel_noise_rps2**2
    q[[_I["theta"], _I["phi"], _I["psi"]]] = p.kinematic_noise_rps**2
    q[[_I["b_p"], _I["b_q"]]] = p.gyro_bias_walk_rps**2
    return np.diag(q * dt)


def test_a_placement_that_misses_its_poles_raises_even_from_the_cache(cache, monkeypatch):
    """The eigenvalue check runs on cached gains too: a cache file holding wrong gains raises."""
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    K = servo_design._place(A, B, [-1.0, -2.0])
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(A - B @ K).real), [-2.0, -1.0])
    (path,) = [p for p in cache.glob("place-*.npz") if np.load(p)["K"].shape == (1, 2)]
    np.savez(path, K=K * 2.0)
    monkeypatch.setattr(design_cache, "_memo", {})
    with pytest.raises(ValueError, match="pole placement missed"):
        servo_design._place(A, B, [-1.0, -2.0])
