"""rosbags' ROS 1 reader without its message index in memory (issue 24, item 4: bounded memory).

``rosbags.rosbag1.Reader.open`` reads every IndexData record of the bag into Python tuples (time,
chunk position, offset: about 240 B a message of peak RSS, measured on a streamed ``process`` of a
million messages), sorts each connection's list by time (a stable sort) and ``Reader.messages``
merges the lists of the wanted connections (``heapq.merge``). :class:`TimeOrderedReader1` gives the
same messages in the same order without holding them: it reads each IndexData record's times as
one numpy array while the bag opens, keeps only where each record is (a few numbers a chunk and
connection), and checks that each connection's times never decrease in the file's order (chunk by
chunk, record by record). Where they never do, the stable sort leaves every list as the file has
it, so each connection's index is re-read lazily from the file, a record at a time, as
``heapq.merge`` asks for it (:class:`_LazyIndex`); the rest of ``Reader.messages`` is rosbags' own.
A bag whose times do go back within a connection (written out of order) is indexed as rosbags
does it, in memory.

It relies on ``Reader.open`` calling ``read_index_data(chunk_pos, indexes)`` once per IndexData
record and on ``Reader.messages`` reading ``self.indexes[connection id]`` with ``heapq.merge``
(rosbags 0.10-0.11, the range pyproject.toml allows); tests/test_ros1_index.py checks the messages
against rosbags' own reader, in order and bytes, on ordered and unordered bags. Its IndexData
records are read whole, each checked (rosbags reads the first one's header and assumes the rest):
a damaged one is refused where rosbags might read on -- a one-line "cannot read the bag" either way.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterator
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rosbags.rosbag1 import Reader as Reader1
from rosbags.rosbag1.reader import Header, IndexData, ReaderError, RecordType, read_bytes, read_uint32

#: One IndexData entry: seconds, nanoseconds, offset in the chunk's data (uint32 each).
_ENTRY = np.dtype([("sec", "<u4"), ("nsec", "<u4"), ("offset", "<u4")])


def _read_record(bio: Any) -> tuple[int, NDArray[Any]]:
    """The IndexData record at ``bio``'s position: its connection id and entries."""
    header = Header.read(bio, RecordType.IDXDATA)
    if (ver := header.get_uint32("ver")) != 1:
        raise ReaderError(f"IDXDATA version {ver} is not supported.")
    conn = header.get_uint32("conn")
    count = header.get_uint32("count")
    size = read_uint32(bio)
    if size != count * _ENTRY.itemsize:
        raise ReaderError(f"IDXDATA of {count} entries holds {size} bytes.")
    return conn, np.frombuffer(read_bytes(bio, size), dtype=_ENTRY)


def _times(entries: NDArray[Any]) -> NDArray[np.int64]:
    """The entries' times (ns, int64: exact, seconds below 2**32)."""
    return entries["sec"].astype(np.int64) * 10**9 + entries["nsec"].astype(np.int64)


class _LazyIndex:
    """One connection's index entries, read again from the file each time it is iterated."""

    def __init__(self, reader: TimeOrderedReader1, records: list[tuple[int, int]], count: int) -> None:
        self.reader, self.records, self.count = reader, records, count

    def __len__(self) -> int:
        return self.count

    def __iter__(self) -> Iterator[IndexData]:
        bio = self.reader.bio
        for chunk_pos, record_pos in self.records:
            assert bio is not None
            bio.seek(record_pos)  # Reader.messages seeks before each of its own reads too
            _, entries = _read_record(bio)
            for t, off in zip(_times(entries).tolist(), entries["offset"].tolist(), strict=True):
                yield IndexData(t, chunk_pos, off)


class TimeOrderedReader1(Reader1):
    """``rosbags.rosbag1.Reader`` holding no per-message index when each connection's messages are
    in time order in the file (module docstring); the same messages, order and errors otherwise.

    Attributes
    ----------
    time_ordered : bool
        After :meth:`open`: whether every connection's times never decrease in the file (the
        index is then read lazily; else it is in memory, as rosbags holds it).
    """

    def open(self) -> None:
        """Open the bag (rosbags' ``Reader.open``), its message index noted, not held, where each
        connection is in time order (:attr:`time_ordered`); else held as rosbags holds it.

        Raises
        ------
        ReaderError
            rosbags' errors; also an IndexData record that rosbags would read but is damaged (a
            version other than 1, a size that is not its count's), and entry counts that disagree
            with the chunks' own (a damaged bag, or a rosbags whose ``open`` no longer reads the
            index through :meth:`read_index_data`: refused, never read as empty).
        """
        if self.bio is not None:
            super().open()  # rosbags' "already open" error, this reader's state untouched
        self._records: dict[int, list[tuple[int, int]]] = defaultdict(list)
        self._counts: dict[int, int] = defaultdict(int)
        self._last: dict[int, int] = {}
        self.time_ordered = True
        super().open()
        if not self.chunk_infos:
            return
        try:
            for c in self.connections:
                expected = sum(info.connection_counts.get(c.id, 0) for info in self.chunk_infos)
                if self._counts[c.id] != expected:
                    got = self._counts[c.id]
                    raise ReaderError(f"connection {c.id}: {got} index entries, the chunk infos {expected}.")
            lazy = {c.id: _LazyIndex(self, self._records[c.id], self._counts[c.id]) for c in self.connections}
            # as rosbags: a stable sort by time of each connection's entries -- the file's order when
            # it is time-ordered, so then nothing is held
            self.indexes = lazy if self.time_ordered else {k: sorted(v) for k, v in lazy.items()}  # type: ignore[assignment]
        except BaseException:
            self.close()
            raise
        self.connections = [type(c)(*c[0:5], len(self.indexes[c.id]), *c[6:]) for c in self.connections]

    def read_index_data(self, pos: int, indexes: dict[int, list[IndexData]]) -> None:
        """Note where the IndexData record at the file's position is, count its entries and check
        their times' order (``indexes`` is left empty: :meth:`open` builds the index)."""
        assert self.bio is not None
        record_pos = self.bio.tell()
        conn, entries = _read_record(self.bio)
        self._records[conn].append((pos, record_pos))
        self._counts[conn] += len(entries)
        if len(entries):
            t = _times(entries)
            if t[0] < self._last.get(conn, t[0]) or np.any(t[1:] < t[:-1]):
                self.time_ordered = False
            self._last[conn] = int(t[-1])


__all__ = ["TimeOrderedReader1"]
