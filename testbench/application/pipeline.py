"""The one experiment pipeline: simulation -> (optional) denoisers and estimators -> sinks.

Every command that produces a run goes through :func:`run_experiment`: ``testbench simulate``
(simulation only, one MCAP file), ``run`` (estimators; an MCAP file and the in-memory record that
is scored), ``rerun`` (estimators, one MCAP file) and each run of a ``sweep`` (estimators, memory
only). It streams the experiment chunk by chunk -- the physics and IMU model
(:func:`testbench.simulation.simulator.stream_simulation`), then every denoiser and estimator
with its state carried (:class:`testbench.evaluation.estimators.EstimatorBank`), then each sink --
so memory is bounded by the chunk (plus what an in-memory sink keeps), and any chunk size gives
the same bits.

A sink is anything with the four methods of :class:`Sink`: it is told what the run is
(:class:`RunHeader`: config, model, provenance, estimator settings), gets every chunk's
:class:`~testbench.core.results.RunResult`, and is finished (complete or marked incomplete) or
aborted. :class:`McapSink` writes the MCAP file, :class:`MemorySink` keeps the record used for
scoring and figures; a live view is one more sink.

Interrupts: callers open :func:`testbench.core.interrupts.deferred_signals` and pass its flag
(``stop``). Between chunks the pipeline looks at it; once a signal has arrived every sink is
finished *marked incomplete* (an MCAP file keeps everything written so far) and
:class:`~testbench.core.interrupts.Interrupted` is raised. Without ``stop`` no signal is handled
(a sweep worker: it runs in a thread or ignores SIGINT). Any other exception aborts every sink (an
MCAP file's temporary file is deleted, the target is untouched).

The model is loaded once per run: by the caller (:func:`preflight`, which also checks the motion
before any output exists) or here.
"""

from __future__ import annotations

import contextlib
import functools
import json
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from testbench.core.interrupts import Interrupted, StopFlag
from testbench.core.outputs import with_path
from testbench.core.provenance import package_versions
from testbench.core.results import RunResult
from testbench.core.samples import Recording
from testbench.simulation.seeds import rng_for

if TYPE_CHECKING:  # the physics (MuJoCo) imported where a run simulates: not by `process`
    from testbench.application.config import ExperimentConfig
    from testbench.application.progress import ProgressCallback
    from testbench.recording.writer import McapRunWriter
    from testbench.simulation.model import Turntable


def load_model_for(config: ExperimentConfig) -> Turntable:
    """:func:`testbench.simulation.simulator.load_model_for`, imported when called (MuJoCo is not
    imported by the modules that only process recordings)."""
    from testbench.simulation.simulator import load_model_for as load

    return load(config)


#: Distributions a run's metadata records (``versions``): what shapes its physics, draws and file.
RUN_DISTRIBUTIONS = ("mujoco", "numpy", "scipy", "mcap")

#: Timed stages of a run (:class:`Timings`), in report order.
STAGES = ("simulation", "filters", "metrics", "mcap", "study", "figures", "report")

#: IMU samples per chunk of the stream.
CHUNK_SAMPLES = 2048


# --------------------------------------------------------------------------------------------------
# Provenance of a run


def run_metadata(config: ExperimentConfig) -> dict[str, str]:
    """What a recording carries to re-create itself: effective config, seed, versions.

    Written as the MCAP metadata record ``testbench.run`` and kept on the in-memory recording
    (``Recording.metadata``); ``versions`` is :func:`testbench.core.provenance.package_versions`
    of :data:`RUN_DISTRIBUTIONS`.
    """
    return {
        "experiment": config.name,
        "description": config.description,
        "seed": str(config.seed),
        "config_json": config.to_json(),
        "imu_preset": config.imu.name,
        "duration_s": repr(config.duration_s),
        "physics_rate_hz": repr(config.physics_rate_hz),
        "output_rate_hz": repr(config.output_rate_hz),
        "versions": _versions_json(),
    }


@functools.cache
def _versions_json() -> str:
    """The ``versions`` metadata (looked up once per process: a sweep's runs all need it)."""
    return json.dumps(package_versions(RUN_DISTRIBUTIONS), sort_keys=True)


