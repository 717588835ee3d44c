"""Campaigns (hil/campaign): the --set / --seeds grammar, the runs, validation before flying, the
table, the flight task, execution with failures, Ctrl-C and resume, the plots."""

from __future__ import annotations

import csv
import io
import json
import re
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from gcs.preflight import forecast
from hil.campaign import plots
from hil.campaign.progress import Progress
from hil.campaign.run import batch_size, batches, execute
from hil.campaign.spec import (
    BaseFleet,
    SpecError,
    compact_seeds,
    merge_variations,
    parse_seeds,
    parse_set,
    points,
    read_campaign_file,
    run_id,
    runs,
)
from hil.campaign.table import (
    CSV,
    PARQUET,
    TIMING_COLUMNS,
    CampaignTable,
    concat,
    flatten,
    rows_to_table,
    summary_row,
    varied_keys,
)
from hil.campaign.worker import CampaignSetup, fly_batch, prepare_worker, unpack_row
from hil.campaign.worker import fly as packed_fly
from hil.cli import sweep as cli
from hil.compose import station_config
from hil.fleet import FleetError, load_fleet
from hil.lockstep.simulation import run_lockstep

ROOT = Path(__file__).resolve().parents[2]
PAPER_IDEAL = ROOT / "examples" / "paper-ideal.toml"
PAPER = ROOT / "examples" / "paper.toml"


def short_fleet(tmp_path: Path) -> Path:
    """The paper's fleet for 4 s, one phase, in light Dryden turbulence (so the seed matters)."""
    text = re.sub(r"\[\[schedule\]\][^\[]*", "", PAPER_IDEAL.read_text())
    text = text.replace("duration_s = 30.0", "duration_s = 4.0") + '\n[wind]\nintensity = "light"\n'
    path = tmp_path / "short.toml"
    path.write_text(text)
    return path


# -- the grammar ------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "text,keys,values",
    [
        ("guidance.rate_hz=0.5,1,2,5", ("guidance.rate_hz",), (0.5, 1, 2, 5)),
        ("link.ber=1e-4:1e-2:log3", ("link.ber",), (0.0001, 0.001, 0.01)),
        (
            "link.ber=1e-4:1e-2:log5",
            ("link.ber",),
            (0.0001, 0.000316227766017, 0.001, 0.00316227766017, 0.01),
        ),
        ("formation.C_r=0:1:lin5", ("formation.C_r",), (0.0, 0.25, 0.5, 0.75, 1.0)),
        ("vehicles.loop_rate_hz=50:200:lin4", ("vehicles.loop_rate_hz",), (50, 100, 150, 200)),
        ("link.mode=direct,mavlink", ("link.mode",), ("direct", "mavlink")),
        ("formation.T=[1, 0],[0,1]", ("formation.T",), ([1, 0], [0, 1])),
        ('fleet.description="a,b",plain', ("fleet.description",), ("a,b", "plain")),
        ("wind.intensity=light", ("wind.intensity",), ("light",)),
        (
            "link.downlink.HEARTBEAT+link.ground.HEARTBEAT=0.5,1",
            ("link.downlink.HEARTBEAT", "link.ground.HEARTBEAT"),
            (0.5, 1),
        ),
    ],
)
def test_set_values_ranges_and_linked_keys(text, keys, values):
    v = parse_set(text)
    assert v.keys == keys and v.values == values and v.distribution is None
    assert [type(x) for x in v.values] == [type(x) for x in values]


