"""Direction cosine matrix of the formation plane (paper Eq. 7, with the ERRATA fix).

Owns one thing: the standard aerospace 3-2-1 (yaw Psi, then pitch Theta, then roll Phi)
rotation that maps a vector's local NED components ``r`` to the rotated formation frame
``r' = DCM @ r`` of Eq. 7.

ERRATA: the paper prints element (2,2) (1-based) as ``sinPhi sinTheta sinPsi - cosPhi cosPsi``.
With Phi = Theta = Psi = 0 that matrix is diag(1, -1, 1), a reflection, not a rotation. The
standard 3-2-1 matrix has ``+ cosPhi cosPsi`` there, and that is what is used here; the tests
check it is orthonormal with determinant +1.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["dcm"]


def dcm(euler: Sequence[float], *, degrees: bool = True) -> np.ndarray:
    """Standard 3-2-1 direction cosine matrix (Eq. 7, element (2,2) corrected).

    Parameters
    ----------
    euler : sequence of 3 floats
        ``(Phi, Theta, Psi)``: roll about x', pitch about y', yaw about z (NED, z down).
    degrees : bool, default True
        ``True`` if ``euler`` is in degrees (as ``Pattern.euler_deg``), ``False`` for radians.

    Returns
    -------
    numpy.ndarray, shape (3, 3), float64, C-contiguous
        ``R`` with ``r' = R @ r``. Rows are the formation axes x', y', z' in NED components.

    Raises
    ------
    ValueError
        If ``euler`` does not hold exactly 3 finite numbers.
    """
    angles = [float(a) for a in euler]
    if len(angles) != 3:
        raise ValueError(f"euler must hold 3 angles (Phi, Theta, Psi); got {len(angles)}")
    if not all(math.isfinite(a) for a in angles):
        raise ValueError(f"euler angles must be finite; got {angles}")
    if degrees:
        angles = [math.radians(a) for a in angles]
    phi, theta, psi = angles
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    sp, cp = math.sin(psi), math.cos(psi)
    return np.array(
        [
            [ct * cp, ct * sp, -st],
            [sf * st * cp - cf * sp, sf * st * sp + cf * cp, sf * ct],
            [cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct],
        ],
        dtype=np.float64,
    )
