"""Benchmark of the potential-field velocity (gcs.potential.velocity_field). Prints figures only.

Usage::

    .venv/bin/python tools/bench_potential.py            # full run (about a minute)
    .venv/bin/python tools/bench_potential.py --quick    # fewer repeats

What it measures (targets from the brief: <= 5 ms per call at n = 1000, growth close to
n log n, tens of microseconds at n = 3):

1. n = 3 (the paper's fleet, every guidance update): the plain-float kernel that
   velocity_field uses for n <= 10, next to the vectorised numpy path on the same input.
2. The path thresholds: plain-float, vectorised exact all-pairs and KD-tree cutoff times for
   n from 4 to 256 (this is how _SCALAR_MAX_N = 10 and Pattern.all_pairs_max_n = 40 were chosen).
3. Scaling over n = 10, 100, 1000, 10000 on a square grid in the formation plane, with the
   spacing chosen so each interior vehicle has about 30 neighbours inside the cutoff (printed,
   with the measured mean), and the log-log slope over 100..10000.
4. At n = 1000: exact all-pairs against the cutoff, in the same run.
5. Peak memory of one call at n = 10000: tracemalloc peak (numpy buffers; scipy's KD-tree
   allocates in C++ and is not traced), and in a fresh subprocess the peak resident set size
   during the call (VmHWM reset via /proc/self/clear_refs just before it) minus the RSS before.
   ru_maxrss alone is not used as a delta: import-time peaks exceed the call's.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import time
import tracemalloc

import numpy as np

from gcs.potential import Pattern, cutoff_error_bound, velocity_field
from gcs.potential import field as F
from gcs.potential import repulsion as R

PAPER = Pattern(C_h=2.0, C_e=1.0, L_e=1.0, C_r=2.0, L_r=2.0, mu=0.0, rho_d=5.0, T=(1.0, 0.0),
                euler_deg=(0.0, 0.0, 0.0), speed_mps=12.5)  # fmt: skip
TARGET_NEIGHBOURS = 30


def time_call(fn, *, min_time_s: float, runs: int) -> tuple[float, float]:
    """(median, min) seconds per call over ``runs`` batches of at least ``min_time_s`` each."""
    fn()  # warm up
    t0 = time.perf_counter()
    fn()
    one = max(time.perf_counter() - t0, 1e-7)
    k = max(1, int(min_time_s / one))
    per_call = []
    for _ in range(runs):
        t0 = time.perf_counter()
        for _ in range(k):
            fn()
        per_call.append((time.perf_counter() - t0) / k)
    return statistics.median(per_call), min(per_call)


def grid_positions(n: int, spacing_m: float) -> np.ndarray:
    """n vehicles on a square grid in the horizontal plane, centred on the formation centre."""
    side = int(math.ceil(math.sqrt(n)))
    i, j = np.divmod(np.arange(n), side)
    pos = np.stack([i * spacing_m, j * spacing_m, np.zeros(n)], axis=1)
    return np.ascontiguousarray(pos - pos.mean(axis=0))


def interior_neighbours(spacing_m: float, cutoff_m: float) -> int:
    """Lattice points within the cutoff of an interior grid vehicle (excluding itself)."""
    m = int(cutoff_m / spacing_m) + 1
    a = np.arange(-m, m + 1)
    ii, jj = np.meshgrid(a, a)
    return int(np.count_nonzero((ii**2 + jj**2) * spacing_m**2 <= cutoff_m**2)) - 1


def mean_neighbours(pos: np.ndarray, cutoff_m: float) -> float:
    if len(pos) < 2:
        return 0.0
    i, _, _, _ = R._neighbour_pairs(pos, cutoff_m)
    return 2.0 * i.size / len(pos)


def numpy_exact_velocity(pos: np.ndarray, p: Pattern) -> np.ndarray:
    """velocity_field's vectorised exact path, forced (for comparison at small n)."""
    v = F._attractive_gradient(pos, p)
    v += R._repulsion_exact(pos, p.C_r, p.L_r, False, True)[1]
    return p._derived.drift - v


def numpy_cutoff_velocity(pos: np.ndarray, p: Pattern) -> np.ndarray:
    v = F._attractive_gradient(pos, p)
    v += R._repulsion_cutoff(pos, p.C_r, p.L_r, p._derived.cutoff_m, False, True)[1]
    return p._derived.drift - v


