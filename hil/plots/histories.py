"""Figs. 8-9 of the paper: one UAV's time histories in a lockstep run.

Fig. 8 (:func:`plot_fig8`): speed, angular rates, Euler angles, the inputs against their
saturation limits, radius and radius error. Fig. 9 (:func:`plot_fig9`): the controlled
variables U, phi, theta, psi against the station's commands and the shaped references the
servo (Eqs. 9-16) tracks. Phase changes are dotted vertical lines.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from matplotlib.figure import Figure

from hil.plots.canvas import phase_lines, save
from hil.plots.timeseries import require, vehicle_index

_SURF_NAMES = ("δe", "δt", "δa", "δr")  # order of surf / surf_cmd / surf_limits rows


def _wrap_pi(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _unwrap_finite(a) -> np.ndarray:
    """np.unwrap over the finite samples only (a NaN would poison every later sample)."""
    a = np.array(a, dtype=float)
    ok = np.isfinite(a)
    a[ok] = np.unwrap(a[ok])
    return a


def plot_fig8(ts: Mapping[str, np.ndarray], path, vehicle: int | str = 0) -> Figure:
    """Fig. 8: one UAV's speed, angular rates, Euler angles, inputs (saturation limits dashed),
    radius and radius error; phase boundaries as vertical dotted lines."""
    require(ts, ("t_s", "names", "vel_ned_mps", "airspeed_mps", "cmd_U_mps", "rates_rps", "euler_rad",
                  "surf_cmd", "surf", "surf_limits", "rho_m", "rho_d_m", "radius_error_m", "phase_start_s"),
             "plot_fig8")  # fmt: skip
    i, name = vehicle_index(ts, vehicle)
    t = np.asarray(ts["t_s"], dtype=float)
    fig = Figure(figsize=(13, 13), layout="constrained")
    axs = fig.subplots(4, 2, sharex=True)
    ax = axs[0, 0]
    ax.plot(t, ts["airspeed_mps"][:, i], label="airspeed U")
    ax.plot(t, np.linalg.norm(ts["vel_ned_mps"][:, i, :], axis=1), label="ground speed |v|", alpha=0.8)
    ax.plot(t, ts["cmd_U_mps"][:, i], "k--", lw=1, label="U command")
    ax.set_ylabel("speed [m/s]")
    ax.set_title("speed")
    ax = axs[0, 1]
    for c, lab in enumerate(("p", "q", "r")):
        ax.plot(t, np.degrees(ts["rates_rps"][:, i, c]), label=lab)
    ax.set_ylabel("angular rate [deg/s]")
    ax.set_title("angular rates")
    ax = axs[1, 0]
    psi = np.degrees(_unwrap_finite(ts["euler_rad"][:, i, 2]))
    for c, lab in enumerate(("φ roll", "θ pitch")):
        ax.plot(t, np.degrees(ts["euler_rad"][:, i, c]), label=lab)
    ax.plot(t, psi, label="ψ yaw (unwrapped)")
    ax.set_ylabel("angle [deg]")
    ax.set_title("Euler angles")
    ax = axs[1, 1]
    ax.plot(t, ts["rho_m"][:, i], label="ρ (radius)")
    ax.plot(t, ts["rho_d_m"], "k--", lw=1.2, label="desired ρ_d")
    ax.set_ylabel("radius [m]")
    ax.set_title("radius and desired radius")
    limits = np.asarray(ts["surf_limits"], dtype=float)
    surf = np.asarray(ts["surf"], dtype=float)
    surf_cmd = np.asarray(ts["surf_cmd"], dtype=float)
    ax = axs[2, 0]
    for c in (0, 2, 3):
        colour = {0: "C0", 2: "C1", 3: "C2"}[c]
        ax.plot(t, surf[:, i, c], color=colour, label=f"{_SURF_NAMES[c]} applied")
        ax.plot(t, surf_cmd[:, i, c], color=colour, ls=":", lw=1, label=f"{_SURF_NAMES[c]} before saturation")
        for lim in limits[c]:
            ax.axhline(lim, color=colour, ls="--", lw=1)
    ax.set_ylabel("deflection [rad]")
    ax.set_title("control surfaces; dashed: saturation limits (δe ±0.35, δa/δr ±0.79 rad)"
                 if np.allclose(limits[[0, 2, 3]], [[-0.35, 0.35], [-0.79, 0.79], [-0.79, 0.79]])
                 else "control surfaces; dashed: saturation limits", fontsize=9)  # fmt: skip
    ax = axs[2, 1]
    ax.plot(t, surf[:, i, 1], color="C4", label="δt applied")
    ax.plot(t, surf_cmd[:, i, 1], color="C4", ls=":", lw=1, label="δt before saturation")
    for lim in limits[1]:
        ax.axhline(lim, color="C4", ls="--", lw=1)
    ax.set_ylabel("thrust offset δt [N]")
    ax.set_title(f"thrust; dashed: limits {limits[1, 0]:g} .. {limits[1, 1]:g} N", fontsize=9)
    ax = axs[3, 0]
    ax.plot(t, ts["radius_error_m"][:, i], color="C3", label="ρ - ρ_d")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_ylabel("radius error [m]")
    ax.set_title("distance from desired radius")
    ax = axs[3, 1]
    err = np.asarray(ts["radius_error_m"], dtype=float)
    for j, other in enumerate([str(s) for s in np.asarray(ts["names"])]):
        ax.plot(t, err[:, j], lw=2.0 if j == i else 1.0, label=other)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_ylabel("radius error [m]")
    ax.set_title("radius error, all UAVs")
    for ax in axs.flat:
        phase_lines(ax, ts)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best", ncols=2 if ax is axs[2, 0] else 1)
    for ax in axs[-1]:
        ax.set_xlabel("time [s]")
    sat = _saturation_summary(surf_cmd[:, i, :], limits)
    fig.suptitle(f"Fig. 8. Time histories of UAV {name}: speed, angular rate, Euler angles, inputs and "
                 f"distance from desired radius\n{sat}")  # fmt: skip
    return save(fig, path)


def _saturation_summary(cmd: np.ndarray, limits: np.ndarray) -> str:
    """Fraction of samples where each input's command was outside its limits."""
    if cmd.size == 0:
        return "no samples"
    parts = []
    for c, name in enumerate(_SURF_NAMES):
        out = np.mean((cmd[:, c] < limits[c, 0]) | (cmd[:, c] > limits[c, 1]))
        parts.append(f"{name} {100 * out:.1f}%")
    return "commands beyond saturation: " + ", ".join(parts)


