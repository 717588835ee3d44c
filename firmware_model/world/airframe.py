"""The paper's linear airframe: Eq. 17 with Tables 1-2, built from one data file.

Owns the state-space matrices (Eq. 9-10 form) of the longitudinal and lateral perturbation
models about trim (U0 = 12.5 m/s, theta0 = -0.447 deg), the actuator limits, and the one
geometric fact the station needs (the 930 mm span, Table 7). The numbers live in
``data/airframe_savanna.toml``; the OCR label fixes and the Y_r reading are documented there
(ERRATA "Model").

Longitudinal, state x = [u, w, q, theta] (m/s, m/s, rad/s, rad), input [de (rad), dt (N)]::

    A = [[X_u, X_w, 0,        -g cos th0],
         [Z_u, Z_w, U0 + Z_q, -g sin th0],
         [M_u, M_w, M_q,       0        ],
         [0,   0,   1,         0        ]]

Lateral, state x = [v, p, r, phi, psi], input [da, dr] (rad)::

    A = [[Y_v, Y_p, Y_r - U0,  g cos th0, 0],
         [L_v, L_p, L_r,       0,         0],
         [N_v, N_p, N_r,       0,         0],
         [0,   1,   tan th0,   0,         0],
         [0,   0,   1,         0,         0]]

The last row of the lateral A is Eq. 17 as printed (psi_dot = r); the exact kinematic
relation psi_dot = r cos(phi)/cos(theta) is used by the navigation kinematics in
``dynamics.py``, not here. The outputs (Eq. 10) are the paper's controlled variables:
(U, theta) longitudinally and (phi, psi) laterally.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np

from link.design_cache import cached_arrays, library_versions, source_digest
from link.units import GRAVITY_MPS2

LON_STATES = ("u", "w", "q", "theta")
LON_INPUTS = ("de", "dt")
LON_OUTPUTS = ("u", "theta")
LAT_STATES = ("v", "p", "r", "phi", "psi")
LAT_INPUTS = ("da", "dr")
LAT_OUTPUTS = ("phi", "psi")
SURFACES = ("de", "dt", "da", "dr")  # order used wherever the four inputs are stacked


@dataclass(frozen=True, eq=False)  # identity equality and hash: holds arrays
class LinearChannel:
    """One channel (longitudinal or lateral) of Eq. 17 in state-space form."""

    name: str
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    u_min: np.ndarray  # (2,) saturation limits of the inputs
    u_max: np.ndarray


@dataclass(frozen=True, eq=False)  # identity equality and hash: holds arrays
class Airframe:
    """Trim, both channels, the actuator limits (stacked in ``SURFACES`` order) and the span."""

    U0_mps: float
    theta0_rad: float
    lon: LinearChannel
    lat: LinearChannel
    source: str
    wingspan_m: float  # tip to tip (paper Table 7: 930 mm)

    @property
    def W0_mps(self) -> float:
        """Body-z velocity at level trim, W0 = U0 tan(theta0) (alpha0 = theta0)."""
        return self.U0_mps * np.tan(self.theta0_rad)

    @property
    def surface_min(self) -> np.ndarray:
        return np.concatenate([self.lon.u_min, self.lat.u_min])

    @property
    def surface_max(self) -> np.ndarray:
        return np.concatenate([self.lon.u_max, self.lat.u_max])


def _output_matrix(states: tuple[str, ...], outputs: tuple[str, ...]) -> np.ndarray:
    C = np.zeros((len(outputs), len(states)))
    for row, name in enumerate(outputs):
        C[row, states.index(name)] = 1.0
    return C


def airframe_from_dict(data: dict, source: str = "<dict>") -> Airframe:
    """Build the Eq. 17 matrices from the data file's tables."""
    g = GRAVITY_MPS2
    U0 = float(data["trim"]["U0_mps"])
    th0 = np.deg2rad(float(data["trim"]["theta0_deg"]))
    lo = data["longitudinal"]
    la = data["lateral"]
    lim = data["limits"]
    span = data.get("geometry", {}).get("wingspan_m")
    if isinstance(span, bool) or not isinstance(span, (int, float)) or not (math.isfinite(span) and span > 0):
        raise ValueError(f"{source}: geometry.wingspan_m must be a finite number > 0 (m); got {span!r}")

    A_lon = np.array(
        [
            [lo["X_u"], lo["X_w"], 0.0, -g * np.cos(th0)],
            [lo["Z_u"], lo["Z_w"], U0 + lo["Z_q"], -g * np.sin(th0)],
            [lo["M_u"], lo["M_w"], lo["M_q"], 0.0],
            [0.0, 0.0, 1.0, 0.0],
        ]
    )
    B_lon = np.array(
        [
            [lo["X_de"], lo["X_dt"]],
            [lo["Z_de"], lo["Z_dt"]],
            [lo["M_de"], lo["M_dt"]],
            [0.0, 0.0],
        ]
    )
    y_r_entry = la["Y_r"] if la.get("Y_r_is_combined", False) else la["Y_r"] - U0
    A_lat = np.array(
        [
            [la["Y_v"], la["Y_p"], y_r_entry, g * np.cos(th0), 0.0],
            [la["L_v"], la["L_p"], la["L_r"], 0.0, 0.0],
            [la["N_v"], la["N_p"], la["N_r"], 0.0, 0.0],
            [0.0, 1.0, np.tan(th0), 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0, 0.0],
        ]
    )
    B_lat = np.array(
        [
            [la["Y_da"], la["Y_dr"]],
            [la["L_da"], la["L_dr"]],
            [la["N_da"], la["N_dr"]],
            [0.0, 0.0],
            [0.0, 0.0],
        ]
    )
    lon = LinearChannel(
        "longitudinal",
        A_lon,
        B_lon,
        _output_matrix(LON_STATES, LON_OUTPUTS),
        LON_STATES,
        LON_INPUTS,
        LON_OUTPUTS,
        np.array([lim["de_rad"][0], lim["dt_N"][0]], dtype=float),
        np.array([lim["de_rad"][1], lim["dt_N"][1]], dtype=float),
    )
    lat = LinearChannel(
        "lateral",
        A_lat,
        B_lat,
        _output_matrix(LAT_STATES, LAT_OUTPUTS),
        LAT_STATES,
        LAT_INPUTS,
        LAT_OUTPUTS,
        np.array([lim["da_rad"][0], lim["dr_rad"][0]], dtype=float),
        np.array([lim["da_rad"][1], lim["dr_rad"][1]], dtype=float),
    )
    return Airframe(U0, float(th0), lon, lat, source, float(span))