def run_attachments(config: ExperimentConfig, table: Turntable) -> dict[str, bytes]:
    """Files a recording carries: the MJCF, the effective config (JSON) and the TOML as written."""
    files = {
        table.path.name: table.xml.encode("utf-8"),
        "config.json": config.to_json().encode("utf-8"),
    }
    if config.source_text:
        files[f"{config.name}.toml"] = config.source_text.encode("utf-8")
    return files


def preflight(config: ExperimentConfig) -> Turntable:
    """Load the model and check the motion over the whole run; raises before any output exists.

    Pass the returned model to :func:`run_experiment` (``table``) so it is loaded once.
    """
    from testbench.simulation.simulator import check_motion

    table = load_model_for(config)
    check_motion(config, table, (config.n_output - 1) * config.decimation + 1)
    return table


# --------------------------------------------------------------------------------------------------
# Timings


@dataclass
class Timings:
    """Wall time (s) per stage (:data:`STAGES`), summed over experiments."""

    seconds: dict[str, float] = field(default_factory=lambda: dict.fromkeys(STAGES, 0.0))

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        """Add the wall time of the ``with`` block to stage ``name``."""
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - t0

    @property
    def total(self) -> float:
        return sum(self.seconds.values())


@contextmanager
def _timed(timings: Timings, stage: str | None) -> Iterator[None]:
    if stage is None:
        yield
    else:
        with timings.stage(stage):
            yield


# --------------------------------------------------------------------------------------------------
# Sinks


@dataclass(frozen=True)
class RunHeader:
    """What a sink is told before the first chunk.

    Attributes
    ----------
    config : ExperimentConfig
        The experiment.
    table : Turntable or None
        Its loaded model (frames of the truth tree, the MJCF, the scene geometry); None for a
        recording from elsewhere (``testbench process``: no truth tree, no ``/scene``).
    metadata : dict of str to str
        :func:`run_metadata` (the MCAP record ``testbench.run``).
    attachments : dict of str to bytes
        :func:`run_attachments`.
    settings : dict of str to str or None
        Estimator and scoring settings (the MCAP record ``testbench.estimation``); None when the
        run is a simulation only (chunks then carry no denoised streams or estimates).
    """

    config: ExperimentConfig
    table: Turntable | None
    metadata: dict[str, str]
    attachments: dict[str, bytes]
    settings: dict[str, str] | None

    @property
    def estimated(self) -> bool:
        """Whether chunks carry denoisers' and estimators' output."""
        return self.settings is not None


class Sink(Protocol):
    """Where a run's chunks go (MCAP file, in-memory record, a live view).

    Attributes
    ----------
    label : str
        What the sink writes to, for messages (an MCAP sink's path); empty for a sink whose
        content does not outlive the process.
    stage : str or None
        The :class:`Timings` stage its time is counted in (``mcap``); None: not timed.
    """

    label: str
    stage: str | None

    def begin(self, header: RunHeader) -> None:
        """Start: the run's config, model, provenance and settings (before any chunk)."""

    def write(self, part: RunResult) -> None:
        """The next chunk (consecutive samples of the recording, with every estimate)."""

    def finish(self, incomplete: str | None) -> None:
        """End normally; ``incomplete`` says why the run stopped early (None: it completed)."""

    def abort(self) -> None:
        """End on a failure: discard what cannot be trusted (called instead of :meth:`finish`)."""


def imu_variance(header: RunHeader) -> tuple[list[float], list[float]] | None:
    """Per-sample white-noise variances of the run's IMU (gyro, accel), for ``/imu/raw``'s covariances:
    ``SensorModel.white_sigma(output rate)`` squared (None without a config)."""
    config = header.config
    if config is None:
        return None
    rate = config.imu.output_rate_hz
    return (
        [float(v) ** 2 for v in config.imu.gyro.white_sigma(rate)],
        [float(v) ** 2 for v in config.imu.accel.white_sigma(rate)],
    )


