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

Drift: the VM this project is measured on changes speed by up to 75 % within minutes (a neighbour's
load, throttling). So the old and the new path run interleaved (old, new, old, new, ...), each figure
is the best of its repeats, and every repeat is printed with a machine probe read right after it
(:func:`~testbench.application.bench_timing.machine_probe`, a fixed pure-Python loop): a reader sees
whether a figure was taken on a fast or a slow machine, and the old/new ratio comes from the same
stretches of time.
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


def _timed_record(rec: dict[str, Any], runs: int, seeds: int) -> dict[str, Any]:
    """A path's figure from :func:`~.bench_timing.interleaved`: the best wall, its rate, every repeat
    with its machine probe."""
    return {
        "seeds": seeds,
        "runs": runs,
        "wall_s": rec["best_s"],
        "runs_per_s": runs / rec["best_s"],
        "walls_s": rec["walls_s"],
        "probes_s": rec["probes_s"],
    }


def sweep_benchmarks(
    old_seeds: int,
    large_seeds: int,
    workers: int,
    workdir: Path,
    duration_s: float | None = None,
    mid_seeds: int | None = None,
    command_repeats: int = 0,
    repeats: int = 1,
    large_repeats: int = 1,
) -> dict[str, Any]:
    """Sweep throughput of the paper suite: old path, new path and floor (runs/s), then the new path
    end to end at ``mid_seeds`` (the 100-seed sweep) and ``large_seeds`` (the 1,000-seed sweep).

    The old and the new path run ``repeats`` times interleaved (old, new, old, new, ...), the
    ``mid_seeds`` sweep ``repeats`` times and the ``large_seeds`` sweep ``large_repeats`` times; each
    figure is the best repeat, printed with every repeat and the machine probe after it
    (:func:`~.bench_timing.interleaved`)."""
    from testbench.application.bench_timing import interleaved
    from testbench.application.sweep import plan, run_sweep, run_sweep_old
    from testbench.application.sweep_table import format_csv

    suite = _paper_suite(duration_s)
    tasks = plan(suite, old_seeds)
    small = interleaved(
        {
            "old": lambda: run_sweep_old(tasks, workers=workers),
            "new": lambda: run_sweep(tasks, workdir / "sweep_small", workers=workers, force=True),
        },
        repeats,
    )
    identical = small["new"]["result"].read_text() == format_csv(small["old"]["result"])
    old = _timed_record(small["old"], len(tasks), old_seeds)
    floor = sweep_floor(plan(suite, 2), workers)
    mid = None
    if mid_seeds:
        mid_tasks = plan(suite, mid_seeds)
        timed = interleaved(
            {"mid": lambda: run_sweep(mid_tasks, workdir / "sweep_mid", workers=workers, force=True)}, repeats
        )
        sweep_args = ["sweep", _paper_path(), "--seeds", str(mid_seeds), "--workers", str(workers)]
        sweep_args += ["--out", str(workdir / "sweep_command"), "--force", *_duration_args(duration_s)]
        mid = _timed_record(timed["mid"], len(mid_tasks), mid_seeds)
        mid["command"] = command_walls(sweep_args, command_repeats)
    large = plan(suite, large_seeds)
    timed = interleaved(
        {"large": lambda: run_sweep(large, workdir / "sweep_large", workers=workers, force=True)},
        large_repeats,
    )
    n_exp = len(suite.experiments)

    def floor_s(runs: int) -> float:
        return floor["physics_s"] + runs * floor["per_run_s"] / workers

    return {
        "workers": workers,
        "experiments": n_exp,
        "duration_s": duration_s,
        "old": old,
        "new": _timed_record(small["new"], len(tasks), old_seeds),
        "rows_identical": identical,
        "floor": {**floor, "wall_s_small": floor_s(len(tasks)), "wall_s_large": floor_s(len(large))},
        "large": _timed_record(timed["large"], len(large), large_seeds),
        "mid": mid,
        "old_path_large_estimate_s": len(large) / old["runs_per_s"],
        "old_path_mid_estimate_s": (mid["runs"] / old["runs_per_s"]) if mid else None,
    }


def command_walls(args: list[str], repeats: int) -> dict[str, list[float]]:
    """Wall times (s) of ``testbench ARGS`` in a fresh interpreter, as a user runs it (interpreter
    start, imports, the command, exit; ``MPLBACKEND=Agg``), ``repeats`` times back to back.

    Returns
    -------
    dict
        ``walls_s`` (each run) and ``probes_s`` (the machine probe after each run).
    """
    from testbench.application.bench_timing import interleaved

    env = {**os.environ, "MPLBACKEND": "Agg"}

    def once() -> None:
        subprocess.run(
            [sys.executable, "-m", "testbench", *args],
            check=True,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )

    if repeats <= 0:
        return {"walls_s": [], "probes_s": []}
    rec = interleaved({"command": once}, repeats)["command"]
    return {"walls_s": rec["walls_s"], "probes_s": rec["probes_s"]}


def _duration_args(duration_s: float | None) -> list[str]:
    return [] if duration_s is None else ["--duration", repr(float(duration_s))]


