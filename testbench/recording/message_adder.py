"""Messages into an ``mcap`` ``Writer`` at a fraction of ``Writer.add_message``'s cost, the same bytes.

A paper run writes about 27 messages per IMU sample (230,000 per 430 s experiment); the ``mcap``
writer spends about 6 us of Python on each (a ``Message`` dataclass, five ``struct.pack`` calls, a
seek back to patch the record length, statistics and chunk index updates), which made MCAP writing
the largest single stage of ``make reproduce``. :class:`MessageAdder` does exactly what
``Writer.add_message`` does for a chunked writer -- the same statistics, the same chunk-builder
state (start and end times, the per-channel message index, the message count), the same record
bytes (opcode 0x05, length, channel id, sequence 0, log time, publish time, data) and the same
chunk boundaries (the chunk is finalised by the writer's own method as soon as its uncompressed
size exceeds the chunk size) -- with one ``struct.pack`` and two buffer writes per message, and
each chunk's message index packed in one call.

It reaches into the writer's private state (``mcap`` 1.x: ``_Writer__statistics``,
``_Writer__chunk_builder``, ``_Writer__chunk_size``, ``_Writer__finalize_chunk``). Where any of it
is missing (another ``mcap`` version, an unchunked writer) it falls back to ``Writer.add_message``.
tests/test_message_adder.py checks that a file written through it is byte-identical to one written
with ``add_message``, on the installed ``mcap``.
"""

from __future__ import annotations

import struct
from typing import Any

from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import Writer

#: Opcode, record length, channel id, sequence, log time, publish time (MCAP Message record).
_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_OPCODE = 0x05
_FIXED = 22  # bytes of the fixed fields after the record length


class _PackedMessageIndex(MessageIndex):
    """A ``MessageIndex`` whose ``write`` packs its ``(log_time, offset)`` pairs in one call (the
    library writes them with two ``struct.pack`` calls each): the same record bytes."""

    def write(self, stream: Any) -> None:
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        stream.write4(len(self.records) * 16)
        flat = [v for pair in self.records for v in pair]
        stream.write(struct.pack(f"<{len(flat)}Q", *flat))
        stream.finish_record()


class MessageAdder:
    """``add(channel_id, time_ns, data)`` = ``writer.add_message(channel_id, log_time=time_ns,
    data=data, publish_time=time_ns)``, byte for byte."""

    def __init__(self, writer: Writer) -> None:
        self.writer = writer
        try:
            self._stats = writer._Writer__statistics  # type: ignore[attr-defined]
            self._chunk = writer._Writer__chunk_builder  # type: ignore[attr-defined]
            self._chunk_size = int(writer._Writer__chunk_size)  # type: ignore[attr-defined]
            self._finalize = writer._Writer__finalize_chunk  # type: ignore[attr-defined]
            self.fast = self._chunk is not None and hasattr(self._chunk.record_writer, "_buffer")
        except AttributeError:
            self.fast = False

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
            index = chunk.message_indices[channel_id] = _PackedMessageIndex(channel_id=channel_id, records=[])
        buf = chunk.record_writer._buffer  # replaced by a new one whenever a chunk ends
        offset = buf.tell()
        index.records.append((time_ns, offset))
        chunk.num_messages += 1
        buf.write(_HEAD.pack(_MESSAGE_OPCODE, _FIXED + len(data), channel_id, 0, time_ns, time_ns))
        buf.write(data)
        if buf.tell() > self._chunk_size:
            self._finalize()


__all__ = ["MessageAdder"]