class McapSink:
    """Write the run to one MCAP file, atomically (temporary file renamed by :meth:`finish`).

    Simulation only: the metadata ``testbench.run``, the attachments and the recording channels
    (:meth:`McapRunWriter.write_recording`). With estimates: also the metadata
    ``testbench.estimation``, ``/scene`` and every estimate's channels
    (:meth:`McapRunWriter.write_run`). An interrupted run's file is kept, marked incomplete.

    Parameters
    ----------
    path : path
        Target file.
    force : bool
        Replace an existing file.
    frames : FileFrames, optional
        The frames of the messages (:class:`testbench.recording.channels.FileFrames`; default ours).
    """

    stage: str | None = "mcap"

    def __init__(
        self,
        path: str | Path,
        *,
        force: bool = False,
        frames: Any = None,
        zstd_level: int | None = None,
        pipeline_depth: int | None = None,
    ) -> None:
        self.path = Path(path)
        self.zstd_level = zstd_level  # None: McapRunWriter's; `testbench process`: PROCESS_ZSTD_LEVEL
        self.pipeline_depth = pipeline_depth  # None: McapRunWriter's; `testbench process`: more
        self.label = str(self.path)
        self.force = force
        self.frames = frames  # FileFrames of the messages (None: ours; `testbench process`: the input's)
        self._writer: McapRunWriter | None = None
        self._frames: list[Any] = []
        self._scene: dict[str, Any] | None = None
        self._estimated = False

    def begin(self, header: RunHeader) -> None:
        from testbench.recording.channels import ESTIMATION_METADATA, RUN_METADATA
        from testbench.recording.writer import McapRunWriter

        options: dict[str, int] = {}
        if self.zstd_level is not None:
            options["zstd_level"] = self.zstd_level
        if self.pipeline_depth is not None:
            options["pipeline_depth"] = self.pipeline_depth
        writer = McapRunWriter(
            self.path, force=self.force, imu_variance=imu_variance(header), frames=self.frames, **options
        ).open()
        self._writer = writer
        writer.add_metadata(RUN_METADATA, header.metadata)
        if header.settings is not None:
            writer.add_metadata(ESTIMATION_METADATA, header.settings)
        for name, data in header.attachments.items():
            writer.add_attachment(name, data)
        self._frames = list(header.table.frames()) if header.table is not None else []
        self._estimated = header.estimated
        if self._estimated and header.table is not None:
            from testbench.recording.scene import scene_update

            self._scene = scene_update(header.table)

    def write(self, part: RunResult) -> None:
        assert self._writer is not None, "McapSink.write before begin"
        try:
            if self._estimated:
                self._writer.write_run(part, self._frames, scene=self._scene)
            else:
                self._writer.write_recording(part.recording, self._frames)
        except OSError as exc:  # a full disk: the message names the file
            raise with_path(exc, self.path) from None

    def finish(self, incomplete: str | None) -> None:
        assert self._writer is not None, "McapSink.finish before begin"
        try:
            if incomplete is not None:
                self._writer.mark_incomplete(incomplete)
            self._writer.close()
        except OSError as exc:
            raise with_path(exc, self.path) from None

    def abort(self) -> None:
        if self._writer is not None:
            self._writer.abort()


class LiveSink:
    """Serve the run's channels live over the Foxglove WebSocket protocol
    (:class:`testbench.recording.live.LiveServer`: foxglove.sdk.v1 and foxglove.websocket.v1 clients)
    as the chunks come: the messages the MCAP file gets, paced as the server says. The server
    outlives the sink (one server for every experiment of a run); :meth:`finish`
    and :meth:`abort` leave it running.

    Parameters
    ----------
    server : LiveServer
        Where the messages go.
    """

    label = ""
    stage: str | None = "live"

    def __init__(self, server: Any) -> None:
        self.server = server
        self._frames: list[Any] = []
        self._scene: dict[str, Any] | None = None
        self._estimated = False
        self._variance: Any = None

    def begin(self, header: RunHeader) -> None:
        self._frames = list(header.table.frames())
        self._estimated = header.estimated
        self._scene = None
        if self._estimated:
            from testbench.recording.scene import scene_update

            self._scene = scene_update(header.table)
        self._variance = imu_variance(header)
        self.server.restart_clock()

    def write(self, part: RunResult) -> None:
        from testbench.recording import channels as ch
        from testbench.recording import messages

        sl = slice(None)
        if self._estimated:
            messages.check_run(part)
            slots, extra = messages.run_slots(
                part, self._frames, sl, self._scene, ch.SCENE_PERIOD_S, self._variance
            )
        else:
            slots, extra = messages.recording_slots(part.recording, self._frames, sl, (), self._variance), []

        def schema(topic: str) -> str:
            hit = ch.spec_of(topic)
            assert hit is not None, topic
            return hit[0].schema_name

        self.server.publish(
            part.recording.time_ns.tolist(),
            [(topic, schema(topic), msgs) for topic, msgs in slots],
            [(t, topic, schema(topic), data) for t, topic, data in extra],
        )

    def finish(self, incomplete: str | None) -> None:
        pass

    def abort(self) -> None:
        pass


