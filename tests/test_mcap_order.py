"""An MCAP bag read in the file's order where that is the log-time order (recording/mcap_order.py):
the same messages, in the same order, as mcap's heap-ordered reader; the heap where it is not (a
channel going back in time, across channels, no message index, no chunks); a message index that
lies about its chunk refused as a damaged file."""

from __future__ import annotations

import io
import struct
from pathlib import Path

import numpy as np
import pytest
from ingest_bags import write_ros2_mcap
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType, Writer

from testbench.recording.ingest import IngestError
from testbench.recording.ingest_ros_stream import open_ros_stream
from testbench.recording.mcap_order import file_order_messages, in_log_time_order


def _file(events: list[tuple[str, int]], chunk_size: int = 400, **kw) -> bytes:
    """An MCAP of raw messages ``(topic, log time)`` written in the list's order (each its index)."""
    out = io.BytesIO()
    w = Writer(out, chunk_size=chunk_size, compression=CompressionType.ZSTD, **kw)
    w.start()
    sid = w.register_schema("x", "raw", b"")
    ids: dict[str, int] = {}
    for k, (topic, t) in enumerate(events):
        if topic not in ids:
            ids[topic] = w.register_channel(topic, "raw", sid)
        w.add_message(ids[topic], log_time=t, data=f"{topic}{k}".encode(), publish_time=t)
    w.finish()
    return out.getvalue()


def _in_time_order(times: dict[str, list[int]]) -> list[tuple[str, int]]:
    """Every topic's messages merged in time order (ties: the topics' order), as a recorder writes."""
    events = [(t, j, topic) for j, (topic, ts) in enumerate(times.items()) for t in ts]
    return [(topic, t) for t, _, topic in sorted(events)]


def _both(data: bytes, topics: list[str]) -> tuple[bool, list, list | None]:
    fh = io.BytesIO(data)
    reader = make_reader(fh, validate_crcs=True)
    summary = reader.get_summary()
    ids = [k for k, c in summary.channels.items() if c.topic in topics]
    heap = [(c.topic, m.log_time, m.data, m.sequence) for _s, c, m in reader.iter_messages(topics=topics)]
    ordered = in_log_time_order(fh, summary, ids)
    mine = None
    if ordered:
        mine = [(c.topic, m.log_time, m.data, m.sequence) for c, m in file_order_messages(fh, summary, ids)]
    return ordered, heap, mine


def test_a_file_in_time_order_reads_as_the_heap_reads_it() -> None:
    rng = np.random.default_rng(2)
    t = (10**18 + np.cumsum(rng.integers(0, 3, 2000)) * 1000).tolist()  # ties within and across
    data = _file(_in_time_order({"/imu": t, "/pose": t[::4], "/other": t[::7]}))
    for topics in (["/imu"], ["/imu", "/pose"], ["/pose", "/other", "/imu"]):
        ordered, heap, mine = _both(data, topics)
        assert ordered and mine == heap
    assert len(_both(data, ["/imu"])[1]) == 2000


@pytest.mark.parametrize(
    "case", ["back in one channel", "back across channels", "no message index", "no index", "unchunked"]
)
def test_a_file_out_of_order_or_without_an_index_keeps_the_heap(case) -> None:
    t = [10**15 + k * 100 for k in range(600)]
    kw: dict = {}
    if case == "back in one channel":
        events = [("/a", x) for x in t[:300] + t[200:100:-1] + t[300:]]
    elif case == "back across channels":  # each topic in order, /b lagging /a in the file
        events = [e for x in t for e in (("/a", x), ("/b", x - 5000))]
    elif case == "no message index":  # chunk indexes only
        events, kw = _in_time_order({"/a": t, "/b": t}), {"index_types": IndexType.CHUNK}
    elif case == "no index":
        events, kw = _in_time_order({"/a": t, "/b": t}), {"index_types": IndexType.NONE}
    else:
        events, kw = _in_time_order({"/a": t, "/b": t}), {"use_chunking": False}
    data = _file(events, **kw)
    ordered, heap, _ = _both(data, ["/a", "/b"])
    assert not ordered
    assert len(heap) == len(events)
    if case == "back across channels":
        alone, heap, mine = _both(data, ["/a"])  # one channel alone is in order
        assert alone and mine == heap


