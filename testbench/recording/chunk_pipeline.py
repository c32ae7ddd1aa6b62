"""The ``mcap`` writer's chunk finalisation with the zstd compression on a background thread, the same bytes.

What it replaces: ``Writer.__finalize_chunk`` (``mcap`` 1.x), which for every full chunk (1 MiB of
records by default) compresses the records with ``zstandard.compress`` at its default level,
computes their CRC-32, and writes the Chunk record, one MessageIndex record per channel and the
bookkeeping (``ChunkIndex``, the chunk count), all on the calling thread. For ``testbench process``
on a long log that is about half of the MCAP stage (a million 1 kHz samples: 1,690 chunks, 3.6 s of
zstd and 0.6 s of CRC out of 9.7 s). zstd and ``zlib.crc32`` release the GIL, and the VM has two
cores, so :meth:`ChunkPipeline.finalize` does what the library does in two halves:

1. at once, on the caller's thread: end the chunk builder as the library does (``ChunkBuilder.end``,
   the chunk count, then the builder's ``reset`` state with a fresh message-index dict) and hand the
   records to ONE worker thread (:class:`concurrent.futures.ThreadPoolExecutor`), which returns
   ``(zstandard.compress(records), zlib.crc32(records))`` -- the library's own calls, through the
   ``zstandard`` module the library imported (the one compressor of :func:`compress_chunk` kept for
   every chunk: the same bytes, and 40 % less CPU than a new one per chunk on a thread);
2. later, on the caller's thread, strictly in chunk order: the Chunk record, the MessageIndex records
   and the ``ChunkIndex`` written through the writer's own record builder, flush and stream, as
   ``__finalize_chunk`` writes them (so the data-section CRC, the offsets and the summary are the
   library's). A chunk's records are written when more than :data:`DEPTH` chunks are in flight (the
   oldest first: memory stays bounded by a few chunks) and whenever anything else is to reach the
   stream: every public method of the writer that can write to it (``add_attachment``,
   ``add_message``, ``add_metadata``, ``finish``, ``flush``, ``register_channel``,
   ``register_schema``, ``start``) is wrapped on the writer instance to :meth:`drain` first, so the
   file is the one the library writes, byte for byte, whoever calls the writer.

Interrupts and errors: the writer is only ever touched on the caller's thread; the worker only
computes. A ``KeyboardInterrupt`` (or an error of the worker, re-raised by ``Future.result``) while
waiting for a chunk leaves that chunk queued: a later :meth:`drain` writes it, and the file is the
same. One that strikes while a chunk's records are being written (a few buffer writes) leaves the
file inconsistent: the pipeline is then *broken* and every later write through it raises
``RuntimeError``, so the file can only be aborted (``McapRunWriter.abort`` deletes the temporary file,
as it does for any exception today) and never silently closed with a chunk missing.
:meth:`close` stops the worker (called after ``finish`` by the wrapper, and by
``McapRunWriter.abort``).

Decision (measured, docs/mcap-write-speed.md): one worker, :data:`DEPTH` = 3 chunks in flight. More
workers cannot help on two cores (the main thread is busy encoding the next chunk's messages) and
would hold more chunks. Only zstd-compressed chunked writers are pipelined (what
``McapRunWriter`` writes); any other writer, or an ``mcap`` without the private state used here,
gets the library's own ``__finalize_chunk`` (:attr:`ChunkPipeline.on` False).
tests/test_chunk_pipeline.py checks whole files against the library at chunk sizes from 1 byte up
and depths from 1 to many chunks, and the interrupt cases.
"""

from __future__ import annotations

import zlib
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

from mcap import writer as mcap_writer
from mcap.data_stream import RecordBuilder
from mcap.records import Chunk, ChunkIndex, MessageIndex
from mcap.writer import CompressionType, IndexType, Writer

#: Chunks compressed or waiting to be written at most (each about ``chunk_size`` bytes of records
#: plus its compressed copy): the worker may run this far ahead of the file.
DEPTH = 3
#: The writer's public methods that write to the stream (or may end a chunk): each drains first.
WRITING_METHODS = (
    "add_attachment",
    "add_message",
    "add_metadata",
    "finish",
    "flush",
    "register_channel",
    "register_schema",
    "start",
)


