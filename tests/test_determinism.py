"""Same config and seed, same bits: across processes and whatever the thread settings."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader

pytestmark = pytest.mark.numeric

ROOT = Path(__file__).resolve().parent.parent


def _messages(path: Path) -> tuple[dict, dict]:
    topics: dict[str, list[tuple[int, bytes]]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _, channel, message in reader.iter_messages(log_time_order=False):
            topics.setdefault(channel.topic, []).append((message.log_time, bytes(message.data)))
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return topics, meta


def _run(out: Path, threads: str) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    for var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[var] = threads
    r = subprocess.run(
        [sys.executable, "-m", "testbench", "run", "swing", "--out", str(out), "--duration", "30",
         "--imu", "mpu-6050", "--seed", "9"],
        capture_output=True, text=True, env=env, timeout=600,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr


def test_identical_messages_across_processes_and_thread_counts(tmp_path):
    _run(tmp_path / "a", "1")
    _run(tmp_path / "b", "2")
    (a, meta_a), (b, meta_b) = (
        _messages(tmp_path / "a" / "swing.mcap"),
        _messages(tmp_path / "b" / "swing.mcap"),
    )
    assert a.keys() == b.keys() and len(a) > 10
    for topic in a:
        assert a[topic] == b[topic], topic
    assert meta_a == meta_b
    assert (tmp_path / "a" / "metrics.json").read_text() != ""
