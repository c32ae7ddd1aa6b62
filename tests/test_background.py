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
