"""The ROS 1 reader without a message index in memory (testbench/recording/ros1_index.py): the
messages of rosbags' own reader, in its order, with its bytes and counts, on bags in time order
(nothing per message held) and out of it (rosbags' in-memory sort)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags")

from rosbags.highlevel import AnyReader  # noqa: E402
from rosbags.rosbag1 import Reader as Reader1  # noqa: E402
from rosbags.rosbag1 import Writer  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from testbench.recording.ros1_index import TimeOrderedReader1  # noqa: E402

TS = get_typestore(Stores.ROS1_NOETIC)


def _bag(
    path: Path, times: dict[str, list[int]], compression: str | None = None, threshold: int = 2048
) -> Path:
    """A bag of ``std_msgs/UInt32`` topics: each message holds its index in its topic; messages
    written in the order of ``times``' lists, interleaved topic by topic (small chunks)."""
    UInt32 = TS.types["std_msgs/msg/UInt32"]
    w = Writer(path)
    w.chunk_threshold = threshold
    if compression is not None:
        w.set_compression(getattr(Writer.CompressionFormat, compression))
    with w:
        conns = {t: w.add_connection(t, UInt32.__msgtype__, typestore=TS) for t in times}
        longest = max(len(v) for v in times.values())
        for k in range(longest):
            for topic, ts in times.items():
                if k < len(ts):
                    w.write(conns[topic], ts[k], TS.serialize_ros1(UInt32(data=k), UInt32.__msgtype__))
    return path


def _messages(reader_cls: type, path: Path, topics: tuple[str, ...] | None = None) -> list[tuple]:
    with reader_cls(path) as r:
        conns = [c for c in r.connections if topics is None or c.topic in topics]
        counts = sorted((c.topic, c.msgcount) for c in r.connections)
        return [(c.topic, c.id, t, bytes(d)) for c, t, d in r.messages(connections=conns)] + [
            ("counts", counts)
        ]


@pytest.mark.parametrize("compression", [None, "BZ2", "LZ4"])
def test_a_time_ordered_bag_gives_rosbags_messages_and_holds_no_index(tmp_path, compression) -> None:
    rng = np.random.default_rng(3)
    base = 1_700_000_000 * 10**9
    imu = (base + np.cumsum(rng.integers(0, 3, 3000)) * 1_000_000).tolist()  # ties within the topic
    pose = (base + np.cumsum(rng.integers(0, 7, 900)) * 1_000_000).tolist()  # ties across topics
    bag = _bag(tmp_path / "ordered.bag", {"/imu": imu, "/pose": pose, "/other": imu[::5]}, compression)
    ours = _messages(TimeOrderedReader1, bag)
    assert ours == _messages(Reader1, bag)
    assert _messages(TimeOrderedReader1, bag, ("/imu", "/pose")) == _messages(Reader1, bag, ("/imu", "/pose"))
    assert len(ours) == 3000 + 900 + 600 + 1
    with TimeOrderedReader1(bag) as r:
        assert r.time_ordered
        assert len(r.chunk_infos) > 20  # many chunks, each with records of several connections
        assert not any(isinstance(v, list) for v in r.indexes.values())  # nothing per message
        assert sum(len(v) for v in r.indexes.values()) == 4500


def test_a_bag_out_of_time_order_is_sorted_as_rosbags_sorts_it(tmp_path) -> None:
    base = 1_600_000_000 * 10**9
    t = [base + k * 1000 for k in range(1500)]
    late = t[:700] + t[400:300:-1] + t[700:]  # a connection going back, across chunks
    back = t[:50] + [base - 5]  # going back across a chunk boundary only at its last message
    bag = _bag(tmp_path / "unordered.bag", {"/a": late, "/b": t[::3], "/c": back}, "LZ4", threshold=1024)
    ours = _messages(TimeOrderedReader1, bag)
    assert ours == _messages(Reader1, bag)
    with TimeOrderedReader1(bag) as r:
        assert not r.time_ordered
        assert all(isinstance(v, list) for v in r.indexes.values())


