"""A ROS bag read in two passes for ``testbench process`` (issue 24, item 4: bounded memory).

:func:`testbench.recording.ingest.load_recording` holds a bag's every IMU message (13 numbers, two
stamps and more as Python objects while it is read: about a kilobyte a message) before the
estimates stream. :func:`open_ros_stream` reads the bag twice instead, through the very iteration of
the whole-file reader (:func:`testbench.recording.ingest_ros.open_bag`: the same topics chosen, the
same messages in the same order, every reader error the same :class:`IngestError`; an MCAP's CRCs
checked):

- **Pass 1** (before any output) decodes the IMU messages block by block (:data:`BLOCK_MESSAGES` at
  a time; an MCAP's by the fixed CDR layout of the bag's own Imu definition, :class:`_Decoder`: the
  same bits as mcap-ros2-support's decoder, about 5x faster) and holds nothing per sample. What the
  whole-file reader decides from the whole recording is decided from accumulated statistics: the
  clock as its distinct intervals (:class:`~testbench.recording.intervals.IntervalStats`: the
  median, jitter, gaps and uniform test, the same numbers; with the stamps before the first ten of
  each distinct interval, so the gaps' positions need no third pass), the CRC-32 of the stamps, the
  counts behind the Imu orientation notes, whether every orientation is one quaternion repeated
  (the placeholder rule: :func:`~testbench.recording.ingest.placeholder_note`), the ``frame_id``
  counts, and for each of the four row checks of
  :func:`~testbench.recording.ingest.build_recording` (finite gyro, finite accelerometer, plausible
  gyro, plausible accelerometer) the first block failing it, whose message is then raised as the
  whole-file reader raises it. The other topics' messages are decoded too (a damaged one refused).
- **Pass 2** (:meth:`RosStream.chunks`, as the estimates stream) iterates the bag again and yields
  chunks made exactly as the whole-file reader makes its arrays (the same rows,
  :func:`filters.conventions.body_to_ours`), with each sample's interval when the clock is not
  uniform; the stamps are checked against pass 1's CRC, the files' sizes and modification times
  against pass 1's (a changed bag is refused).

Memory is therefore independent of the bag's length but for what the bag readers hold themselves:
the clock's distinct intervals (16 bytes each, and the stamps before the first ten of each while
there are at most 4,096 of them: a quantised clock has tens; random stamps hold one value per
sample), the ``frame_id`` counts (one entry per distinct ``frame_id``), a block of messages and the
chain's fixed buffers. The ``mcap`` reader holds the bag's chunk index (its summary, about 670 B a
chunk: 0.25 B a message at 1 MiB chunks); rosbags' sqlite3 reader nothing per message; a ROS 1 bag
is read by :class:`~testbench.recording.ros1_index.TimeOrderedReader1`, rosbags' reader without its
message index in memory when the bag is in time order (a bag out of order holds rosbags' index,
about 240 B a message). docs/performance.md has the measurements, tests/test_process_ros_stream.py
the tests.

What is streamed: ROS 2 MCAP, ROS 2 sqlite3 (a ``.db3`` or its bag directory) and ROS 1 bags with
no reference (no orientation in the Imu messages, ``--reference none``, a placeholder orientation not
used, several pose topics and none chosen), the Imu messages' own orientation, or a pose topic
(:data:`~testbench.recording.ingest_ros.POSE_TYPES`, chosen as the whole-file reader chooses it:
:mod:`testbench.recording.ingest_ros_poses` checks it in pass 1 and slerps it onto each chunk from
the poses carried around it, the same bits). The stream's
:class:`~testbench.recording.ingest.Reference` is then ``in_chunks``: each chunk's ``quaternion`` is
the reference (NaN outside a pose topic's time range, as the whole-file reader's Recording), and the
scorer takes it, and where it is valid, from the chunks. Whether anything overlaps or is scored after
the warm-up is decided from the clock's ends and longest interval, or, when those cannot tell (a
reference shorter than the longest interval), from the stamps read once more. Everything else falls
back to the whole-file path, its reason returned (``process`` notes it in the ingest report): a pose
topic whose stamps do not increase strictly in the bag's order (the whole-file reader sorts them), a
magnetometer topic (its checks are over the whole topic, :mod:`testbench.recording.ingest_mag`),
``--rate``, ``--fix-time`` that actually sorts or drops samples. A bag the whole-file reader refuses
on the whole recording (a covariance marking data absent, several ``frame_id``, fewer than 2
messages, a negative or unsorted stamp without ``--fix-time``, ``--reference imu`` without
orientations, a pose topic without messages, with a non-finite or non-unit quaternion, or outside
the IMU's time, a ``--reference`` topic that is not there) falls back too, without a reason, so the
whole-file reader raises its own message (reading the bag whole to refuse it).

Outputs are bit for bit those of the whole-file path (tests/test_process_ros_stream.py).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from filters.conventions import attitude_to_ours, body_to_ours
from testbench.core.samples import Recording
from testbench.core.validate import ACCEL_LIMIT_M_S2, GYRO_LIMIT_RAD_S
from testbench.recording.foreign import absent, foreign_recording, recording_metadata
from testbench.recording.ingest import (
    CsvOptions,
    IngestError,
    IngestReport,
    Reference,
    check_finite_rows,
    check_plausible_rows,
    constant_reference_note,
    default_body,
    input_format,
    placeholder_note,
    several_poses_note,
)
from testbench.recording.ingest_ros import (
    IMU_TYPE,
    Bag,
    imu_row,
    is_testbench_mcap,
    open_bag,
    orientation_notes,
    stamp_ns,
)
from testbench.recording.ingest_ros_poses import PoseCarry, PoseScan, carried
from testbench.recording.intervals import IntervalStats, timing_report
from testbench.recording.ros2_cdr import Layout
from testbench.recording.ros2_msgs import Registry, split_merged
from testbench.recording.stream_input import StreamedInput, stamps_crc

#: IMU messages decoded into one block of arrays (pass 1 and the gaps' pass).
BLOCK_MESSAGES = 1 << 13
#: The input kinds streamed (:func:`~testbench.recording.ingest.detect_format`; an MCAP not written by
#: testbench is ``mcap-ros2``).
STREAMED_FORMATS = ("mcap-ros2", "sqlite", "rosbag2-dir", "ros1")


class _Block:
    """A block of the IMU topic's messages in the reader's order: decoded (a ROS 1 bag, an MCAP with
    two channels on one topic), or a ROS 2 bag's CDR bytes (decoded together by :class:`_Decoder`),
    with their log times."""

    def __init__(self) -> None:
        self.items: list[Any] = []
        self.log: list[int] = []

    def add(self, item: Any, log_ns: int) -> None:
        self.items.append(item)
        self.log.append(int(log_ns))

    def __len__(self) -> int:
        return len(self.items)


@dataclass
class _Decoded:
    """A block as the whole-file reader's arrays: the ``(m, 13)`` rows of :func:`imu_row`, the
    ``time`` stamps and each ``frame_id``'s count."""

    rows: NDArray[np.float64]
    t: NDArray[np.int64]
    frames: dict[str, int]


