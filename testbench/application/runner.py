"""The commands that produce runs, as thin callers of the one pipeline (:mod:`.pipeline`).

``simulate`` (:func:`simulate_to_file`), ``run`` (:func:`run_suite`), ``rerun`` (:func:`rerun_file`)
and each run of a sweep (:func:`compute_run`) stream through
:func:`testbench.application.pipeline.run_experiment` into their sinks; ``report``
(:func:`report_from_file`) recomputes scores, tables and figures from a file.

Stages, each timed (the report and ``testbench bench`` print them): ``simulation`` (MuJoCo rollout
and IMU model), ``filters`` (denoisers and estimators), ``metrics``, ``mcap``, ``figures`` and
``report``. Every output is written to a temporary file beside its target and renamed on success;
existing outputs are refused unless ``force`` (:func:`testbench.core.outputs.refuse_existing`), before
anything runs.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from testbench.application.background import (
    BackgroundMcapSink,
    WriterProcess,
    experiment_recording,
    take_prewarmed,
    writer_process_default,
)
from testbench.application.budget import check_budget
from testbench.application.config import ExperimentConfig, Suite, config_from_table
from testbench.application.pipeline import (
    McapSink,
    MemorySink,
    Timings,
    preflight,
    run_experiment,
    warm_up_in_background,
)
from testbench.application.progress import ProgressCallback, ProgressFactory
from testbench.core.errors import ConfigError, TestbenchError, TruncatedMcapError
from testbench.core.interrupts import Interrupted, StopFlag, deferred_signals
from testbench.core.outputs import (
    StagedSet,
    check_dir_output,
    check_file_output,
    clean_stale_partials,
)
from testbench.core.paths import experiments_dir
from testbench.core.results import RunResult
from testbench.core.samples import TRUTH_REFERENCE, Recording
from testbench.core.validate import check_nesting, plain_name
from testbench.evaluation.metrics import score_run
from testbench.recording.channels import SOURCE_RECORDING, FormatVersionError
from testbench.recording.reader import check_finite_recording, read_provenance, read_run
from testbench.simulation.model import Turntable


@dataclass
class ExperimentOutput:
    """One experiment's results and where its MCAP went."""

    config: ExperimentConfig
    run: RunResult
    scores: dict[str, Any]
    mcap_path: Path
    speeds: dict[str, float] = field(default_factory=dict)


def _live_sinks(live: Any | None, stop: Any) -> list[Any]:
    """``[LiveSink(live)]`` whose pacing stops on Ctrl-C, or ``[]`` without a live server."""
    if live is None:
        return []
    from testbench.application.pipeline import LiveSink

    live.should_stop = lambda: stop.signum is not None
    return [LiveSink(live)]


def simulate_to_file(
    config: ExperimentConfig,
    out: Path,
    *,
    force: bool = False,
    chunk_samples: int = 2048,
    progress: ProgressCallback | None = None,
    allow_large: bool = False,
    live: Any | None = None,
) -> int:
    """``testbench simulate``: stream one experiment into an MCAP file (memory bounded by the chunk);
    ``live`` (a :class:`~testbench.recording.live.LiveServer`) also serves the channels as they come.

    On SIGINT / SIGTERM the file is closed properly with every chunk written so far and marked
    incomplete in its status metadata, then :class:`Interrupted` is raised. The planned work is
    bounded first (:func:`~testbench.application.budget.check_budget`, ``allow_large``).

    Returns
    -------
    int
        Number of samples written.
    """
    _check_file_output(out, force)
    check_budget(config, out, allow_large=allow_large, estimated=False, in_memory=False)
    table = preflight(config)
    clean_stale_partials(out.parent)
    with deferred_signals() as stop:
        outcome = run_experiment(
            config,
            [McapSink(out, force=force), *_live_sinks(live, stop)],
            estimate=False,
            table=table,
            stop=stop,
            chunk_samples=chunk_samples,
            progress=progress,
        )
    return outcome.samples


