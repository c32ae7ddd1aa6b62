"""The ``mcap`` writer's chunk finalisation with the zstd compression on a background thread, the same bytes.

What it replaces: ``Writer.__finalize_chunk`` (``mcap`` 1.x), which for every full chunk (1 MiB of
records by default) compresses the records with ``zstandard.compress`` at its default level,
computes their CRC-32, and writes the Chunk record, one MessageIndex record per channel and the
bookkeeping (``ChunkIndex``, the chunk count), all on the calling thread. For ``testbench process``
on a long log that is about half of the MCAP stage (a million 1 kHz samples: 1,690 chunks, 3.6 s of
zstd and 0.6 s of CRC out of 9.7 s). zstd, the CRC-32 (``crc32``: ISA-L's, else ``zlib.crc32``)
and file writes release the GIL, and the VM has two cores, so :meth:`ChunkPipeline.finalize` does
what the library does in two halves:

1. at once, on the caller's thread: end the chunk builder as the library does (``ChunkBuilder.end``,
   the chunk count, then the builder's ``reset`` state with a fresh message-index dict) and hand the
   records to ONE worker thread (:class:`concurrent.futures.ThreadPoolExecutor`);
2. on the worker, strictly in chunk order: ``(zstandard.compress(records), crc32(records))`` --
   the library's own calls, through the ``zstandard`` module the library imported (the one
   compressor of :func:`compress_chunk` kept for every chunk: the same bytes, and 40 % less CPU than
   a new one per chunk on a thread) -- then the Chunk record, the MessageIndex records and the
   ``ChunkIndex`` packed as ``__finalize_chunk`` writes them and written to the stream (the
   data-section CRC updated as the writer's flush does: the offsets and the summary are the
   library's). The file writes and CRCs release the GIL too: the caller's thread only encodes. It
   waits for the oldest chunk when more than :data:`DEPTH` are in flight (memory stays bounded by a
   few chunks) and for all of them whenever anything else is to reach the stream: every public
   method of the writer that can write to it (``add_attachment``, ``add_message``,
   ``add_metadata``, ``finish``, ``flush``, ``register_channel``, ``register_schema``, ``start``) is
   wrapped on the writer instance to :meth:`drain` first (``finish`` and ``flush``, which end the
   chunk being built, end it through the pipeline first), so the stream is never written by both
   threads and the file is the one the library writes, byte for byte, whoever calls the writer --
   at the library's zstd level; ``McapRunWriter`` compresses at :data:`OUTPUT_ZSTD_LEVEL`.

Interrupts and errors: a ``KeyboardInterrupt`` while the caller waits for a chunk leaves that chunk
queued (the worker goes on): a later :meth:`drain` waits for it, and the file is the same. After any
error of the worker it writes nothing more (no later chunk may come before the failed one): an
error of the compression is re-raised by every later write; one while a chunk's records are being
written (an ``OSError`` of the disk) leaves the file inconsistent: the pipeline is then *broken*,
the error is raised once on the caller's thread and every later write raises ``RuntimeError``, so
the file can only be aborted (``McapRunWriter.abort`` deletes the temporary file, as it does for any
exception today) and never silently closed with a chunk missing. :meth:`close` stops the worker
after the chunk it is writing (called after ``finish`` by the wrapper, and by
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

import os
import stat
import struct
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
from mcap import writer as mcap_writer
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import CompressionType, IndexType, Writer
from numpy.typing import NDArray

try:  # CRC-32 by ISA-L: zlib.crc32's values, about 4x faster (pyproject.toml); both release the GIL
    from isal.isal_zlib import crc32
except ImportError:  # pragma: no cover (isal is a dependency; a platform without its wheel)
    from zlib import crc32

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


#: A Chunk record's head: opcode, record length, message start and end time, uncompressed size and
#: CRC, the compression's name (length-prefixed), the compressed data's length (``Chunk.write``).
_CHUNK_HEAD = struct.Struct("<BQQQQII4sQ")
_ZSTD = b"zstd"
_CHUNK_FIXED = _CHUNK_HEAD.size - 9  # the record's length less the data's
#: A MessageIndex record's head: opcode, record length, channel id, the pairs' byte length.
MESSAGE_INDEX_HEAD = struct.Struct("<BQHI")

#: The wrapped methods that end the chunk being built (the library's ``__finalize_chunk`` first).
ENDING_METHODS = ("finish", "flush")
#: Compressed bytes written between two early write-backs of the file (:meth:`ChunkPipeline._write_back`).
WRITE_BACK_BYTES = 64 << 20

#: ``zstandard.compress``'s default level, the one ``Writer.__finalize_chunk`` compresses at (and a
#: pipeline's default: the library's bytes).
ZSTD_LEVEL = 3
#: The level testbench's own files are compressed at (``McapRunWriter``): zstd's fastest positive
#: level. Measured on the chunks of a million-sample ``process`` output: 36 % less compression CPU
#: than level 3 for a 6 % larger file (docs/performance.md); the compression runs beside the
#: encoding on a two-core machine, so its time is the run's.
OUTPUT_ZSTD_LEVEL = 1
#: The level of ``testbench process``'s files (a recording from elsewhere: per sample the input, and
#: per estimator its attitude, state and ``Imu`` -- fixed records, mostly the same bytes). On 100
#: chunks of the million-row output: level 1 1.43 ns/B, ratio 0.181; level -1 1.16 ns/B, 0.186;
#: level -4 0.72 ns/B, 0.177 (smaller and twice as fast); level -8 0.72 ns/B, 0.224. On the paper
#: runs' files level -4 compresses worse (0.26 against 0.23), so it is used for ``process`` only.
PROCESS_ZSTD_LEVEL = -4


def compress_chunk(compressor: Any, records: bytes, crc: bool) -> tuple[bytes, int]:
    """What ``Writer.__finalize_chunk`` computes from a zstd chunk's records: the compressed data and
    the uncompressed CRC-32 (0 without CRCs). Runs on the worker thread.

    ``compressor`` is one ``zstandard.ZstdCompressor(level=...)`` kept for the worker's chunks.
    ``zstandard.compress(data)`` is ``ZstdCompressor(level=3).compress(data)`` with a new compressor
    per call, and each zstd frame is compressed independently of the compressor's earlier frames,
    so at :data:`ZSTD_LEVEL` the bytes are the library's (tested on every chunk of whole files). A
    new compressor per call on a thread other than the main one cost 75 % more CPU (200 chunks of
    the 1 M-sample file: 0.79 s against 0.46 s; glibc gives the thread its own malloc arena, and
    zstd's context, several MB, is allocated and freed in it for every chunk) and 160 MB of peak
    RSS; one kept compressor on the worker costs 0.50 s.
    """
    return compressor.compress(records), crc32(records) if crc else 0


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
    level : int
        The zstd level (:data:`ZSTD_LEVEL`: the library's bytes).
    """

    def __init__(self, writer: Writer, depth: int = DEPTH, level: int = ZSTD_LEVEL) -> None:
        if depth < 1:
            raise ValueError(f"ChunkPipeline: depth must be at least 1, not {depth}")
        self.writer = writer
        self.depth = depth
        self.level = level
        self._pending: deque[tuple[Future[tuple[bytes, int]], EndedChunk]] = deque()
        self._pool: ThreadPoolExecutor | None = None
        self._broken = False
        self._halted = False  # the worker stopped at a failed chunk
        self._failure: BaseException | None = None  # what broke the file, not yet reported
        self._syncer: ThreadPoolExecutor | None = None  # the early write-back (_write_back)
        self._syncing: Future[None] | None = None
        self._unsynced = 0
        self._closed = False
        try:
            self._library_finalize: Callable[[], None] = writer._Writer__finalize_chunk  # type: ignore[attr-defined]
            self._builder: Any = writer._Writer__chunk_builder  # type: ignore[attr-defined]
            self._stats: Any = writer._Writer__statistics  # type: ignore[attr-defined]
            self._records: Any = writer._Writer__record_builder  # type: ignore[attr-defined]
            self._flush: Callable[[], None] = writer._Writer__flush  # type: ignore[attr-defined]
            self._stream: Any = writer._Writer__stream  # type: ignore[attr-defined]
            self._fd = _file_descriptor(self._stream)
            self._chunk_indices: list[Any] = writer._Writer__chunk_indices  # type: ignore[attr-defined]
            self._message_indexes = bool(writer._Writer__index_types & IndexType.MESSAGE)  # type: ignore[attr-defined]
            self._crc = bool(writer._Writer__enable_crcs)  # type: ignore[attr-defined]
            self._data_crc = bool(writer._Writer__enable_data_crcs)  # type: ignore[attr-defined]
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
            if name in ENDING_METHODS:  # the chunk being built ends here too, at this pipeline's level
                self.finalize()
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
            self._compressor = mcap_writer.zstandard.ZstdCompressor(level=self.level)
        task = self._pool.submit(self._compress_and_write, records, ended)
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
        syncer, self._syncer = self._syncer, None
        if syncer is not None:  # its write-back only moves bytes to the disk sooner: errors ignored
            syncer.shutdown(wait=True)

    def _check(self) -> None:
        if self._broken:
            failure, self._failure = self._failure, None
            if failure is not None:  # the worker's own error, reported once, then:
                raise failure
            raise RuntimeError("the MCAP writer was interrupted inside a chunk: the file must be aborted")
        if self._closed:
            raise RuntimeError("the MCAP chunk pipeline is closed")

    def _write_oldest(self) -> None:
        """Wait until the oldest chunk in flight is compressed and written (by the worker)."""
        future, _ = self._pending[0]
        try:
            future.result()  # an interrupt or an error here leaves the chunk queued
        except BaseException:
            if self._broken and future.done():
                self._failure = None  # reported: every later write refuses (_check)
            raise
        self._pending.popleft()

    def _compress_and_write(self, records: bytes, ended: EndedChunk) -> None:
        """The worker's task for one chunk, the chunks in order: compress, then write its records.

        After any failure the worker writes nothing more (a later chunk before this one would
        corrupt the file): an error of the compression stays the chunk's (re-raised by every
        :meth:`drain`), one while writing leaves the file inconsistent (*broken*: it can only be
        aborted)."""
        if self._halted:
            raise RuntimeError("an earlier MCAP chunk failed: nothing more is written")
        try:
            compressed, crc = compress_chunk(self._compressor, records, self._crc)
        except BaseException:
            self._halted = True
            raise
        try:
            self._write_chunk(ended, compressed, crc)
        except BaseException as failure:
            self._failure = failure
            self._halted = self._broken = True
            raise

    def _write_chunk(self, ended: EndedChunk, compressed: bytes, crc: int) -> None:
        """``__finalize_chunk``'s records for one chunk, packed here rather than through ``Chunk``,
        ``MessageIndex`` and ``ChunkIndex`` objects and the record builder (their ``write`` methods'
        bytes, tests/test_chunk_pipeline.py): the Chunk record, one MessageIndex record per channel
        (in the order the chunk first saw them), and the ``ChunkIndex`` kept as its bytes
        (:class:`PackedRecord`) for the summary; each piece goes to the stream as the writer's flush
        sends it (the data-section CRC updated with it)."""
        self._flush()  # whatever the record builder holds goes first
        chunk_start_offset = self._stream.tell()
        head = _CHUNK_HEAD.pack(
            Opcode.CHUNK,
            _CHUNK_FIXED + len(compressed),
            ended.message_start_time,
            ended.message_end_time,
            ended.uncompressed_size,
            crc,
            len(_ZSTD),
            _ZSTD,
            len(compressed),
        )
        self._put(head)
        self._put(compressed)
        self._write_back(len(compressed))
        chunk_length = len(head) + len(compressed)
        offsets: list[tuple[int, int]] = []
        length = 0
        if self._message_indexes:
            message_index_start_offset = chunk_start_offset + chunk_length
            parts: list[bytes] = []
            for cid, index in ended.message_indices.items():
                offsets.append((cid, message_index_start_offset + length))
                pairs = message_index_pairs(index)
                parts.append(
                    MESSAGE_INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, 6 + pairs.nbytes, cid, pairs.nbytes)
                )
                parts.append(pairs.tobytes())
                length += 15 + pairs.nbytes
            self._put(b"".join(parts))
        record = chunk_index_record(ended, chunk_start_offset, chunk_length, offsets, length, len(compressed))
        self._chunk_indices.append(PackedRecord(record))

    def _write_back(self, size: int) -> None:
        """Start the file's write-back every :data:`WRITE_BACK_BYTES` (``os.fdatasync`` of what the
        stream has flushed, on a third thread: it waits for the disk, not the CPU), so that the
        output's final ``fsync`` (``commit_temp``) has little left to write. Streams without a file
        descriptor (``BytesIO``) are skipped. The bytes are unchanged; only when they reach the disk."""
        self._unsynced += size
        if self._unsynced < WRITE_BACK_BYTES or self._fd is None:
            return
        self._unsynced = 0
        if self._syncing is not None and not self._syncing.done():
            return  # the last one is still writing: the next chunk tries again
        if self._syncer is None:
            self._syncer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="mcap-sync")
        self._syncing = self._syncer.submit(os.fdatasync, self._fd)

    def _put(self, data: bytes) -> None:
        """The writer's ``__flush`` of ``data``: the data-section CRC, then the stream."""
        if self._data_crc:
            w: Any = self.writer
            w._Writer__data_section_crc = crc32(data, w._Writer__data_section_crc)
        self._stream.write(data)


