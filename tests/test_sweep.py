"""``testbench sweep``: grid parsing, seeds, engine-independent CSV, statistics and claim shares.

Quick tier: short runs (30 s experiments, 3 seeds). The Dask LocalCluster comparison is in the
slow tier (the cluster takes several seconds to start); in CI it fails rather than skips when
``dask.distributed`` is missing.
"""

from __future__ import annotations

import argparse
import csv
import filecmp
import io
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from testbench.application.config import load_suite
from testbench.application.sweep import (
    CSV_NAME,
    JOURNAL_NAME,
    MD_NAME,
    Task,
    add_sweep_parser,
    cmd_sweep,
    plan,
    read_journal,
    run_sweep,
    run_task,
    task_key,
)
from testbench.application.sweep_executors import WORKER_ENV, local_executor, worker_info
from testbench.application.sweep_grid import parse_grid
from testbench.application.sweep_markdown import render_markdown
from testbench.application.sweep_table import claim_shares, claim_verdicts, format_csv, read_csv
from testbench.core.errors import ConfigError
from testbench.core.errors import TestbenchError as BenchError
from testbench.evaluation.formatting import fmt
from testbench.evaluation.paper import TIE_REL
from testbench.evaluation.statistics import summarize, wilson_interval

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "experiments" / "paper.toml"
SWING = ROOT / "experiments" / "swing.toml"
DURATION = 30.0  # the experiments' warm-up is 20 s: 10 s scored
SEEDS = 3


@pytest.fixture(scope="module")
def paper_tasks() -> list[Task]:
    suite = load_suite(PAPER, duration_s=DURATION)
    return plan(suite, SEEDS, base_dir=PAPER.parent)


@pytest.fixture(scope="module")
def pool():
    """Two local worker processes, shared by the tests of this module (spawning costs seconds)."""
    with local_executor(2) as ex:
        yield ex


@pytest.fixture(scope="module")
def sweep_two_workers(tmp_path_factory, paper_tasks, pool) -> Path:
    out = tmp_path_factory.mktemp("sweep2")
    seen: list[tuple[int, int]] = []
    run_sweep(paper_tasks, out, executor=pool, progress=lambda d, t: seen.append((d, t)), title="paper")
    assert seen[0] == (0, len(paper_tasks)) and seen[-1] == (len(paper_tasks), len(paper_tasks))
    assert [d for d, _ in seen] == list(range(len(paper_tasks) + 1))
    return out


# ------------------------------------------------------------------------------------------ grid
def test_parse_grid_product_order_and_types():
    g = parse_grid(["estimators.cf.kp=0.5,1,2", "imu.preset=paper-3dm-e10a,mpu-6050"])
    assert len(g) == 6
    assert g[0] == {"estimators.cf.kp": 0.5, "imu.preset": "paper-3dm-e10a"}
    assert g[1] == {"estimators.cf.kp": 0.5, "imu.preset": "mpu-6050"}  # last option varies fastest
    assert g[5] == {"estimators.cf.kp": 2, "imu.preset": "mpu-6050"}
    kinds = [type(p["estimators.cf.kp"]) for p in g[::2]]
    assert kinds == [float, int, int]
    assert parse_grid([]) == [{}] and parse_grid(None) == [{}]
    g = parse_grid(['x.s="a,b",plain', "x.b=true,false", "x.arr=[1, 2],[3]", "x.e=1e-3"])
    assert [p["x.s"] for p in g[::4]] == ["a,b", "plain"]
    assert {p["x.b"] for p in g} == {True, False}
    assert {json.dumps(p["x.arr"]) for p in g} == {"[1, 2]", "[3]"}
    assert g[0]["x.e"] == 0.001


@pytest.mark.parametrize(
    "spec",
    ["nokey", "=1,2", "a.b=", "a.b=1,,2", "a..b=1", "a.b=[1,2", 'a.b="open', "a.b=x y"],
)
def test_parse_grid_malformed(spec):
    with pytest.raises(ConfigError):
        parse_grid([spec])


def test_parse_grid_refuses_duplicates_and_reserved_keys():
    with pytest.raises(ConfigError, match="two --grid"):
        parse_grid(["a.b=1", "a.b=2"])
    with pytest.raises(ConfigError, match="overlaps"):
        parse_grid(["a.b=1", "a.b.c=2"])
    with pytest.raises(ConfigError) as exc:
        parse_grid(["experiment.seed=1,2"])
    assert exc.value.key == "experiment.seed"