#: The Imu fields of :func:`imu_row`'s 13 numbers, as :class:`~testbench.recording.ros2_cdr.Layout`
#: paths.
_ROW_PATHS = (
    *(f"angular_velocity.{a}" for a in "xyz"),
    *(f"linear_acceleration.{a}" for a in "xyz"),
    *(f"orientation.{a}" for a in "wxyz"),
    "orientation_covariance[0]",
    "angular_velocity_covariance[0]",
    "linear_acceleration_covariance[0]",
)


class _Decoder:
    """The IMU topic's blocks decoded. A ROS 2 bag's (MCAP, sqlite3) by the fixed CDR layout of its
    own Imu definition (:class:`~testbench.recording.ros2_cdr.Layout`, made with the first message's
    ``frame_id`` and checked against that message as the whole-file reader decodes it:
    mcap-ros2-support, rosbags): the block's numbers read as one numpy array, the same bits as the
    per-message decoder's. A block not of that layout (another ``frame_id``, a big-endian payload),
    a definition the parser does not take and every ROS 1 bag: message by message, as the whole-file
    reader decodes them."""

    def __init__(self, bag: Bag, time: str) -> None:
        self.raw, self.topic, self.time = bag.raw, bag.imu_topic, time
        self.layout: Layout | None = None
        self.frame = ""  # the layout's frame_id (every message of a block it decodes has it)
        self.tried = False

    def _layout(self, data: bytes, msg: Any) -> Layout | None:
        assert self.raw is not None
        try:
            text = self.raw.schema_texts[self.topic]
            example = {"header": {"frame_id": str(msg.header.frame_id)}}  # the Imu's one string
            layout = Layout(Registry(split_merged(IMU_TYPE, text)), IMU_TYPE, example)
            one = layout.decode([data])
        except (ValueError, KeyError, TypeError):  # a definition the parser does not take
            return None
        if one is None or any(k not in one.dtype.fields for k in (*_ROW_PATHS, "header.stamp.sec")):
            return None
        same = np.array(imu_row(msg), dtype=np.float64).view(np.int64)
        mine = np.array([one[k][0] for k in _ROW_PATHS], dtype=np.float64).view(np.int64)
        stamp = int(one["header.stamp.sec"][0]) * 1_000_000_000 + int(one["header.stamp.nanosec"][0])
        return layout if np.array_equal(same, mine) and stamp == stamp_ns(msg) else None

    def decode(self, block: _Block) -> _Decoded:
        items = block.items
        log = np.asarray(block.log, dtype=np.int64)
        if self.raw is not None and items:
            if not self.tried:
                self.tried = True
                first = self.raw.decode(self.topic, items[0])
                self.layout, self.frame = self._layout(items[0], first), str(first.header.frame_id)
            arr = self.layout.decode(items) if self.layout is not None else None
            if arr is not None:
                rows = np.column_stack([arr[k].astype(np.float64) for k in _ROW_PATHS])
                sec = arr["header.stamp.sec"].astype(np.int64)
                header = sec * 1_000_000_000 + arr["header.stamp.nanosec"].astype(np.int64)
                frames = {self.frame: len(items)}
                return _Decoded(rows, header if self.time == "header" else log, frames)
            items = [self.raw.decode(self.topic, d) for d in items]
        frames: dict[str, int] = {}
        for msg in items:
            f = str(msg.header.frame_id)
            frames[f] = frames.get(f, 0) + 1
        rows = np.asarray([imu_row(m) for m in items], dtype=np.float64).reshape(-1, 13)
        header = np.asarray([stamp_ns(m) for m in items], dtype=np.int64)
        return _Decoded(rows, header if self.time == "header" else log, frames)