def plot_fig9(ts: Mapping[str, np.ndarray], path, vehicle: int | str = 0) -> Figure:
    """Fig. 9: controlled variables U, phi, theta, psi against the ground station's commands
    (cmd_*) and the shaped references the servo tracks (ref_*)."""
    keys = (
        "t_s",
        "names",
        "airspeed_mps",
        "euler_rad",
        "phase_start_s",
        "cmd_U_mps",
        "cmd_phi_rad",
        "cmd_theta_rad",
        "cmd_psi_rad",
        "ref_U_mps",
        "ref_phi_rad",
        "ref_theta_rad",
        "ref_psi_rad",
    )
    require(ts, keys, "plot_fig9")  # fmt: skip
    i, name = vehicle_index(ts, vehicle)
    t = np.asarray(ts["t_s"], dtype=float)
    fig = Figure(figsize=(12, 10), layout="constrained")
    axs = fig.subplots(4, 1, sharex=True)
    ax = axs[0]
    ax.plot(t, ts["airspeed_mps"][:, i], color="C0", lw=1.8, label="U (airspeed)")
    ax.plot(t, ts["cmd_U_mps"][:, i], color="k", ls="--", lw=1, label="command")
    ax.plot(t, ts["ref_U_mps"][:, i], color="C1", ls="-.", lw=1.2, label="shaped reference")
    ax.set_ylabel("U [m/s]")
    psi_true = _unwrap_finite(ts["euler_rad"][:, i, 2])
    for ax, c, key, sym in ((axs[1], 0, "phi", "φ"), (axs[2], 1, "theta", "θ"), (axs[3], 2, "psi", "ψ")):
        truth = ts["euler_rad"][:, i, c]
        cmd = np.asarray(ts[f"cmd_{key}_rad"][:, i], dtype=float)
        ref = np.asarray(ts[f"ref_{key}_rad"][:, i], dtype=float)
        if key == "psi":
            # plot headings on the unwrapped truth's branch so a +-180 deg crossing is no jump
            truth = psi_true
            cmd = psi_true + _wrap_pi(cmd - psi_true)
            ref = psi_true + _wrap_pi(ref - psi_true)
        ax.plot(t, np.degrees(truth), color="C0", lw=1.8, label=sym)
        ax.plot(t, np.degrees(cmd), color="k", ls="--", lw=1, label="command")
        ax.plot(t, np.degrees(ref), color="C1", ls="-.", lw=1.2, label="shaped reference")
        ax.set_ylabel(f"{sym} [deg]" + (" (unwrapped)" if key == "psi" else ""))
    for ax in axs:
        phase_lines(ax, ts)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    axs[-1].set_xlabel("time [s]")
    fig.suptitle(
        f"Fig. 9. Time histories of speed and Euler angles of UAV {name}: response, command, shaped reference"
    )
    return save(fig, path)