@pytest.mark.parametrize(
    ("spec", "key"),
    [
        ("estimators.cf.kpp=1,2", "estimators.cf.kpp"),
        ("imu.no_such_key=1", "imu.no_such_key"),
        ("nosuchtable.x=1", "nosuchtable"),
        ("estimators.cf.kp=-1", "estimators.cf.kp"),
        ("imu.preset=paper-3dm-e10a,no-such-imu", "imu.preset"),
        ("imu.preset.x=1", "imu.preset.x"),
    ],
)
def test_plan_fails_fast_naming_the_key(spec, key):
    suite = load_suite(PAPER, duration_s=DURATION)
    with pytest.raises(ConfigError) as exc:
        plan(suite, 2, parse_grid([spec]), base_dir=PAPER.parent)
    assert exc.value.key == key, str(exc.value)


def test_plan_refuses_bad_counts_and_warmup():
    suite = load_suite(SWING, duration_s=DURATION)
    for bad in (0, -1, 1.5, True):
        with pytest.raises(BenchError):
            plan(suite, bad)  # type: ignore[arg-type]
    for duration in (20.0, 20.02):  # 20.02 s at 20 Hz: the last sample is at 19.95 s < warm-up
        with pytest.raises(ConfigError) as exc:
            plan(load_suite(SWING, duration_s=duration), 1)
        assert exc.value.key == "scoring.warmup_s"


def test_plan_grid_values_reach_the_run_config():
    suite = load_suite(PAPER, duration_s=DURATION)
    tasks = plan(suite, 2, parse_grid(["estimators.cf.kp=0.5,2", "imu.preset=mpu-6050"]))
    assert len(tasks) == 2 * 2 * 2
    t = next(t for t in tasks if t.experiment == "swing" and t.grid_index == 1 and t.replica == 1)
    table = json.loads(t.table_json)
    assert table["estimators"]["cf"]["kp"] == 2
    assert table["imu"]["preset"] == "mpu-6050"
    assert table["experiment"]["seed"] == t.seed
    assert table["experiment"]["duration_s"] == DURATION
    assert dict(t.grid) == {"estimators.cf.kp": 2, "imu.preset": "mpu-6050"}


# ----------------------------------------------------------------------------------------- seeds
def test_seeds_are_the_configured_seed_plus_replica():
    suite = load_suite(PAPER, duration_s=DURATION)
    tasks = plan(suite, 4, parse_grid(["estimators.cf.kp=1,2"]))
    for e in suite.experiments:
        mine = [t for t in tasks if t.experiment == e.name]
        assert [t.seed for t in mine] == [e.seed + i for i in range(4)] * 2  # same seeds at every grid point
        assert [t.replica for t in mine] == list(range(4)) * 2
    assert [t.order for t in tasks] == sorted(t.order for t in tasks)
    again = plan(load_suite(PAPER, duration_s=DURATION), 4, parse_grid(["estimators.cf.kp=1,2"]))
    assert again == tasks  # deterministic, task by task
    based = plan(suite, 3, base_seed=7)
    assert [t.seed for t in based] == [7, 8, 9, 7, 8, 9]


def test_replica_zero_is_the_configured_run_and_rows_depend_on_the_task_only(paper_tasks):
    from testbench.application.runner import Timings, compute_run
    from testbench.application.sweep_table import flatten_scores
    from testbench.evaluation.metrics import score_run

    swing = load_suite(SWING, duration_s=DURATION).experiments[0]
    task = next(t for t in paper_tasks if t.experiment == "swing" and t.replica == 0)
    row = run_task(task)
    run, _ = compute_run(swing, Timings())
    expected = flatten_scores(score_run(run, swing.estimation.warmup_s))
    assert {k: row[k] for k in expected} == expected
    assert row["seed"] == swing.seed
    assert run_task(task) == row
    other = run_task(next(t for t in paper_tasks if t.experiment == "swing" and t.replica == 1))
    assert other["gyro_rmse.raw.x"] != row["gyro_rmse.raw.x"]  # another seed, other draws


# ---------------------------------------------------------------------------------------- engines
def test_worker_processes_run_single_threaded_blas():
    with local_executor(1) as ex:  # a fresh worker: the initializer ran before anything loaded numpy
        info = ex.submit(worker_info).result()
    assert info["pid"] != os.getpid()
    assert info["env"] == WORKER_ENV
    assert info["numpy"] is False  # set before numpy loaded in the worker, so it takes effect


def test_one_and_two_workers_write_identical_files(tmp_path, paper_tasks, sweep_two_workers):
    one = tmp_path / "one"
    run_sweep(paper_tasks, one, workers=1, title="paper")
    for name in (CSV_NAME, MD_NAME):
        assert filecmp.cmp(one / name, sweep_two_workers / name, shallow=False), name


