"""``testbench sweep``: Monte Carlo replicas of every experiment of a config, over a parameter grid.

A sweep runs ``N`` seeded replicas of every experiment of a suite (or single experiment) file,
optionally at every point of a parameter grid (``--grid estimators.cf.kp=0.5,1,2``; several
``--grid`` options form a cartesian product), and writes into its output directory:

- ``sweep.csv``: one row per run (experiment, grid point, replica, seed, the grid values, every
  numeric score of :func:`~testbench.evaluation.metrics.score_run` flattened to dotted columns such as
  ``gyro_rmse.rls.x`` or ``attitude.cf.roll.mean``, and the verdict of each claim of the paper on
  that run, ``claim.<id>.<axis>``);
- ``sweep.md``: per experiment and grid point, the mean, standard deviation and 95 % confidence
  interval (Student t) of every metric, and each claim of the paper with the share of seeds in
  which it holds.

Seeds
-----
Replica ``i`` (``i = 0 .. N-1``) of an experiment runs with seed ``base + i``, where ``base`` is
the experiment's configured ``experiment.seed`` (or ``--seed`` / ``base_seed`` when given, for
every experiment). So replica 0 is exactly what ``testbench run`` computes, and any row is
re-created by ``testbench run CONFIG --seed <row seed>`` (plus the row's grid values). Every
random stream of a run comes from ``numpy.random.SeedSequence(seed)``, which hashes the seed, so
consecutive seeds give independent streams. The seeds do not depend on the grid point: all grid
points of an experiment see the same IMU error draws (common random numbers), which makes
comparisons between grid points paired. Two experiments whose configured seeds are close share
seeds (static 20190701 + i, swing 20190702 + i); their statistics are per experiment, so this
does not matter for them.

Reproducibility
---------------
A row depends on its task only: the task carries the effective config table (as JSON) with the
replica's seed written into it, every run is computed from that table in a fresh process, rows
are sorted by (experiment, grid point, replica) before writing, and floats are written with
``repr`` (shortest round-trip form). Worker processes run with single-threaded BLAS/OpenMP
(``OMP_NUM_THREADS = MKL_NUM_THREADS = OPENBLAS_NUM_THREADS = 1``), as a Dask nanny starts its
workers by default (``distributed.nanny.pre-spawn-environ``), so a threaded reduction can never
make the local engine and a Dask cluster disagree in the last bit. ``sweep.csv`` is therefore
byte-identical for any worker count and engine; ``sweep.md`` too (it carries no timings).

Modules
-------
This module plans a sweep (:func:`plan`), runs one task (:func:`run_task`), runs them all and writes
the files (:func:`run_sweep`) and holds the ``testbench sweep`` command. The pieces:
:mod:`~testbench.application.sweep_grid` (``--grid`` options), :mod:`~testbench.application.sweep_executors`
(local worker processes or a Dask cluster), :mod:`~testbench.application.sweep_table` (``sweep.csv``
rows and the claims judged per run), :mod:`~testbench.application.sweep_markdown` (``sweep.md``),
:mod:`testbench.evaluation.statistics` (intervals, claim shares) and :mod:`testbench.evaluation.paper`
(the claims themselves, shared with ``report.md``).

This module imports only the standard library (and its stdlib-only siblings) at load time; heavy
imports live inside the functions that need them.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from testbench.application.sweep_executors import (
    Group,
    StopSignals,
    executor_workers,
    kill_workers,
    prewarmed_pool,
    run_all,
    run_groups,
)
from testbench.application.sweep_grid import RESERVED_KEYS, grid_label, parse_grid
from testbench.application.sweep_journal import journal_line, read_journal
from testbench.core.errors import ConfigError, TestbenchError

if TYPE_CHECKING:
    from testbench.application.config import ExperimentConfig, Suite
    from testbench.application.sweep_table import Cell

#: Output file names inside the sweep directory.
CSV_NAME = "sweep.csv"
MD_NAME = "sweep.md"
#: Rows of the finished runs of an unfinished sweep (JSON lines), read back by a resume.
JOURNAL_NAME = "sweep.journal.jsonl"


@dataclass(frozen=True)
class Task:
    """One run of a sweep (picklable; everything a worker needs).

    Attributes
    ----------
    experiment : str
        Experiment name.
    experiment_index, grid_index, replica : int
        Position in the sweep: rows are sorted by these three.
    seed : int
        The run's seed (already written into ``table_json``).
    grid : tuple of (str, value)
        The grid point's dotted keys and values.
    table_json : str
        The effective config table of the run as JSON.
    base_dir : str or None
        Directory relative paths of the config (model, CSV profiles) are resolved against.
    physics : str
        :func:`~testbench.simulation.simulator.physics_key` of the run's config: runs with the same
        key share one simulated truth (empty: computed by :func:`run_sweep`).
    """

    experiment: str
    experiment_index: int
    grid_index: int
    replica: int
    seed: int
    grid: tuple[tuple[str, Any], ...]
    table_json: str
    base_dir: str | None = None
    physics: str = ""

    @property
    def order(self) -> tuple[int, int, int]:
        """Sort key of the task's row."""
        return (self.experiment_index, self.grid_index, self.replica)


