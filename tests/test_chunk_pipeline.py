"""ChunkPipeline (testbench.recording.chunk_pipeline): the library's chunk finalisation, compressed on
a worker thread, byte for byte; interrupts leave a file that is complete or aborted."""

from __future__ import annotations

import io
import os
import threading
from concurrent.futures import Future
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from testbench.recording import chunk_pipeline, message_adder, writer
from tests.test_mcap import make_frames, make_recording, make_run


def _messages(seed: int, n: int, t0: int = 10**9) -> tuple[list[int], list[int], list[bytes]]:
    """``n`` samples of three channels (payloads empty, random 1-300 bytes of a few values
    (compressible), 25 random bytes); times non-decreasing with ties."""
    rng = np.random.default_rng(seed)
    cids: list[int] = []
    times: list[int] = []
    datas: list[bytes] = []
    t = t0
    for _ in range(n):
        t += int(rng.integers(0, 3)) * 1000
        for cid, data in (
            (1, b""),
            (2, bytes(rng.integers(0, 4, int(rng.integers(1, 301)), dtype=np.uint8))),
            (3, bytes(rng.integers(0, 256, 25, dtype=np.uint8))),
        ):
            cids.append(cid)
            times.append(t)
            datas.append(data)
    return cids, times, datas


def _new_writer(
    chunk_size: int, compression: CompressionType = CompressionType.ZSTD
) -> tuple[Writer, io.BytesIO]:
    stream = io.BytesIO()
    w = Writer(
        stream, chunk_size=chunk_size, compression=compression, enable_crcs=True, enable_data_crcs=True
    )
    w.start(profile="", library="test")
    schema = w.register_schema("s", "", b"")
    for topic in ("a", "b", "c"):
        w.register_channel(topic, "", schema)
    return w, stream


def _steps(w: Writer, add: Any) -> None:
    """Blocks, single messages and every other kind of record the writer writes mid-stream (each
    must reach the file after the chunks in flight before it)."""
    first = _messages(1, 300)
    t = first[1][-1]
    add("block", first)
    w.add_metadata("m", {"k": "v"})
    add("add", ([2, 3], [t, t + 1], [b"xy", bytes(range(200))]))
    add("block", _messages(2, 200, t + 1))
    w.add_attachment(0, 5, "a.txt", "text/plain", b"attached")
    schema = w.register_schema("s2", "", b"def")
    w.register_channel("d", "", schema)
    add("block", ([4, 1, 2], [t + 10**6] * 3, [b"new channel", b"", b"z"]))
    w.flush()
    w.add_message(3, log_time=t + 10**6 + 1, data=b"library", publish_time=t + 10**6 + 1)
    add("block", _messages(3, 400, t + 10**6 + 2))


def _file(chunk_size: int, pipelined: bool, depth: int = chunk_pipeline.DEPTH) -> tuple[bytes, int, int]:
    """The file of :func:`_steps`, through a MessageAdder (pipelined or not) or add_message; the most
    chunks in flight at once and the worker threads alive after ``finish``."""
    w, stream = _new_writer(chunk_size)
    most = 0
    if pipelined is None:  # the library, message by message

        def add(kind: str, args: Any) -> None:
            for cid, t, data in zip(*args, strict=True):
                w.add_message(cid, log_time=t, data=data, publish_time=t)

    else:
        adder = message_adder.MessageAdder(w, pipeline=pipelined)
        assert adder.fast
        if adder.pipeline is not None:
            adder.pipeline.depth = depth

        def add(kind: str, args: Any) -> None:
            nonlocal most
            if kind == "block":
                adder.add_block(*args)
            else:
                for cid, t, data in zip(*args, strict=True):
                    adder.add(cid, t, data)
            if adder.pipeline is not None:
                most = max(most, adder.pipeline.in_flight)

    _steps(w, add)
    w.finish()
    alive = sum(t.name.startswith("mcap-zstd") for t in threading.enumerate())
    return stream.getvalue(), most, alive


