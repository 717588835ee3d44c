"""hil/summary.py's timeseries.csv: one row per (sample, vehicle), each value formatted as its
column says (t and positions to 0.1 mm, angles, rates and inputs to 1e-6), a vehicle name with
a comma or a quote quoted as the csv module quotes it, CRLF line ends."""

from __future__ import annotations

import csv

import numpy as np

from hil.summary import CSV_SCALARS, write_timeseries_csv


def _expected_row(ts, k, i, name):
    """The row as formatting each value with its f-string format gives it."""
    row = [f"{ts['t_s'][k]:.4f}", name, str(int(ts["phase_index"][k])), f"{ts['rho_d_m'][k]:g}"]
    row += [f"{v:.4f}" for v in ts["pos_ned_m"][k, i]]
    row += [f"{v:.4f}" for v in ts["pos_form_m"][k, i]]
    row += [f"{v:.4f}" for v in ts["vel_ned_mps"][k, i]]
    row += [f"{v:.6f}" for v in ts["euler_rad"][k, i]]
    row += [f"{v:.6f}" for v in ts["rates_rps"][k, i]]
    row += [f"{ts[key][k, i]:.6f}" for key in CSV_SCALARS]
    row += [f"{ts['target_rho_m'][k]:.6f}", f"{ts['centroid_offset_m'][k]:.6f}"]
    row += [f"{v:.4f}" for v in ts["centroid_ned_m"][k]]
    row += [f"{v:.6f}" for v in ts["surf_cmd"][k, i]]
    row += [f"{v:.6f}" for v in ts["surf"][k, i]]
    return row


def test_every_value_as_its_column_formats_it(paper_run, tmp_path):
    ts = dict(paper_run.timeseries)
    n = len(ts["names"])
    ts["names"] = np.array(['A,"1"', *[str(x) for x in ts["names"][1:]]])
    ts["shape_error_m"] = ts["shape_error_m"].copy()
    ts["shape_error_m"][0, 0] = np.nan  # before the first target: formatted as nan
    ts["shape_error_m"][1, 0] = -0.0
    path = tmp_path / "timeseries.csv"
    write_timeseries_csv(ts, path)
    raw = path.read_bytes()
    assert raw.count(b"\r\n") == 1 + ts["t_s"].shape[0] * n and b'"A,""1"""' in raw
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], rows[1:]
    assert len(header) == len(body[0]) and header[:2] == ["t_s", "vehicle"]
    assert len(body) == ts["t_s"].shape[0] * n
    names = [str(x) for x in ts["names"]]
    T = ts["t_s"].shape[0]
    for k in sorted({0, 1, 2, T // 2, T - 1}):
        for i in range(n):
            assert body[k * n + i] == _expected_row(ts, k, i, names[i]), (k, i)
    assert body[0][header.index("shape_error_m")] == "nan"
    assert body[n][header.index("shape_error_m")] == "-0.000000"
