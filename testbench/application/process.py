"""``testbench process``: a recording of your own IMU through an estimator chain.

The input is read by :func:`testbench.recording.ingest.load_recording` (ROS 2 MCAP, ROS 2 sqlite3,
ROS 1, CSV or a testbench MCAP); a broken one is refused with one line before anything is written.
The chain is an experiment's ``[denoisers]`` / ``[estimators]`` / ``[scoring]`` (``--experiment``,
default: the paper's chains of :mod:`testbench.evaluation.estimators`), optionally narrowed to some
estimators (``--estimators cf,acf``), with the IMU model of ``--imu`` (a preset or a Kalibr
``imu.yaml``: the ACF's accelerometer noise and the on-board AHRS's noise come from it).

Every estimator's gyro-bias estimate after the warm-up is checked against a plausible range
(:mod:`testbench.evaluation.bias_check`): the ``--imu`` preset's (or Kalibr model's) when given, else
the stated default of 5 deg/s per axis; the report and ``metrics.json`` (``bias_check``) name the
estimators beyond it.

It runs the same way the simulation pipeline runs a chunk: :class:`EstimatorBank` fed chunk by
chunk (state carried; RW-RLS drawing from ``rng_for(seed, "rwrls")``), into the pipeline's sinks
(:class:`~testbench.application.pipeline.McapSink`, :class:`~testbench.application.pipeline.MemorySink`),
so the same samples give the same estimates bit for bit. Outputs in ``--out DIR``: ``<input
stem>.mcap`` (the input as ``/imu/raw``, its reference on ``/attitude/reference`` when it has one,
every estimate; no simulated truth channels: :data:`testbench.recording.channels.PROCESSED_CHANNELS`),
``report.md``, ``metrics.json`` and ``figures/*.png``. Existing
outputs are refused unless ``force``; each file is written atomically.

The MCAP is in the input's frames (:func:`output_frames`: REP-103 for a ROS bag, ``--body`` /
``--reference-nav`` for a CSV, named in its ``testbench.frames`` record), each estimate also as
``sensor_msgs/msg/Imu`` on ``/imu/<estimator>/data``; the estimates stream into the MCAP and a
:class:`~testbench.evaluation.recording_stream.RecordingScorer` and are never joined in memory
(docs/processing.md).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterator
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from filters.conventions import body_frame_name
from testbench.application.config import (
    ExperimentConfig,
    apply_overrides,
    config_from_table,
    load_config,
    option_overrides,
)
from testbench.application.pipeline import CHUNK_SAMPLES, McapSink, MemorySink, RunHeader, Sink, Timings
from testbench.core.errors import ConfigError
from testbench.core.interrupts import Interrupted, deferred_signals
from testbench.core.outputs import check_dir_output
from testbench.core.paths import resolve_experiment
from testbench.core.provenance import package_versions
from testbench.core.results import RAW, RunResult
from testbench.core.samples import Recording
from testbench.evaluation.bias_check import (
    RECORDING_DEFAULT_BOUND_DEG_S,
    default_bound_text,
    plausible_bias_bound,
    preset_bound_text,
)
from testbench.evaluation.estimators import EstimationConfig, EstimatorBank
from testbench.evaluation.recording_report import (
    scored_mask,
    streamed_recording_metrics,
    write_recording_report,
)
from testbench.evaluation.recording_stream import RecordingScorer
from testbench.recording.channels import IMU_FRAME, FileFrames
from testbench.recording.chunk_pipeline import PROCESS_ZSTD_LEVEL
from testbench.recording.ingest import CsvOptions, IngestReport, Reference, load_recording
from testbench.recording.ingest_csv_stream import open_csv_stream
from testbench.recording.ingest_ros_stream import open_ros_stream
from testbench.recording.stream_input import StreamedInput
from testbench.simulation.seeds import rng_for

#: Samples per chunk of ``process``'s stream (the simulation's stream: ``CHUNK_SAMPLES``, 2,048).
#: Each chunk pays a fixed cost per estimator, per sink and per MCAP channel (a few hundred numpy
#: calls). Measured on a million-row 1 kHz CSV against 2,048 (docs/performance.md, sixth round):
#: the CF/ACF chain 8.11 -> 7.50 s (median of 6 alternated pairs), the default chains 20.2 -> 18.9 s,
#: the same peak RSS within 5 MB; 16,384 saved no more and held 20-50 MB more.
PROCESS_CHUNK_SAMPLES = 8192
#: MCAP chunks (1 MiB of records each) compressed or waiting at most (the simulation's: 3): about
#: the records of most of a stream chunk of the CF/ACF chain (~1.8 kB a sample), so the encoder can
#: go on with the next stream chunk while the worker compresses this one's. With 3, a large stream
#: chunk's MCAP chunks wait for the compression one by one and the two hardly overlap (16,384
#: samples: the MCAP stage 2.2 -> 5.0 s a million rows).
PROCESS_PIPELINE_DEPTH = 12

#: Run metadata ``versions`` of a processed file.
PROCESS_DISTRIBUTIONS = ("numpy", "scipy", "mcap", "mcap-ros2-support", "rosbags")


@dataclass
class ProcessOutput:
    """What :func:`process_file` wrote and computed."""

    mcap_path: Path
    #: The whole run with ``keep_run``, else its decimated copy (every ``step``-th sample: the figures').
    run: RunResult
    #: The reference on :attr:`run`'s samples (decimated as it is).
    reference: Reference | None
    ingest: IngestReport
    metrics: dict[str, Any]
    timings: Timings
    frames: FileFrames = dataclasses.field(default_factory=FileFrames)
    #: One-line warnings for stderr (the CSV's frame assumed, not declared).
    warnings: list[str] = dataclasses.field(default_factory=list)


def estimation_config(
    experiment: str | None, imu: str | None, estimators: list[str] | None, warmup_s: float | None
) -> ExperimentConfig:
    """The chain: an experiment's (or the default chains), IMU override, narrowed and warm-up set."""
    if experiment is not None:
        config = load_config(resolve_experiment(experiment), imu_preset=imu)
    else:
        table = apply_overrides(
            {"experiment": {"name": "default-chains", "duration_s": 1.0}}, option_overrides(imu_preset=imu)
        )
        config = config_from_table(table, default_name="default-chains")
    est = config.estimation
    if estimators:
        unknown = [e for e in estimators if e not in est.estimators]
        if unknown:
            raise ConfigError(
                "--estimators", f"unknown estimator {unknown[0]!r} (known: {', '.join(est.estimators)})"
            )
        chosen = {k: v for k, v in est.estimators.items() if k in estimators}
        needed = {v.gyro for v in chosen.values()} - {RAW}
        est = EstimationConfig({k: v for k, v in est.denoisers.items() if k in needed}, chosen, est.warmup_s)
    if warmup_s is not None:
        if not warmup_s >= 0:
            raise ConfigError("--warmup", f"expected a non-negative number of seconds, got {warmup_s!r}")
        est = dataclasses.replace(est, warmup_s=float(warmup_s))
    return dataclasses.replace(config, estimation=est)


