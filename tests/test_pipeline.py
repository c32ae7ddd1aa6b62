"""The one experiment pipeline: sinks, chunking, interrupts, failures, the model loaded once."""

from __future__ import annotations

import signal
from pathlib import Path

import numpy as np
import pytest

from testbench.application.config import config_from_table, load_suite
from testbench.application.pipeline import (
    McapSink,
    MemorySink,
    RunHeader,
    preflight,
    run_experiment,
)
from testbench.core.interrupts import Interrupted, StopFlag
from testbench.core.results import RunResult
from testbench.evaluation.estimators import run_estimators
from testbench.recording.channels import RUN_METADATA
from testbench.recording.reader import read_recording, read_run
from testbench.recording.summary import file_summary
from testbench.simulation.simulator import rng_for, simulate

ROOT = Path(__file__).resolve().parent.parent


def swing(duration: float = 6.0, seed: int = 5):
    table = {
        "experiment": {"name": "p", "duration_s": duration, "seed": seed},
        "imu": {"preset": "paper-3dm-e10a"},
        "motion": {"main": {"profile": "swing"}},
        "scoring": {"warmup_s": 1.0},
    }
    return config_from_table(table)


class Recorder:
    """A sink that records what it is told (the shape a live view would have)."""

    label = ""
    stage = None

    def __init__(self, on_write=None) -> None:
        self.events: list[tuple[str, object]] = []
        self.on_write = on_write

    def begin(self, header: RunHeader) -> None:
        self.events.append(("begin", header))

    def write(self, part: RunResult) -> None:
        self.events.append(("write", len(part.recording)))
        if self.on_write is not None:
            self.on_write(part)

    def finish(self, incomplete: str | None) -> None:
        self.events.append(("finish", incomplete))

    def abort(self) -> None:
        self.events.append(("abort", None))


def _assert_same_run(a: RunResult, b: RunResult) -> None:
    for name in a.recording.ARRAY_FIELDS:
        np.testing.assert_array_equal(getattr(a.recording, name), getattr(b.recording, name), err_msg=name)
    assert a.denoised.keys() == b.denoised.keys() and a.estimates.keys() == b.estimates.keys()
    for k in a.denoised:
        np.testing.assert_array_equal(a.denoised[k], b.denoised[k], err_msg=k)
    for k, t in a.estimates.items():
        for f in ("quaternion", "bias", "kp", "alpha", "motion_class", "flags"):
            np.testing.assert_array_equal(getattr(t, f), getattr(b.estimates[k], f), err_msg=f"{k}.{f}")


def test_streamed_run_equals_the_one_shot_run_and_its_file(tmp_path):
    """Chunks of 7 samples through the pipeline == simulate + estimators in one go == the file read back."""
    cfg = swing()
    memory, recorder = MemorySink(), Recorder()
    out = tmp_path / "p.mcap"
    outcome = run_experiment(cfg, [McapSink(out), memory, recorder], chunk_samples=7)
    run = memory.result()
    one_shot = run_estimators(
        cfg.estimation, simulate(cfg), gravity=cfg.gravity, rng=rng_for(cfg.seed, "rwrls")
    )
    _assert_same_run(run, one_shot)
    _assert_same_run(read_run(out), run)
    assert outcome.samples == cfg.n_output == len(run.recording)
    assert set(outcome.speeds) == {*cfg.estimation.denoisers, *cfg.estimation.estimators}
    # every sink is told the run first, then gets the chunks in order, then is finished complete
    kinds = [e[0] for e in recorder.events]
    assert kinds[0] == "begin" and kinds[-1] == "finish" and set(kinds[1:-1]) == {"write"}
    assert sum(n for k, n in recorder.events if k == "write") == cfg.n_output
    assert recorder.events[-1] == ("finish", None)
    header = recorder.events[0][1]
    assert header.estimated and header.metadata["seed"] == "5"
    assert run.recording.metadata == header.metadata == read_run(out).recording.metadata
    assert {"turntable.xml", "config.json"} <= set(run.recording.attachments)
    assert file_summary(out)["complete"] is True