def simulate_recording(
    config: ExperimentConfig, *, table: Turntable | None = None, progress: ProgressCallback | None = None
) -> Recording:
    """The simulation of ``config`` in memory, with its provenance: what ``simulate`` writes, as read back."""
    memory = MemorySink()
    run_experiment(config, [memory], estimate=False, table=table, progress=progress)
    return memory.result().recording


def default_reference() -> Path | None:
    """The shipped paper reference values (``experiments/paper_reference.toml``)."""
    p = experiments_dir() / "paper_reference.toml"
    return p if p.is_file() else None


def compute_run(
    config: ExperimentConfig, timings: Timings, progress: ProgressCallback | None = None
) -> tuple[RunResult, Turntable]:
    """Simulate one experiment and run its estimator chains, in memory (no file; a sweep's run).

    Signals are not handled here (a sweep worker runs in a thread, or ignores SIGINT).
    """
    memory = MemorySink()
    outcome = run_experiment(config, [memory], timings=timings, progress=progress)
    return memory.result(), outcome.header.table


def _check_file_output(out: Path, force: bool) -> None:
    """A file output (``simulate``, ``rerun``): :func:`~testbench.core.outputs.check_file_output`."""
    check_file_output(out, force)


def _check_dir_output(out_dir: Path, files: list[str], force: bool, what: str) -> None:
    """A directory output (``run``, ``report``): :func:`~testbench.core.outputs.check_dir_output`."""
    check_dir_output(out_dir, files, force, what, trees=["figures"])


#: Every member of a run directory's set besides the MCAP files (replaced together, StagedSet).
SET_MEMBERS = ["report.md", "metrics.json", "figures"]


def _set_files(suite: Suite) -> list[str]:
    return [f"{e.name}.mcap" for e in suite.experiments] + ["report.md", "metrics.json"]


def _write_incomplete(directory: Path, reason: str) -> None:
    """Mark an interrupted set: ``report.md`` and ``metrics.json`` say it is incomplete, and why."""
    from testbench.core.outputs import atomic_write

    text = f"# Incomplete run\n\nThis set is INCOMPLETE: {reason}. No report or figures were written.\n"
    atomic_write(directory / "report.md", text.encode("utf-8"))
    doc = {"complete": False, "reason": reason}
    atomic_write(directory / "metrics.json", (json.dumps(doc, indent=2) + "\n").encode("utf-8"))


def run_suite(
    suite: Suite,
    out_dir: Path,
    *,
    force: bool = False,
    progress: ProgressFactory | None = None,
    figures: bool = True,
    allow_large: bool = False,
    live: Any | None = None,
    parallel: bool | None = None,
    writer_process: bool | None = None,
) -> tuple[list[ExperimentOutput], Timings]:
    """Run every experiment of ``suite`` into ``out_dir`` and write the report and figures
    (``live``: a :class:`~testbench.recording.live.LiveServer` that also serves each experiment's
    channels as they come).

    The set (every MCAP file, ``report.md``, ``metrics.json``, ``figures/``) is built in a staging
    directory inside ``out_dir`` and swapped in at once (:class:`~testbench.core.outputs.StagedSet`):
    ``--force`` replaces the whole old set or, on a failure, none of it. On SIGINT / SIGTERM the
    experiment in progress keeps a valid MCAP file with everything produced so far, marked
    incomplete; later experiments, figures and the report are skipped, ``report.md`` and
    ``metrics.json`` say the set is incomplete, the set is swapped in and :class:`Interrupted` is
    raised (a second signal: stop at once, nothing swapped in).

    ``parallel`` (default: on with two cores or more) runs the readings study in a worker that
    shares the experiments' truths and, with ``writer_process`` (default: on with
    :data:`~testbench.application.background.WRITER_PROCESS_MIN_CORES` cores or more), writes the MCAP
    files in a writer process
    (:mod:`testbench.application.background`); the outputs are the same bytes either way.
    """
    _check_dir_output(out_dir, _set_files(suite), force, "the run")
    for config in suite.experiments:
        check_budget(config, out_dir, allow_large=allow_large)
    # refuse an infeasible motion before anything is written; each model is loaded once
    tables = [preflight(config) for config in suite.experiments]
    out_dir.mkdir(parents=True, exist_ok=True)
    clean_stale_partials(out_dir)
    timings = Timings()
    outputs: list[ExperimentOutput] = []
    with deferred_signals() as stop:
        staged = StagedSet(out_dir, _set_files(suite) + ["figures"])
        try:
            _run_staged(
                suite,
                tables,
                staged,
                outputs,
                timings,
                stop,
                progress,
                figures,
                live,
                parallel,
                writer_process,
            )
        except Interrupted as exc:
            if exc.immediate:  # a second signal: keep the old set, drop the new one
                staged.discard()
                raise
            message = str(exc).replace(str(staged.dir), str(out_dir))
            try:
                shutil.rmtree(staged.path("figures"), ignore_errors=True)  # no figures of a cut run
                _write_incomplete(staged.dir, message)
                staged.commit()
            except BaseException:
                staged.discard()
                raise
            raise Interrupted(exc.signum, f"{message}; no report written") from None
        except BaseException:
            staged.discard()
            raise
        staged.commit()
    for o in outputs:
        o.mcap_path = out_dir / o.mcap_path.name
    return outputs, timings


