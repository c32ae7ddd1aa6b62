"""testbench.recording.prefetch: a generator advanced on a worker thread gives the same items and
the same failures, in the same places, and never leaves a thread behind; the CSV reader with it
gives the same arrays and refusals as without (tests/test_process_csv_stream.py and the CI's
``csv_stream_check`` pass run every CSV refusal through it)."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from testbench.recording import ingest_csv
from testbench.recording.ingest import IngestError, load_recording
from testbench.recording.prefetch import prefetched


def _workers() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name == "prefetch"]


def _numbers(n: int, fail_at: int | None = None) -> Iterator[int]:
    for k in range(n):
        if k == fail_at:
            raise ValueError(f"item {k} is bad")
        yield k


def test_the_same_items_in_order_and_no_thread_left() -> None:
    assert list(prefetched(_numbers(1000))) == list(range(1000))
    assert list(prefetched(_numbers(0))) == []
    assert list(prefetched(iter([3, 1, 2]), depth=1)) == [3, 1, 2]
    assert _workers() == []


def test_a_failure_comes_after_every_item_before_it() -> None:
    got: list[int] = []
    with pytest.raises(ValueError, match="item 37 is bad"):
        for k in prefetched(_numbers(100, fail_at=37)):
            got.append(k)
    assert got == list(range(37))
    assert _workers() == []


def test_it_runs_at_most_depth_ahead_and_only_once_asked() -> None:
    made: list[int] = []

    def counted() -> Iterator[int]:
        for k in range(50):
            made.append(k)
            yield k

    it = prefetched(counted(), depth=3)
    time.sleep(0.1)
    assert made == []  # nothing made before the first next
    assert next(it) == 0
    deadline = time.monotonic() + 5.0
    while len(made) < 1 + 3 and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.1)
    assert len(made) == 1 + 3  # the item taken and three more, no further
    assert next(it) == 1
    time.sleep(0.1)
    assert len(made) == 2 + 3
    it.close()
    assert _workers() == []


def test_closing_early_stops_and_closes_the_source() -> None:
    closed = threading.Event()

    def source() -> Iterator[int]:
        try:
            yield from range(10**9)
        finally:
            closed.set()

    it = prefetched(source())
    assert [next(it) for _ in range(5)] == [0, 1, 2, 3, 4]
    it.close()
    assert closed.is_set()
    assert _workers() == []


def test_a_depth_below_one_is_refused() -> None:
    with pytest.raises(ValueError, match="depth must be at least 1"):
        next(prefetched(iter([1]), depth=0))


def _csv(path: Path, rows: int, bad_line: int | None = None) -> Path:
    lines = ["time,gx,gy,gz,ax,ay,az"]
    for k in range(rows):
        ax = "x1" if k + 2 == bad_line else f"{0.01 * np.sin(k):.6f}"
        lines.append(f"{k / 100:.2f},0.001,-0.002,0.003,{ax},0.1,9.8")
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("block_rows", [7, 1 << 14])
def test_the_csv_reader_gives_the_same_with_and_without(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, block_rows: int
) -> None:
    csv = _csv(tmp_path / "a.csv", 3000)
    bad = _csv(tmp_path / "bad.csv", 3000, bad_line=2500)
    monkeypatch.setattr(ingest_csv, "CSV_BLOCK_ROWS", block_rows)
    got = {}
    for on in (False, True):
        monkeypatch.setattr(ingest_csv, "PREFETCH", on)
        rec, _, _ = load_recording(csv, body_frame="flu")
        with pytest.raises(IngestError) as exc:
            load_recording(bad, body_frame="flu")
        got[on] = (rec, str(exc.value))
    (a, ea), (b, eb) = got[False], got[True]
    for name in ("time_ns", "gyro", "accel"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert ea == eb and "line 2500" in eb and "'x1'" in eb
    assert _workers() == [] and not [t for t in threading.enumerate() if t.name == "csv-blocks"]


def test_the_file_closes_the_reader_first(tmp_path: Path) -> None:
    """A CSV left after its first block (a refusal in the caller, say) joins the worker before the
    file is closed: no thread reads a closed file."""
    from testbench.recording.csv_fast import lines_of

    csv = _csv(tmp_path / "a.csv", 100_000)
    with lines_of(ingest_csv.open_text(csv)) as fh:
        _, blocks = ingest_csv.csv_blocks(csv, fh, None, 1024)
        next(blocks)
        assert [t for t in threading.enumerate() if t.name == "csv-blocks"]
    assert not [t for t in threading.enumerate() if t.name == "csv-blocks"]