def _lie(data: bytearray, summary, cid: int) -> None:
    """Rewrite the first chunk's MessageIndex of ``cid`` as if its messages were in time order."""
    chunk = summary.chunk_indexes[0]
    pos = chunk.message_index_offsets[cid]
    opcode, _, _, size = struct.unpack_from("<BQHI", data, pos)
    assert opcode == 0x07
    pairs = [struct.unpack_from("<QQ", data, pos + 15 + 16 * k) for k in range(size // 16)]
    times = sorted(p[0] for p in pairs)
    for k, (_, offset) in enumerate(pairs):
        struct.pack_into("<QQ", data, pos + 15 + 16 * k, times[k], offset)


def test_a_message_index_that_lies_is_a_damaged_file(tmp_path: Path) -> None:
    n = 400
    t_ns = 10**18 + np.arange(n, dtype=np.int64) * 5_000_000
    log = t_ns.copy()
    log[100], log[101] = log[101], log[100]  # one swap in the file, in the first chunk
    bag = write_ros2_mcap(
        tmp_path / "lie.mcap", t_ns, np.zeros((n, 3)), np.tile([0.0, 0.0, 9.8], (n, 1)), log_ns=log
    )
    reader = make_reader(bag.open("rb"))
    summary = reader.get_summary()
    cid = next(k for k, c in summary.channels.items() if c.topic == "/imu/data")
    data = bytearray(bag.read_bytes())
    assert not in_log_time_order(io.BytesIO(bytes(data)), summary, [cid])
    _lie(data, summary, cid)
    assert in_log_time_order(io.BytesIO(bytes(data)), summary, [cid])  # the index now claims order
    with pytest.raises(McapError, match="message index disagrees"):
        list(file_order_messages(io.BytesIO(bytes(data)), summary, [cid]))
    bag.write_bytes(bytes(data))
    with pytest.raises(IngestError, match="damaged MCAP file .*message index disagrees"):
        open_ros_stream(bag)  # pass 1 of process: the file's order, checked


@pytest.mark.parametrize("index", [IndexType.ALL, IndexType.CHUNK])  # CHUNK: no message index
def test_unchecked_it_is_the_insert_order_readers_sequence(index) -> None:
    """check_order=False (the testbench file reader): mcap's log_time_order=False sequence, time
    order or not, with or without message indexes, a chunk at a time."""
    t = [10**15 + k * 100 for k in range(700)]
    events = [e for x in t for e in (("/a", x), ("/b", x - 5000), ("/c", x + 1))]
    fh = io.BytesIO(_file(events, index_types=index))
    reader = make_reader(fh, validate_crcs=True)
    summary = reader.get_summary()
    for topics in (["/a", "/b"], ["/c"]):
        ids = [k for k, c in summary.channels.items() if c.topic in topics]
        want = [
            (c.topic, m.log_time, m.data)
            for _s, c, m in reader.iter_messages(topics=topics, log_time_order=False)
        ]
        got = [
            (c.topic, m.log_time, m.data) for c, m in file_order_messages(fh, summary, ids, check_order=False)
        ]
        assert got == want and len(got) == 700 * len(topics)


def test_a_message_on_an_unknown_channel_raises_as_mcaps_reader_does() -> None:
    """A chunk holding a message whose channel the summary does not know (a damaged file): KeyError,
    read in the file's order or by mcap's reader alike (the bag readers turn it into an IngestError)."""
    out = io.BytesIO()
    w = Writer(out, chunk_size=1 << 20, compression=CompressionType.ZSTD)
    w.start()
    cid = w.register_channel("/a", "raw", w.register_schema("x", "raw", b""))
    for k in range(10):
        w.add_message(cid if k != 5 else 99, log_time=k, data=b"m", publish_time=k)
    w.finish()
    fh = io.BytesIO(out.getvalue())
    reader = make_reader(fh, validate_crcs=True)
    summary = reader.get_summary()
    assert 99 not in summary.channels
    with pytest.raises(KeyError):
        list(reader.iter_messages(topics=["/a"], log_time_order=False))
    for check in (True, False):
        with pytest.raises(KeyError):
            list(file_order_messages(fh, summary, [cid], check_order=check))