def _run_staged(
    suite: Suite,
    tables: list[Turntable],
    staged: StagedSet,
    outputs: list[ExperimentOutput],
    timings: Timings,
    stop: StopFlag,
    progress: ProgressFactory | None,
    figures: bool,
    live: Any | None = None,
    parallel: bool | None = None,
    writer_process: bool | None = None,
) -> None:
    """The body of :func:`run_suite`, writing into the staging directory.

    With ``parallel`` (default: two cores or more) the readings study runs in a worker sharing the
    experiments' truths, and with ``writer_process`` the MCAP files are encoded and written in a
    writer process; both are closed (every file final or aborted) before this returns or raises, so
    the set is complete when swapped in. Each experiment's figures are drawn as soon as it is
    scored (they depend on that run only), while the worker simulates the next truth.
    """
    from testbench.evaluation.report import write_report

    parallel = (os.cpu_count() or 1) >= 2 if parallel is None else parallel
    if writer_process is None:
        writer_process = writer_process_default()
    study_job = writer = None
    with contextlib.ExitStack() as cleanup:
        if parallel and writer_process:
            writer = take_prewarmed("writer") or WriterProcess()
            cleanup.callback(writer.close)  # every file final (or aborted) before returning
        if parallel and suite.study is not None:
            from testbench.application.background import start_study

            study_job = start_study(suite.study, suite.experiments)
            cleanup.callback(study_job.cancel)
        warming = None
        if study_job is not None:  # the truths come whole (not streamed): warm up while they do
            warming = warm_up_in_background(suite.experiments[0], figures=figures)
            cleanup.callback(warming.join)
        for config, table in zip(suite.experiments, tables, strict=True):
            path = staged.path(f"{config.name}.mcap")
            memory = MemorySink()
            sink = BackgroundMcapSink(path, writer) if writer else McapSink(path)
            bar = progress(config.name) if progress else None
            recording = None
            if study_job is not None:  # the physics once, shared with the study
                with timings.stage("simulation"):
                    recording = experiment_recording(config, table, study_job, stop=stop, progress=bar)
                if warming is not None:
                    warming.join()
            outcome = run_experiment(
                config,
                [sink, memory, *_live_sinks(live, stop)],
                table=table,
                stop=stop,
                timings=timings,
                progress=bar,
                recording=recording,
            )
            run = memory.result()
            with timings.stage("metrics"):
                scores = score_run(run, config.estimation.warmup_s)
            outputs.append(ExperimentOutput(config, run, scores, path, outcome.speeds))
            stop.check()
            if figures:  # each experiment's figures at once (they depend on that run only), so
                # the main process draws while the study worker simulates the next truth
                with timings.stage("figures"):
                    from testbench.evaluation.figures import write_figures

                    write_figures(staged.path("figures"), {config.name: run})
                stop.check()
        runs = {o.config.name: (o.run, o.scores) for o in outputs}
        study = None
        if study_job is not None:
            with timings.stage("study"):
                study = study_job.result(stop)
            if progress:
                progress("readings study")(1, 1)
        elif suite.study is not None:
            from testbench.application.study import run_readings_study

            with timings.stage("study"):
                study = run_readings_study(
                    suite.study,
                    {c.name: (c, t) for c, t in zip(suite.experiments, tables, strict=True)},
                    stop=stop,
                    progress=progress("readings study") if progress else None,
                )
        stop.check()
        if writer is not None:
            with timings.stage("mcap"):
                writer.close()  # the MCAP files are final (a writer failure is raised here)
        with timings.stage("report"):
            write_report(
                staged.dir,
                runs,
                suite.reference_path,
                timings=dict(timings.seconds),
                speeds={o.config.name: o.speeds for o in outputs},
                study=study,
                study_seeds=suite.study.seeds if suite.study is not None else 0,
            )
        stop.check()