#: ``zstandard.compress``'s default level, the one ``Writer.__finalize_chunk`` compresses at.
ZSTD_LEVEL = 3


def compress_chunk(compressor: Any, records: bytes, crc: bool) -> tuple[bytes, int]:
    """What ``Writer.__finalize_chunk`` computes from a zstd chunk's records: the compressed data and
    the uncompressed CRC-32 (0 without CRCs). Runs on the worker thread.

    ``compressor`` is one ``zstandard.ZstdCompressor(level=ZSTD_LEVEL)`` kept for the worker's
    chunks: ``zstandard.compress(data)`` is ``ZstdCompressor(level=3).compress(data)`` with a new
    compressor per call, and each zstd frame is compressed independently of the compressor's earlier
    frames, so the bytes are the same (tested on every chunk of whole files). A new compressor per
    call on a thread other than the main one cost 75 % more CPU (200 chunks of the 1 M-sample file:
    0.79 s against 0.46 s; glibc gives the thread its own malloc arena, and zstd's context, several
    MB, is allocated and freed in it for every chunk) and 160 MB of peak RSS; one kept compressor on
    the worker costs 0.50 s.
    """
    return compressor.compress(records), zlib.crc32(records) if crc else 0


@dataclass(frozen=True)
class EndedChunk:
    """A chunk builder's state when it was ended: what the Chunk and its indexes need besides the
    compressed records."""

    message_start_time: int
    message_end_time: int
    message_indices: dict[int, MessageIndex]
    uncompressed_size: int


