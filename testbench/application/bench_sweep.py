"""``testbench bench`` sections: sweep throughput (new path vs old path vs floor) and the paper run by stage.

``sweep``
    The paper suite (``experiments/paper.toml``: static and swing, peers on) swept over seeds on the
    local pool, in the same bench run:

    - *old path*: every run simulated from scratch (:func:`~testbench.application.sweep.run_sweep_old`,
      :func:`~testbench.application.sweep.run_task` per run), ``old_seeds`` seeds;
    - *new path*: :func:`~testbench.application.sweep.run_sweep` (physics once per physics
      configuration, every seed drawn from the shared truth), the same seeds, then ``large_seeds``
      seeds end to end (the 1,000-seed sweep of issue 13);
    - *floor*: one physics run per experiment plus the per-seed cost (IMU model, denoisers,
      estimators, scores: :func:`~testbench.application.sweep_physics.seed_rows` of one seed, measured
      in this process), spread over the workers: ``max(physics) + runs x per_run / workers``.

    Runs/s of each; the old and the new path's rows are checked equal (bit for bit).
``reproduce``
    ``testbench run experiments/paper.toml`` (``make reproduce``) by stage, with the run's
    processes (MCAP writer, readings study worker) and without (``parallel=False``: everything in
    one process, the old path), in the same bench run.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any


def _paper_path() -> str:
    from testbench.core.paths import experiments_dir

    return str(experiments_dir() / "paper.toml")


def _paper_suite(duration_s: float | None) -> Any:
    from testbench.application.config import load_suite
    from testbench.core.paths import experiments_dir

    return load_suite(experiments_dir() / "paper.toml", duration_s=duration_s)


def sweep_floor(tasks: list[Any], workers: int) -> dict[str, float]:
    """The floor of a sweep: each physics once, then the per-run cost, measured in this process."""
    from testbench.application.sweep import group_tasks
    from testbench.application.sweep_physics import physics_job, seed_rows

    physics, per_run = [], []
    for g in group_tasks(tasks, 1):
        t0 = time.perf_counter()
        truth = physics_job(g.job)
        physics.append(time.perf_counter() - t0)
        first = g.batches[0][:1]
        seed_rows(g.key, truth, first)  # warm (JIT, model) before timing
        second = g.batches[0][1:2] or first
        t0 = time.perf_counter()
        seed_rows(g.key, truth, second)
        per_run.append(time.perf_counter() - t0)
    mean_run = sum(per_run) / len(per_run)
    return {
        "physics_s": max(physics),
        "physics_each_s": physics,
        "per_run_s": mean_run,
        "floor_s_per_run_at_workers": mean_run / workers,
    }


def sweep_benchmarks(
    old_seeds: int,
    large_seeds: int,
    workers: int,
    workdir: Path,
    duration_s: float | None = None,
    mid_seeds: int | None = None,
    command_repeats: int = 0,
) -> dict[str, Any]:
    """Sweep throughput of the paper suite: old path, new path and floor (runs/s), then the new path
    end to end at ``mid_seeds`` (the 100-seed sweep) and ``large_seeds`` (the 1,000-seed sweep)."""
    from testbench.application.sweep import plan, run_sweep, run_sweep_old
    from testbench.application.sweep_table import format_csv

    suite = _paper_suite(duration_s)
    tasks = plan(suite, old_seeds)
    t0 = time.perf_counter()
    old_rows = run_sweep_old(tasks, workers=workers)
    old_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    csv = run_sweep(tasks, workdir / "sweep_small", workers=workers, force=True)
    new_s = time.perf_counter() - t0
    identical = csv.read_text() == format_csv(old_rows)
    floor = sweep_floor(plan(suite, 2), workers)
    mid = None
    if mid_seeds:
        mid_tasks = plan(suite, mid_seeds)
        t0 = time.perf_counter()
        run_sweep(mid_tasks, workdir / "sweep_mid", workers=workers, force=True)
        mid_s = time.perf_counter() - t0
        sweep_args = ["sweep", _paper_path(), "--seeds", str(mid_seeds), "--workers", str(workers)]
        sweep_args += ["--out", str(workdir / "sweep_command"), "--force", *_duration_args(duration_s)]
        mid = {
            "seeds": mid_seeds,
            "runs": len(mid_tasks),
            "wall_s": mid_s,
            "runs_per_s": len(mid_tasks) / mid_s,
            "command_walls_s": command_walls(sweep_args, command_repeats),
        }
    large = plan(suite, large_seeds)
    t0 = time.perf_counter()
    run_sweep(large, workdir / "sweep_large", workers=workers, force=True)
    large_s = time.perf_counter() - t0
    n_exp = len(suite.experiments)

    def floor_s(runs: int) -> float:
        return floor["physics_s"] + runs * floor["per_run_s"] / workers

    return {
        "workers": workers,
        "experiments": n_exp,
        "duration_s": duration_s,
        "old": {"seeds": old_seeds, "runs": len(tasks), "wall_s": old_s, "runs_per_s": len(tasks) / old_s},
        "new": {"seeds": old_seeds, "runs": len(tasks), "wall_s": new_s, "runs_per_s": len(tasks) / new_s},
        "rows_identical": identical,
        "floor": {**floor, "wall_s_small": floor_s(len(tasks)), "wall_s_large": floor_s(len(large))},
        "large": {
            "seeds": large_seeds,
            "runs": len(large),
            "wall_s": large_s,
            "runs_per_s": len(large) / large_s,
        },
        "mid": mid,
        "old_path_large_estimate_s": len(large) / (len(tasks) / old_s),
        "old_path_mid_estimate_s": (mid["runs"] / (len(tasks) / old_s)) if mid else None,
    }


def command_walls(args: list[str], repeats: int) -> list[float]:
    """Wall times (s) of ``testbench ARGS`` in a fresh interpreter, as a user runs it (interpreter
    start, imports, the command, exit; ``MPLBACKEND=Agg``), ``repeats`` times back to back."""
    env = {**os.environ, "MPLBACKEND": "Agg"}
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "testbench", *args],
            check=True,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        walls.append(time.perf_counter() - t0)
    return walls


def _duration_args(duration_s: float | None) -> list[str]:
    return [] if duration_s is None else ["--duration", repr(float(duration_s))]


def reproduce_by_stage(
    workdir: Path, duration_s: float | None = None, command_repeats: int = 0
) -> dict[str, Any]:
    """``testbench run experiments/paper.toml`` by stage: parallel (new) and in one process (old);
    then, ``command_repeats`` times, the whole command in a fresh interpreter (``make reproduce``)."""
    import resource

    from testbench.application.runner import run_suite

    out: dict[str, Any] = {}
    for name, parallel in (("old", False), ("new", True)):
        suite = _paper_suite(duration_s)
        cpu0 = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        _, timings = run_suite(suite, workdir / f"paper_{name}", force=True, parallel=parallel)
        wall = time.perf_counter() - t0
        cpu1 = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
        main_cpu = cpu1[0].ru_utime + cpu1[0].ru_stime - cpu0[0].ru_utime - cpu0[0].ru_stime
        child_cpu = cpu1[1].ru_utime + cpu1[1].ru_stime - cpu0[1].ru_utime - cpu0[1].ru_stime
        out[name] = {
            "wall_s": wall,
            "stages": dict(timings.seconds),
            "cpu_main_s": main_cpu,
            "cpu_children_s": child_cpu,
        }
    a, b = workdir / "paper_old", workdir / "paper_new"
    out["mcap_identical"] = all((a / f.name).read_bytes() == f.read_bytes() for f in sorted(b.glob("*.mcap")))
    run = ["run", _paper_path(), "--out", str(workdir / "paper_command"), "--force"]
    out["command_walls_s"] = command_walls([*run, *_duration_args(duration_s)], command_repeats)
    return out


def format_sweep(sweep: dict[str, Any]) -> list[str]:
    """Plain-text lines of the sweep section."""
    f = sweep["floor"]
    w = sweep["workers"]
    rows = [
        f"sweep of experiments/paper.toml on {w} local workers "
        f"(runs = seeds x {sweep['experiments']} experiments)",
        f"  old path (physics per run): {sweep['old']['runs']} runs in {sweep['old']['wall_s']:.1f} s = "
        f"{sweep['old']['runs_per_s']:.2f} runs/s",
        f"  new path (physics once):    {sweep['new']['runs']} runs in {sweep['new']['wall_s']:.1f} s = "
        f"{sweep['new']['runs_per_s']:.2f} runs/s (rows identical to the old path: "
        f"{sweep['rows_identical']})",
        f"  floor: physics {f['physics_s']:.2f} s + {f['per_run_s']:.3f} s per run / {w} workers = "
        f"{f['wall_s_small']:.1f} s for {sweep['old']['runs']} runs, {f['wall_s_large']:.1f} s for "
        f"{sweep['large']['runs']}",
    ]
    mid = sweep.get("mid")
    if mid:
        rows.append(
            f"  {mid['seeds']} seeds end to end (new path): {mid['runs']} runs in {mid['wall_s']:.1f} s = "
            f"{mid['runs_per_s']:.2f} runs/s (old path at its rate: {sweep['old_path_mid_estimate_s']:.0f} s)"
        )
        if mid.get("command_walls_s"):
            rows.append(f"    the whole `testbench sweep` command: {_walls(mid['command_walls_s'])}")
    rows += [
        f"  {sweep['large']['seeds']} seeds end to end (new path): {sweep['large']['runs']} runs in "
        f"{sweep['large']['wall_s']:.1f} s = {sweep['large']['runs_per_s']:.2f} runs/s "
        f"(old path at its rate: {sweep['old_path_large_estimate_s']:.0f} s)",
    ]
    return rows


def format_reproduce(rep: dict[str, Any]) -> list[str]:
    """Plain-text lines of the reproduce section."""
    out = ["testbench run experiments/paper.toml (make reproduce), by stage (s)"]
    stages = list(rep["new"]["stages"])
    out.append(
        "  "
        + "path".ljust(6)
        + "".join(s[:9].rjust(10) for s in stages)
        + "wall".rjust(9)
        + "  cpu main+children"
    )
    for name in ("old", "new"):
        r = rep[name]
        cells = "".join(f"{r['stages'].get(s, 0.0):10.2f}" for s in stages)
        out.append(
            f"  {name.ljust(6)}{cells}{r['wall_s']:9.2f}  {r['cpu_main_s']:.1f} + {r['cpu_children_s']:.1f}"
        )
    out.append(f"  MCAP files identical: {rep['mcap_identical']}")
    if rep.get("command_walls_s"):
        out.append(
            f"  the whole command in a fresh interpreter (make reproduce): {_walls(rep['command_walls_s'])}"
        )
    return out


def _walls(walls: list[float]) -> str:
    ordered = sorted(walls)
    listed = ", ".join(f"{w:.2f}" for w in walls)
    return f"{listed} s (min {ordered[0]:.2f}, median {ordered[len(ordered) // 2]:.2f})"
