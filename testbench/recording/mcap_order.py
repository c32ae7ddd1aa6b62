"""Whether an MCAP file's messages of some channels are already in log-time order in the file.

``mcap``'s ``SeekingReader.iter_messages`` (the bag reader of ``testbench process``) yields messages
in log-time order by default: a heap of the chunks and of every message of each chunk read, keyed
by (log time, chunk offset, position in the chunk) -- about 13 us a message, the largest single
cost of reading a ROS 2 MCAP bag. With ``log_time_order=False`` it yields them in the file's order
(the summary's chunks in turn, each chunk's records in turn), faster. The two orders are the
same sequence exactly when, in the file's order, the messages of the channels read never go back
in log time (a sequence already sorted by time, ties in file order, is the heap's order), and the
heap expands each chunk before any of its messages is due (each chunk's ``message_start_time`` at
or before its messages'). A bag recorded live is written that way. But ``log_time_order=False``
expands every chunk before it yields anything (its queue is first in, first out: the whole file in
memory), so :func:`file_order_messages` reads the file's order itself, a chunk at a time.

:func:`in_log_time_order` decides it from the chunk indexes of the summary and the MessageIndex
records after each chunk (16 bytes a message, read with numpy; the chunks are not decompressed),
for the channels read. A file without message indexes, with chunks not in file order in its
summary, or with any message of the channels out of order gives False: the heap is used. The
reader that then iterates in the file's order (:func:`testbench.recording.ingest_ros.open_bag`)
still checks each message's log time against the one before, so a message index that disagrees
with its chunk is refused as a damaged file, not read in another order.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import Any, BinaryIO

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk

from testbench.recording.chunk_pipeline import MESSAGE_INDEX_HEAD

#: One MessageIndex entry: log time, offset of the Message record in the uncompressed chunk.
_PAIR = np.dtype([("log", "<u8"), ("offset", "<u8")])


def _pairs(fh: BinaryIO, position: int) -> np.ndarray | None:
    """The (log time, offset) pairs of the MessageIndex record at ``position``; None if it is not one."""
    fh.seek(position)
    head = fh.read(MESSAGE_INDEX_HEAD.size)
    if len(head) != MESSAGE_INDEX_HEAD.size:
        return None
    opcode, _, _, size = MESSAGE_INDEX_HEAD.unpack(head)
    if opcode != Opcode.MESSAGE_INDEX or size % _PAIR.itemsize:
        return None
    data = fh.read(size)
    if len(data) != size:
        return None
    return np.frombuffer(data, dtype=_PAIR)


def in_log_time_order(fh: BinaryIO, summary: Any, channel_ids: Iterable[int]) -> bool:
    """Whether reading ``channel_ids``' messages in the file's order (:func:`file_order_messages`)
    gives the log-time order's sequence (module docstring). Leaves ``fh``'s position anywhere."""
    wanted = set(channel_ids)
    if not summary.chunk_indexes:
        return False  # an unchunked file: the reader reads it linearly, as it is
    last_offset = -1
    last_time = -1
    for chunk in summary.chunk_indexes:
        if chunk.chunk_start_offset <= last_offset:
            return False
        last_offset = chunk.chunk_start_offset
        if not chunk.message_index_offsets:
            return False  # no index: the reader reads every such chunk, whatever it holds
        mine = [p for cid, p in chunk.message_index_offsets.items() if cid in wanted]
        if not mine:
            continue  # none of the channels in it: neither reader reads it
        parts = []
        for position in mine:
            pairs = _pairs(fh, position)
            if pairs is None:
                return False
            parts.append(pairs)
        pairs = np.concatenate(parts)
        if not len(pairs):
            continue
        times = pairs["log"][np.argsort(pairs["offset"], kind="stable")]  # uint64, compared as such
        first = int(times[0])
        if first < chunk.message_start_time or first < last_time or np.any(times[1:] < times[:-1]):
            return False
        last_time = int(times[-1])
    return True


def file_order_messages(
    fh: BinaryIO,
    summary: Any,
    channel_ids: Iterable[int],
    validate_crcs: bool = True,
    check_order: bool = True,
) -> Iterator[tuple[Any, Message]]:
    """``(channel, message)`` of ``channel_ids`` in the file's order: each chunk of the summary that
    may hold one of them (it indexes one, or has no message index), read and broken up as
    ``SeekingReader.iter_messages`` reads it (CRCs checked), one chunk in memory at a time --
    ``iter_messages(log_time_order=False)``'s sequence, without its first expanding every chunk
    (the whole file's messages in memory before the first is yielded). ``check_order``: for a file
    :func:`in_log_time_order` accepts, a message earlier than the one before raises ``McapError``
    (its message index disagrees with its chunk)."""
    wanted = set(channel_ids)
    last = -1
    for chunk_index in summary.chunk_indexes:
        indexed = chunk_index.message_index_offsets
        if indexed and not wanted.intersection(indexed):
            continue
        fh.seek(chunk_index.chunk_start_offset + 1 + 8)  # past the record's opcode and length
        chunk = Chunk.read(ReadDataStream(fh))
        for record in breakup_chunk(chunk, validate_crc=validate_crcs):
            if not isinstance(record, Message):
                continue
            channel = summary.channels[record.channel_id]  # an unknown channel: KeyError, as mcap's
            if record.channel_id in wanted:
                if check_order:
                    if record.log_time < last:
                        raise McapError("a message index disagrees with its chunk's messages")
                    last = record.log_time
                yield channel, record


__all__ = ["file_order_messages", "in_log_time_order"]