def test_refuses_to_overwrite_without_force(tmp_path, pool):
    (tmp_path / CSV_NAME).write_text("old\n")
    tasks = plan(load_suite(SWING, duration_s=DURATION), 1)
    with pytest.raises(BenchError, match="--force"):
        run_sweep(tasks, tmp_path, executor=pool)
    assert (tmp_path / CSV_NAME).read_text() == "old\n"
    assert not (tmp_path / MD_NAME).exists()
    run_sweep(tasks, tmp_path, executor=pool, force=True)
    assert len(read_csv(tmp_path / CSV_NAME)) == 1
    assert {p.name for p in tmp_path.iterdir()} == {CSV_NAME, MD_NAME}  # no temp files left


def test_a_failing_run_names_itself_and_writes_nothing(tmp_path, pool):
    import dataclasses
    import pickle

    from testbench.application.sweep import RunFailed

    tasks = plan(load_suite(SWING, duration_s=DURATION), 2)
    table = json.loads(tasks[1].table_json)
    table["imu"]["preset"] = "no-such-imu"
    bad = [tasks[0], dataclasses.replace(tasks[1], table_json=json.dumps(table))]
    with pytest.raises(
        RunFailed, match=r"run swing grid point 0 replica 1 \(seed 20190703\): imu.preset"
    ) as exc:
        run_sweep(bad, tmp_path, executor=pool)
    assert exc.value.exit_code == 2  # a config problem stays "bad input"
    assert str(pickle.loads(pickle.dumps(exc.value))) == str(exc.value)
    assert {p.name for p in tmp_path.iterdir()} <= {JOURNAL_NAME}  # no sweep.csv / sweep.md
    kept = read_journal(tmp_path / JOURNAL_NAME)
    assert set(kept) <= {task_key(tasks[0])}  # only a finished good run is kept


@pytest.mark.slow
def test_dask_local_cluster_writes_the_identical_csv(tmp_path, paper_tasks, sweep_two_workers):
    if os.environ.get("CI"):
        import distributed  # noqa: F401  (CI must install it: the test must run there, not skip)
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
    ) as cluster:
        run_sweep(paper_tasks, tmp_path, scheduler=cluster.scheduler_address, title="paper")
    assert (tmp_path / CSV_NAME).read_bytes() == (sweep_two_workers / CSV_NAME).read_bytes()
    assert (tmp_path / MD_NAME).read_bytes() == (sweep_two_workers / MD_NAME).read_bytes()


