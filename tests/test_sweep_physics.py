"""Physics once per physics configuration, resumable sweeps, refused grids (``testbench sweep``).

The runs here use a thread pool in the test process (``run_sweep(executor=...)``), so the physics
runs of :mod:`testbench.application.sweep_physics` can be counted; the rows are compared with
:func:`run_task` (the old path: a whole simulation for each run), bit for bit.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from testbench.application import sweep_physics
from testbench.application.config import load_suite
from testbench.application.sweep import (
    CSV_NAME,
    JOURNAL_NAME,
    MAX_RUNS,
    RunFailed,
    journal_line,
    plan,
    run_sweep,
    run_task,
    task_key,
)
from testbench.application.sweep_grid import parse_grid
from testbench.application.sweep_table import format_csv
from testbench.core.errors import ConfigError
from testbench.simulation.simulator import physics_fields, physics_key

pytestmark = pytest.mark.numeric

ROOT = Path(__file__).resolve().parent.parent
SWING = ROOT / "experiments" / "swing.toml"
DURATION = 25.0


@pytest.fixture(scope="module")
def threads():
    with ThreadPoolExecutor(2) as ex:
        yield ex


def _sweep(tasks, out, threads) -> tuple[str, int]:
    before = sweep_physics.physics_runs()
    run_sweep(tasks, out, executor=threads)
    return (out / CSV_NAME).read_text(), sweep_physics.physics_runs() - before


def test_physics_key_is_what_the_simulator_reads():
    assert physics_fields() == (
        "decimation",
        "gravity",
        "model_path",
        "motion",
        "n_output",
        "physics_rate_hz",
    )
    suite = load_suite(SWING, duration_s=DURATION)
    base = plan(suite, 2, parse_grid(["estimators.cf.kp=0.5,2", "imu.preset=paper-3dm-e10a,mpu-6050"]))
    assert len({t.physics for t in base}) == 1  # seeds, estimators and the IMU model share the physics
    moved = plan(
        suite, 1, parse_grid(["motion.main.amplitude_deg=10,20", "simulation.gravity_m_s2=9.8,9.81"])
    )
    assert len({t.physics for t in moved}) == 4
    assert base[0].physics == physics_key(suite.experiments[0])


def test_sweep_rows_equal_runs_bit_for_bit_and_physics_runs_once_per_configuration(tmp_path, threads):
    suite = load_suite(SWING, duration_s=DURATION)
    same = plan(suite, 2, parse_grid(["estimators.cf.kp=0.5,2"]))
    text, runs = _sweep(same, tmp_path / "same", threads)
    assert runs == 1  # 4 runs, one physics configuration
    assert text == format_csv([run_task(t) for t in same])  # bit for bit the old path
    moved = plan(suite, 2, parse_grid(["motion.main.amplitude_deg=10,20"]))
    text, runs = _sweep(moved, tmp_path / "moved", threads)
    assert runs == 2  # a physics key re-simulates
    assert text == format_csv([run_task(t) for t in moved])


def test_a_grid_points_replicas_validate_once_and_equal_a_fresh_validation():
    """The worker validates a grid point's table once; each replica's config (its seed swapped in)
    equals ``config_from_table`` of that replica's table, and a bad seed is refused the same way."""
    from testbench.application.config import config_from_table, config_with_seed

    tasks = plan(load_suite(SWING, duration_s=DURATION), 3, parse_grid(["estimators.cf.kp=0.5,2"]))
    sweep_physics._CONFIGS.clear()
    configs = [sweep_physics._config(t) for t in tasks]
    assert len(sweep_physics._CONFIGS) == 2  # one per grid point
    for task, config in zip(tasks, configs, strict=True):
        fresh = config_from_table(json.loads(task.table_json), default_name=task.experiment)
        assert config == fresh and config.seed == fresh.seed and config.to_json() == fresh.to_json()
    assert len({c.seed for c in configs}) == 3 and configs[0].estimation != configs[3].estimation
    table = json.loads(tasks[0].table_json)
    table["experiment"]["seed"] = -1
    with pytest.raises(ConfigError, match="experiment.seed"):
        config_with_seed(configs[0], table)