@pytest.mark.parametrize(
    "text,needle",
    [
        ("guidance.rate_hz", "expected KEY=SPEC"),
        ("fleet.seed=1,2", "use --seeds"),
        ("guidance..rate_hz=1", "not a dotted fleet key"),
        ("a.b+a.b=1", "names a key twice"),
        ("link.ber=-1:1:log3", "A, B > 0"),
        ("link.ber=x:1:lin3", "'x' is not a finite number"),
        ("link.ber=1,,2", "an empty value"),
        ("link.ber=", "no values"),
        ("link.ber=uniform(2,1)", "A < B"),
        ("link.ber=loguniform(0,1)", "A > 0"),
        ("link.ber=normal(0,0)", "SIGMA > 0"),
        ("link.ber=randint(1.5,3)", "integers A <= B"),
        ("link.ber=uniform(1)", "takes two numbers"),
    ],
)
def test_bad_set_is_an_error_naming_the_problem(text, needle):
    with pytest.raises(SpecError, match=re.escape(needle)):
        parse_set(text)


def test_seeds_grammar():
    assert parse_seeds("1-3,7,9-10") == (1, 2, 3, 7, 9, 10)
    assert parse_seeds("5,1,5") == (5, 1)
    assert parse_seeds([3, "1-2"]) == (3, 1, 2)
    assert parse_seeds(0) == (0,)
    assert compact_seeds(parse_seeds("1-3,7,9-10")) == "1-3,7,9-10"
    for bad in ("3-1", "-1", "a", "1.5", ""):
        with pytest.raises(SpecError, match="--seeds"):
            parse_seeds(bad)


def test_sample_is_seeded_keeps_its_points_and_stays_in_bounds():
    ber, cr = parse_set("link.ber=loguniform(1e-5,1e-2)"), parse_set("formation.C_r=uniform(1,3)")
    five = points((ber, cr), 5, sample_seed=7)
    assert points((ber, cr), 5, sample_seed=7) == five
    assert points((ber, cr), 3, sample_seed=7) == five[:3]  # a larger N extends the sample
    assert [p["link.ber"] for p in points((ber,), 5, sample_seed=7)] == [p["link.ber"] for p in five]
    assert points((ber, cr), 5, sample_seed=8) != five
    assert all(1e-5 <= p["link.ber"] <= 1e-2 and 1 <= p["formation.C_r"] <= 3 for p in five)
    picks = points(
        (parse_set("link.mode=choice(direct,mavlink)"), parse_set("vehicle.0.sysid=randint(1,3)")), 40, 0
    )
    assert {p["link.mode"] for p in picks} == {"direct", "mavlink"} and {
        p["vehicle.0.sysid"] for p in picks
    } == {1, 2, 3}


def test_grid_is_the_product_of_the_lists_times_the_sample_times_the_seeds():
    rate, ber = parse_set("guidance.rate_hz=5,50"), parse_set("link.ber=0,1e-3,1e-2")
    pts = points((rate, ber), None)
    assert pts == [{"guidance.rate_hz": r, "link.ber": b} for r in (5, 50) for b in (0, 1e-3, 1e-2)]
    rs = runs("f" * 64, pts, (1, 2))
    assert len(rs) == 12 and len({r.run_id for r in rs}) == 12
    assert [r.seed for r in rs[:4]] == [1, 2, 1, 2] and rs[0].overrides == (
        ("guidance.rate_hz", 5),
        ("link.ber", 0),
    )
    assert run_id("f" * 64, (("a", 1), ("b", 2)), 3) == run_id("f" * 64, (("b", 2), ("a", 1)), 3)
    assert run_id("f" * 64, (("a", 1),), 3) != run_id("e" * 64, (("a", 1),), 3)  # another base fleet
    assert len(runs("f" * 64, points((parse_set("a.b=1,1"),), None), (1,))) == 1  # the same flight once
    mixed = points((rate, parse_set("formation.C_r=uniform(1,3)")), 4, 0)
    assert len(mixed) == 8 and [p["formation.C_r"] for p in mixed[:4]] == [
        p["formation.C_r"] for p in mixed[4:]
    ]
    with pytest.raises(SpecError, match="give --sample N"):
        points((parse_set("formation.C_r=uniform(1,3)"),), None)
    with pytest.raises(SpecError, match="no --set is a distribution"):
        points((rate,), 10)


