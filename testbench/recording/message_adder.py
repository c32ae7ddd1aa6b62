"""Messages into an ``mcap`` ``Writer`` at a fraction of ``Writer.add_message``'s cost, the same bytes.

A paper run writes about 27 messages per IMU sample (230,000 per 430 s experiment); the ``mcap``
writer spends about 6 us of Python on each (a ``Message`` dataclass, five ``struct.pack`` calls, a
seek back to patch the record length, statistics and chunk index updates), which made MCAP writing
the largest single stage of ``make reproduce``. :class:`MessageAdder` does exactly what
``Writer.add_message`` does for a chunked writer -- the same statistics, the same chunk-builder
state (start and end times, the per-channel message index, the message count), the same record
bytes (opcode 0x05, length, channel id, sequence 0, log time, publish time, data) and the same
chunk boundaries (the chunk is finalised as soon as its uncompressed size exceeds the chunk size:
by :class:`~testbench.recording.chunk_pipeline.ChunkPipeline`, the writer's own ``__finalize_chunk``
with the zstd compression on a worker thread, same bytes; ``pipeline=False``: the writer's method).

Three ways in: :meth:`MessageAdder.add` (one message: one ``struct.pack`` and two buffer writes),
:meth:`MessageAdder.add_rows` (samples of fixed-size messages, one per column: what one
``McapRunWriter.write_run`` call writes between two ``/scene`` messages; each sample's records
built as a row of one numpy uint8 array, no bytes object per message) and
:meth:`MessageAdder.add_block` (any sequence of messages: the record headers packed by numpy in one
structured array, the records joined with ``b"".join``). Both block paths find the chunk boundaries
from the cumulative record sizes, write one buffer per chunk segment and update the statistics and
message indexes per segment from arrays. Each chunk's message index is packed in one call (from the
arrays of the blocks and the pairs of single adds, in message order).

It reaches into the writer's private state (``mcap`` 1.x: ``_Writer__statistics``,
``_Writer__chunk_builder``, ``_Writer__chunk_size``, ``_Writer__finalize_chunk``). Where any of it
is missing (another ``mcap`` version, an unchunked writer) it falls back to ``Writer.add_message``.
tests/test_message_adder.py checks that a file written through it is byte-identical to one written
with ``add_message``, on the installed ``mcap``.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import Any

import numpy as np
from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import Writer
from numpy.typing import ArrayLike, NDArray

from testbench.recording.chunk_pipeline import DEPTH, ZSTD_LEVEL, ChunkPipeline, message_index_pairs
from testbench.recording.ros2_cdr import split_bytes

#: Opcode, record length, channel id, sequence, log time, publish time (MCAP Message record).
_HEAD = struct.Struct("<BQHIQQ")
#: The same header as a packed (unaligned, 31-byte) numpy record.
_HEAD_DTYPE = np.dtype(
    [
        ("opcode", "u1"),
        ("length", "<u8"),
        ("channel", "<u2"),
        ("sequence", "<u4"),
        ("log", "<u8"),
        ("pub", "<u8"),
    ]
)
_MESSAGE_OPCODE = 0x05
#: Messages per pass of :meth:`MessageAdder.add_block`: bounds its temporaries (headers, the joined
#: records: a few MB) whatever the caller passes (a whole long recording in one call).
_PASS = 1 << 16
_FIXED = 22  # bytes of the fixed fields after the record length
assert _HEAD_DTYPE.itemsize == _HEAD.size == 31


class _PackedMessageIndex(MessageIndex):
    """A ``MessageIndex`` whose ``write`` packs its ``(log_time, offset)`` pairs in one call (the
    library writes them with two ``struct.pack`` calls each): the same record bytes.

    The pairs are ``blocks`` (``(k, 2)`` uint64 arrays from :meth:`MessageAdder.add_block`), then
    ``records`` (tuples from :meth:`MessageAdder.add`); :meth:`extend` moves the pending tuples into
    a block first, so the order is the order of the messages.
    """

    def __init__(self, channel_id: int) -> None:
        super().__init__(channel_id=channel_id, records=[])
        self.blocks: list[NDArray[np.uint64]] = []

    def extend(self, pairs: NDArray[np.uint64]) -> None:
        """Append ``(k, 2)`` pairs after every pair so far."""
        if self.records:
            self.blocks.append(np.array(self.records, dtype=np.uint64).reshape(-1, 2))
            self.records = []
        self.blocks.append(pairs)

    def write(self, stream: Any) -> None:
        flat = message_index_pairs(self)
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        stream.write4(flat.nbytes)
        stream.write(flat.tobytes())
        stream.finish_record()


def _first_seen(cids: NDArray[np.int64]) -> tuple[list[int], list[NDArray[np.intp]]]:
    """The distinct channel ids of ``cids`` in the order of their first occurrence, and for each the
    positions of its messages (in order)."""
    order = np.argsort(cids.astype(np.uint16), kind="stable")  # channel ids are uint16: a radix sort
    grouped = cids[order]
    starts = np.flatnonzero(np.diff(grouped)) + 1
    groups = np.split(order, starts)
    seen = np.argsort([group[0] for group in groups], kind="stable")  # by first occurrence
    ids = grouped[np.concatenate([[0], starts])]
    return ids[seen].tolist(), [groups[k] for k in seen.tolist()]


Groups = tuple[list[int], list[Any]]  # channel ids in first-seen order, and their positions


def _periodic(ids: list[int], start: int, m: int) -> Groups:
    """:func:`_first_seen` of ``m`` messages whose channels cycle through the distinct ``ids``, the
    first message being number ``start`` of the cycle: the positions as slices, no sort."""
    p = len(ids)
    heads = range(min(p, m))
    return [ids[(start + j) % p] for j in heads], [slice(j, m, p) for j in heads]


class MessageAdder:
    """``add(channel_id, time_ns, data)`` = ``writer.add_message(channel_id, log_time=time_ns,
    data=data, publish_time=time_ns)``, byte for byte; :meth:`add_block` = ``add`` for each message
    of a sequence.

    Parameters
    ----------
    writer : mcap.writer.Writer
        The writer (chunked; else every message goes through ``add_message``).
    pipeline : bool
        Finalise full chunks through a :class:`~testbench.recording.chunk_pipeline.ChunkPipeline`
        (compression on a worker thread; the writer's writing methods then drain it first). Call
        :meth:`close` when the file is abandoned without ``finish`` (``finish`` stops the worker).
    level : int
        The pipeline's zstd level (the library's by default: its bytes); without a pipeline the
        library compresses at its own.
    depth : int
        The pipeline's chunks in flight at most (:data:`~testbench.recording.chunk_pipeline.DEPTH`).
    """

    def __init__(
        self, writer: Writer, *, pipeline: bool = True, level: int = ZSTD_LEVEL, depth: int = DEPTH
    ) -> None:
        self.writer = writer
        self.pipeline: ChunkPipeline | None = None
        try:
            self._stats = writer._Writer__statistics  # type: ignore[attr-defined]
            self._chunk = writer._Writer__chunk_builder  # type: ignore[attr-defined]
            self._chunk_size = int(writer._Writer__chunk_size)  # type: ignore[attr-defined]
            self._finalize = writer._Writer__finalize_chunk  # type: ignore[attr-defined]
            self.fast = self._chunk is not None and hasattr(self._chunk.record_writer, "_buffer")
        except AttributeError:
            self.fast = False
        if self.fast and pipeline:
            self.pipeline = ChunkPipeline(writer, depth=depth, level=level)
            self._finalize = self.pipeline.finalize

    def close(self) -> None:
        """Stop the compression worker, dropping chunks in flight (the file is being abandoned)."""
        if self.pipeline is not None:
            self.pipeline.close()

    def add(self, channel_id: int, time_ns: int, data: bytes) -> None:
        """Add one message with log and publish time ``time_ns``."""
        if not self.fast:
            self.writer.add_message(channel_id, log_time=time_ns, data=data, publish_time=time_ns)
            return
        stats = self._stats
        if stats.message_count == 0:
            stats.message_start_time = time_ns
        else:
            stats.message_start_time = min(time_ns, stats.message_start_time)
        stats.message_end_time = max(time_ns, stats.message_end_time)
        stats.channel_message_counts[channel_id] += 1
        stats.message_count += 1
        chunk: Any = self._chunk
        if chunk.num_messages == 0:
            chunk.message_start_time = time_ns
        else:
            chunk.message_start_time = min(chunk.message_start_time, time_ns)
        chunk.message_end_time = max(chunk.message_end_time, time_ns)
        index = chunk.message_indices.get(channel_id)
        if index is None:
            index = chunk.message_indices[channel_id] = _PackedMessageIndex(channel_id)
        buf = chunk.record_writer._buffer  # replaced by a new one whenever a chunk ends
        offset = buf.tell()
        index.records.append((time_ns, offset))
        chunk.num_messages += 1
        buf.write(_HEAD.pack(_MESSAGE_OPCODE, _FIXED + len(data), channel_id, 0, time_ns, time_ns))
        buf.write(data)
        if buf.tell() > self._chunk_size:
            self._finalize()

    def add_block(self, channel_ids: ArrayLike, times_ns: ArrayLike, datas: Sequence[bytes]) -> None:
        """Add messages ``k = 0, 1, ...``: ``datas[k]`` on ``channel_ids[k]`` at log and publish time
        ``times_ns[k]``, in this order; the bytes and state of :meth:`add` called for each.

        Raises
        ------
        ValueError
            If the three sequences differ in length or are not one-dimensional, a channel id is not
            a uint16 or a time is negative (where ``add_message`` raises ``struct.error``).
        """
        cids = np.asarray(channel_ids, dtype=np.int64)
        times = np.asarray(times_ns, dtype=np.int64)
        n = len(datas)
        if cids.shape != (n,) or times.shape != (n,):
            raise ValueError(f"add_block: {cids.shape} channel ids and {times.shape} times for {n} messages")
        if n == 0:
            return
        if cids.min() < 0 or cids.max() > 0xFFFF or times.min() < 0:
            raise ValueError("add_block: channel ids must be uint16 and times non-negative")
        if not self.fast:
            for cid, t, data in zip(cids.tolist(), times.tolist(), datas, strict=True):
                self.writer.add_message(cid, log_time=t, data=data, publish_time=t)
            return
        for start in range(0, n, _PASS):  # consecutive passes give the same bytes and state
            stop = min(start + _PASS, n)
            self._add_pass(cids[start:stop], times[start:stop], datas[start:stop])

    def _add_pass(self, cids: NDArray[np.int64], times: NDArray[np.int64], datas: Sequence[bytes]) -> None:
        """:meth:`add_block` on the fast path, for at most :data:`_PASS` messages."""
        n = len(datas)
        sizes = np.fromiter(map(len, datas), dtype=np.int64, count=n) + _HEAD.size
        head = np.empty(n, dtype=_HEAD_DTYPE)
        head["opcode"] = _MESSAGE_OPCODE
        head["length"] = sizes - (_HEAD.size - _FIXED)
        head["channel"] = cids
        head["sequence"] = 0
        head["log"] = times
        head["pub"] = times
        packed = head.tobytes()
        step = _HEAD.size
        parts: list[bytes] = [b""] * (2 * n)
        parts[0::2] = split_bytes(packed, step)
        parts[1::2] = datas
        self._add_records(cids, times, sizes, memoryview(b"".join(parts)))

    def add_rows(
        self, channel_ids: ArrayLike, times_ns: ArrayLike, columns: Sequence[NDArray[np.uint8]]
    ) -> None:
        """Add ``n`` samples of one message per column: sample ``i``'s messages are ``columns[s][i]``
        (the rows of an ``(n, size_s)`` uint8 array, e.g. :meth:`Layout.encode_rows
        <testbench.recording.ros2_cdr.Layout.encode_rows>`) on ``channel_ids[s]``, in column order,
        all at log and publish time ``times_ns[i]``: :meth:`add_block` of those messages, the same
        bytes and state.

        Every message of a column has the same size, so the records of a sample (31-byte header and
        data per column) have the same layout: they are built for the whole pass as the rows of one
        uint8 array (headers and data copied in column by column), with no bytes object per
        message; the chunk boundaries and index offsets follow from the fixed record sizes, as
        :meth:`add_block` finds them from the cumulative ones.

        Raises
        ------
        ValueError
            If the columns are not ``(n, size)`` uint8 arrays for ``n`` times, or the ids and times
            are out of range (as :meth:`add_block`).
        """
        ids = np.asarray(channel_ids, dtype=np.int64)
        times = np.asarray(times_ns, dtype=np.int64)
        n = len(times)
        if ids.shape != (len(columns),) or times.ndim != 1:
            raise ValueError(
                f"add_rows: {ids.shape} channel ids and {times.shape} times for {len(columns)} columns"
            )
        for col in columns:
            if col.dtype != np.uint8 or col.ndim != 2 or len(col) != n:
                raise ValueError(f"add_rows: a column of {col.shape} {col.dtype} for {n} times")
        if n == 0 or not len(columns):
            return
        if ids.min() < 0 or ids.max() > 0xFFFF or times.min() < 0:
            raise ValueError("add_rows: channel ids must be uint16 and times non-negative")
        if not self.fast:
            for i, t in enumerate(times.tolist()):
                for cid, col in zip(ids.tolist(), columns, strict=True):
                    self.writer.add_message(cid, log_time=t, data=col[i].tobytes(), publish_time=t)
            return
        width = len(columns)
        step = max(1, _PASS // width)
        for start in range(0, n, step):  # consecutive passes give the same bytes and state
            stop = min(start + step, n)
            self._add_rows_pass(ids, times[start:stop], [col[start:stop] for col in columns])

    def _add_rows_pass(
        self, ids: NDArray[np.int64], times: NDArray[np.int64], columns: list[NDArray[np.uint8]]
    ) -> None:
        """:meth:`add_rows` on the fast path, for one pass of samples."""
        n, width = len(times), len(columns)
        record = np.array([_HEAD.size + col.shape[1] for col in columns], dtype=np.int64)
        at = np.concatenate([[0], np.cumsum(record)[:-1]])  # each column's record in a sample's
        head = np.empty((n, width), dtype=_HEAD_DTYPE)
        head["opcode"] = _MESSAGE_OPCODE
        head["length"] = record - (_HEAD.size - _FIXED)
        head["channel"] = ids
        head["sequence"] = 0
        head["log"] = times[:, None]
        head["pub"] = times[:, None]
        heads = head.view(np.uint8).reshape(n, width * _HEAD.size)
        rows = np.empty((n, int(record.sum())), dtype=np.uint8)
        for s, col in enumerate(columns):
            a = int(at[s])
            rows[:, a : a + _HEAD.size] = heads[:, s * _HEAD.size : (s + 1) * _HEAD.size]
            rows[:, a + _HEAD.size : a + int(record[s])] = col
        self._add_sample_rows(ids, times, record, rows)

    def add_samples(self, records: SampleRecords, times_ns: ArrayLike, rows: NDArray[np.uint8]) -> None:
        """Add the samples ``rows`` (:meth:`SampleRecords.encode`'s rows, or a slice of them) at log
        and publish times ``times_ns`` (the times their headers carry): :meth:`add_rows` of the same
        messages, the same bytes and state.

        Raises
        ------
        ValueError
            If the rows are not ``(n, records.size)`` uint8 for ``n`` times, or a time is negative.
        """
        times = np.asarray(times_ns, dtype=np.int64)
        n = len(times)
        if times.ndim != 1 or rows.dtype != np.uint8 or rows.shape != (n, records.size):
            raise ValueError(f"add_samples: rows of {rows.shape} {rows.dtype} for {times.shape} times")
        if n == 0:
            return
        if times.min() < 0:
            raise ValueError("add_samples: times must be non-negative")
        if not self.fast:
            ends = np.cumsum(records.record).tolist()
            for i, t in enumerate(times.tolist()):
                for cid, a, b in zip(records.ids.tolist(), [0, *ends[:-1]], ends, strict=True):
                    data = rows[i, a + _HEAD.size : b].tobytes()
                    self.writer.add_message(cid, log_time=t, data=data, publish_time=t)
            return
        step = max(1, _PASS // len(records.ids))
        for start in range(0, n, step):  # consecutive passes give the same bytes and state
            stop = min(start + step, n)
            self._add_sample_rows(records.ids, times[start:stop], records.record, rows[start:stop])

    def _add_sample_rows(
        self,
        ids: NDArray[np.int64],
        times: NDArray[np.int64],
        record: NDArray[np.int64],
        rows: NDArray[np.uint8],
    ) -> None:
        """Samples whose records (on channels ``ids``, ``record`` bytes each) are the rows ``rows``."""
        n, width = len(times), len(ids)
        cycle = ids.tolist() if len(set(ids.tolist())) == width else None
        self._add_records(
            np.tile(ids, n), np.repeat(times, width), np.tile(record, n), memoryview(rows).cast("B"), cycle
        )

    def _add_records(
        self,
        cids: NDArray[np.int64],
        times: NDArray[np.int64],
        sizes: NDArray[np.int64],
        records: memoryview,
        cycle: list[int] | None = None,
    ) -> None:
        """The messages whose records (header and data, ``sizes[k]`` bytes each) are ``records``,
        one after the other: the statistics, the chunk segments and their indexes, the chunk ends.
        ``cycle``: the messages' channels are these distinct ids over and over (:func:`_periodic`);
        None: any."""
        n = len(cids)
        ends = np.cumsum(sizes)  # end of message k's record in ``records``

        def groups(first: int, stop: int) -> Groups:
            return _periodic(cycle, first, stop - first) if cycle else _first_seen(cids[first:stop])

        self._count(times, groups(0, n))
        chunk: Any = self._chunk
        first = 0
        while first < n:
            buf = chunk.record_writer._buffer  # replaced by a new one whenever a chunk ends
            base = buf.tell()
            done = int(ends[first - 1]) if first else 0
            # add_message finalises after the first message that takes the buffer past the chunk size
            # (max: a buffer already past it, schema and channel records only, ends at the first message)
            last = max(first, int(np.searchsorted(ends, self._chunk_size - base + done, side="right")))
            stop = min(last + 1, n)
            offsets = ends[first:stop] - sizes[first:stop] + (base - done)
            self._index(chunk, times[first:stop], offsets, groups(first, stop))
            buf.write(records[done : int(ends[stop - 1])])
            if last < n:
                self._finalize()
            first = stop

    def _count(self, times: NDArray[np.int64], groups: Groups) -> None:
        """The writer's statistics after ``add_message`` of each message (channel counts inserted in
        the order the channels first occur; ``groups``: each channel's positions in ``times``)."""
        stats = self._stats
        lo, hi = int(times.min()), int(times.max())
        stats.message_start_time = lo if stats.message_count == 0 else min(lo, stats.message_start_time)
        stats.message_end_time = max(hi, stats.message_end_time)
        counts = stats.channel_message_counts
        everything = range(len(times))
        for cid, where in zip(*groups, strict=True):
            counts[cid] += len(everything[where]) if isinstance(where, slice) else len(where)
        stats.message_count += len(times)

    @staticmethod
    def _index(chunk: Any, times: NDArray[np.int64], offsets: NDArray[np.int64], groups: Groups) -> None:
        """The chunk builder's state after ``add_message`` of each message of one chunk segment
        (``groups``: each channel's positions in the segment)."""
        lo, hi = int(times.min()), int(times.max())
        chunk.message_start_time = lo if chunk.num_messages == 0 else min(chunk.message_start_time, lo)
        chunk.message_end_time = max(chunk.message_end_time, hi)
        pairs = np.stack([times, offsets], axis=1).astype(np.uint64)
        indices = chunk.message_indices
        for cid, where in zip(*groups, strict=True):
            index = indices.get(cid)
            if index is None:
                index = indices[cid] = _PackedMessageIndex(cid)
            if isinstance(index, _PackedMessageIndex):
                index.extend(pairs[where])
            else:  # the library's own (a message added with Writer.add_message)
                index.records.extend(tuple(pair) for pair in pairs[where].tolist())
        chunk.num_messages += len(times)


class SampleRecords:
    """The MCAP Message records of one sample of several fixed-layout channels, side by side: one
    numpy structured dtype whose fields are each record's log and publish time and each channel's
    numeric leaves (:class:`~testbench.recording.ros2_cdr.Layout`), over a template of the records
    with every number zero (opcode, length, channel id and sequence 0 already in place).

    :meth:`encode` fills a block of samples straight from the channels' values
    (:class:`~testbench.recording.ros2_cdr.Unencoded`): no per-channel array, no header array, no
    copy into the rows -- what :meth:`MessageAdder.add_rows` builds from encoded columns, the same
    bytes (tests/test_message_adder.py).

    Parameters
    ----------
    ids : sequence of int
        The channel id of each column (uint16).
    layouts : sequence of Layout
        The layout of each column's messages.
    """

    def __init__(self, ids: Sequence[int], layouts: Sequence[Any]) -> None:
        if len(ids) != len(layouts) or not len(ids):
            raise ValueError(f"SampleRecords: {len(ids)} channel ids for {len(layouts)} layouts")
        self.ids = np.asarray(ids, dtype=np.int64)
        if self.ids.min() < 0 or self.ids.max() > 0xFFFF:
            raise ValueError("SampleRecords: channel ids must be uint16")
        self.layouts = tuple(layouts)
        names: list[str] = []
        formats: list[Any] = []
        offsets: list[int] = []
        template = bytearray()
        for s, (cid, layout) in enumerate(zip(self.ids.tolist(), self.layouts, strict=True)):
            base = len(template)
            template += _HEAD.pack(_MESSAGE_OPCODE, _FIXED + layout.size, cid, 0, 0, 0)
            for key in ("log", "pub"):
                names.append(f"{s}|@{key}")
                formats.append(_HEAD_DTYPE.fields[key][0])
                offsets.append(base + _HEAD_DTYPE.fields[key][1])
            for name in layout.dtype.names:
                fdt, off = layout.dtype.fields[name][:2]
                names.append(f"{s}|{name}")
                formats.append(fdt)
                offsets.append(base + _HEAD.size + off)
            template += layout.template
        self.record = np.array([_HEAD.size + layout.size for layout in self.layouts], dtype=np.int64)
        self.size = len(template)
        self.dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": self.size})
        self._template = np.frombuffer(bytes(template), dtype=np.uint8)
        self._run_cache: dict[
            tuple[int, tuple[str, ...]], list[tuple[int, np.dtype[Any], tuple[str, ...]]]
        ] = {}

    def encode(self, times_ns: NDArray[np.int64], columns: Sequence[Any]) -> NDArray[np.uint8]:
        """The records of ``n`` samples as the rows of one ``(n, size)`` uint8 array: column ``s``'s
        messages are ``columns[s]`` (:class:`~testbench.recording.ros2_cdr.Unencoded`, of
        ``layouts[s]``), every record at log and publish time ``times_ns[i]``.

        Raises
        ------
        ValueError
            If a column has another layout or length.
        KeyError
            A value that is not a numeric leaf of its layout.
        """
        n = len(times_ns)
        template = self._template.copy()
        head = template.view(self.dtype)
        arrays = []
        for s, col in enumerate(columns):
            if col.layout is not self.layouts[s] or col.n != n:
                raise ValueError(f"SampleRecords.encode: column {s} is not {n} messages of its layout")
            scalars = {p: v for p, v in col.values.items() if np.ndim(v) == 0}
            col.layout.fill(head, scalars, f"{s}|")  # a value the same in every row: once, in the template
            arrays.append({p: v for p, v in col.values.items() if p not in scalars})
        rows = np.empty((n, self.size), dtype=np.uint8)
        rows[:] = template
        block = rows.view(self.dtype).reshape(n)
        for s, (col, values) in enumerate(zip(columns, arrays, strict=True)):
            block[f"{s}|@log"] = times_ns
            block[f"{s}|@pub"] = times_ns
            single = {p: v for p, v in values.items() if not self._run_of(col.layout, p, v, n)}
            for offset, dt, paths in self._runs(s, tuple(p for p in values if p not in single)):
                if len(paths) == 1:
                    block[f"{s}|{paths[0]}"] = values[paths[0]]
                    continue
                # adjacent leaves of one dtype: stacked (a small buffer), then one copy per row
                width = len(paths) * dt.itemsize
                rows[:, offset : offset + width].view(dt)[...] = np.stack([values[p] for p in paths], axis=1)
            col.layout.fill(block, single, f"{s}|")
        return rows

    @staticmethod
    def _run_of(layout: Any, path: str, value: Any, n: int) -> bool:
        """Whether leaf ``path`` (of ``layout``) can be copied with its neighbours: a leaf of the
        layout given as a length-``n`` array of its own dtype. Others -- an array to broadcast or of
        another dtype, cast as NumPy's assignment casts, and a path that is not a leaf of the layout
        (the record's own ``@log``/``@pub`` included), which ``fill`` refuses -- go one by one."""
        field = layout.dtype.fields.get(path)
        return (
            field is not None
            and isinstance(value, np.ndarray)
            and value.shape == (n,)
            and value.dtype == field[0]
        )

    def _runs(self, s: int, paths: tuple[str, ...]) -> list[tuple[int, np.dtype[Any], tuple[str, ...]]]:
        """Leaves ``paths`` of column ``s`` as runs of adjacent fields of one dtype: (byte offset in
        the row, dtype, paths in order); cached per column and set of paths."""
        key = (s, paths)
        runs = self._run_cache.get(key)
        if runs is None:
            fields = sorted(
                (self.dtype.fields[f"{s}|{p}"][1], self.dtype.fields[f"{s}|{p}"][0], p) for p in paths
            )
            runs = []
            for offset, dt, p in fields:
                last = runs[-1] if runs else None
                if last is not None and last[1] == dt and last[0] + len(last[2]) * dt.itemsize == offset:
                    runs[-1] = (last[0], dt, (*last[2], p))
                else:
                    runs.append((offset, dt, (p,)))
            self._run_cache[key] = runs
        return runs


__all__ = ["MessageAdder", "SampleRecords"]