def report_from_file(
    mcap_path: Path,
    out_dir: Path,
    *,
    reference: Path | None = None,
    force: bool = False,
    warn: Callable[[str], None] | None = None,
) -> dict:
    """``testbench report``: recompute scores, tables and figures from one MCAP file alone.

    A truncated file (an interrupted copy, a full disk) is reported from its intact part, with a
    warning through ``warn``; a damaged one (CRC mismatch, wrong schema, missing channel, a
    non-finite sample) is refused. What the report cannot vouch for -- a run marked incomplete,
    non-unit or non-finite estimated quaternions, absent CRCs -- is stated in ``report.md``,
    ``metrics.json`` (``notes``) and through ``warn``. The name of the figures comes from the
    file's metadata only if it is a plain name. The set (``report.md``, ``metrics.json``,
    ``figures/``) is swapped in at once; SIGINT / SIGTERM stop before it is (exit 130 / 143,
    nothing written).
    """
    from testbench.evaluation.figures import write_figures
    from testbench.evaluation.report import data_notes, write_report

    members = ["report.md", "metrics.json"]
    _check_dir_output(out_dir, members, force, "the report")
    with deferred_signals() as stop:
        notes: list[str] = []
        try:
            run = read_run(mcap_path)
        except TruncatedMcapError as exc:
            run = read_run(mcap_path, recover=True)
            t = run.recording.time
            end = f"up to t = {t[-1]:.2f} s" if len(t) else "no samples"
            notes.append(f"{exc}; reporting its intact part ({len(t)} samples, {end})")
            facts = None
        else:
            facts = _file_facts(mcap_path)
        stop.check()
        refuse_processed(mcap_path, run.recording.metadata, "report")
        if len(run.recording) < 2:
            raise TestbenchError(f"{mcap_path}: fewer than 2 intact samples, nothing to report")
        check_finite_recording(mcap_path, run.recording)
        notes += data_notes(run, facts)
        given = run.recording.metadata.get("experiment", "")
        name = _safe_name(given, mcap_path)
        if given and name != given:
            notes.append(
                f"the experiment name in the file is not a plain name; its figures are named {name!r}"
            )
        try:
            scores = score_run(run)
        except ValueError as exc:  # e.g. the warm-up is longer than the intact part
            raise TestbenchError(f"{mcap_path}: {exc}") from None
        stop.check()
        out_dir.mkdir(parents=True, exist_ok=True)
        clean_stale_partials(out_dir)
        staged = StagedSet(out_dir, [*members, "figures"])
        try:
            write_figures(staged.path("figures"), {name: run})
            stop.check()
            ref = reference if reference is not None else default_reference()
            write_report(staged.dir, {name: (run, scores)}, ref, notes=notes)
            stop.check()
        except BaseException:
            staged.discard()
            raise
        staged.commit()
    if warn is not None:
        for note in notes:
            warn(f"warning: {note}")
    return scores


def _safe_name(name: str, path: Path) -> str:
    """The experiment name from a file's metadata if it is a plain name, else the file's stem (or ``run``)."""
    for candidate in (name, path.stem):
        try:
            return plain_name(candidate, "experiment")
        except ConfigError:
            continue
    return "run"