def test_campaign_file_and_the_command_line_on_top(tmp_path):
    (tmp_path / "c.toml").write_text(
        'fleet = "../examples/paper.toml"\nseeds = [1, "3-4"]\nsample = 3\nout = "o"\n'
        '[set]\n"link.downlink.HEARTBEAT+link.ground.HEARTBEAT" = [0.5, 1.0]\n"link.ber" = "1e-5:1e-3:log3"\n'
        '[set.formation]\nC_r = "uniform(1, 3)"\n'
    )
    (tmp_path / "examples").mkdir()
    cf = read_campaign_file(tmp_path / "c.toml")
    assert Path(cf.fleet) == tmp_path / "../examples/paper.toml" and cf.out == str(tmp_path / "o")
    assert cf.seeds == (1, 3, 4) and cf.sample == 3
    assert [v.keys for v in cf.variations] == [
        ("link.downlink.HEARTBEAT", "link.ground.HEARTBEAT"),
        ("link.ber",),
        ("formation.C_r",),
    ]
    assert cf.variations[0].values == (0.5, 1.0) and cf.variations[1].values == (1e-5, 1e-4, 1e-3)
    merged = merge_variations(cf.variations, (parse_set("link.ber=0"),))
    assert [v.keys for v in merged][-1] == ("link.ber",) and merged[-1].values == (0,) and len(merged) == 3
    (tmp_path / "bad.toml").write_text("fleets = 'x'\n")
    with pytest.raises(SpecError, match=r"fleets: unknown key \(known: fleet, seeds"):
        read_campaign_file(tmp_path / "bad.toml")


# -- validation before anything runs ----------------------------------------------------------------
@pytest.mark.parametrize(
    "fleet,sets,needle",
    [
        (
            PAPER_IDEAL,
            ["guidance.rate_hz=5,-1"],
            "[guidance] rate_hz: must be within 0..1000 Hz (the guidance rate); got -1.0 (variation guidance.rate_hz=-1)",
        ),
        (PAPER_IDEAL, ["guidance.rate=5"], "override guidance.rate: unknown key 'rate'"),
        (PAPER_IDEAL, ["link.ber=0,2"], "[link] ber"),
        (
            PAPER,
            ["link.guidance_rate_hz=0.5"],
            "override link.guidance_rate_hz: no longer accepted: the budget runs at the one guidance rate",
        ),
        (PAPER_IDEAL, ["link.ber=uniform(0,1)"], "give --sample N"),
    ],
)
def test_a_bad_variation_is_one_line_and_exit_2_before_anything_runs(tmp_path, capsys, fleet, sets, needle):
    argv = ["--fleet", str(fleet), "--out", str(tmp_path / "o")] + [a for s in sets for a in ("--set", s)]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("gcs sweep: ") and needle in err[0], err
    assert not (tmp_path / "o").exists()


def test_one_rate_key_varies_a_radio_fleets_guidance_and_budget_together(capsys):
    argv = [
        "--fleet",
        str(PAPER),
        "--set",
        "guidance.rate_hz=0.5,1",
        "--seeds",
        "1-3",
        "--dry-run",
    ]
    assert cli.main(argv) == 0
    assert "2 variations x 3 seeds = 6 runs, all checked" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--seeds", "1-1000000"], "argument --seeds: more than 10000 seeds"),
        (["--seeds", "1-1000000", "--dry-run"], "argument --seeds: more than 10000 seeds"),
        (["--seeds", "1-10**9"], "expected seeds like"),
        (["--seeds", "0-4294967296"], "seeds are within 0..4294967295"),
        (["--seeds", "1-5000", "--set", "guidance.rate_hz=5,10,20"], "15000 flights (points x seeds)"),
        (["--set", "guidance.rate_hz=1:50:lin100000000"], "lin100000000 is 100000000 values"),
        (["--seeds", "1-200", "--max-flights", "100", "--dry-run"], "more than 100 seeds"),
        (["--max-flights", "2000000"], "--max-flights: must be an integer within 1..1000000"),
        (["--set", "link.ber=uniform(0,0.1)", "--sample", "20000"], "20000 flights"),
    ],
)
def test_a_campaign_larger_than_max_flights_is_refused_at_once(tmp_path, capsys, args, needle):
    """Counted from the specs before any list is built: a million seeds answer in milliseconds."""
    import time

    t0 = time.process_time()
    assert cli.main(["--fleet", str(PAPER_IDEAL), "--out", str(tmp_path / "o"), *args]) == 2
    assert time.process_time() - t0 < 2.0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("gcs sweep: ") and needle in err[0], err
    assert not (tmp_path / "o").exists()