def reproduce_by_stage(
    workdir: Path, duration_s: float | None = None, command_repeats: int = 0, repeats: int = 1
) -> dict[str, Any]:
    """``testbench run experiments/paper.toml`` by stage: parallel (new) and in one process (old),
    ``repeats`` times interleaved (the best repeat of each is its figure, with every repeat and the
    machine probe after it); then, ``command_repeats`` times, the whole command in a fresh
    interpreter (``make reproduce``)."""
    import resource

    from testbench.application.bench_timing import interleaved
    from testbench.application.runner import run_suite

    def path(name: str, parallel: bool) -> dict[str, Any]:
        suite = _paper_suite(duration_s)
        cpu0 = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
        _, timings = run_suite(suite, workdir / f"paper_{name}", force=True, parallel=parallel)
        cpu1 = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
        main_cpu, child_cpu = (
            (b.ru_utime + b.ru_stime) - (a.ru_utime + a.ru_stime) for a, b in zip(cpu0, cpu1, strict=True)
        )
        return {"stages": dict(timings.seconds), "cpu_main_s": main_cpu, "cpu_children_s": child_cpu}

    timed = interleaved({"old": lambda: path("old", False), "new": lambda: path("new", True)}, repeats)
    out: dict[str, Any] = {}
    for name, rec in timed.items():
        out[name] = {"wall_s": rec["best_s"], **rec["result"]}
        out[name].update(walls_s=rec["walls_s"], probes_s=rec["probes_s"])
    a, b = workdir / "paper_old", workdir / "paper_new"
    out["mcap_identical"] = all((a / f.name).read_bytes() == f.read_bytes() for f in sorted(b.glob("*.mcap")))
    run = ["run", _paper_path(), "--out", str(workdir / "paper_command"), "--force"]
    out["command"] = command_walls([*run, *_duration_args(duration_s)], command_repeats)
    return out


def format_sweep(sweep: dict[str, Any]) -> list[str]:
    """Plain-text lines of the sweep section (each figure the best repeat; every repeat and the
    machine probe after it in brackets)."""
    f = sweep["floor"]
    w = sweep["workers"]
    old, new = sweep["old"], sweep["new"]
    rows = [
        f"sweep of experiments/paper.toml on {w} local workers "
        f"(runs = seeds x {sweep['experiments']} experiments; best repeat [every repeat / machine probe "
        f"after it, {PROBE_NOTE}])",
        f"  old path (physics per run): {old['runs']} runs in {old['wall_s']:.1f} s = "
        f"{old['runs_per_s']:.2f} runs/s {_repeats(old)}",
        f"  new path (physics once):    {new['runs']} runs in {new['wall_s']:.1f} s = "
        f"{new['runs_per_s']:.2f} runs/s {_repeats(new)}",
        f"    rows identical to the old path: {sweep['rows_identical']}",
        f"  floor: physics {f['physics_s']:.2f} s + {f['per_run_s']:.3f} s per run / {w} workers = "
        f"{f['wall_s_small']:.1f} s for {old['runs']} runs, {f['wall_s_large']:.1f} s for "
        f"{sweep['large']['runs']}",
    ]
    mid = sweep.get("mid")
    if mid:
        rows.append(
            f"  {mid['seeds']} seeds end to end (new path): {mid['runs']} runs in {mid['wall_s']:.1f} s = "
            f"{mid['runs_per_s']:.2f} runs/s {_repeats(mid)}; old path at its rate: "
            f"{sweep['old_path_mid_estimate_s']:.0f} s"
        )
        if mid["command"]["walls_s"]:
            rows.append(f"    the whole `testbench sweep` command: {_command(mid['command'])}")
    large = sweep["large"]
    rows += [
        f"  {large['seeds']} seeds end to end (new path): {large['runs']} runs in "
        f"{large['wall_s']:.1f} s = {large['runs_per_s']:.2f} runs/s {_repeats(large)}; "
        f"old path at its rate: {sweep['old_path_large_estimate_s']:.0f} s",
    ]
    return rows


def format_reproduce(rep: dict[str, Any]) -> list[str]:
    """Plain-text lines of the reproduce section."""
    out = [
        "testbench run experiments/paper.toml (make reproduce), by stage (s), best repeat of each path "
        f"(every repeat / machine probe after it, {PROBE_NOTE})"
    ]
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
    for name in ("old", "new"):
        out.append(f"  {name} repeats: {_repeats(rep[name])}")
    out.append(f"  MCAP files identical: {rep['mcap_identical']}")
    if rep["command"]["walls_s"]:
        out.append(f"  the whole command in a fresh interpreter (make reproduce): {_command(rep['command'])}")
    return out


#: How the probe is described beside the figures.
PROBE_NOTE = "the probe is a fixed pure-Python loop: a higher probe is a slower machine"


def _repeats(rec: dict[str, Any]) -> str:
    pairs = ", ".join(f"{w:.2f}/{p:.2f}" for w, p in zip(rec["walls_s"], rec["probes_s"], strict=True))
    return f"[{pairs} s]"


def _command(rec: dict[str, list[float]]) -> str:
    walls = rec["walls_s"]
    ordered = sorted(walls)
    return f"min {ordered[0]:.2f} s, median {ordered[len(ordered) // 2]:.2f} s {_repeats(rec)}"