def test_unreachable_scheduler_is_a_clear_error(tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.setattr("testbench.application.sweep_executors.CONNECT_TIMEOUT_S", 1.0)
    tasks = plan(load_suite(SWING, duration_s=DURATION), 1)
    with pytest.raises(BenchError, match="Dask scheduler"):
        run_sweep(tasks, tmp_path, scheduler="tcp://127.0.0.1:9")


# ------------------------------------------------------------------------------------------- CSV
def test_csv_rows_sorted_and_floats_round_trip(sweep_two_workers, paper_tasks):
    text = (sweep_two_workers / CSV_NAME).read_text()
    raw = list(csv.DictReader(io.StringIO(text)))
    assert [(r["experiment"], int(r["replica"])) for r in raw] == [
        (t.experiment, t.replica) for t in paper_tasks
    ]
    assert [int(r["seed"]) for r in raw] == [t.seed for t in paper_tasks]
    header = text.splitlines()[0].split(",")
    assert header[:4] == ["experiment", "grid_point", "replica", "seed"]
    for col in (
        "gyro_rmse.rls.x",
        "attitude.cf.roll.mean",
        "attitude.rwrls_acf.pitch.rmse",
        "claim.rls_lt_raw.x",
    ):
        assert col in header
    assert "attitude.cf.motion_class_fraction" not in header  # None for the CF: no column
    rows = read_csv(sweep_two_workers / CSV_NAME)
    assert format_csv(rows) == text  # repr floats: reading back gives the same bits


# ------------------------------------------------------------------------------------ statistics
def _column(rows, experiment, col):
    return np.array(
        [r[col] for r in rows if r["experiment"] == experiment and r[col] is not None], dtype=float
    )


def test_statistics_against_an_independent_computation(sweep_two_workers):
    with open(sweep_two_workers / CSV_NAME, newline="") as f:
        raw = list(csv.DictReader(f))
    for experiment in ("static", "swing"):
        for col in ("gyro_rmse.raw.y", "attitude.cf.pitch.mean", "attitude.rwrls_acf.roll.std"):
            x = np.array([float(r[col]) for r in raw if r["experiment"] == experiment])
            assert x.size == SEEDS
            s = summarize(x.tolist())
            assert s.n == SEEDS
            assert s.mean == pytest.approx(x.mean(), rel=1e-12)
            assert s.std == pytest.approx(x.std(ddof=1), rel=1e-12)
            lo, hi = stats.t.interval(0.95, SEEDS - 1, loc=x.mean(), scale=stats.sem(x))
            assert (s.ci_low, s.ci_high) == (pytest.approx(lo, rel=1e-9), pytest.approx(hi, rel=1e-9))
            assert s.ci_low < s.mean < s.ci_high


def test_summarize_edge_cases():
    s = summarize([2.0, None, 4.0])
    assert s.n == 2 and s.mean == 3.0 and s.std == pytest.approx(math.sqrt(2.0))
    one = summarize([1.5])
    assert one.n == 1 and one.mean == 1.5 and math.isnan(one.std) and math.isnan(one.ci_low)
    assert summarize([]).n == 0
    # a known interval: n = 4, t_{0.975, 3} = 3.182446
    s = summarize([1.0, 2.0, 3.0, 4.0])
    assert s.ci_high - s.mean == pytest.approx(3.182446305 * math.sqrt(5.0 / 3.0) / 2.0, rel=1e-8)


def test_wilson_interval():
    lo, hi = wilson_interval(3, 3)
    assert hi == 1.0 and lo == pytest.approx(0.4385, abs=1e-4)
    lo, hi = wilson_interval(50, 100)
    assert lo == pytest.approx(0.4038, abs=1e-4) and hi == pytest.approx(0.5962, abs=1e-4)
    assert all(math.isnan(v) for v in wilson_interval(0, 0))


def _holds(a: float, b: float) -> bool:
    return a < b and abs(a - b) > TIE_REL * max(abs(a), abs(b))


def test_claim_shares_against_the_metric_columns(sweep_two_workers):
    rows = read_csv(sweep_two_workers / CSV_NAME)
    for experiment in ("static", "swing"):
        group = [r for r in rows if r["experiment"] == experiment]
        shares = {(s.claim.id, s.key): s for s in claim_shares(group)}
        for ax in "xyz":
            raw, rls, rwrls = (
                _column(rows, experiment, f"gyro_rmse.{s}.{ax}") for s in ("raw", "rls", "rwrls")
            )
            expect = np.mean([_holds(a, b) for a, b in zip(rls, raw, strict=True)])
            assert shares["rls_lt_raw", ax].share == pytest.approx(expect)
            expect = np.mean([_holds(a, b) for a, b in zip(rwrls, rls, strict=True)])
            assert shares["rwrls_lt_rls", ax].share == pytest.approx(expect)
            assert shares["rls_lt_raw", ax].diff.mean == pytest.approx(float(np.mean(rls - raw)), rel=1e-12)
        for angle in ("roll", "pitch", "heading"):
            acf = np.abs(_column(rows, experiment, f"attitude.rwrls_acf.{angle}.mean"))
            cf = np.abs(_column(rows, experiment, f"attitude.cf.{angle}.mean"))
            s = shares["acf_lt_cf", angle]
            assert s.share == pytest.approx(np.mean([_holds(a, b) for a, b in zip(acf, cf, strict=True)]))
            assert s.holds + s.fails + s.ties == s.checked == SEEDS
            assert s.judged is (angle != "heading")


def test_claim_verdicts_and_shares_on_constructed_rows():
    base = {"experiment": "e", "grid_point": 0}
    metrics = [
        {"gyro_rmse.raw.x": 1.0, "gyro_rmse.rls.x": 0.5, "gyro_rmse.rwrls.x": 0.6},  # rls holds, rwrls fails
        {"gyro_rmse.raw.x": 1.0, "gyro_rmse.rls.x": 0.999, "gyro_rmse.rwrls.x": 0.4},  # rls ties
        {"gyro_rmse.raw.x": 1.0, "gyro_rmse.rls.x": 0.2, "gyro_rmse.rwrls.x": 0.1},  # both hold
        {
            "gyro_rmse.raw.x": 1.0,
            "gyro_rmse.rls.x": 0.3,
            "attitude.cf.roll.mean": 0.4,
            "attitude.rwrls_acf.roll.mean": -0.1,  # compared as |-0.1| < |0.4|
        },
    ]
    rows = [{**base, **m, **claim_verdicts(m)} for m in metrics]
    assert [r["claim.rls_lt_raw.x"] for r in rows] == ["holds", "tie", "holds", "holds"]
    assert [r["claim.rwrls_lt_rls.x"] for r in rows] == ["fails", "holds", "holds", None]
    assert rows[3]["claim.acf_lt_cf.roll"] == "holds"
    shares = {(s.claim.id, s.key): s for s in claim_shares(rows)}
    s = shares["rls_lt_raw", "x"]
    assert (s.holds, s.fails, s.ties, s.checked, s.share) == (3, 0, 1, 4, 0.75) and s.most
    s = shares["rwrls_lt_rls", "x"]
    assert (s.holds, s.checked) == (2, 3) and s.most  # the run without RW-RLS is not counted
    assert shares["acf_lt_cf", "roll"].diff.mean == pytest.approx(0.1 - 0.4)
    assert shares["rls_lt_raw", "x"].outcome == "holds"
    assert shares["acf_rmse_lt_cf", "roll"].outcome == "unchecked"
    tied = [
        {**base, **m, **claim_verdicts(m)} for m in [{"gyro_rmse.raw.y": 1.0, "gyro_rmse.rls.y": 0.999}] * 3
    ]
    s = next(s for s in claim_shares(tied) if s.claim.id == "rls_lt_raw" and s.key == "y")
    assert (s.share, s.outcome, s.most) == (0.0, "tie", False)
    assert "ties in 100 %" in s.brief()


def test_markdown_reports_statistics_and_claims(sweep_two_workers):
    md = (sweep_two_workers / MD_NAME).read_text()
    rows = read_csv(sweep_two_workers / CSV_NAME)
    assert md == render_markdown(rows, title="paper")  # sweep.md is a function of sweep.csv
    assert md.startswith("# Monte Carlo sweep: paper")
    assert "## Summary: claims in most seeds" in md
    for name in ("## static", "## swing", "holds in most seeds:", "does not hold in most seeds:"):
        assert name in md
    assert "RW-RLS < RLS (gyro RMSE)" in md and "|ACF mean error\\| < \\|CF mean error\\|" in md
    assert "seeds 20190701 .. 20190703" in md
    # the frame-free scores: the CF's tilt RMSE cell is the mean over the seeds of its CSV column
    static = [r for r in rows if r["experiment"] == "static"]
    tilt = [float(r["attitude.cf.scores.tilt_rmse_deg"]) for r in static]
    assert len(tilt) >= 2
    section = md.split("## static", 1)[1].split("### Frame-free scores", 1)[1]
    row = next(line for line in section.splitlines() if line.startswith("| tilt RMSE (deg) |"))
    assert row.split(" | ")[1].startswith(fmt(float(np.mean(tilt))) + " [")


# ------------------------------------------------------------------------------------------- CLI
def test_cli_sweep_with_a_grid(tmp_path, capsys):
    parser = argparse.ArgumentParser(prog="testbench")
    add_sweep_parser(parser.add_subparsers(dest="command"))
    out = tmp_path / "out"
    argv = ["sweep", str(SWING), "--seeds", "2", "--out", str(out), "--duration", "25", "--workers", "1"]
    args = parser.parse_args([*argv, "--grid", "estimators.cf.kp=1,3"])
    assert args.func is cmd_sweep
    assert args.func(args) == 0
    printed = capsys.readouterr().out
    assert "4 runs (1 experiments x 2 grid points x 2 seeds)" in printed
    rows = read_csv(out / CSV_NAME)
    assert [(r["grid_point"], r["replica"], r["grid.estimators.cf.kp"]) for r in rows] == [
        (0, 0, "1"),
        (0, 1, "1"),
        (1, 0, "3"),
        (1, 1, "3"),
    ]
    # kp changes the CF only; the raw gyro (same seed) is the same at both grid points
    assert rows[0]["gyro_rmse.raw.x"] == rows[2]["gyro_rmse.raw.x"]
    assert rows[0]["attitude.cf.roll.rmse"] != rows[2]["attitude.cf.roll.rmse"]
    assert "## swing (estimators.cf.kp = 1)" in (out / MD_NAME).read_text()
    with pytest.raises(BenchError, match="--force"):
        cmd_sweep(parser.parse_args(argv))
    with pytest.raises(ConfigError, match="estimators.cf.nope"):
        cmd_sweep(parser.parse_args([*argv, "--force", "--grid", "estimators.cf.nope=1"]))
    with pytest.raises(SystemExit):
        parser.parse_args([*argv, "--scheduler", "tcp://x:1"])  # --workers and --scheduler exclude