@pytest.mark.parametrize("chunk_size", [1, 100, 4096, 1 << 20])
def test_pipelined_file_is_the_library_file(chunk_size: int) -> None:
    """At chunk sizes from one byte (every message a chunk) to larger than the file, and with 1,
    the default and 64 chunks in flight: the bytes of add_message, with metadata, an attachment, a
    new schema and channel, a flush and a library add_message between the blocks."""
    library, _, _ = _file(chunk_size, None)  # type: ignore[arg-type]
    plain, _, _ = _file(chunk_size, False)
    assert plain == library
    for depth in (1, chunk_pipeline.DEPTH, 64):
        fast, most, alive = _file(chunk_size, True, depth)
        assert fast == library, f"depth {depth}"
        assert alive == 0  # finish() stopped the worker
        if chunk_size <= 100:
            assert most == depth  # the worker really ran ahead, as far as allowed
        elif chunk_size == 4096:
            assert most == min(depth, 25)  # 25 chunks in the largest stretch between two drains
    reader = make_reader(io.BytesIO(library), validate_crcs=True)
    summary = reader.get_summary()
    assert summary is not None and summary.statistics is not None
    if chunk_size == 1:
        assert summary.statistics.chunk_count == summary.statistics.message_count > 2700
    assert sum(1 for _ in reader.iter_messages()) == summary.statistics.message_count


def test_run_files_are_the_library_files(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """write_run_file through McapRunWriter (pipelined by default) at a chunk size of 2 kB (hundreds
    of chunks) is the file of the library's own finalisation."""
    files = []
    for pipelined in (True, False):
        original = message_adder.MessageAdder.__init__

        def init(self, w, pipelined=pipelined, original=original, **_):  # type: ignore[no-untyped-def]
            original(self, w, pipeline=pipelined)

        monkeypatch.setattr(message_adder.MessageAdder, "__init__", init)
        original_writer = writer.McapRunWriter.__init__

        def small(self, *args, original_writer=original_writer, **kwargs):  # type: ignore[no-untyped-def]
            original_writer(self, *args, **kwargs)
            self.chunk_size = 2048

        monkeypatch.setattr(writer.McapRunWriter, "__init__", small)
        path = tmp_path / f"{pipelined}.mcap"
        writer.write_run_file(path, make_run(make_recording()), make_frames(), None, block=50)
        monkeypatch.undo()
        files.append(path.read_bytes())
    assert files[0] == files[1]
    summary = make_reader(io.BytesIO(files[0]), validate_crcs=True).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.chunk_count > 100


def test_an_interrupt_while_waiting_keeps_the_chunk(monkeypatch: pytest.MonkeyPatch) -> None:
    """Ctrl-C (or the second signal's Interrupted) while the main thread waits for a compressed chunk:
    the chunk stays queued, nothing is lost, and draining again gives the library's file."""
    w, stream = _new_writer(100)
    adder = message_adder.MessageAdder(w)
    assert adder.pipeline is not None
    adder.pipeline.depth = 8
    block = _messages(7, 200)
    adder.add_block(*block)
    assert adder.pipeline.in_flight == 8
    original = Future.result
    calls = {"n": 0}

    def result(self, timeout=None):  # type: ignore[no-untyped-def]
        calls["n"] += 1
        if calls["n"] == 4:
            raise KeyboardInterrupt
        return original(self, timeout)

    monkeypatch.setattr(Future, "result", result)
    with pytest.raises(KeyboardInterrupt):
        adder.pipeline.drain()
    assert adder.pipeline.in_flight == 5  # three written, the fourth still queued
    monkeypatch.undo()
    w.finish()  # drains the rest
    w_lib, s_lib = _new_writer(100)
    for cid, t, data in zip(*block, strict=True):
        w_lib.add_message(cid, log_time=t, data=data, publish_time=t)
    w_lib.finish()
    assert stream.getvalue() == s_lib.getvalue()


def test_an_interrupt_while_writing_a_chunk_aborts_the_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Ctrl-C in the middle of a chunk's records: the pipeline refuses any further write (the file
    cannot be completed), McapRunWriter deletes its temporary file, the target is not created, and
    the worker thread is stopped."""
    original = chunk_pipeline.ChunkPipeline._write_chunk
    calls = {"n": 0}

    def write_chunk(self, *args):  # type: ignore[no-untyped-def]
        calls["n"] += 1
        if calls["n"] == 5:
            self._flush()  # part of the records reached the stream
            raise KeyboardInterrupt
        original(self, *args)

    monkeypatch.setattr(chunk_pipeline.ChunkPipeline, "_write_chunk", write_chunk)
    w, _ = _new_writer(100)
    adder = message_adder.MessageAdder(w)
    with pytest.raises(KeyboardInterrupt):
        adder.add_block(*_messages(3, 100))
    with pytest.raises(RuntimeError, match="must be aborted"):
        adder.add_block(*_messages(4, 100))
    with pytest.raises(RuntimeError, match="must be aborted"):
        w.finish()  # the wrapped finish drains first: refused, nothing more is written
    adder.close()

    calls["n"] = 0
    original_writer = writer.McapRunWriter.__init__

    def small(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        original_writer(self, *args, **kwargs)
        self.chunk_size = 2048

    monkeypatch.setattr(writer.McapRunWriter, "__init__", small)
    target = tmp_path / "run.mcap"
    with pytest.raises(KeyboardInterrupt):
        writer.write_run_file(target, make_run(make_recording()), make_frames(), None, block=50)
    assert calls["n"] == 5
    assert list(tmp_path.iterdir()) == []  # no target, no temporary file
    assert not any(t.name.startswith("mcap-zstd") for t in threading.enumerate())


def test_a_worker_error_reaches_the_caller(monkeypatch: pytest.MonkeyPatch) -> None:
    """An error of the compression (here a MemoryError) is raised on the main thread at the next
    write, and again on every later one: the chunk is never skipped."""

    def fail(compressor: Any, records: bytes, crc: bool) -> tuple[bytes, int]:
        raise MemoryError("no memory for the chunk")

    monkeypatch.setattr(chunk_pipeline, "compress_chunk", fail)
    w, _ = _new_writer(100)
    adder = message_adder.MessageAdder(w)
    assert adder.pipeline is not None
    adder.pipeline.depth = 1
    with pytest.raises(MemoryError, match="no memory"):
        adder.add_block(*_messages(5, 50))
    with pytest.raises(MemoryError, match="no memory"):
        w.add_metadata("m", {})
    adder.close()
    assert not any(t.name.startswith("mcap-zstd") for t in threading.enumerate())


@pytest.mark.parametrize("compression", [CompressionType.NONE, CompressionType.LZ4])
def test_other_compressions_use_the_library_finalize(compression: CompressionType) -> None:
    """Only zstd chunks are pipelined; the others go through the library's finalisation, same bytes."""
    pytest.importorskip("lz4") if compression == CompressionType.LZ4 else None
    block = _messages(6, 300)
    files = []
    for fast in (True, False):
        w, stream = _new_writer(500, compression)
        adder = message_adder.MessageAdder(w)
        assert adder.fast and (adder.pipeline is None or not adder.pipeline.on)
        for cid, t, data in zip(*block, strict=True):
            if fast:
                adder.add(cid, t, data)
            else:
                w.add_message(cid, log_time=t, data=data, publish_time=t)
        w.finish()
        files.append(stream.getvalue())
    assert files[0] == files[1]