def _file_facts(path: Path) -> dict[str, Any] | None:
    """``complete`` and ``crc`` of :func:`~testbench.recording.summary.file_summary` (None: not available)."""
    from testbench.recording.summary import file_summary

    try:
        summary = file_summary(path)
    except TestbenchError:
        return None
    return {"complete": summary["complete"], "crc": summary["crc"]}


def refuse_processed(mcap_path: Path, metadata: dict[str, str], command: str) -> None:
    """Refuse, in one line, a processed recording (``testbench process``: run metadata ``source =
    recording``) given to ``report`` (no simulated truth to score against: the scores against the
    recording's reference are in the report ``process`` wrote) or ``rerun`` (nothing to re-simulate)."""
    if metadata.get("source") != SOURCE_RECORDING:
        return
    what = f"{mcap_path} is a recording of a real IMU processed by `testbench process`"
    if command == "rerun":
        given = metadata.get("input") or "its input"
        raise TestbenchError(f"{what}: nothing to re-simulate (run `testbench process {given}` again)")
    has_ref = metadata.get("truth") == TRUTH_REFERENCE
    scores = (
        "its scores against the recording's reference are in the report.md `testbench process` wrote"
        if has_ref
        else "it has no reference either"
    )
    raise TestbenchError(f"{what}: it has no simulated truth to score against; {scores}")


def config_of_file(mcap_path: Path) -> ExperimentConfig:
    """The effective experiment config a run file carries (metadata ``config_json``, TOML attachment)."""
    try:  # the whole file is checked: a damaged one is refused
        rec = read_run(mcap_path).recording
        metadata, attachments = rec.metadata, rec.attachments
    except FormatVersionError:  # a format-1 (JSON) file: only its config and seed are needed
        metadata, attachments = read_provenance(mcap_path)
    refuse_processed(mcap_path, metadata, "rerun")
    if "config_json" not in metadata:
        raise TestbenchError(f"{mcap_path}: carries no config_json metadata (not written by testbench)")
    try:
        table = json.loads(metadata["config_json"])
    except json.JSONDecodeError as exc:
        raise TestbenchError(f"{mcap_path}: config_json metadata is not valid JSON ({exc})") from None
    except RecursionError:
        raise TestbenchError(f"{mcap_path}: config_json metadata is nested too deeply") from None
    try:
        check_nesting(table)
        config = config_from_table(table, default_name=_safe_name(metadata.get("experiment", ""), mcap_path))
    except ConfigError as exc:
        raise ConfigError(
            f"{mcap_path}: config_json: {exc.key}" if exc.key else str(mcap_path), exc.problem
        ) from None
    source = attachments.get(f"{config.name}.toml")
    text = None
    if source:
        try:
            text = source.decode("utf-8")
        except UnicodeDecodeError:
            text = None
    return dataclasses.replace(config, source_text=text) if text else config


def rerun_file(
    mcap_path: Path,
    out_path: Path,
    *,
    force: bool = False,
    allow_large: bool = False,
    live: Any | None = None,
    warn: Callable[[str], None] | None = None,
) -> Path:
    """``testbench rerun``: re-simulate from the config and seed embedded in ``mcap_path``.

    The new file is written the way ``testbench run`` writes it (the same pipeline and MCAP sink);
    on SIGINT / SIGTERM it keeps what was written, marked incomplete. The embedded config is
    validated and bounded like a config file (:func:`~testbench.application.budget.check_budget`).
    A file whose CRCs are absent (zeroed) may carry an edited config that nothing can detect: the
    warning ``report`` gives (:func:`~testbench.evaluation.report.crc_note`) goes to ``warn``.
    """
    from testbench.evaluation.report import crc_note

    _check_file_output(out_path, force)
    with deferred_signals() as stop:
        config = config_of_file(mcap_path)
        note = crc_note(_file_facts(mcap_path))
        stop.check()
        check_budget(config, out_path, allow_large=allow_large, in_memory=False)
        table = preflight(config)
        stop.check()
        clean_stale_partials(out_path.parent)
        run_experiment(
            config, [McapSink(out_path, force=force), *_live_sinks(live, stop)], table=table, stop=stop
        )
    if note and warn is not None:
        warn(f"warning: {note}; the config re-simulated from it is unchecked")
    return out_path