#: Most runs a sweep accepts without ``--allow-large`` (experiments x grid points x seeds): about
#: an hour of the paper's 430 s experiments on 2 cores.
MAX_RUNS = 100_000

#: Sections of named entries, and the key that gives an entry's kind.
ENTRY_KINDS = {"estimators": "filter", "denoisers": "kind"}


def check_entry_names(config: ExperimentConfig, point: Mapping[str, Any]) -> None:
    """Refuse a grid key naming an estimator or denoiser the config does not have.

    ``estimators.cff.kp = 1`` (a typo of ``cf``) would otherwise add a new estimator ``cff`` with
    default settings and leave ``cf`` untouched. A new entry is accepted only when the grid point
    also gives its kind (``estimators.new.filter`` / ``denoisers.new.kind``, or the whole table
    ``estimators.new = {filter = "cf", ...}``).
    """
    known = {
        "estimators": set(config.estimation.estimators),
        "denoisers": set(config.estimation.denoisers),
    }
    for key, value in point.items():
        parts = key.split(".")
        if parts[0] not in ENTRY_KINDS:
            continue
        kind_key = ENTRY_KINDS[parts[0]]
        if len(parts) == 1:
            continue  # the whole section replaced: validated by the config layer
        name = parts[1]
        if name in known[parts[0]]:
            continue
        given = f"{parts[0]}.{name}.{kind_key}" in point or (
            len(parts) == 2 and isinstance(value, Mapping) and kind_key in value
        )
        if not given:
            raise ConfigError(
                key,
                f"no {parts[0][:-1]} named {name!r} in experiment {config.name!r} "
                f"(known: {', '.join(sorted(known[parts[0]]))}); to add one, grid its "
                f"{parts[0]}.{name}.{kind_key} too",
            )


def replica_seed(base: int, replica: int) -> int:
    """Seed of replica ``replica``: ``base + replica`` (replica 0 is the configured run)."""
    return int(base) + int(replica)


def _build(table: Mapping[str, Any], base_dir: str | None, name: str) -> ExperimentConfig:
    from testbench.application.config import config_from_table

    return config_from_table(table, base_dir=Path(base_dir) if base_dir else None, default_name=name)


