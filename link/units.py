"""Numeric conventions both sides share: standard gravity and the angle wrap.

The bottom layer owns them because the station (``gcs``) and the vehicle (``firmware_model``)
must agree on them and neither may import the other. numba kernels read ``GRAVITY_MPS2`` as a
module global (a compile-time constant).
"""

from __future__ import annotations

import numpy as np

GRAVITY_MPS2 = 9.80665  # standard gravity (CGPM 1901), m/s^2


def wrap_pi(angle):
    """Wrap angles (rad, scalar or array) to (-pi, pi]."""
    return np.pi - np.mod(np.pi - angle, 2.0 * np.pi)