_RSS_CHILD = r"""
import resource, sys
sys.path.insert(0, {tools!r})
import bench_potential as b
from gcs.potential import velocity_field

def status_kib(key):
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(key + ":"):
                return int(line.split()[1])
    return -1

pos = b.grid_positions({n}, {spacing})
p = b.PAPER.replace(all_pairs_max_n={max_n})
rss_before = status_kib("VmRSS")
try:  # reset the peak-RSS counter (VmHWM) so the call's own peak shows (Linux >= 4.0)
    with open("/proc/self/clear_refs", "w") as fh:
        fh.write("5")
    reset = 1
except OSError:
    reset = 0
velocity_field(pos, p)
print(rss_before, status_kib("VmHWM"), reset, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def rss_growth_kib(n: int, spacing: float, max_n: int) -> tuple[int, int, bool, int]:
    """In a fresh process: (VmRSS before the call, peak VmHWM during it, whether the peak
    counter could be reset, ru_maxrss) in KiB."""
    code = _RSS_CHILD.format(
        tools=os.path.dirname(os.path.abspath(__file__)), n=n, spacing=spacing, max_n=max_n
    )
    out = subprocess.run(
        [sys.executable, "-c", code], check=True, capture_output=True, text=True
    ).stdout.split()
    return int(out[0]), int(out[1]), out[2] == "1", int(out[3])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer, shorter repeats")
    args = parser.parse_args(argv)
    min_time, runs = (0.05, 3) if args.quick else (0.25, 7)
    p = PAPER
    rc = p.cutoff_for(10**9)
    print("bench_potential: gcs.potential.velocity_field")
    print(f"  python {sys.version.split()[0]}, numpy {np.__version__}, cpus {os.cpu_count()}, "
          f"load average {os.getloadavg()[0]:.2f} (other work on the machine inflates times)")  # fmt: skip
    print(f"  pattern: paper scenario C_h = C_r = L_r = 2, T = [1 0], rho_d = 5; cutoff r_c = "
          f"L_r ln(C_r/(L_r tol)) = {rc:.2f} m (tol {p.cutoff_tol_mps:g} m/s per pair)")  # fmt: skip
    print("  times: median (min) over batches; us = microseconds")

    # 1. n = 3 ------------------------------------------------------------------------------
    pos3 = np.random.default_rng(0).normal(scale=5.0, size=(3, 3))
    med, mn = time_call(lambda: velocity_field(pos3, p), min_time_s=min_time, runs=runs)
    med_np, mn_np = time_call(lambda: numpy_exact_velocity(pos3, p), min_time_s=min_time, runs=runs)
    tilted = p.replace(euler_deg=(20.0, 10.0, 45.0))
    med_t, mn_t = time_call(lambda: velocity_field(pos3, tilted), min_time_s=min_time, runs=runs)
    print("\n[1] n = 3, one guidance update")
    print(f"  velocity_field (plain-float kernel), flat pattern : {med * 1e6:7.1f} us ({mn * 1e6:.1f})")
    print(f"  velocity_field (plain-float kernel), tilted plane : {med_t * 1e6:7.1f} us ({mn_t * 1e6:.1f})")
    print(f"  vectorised numpy path on the same input          : {med_np * 1e6:7.1f} us ({mn_np * 1e6:.1f})")
    print(f"  -> 100x real time at 5 Hz guidance needs 500 updates/s; one costs {med * 1e6:.0f} us "
          f"({med * 500:.2%} of a core)")  # fmt: skip

    # 2. thresholds -------------------------------------------------------------------------
    print("\n[2] path thresholds (grid spacing 9 m): time per velocity_field-equivalent call")
    print(f"  {'n':>5} {'plain-float':>12} {'numpy exact':>12} {'KD cutoff':>12}")
    for n in (4, 8, 10, 12, 16, 24, 32, 40, 48, 64, 96, 128, 256):
        pos = grid_positions(n, 9.0)
        row = []
        if n <= 32:
            row.append(time_call(lambda: F._velocity_scalar(pos, p), min_time_s=min_time / 2, runs=3)[0])
        else:
            row.append(float("nan"))
        row.append(time_call(lambda: numpy_exact_velocity(pos, p), min_time_s=min_time / 2, runs=3)[0])
        row.append(time_call(lambda: numpy_cutoff_velocity(pos, p), min_time_s=min_time / 2, runs=3)[0])
        cells = [f"{t * 1e6:10.0f}us" if t == t else f"{'-':>12}" for t in row]
        print(f"  {n:>5} " + " ".join(cells))
    print(
        f"  in use: plain-float for n <= {F._SCALAR_MAX_N}, exact numpy for n <= {p.all_pairs_max_n}, KD cutoff above"
    )

    # 3. scaling ----------------------------------------------------------------------------
    spacing = rc * math.sqrt(math.pi / TARGET_NEIGHBOURS)
    print(f"\n[3] scaling: square grid in the formation plane, spacing {spacing:.2f} m = r_c sqrt(pi/30); "
          f"an interior vehicle has {interior_neighbours(spacing, rc)} neighbours within r_c")  # fmt: skip
    print(f"  {'n':>6} {'path':>12} {'mean nbrs':>10} {'median':>10} {'min':>10}")
    ns = (10, 100, 1000, 10000)
    medians = {}
    for n in ns:
        pos = grid_positions(n, spacing)
        path = "plain-float" if n <= F._SCALAR_MAX_N else "exact" if n <= p.all_pairs_max_n else "KD cutoff"
        med, mn = time_call(lambda: velocity_field(pos, p), min_time_s=min_time, runs=runs)
        medians[n] = med
        print(f"  {n:>6} {path:>12} {mean_neighbours(pos, rc):>10.1f} {med * 1e3:>8.3f}ms {mn * 1e3:>8.3f}ms")
    fit_n = np.array([100, 1000, 10000], dtype=float)
    slope = np.polyfit(np.log(fit_n), np.log([medians[int(n)] for n in fit_n]), 1)[0]
    nlogn = np.polyfit(np.log(fit_n), np.log(fit_n * np.log(fit_n)), 1)[0]
    print(
        f"  fitted growth exponent over n = 100..10000: {slope:.2f} (n log n would give {nlogn:.2f}, n^2 gives 2)"
    )
    print(
        f"  target <= 5 ms at n = 1000: {'met' if medians[1000] <= 5e-3 else 'MISSED'} ({medians[1000] * 1e3:.2f} ms)"
    )

    # 4. exact vs cutoff at n = 1000 ----------------------------------------------------------
    pos = grid_positions(1000, spacing)
    exact_p = p.replace(all_pairs_max_n=10**9)
    med_e, mn_e = time_call(lambda: velocity_field(pos, exact_p), min_time_s=min_time, runs=max(3, runs // 2))
    med_c, mn_c = time_call(lambda: velocity_field(pos, p), min_time_s=min_time, runs=runs)
    err = np.linalg.norm(velocity_field(pos, exact_p) - velocity_field(pos, p), axis=1)
    bound = cutoff_error_bound(pos, p)
    print("\n[4] n = 1000, same grid: exact all-pairs vs cutoff")
    print(f"  exact all-pairs : {med_e * 1e3:8.2f} ms ({mn_e * 1e3:.2f})")
    print(f"  KD-tree cutoff  : {med_c * 1e3:8.2f} ms ({mn_c * 1e3:.2f})   speed-up {med_e / med_c:.1f}x")
    print(f"  |v error| max {err.max():.2e} m/s, stated bound max {bound.grad_mps.max():.2e} m/s "
          f"(vehicles beyond r_c per vehicle: mean {bound.outside.mean():.0f})")  # fmt: skip

    # 5. memory at n = 10000 ----------------------------------------------------------------
    pos = grid_positions(10000, spacing)
    velocity_field(pos, p)
    tracemalloc.start()
    velocity_field(pos, p)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    rss_before, hwm, was_reset, maxrss = rss_growth_kib(10000, spacing, p.all_pairs_max_n)
    n_pairs = int(mean_neighbours(pos, rc) * 10000 / 2)
    print("\n[5] peak memory of one call at n = 10000")
    print(f"  tracemalloc peak (numpy buffers, not the KD-tree's C++ heap): {peak / 2**20:.1f} MiB "
          f"for {n_pairs} pairs ({peak / max(n_pairs, 1):.0f} B/pair)")  # fmt: skip
    if was_reset:
        print(
            f"  fresh process, peak RSS (VmHWM, reset just before the call) - RSS before: "
            f"{(hwm - rss_before) / 1024:.1f} MiB (includes the KD-tree); RSS before {rss_before / 1024:.1f} MiB"
        )
    else:
        print(f"  fresh process: could not reset VmHWM; ru_maxrss {maxrss / 1024:.1f} MiB, RSS before the call "
              f"{rss_before / 1024:.1f} MiB (an upper bound only)")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