def load_airframe(path: str | Path | None = None) -> Airframe:
    """Load an airframe data file (default: the paper's, ``data/airframe_savanna.toml``)."""
    if path is None:
        return _default_airframe()
    path = Path(path)
    with path.open("rb") as fh:
        return airframe_from_dict(tomllib.load(fh), str(path))


@lru_cache(maxsize=1)
def _default_airframe() -> Airframe:
    ref = resources.files("firmware_model") / "data" / "airframe_savanna.toml"
    with ref.open("rb") as fh:
        return airframe_from_dict(tomllib.load(fh), "firmware_model/data/airframe_savanna.toml")


def zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation (Ad, Bd) of x' = A x + B u over ``dt`` (exact for held u).

    ``scipy.linalg.expm`` of the block matrix, kept in the design cache
    (``link/design_cache.py``): scipy is imported only when the cache misses.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    n, m = B.shape

    def compute() -> dict[str, np.ndarray]:
        import scipy.linalg

        M = np.zeros((n + m, n + m))
        M[:n, :n] = A
        M[:n, n:] = B
        return {"E": scipy.linalg.expm(M * dt)}

    key = (A, B, float(dt), library_versions("numpy", "scipy"), source_digest(__name__))
    E = cached_arrays("zoh", key, compute)["E"]
    return E[:n, :n], E[:n, n:]


def block_diag(*blocks: np.ndarray) -> np.ndarray:
    """The float matrix with ``blocks`` on its diagonal and zeros elsewhere (as
    ``scipy.linalg.block_diag``, which would import scipy for a copy)."""
    blocks = tuple(np.atleast_2d(np.asarray(b, dtype=float)) for b in blocks)
    out = np.zeros((sum(b.shape[0] for b in blocks), sum(b.shape[1] for b in blocks)))
    r = c = 0
    for b in blocks:
        out[r : r + b.shape[0], c : c + b.shape[1]] = b
        r, c = r + b.shape[0], c + b.shape[1]
    return out


def modes(channel: LinearChannel) -> np.ndarray:
    """Open-loop eigenvalues of a channel (1/s)."""
    return np.linalg.eigvals(channel.A)