def _file_descriptor(stream: Any) -> int | None:
    """The OS file descriptor under ``stream`` (a regular file), or None."""
    try:
        fd = stream.fileno()
        return fd if stat.S_ISREG(os.fstat(fd).st_mode) else None
    except (AttributeError, OSError, ValueError):
        return None


def chunk_index_record(
    ended: EndedChunk,
    chunk_start_offset: int,
    chunk_length: int,
    offsets: list[tuple[int, int]],
    message_index_length: int,
    compressed_size: int,
) -> bytes:
    """The ChunkIndex record ``ChunkIndex.write`` writes for a zstd chunk (``offsets``: each
    channel's MessageIndex record offset, in order)."""
    body = struct.pack(
        f"<QQQQI{'HQ' * len(offsets)}QI{len(_ZSTD)}sQQ",
        ended.message_start_time,
        ended.message_end_time,
        chunk_start_offset,
        chunk_length,
        10 * len(offsets),
        *(v for pair in offsets for v in pair),
        message_index_length,
        len(_ZSTD),
        _ZSTD,
        compressed_size,
        ended.uncompressed_size,
    )
    return struct.pack("<BQ", Opcode.CHUNK_INDEX, len(body)) + body


def message_index_pairs(index: MessageIndex) -> NDArray[np.uint64]:
    """The ``(log_time, offset)`` pairs of a chunk's message index, in order, as little-endian
    uint64: the library's ``MessageIndex`` (tuples in ``records``) or one whose pairs are arrays
    (``message_adder``'s: ``blocks``, then ``records``)."""
    parts = [np.asarray(b, dtype="<u8").reshape(-1, 2) for b in getattr(index, "blocks", ())]
    if index.records:
        parts.append(np.array(index.records, dtype="<u8").reshape(-1, 2))
    return np.concatenate(parts) if parts else np.empty((0, 2), dtype="<u8")


class PackedRecord:
    """A summary record kept as its bytes until the writer's ``finish`` writes it: a ``ChunkIndex``
    object with its dict of message-index offsets is about 1.4 kB, its record about 170 bytes, and the
    writer holds one per chunk to the end (about 2.4 bytes per sample of a ``process`` run, 0.4 as
    bytes). ``write`` puts the very bytes ``ChunkIndex.write`` produced."""

    __slots__ = ("data",)

    def __init__(self, data: bytes) -> None:
        self.data = data

    def write(self, stream: RecordBuilder) -> None:
        stream.write(self.data)


__all__ = [
    "DEPTH",
    "MESSAGE_INDEX_HEAD",
    "ENDING_METHODS",
    "WRITING_METHODS",
    "WRITE_BACK_BYTES",
    "OUTPUT_ZSTD_LEVEL",
    "PROCESS_ZSTD_LEVEL",
    "ZSTD_LEVEL",
    "ChunkPipeline",
    "EndedChunk",
    "PackedRecord",
    "chunk_index_record",
    "compress_chunk",
    "message_index_pairs",
]
