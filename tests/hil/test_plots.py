"""Figures: Figs. 2-3 and the bifurcation diagram, and Figs. 7-9 and the shape figure from a
synthetic run."""

import math

import matplotlib.image as mpimg
import numpy as np
import pytest

from gcs.potential import stationary_points
from hil import plots

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _assert_png(path, min_w=600, min_h=400):
    with open(path, "rb") as fh:
        assert fh.read(8) == PNG_SIGNATURE
    img = mpimg.imread(path)
    h, w = img.shape[:2]
    assert w >= min_w and h >= min_h
    assert img[..., :3].std() > 0.05  # not a blank canvas


def synthetic_run(T=601, n=3, u_c=12.5):
    """3 vehicles on circles around a centre moving north at u_c; rho_d 5 -> 0 -> 20 every 10 s."""
    t = np.linspace(0.0, 30.0, T)
    phase_start = np.array([0.0, 10.0, 20.0])
    rho_d = np.select([t < 10, t < 20], [5.0, 0.0], 20.0)
    tau = 1.5
    rho = np.empty((T, n))
    r = 8.0
    for k in range(T):  # first-order approach of each radius to rho_d, like a settling formation
        target = max(rho_d[k], 0.6)
        r = r + (target - r) * (1 - math.exp(-(t[1] - t[0]) / tau)) if k else r
        rho[k] = r + 0.05 * np.arange(n)
    ang = 0.4 * t[:, None] + 2 * np.pi * np.arange(n)[None, :] / n
    form = np.stack([rho * np.cos(ang), rho * np.sin(ang), np.zeros_like(rho)], axis=-1)
    centre = np.stack([u_c * t, np.zeros(T), np.full(T, -50.0)], axis=-1)
    ground = form + centre[:, None, :]
    vel = np.gradient(ground, t, axis=0)
    yaw = np.arctan2(vel[..., 1], vel[..., 0])
    roll = 0.2 * np.sin(0.4 * t)[:, None] * np.ones(n)
    pitch = 0.02 * np.cos(0.3 * t)[:, None] * np.ones(n)
    euler = np.stack([roll, pitch, yaw], axis=-1)
    rates = np.gradient(euler, t, axis=0)
    U = np.linalg.norm(vel, axis=-1)
    lag = np.roll(np.arange(T), 5)
    lag[:5] = 0
    surf_cmd = np.stack(
        [0.5 * np.sin(0.5 * t), 2.0 + 4.0 * np.sin(0.2 * t), 0.9 * np.sin(0.7 * t), 0.3 * np.cos(0.7 * t)],
        axis=-1,
    )[:, None, :] * np.ones((1, n, 1))
    limits = np.array([[-0.35, 0.35], [-0.35, 5.45], [-0.79, 0.79], [-0.79, 0.79]])
    surf = np.clip(surf_cmd, limits[:, 0], limits[:, 1])
    return {
        "t_s": t,
        "names": np.array(["A", "B", "C"][:n]),
        "pos_ned_m": ground,
        "pos_form_m": form,
        "vel_ned_mps": vel,
        "airspeed_mps": U,
        "euler_rad": euler,
        "rates_rps": rates,
        "cmd_U_mps": U[lag] + 0.2,
        "cmd_phi_rad": roll[lag],
        "cmd_theta_rad": pitch[lag],
        "cmd_psi_rad": (yaw[lag] + np.pi) % (2 * np.pi) - np.pi,
        "ref_U_mps": U[np.maximum(np.arange(T) - 2, 0)],
        "ref_phi_rad": roll,
        "ref_theta_rad": pitch,
        "ref_psi_rad": yaw,
        "surf_cmd": surf_cmd,
        "surf": surf,
        "surf_limits": limits,
        "rho_m": rho,
        "rho_d_m": rho_d,
        "radius_error_m": rho - rho_d[:, None],
        "phase_start_s": phase_start,
        **synthetic_shape(form, centre, rho_d),
    }


def synthetic_shape(form, centre, rho_d):
    """The shape keys of a synthetic run: a flat ring about the centroid, target rho_d (0.6 m for
    the cluster); in plane rho - target, out of plane the height (NED down) about the centroid."""
    c = form.mean(axis=1)
    about = form - c[:, None, :]
    target = np.maximum(rho_d, 0.6)
    in_plane = np.hypot(about[..., 0], about[..., 1]) - target[:, None]
    return {
        "centroid_ned_m": centre + c,
        "centroid_offset_m": np.linalg.norm(c, axis=1),
        "shape_error_m": np.hypot(in_plane, about[..., 2]),
        "shape_in_plane_m": in_plane,
        "shape_out_of_plane_m": about[..., 2],
        "target_rho_m": target,
    }