class MemorySink:
    """Keep the run in memory (output-rate arrays, about 0.7 kB per sample): the record that is scored.

    :meth:`result` joins the chunks and gives the recording the run's metadata and attachments, as
    the MCAP reader would give them back.
    """

    label = ""
    stage: str | None = None

    def __init__(self) -> None:
        self.header: RunHeader | None = None
        self.parts: list[RunResult] = []

    def begin(self, header: RunHeader) -> None:
        self.header = header
        self.parts = []

    def write(self, part: RunResult) -> None:
        self.parts.append(part)

    def finish(self, incomplete: str | None) -> None:
        pass

    def abort(self) -> None:
        self.parts = []

    def result(self) -> RunResult:
        """The whole run (chunks joined) with the recording's metadata and attachments set."""
        if self.header is None or not self.parts:
            raise RuntimeError("MemorySink holds no run")
        run = RunResult.concatenate(self.parts)
        run.recording.metadata = dict(self.header.metadata)
        run.recording.attachments = dict(self.header.attachments)
        return run


# --------------------------------------------------------------------------------------------------
# The pipeline


@dataclass(frozen=True)
class Outcome:
    """What :func:`run_experiment` did.

    Attributes
    ----------
    header : RunHeader
        What the sinks were told (config, model, provenance).
    samples : int
        IMU samples streamed into the sinks.
    speeds : dict of str to float
        Samples/s of each denoiser and estimator (wall time of its own stage; empty for a
        simulation only).
    """

    header: RunHeader
    samples: int
    speeds: dict[str, float]


def warm_up_in_background(config: ExperimentConfig, *, figures: bool = False) -> threading.Thread:
    """Load, in a thread started now, the compiled kernels a run of ``config`` calls (estimators,
    scores: their outputs discarded) and, with ``figures``, matplotlib and its first drawing
    (:func:`~testbench.evaluation.figures.warm_up`), so that the first run does not pay for them.

    Started before a truth is simulated: MuJoCo releases the GIL while it steps the physics, so
    this overlaps the truth instead of following it (issue 13). Nothing of it reaches the outputs;
    an error is left for the run itself to meet and report. Join the thread before the run.
    """

    def load() -> None:
        with contextlib.suppress(Exception):
            from testbench.evaluation import score_kernels
            from testbench.evaluation.estimators import warm_up

            warm_up(config.estimation, gravity=config.gravity, dt=1.0 / config.output_rate_hz)
            score_kernels.warm_up()
            if figures:
                from testbench.evaluation.figures import warm_up as warm_up_figures

                warm_up_figures()

    thread = threading.Thread(target=load, name="warm-up", daemon=True)
    thread.start()
    return thread


