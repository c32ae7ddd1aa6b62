"""MessageAdder (testbench.recording.message_adder): the bytes of mcap's own Writer.add_message."""

from __future__ import annotations

from pathlib import Path

import pytest
from mcap.reader import make_reader

from testbench.recording import message_adder, writer
from tests.test_mcap import make_frames, make_recording, make_run


def _write(path: Path, fast: bool, monkeypatch: pytest.MonkeyPatch, chunk_size: int | None = None) -> bytes:
    original = message_adder.MessageAdder.__init__

    def init(self, w):  # type: ignore[no-untyped-def]
        original(self, w)
        self.fast = self.fast and fast

    monkeypatch.setattr(message_adder.MessageAdder, "__init__", init)
    if chunk_size is not None:
        monkeypatch.setattr(writer.McapRunWriter, "__init__", _with_chunk(chunk_size))
    rec = make_recording()
    writer.write_run_file(path, make_run(rec), make_frames(), None, force=True)
    monkeypatch.undo()
    return path.read_bytes()


def _with_chunk(size: int):  # type: ignore[no-untyped-def]
    original = writer.McapRunWriter.__init__

    def init(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        original(self, *args, **kwargs)
        self.chunk_size = size

    return init


@pytest.mark.parametrize("chunk_size", [None, 4096, 100])
def test_fast_path_writes_the_bytes_of_add_message(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, chunk_size: int | None
) -> None:
    """Whole files (chunks, message indexes, statistics, summary, CRCs) are byte-identical, at the
    default chunk size and at small ones (many chunk boundaries)."""
    fast = _write(tmp_path / "fast.mcap", True, monkeypatch, chunk_size)
    plain = _write(tmp_path / "plain.mcap", False, monkeypatch, chunk_size)
    assert fast == plain
    with open(tmp_path / "fast.mcap", "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        n = sum(1 for _ in reader.iter_messages())
    assert n == summary.statistics.message_count > 1000
    if chunk_size == 100:
        assert summary.statistics.chunk_count > 100


def test_the_adder_is_on_for_the_installed_mcap(tmp_path: Path) -> None:
    """The fast path is really taken (else the test above compares the library with itself)."""
    with writer.McapRunWriter(tmp_path / "x.mcap") as w:
        assert w._adder.fast