def _load_tool():
    import importlib.util
    import pathlib

    path = pathlib.Path(__file__).resolve().parents[2] / "tools" / "plot_potentials.py"
    spec = importlib.util.spec_from_file_location("plot_potentials", path)
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    return tool


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """Every figure rendered once by the tool's own code path (rendering dominates this file's
    run time): Figs. 2-3 and the bifurcation diagrams, and Figs. 7-9 from a synthetic run
    read back from an npz."""
    out = tmp_path_factory.mktemp("figs")
    np.savez(out / "timeseries.npz", **synthetic_run())
    figs = _load_tool().write_figures(out, run=str(out / "timeseries.npz"), vehicle="B")
    result = {name: fig for name, (_, fig) in figs.items()}
    result["bif"] = result["bifurcation_fig3"]
    result["dir"] = out
    return result


@pytest.mark.parametrize(
    "name", ["fig2", "fig3", "bifurcation_fig3", "bifurcation_fig2", "fig7", "fig8", "fig9", "shape"]
)
def test_every_figure_is_a_nonblank_png(rendered, name):
    _assert_png(rendered["dir"] / f"{name}.png")


def test_fig2_and_fig3_panels_show_one_well_then_two(rendered):
    for name in ("fig2", "fig3"):
        titles = [ax.get_title() for ax in rendered[name].axes]
        assert any("(a)" in t and "one well at ρ_d" in t for t in titles), titles
        assert any("(b)" in t and "2 wells, ρ_d a maximum" in t and "μ*" in t for t in titles), titles
    # the (b) panel of Fig. 3 is above mu* = 1/3 and its slice names the two minima it has
    pts = stationary_points(10.0, 1.5, 0.2, 1.5, 5.0)
    slice_b = rendered["fig3"].axes[3]
    assert f"{pts[0].rho:.2f}" in slice_b.get_title() and f"{pts[2].rho:.2f}" in slice_b.get_title()
    assert "radius" in slice_b.get_xlabel() and "[m]" in slice_b.get_xlabel()


def test_bifurcation_diagram_marks_mu_star(rendered):
    fig = rendered["bif"]
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert any("μ* = 0.3333" in t for t in texts)
    assert any("fold" in t for t in texts)
    styles = {line.get_linestyle() for line in fig.axes[0].get_lines() if len(line.get_xdata()) > 10}
    assert {"-", "--"} <= styles  # minima solid, maxima dashed


def test_fig7_draws_each_phase_ring_and_marks_starts(rendered):
    fig = rendered["fig7"]
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert any("ρ_d = 5 m" in s for s in labels)
    assert any("ρ_d = 0 m" in s and "cluster" in s for s in labels)
    assert any("ρ_d = 20 m" in s for s in labels)
    ring20 = [ln for ln in fig.axes[0].get_lines() if "ρ_d = 20 m" in ln.get_label()][0]
    np.testing.assert_allclose(np.hypot(ring20.get_xdata(), ring20.get_ydata()), 20.0)
    assert "start" in labels and "start" in [t.get_text() for t in fig.axes[1].get_legend().get_texts()]
    assert "east" in fig.axes[0].get_xlabel() and "north" in fig.axes[0].get_ylabel()


def test_fig8_shows_saturation_limits_and_phase_lines(rendered):
    fig = rendered["fig8"]
    surf_ax = fig.axes[4]
    dashed_levels = sorted(
        {round(ln.get_ydata()[0], 2) for ln in surf_ax.get_lines() if ln.get_linestyle() == "--"}
    )
    assert dashed_levels == [-0.79, -0.35, 0.35, 0.79]
    assert "[N]" in fig.axes[5].get_ylabel()
    phase_lines = [
        ln
        for ln in fig.axes[0].get_lines()
        if ln.get_linestyle() == ":" and ln.get_xdata()[0] in (10.0, 20.0)
    ]
    assert len(phase_lines) == 2
    assert "UAV B" in fig._suptitle.get_text() and "beyond saturation" in fig._suptitle.get_text()
    for ax in fig.axes:
        assert "[" in ax.get_ylabel()  # every panel has units


def test_fig9_heading_commands_do_not_jump_at_the_wrap(rendered):
    psi_ax = rendered["fig9"].axes[3]
    cmd = [ln for ln in psi_ax.get_lines() if ln.get_label() == "command"][0].get_ydata()
    truth = [ln for ln in psi_ax.get_lines() if ln.get_label() == "ψ"][0].get_ydata()
    assert np.abs(cmd - truth).max() < 180.0
    assert [ax.get_ylabel().split()[0] for ax in rendered["fig9"].axes] == ["U", "φ", "θ", "ψ"]