def _signature(p: Path) -> tuple[tuple[str, int, int], ...]:
    """Size and modification time of the bag's file (of every file of a bag directory)."""
    if p.is_dir():
        files = sorted(f for f in p.iterdir() if f.is_file())
    elif _in_bag_dir(p):
        files = sorted(f for f in p.parent.iterdir() if f.is_file())
    else:
        files = [p]
    return tuple((f.name, os.stat(f).st_size, os.stat(f).st_mtime_ns) for f in files)


def _in_bag_dir(p: Path) -> bool:
    return p.suffix == ".db3" and (p.parent / "metadata.yaml").is_file()


@dataclass(kw_only=True)
class RosStream(StreamedInput):
    """A checked ROS bag, read again chunk by chunk (module docstring; the protocol:
    :class:`~testbench.recording.stream_input.StreamedInput`).

    ``reference``: the reference (:attr:`Reference.in_chunks`): each chunk's values are the Imu
    orientation's, converted as the whole-file reader converts it, unless ``pose`` is set: the pose
    topic that is the reference instead (pass 1's statistics), slerped onto each chunk in pass 2;
    ``signature``: the size and modification time of the bag's files in pass 1.
    """

    fmt: str
    topic: str | None
    time: str
    signature: tuple[tuple[str, int, int], ...]
    pose: PoseScan | None = None
    #: The clock's longest interval (ns).
    max_interval: int = 0

    def scored_any(self, warmup_s: float) -> bool:
        """Whether a sample is scored after ``warmup_s``: ``np.any`` of
        :func:`~testbench.evaluation.recording_report.scored_mask` (a pose topic's reference valid
        inside its time range only)."""
        if self.pose is None:
            return super().scored_any(warmup_s)
        t0 = int(self.recording.time_ns[0])
        w = int(round(warmup_s * 1e9))
        assert self.pose.first_stamp is not None and self.pose.last_stamp is not None
        a, b = max(self.pose.first_stamp, t0 + w), self.pose.last_stamp
        stamps = _stamp_blocks(self.path, self.fmt, self.topic, self.time)
        return _any_stamp_in(a, b, t0, self.last_stamp, self.max_interval, stamps)

    def _chunk(self, block: _Decoded, q: NDArray[np.float64] | None) -> Recording:
        """A chunk's Recording; ``q`` the pose topic's reference on it (else the Imu orientation's or
        none)."""
        body = self.report.body_frame
        m = len(block.t)
        if q is None:
            q = absent(m, 4)
            if self.reference is not None:
                q = attitude_to_ours(block.rows[:, 6:10], body, self.report.reference_nav)
        gyro, accel = body_to_ours(block.rows[:, 0:3], body), body_to_ours(block.rows[:, 3:6], body)
        return foreign_recording(block.t, gyro, accel, self.recording.metadata, q)

    def chunks(self, size: int) -> Iterator[tuple[Recording, float | NDArray[np.float64]]]:
        """Pass 2: the samples as chunks of ``size`` (the last shorter) with their ``dt``; the last
        chunk is held back until the stamps are checked against pass 1's."""
        changed = IngestError(f"{self.path}: the file changed while it was read; run again")
        if _signature(self.path) != self.signature:
            raise changed
        n = len(self.recording)
        done, crc, before = 0, 0, None
        last: Recording | None = None
        scratch = IngestReport(path=str(self.path), format=self.fmt)
        with open_bag(self.path, self.fmt, self.topic, scratch, "none") as bag:
            pose = self.pose
            if pose is None:
                blocks: Iterator[tuple[_Decoded, Any]] = (
                    (b, None) for b in imu_blocks(bag, self.time, size, others=False)
                )
            else:
                carry = PoseCarry(pose, self.report.body_frame, self.report.reference_nav)

                def gather(name: str, msg: Any, log_ns: int) -> None:
                    if name == pose.topic:
                        carry.add(msg, log_ns)

                imu = imu_blocks(bag, self.time, size, others=False, on_other=gather)
                blocks = carried(imu, carry, lambda b: b.t)
            for block, q in blocks:
                if last is not None:
                    yield last, self.dt(last.time_ns, before)
                    before = int(last.time_ns[-1])
                last = self._chunk(block, q)
                crc = stamps_crc(block.t, crc)
                done += len(block.t)
                if done > n:
                    raise changed
        if done != n or crc != self.pass1_crc or last is None:
            raise changed
        yield last, self.dt(last.time_ns, before)


