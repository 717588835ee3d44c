"""Write the paper's potential-field figures (Figs. 2-3) and bifurcation diagrams as PNG.

Usage::

    .venv/bin/python tools/plot_potentials.py --out out/figures
    .venv/bin/python tools/plot_potentials.py --out out/run1 --run out/run1/timeseries.npz

Writes fig2.png (T = [0 1], mu = -1 and mu = +3 > mu* = 1.5), fig3.png (T = [1 0],
mu = -1 and mu = +1.5 > mu* = 1/3), bifurcation_fig3.png and bifurcation_fig2.png. With
``--run`` it also writes fig7.png, fig8.png and fig9.png from a lockstep run's time series.
"""

from __future__ import annotations

import argparse
import os
import sys

from hil import plots


def write_figures(out_dir, *, mu_neg=-1.0, mu_pos_fig2=3.0, mu_pos_fig3=1.5, run=None, vehicle=0):
    """Render every figure into ``out_dir``; returns {name: (path, Figure)}."""
    os.makedirs(out_dir, exist_ok=True)

    def path(name):
        return os.path.join(out_dir, f"{name}.png")

    figs = {
        "fig2": plots.plot_fig2(path("fig2"), mu_neg=mu_neg, mu_pos=mu_pos_fig2),
        "fig3": plots.plot_fig3(path("fig3"), mu_neg=mu_neg, mu_pos=mu_pos_fig3),
        "bifurcation_fig3": plots.plot_bifurcation(path("bifurcation_fig3"), C_h=0.2, C_e=1.5, L_e=5.0, rho_d=10.0,
                                                   mu_range=(-1.0, 1.5), fig_label="Fig. 3 parameters"),
        "bifurcation_fig2": plots.plot_bifurcation(path("bifurcation_fig2"), C_h=3.0, C_e=3.0, L_e=3.0, rho_d=0.0,
                                                   mu_range=(-1.0, 4.0), fig_label="Fig. 2 parameters"),
    }  # fmt: skip
    written = {name: (path(name), fig) for name, fig in figs.items()}
    if run is not None:
        for p, fig in plots.plot_run(run, out_dir, vehicle=vehicle).items():
            written[os.path.splitext(os.path.basename(p))[0]] = (p, fig)
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/figures", help="output directory (default out/figures)")
    parser.add_argument("--mu-neg", type=float, default=-1.0, help="mu for panels (a) (default -1)")
    parser.add_argument(
        "--mu-pos-fig2", type=float, default=3.0, help="mu for Fig. 2(b) (default 3 > mu* = 1.5)"
    )
    parser.add_argument(
        "--mu-pos-fig3", type=float, default=1.5, help="mu for Fig. 3(b) (default 1.5 > mu* = 1/3)"
    )
    parser.add_argument(
        "--run", metavar="TIMESERIES_NPZ", help="also plot Figs. 7-9 from this timeseries.npz"
    )
    parser.add_argument("--vehicle", default="0", help="vehicle index or name for Figs. 8-9 (default 0)")
    args = parser.parse_args(argv)
    if args.run and not os.path.isfile(args.run):
        print(f"plot_potentials: --run {args.run}: no such file", file=sys.stderr)
        return 2
    vehicle: int | str = int(args.vehicle) if args.vehicle.lstrip("-").isdigit() else args.vehicle
    try:
        written = write_figures(args.out, mu_neg=args.mu_neg, mu_pos_fig2=args.mu_pos_fig2,
                                mu_pos_fig3=args.mu_pos_fig3, run=args.run, vehicle=vehicle)  # fmt: skip
    except (KeyError, IndexError, ValueError) as exc:
        print(f"plot_potentials: {exc}", file=sys.stderr)
        return 2
    for p, _ in written.values():
        print(p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
