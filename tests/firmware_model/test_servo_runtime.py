"""The float servo runtime: velocity form equals Eq. 16, anti-windup, heading wrap."""

import numpy as np

from firmware_model.firmware.servo import FloatServo
from firmware_model.firmware.servo_design import design_servo
from link.units import wrap_pi


def test_velocity_form_equals_position_form_when_unsaturated(rng):
    d = design_servo(100.0)
    s = d.lat
    n = 4
    servo = FloatServo(s, n, wrap_outputs=(False, False))
    servo.u_min = np.full(2, -1e9)
    servo.u_max = np.full(2, 1e9)
    x = rng.normal(0, 0.05, (n, 5))
    ref = rng.normal(0, 0.05, (n, 2))
    servo.reset(x, ref)
    sigma = np.zeros((n, 2))
    servo.u_prev = -x @ s.K1.T  # the position form's value with sigma = 0
    e_prev = x[:, [3, 4]] - ref
    for _ in range(50):
        sigma += s.dt_s * e_prev
        x = x + rng.normal(0, 0.01, x.shape)
        _, u = servo.update(x, ref)
        expected = -x @ s.K1.T - sigma @ s.K2.T
        np.testing.assert_allclose(u, expected, atol=1e-9)
        e_prev = x[:, [3, 4]] - ref


def test_saturated_input_stops_the_integral_growing():
    d = design_servo(100.0)
    servo = FloatServo(d.lon, 1)
    x = np.zeros((1, 4))
    servo.reset(x, np.zeros((1, 2)))
    ref = np.array([[5.0, 0.0]])  # a large speed error held (x frozen)
    history = []
    for _ in range(500):
        u_cmd, u = servo.update(x, ref)
        history.append(u_cmd.copy())
    assert np.all(u <= d.lon.channel.u_max + 1e-12) and np.all(u >= d.lon.channel.u_min - 1e-12)
    # velocity form: the command is the held (saturated) value plus one tick's increment,
    # so it stops growing once the input sits on its limit instead of winding up
    e = x[:, [0, 3]] - ref
    increment = -(e @ (d.lon.K2 * d.lon.dt_s).T)
    assert u[0, 1] == d.lon.channel.u_max[1]  # the thrust sits on its limit
    np.testing.assert_allclose(history[-1][0, 1] - u[0, 1], increment[0, 1], atol=1e-12)
    np.testing.assert_allclose(history[100][0, 1], history[-1][0, 1], atol=1e-12)


def test_heading_error_wraps_through_pi():
    d = design_servo(100.0)
    servo = FloatServo(d.lat, 1, wrap_outputs=(False, True), wrap_states=(False,) * 4 + (True,))
    x = np.array([[0, 0, 0, 0, np.pi - 0.01]])
    servo.reset(x, np.array([[0.0, -np.pi + 0.01]]))
    # psi - psi_ref = 2 pi - 0.02 rad: wrapped, the error is -0.02 rad (the short way round)
    assert servo.e_prev[0, 1] == np.float64(servo.e_prev[0, 1])
    np.testing.assert_allclose(servo.e_prev[0, 1], -0.02, atol=1e-12)
    # the state difference across the +-pi seam is wrapped too: no kick from K1
    x2 = np.array([[0, 0, 0, 0, -np.pi + 0.005]])
    u_cmd, _ = servo.update(x2, np.array([[0.0, -np.pi + 0.01]]))
    assert np.all(np.abs(u_cmd) < 1.0)
    np.testing.assert_allclose(wrap_pi(np.array([3 * np.pi, -3 * np.pi, 0.5])), [np.pi, np.pi, 0.5])


def test_a_servo_never_reset_starts_from_rest_at_trim(rng):
    """Before any reset the servo is at x = 0, no error history and trim input (u = 0):
    its first update is the one a servo reset to those values gives."""
    d = design_servo(100.0)
    x = rng.normal(0, 0.05, (3, 5))
    ref = rng.normal(0, 0.05, (3, 2))
    fresh = FloatServo(d.lat, 3, wrap_outputs=(False, True), wrap_states=(False,) * 4 + (True,))
    reset = FloatServo(d.lat, 3, wrap_outputs=(False, True), wrap_states=(False,) * 4 + (True,))
    reset.reset(np.zeros((3, 5)), np.zeros((3, 2)))
    # the same state too, as fused callers read it (kernel_state): one error per output
    for a, b in zip(fresh.kernel_state()[7:], reset.kernel_state()[7:]):
        assert a.shape == b.shape and a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)
    assert fresh.e_prev.shape == (3, 2)
    for _ in range(3):
        u_cmd_f, u_f = fresh.update(x, ref)
        u_cmd_r, u_r = reset.update(x, ref)
        assert u_f.shape == u_cmd_f.shape == (3, 2)
        np.testing.assert_array_equal(u_cmd_f, u_cmd_r)
        np.testing.assert_array_equal(u_f, u_r)
        x = x + rng.normal(0, 0.01, x.shape)


