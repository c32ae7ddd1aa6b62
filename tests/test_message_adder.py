"""MessageAdder (testbench.recording.message_adder): the bytes of mcap's own Writer.add_message."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.data_stream import RecordBuilder
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from numpy.typing import NDArray

from testbench.recording import message_adder, messages, writer
from testbench.recording.scene import scene_update
from testbench.simulation.model import load_turntable
from tests.test_mcap import make_frames, make_recording, make_run


def _write(path: Path, fast: bool, monkeypatch: pytest.MonkeyPatch, chunk_size: int | None = None) -> bytes:
    original = message_adder.MessageAdder.__init__

    def init(self, w, **_):  # type: ignore[no-untyped-def]  (the library's zstd level)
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


# -- add_block: a whole message sequence at once (McapRunWriter._emit) ----------------------------------


def _writer(
    chunk_size: int, compression: CompressionType = CompressionType.ZSTD
) -> tuple[Writer, io.BytesIO]:
    stream = io.BytesIO()
    w = Writer(
        stream, chunk_size=chunk_size, compression=compression, enable_crcs=True, enable_data_crcs=True
    )
    w.start(profile="", library="test")
    schema = w.register_schema("s", "", b"")
    for topic in ("a", "b", "c", "d"):
        w.register_channel(topic, "", schema)
    return w, stream


def _state(w: Writer) -> tuple[Any, ...]:
    """Everything add_message changes: statistics, chunk builder (buffer, times, count, each message
    index's record bytes in dict order) and the chunk count."""
    stats = w._Writer__statistics  # type: ignore[attr-defined]
    chunk = w._Writer__chunk_builder  # type: ignore[attr-defined]
    indices = []
    for cid, index in chunk.message_indices.items():
        rb = RecordBuilder()
        index.write(rb)
        indices.append((cid, rb.end()))
    return (
        stats.message_count,
        stats.message_start_time,
        stats.message_end_time,
        list(stats.channel_message_counts.items()),
        stats.chunk_count,
        chunk.message_start_time,
        chunk.message_end_time,
        chunk.num_messages,
        chunk.record_writer._buffer.getvalue(),
        indices,
    )


def _block(rng: np.random.Generator, n: int, t0: int) -> tuple[list[int], list[int], list[bytes]]:
    """``n`` samples of three channels (payloads 0, 1-40 and 25 bytes) with channel 4 (100-byte
    payloads) interleaved before some samples; times non-decreasing with ties, from ``t0``."""
    cids: list[int] = []
    times: list[int] = []
    datas: list[bytes] = []
    t = t0
    for i in range(n):
        t += int(rng.integers(0, 3)) * 1000
        if i % 7 == 3:  # an extra due before this sample (at its time or earlier)
            cids.append(4)
            times.append(t - int(rng.integers(0, 2)) * 500)
            datas.append(bytes(rng.integers(0, 256, 100, dtype=np.uint8)))
        for cid, size in ((1, 0), (2, int(rng.integers(1, 41))), (3, 25)):
            cids.append(cid)
            times.append(t)
            datas.append(bytes(rng.integers(0, 256, size, dtype=np.uint8)))
    return cids, times, datas


def _drive(w: Writer, fast: bool, chunk_size: int, steps: list[Any]) -> list[tuple[Any, ...]]:
    """Apply ``steps`` through a MessageAdder (``fast``) or through Writer.add_message one by one;
    the state after each step."""
    adder = message_adder.MessageAdder(w)
    assert adder.fast
    states = []
    for kind, args in steps:
        if kind == "flush":
            w.flush()
        elif not fast or kind == "library":
            for cid, t, data in zip(*args, strict=True):
                w.add_message(cid, log_time=t, data=data, publish_time=t)
        elif kind == "block":
            adder.add_block(*args)
        else:
            for cid, t, data in zip(*args, strict=True):
                adder.add(cid, t, data)
        states.append(_state(w))
    return states


# chunk sizes: smaller than any message (every message ends a chunk), a few messages, boundaries
# inside every block, one boundary inside each of the first two blocks, larger than everything
# pass: add_block's messages per pass (the default, or passes that end inside the blocks)
@pytest.mark.parametrize(
    ("chunk_size", "passes"),
    [(1, None), (100, None), (997, None), (997, 7), (40_000, None), (40_000, 50), (10**7, None)],
)
def test_add_block_has_the_bytes_and_state_of_add_message(
    chunk_size: int, passes: int | None, monkeypatch: pytest.MonkeyPatch
) -> None:
    if passes is not None:
        monkeypatch.setattr(message_adder, "_PASS", passes)
    rng = np.random.default_rng(chunk_size)
    first = _block(rng, 400, 10**9)
    second = _block(rng, 300, first[1][-1])
    single = ([2, 1], [second[1][-1], second[1][-1] + 1], [b"xy", b""])
    big = ([3], [second[1][-1] + 2], [bytes(chunk_size + 1)] if chunk_size < 10**7 else [b"z"])
    after = _block(rng, 50, big[1][-1])  # the chunk has just been finalised by ``big`` (see below)
    unordered = (
        [2, 1, 3, 2],
        [after[1][-1] + 9, after[1][-1] + 3, after[1][-1] + 5, 7],
        [b"a", b"", b"cc", b"d"],
    )
    steps = [
        ("block", first),
        ("block", second),  # a consecutive block: continues the chunk and its indexes
        ("add", single),  # single adds between blocks: their index pairs stay in message order
        ("add", big),
        ("block", after),
        ("block", ([], [], [])),
        ("block", unordered),  # times out of order: the statistics' min / max, not first / last
        ("flush", ()),  # Writer.flush ends the chunk: the library's add_message starts the next one
        ("library", ([2, 4], [10**10, 10**10], [b"lib", b""])),  # with its own MessageIndex objects,
        ("block", _block(rng, 5, 10**10)),  # which the block extends
    ]
    w_fast, s_fast = _writer(chunk_size)
    w_plain, s_plain = _writer(chunk_size)
    fast = _drive(w_fast, True, chunk_size, steps)
    plain = _drive(w_plain, False, chunk_size, steps)
    for k, (a, b) in enumerate(zip(fast, plain, strict=True)):
        assert a == b, f"state after step {k} ({steps[k][0]})"
    if chunk_size < 10**7:
        assert plain[3][7] == 0  # ``big`` ended a chunk: ``after`` starts a new one
    w_fast.finish()
    w_plain.finish()
    assert s_fast.getvalue() == s_plain.getvalue()
    chunks = plain[-1][4]
    if chunk_size == 10**7:
        assert chunks == 1  # the size is never reached: the one chunk before finish() is flush()'s
    if chunk_size == 1:
        assert chunks == sum(len(args[0]) for _, args in steps if args)  # one chunk per message
    if chunk_size == 40_000:
        assert (plain[0][4], plain[1][4]) == (1, 2)  # one boundary inside the first block, one in the second
    # an independent reader: CRCs, message count and order
    reader = make_reader(io.BytesIO(s_fast.getvalue()), validate_crcs=True)
    got = [
        (c.id, m.log_time, m.publish_time, bytes(m.data))
        for _, c, m in reader.iter_messages(log_time_order=False)
    ]
    want = [(c, t, t, d) for _, args in steps for c, t, d in zip(*args, strict=True)]
    assert got == want
    summary = reader.get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == len(want)


def test_add_block_rejects_ragged_input() -> None:
    w, _ = _writer(1000)
    with pytest.raises(ValueError, match="add_block"):
        message_adder.MessageAdder(w).add_block([1, 2], [0], [b"", b""])
    with pytest.raises(ValueError, match="uint16"):
        message_adder.MessageAdder(w).add_block([70_000], [0], [b""])
    with pytest.raises(ValueError, match="non-negative"):
        message_adder.MessageAdder(w).add_block([1], [-1], [b""])


def test_add_block_falls_back_to_add_message() -> None:
    """Without the writer's private state (``fast`` False) add_block is add_message per message."""
    rng = np.random.default_rng(5)
    block = _block(rng, 200, 0)
    w_fast, s_fast = _writer(500)
    w_plain, s_plain = _writer(500)
    adder = message_adder.MessageAdder(w_fast)
    adder.fast = False
    adder.add_block(*block)
    for cid, t, data in zip(*block, strict=True):
        w_plain.add_message(cid, log_time=t, data=data, publish_time=t)
    w_fast.finish()
    w_plain.finish()
    assert s_fast.getvalue() == s_plain.getvalue()


def test_emit_uses_the_rows_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """write_run goes through add_samples's fast path (else the file tests compare add_message with
    itself), never through add_block."""
    calls: list[int] = []
    original = message_adder.MessageAdder.add_samples

    def add_samples(self, records, times, rows):  # type: ignore[no-untyped-def]
        assert self.fast
        calls.append(len(times) * len(records.ids))
        original(self, records, times, rows)

    def add_block(self, cids, times, datas):  # type: ignore[no-untyped-def]
        raise AssertionError("write_run wrote a list of bytes")

    monkeypatch.setattr(message_adder.MessageAdder, "add_samples", add_samples)
    monkeypatch.setattr(message_adder.MessageAdder, "add_block", add_block)
    rec = make_recording()
    writer.write_run_file(tmp_path / "x.mcap", make_run(rec), make_frames(), None, block=100)
    assert len(calls) == 3 and sum(calls) > 3 * 100 * 10


def _rows(rng: np.random.Generator, n: int, t0: int) -> tuple[list[int], NDArray[np.int64], list[Any]]:
    """``n`` samples of four columns (payloads of 0, 7, 25 and 100 bytes) on channels 2, 1, 3, 4;
    times non-decreasing with ties, from ``t0``."""
    times = t0 + np.cumsum(rng.integers(0, 3, n)) * 1000
    columns = [rng.integers(0, 256, (n, size), dtype=np.uint8) for size in (0, 7, 25, 100)]
    return [2, 1, 3, 4], times.astype(np.int64), columns


def _as_block(
    rows: tuple[list[int], NDArray[np.int64], list[Any]],
) -> tuple[list[int], list[int], list[bytes]]:
    """The messages of add_rows' arguments, in its order (sample by sample, column by column)."""
    ids, times, columns = rows
    cids, ts, datas = [], [], []
    for i, t in enumerate(times.tolist()):
        for cid, col in zip(ids, columns, strict=True):
            cids.append(cid)
            ts.append(t)
            datas.append(col[i].tobytes())
    return cids, ts, datas


@pytest.mark.parametrize(
    ("chunk_size", "passes"),
    [(1, None), (100, None), (997, None), (997, 9), (40_000, None), (40_000, 50), (10**7, None)],
)
def test_add_rows_has_the_bytes_and_state_of_add_message(
    chunk_size: int, passes: int | None, monkeypatch: pytest.MonkeyPatch
) -> None:
    """add_rows after and before single adds and blocks, with a flush and a library add_message
    between: after each step the state of add_message of the same messages; the same file."""
    if passes is not None:
        monkeypatch.setattr(message_adder, "_PASS", passes)
    rng = np.random.default_rng(chunk_size + 1)
    first = _rows(rng, 300, 10**9)
    t = int(first[1][-1])
    single = ([3, 4], [t, t + 1], [b"xy", b""])
    second = _rows(rng, 200, t + 1)
    block = _block(rng, 40, int(second[1][-1]))
    third = _rows(rng, 150, block[1][-1])
    steps = [("rows", first), ("add", single), ("rows", second), ("block", block), ("rows", third)]
    steps += [("flush", ()), ("library", ([2], [10**10], [b"lib"])), ("rows", _rows(rng, 5, 10**10))]
    states = {}
    files = {}
    for fast in (True, False):
        w, stream = _writer(chunk_size)
        adder = message_adder.MessageAdder(w)
        got = []
        for kind, args in steps:
            if kind == "flush":
                w.flush()
            elif kind == "rows" and fast:
                adder.add_rows(*args)
            elif kind == "block" and fast:
                adder.add_block(*args)
            elif kind == "add" and fast:
                for cid, t, data in zip(*args, strict=True):
                    adder.add(cid, t, data)
            else:
                for cid, t, data in zip(*(_as_block(args) if kind == "rows" else args), strict=True):
                    w.add_message(cid, log_time=t, data=data, publish_time=t)
            if adder.pipeline is not None:
                adder.pipeline.drain()  # the chunk count and state are those of the library at once
            got.append(_state(w))
        w.finish()
        states[fast], files[fast] = got, stream.getvalue()
    for k, (a, b) in enumerate(zip(states[True], states[False], strict=True)):
        assert a == b, f"state after step {k} ({steps[k][0]})"
    assert files[True] == files[False]
    if chunk_size == 1:
        assert states[False][-1][4] > 4 * (300 + 200 + 150)  # every message its own chunk
    reader = make_reader(io.BytesIO(files[True]), validate_crcs=True)
    got = [(c.id, m.log_time, bytes(m.data)) for _, c, m in reader.iter_messages(log_time_order=False)]
    want = []
    for kind, args in steps:
        if args:
            cids, ts, datas = _as_block(args) if kind == "rows" else args
            want += list(zip(cids, ts, datas, strict=True))
    assert got == want and len(want) == 4 * (300 + 200 + 150 + 5) + 40 * 3 + 6 + 3


@pytest.mark.parametrize("chunk_size", [1, 300, 10**6])
def test_add_rows_with_a_channel_in_two_columns(chunk_size: int) -> None:
    """Columns that share a channel (ids not distinct: the general grouping, not the cycle)."""
    rng = np.random.default_rng(11)
    ids, times, columns = _rows(rng, 80, 5)
    rows = ([1, 3, 1, 2], times, columns)
    files = []
    for fast in (True, False):
        w, stream = _writer(chunk_size)
        if fast:
            message_adder.MessageAdder(w).add_rows(*rows)
        else:
            for cid, t, data in zip(*_as_block(rows), strict=True):
                w.add_message(cid, log_time=t, data=data, publish_time=t)
        w.finish()
        files.append(stream.getvalue())
    assert files[0] == files[1]


def test_add_rows_rejects_bad_columns_and_falls_back() -> None:
    w, _ = _writer(1000)
    adder = message_adder.MessageAdder(w)
    with pytest.raises(ValueError, match="add_rows"):
        adder.add_rows([1, 2], [0, 1], [np.zeros((2, 3), np.uint8)])
    with pytest.raises(ValueError, match="add_rows"):
        adder.add_rows([1], [0, 1], [np.zeros((3, 3), np.uint8)])
    with pytest.raises(ValueError, match="add_rows"):
        adder.add_rows([1], [0, 1], [np.zeros((2, 3), np.int16)])
    with pytest.raises(ValueError, match="uint16"):
        adder.add_rows([70_000], [0], [np.zeros((1, 3), np.uint8)])
    rows = _rows(np.random.default_rng(3), 120, 0)
    w_fast, s_fast = _writer(500)
    w_plain, s_plain = _writer(500)
    slow = message_adder.MessageAdder(w_fast)
    slow.fast = False
    slow.add_rows(*rows)
    for cid, t, data in zip(*_as_block(rows), strict=True):
        w_plain.add_message(cid, log_time=t, data=data, publish_time=t)
    w_fast.finish()
    w_plain.finish()
    assert s_fast.getvalue() == s_plain.getvalue()


def _unencoded(rng: np.random.Generator, n: int) -> list[Any]:
    """Random blocks of three real channel layouts (/imu/raw, /attitude/<est>, /tf with two
    transforms), every numeric leaf set (integers in their range)."""
    from testbench.recording import channels as ch

    tf = [{"header": {"frame_id": "world"}, "child_frame_id": f"f{k}"} for k in range(2)]
    layouts = [
        ch.IMU_RAW.layout(header={"frame_id": "imu"}),
        ch.ATTITUDE_EST.layout(header={"frame_id": "world"}),
        ch.TF.layout(transforms=tf),
    ]
    blocks = []
    for layout in layouts:
        values: dict[str, Any] = {}
        for name in layout.dtype.names:
            dt = layout.dtype.fields[name][0]
            if dt.kind == "f":
                values[name] = rng.normal(size=n)
            else:
                values[name] = rng.integers(0, np.iinfo(dt).max, n, endpoint=True).astype(dt)
        blocks.append(layout.defer(n, values))
    return blocks


@pytest.mark.parametrize("chunk_size", [1, 997, 1 << 20])
def test_sample_records_are_the_rows_of_add_rows(chunk_size: int) -> None:
    """SampleRecords encodes each sample's records side by side from unencoded blocks: the rows
    add_rows builds from the encoded columns (headers included), and add_samples (in two slices)
    writes the file of add_rows and of add_message."""
    rng = np.random.default_rng(5)
    n = 150
    blocks = _unencoded(rng, n)
    times = (10**9 + np.cumsum(rng.integers(0, 3, n)) * 1000).astype(np.int64)
    ids = [3, 1, 4]
    records = message_adder.SampleRecords(ids, [b.layout for b in blocks])
    rows = records.encode(times, blocks)
    expected = []
    for i in range(n):
        for cid, b in zip(ids, blocks, strict=True):
            data = b.rows()[i].tobytes()
            expected.append(
                message_adder._HEAD.pack(5, 22 + len(data), cid, 0, int(times[i]), int(times[i])) + data
            )
    assert rows.tobytes() == b"".join(expected)
    files = []
    for way in ("samples", "rows", "library"):
        w, stream = _writer(chunk_size)
        adder = message_adder.MessageAdder(w)
        if way == "samples":
            adder.add_samples(records, times[:61], rows[:61])
            adder.add_samples(records, times[61:], rows[61:])
        elif way == "rows":
            adder.add_rows(ids, times, [b.rows() for b in blocks])
        else:
            for cid, t, data in zip(*_as_block((ids, times, [b.rows() for b in blocks])), strict=True):
                w.add_message(cid, log_time=t, data=data, publish_time=t)
        w.finish()
        files.append(stream.getvalue())
    assert files[0] == files[1] == files[2]


def test_sample_records_put_scalars_in_the_rows() -> None:
    """A value given as a scalar (a covariance, a flag) is the same in every row: SampleRecords
    writes it once into its template, and the rows are still those of each layout's own encoding
    (Layout.encode_rows, which broadcasts it), mixed with array leaves and NumPy scalars of other
    dtypes (cast as NumPy's assignment casts)."""
    rng = np.random.default_rng(7)
    n = 40
    blocks = []
    for k, b in enumerate(_unencoded(rng, n)):
        values = dict(b.values)
        for j, name in enumerate(b.layout.dtype.names):
            if (j + k) % 3 == 0:
                v = values[name][5]
                kind = b.layout.dtype.fields[name][0].kind
                # the array's own scalar; a Python number; a scalar of another dtype (float32 into
                # a float64 leaf, int64 into a narrower integer one)
                other = np.float32(v) if kind == "f" else np.int64(v) if v <= np.iinfo(np.int64).max else v
                values[name] = (v, float(v) if kind == "f" else int(v), other)[j % 3]
        blocks.append(b.layout.defer(n, values))
    times = np.arange(n, dtype=np.int64) * 1000
    records = message_adder.SampleRecords([3, 1, 4], [b.layout for b in blocks])
    rows = records.encode(times, blocks)
    end = 0
    for b, record in zip(blocks, records.record.tolist(), strict=True):
        end += record  # an MCAP Message record: its 31-byte header, then the message
        assert rows[:, end - b.layout.size : end].tobytes() == b.rows().tobytes()
    assert end == records.size


def test_sample_records_copy_runs_of_leaves_as_their_fields() -> None:
    """Adjacent leaves of one dtype given as arrays of that dtype are copied together (a run); a
    leaf given as an array of another dtype (float32 into a float64 leaf, int64 into a narrower
    integer one) goes alone and is cast as NumPy's assignment casts. Either way the rows are those
    of each layout's own encoding (Layout.encode_rows, field by field)."""
    rng = np.random.default_rng(8)
    n = 33
    for recast in (0, 1, 2):
        blocks = []
        for k, b in enumerate(_unencoded(rng, n)):
            values = dict(b.values)
            for j, name in enumerate(b.layout.dtype.names):
                v = values[name]
                if recast and (j + k) % (2 + recast) == 0:
                    values[name] = v.astype(np.float32) if v.dtype.kind == "f" else v.astype(np.int64)
                elif recast == 2 and (j + k) % 7 == 1:
                    values[name] = v[:1]  # one value for every row: broadcast, as a scalar
            blocks.append(b.layout.defer(n, values))
        records = message_adder.SampleRecords([3, 1, 4], [b.layout for b in blocks])
        runs = [records._runs(s, tuple(b.values)) for s, b in enumerate(blocks)]
        if not recast:
            assert any(len(paths) > 1 for r in runs for _, _, paths in r)  # the run path is taken
        rows = records.encode(np.arange(n, dtype=np.int64), blocks)
        end = 0
        for b, record in zip(blocks, records.record.tolist(), strict=True):
            end += record
            assert rows[:, end - b.layout.size : end].tobytes() == b.rows().tobytes(), recast


def test_sample_records_refuse_bad_input() -> None:
    rng = np.random.default_rng(6)
    blocks = _unencoded(rng, 4)
    layouts = [b.layout for b in blocks]
    with pytest.raises(ValueError, match="channel ids"):
        message_adder.SampleRecords([1, 2], layouts)
    with pytest.raises(ValueError, match="uint16"):
        message_adder.SampleRecords([1, 2, 70_000], layouts)
    records = message_adder.SampleRecords([1, 2, 3], layouts)
    with pytest.raises(ValueError, match="column 1"):
        records.encode(np.arange(4), [blocks[0], blocks[0], blocks[2]])
    bad = blocks[1].layout.defer(4, {"no_such_field": np.zeros(4)})
    with pytest.raises(KeyError, match="no_such_field"):
        records.encode(np.arange(4), [blocks[0], bad, blocks[2]])
    for head in ("@log", "@pub"):  # the record's own times are not a leaf of the message
        bad = blocks[1].layout.defer(4, {**blocks[1].values, head: np.arange(4, dtype=np.uint64)})
        with pytest.raises(KeyError, match=head):
            records.encode(np.arange(4), [blocks[0], bad, blocks[2]])
    w, _ = _writer(1000)
    adder = message_adder.MessageAdder(w)
    rows = records.encode(np.arange(4), blocks)
    with pytest.raises(ValueError, match="add_samples"):
        adder.add_samples(records, np.arange(3), rows)
    with pytest.raises(ValueError, match="non-negative"):
        adder.add_samples(records, np.arange(4) - 1, rows)
    w_slow, s_slow = _writer(300)
    w_lib, s_lib = _writer(300)
    slow = message_adder.MessageAdder(w_slow)
    slow.fast = False
    slow.add_samples(records, np.arange(4), rows)
    for cid, t, data in zip(*_as_block(([1, 2, 3], np.arange(4), [b.rows() for b in blocks])), strict=True):
        w_lib.add_message(cid, log_time=t, data=data, publish_time=t)
    w_slow.finish()
    w_lib.finish()
    assert s_slow.getvalue() == s_lib.getvalue()


@pytest.mark.parametrize("chunk_size", [None, 700])
def test_run_file_with_scene_is_the_file_of_add_message(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, chunk_size: int | None
) -> None:
    """A run with /scene messages between and at sample times (period 0.123 s and 0.5 s: 50 ms
    samples), written in blocks of 37 samples: byte-identical to add_message, in the message order
    of write_run's docstring (built here from run_slots with a plain loop)."""
    rec = make_recording()
    run = make_run(rec)
    scene = scene_update(load_turntable())
    files = {}
    for fast in (True, False):
        for period in (0.123, 0.5):
            path = tmp_path / f"{fast}-{period}.mcap"
            original = message_adder.MessageAdder.__init__

            def init(self, w, fast=fast, original=original, **_):  # type: ignore[no-untyped-def]
                original(self, w)
                self.fast = self.fast and fast

            monkeypatch.setattr(message_adder.MessageAdder, "__init__", init)
            if chunk_size is not None:
                monkeypatch.setattr(writer.McapRunWriter, "__init__", _with_chunk(chunk_size))
            writer.write_run_file(path, run, make_frames(), scene, block=37, scene_period_s=period)
            monkeypatch.undo()
            files[fast, period] = path.read_bytes()
    for period in (0.123, 0.5):
        assert files[True, period] == files[False, period]
        want = []
        for start in range(0, len(rec), 37):
            sl = slice(start, start + 37)
            slots, extra = messages.run_slots(run, make_frames(), sl, scene, period)
            k = 0
            for i, t in enumerate(rec.time_ns[sl].tolist()):
                while k < len(extra) and extra[k][0] <= t:
                    want.append(extra[k][1:] + (extra[k][0],))
                    k += 1
                want.extend((topic, msgs[i], t) for topic, msgs in slots)
            assert k == len(extra)
        reader = make_reader(io.BytesIO(files[True, period]), validate_crcs=True)
        got = [(c.topic, bytes(m.data), m.log_time) for _, c, m in reader.iter_messages(log_time_order=False)]
        assert got == want
        assert sum(topic == "/scene" for topic, _, _ in got) > 10
