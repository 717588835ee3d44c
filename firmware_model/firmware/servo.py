"""Floating-point runtime of the discrete Davison servo (Eq. 16), batched over n vehicles.

The design (``servo_design.py``) gives ``u[k] = -K1 x[k] - K2 sigma[k]`` with
``sigma[k+1] = sigma[k] + dt e[k]``, e = y - y_d (Eq. 11). We run it in *velocity form*,
the exact difference of that law::

    u[k] = u[k-1] - K1 (x[k] - x[k-1]) - K2 dt e[k-1]

Why this form:

- **Heading.** Only differences of psi enter through K1, and the heading error is wrapped to
  (-pi, pi] before it enters the integrator (ERRATA "Heading error"), so large and wrapping
  headings in formation flight never reach the gains as absolute angles.
- **Anti-windup.** ``u[k-1]`` is the *saturated* value that was applied, so while an input
  sits on its limit the integral stops growing in that direction (velocity-form clamping).
  The value reported as commanded (``u_cmd``) is the one before saturation.

The fixed-point twin that the SH7145F runs is ``servo_fixed.py``; both share this contract.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from firmware_model.firmware.servo_design import ChannelServo
from link.units import wrap_pi


@njit(cache=True)
def _velocity_form_kernel(
    x, y_ref, x_prev, e_prev, u_prev, K1T, K2dtT, out_idx, wrap_out, wrap_state, u_min, u_max, u_cmd
):
    """u = u_prev - K1 dx - K2 dt e_prev, saturated; updates x_prev, e_prev, u_prev in place.

    The angle wraps are ``link.units.wrap_pi`` written inline (numba cannot call the numpy one)."""
    n, nx = x.shape
    two_pi = 2.0 * np.pi
    for i in range(n):
        for j in range(2):
            acc = u_prev[i, j]
            for k in range(nx):
                d = x[i, k] - x_prev[i, k]
                if wrap_state[k]:
                    d = np.pi - ((np.pi - d) % two_pi)
                acc -= d * K1T[k, j]
            for k in range(2):
                acc -= e_prev[i, k] * K2dtT[k, j]
            u_cmd[i, j] = acc
        for j in range(2):
            v = u_cmd[i, j]
            if v < u_min[j]:
                v = u_min[j]
            elif v > u_max[j]:
                v = u_max[j]
            u_prev[i, j] = v
        for k in range(nx):
            x_prev[i, k] = x[i, k]
        for j in range(2):
            e = x[i, out_idx[j]] - y_ref[i, j]
            if wrap_out[j]:
                e = np.pi - ((np.pi - e) % two_pi)
            e_prev[i, j] = e


class FloatServo:
    """One channel's servo for n vehicles (state x (n, nx), outputs y (n, 2), inputs u (n, 2)).

    ``wrap_outputs`` marks outputs that are angles to wrap (psi for the lateral channel);
    ``wrap_states`` marks states whose differences are wrapped (psi again).
    """

    def __init__(
        self,
        servo: ChannelServo,
        n: int,
        wrap_outputs: tuple[bool, bool] = (False, False),
        wrap_states: tuple[bool, ...] | None = None,
    ) -> None:
        ch = servo.channel
        self.n = n
        self._K1T = servo.K1.T.copy()
        self._K2dtT = (servo.K2 * servo.dt_s).T.copy()
        self._out_idx = np.array([ch.states.index(name) for name in ch.outputs], dtype=np.int64)
        self._wrap_out = np.array(wrap_outputs, dtype=bool)
        if wrap_states is None:
            wrap_states = (False,) * len(ch.states)
        self._wrap_state = np.array(wrap_states, dtype=bool)
        self.u_min = np.asarray(ch.u_min, dtype=float)
        self.u_max = np.asarray(ch.u_max, dtype=float)
        self.x_prev = np.zeros((n, len(ch.states)))
        self.e_prev = np.zeros((n, 2))
        self.u_prev = np.zeros((n, 2))
        self._u_cmd = np.zeros((n, 2))

    def reset(self, x: np.ndarray, y_ref: np.ndarray, u: np.ndarray | None = None) -> None:
        """Start from state x with zero error history and input u (default trim, 0)."""
        self.x_prev = np.array(x, dtype=float)  # a copy, in float whatever the caller's dtype
        # the error from the float copy: an integer x and y_ref would give an integer error
        # history, and the kernel would truncate every error it stores there
        self.e_prev = np.ascontiguousarray(self.error(self.x_prev, y_ref))
        self.u_prev = np.zeros((self.n, 2)) if u is None else np.array(u, dtype=float)

    def kernel_state(self) -> tuple:
        """Gains and state arrays in ``_velocity_form_kernel``'s argument order (for fused callers)."""
        return (
            self._K1T,
            self._K2dtT,
            self._out_idx,
            self._wrap_out,
            self._wrap_state,
            self.u_min,
            self.u_max,
            self.x_prev,
            self.e_prev,
            self.u_prev,
            self._u_cmd,
        )

    def error(self, x: np.ndarray, y_ref: np.ndarray) -> np.ndarray:
        e = x[:, self._out_idx] - y_ref
        if self._wrap_out.any():
            e[:, self._wrap_out] = wrap_pi(e[:, self._wrap_out])
        return e

    def update(self, x: np.ndarray, y_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One loop tick. Returns (u_cmd before saturation, u applied) each (n, 2).

        Both returned arrays are owned by the servo and overwritten by the next call.
        """
        _velocity_form_kernel(
            np.ascontiguousarray(x, dtype=float),
            np.ascontiguousarray(y_ref, dtype=float),
            self.x_prev,
            self.e_prev,
            self.u_prev,
            self._K1T,
            self._K2dtT,
            self._out_idx,
            self._wrap_out,
            self._wrap_state,
            self.u_min,
            self.u_max,
            self._u_cmd,
        )
        return self._u_cmd, self.u_prev
