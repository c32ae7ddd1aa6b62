"""ROS bags streamed in two passes through ``testbench process`` (issue 24, item 4): the same output
bytes as the whole-file path, the same refusals, the fall-backs noted, and memory that does not grow
with the bag's length (testbench/recording/ingest_ros_stream.py)."""

from __future__ import annotations

import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from ingest_bags import write_ros2_mcap  # noqa: E402

from testbench.application.process import process_file  # noqa: E402
from testbench.evaluation import recording_stream  # noqa: E402
from testbench.recording import ingest_ros_stream  # noqa: E402
from testbench.recording.ingest import IngestError, load_recording  # noqa: E402
from testbench.recording.ingest_ros_stream import open_ros_stream  # noqa: E402

pytest.importorskip("mcap_ros2")

G = 9.80665
T0 = 1_700_000_000_000_000_000


def _clock(n: int, rate: float, jitter: bool, seed: int) -> np.ndarray:
    """Stamps (int64 ns) at ``rate``; a jittered clock with two gaps when ``jitter``."""
    rng = np.random.default_rng(seed)
    step = 1e9 / rate
    d = np.full(n - 1, step)
    if jitter:
        d += rng.uniform(-0.2, 0.2, n - 1) * step
        d[n // 3] = 7 * step
        d[2 * n // 3] = 4 * step
    return np.concatenate([[0], np.cumsum(np.round(d))]).astype(np.int64) + T0


def _imu(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Gyro and accelerometer (REP-103 axes) of a gentle wobble with noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 200.0
    w = np.column_stack([0.2 * np.cos(1.3 * t), 0.15 * np.cos(0.9 * t), 0.1 * np.cos(0.4 * t)])
    w += rng.normal(0, 0.01, (n, 3))
    tilt = np.column_stack([0.1 * np.sin(0.9 * t), -0.15 * np.sin(1.3 * t), np.ones(n)])
    f = G * tilt / np.linalg.norm(tilt, axis=1)[:, None] + rng.normal(0, 0.05, (n, 3))
    return w, f


def _bag(path: Path, n: int = 3000, jitter: bool = True, seed: int = 5, **kw) -> Path:
    t_ns = _clock(n, 200.0, jitter, seed)
    w, f = _imu(n, seed)
    return write_ros2_mcap(path, t_ns, w, f, **kw)


def _outputs(out: Path) -> dict[str, bytes]:
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}


def _both(tmp_path: Path, bag: Path, streams: bool = True, **kw):
    """Process ``bag`` streamed and whole; the two outputs' files and results. ``streams``: the first
    run must not read the bag whole (``load_recording`` not called)."""
    import testbench.application.process as process

    whole = process.load_recording

    def refuse(*a, **k):
        raise AssertionError("read whole")

    process.load_recording = refuse if streams else whole
    try:
        a = process_file(bag, tmp_path / "streamed", estimators=["cf", "acf"], **kw)
    finally:
        process.load_recording = whole
    b = process_file(bag, tmp_path / "whole", estimators=["cf", "acf"], stream=False, **kw)
    return a, b, _outputs(tmp_path / "streamed"), _outputs(tmp_path / "whole")


@pytest.mark.parametrize("case", ["jittered", "uniform", "log_time", "frd"])
def test_streamed_and_whole_bag_outputs_are_byte_identical(tmp_path, case, monkeypatch) -> None:
    # small scoring and pass-1 blocks: many block boundaries in a 3000-message bag
    monkeypatch.setattr(recording_stream, "SCORE_BLOCK", 512)
    monkeypatch.setattr(ingest_ros_stream, "BLOCK_MESSAGES", 700)
    kw: dict = {}
    if case == "jittered":
        bag = _bag(tmp_path / "jit.mcap")
    elif case == "uniform":
        bag = _bag(tmp_path / "uni.mcap", jitter=False)
    elif case == "log_time":  # log times: a uniform receive clock, the stamps jittered
        n = 3000
        bag = _bag(tmp_path / "log.mcap", n=n, log_ns=_clock(n, 200.0, False, 1) + 3_000_000)
        kw["time"] = "log"
    else:
        bag = _bag(tmp_path / "frd.mcap")
        kw["body_frame"] = "frd"
    a, b, fa, fb = _both(tmp_path, bag, chunk_samples=333, **kw)
    assert a.ingest.format == "mcap-ros2"
    assert not any("not streamed" in note for note in a.ingest.notes)
    assert set(fa) == set(fb) and len(fa) >= 4  # the MCAP, metrics.json, report.md, figures
    for name in fa:
        assert fa[name] == fb[name], name
    assert a.metrics == b.metrics
    assert a.ingest.as_dict() == b.ingest.as_dict()
    if case == "jittered":
        assert not a.ingest.uniform and a.ingest.gaps == 2
    if case in ("uniform", "log_time"):
        assert a.ingest.uniform and a.ingest.gaps == 0


def test_streamed_pass_holds_the_same_samples_as_the_whole_bag_reader(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(ingest_ros_stream, "BLOCK_MESSAGES", 600)
    bag = _bag(tmp_path / "s.mcap", n=2500)
    rec, _, report = load_recording(bag)
    stream, why = open_ros_stream(bag)
    assert stream is not None and why is None
    assert stream.report.as_dict() == report.as_dict()
    assert stream.recording.time_ns.strides == (0,)  # no stamps held
    parts = list(stream.chunks(999))
    assert [len(p) for p, _ in parts] == [999, 999, 502]
    for key in ("gyro", "accel", "time_ns"):
        np.testing.assert_array_equal(np.concatenate([getattr(p, key) for p, _ in parts]), getattr(rec, key))
    np.testing.assert_array_equal(np.concatenate([d for _, d in parts]), report.dt)
    assert stream.recording.metadata == rec.metadata


def test_refusals_are_the_whole_file_readers(tmp_path) -> None:
    """A non-finite or implausible value is refused by pass 1 with the whole-file reader's message
    (the sample named); a bag refused on the whole recording falls back so that reader refuses it."""
    n = 2000
    t_ns = _clock(n, 200.0, False, 2)
    w, f = _imu(n, 2)
    w[1500, 1] = np.nan
    bad = write_ros2_mcap(tmp_path / "nan.mcap", t_ns, w, f)
    with pytest.raises(IngestError) as whole:
        load_recording(bad)
    with pytest.raises(IngestError) as streamed:
        open_ros_stream(bad)
    assert str(streamed.value) == str(whole.value) and "sample 1500 (of 2000)" in str(whole.value)
    w[1500, 1] = 0.0
    f[1700, 2] = 1e6
    bad = write_ros2_mcap(tmp_path / "big.mcap", t_ns, w, f)
    with pytest.raises(IngestError) as whole:
        load_recording(bad)
    with pytest.raises(IngestError) as streamed:
        open_ros_stream(bad)
    assert str(streamed.value) == str(whole.value) and "sample 1700" in str(whole.value)
    f[1700, 2] = G
    t_bad = t_ns.copy()
    t_bad[900] = t_bad[899]
    rep = write_ros2_mcap(tmp_path / "rep.mcap", t_bad, w, f)
    assert open_ros_stream(rep) == (None, None)  # the whole-file reader refuses it with its message
    stream, why = open_ros_stream(rep, fix_time=True)
    assert stream is None and why == "--fix-time sorted or dropped samples"


def _swapped_pose_bag(path: Path, t_ns, gyro, accel, q) -> Path:
    """IMU messages and a /pose topic at a tenth of their rate, logged in order, two of its header
    stamps swapped (the whole-file reader sorts them)."""
    from ingest_bags import IMU_MSGDEF, POSE_MSGDEF, imu_message
    from mcap_ros2.writer import Writer

    pt = t_ns[::10].copy()
    stamps = pt.copy()
    stamps[50], stamps[51] = pt[51], pt[50]
    with path.open("wb") as fh:
        w = Writer(fh)
        imu = w.register_msgdef("sensor_msgs/msg/Imu", IMU_MSGDEF)
        ps = w.register_msgdef("geometry_msgs/msg/PoseStamped", POSE_MSGDEF)
        for k in range(len(t_ns)):
            t = int(t_ns[k])
            w.write_message("/imu/data", imu, imu_message(t, gyro[k], accel[k]), log_time=t, publish_time=t)
            if k % 10 == 0:
                s = int(stamps[k // 10])
                o = dict(zip("wxyz", map(float, q[k // 10]), strict=True))
                msg = {
                    "header": {"stamp": {"sec": s // 10**9, "nanosec": s % 10**9}, "frame_id": "map"},
                    "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": o},
                }
                w.write_message("/pose", ps, msg, log_time=t, publish_time=t)
        w.finish()
    return path


def test_references_streamed_and_not(tmp_path) -> None:
    n = 1500
    t_ns = _clock(n, 200.0, False, 3)
    w, f = _imu(n, 3)
    rng = np.random.default_rng(3)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    q[:, 1:] = rng.normal(0, 1e-3, (n, 3))
    q /= np.linalg.norm(q, axis=1)[:, None]
    bag = write_ros2_mcap(tmp_path / "q.mcap", t_ns, w, f, quat=q)
    stream, why = open_ros_stream(bag, reference="none")  # no reference asked for: streamed
    assert stream is not None and why is None and stream.reference is None
    placeholder = write_ros2_mcap(tmp_path / "p.mcap", t_ns, w, f, quat=np.tile([1.0, 0, 0, 0], (n, 1)))
    stream, why = open_ros_stream(placeholder)  # not used as a reference (noted): streamed
    assert stream is not None and why is None
    _, _, whole = load_recording(placeholder)
    assert stream.report.as_dict() == whole.as_dict()
    assert any("placeholder" in note for note in stream.report.notes)
    unsorted = _swapped_pose_bag(tmp_path / "pose.mcap", t_ns, w, f, q[::10])
    stream, why = open_ros_stream(unsorted)
    assert stream is None and why == "reference topic /pose: its header times are not strictly increasing"
    assert open_ros_stream(unsorted, reference="/nothing") == (None, None)  # refused whole
    both = write_ros2_mcap(tmp_path / "both.mcap", t_ns, w, f, quat=q, pose=(t_ns[::10], q[::10]))
    stream, why = open_ros_stream(both)  # the Imu orientation comes first (as the whole-file reader's)
    _, ref, whole = load_recording(both)
    assert stream is not None and why is None and ref is not None
    assert stream.report.as_dict() == whole.as_dict() and stream.report.reference == "/imu/data orientation"


def test_the_bag_changing_between_the_passes_is_refused(tmp_path) -> None:
    bag = _bag(tmp_path / "c.mcap", n=1200)
    stream, _ = open_ros_stream(bag)
    assert stream is not None
    _bag(tmp_path / "c.mcap", n=1200, seed=9)  # rewritten: other stamps
    with pytest.raises(IngestError, match="changed while it was read"):
        list(stream.chunks(256))


def _ingest_peak(bag: Path) -> int:
    """Python-allocated peak (tracemalloc) of pass 1 and pass 2 over ``bag`` in chunks."""
    tracemalloc.start()
    try:
        stream, _ = open_ros_stream(bag)
        assert stream is not None
        total = 0.0
        for piece, _dt in stream.chunks(2048):
            total += float(piece.gyro[0, 0])
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_first_stamps_give_the_gaps_the_stamps_give(seed) -> None:
    """IntervalStats(first_stamps=True) finds the gaps' stamps without the stamps again: the same list
    as reading them (many gaps, of few and of many distinct lengths, fed in uneven blocks), and reads
    them again past FIRST_STAMPS_VALUES distinct intervals."""
    from testbench.recording import intervals
    from testbench.recording.intervals import IntervalStats

    rng = np.random.default_rng(seed)
    n = 50_000
    d = 1000 + rng.integers(-20, 21, n - 1)
    at = rng.choice(n - 1, 40, replace=False)
    d[at] = rng.choice([3000, 5000, 2600 + seed], 40) if seed < 2 else rng.integers(1600, 90_000, 40)
    t = np.concatenate([[T0], T0 + np.cumsum(d)]).astype(np.int64)
    kept, plain = IntervalStats(first_stamps=True), IntervalStats()
    cuts = np.sort(rng.choice(np.arange(1, n), 30, replace=False))
    for part in np.split(t, cuts):
        kept.feed(part)
        plain.feed(part)
    med = plain.median()
    assert kept.median() == med
    expected = plain.gap_stamps(med, [t])
    assert len(expected) == intervals.GAPS_LISTED
    assert kept.gap_stamps(med, []) == expected  # the stamps not read
    t2 = np.cumsum(rng.integers(1, 10**9, 5000)).astype(np.int64)  # every interval distinct
    many = IntervalStats(first_stamps=True)
    many.feed(t2)
    med = many.median()
    assert many.gap_stamps(med, []) == []  # not kept: read from the stamps given
    assert many.gap_stamps(med, [t2]) == IntervalStats.of(t2).gap_stamps(med, [t2]) != []


def _fast_bag(path: Path, n: int, seed: int) -> Path:
    """An IMU-only ROS 2 MCAP of ``n`` messages on a logger's clock (us stamps, +-20 us of jitter, a
    gap), written with the mcap writer and the Imu CDR packed by ``struct`` (XCDR1 little-endian:
    frame_id ``imu_link``, then the doubles from offset 24): fast enough for 400 k messages."""
    import struct

    from ingest_bags import IMU_MSGDEF
    from mcap.writer import Writer

    rng = np.random.default_rng(seed)
    d = 1000 + rng.integers(-20, 21, n - 1)
    d[n // 2] = 9000
    t_ns = T0 + 1000 * np.concatenate([[0], np.cumsum(d)])
    w = rng.normal(0, 0.01, (n, 3))
    f = rng.normal(0, 0.05, (n, 3)) + [0.0, 0.0, 9.81]
    cdr = struct.Struct("<4siII9s3x4d9d3d9d3d9d")
    no_orientation = (-1.0,) + (0.0,) * 8
    zeros = (0.0,) * 9
    with path.open("wb") as fh:
        writer = Writer(fh, chunk_size=1 << 16)
        writer.start(profile="ros2", library="test")
        schema = writer.register_schema("sensor_msgs/msg/Imu", "ros2msg", IMU_MSGDEF.encode())
        channel = writer.register_channel("/imu/data", "cdr", schema)
        for k in range(n):
            t = int(t_ns[k])
            data = cdr.pack(
                b"\x00\x01\x00\x00", t // 10**9, t % 10**9, 9, b"imu_link\x00",
                0.0, 0.0, 0.0, 1.0, *no_orientation, *w[k], *zeros, *f[k], *zeros,
            )  # fmt: skip
            writer.add_message(channel, log_time=t, data=data, publish_time=t)
        writer.finish()
    return path


def test_the_fast_bag_is_the_bag_it_means(tmp_path) -> None:
    bag = _fast_bag(tmp_path / "f.mcap", 50, 1)
    rec, _, report = load_recording(bag)
    rng = np.random.default_rng(1)
    d = 1000 + rng.integers(-20, 21, 49)
    d[25] = 9000
    np.testing.assert_array_equal(rec.time_ns, T0 + 1000 * np.concatenate([[0], np.cumsum(d)]))
    w = rng.normal(0, 0.01, (50, 3))
    np.testing.assert_array_equal(rec.gyro[:, 1], w[:, 0])  # flu x forward = our y
    assert report.details["frame_id"] == "imu_link" and report.gaps == 1


def _chunks_of(bag: Path) -> int:
    from mcap.reader import make_reader

    with bag.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    return len(summary.chunk_indexes)


@pytest.mark.parametrize(
    "sizes", [(20_000, 80_000), pytest.param((100_000, 400_000), marks=pytest.mark.slow)], ids=str
)
def test_streamed_memory_is_flat_on_a_quantised_clock(tmp_path, monkeypatch, sizes) -> None:
    """A logger's clock (stamps in us, +-20 us of jitter, a gap): between the two sizes the two passes'
    Python-allocated peak grows by < 2 B per message beyond the MCAP reader's own chunk index (its
    summary, read whole: < 1 kB per chunk, here of 64 KiB; about 0.25 B a message in a bag of 1 MiB
    chunks, ``ros2 bag record``'s kind) -- nothing per sample is held (8 B a message if the stamps
    were; the whole-file reader holds about 1 kB). Blocks of 1024 messages: full at both sizes."""
    monkeypatch.setattr(ingest_ros_stream, "BLOCK_MESSAGES", 1024)
    lo, hi = sizes
    small = _fast_bag(tmp_path / "small.mcap", lo, lo)
    large = _fast_bag(tmp_path / "large.mcap", hi, hi)
    _ingest_peak(_fast_bag(tmp_path / "warm.mcap", 5000, 1))  # the decoders and layout made once
    grow = _ingest_peak(large) - _ingest_peak(small)
    index = 1000 * (_chunks_of(large) - _chunks_of(small))
    assert grow < 2 * (hi - lo) + index, (grow - index) / (hi - lo)


def _ros1_bag(path: Path, t_ns, gyro, accel) -> Path:
    """A ROS 1 bag of ``sensor_msgs/Imu`` (no orientation) with rosbags' writer."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    Imu, Header, Time, Vector3, Quaternion = (
        ts.types[k]
        for k in (
            "sensor_msgs/msg/Imu",
            "std_msgs/msg/Header",
            "builtin_interfaces/msg/Time",
            "geometry_msgs/msg/Vector3",
            "geometry_msgs/msg/Quaternion",
        )
    )
    cov, none = np.zeros(9), np.array([-1.0] + [0.0] * 8)
    with Writer(path) as w:
        conn = w.add_connection("/imu/data", Imu.__msgtype__, typestore=ts)
        for k, t in enumerate(t_ns.tolist()):
            msg = Imu(
                header=Header(seq=k, stamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id="imu_link"),
                orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=none,
                angular_velocity=Vector3(x=float(gyro[k, 0]), y=float(gyro[k, 1]), z=float(gyro[k, 2])),
                angular_velocity_covariance=cov,
                linear_acceleration=Vector3(x=float(accel[k, 0]), y=float(accel[k, 1]), z=float(accel[k, 2])),
                linear_acceleration_covariance=cov,
            )
            w.write(conn, t, ts.serialize_ros1(msg, Imu.__msgtype__))
    return path


@pytest.mark.parametrize("kind", ["rosbag2-dir", "db3", "ros1"])
def test_rosbags_bags_stream_to_the_same_bytes(tmp_path, kind, monkeypatch) -> None:
    """ROS 2 sqlite3 (the bag directory or its .db3) and ROS 1 bags, read by rosbags' AnyReader in
    both passes: the same outputs as the whole-file path."""
    pytest.importorskip("rosbags")
    from ingest_bags import write_ros2_sqlite

    monkeypatch.setattr(recording_stream, "SCORE_BLOCK", 512)
    monkeypatch.setattr(ingest_ros_stream, "BLOCK_MESSAGES", 700)
    n = 2000
    t_ns = _clock(n, 200.0, True, 7)
    w, f = _imu(n, 7)
    if kind == "ros1":
        bag = _ros1_bag(tmp_path / "r1.bag", t_ns, w, f)
    else:
        bag = write_ros2_sqlite(tmp_path / "r2", t_ns, w, f)
        if kind == "db3":
            bag = next(bag.glob("*.db3"))
    a, b, fa, fb = _both(tmp_path, bag, chunk_samples=333)
    assert a.ingest.format == {"rosbag2-dir": "rosbag2-dir", "db3": "sqlite", "ros1": "ros1"}[kind]
    assert a.ingest.details["decoder"] == "rosbags" and a.ingest.gaps == 2
    assert set(fa) == set(fb) and len(fa) >= 4
    for name in fa:
        assert fa[name] == fb[name], name
    assert a.ingest.as_dict() == b.ingest.as_dict()


@pytest.mark.parametrize("kind", ["mcap", "sqlite"])
def test_blocks_decode_by_the_cdr_layout_and_without_it_alike(tmp_path, kind, monkeypatch) -> None:
    """A ROS 2 bag's IMU blocks are read by the CDR layout (every block: counted), and the message
    by message decoder (the layout refused) gives the same samples and report."""
    from ingest_bags import write_ros2_sqlite

    from testbench.recording.ros2_cdr import Layout

    monkeypatch.setattr(ingest_ros_stream, "BLOCK_MESSAGES", 500)
    n = 1800
    t_ns = _clock(n, 200.0, True, 11)
    w, f = _imu(n, 11)
    if kind == "mcap":
        bag = write_ros2_mcap(tmp_path / "l.mcap", t_ns, w, f)
    else:
        bag = write_ros2_sqlite(tmp_path / "l", t_ns, w, f)
    decode = Layout.decode
    used: list[int] = []

    def counted(self, datas):
        out = decode(self, datas)
        used.append(0 if out is None else len(out))
        return out

    monkeypatch.setattr(Layout, "decode", counted)
    stream, _ = open_ros_stream(bag)
    assert stream is not None
    fast = list(stream.chunks(700))
    assert sum(used) == 2 * (n + 1)  # pass 1 and pass 2, each checking its first message
    monkeypatch.setattr(Layout, "decode", lambda self, datas: None)
    slow_stream, _ = open_ros_stream(bag)
    assert slow_stream is not None
    assert slow_stream.report.as_dict() == stream.report.as_dict()
    slow = list(slow_stream.chunks(700))
    for (a, da), (b, db) in zip(fast, slow, strict=True):
        for key in ("time_ns", "gyro", "accel"):
            np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
        np.testing.assert_array_equal(da, db)


@pytest.mark.parametrize("case", ["default", "imu", "frd_ned", "short_warmup"])
def test_the_imu_orientation_streams_as_the_reference(tmp_path, case, monkeypatch) -> None:
    """Imu messages carrying an orientation: it is the reference, taken from the chunks (each chunk's
    quaternion converted as the whole-file reader converts it); the same outputs and scores, the
    scored samples the same, and a warm-up longer than the bag refused as the whole path refuses it."""
    from scipy.spatial.transform import Rotation

    from testbench.core.errors import ConfigError

    monkeypatch.setattr(recording_stream, "SCORE_BLOCK", 512)
    monkeypatch.setattr(ingest_ros_stream, "BLOCK_MESSAGES", 700)
    n = 2400
    t_ns = _clock(n, 200.0, True, 13)
    w, f = _imu(n, 13)
    t = (t_ns - t_ns[0]) * 1e-9
    angles = np.column_stack([0.1 * np.sin(0.9 * t), 0.15 * np.sin(1.3 * t), 0.3 * t])
    rot = Rotation.from_euler("xyz", angles)
    q = rot.as_quat(scalar_first=True)
    bag = write_ros2_mcap(tmp_path / "o.mcap", t_ns, w, f, quat=q)
    kw: dict = {"warmup_s": 1.0, "chunk_samples": 333}
    if case == "imu":
        kw["reference"] = "imu"
    elif case == "frd_ned":
        kw.update(body_frame="frd", reference_nav="ned")
    elif case == "short_warmup":
        kw["warmup_s"] = 30.0  # the bag is 12 s long
        with pytest.raises(ConfigError) as whole:
            process_file(bag, tmp_path / "w", estimators=["cf"], stream=False, **kw)
        with pytest.raises(ConfigError) as streamed:
            process_file(bag, tmp_path / "s", estimators=["cf"], **kw)
        assert str(streamed.value) == str(whole.value)
        return
    a, b, fa, fb = _both(tmp_path, bag, **kw)
    assert a.ingest.reference == "/imu/data orientation" == b.ingest.reference
    assert not any("not streamed" in note for note in a.ingest.notes)
    assert set(fa) == set(fb) and len(fa) >= 5  # with attitude_error.png
    for name in fa:
        assert fa[name] == fb[name], name
    assert a.metrics == b.metrics and a.metrics["scores"]
    assert a.ingest.as_dict() == b.ingest.as_dict()


@pytest.mark.parametrize("case", ["inside", "covering", "lagging", "log_time", "named", "one_pose"])
def test_a_pose_topic_streams_as_the_reference(tmp_path, case, monkeypatch) -> None:
    """A PoseStamped topic as the reference, slerped onto each chunk from the poses carried around
    it: the same output bytes, scores and report as the whole-file path's slerp over the whole topic
    -- a topic covering part of the IMU's time (samples outside not scored), all of it, logged late
    (its messages come after the IMU's they bracket), on log times, named beside an Imu orientation,
    and a single pose (held, valid at its stamp only: nothing to score, refused alike)."""
    from scipy.spatial.transform import Rotation

    from testbench.core.errors import ConfigError

    monkeypatch.setattr(recording_stream, "SCORE_BLOCK", 512)
    monkeypatch.setattr(ingest_ros_stream, "BLOCK_MESSAGES", 700)
    n = 3000
    t_ns = _clock(n, 200.0, True, 17)
    w, f = _imu(n, 17)
    t = (t_ns - t_ns[0]) * 1e-9
    angles = np.column_stack([0.1 * np.sin(0.9 * t), 0.15 * np.sin(1.3 * t), 0.3 * t])
    q = Rotation.from_euler("xyz", angles).as_quat(scalar_first=True)
    pose = (t_ns[::7] + 1_234_567, q[::7])  # 28.6 Hz, between the IMU stamps
    kw: dict = {"warmup_s": 1.0, "chunk_samples": 333}
    extra: dict = {}
    if case == "inside":
        pose = (pose[0][40:380], pose[1][40:380])
    elif case == "lagging":
        extra["log_ns"] = t_ns - 3_000_000_000  # the IMU logged 3 s early: the poses come chunks late
    elif case == "log_time":
        kw["time"] = "log"
        extra["log_ns"] = t_ns + 2_000_000
    elif case == "named":
        extra["quat"] = q[::-1].copy()
        kw["reference"] = "/pose"
    elif case == "one_pose":  # at an IMU stamp: one sample scored
        pose = (t_ns[1000:1001], q[1000:1001])
        off = write_ros2_mcap(tmp_path / "off.mcap", t_ns, w, f, pose=(t_ns[1000:1001] + 5, q[1000:1001]))
        with pytest.raises(IngestError, match="does not overlap") as whole:
            process_file(off, tmp_path / "w", estimators=["cf"], stream=False, **kw)
        with pytest.raises(IngestError) as streamed:
            process_file(off, tmp_path / "s", estimators=["cf"], **kw)
        assert str(streamed.value) == str(whole.value)
        kw["warmup_s"] = 6.0  # after the pose: nothing scored, refused alike
        with pytest.raises(ConfigError) as whole:
            process_file(
                bag_one := write_ros2_mcap(tmp_path / "one.mcap", t_ns, w, f, pose=pose),
                tmp_path / "w1",
                estimators=["cf"],
                stream=False,
                **kw,
            )
        with pytest.raises(ConfigError) as streamed:
            process_file(bag_one, tmp_path / "s1", estimators=["cf"], **kw)
        assert str(streamed.value) == str(whole.value)
        kw["warmup_s"] = 1.0
    bag = write_ros2_mcap(tmp_path / "pose.mcap", t_ns, w, f, pose=pose, **extra)
    a, b, fa, fb = _both(tmp_path, bag, **kw)
    assert a.ingest.reference == "/pose (geometry_msgs/msg/PoseStamped)" == b.ingest.reference
    assert not any("not streamed" in note for note in a.ingest.notes)
    assert set(fa) == set(fb) and len(fa) >= 5  # with attitude_error.png
    for name in fa:
        assert fa[name] == fb[name], name
    assert a.metrics == b.metrics and a.metrics["scores"]
    assert a.ingest.as_dict() == b.ingest.as_dict()
    scored = a.metrics["scored_samples"]
    if case == "one_pose":
        assert scored == 1
    else:
        assert (scored < n - 250) if case == "inside" else (scored > n - 250)


def test_poses_closer_than_float64_epoch_resolution_are_slerped_exactly() -> None:
    # Epoch nanoseconds are 256 ns apart in float64: poses 100 ns apart were one time to scipy's
    # Slerp (a ValueError, exit 1). Relative to the first pose they are exact; two poses about z
    # (0 and 40 deg) put 25 ns after the first a rotation of exactly 10 deg about z.
    from scipy.spatial.transform import Rotation

    from testbench.recording.ingest import interpolate_reference

    t0 = 1_700_000_000_123_456_789
    pose_t = np.array([t0, t0 + 100, t0 + 200], dtype=np.int64)
    pose_q = Rotation.from_euler("z", [[0.0], [40.0], [80.0]], degrees=True).as_quat(scalar_first=True)
    t = np.array([t0 - 5, t0, t0 + 25, t0 + 150, t0 + 200, t0 + 300], dtype=np.int64)
    q, valid = interpolate_reference(t, pose_t, pose_q)
    got = Rotation.from_quat(q, scalar_first=True).as_euler("zyx", degrees=True)[:, 0]
    np.testing.assert_allclose(got, [0.0, 0.0, 10.0, 60.0, 80.0, 80.0], atol=1e-9)
    np.testing.assert_array_equal(valid, [False, True, True, True, True, False])
    # a window of the keys starting before its first sample (as the streams slerp) gives the whole
    # topic's bits, a sample exactly on a key included
    keys_t = np.array([t0 + 300 * k for k in range(6)], dtype=np.int64)
    keys_q = Rotation.from_rotvec(np.outer(np.arange(6), [0.3, -0.2, 0.7])).as_quat(scalar_first=True)
    on_keys = keys_t[2:5]
    whole, _ = interpolate_reference(on_keys, keys_t, keys_q)
    window, _ = interpolate_reference(on_keys, keys_t[1:], keys_q[1:])
    np.testing.assert_array_equal(window, whole)


def test_a_pose_topic_at_100_ns_steps_streams_as_read_whole(tmp_path) -> None:
    from scipy.spatial.transform import Rotation

    n = 3000
    t_ns = _clock(n, 200.0, False, 4)
    w, f = _imu(n, 4)
    q = Rotation.from_rotvec(np.cumsum(w, axis=0) / 200.0).as_quat(scalar_first=True)
    # one pose every 10 samples, each with a second 100 ns later (a driver's burst)
    k = np.arange(0, n, 10)
    pose_t = np.sort(np.concatenate([t_ns[k], t_ns[k] + 100]))
    pose_q = np.repeat(q[k], 2, axis=0)
    bag = write_ros2_mcap(tmp_path / "burst.mcap", t_ns, w, f, pose=(pose_t, pose_q))
    # chunks of 1000 samples start exactly on a pose (samples 1000 and 2000): the window must start
    # at the pose before it, as Slerp puts a sample on a pose at the end of the interval before
    a, b, fa, fb = _both(tmp_path, bag, warmup_s=1.0, chunk_samples=1000)
    assert a.ingest.reference == "/pose (geometry_msgs/msg/PoseStamped)"
    assert fa == fb and a.metrics == b.metrics
    assert a.metrics["scored_samples"] > n - 250  # the whole topic's range, after the warm-up