def test_max_flights_raises_the_limit(capsys):
    argv = ["--fleet", str(PAPER_IDEAL), "--seeds", "1-20000", "--max-flights", "20000", "--dry-run"]
    assert cli.main(argv) == 0
    assert "1 variation x 20000 seeds = 20000 runs, all checked" in capsys.readouterr().out


# -- the table --------------------------------------------------------------------------------------
def test_flatten_every_scalar_with_dotted_paths():
    flat = flatten(
        {
            "phases": [{"x": 1.5, "T": [1, 0]}],
            "a": {"b": None, "c": np.float64(2.0), "d": True},
            "s": "t",
            "e": [],
        }
    )
    assert flat == {
        "phases.0.x": 1.5,
        "phases.0.T.0": 1,
        "phases.0.T.1": 0,
        "a.b": None,
        "a.c": 2.0,
        "a.d": True,
        "s": "t",
    }
    assert type(flat["a.c"]) is float
    assert summary_row({"link": {"ber": 0.1}, "m": 1}, {"link.ber"}) == {"summary.link.ber": 0.1, "m": 1}


def test_table_column_types_and_their_union():
    t = rows_to_table(
        [{"i": 1, "f": 1, "b": True, "s": "x", "n": None}, {"i": 2, "f": 2.5, "b": None, "s": 3, "n": None}]
    )
    assert [t.schema.field(c).type for c in t.column_names] == [
        pa.int64(),
        pa.float64(),
        pa.bool_(),
        pa.string(),
        pa.null(),
    ]
    assert t.column("s").to_pylist() == ["x", "3"]
    u = concat(t, rows_to_table([{"i": 0.5, "n": 4, "new": "y"}]))
    assert u.schema.field("i").type == pa.float64() and u.column("i").to_pylist() == [1.0, 2.0, 0.5]
    assert u.schema.field("n").type == pa.int64() and u.column("n").to_pylist() == [None, None, 4]
    assert u.column("new").to_pylist() == [None, None, "y"] and u.column("f").to_pylist() == [1.0, 2.5, None]
    assert concat(rows_to_table([{"x": 1}]), rows_to_table([{"x": "a"}])).column("x").to_pylist() == [
        "1",
        "a",
    ]


def test_table_flushes_resumes_and_writes_exact_csv(tmp_path):
    table = CampaignTable(tmp_path, ["guidance.rate_hz"])
    third = 1.0 / 3.0
    rows = [
        {
            "run_id": f"r{i}",
            "seed": i,
            "guidance.rate_hz": 5,
            "error": None,
            "run_wall_s": 0.1,
            "worker": "w",
            "m": third * i,
        }
        for i in range(3)
    ]
    rows[1] = {**rows[1], "error": "RuntimeError: boom", "m": None}
    for r in reversed(rows):
        assert table.add(r)
    assert not table.add(rows[0])  # a run already in the table is not added twice
    table.flush(order={"r0": 0, "r1": 1, "r2": 2})
    back = pq.read_table(tmp_path / PARQUET)
    assert back.column("run_id").to_pylist() == ["r0", "r1", "r2"] and varied_keys(back) == [
        "guidance.rate_hz"
    ]
    assert back.column_names[:6] == ["run_id", "seed", "guidance.rate_hz", "error", "run_wall_s", "worker"]
    with (tmp_path / CSV).open() as fh:
        csv_rows = list(csv.DictReader(fh))
    assert [float(r["m"]) if r["m"] else None for r in csv_rows] == [
        0.0,
        None,
        third * 2,
    ]  # to the last digit
    again = CampaignTable(tmp_path, ["guidance.rate_hz"])
    assert again.done == {"r0", "r1", "r2"} and again.n_rows == 3
    retry = CampaignTable(tmp_path, ["guidance.rate_hz"], drop_failed=True)
    assert retry.done == {"r0", "r2"}