def imu_blocks(
    bag: Bag,
    time: str,
    size: int,
    others: bool,
    on_other: Callable[[str, Any, int], None] | None = None,
) -> Iterator[_Decoded]:
    """The IMU topic's messages of an open bag (:func:`~testbench.recording.ingest_ros.open_bag`),
    decoded in blocks of ``size`` (the last shorter); ``others``: the other topics' messages decoded
    too (pass 1: a damaged one is refused as the whole-file reader refuses it), and handed to
    ``on_other(topic, message, log_ns)`` as they come."""
    decoder = _Decoder(bag, time)
    block = _Block()
    source: Iterator[tuple[str, Any, int]] = bag.messages if bag.raw is None else bag.raw.messages
    for name, item, log_ns in source:
        if name != bag.imu_topic:
            if (others or on_other is not None) and bag.raw is not None:
                item = bag.raw.decode(name, item)
            if on_other is not None:
                on_other(name, item, log_ns)
            continue
        block.add(item, log_ns)
        if len(block) == size:
            yield decoder.decode(block)
            block = _Block()
    if len(block):
        yield decoder.decode(block)


def open_ros_stream(
    path: str | Path,
    topic: str | None = None,
    *,
    time: str = "header",
    reference: str | None = None,
    csv: CsvOptions | None = None,
    body_frame: str | None = None,
    reference_nav: str = "enu",
    fix_time: bool = False,
    mag: str | None = None,
) -> tuple[RosStream | None, str | None]:
    """Pass 1 of a ROS bag (module docstring); the arguments are :func:`load_recording`'s.

    Returns
    -------
    stream : RosStream or None
        None: read the input whole (:func:`~testbench.recording.ingest.load_recording`).
    why : str or None
        Why a bag is not streamed (None for a CSV or a testbench file, and for a bag the whole-file
        reader will refuse).

    Raises
    ------
    IngestError
        What the whole-file reader raises for the bag, with its message, in its order.
    """
    p = Path(path)
    fmt = input_format(p, time, body_frame, reference_nav)
    if fmt == "mcap":
        if is_testbench_mcap(p):
            return None, None
        fmt = "mcap-ros2"
    if fmt not in STREAMED_FORMATS:
        return None, None
    if csv is not None and csv.rate_hz is not None:
        return None, "--rate"
    report = IngestReport(
        path=str(p),
        format=fmt,
        time_source=time,
        body_frame=body_frame or default_body(fmt),
        reference_nav=reference_nav,
    )
    if csv is not None and (csv.columns or csv.units):
        report.notes.append("CSV options ignored: the input is a ROS bag")
    signature = _signature(p)
    with open_bag(p, fmt, topic, report, mag) as bag:
        if bag.mag is not None:
            return None, f"a magnetometer topic ({bag.mag.topic})"
        poses = list(bag.pose_topics)
        if reference not in (None, "none", "imu", *poses):
            return None, None  # refused by the whole-file reader: no such pose topic
        named = (
            reference if reference in poses else (poses[0] if reference is None and len(poses) == 1 else None)
        )
        pose = None if named is None else PoseScan(named, bag.pose_topics[named], time)

        def gather(name: str, msg: Any, log_ns: int) -> None:
            if pose is not None and name == pose.topic:
                pose.add(msg, log_ns)

        scan = _Scan(pose)
        for block in imu_blocks(bag, time, BLOCK_MESSAGES, others=True, on_other=gather):
            scan.feed(block)
        decoder = bag.decoder
    report.details["decoder"] = decoder
    return scan.finish(p, fmt, topic, report, reference, poses, fix_time, signature, time)