def test_a_one_chunk_run_is_the_same_run_without_copies(tmp_path):
    """One chunk (a sweep's runs): the joined run equals the chunked one, its arrays not copied."""
    cfg = swing()
    one, chunked = MemorySink(), MemorySink()
    run_experiment(cfg, [one], chunk_samples=cfg.n_output)
    run_experiment(cfg, [chunked], chunk_samples=7)
    run = one.result()
    _assert_same_run(run, chunked.result())
    part = one.parts[0]
    assert run.recording is part.recording
    assert run.estimates["cf"].quaternion is part.estimates["cf"].quaternion
    assert run.estimates is not part.estimates and run.denoised is not part.denoised


def test_simulation_only_writes_the_recording_channels(tmp_path):
    cfg = swing(duration=3.0)
    out = tmp_path / "s.mcap"
    memory = MemorySink()
    run_experiment(cfg, [McapSink(out), memory], estimate=False, chunk_samples=11)
    rec = memory.result().recording
    assert not memory.result().estimates and not memory.result().denoised
    topics = {c["topic"] for c in file_summary(out)["channels"]}
    assert topics == {"/tf", "/imu/raw", "/imu/truth", "/attitude/truth", "/joints"}
    back = read_recording(out)
    for name in rec.ARRAY_FIELDS:
        np.testing.assert_array_equal(getattr(back, name), getattr(rec, name))
    assert back.metadata == rec.metadata and RUN_METADATA in file_summary(out)["metadata"]


def test_a_signal_finishes_every_sink_marked_incomplete_and_raises(tmp_path):
    cfg = swing()
    stop = StopFlag()

    def arrive(part: RunResult) -> None:  # SIGTERM arrives while the second chunk is processed
        if sum(1 for k, _ in recorder.events if k == "write") == 2:
            stop.signum = signal.SIGTERM

    recorder = Recorder(arrive)
    out = tmp_path / "p.mcap"
    with pytest.raises(Interrupted) as info:
        run_experiment(cfg, [McapSink(out), recorder], stop=stop, chunk_samples=10)
    assert info.value.exit_code == 143
    assert str(out) in str(info.value) and "first 20 of 120 samples" in str(info.value)
    assert recorder.events[-1] == ("finish", "SIGTERM after 20 of 120 samples")
    summary = file_summary(out)
    assert summary["complete"] is False and "20 of 120" in summary["metadata"]["testbench.status"]["reason"]
    assert len(read_run(out).recording) == 20
    assert [p.name for p in tmp_path.iterdir()] == ["p.mcap"]


def test_a_failure_aborts_every_sink_and_leaves_no_file(tmp_path):
    cfg = swing()

    def fail(part: RunResult) -> None:
        raise RuntimeError("disk on fire")

    recorder = Recorder(fail)
    with pytest.raises(RuntimeError, match="disk on fire"):
        run_experiment(cfg, [McapSink(tmp_path / "p.mcap"), recorder], chunk_samples=10)
    assert recorder.events[-1] == ("abort", None)
    assert list(tmp_path.iterdir()) == []  # no target, no temporary file


def test_run_suite_loads_each_model_once(tmp_path, monkeypatch):
    import testbench.application.pipeline as pipeline
    from testbench.application.runner import run_suite

    calls = []
    original = pipeline.load_model_for
    monkeypatch.setattr(
        pipeline, "load_model_for", lambda config: calls.append(config.name) or original(config)
    )
    suite = load_suite(ROOT / "experiments" / "paper.toml", duration_s=25.0)
    outputs, _ = run_suite(suite, tmp_path / "run", figures=False)
    assert calls == ["static", "swing"]
    assert [o.config.name for o in outputs] == ["static", "swing"]


def test_preflight_refuses_an_infeasible_motion_before_any_output(tmp_path):
    from testbench.core.errors import ProfileError

    table = {
        "experiment": {"name": "p", "duration_s": 4.0},
        "motion": {"main": {"profile": "swing", "amplitude_deg": 20.0, "peak_rate_deg_s": 500.0}},
    }
    with pytest.raises(ProfileError):
        preflight(config_from_table(table))