class ChunkPipeline:
    """``finalize()`` = the writer's ``__finalize_chunk``, with the compression on a worker thread.

    Parameters
    ----------
    writer : mcap.writer.Writer
        A started or not yet started writer; its writing methods are wrapped to drain the pipeline
        first (only when :attr:`on`).
    depth : int
        Chunks in flight at most (:data:`DEPTH`).
    """

    def __init__(self, writer: Writer, depth: int = DEPTH) -> None:
        if depth < 1:
            raise ValueError(f"ChunkPipeline: depth must be at least 1, not {depth}")
        self.writer = writer
        self.depth = depth
        self._pending: deque[tuple[Future[tuple[bytes, int]], EndedChunk]] = deque()
        self._pool: ThreadPoolExecutor | None = None
        self._broken = False
        self._closed = False
        try:
            self._library_finalize: Callable[[], None] = writer._Writer__finalize_chunk  # type: ignore[attr-defined]
            self._builder: Any = writer._Writer__chunk_builder  # type: ignore[attr-defined]
            self._stats: Any = writer._Writer__statistics  # type: ignore[attr-defined]
            self._records: Any = writer._Writer__record_builder  # type: ignore[attr-defined]
            self._flush: Callable[[], None] = writer._Writer__flush  # type: ignore[attr-defined]
            self._stream: Any = writer._Writer__stream  # type: ignore[attr-defined]
            self._chunk_indices: list[ChunkIndex] = writer._Writer__chunk_indices  # type: ignore[attr-defined]
            self._message_indexes = bool(writer._Writer__index_types & IndexType.MESSAGE)  # type: ignore[attr-defined]
            self._crc = bool(writer._Writer__enable_crcs)  # type: ignore[attr-defined]
            zstd = writer._Writer__compression == CompressionType.ZSTD  # type: ignore[attr-defined]
        except AttributeError:
            self.on = False
            return
        self.on = self._builder is not None and zstd and mcap_writer.zstandard is not None
        if self.on:
            for name in WRITING_METHODS:
                setattr(writer, name, self._drained(name, getattr(writer, name)))

    def _drained(self, name: str, method: Callable[..., Any]) -> Callable[..., Any]:
        def call(*args: Any, **kwargs: Any) -> Any:
            self.drain()
            result = method(*args, **kwargs)
            if name == "finish":
                self.close()
            return result

        call.__name__ = call.__qualname__ = name
        call.__doc__ = f"``Writer.{name}`` after the chunks in flight are written (ChunkPipeline)."
        return call

    @property
    def in_flight(self) -> int:
        """Chunks ended but not yet written to the stream."""
        return len(self._pending)

    def finalize(self) -> None:
        """End the chunk being built and queue its compression (``__finalize_chunk`` when off)."""
        if not self.on:
            self._library_finalize()
            return
        self._check()
        builder = self._builder
        if builder.num_messages == 0:
            return
        self._stats.chunk_count += 1
        records = builder.end()
        ended = EndedChunk(
            builder.message_start_time, builder.message_end_time, builder.message_indices, len(records)
        )
        # ChunkBuilder.reset, but a new dict for the indexes (the ended chunk keeps the old one)
        builder.message_end_time = 0
        builder.message_indices = {}
        builder.message_start_time = 0
        builder.num_messages = 0
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="mcap-zstd")
            self._compressor = mcap_writer.zstandard.ZstdCompressor(level=ZSTD_LEVEL)
        task = self._pool.submit(compress_chunk, self._compressor, records, self._crc)
        self._pending.append((task, ended))
        while len(self._pending) > self.depth:
            self._write_oldest()

    def drain(self) -> None:
        """Write every chunk in flight to the stream, in order."""
        if self._pending:
            self._check()
        while self._pending:
            self._write_oldest()

    def close(self) -> None:
        """Stop the worker; chunks still in flight are dropped (call :meth:`drain` first to keep them)."""
        self._closed = True
        pool, self._pool = self._pool, None
        self._pending.clear()
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)

    def _check(self) -> None:
        if self._broken:
            raise RuntimeError("the MCAP writer was interrupted inside a chunk: the file must be aborted")
        if self._closed:
            raise RuntimeError("the MCAP chunk pipeline is closed")

    def _write_oldest(self) -> None:
        """``__finalize_chunk``'s writes for the oldest chunk in flight, once its compression is done."""
        future, ended = self._pending[0]
        compressed, crc = future.result()  # an interrupt here leaves the chunk queued
        try:
            self._pending.popleft()
            self._write_chunk(ended, compressed, crc)
        except BaseException:
            self._broken = True
            raise

    def _write_chunk(self, ended: EndedChunk, compressed: bytes, crc: int) -> None:
        chunk = Chunk(
            compression="zstd",
            data=compressed,
            message_start_time=ended.message_start_time,
            message_end_time=ended.message_end_time,
            uncompressed_crc=crc,
            uncompressed_size=ended.uncompressed_size,
        )
        records = self._records
        self._flush()
        chunk_start_offset = self._stream.tell()
        chunk.write(records)
        chunk_index = ChunkIndex(
            message_start_time=chunk.message_start_time,
            message_end_time=chunk.message_end_time,
            chunk_start_offset=chunk_start_offset,
            chunk_length=records.count,
            message_index_offsets={},
            message_index_length=0,
            compression=chunk.compression,
            compressed_size=len(compressed),
            uncompressed_size=chunk.uncompressed_size,
        )
        self._flush()
        message_index_start_offset = self._stream.tell()
        if self._message_indexes:
            for cid, index in ended.message_indices.items():
                chunk_index.message_index_offsets[cid] = message_index_start_offset + records.count
                index.write(records)
        chunk_index.message_index_length = records.count
        self._flush()
        self._chunk_indices.append(PackedRecord.of(chunk_index))


class PackedRecord:
    """A summary record kept as its bytes until the writer's ``finish`` writes it: a ``ChunkIndex``
    object with its dict of message-index offsets is about 1.4 kB, its record about 170 bytes, and the
    writer holds one per chunk to the end (about 2.4 bytes per sample of a ``process`` run, 0.4 as
    bytes). ``write`` puts the very bytes ``ChunkIndex.write`` produced."""

    __slots__ = ("data",)

    def __init__(self, data: bytes) -> None:
        self.data = data

    @classmethod
    def of(cls, record: Any) -> PackedRecord:
        builder = RecordBuilder()
        record.write(builder)
        return cls(builder.end())

    def write(self, stream: RecordBuilder) -> None:
        stream.write(self.data)


__all__ = [
    "DEPTH",
    "WRITING_METHODS",
    "ZSTD_LEVEL",
    "ChunkPipeline",
    "EndedChunk",
    "PackedRecord",
    "compress_chunk",
]