def plan(
    suite: Suite,
    seeds: int,
    grid: Sequence[Mapping[str, Any]] | None = None,
    base_seed: int | None = None,
    *,
    base_dir: str | Path | None = None,
    allow_large: bool = False,
) -> list[Task]:
    """The tasks of a sweep: ``seeds`` replicas of every experiment at every grid point.

    Every (experiment, grid point) config is built and validated here, before any run, so a bad
    grid key or value fails fast with the :class:`ConfigError` of the config layer (naming the key).
    A grid point applies to every experiment of the suite: a key one experiment does not accept
    (``motion.main.amplitude_deg`` on the static table) fails the plan; sweep that experiment's own
    file to grid such a key.

    Parameters
    ----------
    suite : Suite
        The experiments (:func:`testbench.application.config.load_suite`; overrides already applied).
    seeds : int
        Replicas per experiment and grid point (>= 1).
    grid : sequence of dict, optional
        Grid points (:func:`parse_grid`); None or empty: one point without changes.
    base_seed : int, optional
        Seed of replica 0 of every experiment; default: each experiment's configured seed.
        Replica ``i`` runs with :func:`replica_seed` ``(base, i) = base + i``.
    base_dir : path, optional
        Directory relative paths in the configs are resolved against (the config file's folder).
    allow_large : bool
        Accept more than :data:`MAX_RUNS` runs (refused otherwise, before anything is built).

    Returns
    -------
    list of Task
        In (experiment, grid point, replica) order.
    """
    from testbench.application.config import apply_overrides
    from testbench.simulation.simulator import physics_key

    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise TestbenchError(f"--seeds must be an integer >= 1, got {seeds!r}")
    if base_seed is not None and (
        isinstance(base_seed, bool) or not isinstance(base_seed, int) or base_seed < 0
    ):
        raise ConfigError("experiment.seed", f"base seed must be an integer >= 0, got {base_seed!r}")
    points: list[Mapping[str, Any]] = list(grid) if grid else [{}]
    total = len(suite.experiments) * len(points) * seeds
    if total > MAX_RUNS and not allow_large:
        raise ConfigError(
            "--seeds",
            f"the sweep has {total} runs, more than the limit of {MAX_RUNS} "
            "(pass --allow-large to run it on purpose)",
        )
    bdir = str(base_dir) if base_dir is not None else None
    tasks: list[Task] = []
    for e_idx, config in enumerate(suite.experiments):
        base = config.seed if base_seed is None else base_seed
        for g_idx, point in enumerate(points):
            for key in point:
                if key in RESERVED_KEYS:
                    raise ConfigError(key, f"cannot be gridded: {RESERVED_KEYS[key]}")
            check_entry_names(config, point)
            table = apply_overrides(config.table, point)
            try:
                built = _build(table, bdir, config.name)
            except ConfigError as exc:
                where = f" (grid point {grid_label(point)})" if point else ""
                raise ConfigError(exc.key, f"{exc.problem} [experiment {config.name!r}{where}]") from None
            last = (built.n_output - 1) / built.output_rate_hz
            if built.estimation.warmup_s > last:
                raise ConfigError(
                    "scoring.warmup_s",
                    f"warm-up of {built.estimation.warmup_s:g} s leaves no samples to score in a "
                    f"{built.duration_s:g} s run [experiment {config.name!r}]",
                )
            frozen_grid = tuple(point.items())
            key = physics_key(built)
            for i in range(seeds):
                seed = replica_seed(base, i)
                t = apply_overrides(table, {"experiment.seed": seed})
                tasks.append(Task(config.name, e_idx, g_idx, i, seed, frozen_grid, json.dumps(t), bdir, key))
    return tasks


class RunFailed(TestbenchError):
    """A run of the sweep failed; the message names the run (experiment, grid point, replica, seed).

    ``exit_code`` is the cause's (2 for bad input, 1 otherwise). Unlike :class:`ConfigError` it
    survives the pickling that carries a worker's exception back to the parent process.
    """

    def __init__(self, message: str, exit_code: int = 1) -> None:
        super().__init__(message)
        self.exit_code = exit_code

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (str(self), self.exit_code))


def run_label(task: Task) -> str:
    """``run EXPERIMENT grid point G replica R (seed S)``: how messages name a run."""
    return f"run {task.experiment} grid point {task.grid_index} replica {task.replica} (seed {task.seed})"


def task_key(task: Task) -> str:
    """The identity of a run: a digest of its full effective config (seed included) and base folder.

    A resumed sweep skips the planned runs whose key has a row in the journal, whatever their
    position in the grid.
    """
    import hashlib

    return hashlib.sha256(f"{task.base_dir}\n{task.table_json}".encode()).hexdigest()