def fly(*args):
    return unpack_row(packed_fly(*args))


# -- the flight task --------------------------------------------------------------------------------
def test_a_row_equals_the_single_flight_of_its_variation_and_seed(tmp_path):
    """A campaign is as deterministic as one flight: a row equals `gcs --fleet F' --lockstep --seed N` (F' = base + the row's variation)."""
    path = short_fleet(tmp_path)
    base = BaseFleet.read(path)
    prepare_worker(base, warm=False)
    overrides = (("guidance.rate_hz", 10.0), ("formation.C_r", 2.5))
    row = fly(base.sha256, overrides, 3, "id3")
    assert row["error"] is None and row["guidance.rate_hz"] == 10.0 and row["seed"] == 3
    config = load_fleet(path, seed=3, overrides=dict(overrides))
    single = run_lockstep(config)  # as hil/cli/gcs.py flies it, preflight warnings included
    single.summary["preflight_warnings"] = [w for f in forecast(station_config(config)) for w in f.warnings]
    expected = flatten(single.summary)
    compared = [k for k in expected if k not in TIMING_COLUMNS]
    assert len(compared) > 100 and "phases.0.max_abs_radius_error_m_at_end" in compared
    assert {k: row[k] for k in compared} == {k: expected[k] for k in compared}
    campaign_columns = {
        "run_id",
        "seed",
        "guidance.rate_hz",
        "formation.C_r",
        "error",
        "run_wall_s",
        "worker",
    }
    assert set(row) - set(expected) == campaign_columns - set(expected)
    other = fly(base.sha256, overrides, 4, "id4", str(tmp_path / "runs"))  # --keep-runs
    assert (
        other["phases.0.max_abs_radius_error_m_at_end"] != row["phases.0.max_abs_radius_error_m_at_end"]
    )  # the seed flies
    kept = flatten(json.loads((tmp_path / "runs" / "id4" / "summary.json").read_text()))
    assert {k: other[k] for k in compared} == {k: kept[k] for k in compared}
    assert (tmp_path / "runs" / "id4" / "timeseries.npz").exists()


def test_a_variation_checked_once_gives_each_seed_the_config_of_a_single_flight():
    for path in (PAPER_IDEAL, PAPER, ROOT / "examples" / "paper-radio.toml"):
        base = BaseFleet.read(path)
        overrides = {"guidance.rate_hz": 10.0, "formation.C_r": 2.5}
        at = base.variation(overrides)
        for seed in (0, 3, 2**32 - 1):
            config = at(seed)
            assert config == base.config(overrides, seed) == load_fleet(path, seed=seed, overrides=overrides)
            assert config.raw["fleet"]["seed"] == seed
        assert at(3).raw is not at(3).raw  # each flight its own document
        with pytest.raises(FleetError, match="seed"):
            at(2**32)  # refused as a single flight refuses it
    with pytest.raises(FleetError):
        BaseFleet.read(PAPER_IDEAL).variation({"guidance.rate_hz": -1.0})


