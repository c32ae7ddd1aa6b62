"""``testbench run`` with its MCAP writer process and readings-study worker (application/background.py).

The parallel run must write the very bytes of the one-process run; a writer failure must surface.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from testbench.application.background import BackgroundMcapSink, WriterFailed, WriterProcess
from testbench.application.config import load_suite
from testbench.application.pipeline import run_experiment
from testbench.application.runner import run_suite

ROOT = Path(__file__).resolve().parent.parent


def test_a_writer_failure_is_raised_naming_the_file(tmp_path):
    config = load_suite(ROOT / "experiments" / "swing.toml", duration_s=21.0).experiments[0]
    (tmp_path / "a-file").write_text("not a directory")
    target = tmp_path / "a-file" / "swing.mcap"
    writer = WriterProcess()
    try:
        with pytest.raises(WriterFailed, match="swing.mcap"):  # raised at the next send or at close
            run_experiment(config, [BackgroundMcapSink(target, writer)], estimate=False)
            writer.close()
    finally:
        writer.close()
    assert not target.exists()


@pytest.mark.slow
@pytest.mark.parametrize("writer_process", [True, False])
def test_parallel_run_writes_the_bytes_of_the_one_process_run(tmp_path, writer_process):
    outs = {}
    for parallel in (False, True):
        suite = load_suite(ROOT / "experiments" / "paper.toml", duration_s=25.0)
        outs[parallel] = tmp_path / str(parallel)
        run_suite(suite, outs[parallel], force=True, parallel=parallel, writer_process=writer_process)
    a, b = outs[False], outs[True]
    for name in ("static.mcap", "swing.mcap"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    ma, mb = (json.loads((d / "metrics.json").read_text()) for d in (a, b))
    for m in (ma, mb):
        m.pop("timings_s")
    assert ma == mb
    figures = sorted(p.name for p in (a / "figures").iterdir())
    assert figures == sorted(p.name for p in (b / "figures").iterdir())


def test_the_warm_up_thread_loads_the_kernels_and_figures_and_keeps_errors_to_the_run(capsys, monkeypatch):
    """The warm-up (while the first truth is simulated) loads matplotlib and the estimators' kernels
    without writing anything; a failing warm-up adds no traceback (the run meets the error itself)."""
    import sys

    from testbench.application.pipeline import warm_up_in_background
    from testbench.evaluation import estimators

    config = load_suite(ROOT / "experiments" / "paper.toml", duration_s=25.0).experiments[0]
    thread = warm_up_in_background(config, figures=True)
    thread.join(timeout=120)
    assert not thread.is_alive() and "testbench.evaluation.figures" in sys.modules

    def broken(*args, **kwargs):
        raise RuntimeError("broken on purpose")

    monkeypatch.setattr(estimators, "warm_up", broken)
    thread = warm_up_in_background(config, figures=True)
    thread.join(timeout=60)
    assert not thread.is_alive() and "Traceback" not in capsys.readouterr().err


def test_the_study_worker_simulates_its_own_truth_before_waiting_for_the_main_ones(monkeypatch):
    """The study reads static then swing; the worker produces swing: it must simulate swing first
    (while the main process simulates static), not sit idle waiting for static's file."""
    from testbench.application import background, study

    asked: list[str] = []

    class Exchange(background.TruthExchange):
        def truth(self, name, config, table, me, **kw):
            asked.append(f"{me}:{name}")
            return f"trace of {name}"

    class Result(list):
        def with_stats(self):  # what the worker calls on the study's result
            return self

    def fake_study(settings, experiments, truth_of):
        return Result(truth_of(n, *experiments[n]) for n in ("static", "swing"))

    monkeypatch.setattr(study, "run_readings_study", fake_study)
    monkeypatch.setattr("testbench.simulation.simulator.load_model_for", lambda c: f"model of {c}")
    exchange = Exchange.plan("/nonexistent", ["static", "swing"], ["static", "swing"])
    assert exchange.producers == {"static": "main", "swing": "study"}
    got = background._study_main(None, {"static": "cs", "swing": "cw"}, exchange)
    assert got == ["trace of static", "trace of swing"]
    assert asked == ["study:swing", "study:static"]  # its own first; swing not asked twice