def test_the_ingest_readers_anyreader_uses_it(tmp_path) -> None:
    """The bag readers' AnyReader (ingest_ros.any_reader) reads a ROS 1 bag with
    TimeOrderedReader1, and gives the messages of rosbags' plain AnyReader (an empty bag too;
    tests/test_process_ros_stream.py has a ROS 1 bag's streamed outputs against the whole-file
    ones)."""
    from testbench.recording.ingest_ros import any_reader

    base = 1_650_000_000 * 10**9
    for name, times in (
        ("two.bag", {"/imu": [base + k * 5000 for k in range(2500)], "/tf": [base + 7]}),
        ("empty.bag", {"/a": []}),
    ):
        bag = _bag(tmp_path / name, times)
        with any_reader([bag]) as reader:
            assert all(isinstance(r, TimeOrderedReader1) for r in reader.readers)
            got = [
                (c.topic, t, bytes(d)) for c, t, d in reader.messages(connections=list(reader.connections))
            ]
        with AnyReader([bag]) as plain:
            want = [(c.topic, t, bytes(d)) for c, t, d in plain.messages(connections=list(plain.connections))]
        assert got == want and len(got) == sum(len(v) for v in times.values())


def test_a_connection_going_back_only_at_a_chunk_boundary_is_sorted(tmp_path) -> None:
    """Each IndexData record in order, the second chunk's first entry before the first chunk's last:
    not time-ordered (the check across records), read as rosbags sorts it."""
    base = 1_610_000_000 * 10**9
    t = [base + k * 1000 for k in range(800)]
    plain = _bag(tmp_path / "plain.bag", {"/a": t})
    with Reader1(plain) as r:
        first = r.chunk_infos[0].connection_counts[0]
        assert 1 < first < 800
    t[first] = t[first - 1] - 3  # back across the boundary only; each record stays in order
    bag = _bag(tmp_path / "boundary.bag", {"/a": t})
    with Reader1(bag) as r:
        assert r.chunk_infos[0].connection_counts[0] == first  # the same chunks
    with TimeOrderedReader1(bag) as r:
        assert not r.time_ordered
    assert _messages(TimeOrderedReader1, bag) == _messages(Reader1, bag)


def test_an_index_that_disagrees_with_the_chunks_is_refused_not_read_empty(tmp_path, monkeypatch) -> None:
    """A rosbags whose open no longer reads the index through read_index_data (simulated) would
    leave every connection empty: refused instead, as a one-line reader error; and a damaged
    IndexData record (a size that is not its count's) is a one-line IngestError of process."""
    from rosbags.rosbag1 import ReaderError

    from testbench.recording.ingest import IngestError, IngestReport
    from testbench.recording.ingest_ros import read_ros

    base = 1_620_000_000 * 10**9
    bag = _bag(tmp_path / "a.bag", {"/a": [base + k * 1000 for k in range(300)]})
    with monkeypatch.context() as m:
        m.setattr(TimeOrderedReader1, "read_index_data", lambda self, pos, indexes: None)  # not called
        with pytest.raises(ReaderError, match="index entries"):
            TimeOrderedReader1(bag).open()
    data = bytearray(bag.read_bytes())
    record = data.index(b"op=\x04")  # the first IndexData record's header: op, ver, conn, count
    k = data.index(b"count=", record)
    count = int.from_bytes(data[k + 6 : k + 10], "little")
    data[k + 6 : k + 10] = (count + 1).to_bytes(4, "little")  # one entry more than its data holds
    bad = tmp_path / "bad.bag"
    bad.write_bytes(bytes(data))
    report = IngestReport(path=str(bad), format="ros1")
    with pytest.raises(IngestError, match=f"bad.bag: cannot read the bag .*IDXDATA of {count + 1} entries"):
        read_ros(bad, "ros1", None, report)