class _Scan:
    """Pass 1's statistics of the IMU messages (module docstring), fed block by block."""

    def __init__(self, pose: PoseScan | None) -> None:
        self.pose = pose  # the pose topic that may be the reference (its own statistics)
        self.n = 0
        self.absent = [0, 0]  # messages marking angular_velocity / linear_acceleration absent
        self.frames: dict[str, int] = {}
        self.unusable = 0  # orientations marked present but NaN or not unit
        self.any_valid = False
        self.all_valid = True
        self.q0: NDArray[np.float64] | None = None
        self.same = True  # every orientation bit for bit the first
        self.clock = IntervalStats(first_stamps=True)
        self.crc = 0
        self.first: dict[str, tuple[int, NDArray[np.float64]]] = {}

    def feed(self, block: _Decoded) -> None:
        arr, t = block.rows, block.t
        for f, count in block.frames.items():
            self.frames[f] = self.frames.get(f, 0) + count
        self.absent[0] += int(np.count_nonzero(arr[:, 11] == -1.0))
        self.absent[1] += int(np.count_nonzero(arr[:, 12] == -1.0))
        q = arr[:, 6:10]
        marked = arr[:, 10] != -1.0
        unit = np.linalg.norm(q, axis=1) > 0.5
        valid = marked & unit
        self.unusable += int(np.count_nonzero(marked & ~unit))
        self.any_valid = self.any_valid or bool(np.any(valid))
        self.all_valid = self.all_valid and bool(np.all(valid))
        if self.q0 is None:
            self.q0 = q[0].copy()
        self.same = self.same and bool(np.all(q == self.q0))
        gyro, accel = arr[:, 0:3], arr[:, 3:6]
        for key, bad, values in (
            ("gyro finite", not np.isfinite(gyro).all(), gyro),
            ("accel finite", not np.isfinite(accel).all(), accel),
            ("gyro plausible", bool((np.abs(gyro) > GYRO_LIMIT_RAD_S).any()), gyro),
            ("accel plausible", bool((np.abs(accel) > ACCEL_LIMIT_M_S2).any()), accel),
        ):
            if bad and key not in self.first:
                self.first[key] = (self.n, values.copy())
        self.clock.feed(t)
        self.crc = stamps_crc(t, self.crc)
        self.n += len(t)

    def any_stamp(self, p: Path, fmt: str, topic: str | None, time: str, a: int, b: int) -> bool:
        """Whether an IMU stamp lies in ``[a, b]`` (:func:`_any_stamp_in`)."""
        clock = self.clock
        assert clock.first is not None and clock.last is not None
        stamps = _stamp_blocks(p, fmt, topic, time)
        return _any_stamp_in(a, b, clock.first, clock.last, _max_interval(clock), stamps)

    def finish(
        self,
        p: Path,
        fmt: str,
        topic: str | None,
        report: IngestReport,
        reference: str | None,
        poses: list[str],
        fix_time: bool,
        signature: tuple[tuple[str, int, int], ...],
        time: str,
    ) -> tuple[RosStream | None, str | None]:
        """The whole-file reader's checks and decisions, from the statistics, in its order."""
        n = self.n
        if any(self.absent) or len(self.frames) > 1 or n < 2:
            return None, None  # refused by the whole-file reader, with its message
        report.messages = n
        if self.frames:
            report.details["frame_id"] = next(iter(self.frames))
        report.notes += orientation_notes(self.unusable, self.any_valid, n)
        for key, what in (("gyro finite", "the gyro"), ("accel finite", "the accelerometer")):
            if key in self.first:
                check_finite_rows(p, what, self.first[key][1], "sample", offset=self.first[key][0], total=n)
        for key, what, limit, unit in (
            ("gyro plausible", "the gyro", GYRO_LIMIT_RAD_S, "rad/s"),
            ("accel plausible", "the accelerometer", ACCEL_LIMIT_M_S2, "m/s^2"),
        ):
            if key in self.first:
                lo, arr = self.first[key]
                check_plausible_rows(p, what, arr, limit, unit, "sample", offset=lo, total=n)
        clock = self.clock
        if clock.lowest is not None and clock.lowest < 0:
            return None, None
        if not clock.increasing:  # refused (regularise_time's message) or sorted by --fix-time: whole
            return None, "--fix-time sorted or dropped samples" if fix_time else None
        uniform = timing_report(clock, report, _stamp_blocks(p, fmt, topic, time))
        has_orientation = self.all_valid
        if reference in (None, "imu") and has_orientation and self.same:
            report.notes.append(placeholder_note(report.topic, n, reference))
            if reference is None:
                has_orientation = False
        if reference == "imu" and not has_orientation:
            return None, None  # refused: --reference imu without orientations
        ref = None
        report.reference = "none"
        pose = self.pose
        use_pose = pose is not None and (
            reference == pose.topic or (reference is None and not has_orientation)
        )
        if use_pose:  # a pose topic (named, or the only one): its checks, then in the chunks
            assert pose is not None
            pose.flush()
            if pose.count == 0 or pose.first_bad is not None:
                return None, None  # refused by the whole-file reader, with its message
            if not pose.increasing:
                return None, f"reference topic {pose.topic}: its {time} times are not strictly increasing"
            if pose.count > 1 and pose.constant:
                report.notes.append(constant_reference_note(pose.topic, pose.count))
            assert pose.first_stamp is not None and pose.last_stamp is not None
            if not self.any_stamp(p, fmt, topic, time, pose.first_stamp, pose.last_stamp):
                return None, None  # refused: it does not overlap the IMU samples
            report.reference = f"{pose.topic} ({pose.msgtype})"
        elif reference != "none" and has_orientation:  # the Imu orientation: in the chunks
            report.reference = f"{report.topic} orientation"
        elif reference is None and poses:
            report.notes.append(several_poses_note(poses))
        if report.reference != "none":
            ref = Reference(report.reference, absent(n, 4), np.broadcast_to(True, (n,)), in_chunks=True)
        metadata = recording_metadata(p, report, ref is not None)
        assert clock.first is not None and clock.last is not None
        first_stamp = np.broadcast_to(np.int64(clock.first), (n,))
        skeleton = foreign_recording(first_stamp, absent(n, 3), absent(n, 3), metadata)
        stream = RosStream(
            path=p,
            report=report,
            recording=skeleton,
            uniform_dt=uniform,
            pass1_crc=self.crc,
            last_stamp=clock.last,
            reference=ref,
            fmt=fmt,
            topic=topic,
            time=time,
            signature=signature,
            pose=pose if use_pose else None,
            max_interval=_max_interval(clock),
        )
        return stream, None


def _max_interval(clock: IntervalStats) -> int:
    values, _ = clock.distinct()
    return int(values[-1]) if len(values) else 0


def _any_stamp_in(
    a: int, b: int, first: int, last: int, longest: int, stamps: Iterator[NDArray[np.int64]]
) -> bool:
    """Whether a strictly increasing clock from ``first`` to ``last`` whose longest interval is
    ``longest`` has a stamp in ``[a, b]``: decided from those when it can be (an end inside, or a
    span no interval can jump), else from the ``stamps`` (a lazy pass over the bag)."""
    a, b = max(a, first), min(b, last)
    if a > b:
        return False
    if a == first or b == last or b - a >= longest:
        return True
    return any(bool(np.any((t >= a) & (t <= b))) for t in stamps)


def _stamp_blocks(p: Path, fmt: str, topic: str | None, time: str) -> Iterator[NDArray[np.int64]]:
    """The IMU stamps again, block by block (read only when the clock has gaps: their positions)."""
    scratch = IngestReport(path=str(p), format=fmt)
    with open_bag(p, fmt, topic, scratch, "none") as bag:
        for block in imu_blocks(bag, time, BLOCK_MESSAGES, others=False):
            yield block.t