def release_free_memory() -> None:
    """Hand the C heap's free pages back to the system (glibc ``malloc_trim``; elsewhere nothing).

    Reading a long recording frees many medium-sized blocks that glibc keeps in its heap; without
    this the process would carry them (tens of MB at a million samples) through the rest of the run.
    """
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name) if name else None
        trim = getattr(libc, "malloc_trim", None)
    except OSError:
        return
    if trim is not None:
        trim(0)


def output_frames(rec: Recording, ingest: IngestReport) -> FileFrames:
    """The frames of the outputs: the input's (module docstring).

    A ROS bag: its body frame (``--body``, default REP-103 ``flu``), the reference's nav frame
    (``--reference-nav``, default ENU) and the Imu messages' ``frame_id``; a CSV: ``--body`` /
    ``--reference-nav`` (``frame_id`` ``imu``); a testbench file: the frames it names (a simulation:
    ours, which simulated truth always is).
    """
    if ingest.format == "testbench":
        from testbench.recording.reader import read_frames

        return FileFrames() if rec.has_truth else read_frames(ingest.path)
    frame_id = str(ingest.details.get("frame_id") or IMU_FRAME)
    return FileFrames(body_frame_name(ingest.body_frame), ingest.reference_nav, frame_id)


def _header(config: ExperimentConfig, rec: Recording, source: str) -> RunHeader:
    metadata = dict(rec.metadata)
    metadata.pop("config_json", None)  # a processed file is not re-simulated (`rerun`)
    metadata["source"] = metadata.get("source", "recording")
    metadata["estimation_source"] = source
    metadata["seed"] = str(config.seed)
    metadata["imu_preset"] = config.imu.name
    metadata["versions"] = json.dumps(package_versions(PROCESS_DISTRIBUTIONS), sort_keys=True)
    attachments = {"estimation.json": json.dumps(config.table, sort_keys=True).encode("utf-8")}
    if config.source_text:
        attachments[f"{config.name}.toml"] = config.source_text.encode("utf-8")
    return RunHeader(
        config=config,
        table=None,
        metadata=metadata,
        attachments=attachments,
        settings=config.estimation.as_settings(),
    )