def test_a_batch_of_seeds_is_the_rows_of_its_single_flights(tmp_path):
    """A worker checks the variation once and flies its seeds in a loop: each row is the row of
    that seed's flight alone, in the batch's order (a seed twice: the same row twice)."""
    path = short_fleet(tmp_path)
    base = BaseFleet.read(path)
    prepare_worker(base, warm=False)
    overrides = (("guidance.rate_hz", 10.0), ("formation.C_r", 2.5))
    seeds = ((4, "id4"), (3, "id3"), (4, "id4b"))
    batch = unpack_row(fly_batch(packed_fly, base.sha256, overrides, seeds))
    assert [(r["run_id"], r["seed"], r["error"]) for r in batch] == [
        ("id4", 4, None),
        ("id3", 3, None),
        ("id4b", 4, None),
    ]
    singles = [fly(base.sha256, overrides, seed, rid) for seed, rid in seeds]
    compared = [k for k in singles[0] if k not in TIMING_COLUMNS and k != "worker"]
    assert len(compared) > 100
    for got, single in zip(batch, singles):
        assert list(got) == list(single)  # the same columns in the same order
        assert {k: got[k] for k in compared} == {k: single[k] for k in compared}
    assert batch[0]["min_separation_m"] != batch[1]["min_separation_m"]  # the seed flies
    bad = unpack_row(fly_batch(packed_fly, base.sha256, (("guidance.rate_hz", -1.0),), seeds[:2]))
    assert [r["run_id"] for r in bad] == ["id4", "id3"]
    assert bad[0]["error"] and bad[0]["error"] == bad[1]["error"] and "rate_hz" in bad[0]["error"]


def test_batches_are_consecutive_seeds_of_one_variation():
    campaign = runs("0" * 64, points((parse_set("guidance.rate_hz=5,10"),), None), parse_seeds("1-5"))
    cut = list(batches(campaign, 3))
    assert [len(b) for b in cut] == [3, 2, 3, 2]
    assert [r for b in cut for r in b] == campaign
    assert all(len({r.overrides for r in b}) == 1 for b in cut)
    assert batch_size(10, 2) == 1 and batch_size(64, 2) == 8 and batch_size(10_000, 2) == 8
    assert batch_size(40, 2) == 5 and batch_size(3, 0) == 1


def test_a_failing_flight_is_a_row_with_its_error(tmp_path, monkeypatch):
    base = BaseFleet.read(short_fleet(tmp_path))
    prepare_worker(base, warm=False)

    def broken(config):
        raise RuntimeError("servo design\ndid not converge")

    monkeypatch.setattr("hil.campaign.worker.run_lockstep", broken)
    row = fly(base.sha256, (("guidance.rate_hz", 10.0),), 1, "idx")
    assert row["error"] == "RuntimeError: servo design did not converge"
    assert row["run_wall_s"] >= 0 and "min_separation_m" not in row
    assert fly("0" * 64, (), 1, "idy")["error"].startswith("RuntimeError: this worker was not given")


# -- execution: failures, Ctrl-C, resume ------------------------------------------------------------
def fake_flight(base_sha256, overrides, seed, rid, keep_dir=None):
    """A cheap stand-in for hil.campaign.worker.fly: the seed 2 flight raises."""
    if seed == 2:
        raise ValueError("no lift at seed 2")
    return {
        "run_id": rid,
        "seed": seed,
        **dict(overrides),
        "error": None,
        "run_wall_s": 0.0,
        "worker": "w",
        "metric": seed * 0.1,
    }


class StopAfter(Progress):
    """A progress line whose n-th update is a Ctrl-C."""

    def __init__(self, n):
        super().__init__(0, io.StringIO())
        self.n = n

    def update(self, failed=False):
        super().update(failed)
        if self.done == self.n:
            raise KeyboardInterrupt