def test_a_resumed_sweep_skips_the_journaled_runs(tmp_path, threads):
    tasks = plan(load_suite(SWING, duration_s=DURATION), 3)
    rows = [run_task(t) for t in tasks]
    expected = format_csv(rows)
    out = tmp_path / "out"
    out.mkdir()
    done = rows[1]
    marked = dict(done, **{"gyro_rmse.raw.x": 12345.0})  # proves the row is taken, not recomputed
    # a row edited by hand (a score x100) fails its checksum: recomputed, never in sweep.csv
    edited = journal_line(task_key(tasks[0]), rows[0]).replace(
        json.dumps(rows[0]["gyro_rmse.raw.x"]), json.dumps(rows[0]["gyro_rmse.raw.x"] * 100)
    )
    assert edited != journal_line(task_key(tasks[0]), rows[0])
    unsigned = json.dumps({"key": task_key(tasks[2]), "row": dict(rows[2], seed=1)})  # no checksum
    journal = journal_line(task_key(tasks[1]), marked) + edited + unsigned + "\n"
    # random bytes (256 values: a newline among them, so two lines) and a torn last line
    (out / JOURNAL_NAME).write_bytes(journal.encode() + bytes(range(256)) + b'\n{"key": "torn')
    warned: list[str] = []
    run_sweep(tasks, out, executor=threads, warn=warned.append)
    text = (out / CSV_NAME).read_text()
    assert "12345.0" in text
    assert text.replace("12345.0", repr(done["gyro_rmse.raw.x"])) == expected
    assert not (out / JOURNAL_NAME).exists()
    assert len(warned) == 1 and "5 line(s) failed their checksum" in warned[0], warned


def test_a_typo_in_an_estimator_name_is_refused():
    suite = load_suite(SWING, duration_s=DURATION)
    for spec, key in (
        ("estimators.cff.kp=1", "estimators.cff.kp"),
        ("denoisers.rlss.order=3", "denoisers.rlss.order"),
    ):
        with pytest.raises(ConfigError, match="no .* named") as exc:
            plan(suite, 1, parse_grid([spec]))
        assert exc.value.key == key
    tasks = plan(suite, 1, parse_grid(["estimators.cf2.filter=cf", "estimators.cf2.kp=2"]))
    assert json.loads(tasks[0].table_json)["estimators"]["cf2"] == {"filter": "cf", "kp": 2}
    tasks = plan(suite, 1, parse_grid(['estimators.cf3={filter = "cf", kp = 3}']))
    assert json.loads(tasks[0].table_json)["estimators"]["cf3"]["kp"] == 3


def test_non_finite_scores_are_an_error_not_a_row(tmp_path, threads, monkeypatch):
    import testbench.application.sweep_table as table

    real = table.flatten_scores
    monkeypatch.setattr(table, "flatten_scores", lambda s: dict(real(s), **{"gyro_rmse.raw.x": float("inf")}))
    tasks = plan(load_suite(SWING, duration_s=DURATION), 1)
    with pytest.raises(RunFailed, match=r"non-finite score gyro_rmse.raw.x = inf") as exc:
        run_sweep(tasks, tmp_path, executor=threads)
    assert exc.value.exit_code == 2
    assert not (tmp_path / CSV_NAME).exists()


def test_grid_and_run_counts_are_bounded():
    specs = [f"estimators.cf.k{i}=" + ",".join(str(v) for v in range(100)) for i in range(4)]
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match="--allow-large"):
        parse_grid(specs, max_points=MAX_RUNS)  # 1e8 points: refused before any is built
    assert time.perf_counter() - t0 < 1.0
    with pytest.raises(ConfigError, match="--allow-large"):
        plan(load_suite(SWING, duration_s=DURATION), MAX_RUNS + 1)


def _children(pid: int) -> set[int]:
    out = set()
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.add(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.slow
@pytest.mark.parametrize("signals", [1, 2])
def test_interrupted_sweep_keeps_its_runs_leaves_no_workers_and_resumes(tmp_path, signals):
    # enough runs that the interrupt lands while batches are pending (a 30 s run costs ~20 ms now)
    seeds = 400
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "testbench", "sweep", str(SWING), "--seeds", str(seeds), "--duration", "30"]
    cmd += ["--workers", "2", "--out", str(out)]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    journal = out / JOURNAL_NAME
    deadline = time.monotonic() + 120
    while not (journal.exists() and journal.read_text().count("\n") >= 2) and time.monotonic() < deadline:
        time.sleep(0.05)
    workers = _children(proc.pid)
    for _ in range(signals):
        proc.send_signal(signal.SIGINT)
        time.sleep(0.05)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "run the same command again to resume" in err.decode()
    time.sleep(1.5)
    assert not [p for p in workers if _alive(p)]
    kept = journal.read_text().count("\n")
    assert 2 <= kept < seeds and not (out / CSV_NAME).exists()
    done = subprocess.run(cmd, capture_output=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr
    assert (out / CSV_NAME).read_text().count("\n") == seeds + 1 and not journal.exists()