def stream_recording(
    rec: Recording,
    dt: float | np.ndarray,
    config: ExperimentConfig,
    header: RunHeader,
    sinks: list[Sink],
    timings: Timings,
    chunk_samples: int = CHUNK_SAMPLES,
    chunks: Iterator[tuple[Recording, float | np.ndarray]] | None = None,
) -> None:
    """Feed ``rec`` chunk by chunk through the chain into ``sinks`` (the pipeline's protocol).

    ``chunks``: the samples and their ``dt`` as a producer reads them (a streamed CSV or bag,
    :meth:`~testbench.recording.stream_input.StreamedInput.chunks`; read under the timing stage
    ``simulation``); ``rec`` then only gives the length. Default: ``rec`` cut every ``chunk_samples``.

    On SIGINT / SIGTERM every sink is finished marked incomplete and :class:`Interrupted` raised; on
    any other exception every begun sink is aborted (no partial MCAP file).
    """
    with timings.stage("filters"):
        bank = EstimatorBank(config.estimation, gravity=config.gravity, rng=rng_for(config.seed, "rwrls"))
    begun: list[Sink] = []
    written = 0
    with deferred_signals() as stop:
        try:
            for sink in sinks:
                sink.begin(header)
                begun.append(sink)
            source = iter(chunks) if chunks is not None else _slices(rec, dt, chunk_samples)
            while True:
                with timings.stage("simulation"):  # reading the input (pass 2 of a streamed CSV)
                    item = next(source, None)
                if item is None:
                    break
                piece, part_dt = item
                stop_at = written + len(piece)
                with timings.stage("filters"):
                    part = bank.process(piece, part_dt)  # type: ignore[arg-type]
                for sink in sinks:
                    with timings.stage(sink.stage) if sink.stage else nullcontext():
                        sink.write(part)
                written = stop_at
                if stop.signum is not None:
                    break
            if stop.signum is None:
                bank.close()  # a user's program: its exit checked before the sinks are finished
            else:
                bank.abort()
        except BaseException:
            bank.abort()
            for sink in begun:
                sink.abort()
            raise
        reason = (
            None if stop.signum is None else f"{stop.signal_name()} after {written} of {len(rec)} samples"
        )
        for sink in begun:
            sink.finish(reason)
        if stop.signum is not None:
            raise Interrupted(stop.signum, f"interrupted: {written} of {len(rec)} samples written; no report")


def _slices(
    rec: Recording, dt: float | np.ndarray, chunk_samples: int
) -> Iterator[tuple[Recording, float | np.ndarray]]:
    """``rec`` cut every ``chunk_samples`` samples (views), each with its ``dt``."""
    for start in range(0, len(rec), chunk_samples):
        stop_at = min(len(rec), start + chunk_samples)
        yield rec.slice(start, stop_at), dt if np.ndim(dt) == 0 else np.asarray(dt)[start:stop_at]