def row_of(task: Task, config: ExperimentConfig, run: Any) -> dict[str, Cell]:
    """A run's CSV row from its computed :class:`~testbench.core.results.RunResult`.

    Raises :class:`RunFailed` (exit 2, naming the run and the metric) when a score is not finite:
    a value that makes the physics or the IMU blow up is an error, not a row.
    """
    import math

    from testbench.application.sweep_table import claim_verdicts, flatten_scores
    from testbench.evaluation.metrics import score_run

    scores = score_run(run, config.estimation.warmup_s)
    metrics = flatten_scores(scores)
    bad = [k for k, v in metrics.items() if isinstance(v, float) and not math.isfinite(v)]
    if bad:
        raise RunFailed(
            f"{run_label(task)}: non-finite score {bad[0]} = {metrics[bad[0]]!r}"
            + (f" (and {len(bad) - 1} more)" if len(bad) > 1 else "")
            + "; check the config values of this run",
            2,
        )
    row = identity_columns(task)
    row.update(metrics)
    row.update(claim_verdicts(metrics))
    return row


def run_task(task: Task) -> dict[str, Cell]:
    """Run one task from scratch: build its config, simulate, estimate, score; return its CSV row.

    The old path (the physics simulated for this run alone); :func:`run_sweep` computes the same
    row from a truth shared by every run of the task's physics configuration
    (:mod:`~testbench.application.sweep_physics`). The row holds ``experiment``, ``grid_point``,
    ``replica``, ``seed``, ``grid.<key>`` (TOML literal of the value), the flattened scores
    (:func:`flatten_scores`) and the claim verdicts (:func:`claim_verdicts`). It depends on the
    task only. Any failure is raised as :class:`RunFailed` naming the run.
    """
    from testbench.application.runner import Timings, compute_run

    label = run_label(task)
    try:
        config = _build(json.loads(task.table_json), task.base_dir, task.experiment)
        run, _ = compute_run(config, Timings())
        return row_of(task, config, run)
    except RunFailed:
        raise
    except TestbenchError as exc:
        raise RunFailed(f"{label}: {exc}", exc.exit_code) from exc
    except Exception as exc:
        raise RunFailed(f"{label}: {type(exc).__name__}: {exc}") from exc