def test_depth_must_be_positive() -> None:
    w, _ = _new_writer(100)
    with pytest.raises(ValueError, match="depth"):
        chunk_pipeline.ChunkPipeline(w, depth=0)


def test_packed_chunk_index_writes_the_same_record() -> None:
    """The chunk indexes kept to the end as their record bytes: what ChunkIndex.write writes."""
    from mcap.data_stream import RecordBuilder
    from mcap.records import ChunkIndex

    from testbench.recording.chunk_pipeline import EndedChunk, PackedRecord, chunk_index_record

    offsets = {1: 10, 7: 20, 65535: 2**40}
    index = ChunkIndex(
        message_start_time=5,
        message_end_time=9_000_000_000,
        chunk_start_offset=123,
        chunk_length=4567,
        message_index_offsets=dict(offsets),
        message_index_length=99,
        compression="zstd",
        compressed_size=1000,
        uncompressed_size=1 << 20,
    )
    ended = EndedChunk(5, 9_000_000_000, {}, 1 << 20)
    a, b = RecordBuilder(), RecordBuilder()
    index.write(a)
    PackedRecord(chunk_index_record(ended, 123, 4567, list(offsets.items()), 99, 1000)).write(b)
    assert a.end() == b.end()


def test_the_file_is_written_back_early_and_unchanged(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """On a real file the worker starts the write-back (fdatasync on a third thread) every
    WRITE_BACK_BYTES of chunks; the file is the library's all the same, and no thread is left."""
    synced: list[int] = []
    real = os.fdatasync

    def fdatasync(fd: int) -> None:
        synced.append(fd)
        real(fd)

    monkeypatch.setattr(chunk_pipeline, "WRITE_BACK_BYTES", 2000)
    monkeypatch.setattr(os, "fdatasync", fdatasync)
    block = _messages(8, 400)
    files = []
    for fast in (True, False):
        path = tmp_path / f"{fast}.mcap"
        with path.open("wb") as fh:
            w = Writer(
                fh, chunk_size=500, compression=CompressionType.ZSTD, enable_crcs=True, enable_data_crcs=True
            )
            w.start(profile="", library="test")
            schema = w.register_schema("s", "", b"")
            for topic in ("a", "b", "c"):
                w.register_channel(topic, "", schema)
            if fast:
                message_adder.MessageAdder(w).add_block(*block)
            else:
                for cid, t, data in zip(*block, strict=True):
                    w.add_message(cid, log_time=t, data=data, publish_time=t)
            w.finish()
        files.append(path.read_bytes())
    assert files[0] == files[1]
    assert len(synced) >= 2  # some may be skipped while one is still running
    assert not any(t.name.startswith(("mcap-zstd", "mcap-sync")) for t in threading.enumerate())


def test_testbench_files_are_compressed_at_the_output_level(tmp_path: Path) -> None:
    """McapRunWriter's chunks are zstd frames at OUTPUT_ZSTD_LEVEL (not the library's 3): each chunk's
    data is ZstdCompressor(level=OUTPUT_ZSTD_LEVEL).compress of its records, which level 3 would not
    give, and the file reads back with its CRCs."""
    import zstandard
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    path = tmp_path / "run.mcap"
    writer.write_run_file(path, make_run(make_recording()), make_frames(), None)
    chunks = []
    with path.open("rb") as fh:
        chunks = [r for r in StreamReader(fh, emit_chunks=True).records if isinstance(r, Chunk)]
    assert chunks and all(c.compression == "zstd" for c in chunks)
    ours = zstandard.ZstdCompressor(level=chunk_pipeline.OUTPUT_ZSTD_LEVEL)
    library = zstandard.ZstdCompressor(level=chunk_pipeline.ZSTD_LEVEL)
    differs = 0
    for c in chunks:
        records = zstandard.ZstdDecompressor().decompress(c.data, max_output_size=c.uncompressed_size)
        assert ours.compress(records) == c.data
        differs += library.compress(records) != c.data
    assert differs > 0
    summary = make_reader(io.BytesIO(path.read_bytes()), validate_crcs=True).get_summary()
    assert summary is not None and summary.statistics is not None


def test_the_chunks_crc32_is_zlibs() -> None:
    """The pipeline's CRC-32 (ISA-L's when installed) gives zlib.crc32's values: whole, continued
    from a running value (the data section's), on bytes and memoryviews, at lengths around the
    kernels' block sizes; the installed one is ISA-L's (the dependency is in place)."""
    import zlib

    rng = np.random.default_rng(11)
    assert chunk_pipeline.crc32.__module__.startswith("isal")
    running_ours = running_zlib = 0
    for n in (0, 1, 15, 16, 17, 63, 64, 65, 255, 4096, 4097, 65_536 + 3, 1 << 20):
        data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        assert chunk_pipeline.crc32(data) == zlib.crc32(data)
        assert chunk_pipeline.crc32(memoryview(data)) == zlib.crc32(data)
        running_ours = chunk_pipeline.crc32(data, running_ours)
        running_zlib = zlib.crc32(data, running_zlib)
        assert running_ours == running_zlib


def test_the_depth_reaches_the_pipeline(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``McapRunWriter(pipeline_depth=k)`` is the depth of the file's ChunkPipeline (default
    :data:`~chunk_pipeline.DEPTH`), and ``testbench process``'s file is written at
    ``PROCESS_PIPELINE_DEPTH`` (through ``McapSink``)."""
    from testbench.application import process
    from testbench.application.bench_process import write_bench_csv

    depths: list[int] = []
    real = chunk_pipeline.ChunkPipeline.__init__

    def spy(
        self: Any, w: Any, depth: int = chunk_pipeline.DEPTH, level: int = chunk_pipeline.ZSTD_LEVEL
    ) -> None:
        depths.append(depth)
        real(self, w, depth, level)

    monkeypatch.setattr(chunk_pipeline.ChunkPipeline, "__init__", spy)
    for kw in ({}, {"pipeline_depth": 7}):
        with writer.McapRunWriter(tmp_path / f"w{len(depths)}.mcap", **kw) as w:
            w.write_recording(make_recording(50), make_frames())
    assert depths == [chunk_pipeline.DEPTH, 7]
    csv = write_bench_csv(tmp_path / "x.csv", 300)
    process.process_file(csv, tmp_path / "out", estimators=["cf"], body_frame="rfu", figures=False)
    assert depths[-1] == process.PROCESS_PIPELINE_DEPTH > chunk_pipeline.DEPTH