def process_file(
    path: str | Path,
    out_dir: str | Path,
    *,
    topic: str | None = None,
    time: str = "header",
    reference: str | None = None,
    csv: CsvOptions | None = None,
    body_frame: str | None = None,
    reference_nav: str = "enu",
    fix_time: bool = False,
    experiment: str | None = None,
    imu: str | None = None,
    estimators: list[str] | None = None,
    warmup_s: float | None = None,
    force: bool = False,
    figures: bool = True,
    keep_run: bool = False,
    chunk_samples: int = PROCESS_CHUNK_SAMPLES,
    mag: str | None = None,
    stream: bool = True,
) -> ProcessOutput:
    """``testbench process``: read, check, estimate, write the MCAP, score and report (module docstring).

    The estimates stream chunk by chunk (``chunk_samples``) into the MCAP writer and a
    :class:`~testbench.evaluation.recording_stream.RecordingScorer`; they are never joined, so
    :attr:`ProcessOutput.run` holds every ``step``-th sample the figures draw -- unless
    ``keep_run`` (tests), which keeps the whole run in memory as well. ``mag``: a bag's
    ``MagneticField`` topic or ``"none"`` (default: the only one; written as ``/mag/raw``).

    A plain CSV is read in two passes (``stream``, :mod:`testbench.recording.ingest_csv_stream`):
    nothing per sample is held, the samples read again as they stream; the same output bytes. So is
    a ROS bag without a magnetometer (:mod:`testbench.recording.ingest_ros_stream`).
    Any other input is read whole (a CSV's or bag's reason noted in the ingest report);
    ``stream=False`` reads every input whole.
    """
    path, out_dir = Path(path), Path(out_dir)
    timings = Timings()
    with timings.stage("simulation"):  # reading the input stands where the simulation would
        options: dict[str, Any] = dict(
            time=time,
            reference=reference,
            csv=csv,
            body_frame=body_frame,
            reference_nav=reference_nav,
            fix_time=fix_time,
            mag=mag,
        )
        streamed: StreamedInput | None
        streamed, why = open_csv_stream(path, **options) if stream else (None, None)
        if stream and streamed is None and why is None:  # not a CSV streamed: a ROS bag?
            streamed, why = open_ros_stream(path, topic, **options)
        if streamed is None:
            rec, ref, ingest = load_recording(path, topic, **options)
            if why is not None:
                ingest.notes.append(f"read whole (not streamed in two passes): {why}")
        else:
            rec, ref, ingest = streamed.recording, streamed.reference, streamed.report
    release_free_memory()
    config = estimation_config(experiment, imu, estimators, warmup_s)
    source = f"experiment {config.name}" if experiment is not None else "the default chains"
    warmup = config.estimation.warmup_s
    if ref is not None and not (
        streamed.scored_any(warmup)
        if streamed is not None
        else np.any(scored_mask(RunResult(recording=rec), warmup, ref))
    ):
        raise ConfigError(
            "--warmup", f"a warm-up of {warmup:g} s leaves nothing to score in {ingest.duration_s:.3g} s"
        )
    if out_dir.exists() and not out_dir.is_dir():
        raise ConfigError("--out", f"{out_dir} exists and is not a directory")
    mcap_name = f"{path.stem if path.is_file() else path.name}.mcap"
    mcap_path = out_dir / mcap_name
    check_dir_output(
        out_dir, [mcap_name, "report.md", "metrics.json"], force, "the processed recording", trees=["figures"]
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    frames = output_frames(rec, ingest)
    warnings: list[str] = []
    if ingest.format == "csv" and body_frame is None:
        warnings.append(
            f"{path.name}: the CSV's body frame is not declared: taken as rfu (x right, y forward, z up), "
            "and the outputs are in it; declare it with --body flu|rfu|frd (and --reference-nav)"
        )
        ingest.notes.append(f"body frame assumed, not declared: {warnings[-1].split(': ', 1)[1]}")
    header = _header(config, rec, source)
    scorer = RecordingScorer(rec, ref, warmup)
    memory = MemorySink() if keep_run else None
    mcap = McapSink(
        mcap_path,
        force=force,
        frames=frames,
        zstd_level=PROCESS_ZSTD_LEVEL,
        pipeline_depth=PROCESS_PIPELINE_DEPTH,
    )
    sinks: list[Sink] = [mcap, scorer]
    stream_recording(
        rec,
        ingest.dt,
        config,
        header,
        sinks + ([memory] if memory else []),
        timings,
        chunk_samples,
        None if streamed is None else streamed.chunks(chunk_samples),
    )
    small, small_ref, small_mask = scorer.figure_run()
    run = memory.result() if memory is not None else small
    reference = ref if keep_run else small_ref
    if reference is not None and reference.in_chunks:  # a streamed input's: the kept run's quaternion
        q = run.recording.quaternion  # (NaN outside a pose topic's time range: valid where finite)
        reference = dataclasses.replace(reference, quaternion=q, valid=np.isfinite(q[:, 0]), in_chunks=False)
    scorer.release()  # the input is not needed again: the figures and the report go without it
    del rec, ref, sinks, memory, streamed
    release_free_memory()
    names: list[str] = []
    if figures:
        with timings.stage("figures"):
            # matplotlib imported here, after the input's text is gone (its ~30 MB not on top of it)
            from testbench.evaluation.recording_figures import write_recording_figures

            names = write_recording_figures(out_dir / "figures", small, small_ref, small_mask, path.name)
    with timings.stage("metrics"):
        # the plausible bias range: the --imu model's, else the stated default (bias_check module)
        bound = (
            (plausible_bias_bound(config.imu), preset_bound_text(config.imu.name))
            if imu is not None
            else (np.full(3, math.radians(RECORDING_DEFAULT_BOUND_DEG_S)), default_bound_text())
        )
        metrics = streamed_recording_metrics(
            scorer,
            ingest,
            settings=header.settings,
            warmup_s=warmup,
            gravity=config.gravity,
            source=source,
            figures=names,
            bias_bound=bound,
        )
        metrics["output_frames"] = frames.metadata()
    with timings.stage("report"):
        write_recording_report(out_dir, metrics)
    return ProcessOutput(mcap_path, run, reference, ingest, metrics, timings, frames, warnings)