def run_experiment(
    config: ExperimentConfig,
    sinks: Sequence[Sink],
    *,
    estimate: bool = True,
    table: Turntable | None = None,
    stop: StopFlag | None = None,
    timings: Timings | None = None,
    chunk_samples: int = CHUNK_SAMPLES,
    progress: ProgressCallback | None = None,
    recording: Recording | None = None,
) -> Outcome:
    """Stream one experiment through the simulation, (optionally) its estimators, into ``sinks``.

    Parameters
    ----------
    config : ExperimentConfig
        The validated experiment.
    sinks : sequence of Sink
        Where the chunks go, in this order (:class:`McapSink`, :class:`MemorySink`, ...).
    estimate : bool
        Run the config's denoisers and estimators on each chunk (``testbench run``); False: the
        simulation only (``testbench simulate``).
    table : Turntable, optional
        The model, already loaded (:func:`preflight`); else loaded here.
    stop : StopFlag, optional
        The flag of :func:`~testbench.core.interrupts.deferred_signals`, looked at after every
        chunk; None: signals are not handled here.
    timings : Timings, optional
        Stage times are added to it (``simulation``, ``filters``, each sink's ``stage``).
    chunk_samples : int
        IMU samples per chunk (memory bound; the output does not depend on it).
    progress : callable, optional
        ``progress(done_steps, total_steps)`` as the physics advances.
    recording : Recording, optional
        The run's simulation, already computed (:func:`~testbench.simulation.simulator.measure` of
        a shared truth for this config's seed): streamed in chunks instead of simulating. It must be
        what :func:`~testbench.simulation.simulator.stream_simulation` gives for ``config``.

    Returns
    -------
    Outcome

    Raises
    ------
    Interrupted
        A signal arrived (``stop``): every sink was finished marked incomplete with what it had;
        the message names the sinks' labels and the samples written.
    """
    from testbench.evaluation.estimators import EstimatorBank
    from testbench.simulation.simulator import stream_simulation

    timings = timings if timings is not None else Timings()
    with timings.stage("simulation"):
        if table is None:
            table = load_model_for(config)
        if recording is None:
            stream = stream_simulation(config, table=table, chunk_samples=chunk_samples, progress=progress)
        else:
            stream = _chunks(recording, chunk_samples)
    bank = None
    if estimate:
        with timings.stage("filters"):
            bank = EstimatorBank(config.estimation, gravity=config.gravity, rng=rng_for(config.seed, "rwrls"))
    header = RunHeader(
        config=config,
        table=table,
        metadata=run_metadata(config),
        attachments=run_attachments(config, table),
        settings=config.estimation.as_settings() if estimate else None,
    )
    dt = 1.0 / config.output_rate_hz
    written = 0
    begun: list[Sink] = []
    try:
        for sink in sinks:
            with _timed(timings, sink.stage):
                sink.begin(header)
            begun.append(sink)
        while True:
            with timings.stage("simulation"):
                chunk: Recording | None = next(stream, None)
            if chunk is None:
                break
            if bank is not None:
                with timings.stage("filters"):
                    part = bank.process(chunk, dt)
            else:
                part = RunResult(recording=chunk)
            for sink in sinks:
                with _timed(timings, sink.stage):
                    sink.write(part)
            written += len(chunk)
            if stop is not None and stop.signum is not None:
                break
        if bank is not None and not (stop is not None and stop.signum is not None):
            with timings.stage("filters"):
                bank.close()  # a user's program: its exit checked before the sinks are finished
    except BaseException:
        if bank is not None:
            bank.abort()
        for sink in begun:
            sink.abort()
        raise
    if bank is not None and stop is not None and stop.signum is not None:
        bank.abort()
    interrupted = stop is not None and stop.signum is not None
    reason = f"{stop.signal_name()} after {written} of {config.n_output} samples" if interrupted else None
    _finish(begun, reason, timings)
    if interrupted:
        assert stop is not None and stop.signum is not None
        where = " and ".join(s.label for s in sinks if s.label) or "the run"
        raise Interrupted(
            stop.signum,
            f"interrupted by {stop.signal_name()}: {where} holds the first {written} of {config.n_output} "
            "samples, marked incomplete",
        )
    return Outcome(header=header, samples=written, speeds=bank.speeds() if bank is not None else {})


def _chunks(recording: Recording, chunk_samples: int) -> Iterator[Recording]:
    """Consecutive slices of ``chunk_samples`` samples of an already simulated recording."""
    for start in range(0, len(recording), chunk_samples):
        yield recording.slice(start, min(start + chunk_samples, len(recording)))


def _finish(sinks: Sequence[Sink], reason: str | None, timings: Timings) -> None:
    """Finish every sink; if one fails, abort the ones not finished yet and re-raise."""
    for k, sink in enumerate(sinks):
        try:
            with _timed(timings, sink.stage):
                sink.finish(reason)
        except BaseException:
            for rest in sinks[k + 1 :]:
                rest.abort()
            raise