@pytest.fixture(scope="module")
def inprocess_client():
    from distributed import Client, LocalCluster

    with (
        LocalCluster(
            processes=False, n_workers=1, threads_per_worker=2, dashboard_address="127.0.0.1:0"
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client


def test_execute_failure_rows_ctrl_c_and_resume(tmp_path, inprocess_client):
    base = BaseFleet.read(short_fleet(tmp_path))
    campaign = runs(base.sha256, points((parse_set("guidance.rate_hz=5,10"),), None), parse_seeds("1-10"))
    out = tmp_path / "out"
    first = execute(
        inprocess_client,
        base,
        campaign,
        CampaignTable(out, ["guidance.rate_hz"]),
        progress=StopAfter(4),
        warm=False,
        task=fake_flight,
    )
    assert first.interrupted and first.flown == 4
    assert pq.read_table(out / PARQUET).num_rows == 4  # what was done is kept
    table = CampaignTable(out, ["guidance.rate_hz"])
    progress = Progress(0, io.StringIO(), interval_s=1e9)
    second = execute(inprocess_client, base, campaign, table, progress=progress, warm=False, task=fake_flight)
    assert not second.interrupted and second.skipped == 4 and second.flown == 16
    assert first.failed + second.failed == 2
    back = pq.read_table(out / PARQUET)
    assert back.num_rows == 20 and len(set(back.column("run_id").to_pylist())) == 20
    assert back.column("run_id").to_pylist() == [r.run_id for r in campaign]  # in the campaign's order
    errors = [e for e in back.column("error").to_pylist() if e]
    assert errors == ["ValueError: no lift at seed 2"] * 2
    assert "16/16 runs" in progress.stream.getvalue()
    third = execute(
        inprocess_client,
        base,
        campaign,
        CampaignTable(out, ["guidance.rate_hz"]),
        warm=False,
        task=fake_flight,
    )
    assert third.flown == 0 and third.skipped == 20
    assert CampaignSetup(base).name == f"formation-hil-campaign-{base.sha256[:16]}"


def test_progress_line():
    p = Progress(10, io.StringIO(), interval_s=0.0)
    p.update(), p.update(failed=True), p.update()
    line = p.stream.getvalue().splitlines()[-1]
    assert re.fullmatch(r"sweep: 3/10 runs, 1 failed, \d+ runs/min, ETA \d+:\d\d", line), line


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_on_a_terminal_is_drawn_by_rich_with_the_same_line(monkeypatch):
    monkeypatch.setenv("TERM", "xterm")
    monkeypatch.setenv("COLUMNS", "120")  # rich's terminal width when it cannot ask the terminal
    p = Progress(0, _Terminal(), prog="gcs sweep")
    p.total = 4  # as hil/campaign/run.py sets it, once it knows what the table lacks
    p.update(), p.update(failed=True), p.update(), p.update()
    p.close()
    text = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", p.stream.getvalue())  # the terminal's control codes
    assert p._live is not None and not p._live.live.is_started  # a rich display, put away at the end
    last = [ln for ln in text.splitlines() if ln.strip()][-1]
    assert re.match(r"gcs sweep: 4/4 runs, 1 failed, \d+ runs/min, ETA 0:00\b", last), last


# -- plots ------------------------------------------------------------------------------------------
def _synthetic_table(out: Path, varied: list[str], rows: list[dict]) -> None:
    table = CampaignTable(out, varied)
    for r in rows:
        table.add(r)
    table.flush()


def test_plots_are_drawn_from_the_table_alone(tmp_path, capsys):
    rng = np.random.default_rng(1)
    rows = []
    for rate in (1, 5, 50):
        for mode in ("direct", "radio"):
            for seed in range(4):
                err = None if (rate, mode, seed) != (1, "radio", 0) else "RuntimeError: x"
                rows.append(
                    {
                        "run_id": f"{rate}{mode}{seed}",
                        "seed": seed,
                        "guidance.rate_hz": rate,
                        "link.mode": mode,
                        "error": err,
                        "run_wall_s": 0.1,
                        "worker": "w",
                        "phases.0.max_abs_radius_error_m_at_end": None
                        if err
                        else float(rng.uniform(0, 3) / rate),
                        "min_separation_m": None if err else float(rng.uniform(1, 2)),
                        "checks.0.name": "phase 0 ring",
                        "checks.0.pass": None if err else bool(seed % 2),
                    }
                )
    _synthetic_table(tmp_path / "a", ["guidance.rate_hz", "link.mode"], rows)
    assert plots.main([str(tmp_path / "a")]) == 0
    names = sorted(p.name for p in (tmp_path / "a" / "plots").iterdir())
    assert names == [
        "guidance.rate_hz.png",
        "guidance.rate_hz_by_link.mode.png",
        "link.mode.png",
        "link.mode_by_guidance.rate_hz.png",
    ]
    assert all((tmp_path / "a" / "plots" / n).stat().st_size > 10_000 for n in names)
    table = pq.read_table(tmp_path / "a" / PARQUET)
    assert plots.metric_columns(table) == [
        "phases.0.max_abs_radius_error_m_at_end",
        "min_separation_m",
        "checks.0.pass",
    ]

    sampled = [
        {
            "run_id": f"s{i}",
            "seed": 1,
            "link.ber": float(b),
            "error": None,
            "run_wall_s": 0.1,
            "worker": "w",
            "min_separation_m": float(1 + b * 100),
        }
        for i, b in enumerate(np.geomspace(1e-5, 1e-2, 40))
    ]
    _synthetic_table(tmp_path / "b", ["link.ber"], sampled)
    levels = plots.Levels([r["link.ber"] for r in sampled], plots.MAX_LEVELS, plots.N_BINS)
    assert levels.log and len(levels.positions) == plots.N_BINS and levels.index(1e-2) == plots.N_BINS - 1
    assert [p.name for p in plots.plot_campaign(tmp_path / "b")] == ["link.ber.png"]

    seeds_only = [
        {
            "run_id": f"q{i}",
            "seed": i,
            "error": None,
            "run_wall_s": 0.1,
            "worker": "w",
            "min_separation_m": float(i),
        }
        for i in range(10)
    ]
    _synthetic_table(tmp_path / "c", [], seeds_only)
    assert [p.name for p in plots.plot_campaign(tmp_path / "c")] == ["metrics.png"]
    assert plots.main([str(tmp_path / "nothing")]) == 2
    assert "table.parquet not found" in capsys.readouterr().err


def test_campaign_record_keeps_one_campaign_per_folder(tmp_path):
    from hil.campaign.record import CampaignMismatch, check_same_campaign, new_record, write_record

    base = BaseFleet.read(short_fleet(tmp_path))
    variations = (parse_set("guidance.rate_hz=5,10"),)
    rec = new_record(
        base=base,
        variations=variations,
        sample=None,
        sample_seed=0,
        seeds=(1, 2, 3, 9),
        n_runs=8,
        varied=["guidance.rate_hz"],
        command=["gcs", "sweep"],
        previous=None,
    )
    path = write_record(tmp_path, rec)
    saved = json.loads(path.read_text())
    assert saved["base_fleet"]["sha256"] == base.sha256 and saved["base_fleet"]["text"] == base.text
    assert saved["seeds"] == "1-3,9" and saved["variations"][0]["values"] == [5, 10]
    assert (
        set(saved["machine"]) == {"hostname", "cpu_count", "python", "platform"}
        and saved["package"]["version"]
    )
    check_same_campaign(saved, tmp_path, base.sha256, ["guidance.rate_hz"])
    with pytest.raises(CampaignMismatch, match="another base fleet"):
        check_same_campaign(saved, tmp_path, "0" * 64, ["guidance.rate_hz"])
    with pytest.raises(CampaignMismatch, match="varies guidance.rate_hz, not link.ber"):
        check_same_campaign(saved, tmp_path, base.sha256, ["link.ber"])
    again = new_record(
        base=base,
        variations=variations,
        sample=None,
        sample_seed=0,
        seeds=(1,),
        n_runs=2,
        varied=["guidance.rate_hz"],
        command=["gcs", "sweep", "again"],
        previous=saved,
    )
    assert again["history"][0]["command"] == ["gcs", "sweep"]