def test_shape_figure_sets_shape_error_beside_offset_and_radius_error(rendered):
    fig = rendered["shape"]
    ax_s, ax_c, ax_r = fig.axes
    for ax in fig.axes:
        assert "[m]" in ax.get_ylabel()  # every panel has units
        phase_lines = [
            ln for ln in ax.get_lines() if ln.get_linestyle() == ":" and ln.get_xdata()[0] in (10.0, 20.0)
        ]
        assert len(phase_lines) == 2
    assert "time [s]" in ax_r.get_xlabel()
    assert "shape error" in ax_s.get_ylabel() and "centroid offset" in ax_c.get_ylabel()
    assert "radius error" in ax_r.get_ylabel()
    assert ax_s.get_ylim() == ax_r.get_ylim()  # one scale for the two errors
    ts = synthetic_run()
    for i, name in enumerate("ABC"):  # every vehicle's shape and radius error, as recorded
        line = [ln for ln in ax_s.get_lines() if ln.get_label() == name][0]
        np.testing.assert_array_equal(line.get_ydata(), ts["shape_error_m"][:, i])
        for key, what in (("shape_in_plane_m", "in plane"), ("shape_out_of_plane_m", "out of plane")):
            line = [ln for ln in ax_s.get_lines() if ln.get_label() == f"{name} {what}"][0]
            np.testing.assert_array_equal(line.get_ydata(), ts[key][:, i])
        line = [ln for ln in ax_r.get_lines() if ln.get_label() == name][0]
        np.testing.assert_array_equal(line.get_ydata(), ts["radius_error_m"][:, i])
    offset = [ln for ln in ax_c.get_lines() if ln.get_label().startswith("|c")][0]
    np.testing.assert_array_equal(offset.get_ydata(), ts["centroid_offset_m"])
    last = np.flatnonzero(ts["t_s"] < 10.0)[-1]  # phase 1's last sample, in the title
    err = np.abs(ts["shape_error_m"][last])
    assert (
        f"phase 1: shape |e| median {np.median(err):.2f} / max {err.max():.2f} m" in fig._suptitle.get_text()
    )
    texts = [t.get_text() for t in ax_s.texts]
    assert any("ρ_d = 20 m" in t and "target" in t for t in texts), texts


def test_a_run_recorded_before_the_shape_keys_gets_no_shape_figure(tmp_path):
    ts = {k: v for k, v in synthetic_run().items() if k not in plots.SHAPE_KEYS}
    written = plots.plot_run(ts, tmp_path)
    assert [p.rsplit("/", 1)[1] for p in written] == ["fig7.png", "fig8.png", "fig9.png"]
    with pytest.raises(KeyError, match="shape_error_m"):
        plots.plot_shape(ts, tmp_path / "shape.png")


def test_missing_keys_and_unknown_vehicles_are_named(tmp_path):
    ts = synthetic_run()
    broken = dict(ts)
    del broken["surf_limits"]
    with pytest.raises(KeyError, match="surf_limits"):
        plots.plot_fig8(broken, tmp_path / "x.png")
    with pytest.raises(KeyError, match="'Z' not in"):
        plots.plot_fig9(ts, tmp_path / "x.png", vehicle="Z")


def test_plot_potentials_main_rejects_a_missing_run_file(tmp_path, capsys):
    assert _load_tool().main(["--out", str(tmp_path), "--run", str(tmp_path / "nope.npz")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_plot_run_wrote_fig7_8_9_from_the_npz(rendered):
    # the fixture went through plot_run with a path to timeseries.npz (names as a str array,
    # read without pickles); it returns {path: Figure} in fig7, fig8, fig9, shape order
    ts = plots.load_timeseries(rendered["dir"] / "timeseries.npz")
    assert ts["names"].dtype.kind == "U" and set(ts) == set(plots.TIMESERIES_KEYS)
    for name in ("fig7", "fig8", "fig9", "shape"):
        assert (rendered["dir"] / f"{name}.png").is_file()
    assert rendered["fig8"]._suptitle.get_text().startswith("Fig. 8. Time histories of UAV B")


def test_reading_a_run_does_not_import_matplotlib():
    # hil.plots draws lazily: the time-series keys and the loader come without matplotlib, the
    # first figure function brings it (a fresh interpreter: this file has imported it already)
    import subprocess
    import sys
    from pathlib import Path

    code = (
        "import sys\n"
        "from hil.plots import SHAPE_KEYS, TIMESERIES_KEYS, load_timeseries\n"
        "assert 'matplotlib' not in sys.modules, 'matplotlib imported by reading a run'\n"
        "from hil.plots import plot_fig2\n"
        "assert plot_fig2.__module__ == 'hil.plots.fields' and 'matplotlib' in sys.modules\n"
    )
    root = Path(__file__).resolve().parents[2]
    done = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