def test_reset_keeps_no_reference_to_the_callers_arrays(rng):
    d = design_servo(100.0)
    servo = FloatServo(d.lon, 2)
    x0 = rng.normal(0, 0.05, (2, 4))
    u0 = np.array([[0.01, 1.0], [-0.02, 2.0]])
    x0_before, u0_before = x0.copy(), u0.copy()
    servo.reset(x0, np.zeros((2, 2)), u0)
    for _ in range(3):
        servo.update(x0_before + rng.normal(0, 0.01, x0.shape), np.zeros((2, 2)))
    np.testing.assert_array_equal(x0, x0_before)  # the servo's state history is its own
    np.testing.assert_array_equal(u0, u0_before)


def test_an_integer_trim_input_is_taken_as_float():
    """reset(u=...) with integers (say, a throttle trim of 2) continues in float: the first
    updates are the same as from the float trim."""
    d = design_servo(100.0)
    x = np.zeros((1, 4))
    x1 = np.array([[0.3, -0.1, 0.02, 0.01]])
    a, b = FloatServo(d.lon, 1), FloatServo(d.lon, 1)
    a.reset(x, np.zeros((1, 2)), np.array([[0, 2]]))
    b.reset(x, np.zeros((1, 2)), np.array([[0.0, 2.0]]))
    for x_k in (x1, 2 * x1):
        np.testing.assert_array_equal(a.update(x_k, np.zeros((1, 2)))[1], b.update(x_k, np.zeros((1, 2)))[1])


def test_an_integer_state_and_reference_at_reset_are_taken_as_float():
    """reset(x, y_ref) with integer arrays (a vehicle at rest, a whole-number reference)
    keeps its state and error history in float: the updates match the float reset's. (Before
    the fix the error history was an integer array and each stored error was truncated: the
    second update's elevator differed by 0.6 mrad.)"""
    d = design_servo(100.0)
    x1 = np.array([[0.3, -0.1, 0.02, 0.01]])
    a, b = FloatServo(d.lon, 1), FloatServo(d.lon, 1)
    a.reset(np.zeros((1, 4), dtype=np.int64), np.array([[1, 0]]))
    b.reset(np.zeros((1, 4)), np.array([[1.0, 0.0]]))
    assert a.x_prev.dtype == a.e_prev.dtype == np.float64
    for x_k in (x1, 2 * x1, 3 * x1):
        np.testing.assert_array_equal(a.update(x_k, np.zeros((1, 2)))[1], b.update(x_k, np.zeros((1, 2)))[1])


def test_wrap_flags_given_as_0_and_1_mark_only_the_flagged_output():
    """wrap_outputs=(0, 1) means "wrap the second output only", as (False, True) does: the
    first output's error of 4 rad is kept, the second's 2 pi - 0.02 is wrapped to -0.02."""
    d = design_servo(100.0)
    servo = FloatServo(d.lat, 1, wrap_outputs=(0, 1), wrap_states=(0, 0, 0, 0, 1))
    out0 = d.lat.channel.states.index(d.lat.channel.outputs[0])
    x = np.zeros((1, 5))
    x[0, out0] = 4.0
    x[0, 4] = np.pi - 0.01
    servo.reset(x, np.array([[0.0, -np.pi + 0.01]]))
    np.testing.assert_allclose(servo.e_prev[0], [4.0, -0.02], atol=1e-12)


def test_without_wrap_states_no_state_difference_is_wrapped():
    """By default no state is an angle: a 4 rad step of a state between two ticks is taken
    whole by K1 (wrapped, it would be 4 - 2 pi), as in the position form u = -K1 x."""
    d = design_servo(100.0)
    plain = FloatServo(d.lon, 1)
    x0 = np.zeros((1, 4))
    plain.reset(x0, np.zeros((1, 2)))
    x1 = x0.copy()
    x1[0, 0] = 4.0
    u_cmd, _ = plain.update(x1, np.zeros((1, 2)))
    # velocity form, one tick: u = u_prev - K1 (x1 - x0) - K2 dt e_prev, with e_prev = 0
    np.testing.assert_allclose(u_cmd[0], -(d.lon.K1 @ (x1 - x0)[0]), rtol=1e-12)