def batch_size(n_runs: int, workers: int) -> int:
    """Runs per task of one physics group: about four tasks per worker, at most 32 runs each."""
    return max(1, min(32, -(-n_runs // (4 * max(1, workers)))))


def group_tasks(tasks: Sequence[Task], workers: int) -> list[Group]:
    """The tasks grouped by physics key (first appearance order), each group cut into batches."""
    from testbench.application.sweep_physics import PhysicsJob
    from testbench.simulation.simulator import physics_key

    keys: dict[str, str] = {}  # the config table without its seed -> physics key
    by_key: dict[str, list[Task]] = {}
    for t in tasks:
        key = t.physics
        if not key:
            table = json.loads(t.table_json)
            table.get("experiment", {}).pop("seed", None)
            memo = f"{t.base_dir}\n{json.dumps(table, sort_keys=True)}"
            if memo not in keys:
                try:
                    keys[memo] = physics_key(_build(json.loads(t.table_json), t.base_dir, t.experiment))
                except TestbenchError as exc:
                    raise RunFailed(f"{run_label(t)}: {exc}", exc.exit_code) from exc
            key = keys[memo]
        by_key.setdefault(key, []).append(t)
    groups = []
    for key, mine in by_key.items():
        size = batch_size(len(mine), workers)
        batches = [list(mine[k : k + size]) for k in range(0, len(mine), size)]
        groups.append(Group(key, PhysicsJob(key, mine[0]), batches))
    return groups


def run_sweep(
    tasks: Sequence[Task],
    out_dir: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    executor: Executor | None = None,
    progress: Callable[[int, int], None] | None = None,
    force: bool = False,
    title: str = "sweep",
    source: str = "",
    handle_signals: bool = False,
    warn: Callable[[str], None] | None = None,
) -> Path:
    """Run a sweep's tasks and write ``sweep.csv`` and ``sweep.md`` into ``out_dir``.

    The runs are grouped by physics configuration (:attr:`Task.physics`): each group's truth is
    simulated once and every run of the group drawn from it (:mod:`.sweep_physics`); the rows are
    bit for bit those of :func:`run_task`. Every finished run is appended to ``sweep.journal.jsonl``
    in ``out_dir`` as it arrives; an interrupted or failed sweep keeps it, and the same call again
    skips the runs it holds (matched by :func:`task_key`: full config and seed) and computes the
    rest. A complete sweep writes ``sweep.csv`` and ``sweep.md`` and deletes the journal.

    Parameters
    ----------
    tasks : sequence of Task
        From :func:`plan`.
    out_dir : path
        Output directory (created if missing).
    workers : int, optional
        Local worker processes (default: the machine's CPU count). Ignored with ``scheduler``.
    scheduler : str, optional
        Address of a Dask distributed scheduler (``tcp://host:8786``): run on its cluster.
    executor : concurrent.futures.Executor, optional
        Run on this local process pool instead (left open; e.g. one
        :func:`~testbench.application.sweep_executors.local_executor` reused by several sweeps). Its
        workers must set :data:`~testbench.application.sweep_executors.WORKER_ENV` before numpy loads.
    progress : callable, optional
        ``progress(done, total)`` after each finished batch of runs.
    force : bool
        Replace existing ``sweep.csv`` / ``sweep.md`` (refused otherwise, before any run).
    title, source : str
        Suite name and config path, printed in ``sweep.md``.
    handle_signals : bool
        Catch SIGINT / SIGTERM (the command does): the first stops after the running batches (their
        rows kept), a second terminates the workers at once; :class:`Interrupted` is raised.
    warn : callable, optional
        Told when journal lines fail their checksum and their runs are recomputed (:func:`read_journal`).

    Returns
    -------
    Path
        The ``sweep.csv`` path.

    Notes
    -----
    Local workers are started with ``spawn``: a script calling this must guard its entry point
    with ``if __name__ == "__main__":`` (the ``testbench`` console script does).
    """
    import contextlib

    from testbench.application.sweep_markdown import render_markdown
    from testbench.application.sweep_physics import physics_job, seed_rows
    from testbench.application.sweep_table import format_csv, read_csv_text
    from testbench.core.interrupts import Interrupted
    from testbench.core.outputs import atomic_write, check_dir_output, check_target

    if not tasks:
        raise TestbenchError("the sweep has no runs")
    out = Path(out_dir)
    csv_path, md_path, journal = out / CSV_NAME, out / MD_NAME, out / JOURNAL_NAME
    check_dir_output(out, [CSV_NAME, MD_NAME], force, "the sweep")
    check_target(journal)  # resumed, never replaced: a regular file (or nothing), not an input
    keys = [task_key(t) for t in tasks]
    index = {k: n for n, k in enumerate(keys)}
    rows: list[dict[str, Cell] | None] = [None] * len(tasks)
    for key, row in read_journal(journal, warn).items():
        if key in index:
            rows[index[key]] = _identity(tasks[index[key]], row)
    todo = [t for t, r in zip(tasks, rows, strict=True) if r is None]
    n_workers = workers or os.cpu_count() or 1
    if executor is not None:
        n_workers = executor_workers(executor)
    groups = group_tasks(todo, n_workers)
    done = len(tasks) - len(todo)
    if progress:
        progress(done, len(tasks))
    fh: Any = None

    def on_rows(batch: list[Task], got: list[dict[str, Cell]]) -> None:
        nonlocal done, fh
        lines = []
        for task, row in zip(batch, got, strict=True):
            rows[index[task_key(task)]] = row
            lines.append(journal_line(task_key(task), row))
        if fh is None:
            out.mkdir(parents=True, exist_ok=True)
            fh = open(journal, "a", encoding="utf-8")  # noqa: SIM115  (closed below)
        fh.write("".join(lines))
        fh.flush()
        done += len(batch)
        if progress:
            progress(done, len(tasks))

    signals = StopSignals() if handle_signals else contextlib.nullcontext()
    try:
        with signals as stop:
            run_groups(
                physics_job,
                seed_rows,
                groups,
                on_rows,
                workers=workers,
                scheduler=scheduler,
                executor=executor,
                stop=stop,
            )
    except Interrupted as exc:
        kept = sum(r is not None for r in rows)
        raise Interrupted(
            exc.signum,
            f"interrupted by {exc.signal_name}: {kept} of {len(tasks)} runs kept in {journal}; "
            "run the same command again to resume",
        ) from None
    except OSError as exc:
        kept = sum(r is not None for r in rows)
        raise TestbenchError(
            f"cannot write {journal}: {exc.strerror or exc}; {kept} of {len(tasks)} runs computed, "
            "the ones written are kept for a resume"
        ) from None
    finally:
        if fh is not None:
            fh.close()
    order = sorted(range(len(tasks)), key=lambda k: tasks[k].order)
    final = [rows[k] for k in order]
    assert all(r is not None for r in final)
    out.mkdir(parents=True, exist_ok=True)
    csv_text = format_csv([r for r in final if r is not None])
    md_text = render_markdown(read_csv_text(csv_text), title=title, source=source)
    atomic_write(csv_path, csv_text.encode("utf-8"))
    atomic_write(md_path, md_text.encode("utf-8"))
    journal.unlink(missing_ok=True)
    return csv_path


def identity_columns(task: Task) -> dict[str, Cell]:
    """The columns that say which run a row is: experiment, grid point, replica, seed, grid values."""
    from testbench.application.sweep_grid import toml_literal
    from testbench.application.sweep_table import GRID_PREFIX

    out: dict[str, Cell] = {
        "experiment": task.experiment,
        "grid_point": task.grid_index,
        "replica": task.replica,
        "seed": task.seed,
    }
    out.update({f"{GRID_PREFIX}{k}": toml_literal(v) for k, v in task.grid})
    return out


def _identity(task: Task, row: dict[str, Cell]) -> dict[str, Cell]:
    """A journal row with the identity columns of the current plan (grid positions may have moved)."""
    from testbench.application.sweep_table import GRID_PREFIX

    out = identity_columns(task)
    out.update({k: v for k, v in row.items() if k not in out and not k.startswith(GRID_PREFIX)})
    return out


def run_sweep_old(
    tasks: Sequence[Task], *, workers: int | None = None, executor: Executor | None = None
) -> list[dict[str, Cell]]:
    """The old path, for ``testbench bench``: every run simulated from scratch (:func:`run_task`)."""
    rows = run_all(run_task, tasks, workers=workers, executor=executor)
    order = sorted(range(len(tasks)), key=lambda k: tasks[k].order)
    return [rows[k] for k in order]


# --------------------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------------------


def add_sweep_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``testbench sweep`` on the CLI's subparsers (sets ``func=cmd_sweep``)."""
    p = subparsers.add_parser(
        "sweep",
        help="Monte Carlo: N seeded replicas of every experiment (optionally over a grid)",
        description=(
            "Run N seeded replicas of every experiment in CONFIG, optionally at every point of a "
            "parameter grid, on local worker processes or a Dask cluster; write sweep.csv (one row "
            "per run) and sweep.md (mean, std, 95 % CI per metric; the paper's claims with the share "
            "of seeds where they hold). Replica i runs with seed = experiment seed + i."
        ),
    )
    p.add_argument("config", help="experiment or suite TOML (a path, or the name of a shipped experiment)")
    p.add_argument(
        "--seeds", type=int, required=True, metavar="N", help="replicas per experiment and grid point"
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (sweep.csv, sweep.md)")
    engine = p.add_mutually_exclusive_group()
    engine.add_argument(
        "--workers", type=int, metavar="W", help="local worker processes (default: CPU count)"
    )
    engine.add_argument(
        "--scheduler", metavar="ADDRESS", help="Dask scheduler address, e.g. tcp://127.0.0.1:8786"
    )
    p.add_argument("--duration", type=float, metavar="S", help="override experiment.duration_s (s)")
    p.add_argument("--seed", type=int, help="base seed of every experiment (replica i: seed + i)")
    p.add_argument("--imu", help="override imu.preset (see `testbench info --presets`) or a Kalibr imu.yaml")
    p.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY=V1,V2",
        help="grid over a dotted config key (TOML values); repeat for a cartesian product",
    )
    p.add_argument("--force", action="store_true", help="replace an existing sweep.csv / sweep.md")
    p.add_argument(
        "--allow-large",
        action="store_true",
        help=f"accept more than {MAX_RUNS} runs (or grid points) on purpose",
    )
    p.set_defaults(func=cmd_sweep)
    return p


def cmd_sweep(args: argparse.Namespace) -> int:
    """``testbench sweep CONFIG --seeds N --out DIR``: Monte Carlo replicas, sweep.csv and sweep.md."""
    if args.workers is not None and args.workers < 1:
        raise TestbenchError(f"--workers must be >= 1, got {args.workers}")
    # the local workers start (interpreter, imports) while this process reads and plans the sweep
    pool = None if args.scheduler else prewarmed_pool(args.workers or os.cpu_count() or 1)
    try:
        return _sweep_command(args, pool)
    except BaseException:
        if pool is not None:
            kill_workers(pool)
            pool = None
        raise
    finally:
        if pool is not None:
            pool.shutdown(wait=True)


def _sweep_command(args: argparse.Namespace, pool: Executor | None) -> int:
    """The body of :func:`cmd_sweep` on the prewarmed local ``pool`` (None: Dask)."""
    from testbench.application.config import load_suite
    from testbench.application.progress import progress_bar
    from testbench.application.sweep_markdown import group_title
    from testbench.application.sweep_table import GRID_PREFIX, claim_shares, group_rows, read_csv
    from testbench.core.paths import resolve_experiment
    from testbench.evaluation.formatting import fmt_share

    path = resolve_experiment(args.config)
    suite = load_suite(path, duration_s=args.duration, imu_preset=args.imu)
    allow = bool(getattr(args, "allow_large", False))
    grid = parse_grid(args.grid, max_points=None if allow else MAX_RUNS)
    tasks = plan(suite, args.seeds, grid, base_seed=args.seed, base_dir=path.parent, allow_large=allow)
    engine = (
        f"Dask scheduler {args.scheduler}"
        if args.scheduler
        else f"{args.workers or os.cpu_count()} local workers"
    )
    t0 = time.perf_counter()
    csv_path = run_sweep(
        tasks,
        Path(args.out),
        workers=args.workers,
        scheduler=args.scheduler,
        executor=pool,
        progress=progress_bar(f"sweep {suite.name}"),
        force=args.force,
        title=suite.name,
        source=str(args.config),
        handle_signals=True,
        warn=lambda m: print(f"testbench: {m}", file=sys.stderr),
    )
    wall = time.perf_counter() - t0
    print(
        f"{csv_path}, {csv_path.with_name(MD_NAME)}: {len(tasks)} runs "
        f"({len(suite.experiments)} experiments x {max(len(grid), 1)} grid points x {args.seeds} seeds)"
    )
    for (name, _), g in group_rows(read_csv(csv_path)):
        grid_values = {c: v for c, v in g[0].items() if c.startswith(GRID_PREFIX)}
        held = [f"{s.claim.id}.{s.key} {fmt_share(s.share)}" for s in claim_shares(g) if s.judged]
        print(f"  {group_title(name, grid_values)}: share of seeds holding: {', '.join(held)}")
    print(f"wall time {wall:.1f} s on {engine}")
    return 0
