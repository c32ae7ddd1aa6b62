"""``testbench bench``: the performance figures of the testbench (issue 6 item 4, issue 5).

:func:`run_bench` measures six things and returns them as a JSON-ready dict; :func:`format_bench`
renders that dict as plain-text tables. Every figure is set beside a bare reference, so what the
testbench adds is visible:

``machine``
    CPU model, cores, RAM, load average, Python / numpy / mujoco / numba / mcap versions and
    ``OPENBLAS_CORETYPE`` -- the figures mean nothing without them.
``simulation``
    Physics steps/s of :meth:`testbench.simulation.simulator.PhysicsRunner.advance` (servo controls, chunked
    ``mujoco.rollout``, sensor extraction) against a bare ``mujoco.rollout.rollout`` of the same model,
    same initial state and the same number of steps with precomputed constant controls (the servo
    command at t = 0), and against a Python ``mj_step`` loop; then the IMU error model alone and the
    whole :func:`testbench.simulation.simulator.stream_simulation` (reference, physics, IMU model; output
    samples/s).
``estimators``
    Samples/s of every estimator (CF, ACF, RLS, RW-RLS) in batch mode and per-sample ``update()``
    calls/s, against ``ahrs`` 0.4.0 Mahony batch mode on the same data (:func:`estimator_benchmarks`).
``mcap``
    Messages/s of :func:`testbench.recording.writer.write_run_file` for the paper's static run (430 s, every
    channel, encoding included) against a bare ``mcap`` ``Writer`` (zstd chunks of the same size,
    chunk and data CRCs) writing the very same encoded message bytes, read back from our file; the
    difference is our overhead (JSON encoding of the numbers, slot interleaving, checks).
``paper_run``
    Wall time by stage of :func:`testbench.application.runner.run_suite` on ``experiments/paper.toml``.
``memory``
    Peak RSS and wall time of ``testbench simulate static --duration D`` for D = 430 s, 30 min, 1 h, 24 h
    (the 24 h run also at a 100 Hz output rate), each in a fresh process started by a small
    launcher that reaps it with ``os.wait4`` (that process's own ``ru_maxrss``; see
    :func:`measure_child`), plus the RSS of a process that only imports the modules. The streaming
    path keeps one chunk in memory, so the peak must not grow with D.

Each section lives in its own module (``bench_physics``, ``bench_estimators``, ``bench_mcap``,
``bench_memory``; shared timing helpers in ``bench_timing``); this module holds the sizes, the machine
section, the paper run, the assembly (:func:`run_bench`), the report (:func:`format_bench`) and the
command line.

No figure is a pass/fail: the tests check the structure only. ``quick=True`` shrinks every size
for a smoke test (3 min 8 s instead of ~30 minutes on the 2-core VM, measured with
``time testbench bench --quick``: it still starts fresh processes -- the paper run, the memory
runs, the sweeps -- each paying the imports and compilation; longer on a loaded machine).
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as _dt
import json
import os
import platform
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

# The sections; bench is their assembly and the public face of the bench (tests and scripts use
# ``bench.<name>`` for every section's entry point).
from testbench.application.bench_estimators import (
    AHRS_RATIO_TARGET,
    TARGETS,
    estimator_benchmarks,
    format_estimator_table,
)
from testbench.application.bench_mcap import mcap_benchmarks
from testbench.application.bench_memory import (
    FAST_OUTPUT_RATE_HZ,
    config_at_rate,
    measure_child,
    memory_benchmarks,
)
from testbench.application.bench_physics import simulation_benchmarks
from testbench.application.bench_timing import Progress, report_progress
from testbench.application.bench_timing import static_config_path as _static_config_path  # noqa: F401 (tests)
from testbench.core.provenance import distribution_version


@dataclass(frozen=True)
class BenchSizes:
    """How much work each section does.

    Attributes
    ----------
    sim_steps : int
        Physics steps of the runner-vs-bare-rollout comparison.
    step_loop_steps : int
        Steps of the Python ``mj_step`` loop.
    stream_duration_s : float
        Simulated seconds of the whole ``stream_simulation`` measurement (1 kHz physics).
    est_samples, est_repeats, est_update_calls, est_ahrs_samples : int
        :func:`estimator_benchmarks` arguments.
    paper_duration_s : float or None
        ``--duration`` of the paper run (None: the experiments' own 430 s / swing duration).
    memory_durations_s : tuple of float
        Durations of the memory runs at the shipped 20 Hz.
    memory_long_s : float
        Duration of the long (24 h) runs, at 20 Hz and at :data:`FAST_OUTPUT_RATE_HZ`.
    repeats : int
        Best-of repeats of the simulation timings.
    """

    sim_steps: int
    step_loop_steps: int
    stream_duration_s: float
    est_samples: int
    est_repeats: int
    est_update_calls: int
    est_ahrs_samples: int
    paper_duration_s: float | None
    memory_durations_s: tuple[float, ...]
    memory_long_s: float
    repeats: int
    sweep_old_seeds: int = 4
    sweep_mid_seeds: int | None = 100
    sweep_large_seeds: int = 1000
    sweep_duration_s: float | None = None
    #: Runs of the whole ``run`` / ``sweep`` commands in a fresh interpreter.
    command_repeats: int = 3
    #: Interleaved repeats of the reproduce section's two paths and of the sweep's old/new and
    #: ``sweep_mid_seeds`` sweeps (the best repeat is the figure: :mod:`.bench_sweep`).
    timing_repeats: int = 3
    #: Repeats of the ``sweep_large_seeds`` sweep.
    large_repeats: int = 2


FULL = BenchSizes(
    sim_steps=200_000,
    step_loop_steps=50_000,
    stream_duration_s=200.0,
    est_samples=1_000_000,
    est_repeats=3,
    est_update_calls=100_000,
    est_ahrs_samples=20_000,
    paper_duration_s=None,
    # 1800 s: past the motion check's 1 M-row block, so 1800 s -> 1 h compares like with like.
    memory_durations_s=(430.0, 1800.0, 3600.0),
    memory_long_s=86_400.0,
    repeats=3,
)
QUICK = BenchSizes(
    sim_steps=4_000,
    step_loop_steps=1_000,
    stream_duration_s=25.0,  # every run must outlast the experiments' 20 s scoring warm-up
    est_samples=2_000,
    est_repeats=1,
    est_update_calls=200,
    est_ahrs_samples=300,
    paper_duration_s=25.0,
    memory_durations_s=(25.0, 30.0),
    memory_long_s=35.0,
    repeats=1,
    sweep_old_seeds=2,
    sweep_mid_seeds=3,
    sweep_large_seeds=4,
    sweep_duration_s=25.0,
    command_repeats=1,
    timing_repeats=2,
    large_repeats=1,
)


# --------------------------------------------------------------------------------------------------
# (1) machine.


def machine_info() -> dict[str, Any]:
    """The machine and software the figures come from.

    Returns
    -------
    dict
        ``cpu`` (model name from ``/proc/cpuinfo``, else ``platform.processor()``), ``cores``
        (``os.cpu_count()``), ``cores_usable`` (CPU affinity), ``ram_gib``, ``load_average``
        (1/5/15 min at the time of the call), ``platform``, ``openblas_coretype`` (None if unset) and
        ``versions`` (python, numpy, scipy, mujoco, numba, mcap, zstandard, ahrs, testbench).
    """
    import testbench

    cpu = ""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() in ("model name", "Model", "cpu model", "Processor") and value.strip():
                cpu = value.strip()
                break
    ram_gib = None
    with contextlib.suppress(OSError, ValueError, IndexError):
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                ram_gib = round(int(line.split()[1]) / 2**20, 1)
                break
    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        usable = os.cpu_count()
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = None
    versions = {"python": platform.python_version(), "testbench": testbench.__version__}
    for dist in ("numpy", "scipy", "mujoco", "numba", "mcap", "zstandard", "ahrs"):
        versions[dist] = distribution_version(dist)
    return {
        "cpu": cpu or platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "cores_usable": usable,
        "ram_gib": ram_gib,
        "load_average": load,
        "platform": platform.platform(),
        "openblas_coretype": os.environ.get("OPENBLAS_CORETYPE"),
        "versions": versions,
    }


# --------------------------------------------------------------------------------------------------
# (5) the paper run.


def paper_run(workdir: Path, duration_s: float | None = None) -> tuple[dict[str, Any], Any]:
    """Wall time by stage of ``testbench run experiments/paper.toml``
    (:func:`~testbench.application.runner.run_suite`).

    Returns
    -------
    (dict, list of ExperimentOutput)
        ``{stages: {stage: seconds}, total_s, wall_s, experiments: {name: {duration_s, samples}}}``
        and the outputs (their runs feed :func:`mcap_benchmarks`).
    """
    from testbench.application.config import load_suite
    from testbench.application.runner import run_suite
    from testbench.core.paths import experiments_dir

    suite = load_suite(experiments_dir() / "paper.toml", duration_s=duration_s)
    t0 = time.perf_counter()
    outputs, timings = run_suite(suite, workdir / "paper", force=True)
    wall = time.perf_counter() - t0
    return (
        {
            "stages": dict(timings.seconds),
            "total_s": timings.total,
            "wall_s": wall,
            "experiments": {
                o.config.name: {"duration_s": float(o.config.duration_s), "samples": len(o.run.recording)}
                for o in outputs
            },
        },
        outputs,
    )


# --------------------------------------------------------------------------------------------------
# The whole bench.


def run_bench(
    quick: bool = False, include_24h: bool = True, progress: Progress | None = None
) -> dict[str, Any]:
    """Measure every section; return a JSON-ready dict.

    Parameters
    ----------
    quick : bool
        Small sizes (a smoke test of about 3 minutes on the 2-core VM; the numbers mean little).
    include_24h : bool
        Include the 24 h memory runs (about 10 min each at 20 Hz on the reference machine, more at
        100 Hz); they shrink to 35 s runs with ``quick``.
    progress : callable, optional
        Called with a short message as each measurement starts.

    Returns
    -------
    dict
        ``{started_utc, quick, sizes, machine, simulation, estimators, mcap, paper_run, memory, elapsed_s}``
        (see :func:`machine_info`, :func:`simulation_benchmarks`, :func:`estimator_benchmarks`,
        :func:`mcap_benchmarks`, :func:`paper_run`, :func:`memory_benchmarks`); ``machine`` gets
        ``load_average_end`` too.
    """
    from testbench.simulation.simulator import load_model_for

    sizes = QUICK if quick else FULL
    started = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    t0 = time.perf_counter()
    result: dict[str, Any] = {"started_utc": started, "quick": quick, "sizes": sizes.__dict__.copy()}
    result["machine"] = machine_info()
    report_progress(progress, f"simulation: {sizes.sim_steps} steps, runner vs bare mujoco.rollout")
    result["simulation"] = simulation_benchmarks(
        sizes.sim_steps, sizes.step_loop_steps, sizes.stream_duration_s, sizes.repeats
    )
    report_progress(progress, f"estimators: {sizes.est_samples} samples")
    result["estimators"] = estimator_benchmarks(
        sizes.est_samples,
        repeats=sizes.est_repeats,
        update_calls=sizes.est_update_calls,
        ahrs_samples=sizes.est_ahrs_samples,
    )
    with _workdir() as workdir:
        report_progress(progress, "paper run: testbench run experiments/paper.toml")
        result["paper_run"], outputs = paper_run(workdir, sizes.paper_duration_s)
        static = next((o for o in outputs if o.config.name == "static"), outputs[0])
        report_progress(progress, f"mcap: write_run_file of {static.config.name} vs bare mcap Writer")
        result["mcap"] = mcap_benchmarks(static.run, load_model_for(static.config), workdir, sizes.repeats)
        result["mcap"]["experiment"] = static.config.name
        del outputs, static
        from testbench.application.bench_sweep import reproduce_by_stage, sweep_benchmarks

        report_progress(progress, "reproduce: testbench run experiments/paper.toml, parallel vs one process")
        result["reproduce"] = reproduce_by_stage(
            workdir, sizes.paper_duration_s, sizes.command_repeats, sizes.timing_repeats
        )
        report_progress(
            progress,
            f"sweep: {sizes.sweep_old_seeds} seeds old vs new path, then {sizes.sweep_mid_seeds} and "
            f"{sizes.sweep_large_seeds} seeds",
        )
        result["sweep"] = sweep_benchmarks(
            sizes.sweep_old_seeds,
            sizes.sweep_large_seeds,
            os.cpu_count() or 1,
            workdir,
            sizes.sweep_duration_s,
            sizes.sweep_mid_seeds,
            sizes.command_repeats,
            sizes.timing_repeats,
            sizes.large_repeats,
        )
        result["memory"] = memory_benchmarks(
            sizes.memory_durations_s, sizes.memory_long_s if include_24h else None, workdir, progress
        )
    try:
        result["machine"]["load_average_end"] = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        result["machine"]["load_average_end"] = None
    result["elapsed_s"] = time.perf_counter() - t0
    return _jsonable(result)


@contextlib.contextmanager
def _workdir() -> Iterator[Path]:
    with tempfile.TemporaryDirectory(prefix="testbench-bench-") as d:
        yield Path(d)


def _jsonable(value: Any) -> Any:
    """Plain Python types (numpy scalars to float/int/bool, tuples to lists)."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


# --------------------------------------------------------------------------------------------------
# Formatting.


def _si(x: float) -> str:
    """``1.23M`` style figure for rates."""
    for div, suffix in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if abs(x) >= div:
            return f"{x / div:.3g}{suffix}"
    return f"{x:.3g}"


def _table(head: list[str], rows: list[list[str]]) -> list[str]:
    widths = [max(len(str(c)) for c in col) for col in zip(head, *rows, strict=True)]
    fmt = "  ".join(("{:<%d}" if i == 0 else "{:>%d}") % w for i, w in enumerate(widths))
    lines = [fmt.format(*head), "  ".join("-" * w for w in widths)]
    lines += [fmt.format(*r) for r in rows]
    return lines


def _duration(seconds: float) -> str:
    if seconds >= 3600 and seconds % 3600 == 0:
        return f"{seconds / 3600:g} h"
    return f"{seconds:g} s"


def format_bench(result: dict[str, Any]) -> str:
    """The bench result as plain-text sections (machine, simulation, estimators, MCAP, paper run, memory)."""
    out: list[str] = []
    m = result["machine"]
    v = m["versions"]
    title = "testbench bench" + (
        " (quick: small sizes, figures not meaningful)" if result.get("quick") else ""
    )
    out += [f"{title}, {result['started_utc']}, {result.get('elapsed_s', 0.0):.0f} s", ""]
    out += ["[machine]"]
    out.append(f"cpu: {m['cpu']}, {m['cores']} cores ({m['cores_usable']} usable), {m['ram_gib']} GiB RAM")
    out.append(f"platform: {m['platform']}")
    load_end = m.get("load_average_end")
    out.append(f"load average (1/5/15 min): start {m['load_average']}, end {load_end}")
    out.append(
        "versions: "
        + ", ".join(f"{k} {v[k]}" for k in ("python", "numpy", "scipy", "mujoco", "numba", "mcap"))
    )
    out.append("          " + ", ".join(f"{k} {v[k]}" for k in ("zstandard", "ahrs", "testbench")))
    out.append(f"OPENBLAS_CORETYPE: {m['openblas_coretype'] or '(not set)'}")

    s = result["simulation"]
    out += ["", f"[simulation] {s['steps']} physics steps at {s['physics_rate_hz']:g} Hz (best of repeats)"]
    rows = []
    for key, label in (
        ("bare_rollout", "bare mujoco.rollout.rollout (const controls)"),
        ("runner", "PhysicsRunner.advance (servo + rollout + sensors)"),
        ("mj_step_loop", f"Python mj_step loop ({s['mj_step_loop']['steps']} steps)"),
        ("imu_model", "IMU error model alone (per physics sample)"),
    ):
        r = s[key]
        rows.append([label, _si(r["steps_per_s"]), f"{r['us_per_step']:.2f}", f"{r['seconds']:.3f}"])
    st = s["stream"]
    rows.append(
        [
            f"stream_simulation, {st['duration_s']:g} s (reference + physics + IMU)",
            _si(st["steps_per_s"]),
            f"{st['us_per_step']:.2f}",
            f"{st['seconds']:.3f}",
        ]
    )
    out += _table(["", "steps/s", "us/step", "s"], rows)
    out.append(f"runner / bare rollout time: {s['runner_vs_bare']:.2f}")
    out.append(
        f"stream output: {_si(st['samples_per_s'])} samples/s at {st['output_rate_hz']:g} Hz "
        f"({st['output_samples']} samples), i.e. {st['duration_s'] / st['seconds']:.0f}x real time"
    )

    out += ["", "[estimators] batch run() samples/s and per-sample update() calls/s vs ahrs Mahony (batch)"]
    out += format_estimator_table(result["estimators"]).splitlines()

    mc = result["mcap"]
    out += [
        "",
        f"[mcap] {mc['experiment']} run, {mc['samples']} samples, {mc['messages']} messages on "
        f"{mc['channels']} channels, {mc['payload_bytes'] / 2**20:.1f} MiB CDR -> "
        f"{mc['file_bytes'] / 2**20:.1f} MiB file ({mc['bytes_per_sample']:.0f} bytes per sample)",
    ]
    rows = [
        [
            "bare mcap Writer (zstd, CRCs), same message bytes",
            _si(mc["bare"]["messages_per_s"]),
            f"{mc['bare']['seconds']:.3f}",
        ],
        [
            "testbench write_run_file (encoding included)",
            _si(mc["ours"]["messages_per_s"]),
            f"{mc['ours']['seconds']:.3f}",
        ],
    ]
    out += _table(["", "messages/s", "s"], rows)
    out.append(
        f"ours / bare time: {mc['ours_vs_bare']:.2f} "
        f"(overhead {mc['overhead_us_per_message']:.2f} us per message); "
        f"{_si(mc['ours']['samples_per_s'])} samples/s written, "
        f"read_run {_si(mc['read_run']['samples_per_s'])} samples/s ({mc['read_run']['seconds']:.3f} s)"
    )

    p = result["paper_run"]
    exps = ", ".join(
        f"{k} {e['duration_s']:g} s / {e['samples']} samples" for k, e in p["experiments"].items()
    )
    out += ["", f"[paper run] testbench run experiments/paper.toml ({exps})"]
    rows = [
        [k, f"{sec:.2f}", f"{100 * sec / p['total_s']:.0f} %" if p["total_s"] else ""]
        for k, sec in p["stages"].items()
    ]
    rows.append(["total", f"{p['total_s']:.2f}", "100 %"])
    out += _table(["stage", "s", "share"], rows)
    out.append(f"wall time of run_suite: {p['wall_s']:.2f} s")

    mem = result["memory"]
    out += ["", "[memory] testbench simulate static --duration D (fresh process each, its own peak RSS)"]
    rows = [
        [
            "imports only",
            "",
            "",
            "",
            f"{mem['baseline']['peak_rss_mib']:.0f}",
            f"{mem['baseline']['wall_s']:.1f}",
            "",
            "",
        ]
    ]
    for r in mem["runs"]:
        rows.append(
            [
                _duration(r["duration_s"]),
                f"{r['output_rate_hz']:g}",
                str(r["samples"]),
                f"{r['file_bytes'] / 2**20:.1f}",
                f"{r['peak_rss_mib']:.0f}",
                f"{r['wall_s']:.1f}",
                f"{r['us_per_step']:.2f}",
                f"{r['duration_s'] / r['wall_s']:.0f}x",
            ]
        )
    out += _table(["D", "Hz", "samples", "file MiB", "peak RSS MiB", "wall s", "us/step", "real time"], rows)
    verdict = "bounded (does not grow with duration)" if mem["bounded"] else "GROWS with duration"
    at_20 = [r for r in mem["runs"] if r["output_rate_hz"] == 20.0]
    if len(at_20) > 1:
        pair = f"{_duration(at_20[-2]['duration_s'])} -> {_duration(at_20[-1]['duration_s'])}"
        out.append(
            f"peak RSS {pair} at 20 Hz: {mem['growth_mib']:+.0f} MiB ({verdict}); "
            f"{_duration(at_20[0]['duration_s'])} -> {_duration(at_20[-1]['duration_s'])}: "
            f"{mem['growth_from_shortest_mib']:+.0f} MiB"
        )
    from testbench.application.bench_sweep import format_reproduce, format_sweep

    if "reproduce" in result:
        out += ["", "[reproduce]", *format_reproduce(result["reproduce"])]
    if "sweep" in result:
        out += ["", "[sweep]", *format_sweep(result["sweep"])]
    return "\n".join(out)


# --------------------------------------------------------------------------------------------------
# Command line.


def add_bench_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``testbench bench [--json] [--quick] [--no-24h]`` on an ``add_subparsers()`` object."""
    p = subparsers.add_parser(
        "bench",
        help="performance figures: simulation, estimators, MCAP, paper run by stage, peak memory",
        description=(
            "Measure simulation steps/s (vs a bare mujoco.rollout), estimator samples/s (vs ahrs Mahony), "
            "MCAP messages/s (vs a bare mcap writer), the paper run's wall time by stage and the peak "
            "memory of 430 s, 1 h and 24 h simulate runs. The full bench takes about half an hour."
        ),
    )
    p.add_argument("--json", action="store_true", help="print the result as JSON instead of tables")
    p.add_argument("--quick", action="store_true", help="small sizes: a smoke test (about 3 min on 2 cores)")
    p.add_argument("--no-24h", dest="no_24h", action="store_true", help="skip the 24 h memory runs")
    p.add_argument(
        "--process-rows",
        type=int,
        metavar="N",
        help="only measure `testbench process` (peak RSS, samples/s) on a generated N-row 1 kHz CSV",
    )
    p.set_defaults(func=cmd_bench)
    return p


def cmd_bench(args: argparse.Namespace) -> int:
    """``testbench bench``: run :func:`run_bench` and print tables (or JSON with ``--json``)."""

    def say(message: str) -> None:
        print(f"bench: {message}", file=sys.stderr, flush=True)

    if args.process_rows is not None:
        from testbench.application.bench_process import format_process, process_benchmarks
        from testbench.core.errors import TestbenchError

        if args.process_rows < 2:
            raise TestbenchError(f"--process-rows {args.process_rows}: at least 2 rows")
        say(f"process: generated CSVs of 10000 and {args.process_rows} rows at 1 kHz")
        with _workdir() as workdir:
            res = process_benchmarks(args.process_rows, workdir)
        print(json.dumps(res, indent=2) if args.json else "\n".join(["[process]", *format_process(res)]))
        return 0
    result = run_bench(quick=args.quick, include_24h=not args.no_24h, progress=say)
    print(json.dumps(result, indent=2) if args.json else format_bench(result))
    return 0


__all__ = [
    "AHRS_RATIO_TARGET",
    "FAST_OUTPUT_RATE_HZ",
    "FULL",
    "QUICK",
    "TARGETS",
    "BenchSizes",
    "add_bench_parser",
    "cmd_bench",
    "config_at_rate",
    "estimator_benchmarks",
    "format_bench",
    "format_estimator_table",
    "machine_info",
    "mcap_benchmarks",
    "measure_child",
    "memory_benchmarks",
    "paper_run",
    "run_bench",
    "simulation_benchmarks",
]
