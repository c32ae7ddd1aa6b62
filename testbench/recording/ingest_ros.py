"""Readers of ROS bags for :func:`testbench.recording.ingest.load_recording`.

- ROS 2 MCAP: mcap-ros2-support's decoder over the ``mcap`` reader (CRCs checked).
- ROS 2 sqlite3 (``.db3`` or its bag directory) and ROS 1 ``.bag``: rosbags' ``AnyReader``.

Both need the ``ros`` extra (``pip install 'mems-turntable-testbench[ros]'``); without it the error
says so. The IMU topic is ``sensor_msgs/msg/Imu``; reference candidates are the topics of
:data:`POSE_TYPES`; the magnetometer a ``sensor_msgs/msg/MagneticField`` topic
(:mod:`testbench.recording.ingest_mag`, put on the IMU's samples as ``RawImu.mag``). Stamps are
``header.stamp`` (sec, nanosec) and the record's log time.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from testbench.recording.ingest import IngestError, IngestReport, RawImu, RawPose, detect_format
from testbench.recording.ingest_mag import MagCollect, mag_on_imu, select_mag

IMU_TYPE = "sensor_msgs/msg/Imu"
#: Reference attitude message types and how to reach their quaternion.
POSE_TYPES: dict[str, Callable[[Any], Any]] = {
    "geometry_msgs/msg/PoseStamped": lambda m: m.pose.orientation,
    "geometry_msgs/msg/QuaternionStamped": lambda m: m.quaternion,
    "geometry_msgs/msg/PoseWithCovarianceStamped": lambda m: m.pose.pose.orientation,
    "geometry_msgs/msg/TransformStamped": lambda m: m.transform.rotation,
    "nav_msgs/msg/Odometry": lambda m: m.pose.pose.orientation,
}
TESTBENCH_RECORDS = (b"testbench.run", b"testbench.status")


def _normalise(msgtype: str) -> str:
    """``sensor_msgs/Imu`` (ROS 1 style) -> ``sensor_msgs/msg/Imu``."""
    parts = msgtype.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else msgtype


def _need(module: str) -> None:
    raise IngestError(
        f"reading ROS bags needs {module}: pip install 'mems-turntable-testbench[ros]' "
        "(mcap-ros2-support and rosbags)"
    )


def is_testbench_mcap(path: Path) -> bool:
    """Whether an MCAP file was written by testbench (its ``testbench.run`` / ``status`` records)."""
    from mcap.reader import make_reader

    try:
        with path.open("rb") as fh:
            names = {m.name for m in make_reader(fh).iter_metadata()}
        return any(n.encode() in TESTBENCH_RECORDS for n in names)
    except Exception:  # no summary (a cut file): the run record is written before any message
        with path.open("rb") as fh:
            head = fh.read(1 << 20)
        return TESTBENCH_RECORDS[0] in head


def _select(path: Path, types: dict[str, str], topic: str | None, report: IngestReport) -> str:
    """The IMU topic: ``topic`` (checked) or the only ``sensor_msgs/msg/Imu`` topic."""
    imus = sorted(t for t, ty in types.items() if ty == IMU_TYPE)
    listing = ", ".join(f"{t} ({ty})" for t, ty in sorted(types.items())) or "none"
    if topic is not None:
        if topic not in types:
            raise IngestError(f"{path}: topic {topic} not found (topics: {listing})")
        if types[topic] != IMU_TYPE:
            raise IngestError(f"{path}: topic {topic} has type {types[topic]}, not {IMU_TYPE}")
        chosen = topic
    elif not imus:
        raise IngestError(f"{path}: no {IMU_TYPE} topic (topics: {listing})")
    elif len(imus) > 1:
        raise IngestError(f"{path}: several {IMU_TYPE} topics ({', '.join(imus)}); choose one with --topic")
    else:
        chosen = imus[0]
    report.topic, report.msgtype = chosen, IMU_TYPE
    return chosen


def imu_row(msg: Any) -> tuple[float, ...]:
    """An Imu message's 13 numbers: gyro (3), accelerometer (3), orientation ``w, x, y, z``, and
    ``covariance[0]`` of the orientation, angular velocity and linear acceleration."""
    w, a, o = msg.angular_velocity, msg.linear_acceleration, msg.orientation
    cov0 = float(msg.orientation_covariance[0])
    wcov0 = float(msg.angular_velocity_covariance[0])
    acov0 = float(msg.linear_acceleration_covariance[0])
    return (w.x, w.y, w.z, a.x, a.y, a.z, o.w, o.x, o.y, o.z, cov0, wcov0, acov0)


def pose_row(msgtype: str, msg: Any) -> tuple[float, float, float, float]:
    """A reference message's quaternion ``w, x, y, z`` (``msgtype`` one of :data:`POSE_TYPES`)."""
    q = POSE_TYPES[msgtype](msg)
    return (q.w, q.x, q.y, q.z)


def stamp_ns(msg: Any) -> int:
    """A message's ``header.stamp`` in integer ns."""
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def orientation_notes(unusable: int, any_valid: bool, n: int) -> list[str]:
    """The ingest report's note on ``unusable`` of ``n`` Imu orientations marked as present
    (``orientation_covariance[0]`` not -1) but NaN or not a unit quaternion (none when there are none)."""
    if unusable and any_valid:
        return [
            f"{unusable} of {n} Imu orientations are NaN or not a unit quaternion although "
            "orientation_covariance[0] is not -1: they are not used as a reference"
        ]
    if unusable:
        return [
            f"the Imu orientations are NaN or not a unit quaternion in all {n} messages "
            "(orientation_covariance[0] is not -1): no reference from them"
        ]
    return []


class _Collect:
    """Accumulates decoded messages of the IMU topic and of every pose topic."""

    def __init__(self, imu_topic: str, pose_topics: dict[str, str], mag: MagCollect | None = None) -> None:
        self.imu_topic = imu_topic
        self.pose_topics = pose_topics
        self.mag = mag
        self.rows: list[tuple[float, ...]] = []
        self.frames: dict[str, int] = {}
        self.stamps: list[int] = []
        self.logs: list[int] = []
        self.poses: dict[str, tuple[list[tuple[float, ...]], list[int], list[int]]] = {
            t: ([], [], []) for t in pose_topics
        }

    def add(self, topic: str, msg: Any, log_ns: int) -> None:
        if topic == self.imu_topic:
            self.rows.append(imu_row(msg))
            frame = str(msg.header.frame_id)
            self.frames[frame] = self.frames.get(frame, 0) + 1
            self.stamps.append(stamp_ns(msg))
            self.logs.append(int(log_ns))
        elif self.mag is not None and topic == self.mag.topic:
            self.mag.add(msg, log_ns)
        elif topic in self.poses:
            rows, stamps, logs = self.poses[topic]
            rows.append(pose_row(self.pose_topics[topic], msg))
            stamps.append(stamp_ns(msg))
            logs.append(int(log_ns))

    def result(self, report: IngestReport) -> tuple[RawImu, list[RawPose]]:
        arr = np.asarray(self.rows, dtype=np.float64).reshape(-1, 13)
        report.messages = len(arr)
        where = report.path
        for col, field in ((11, "angular_velocity"), (12, "linear_acceleration")):
            absent = arr[:, col] == -1.0  # REP 145: covariance[0] = -1 means "no such data here"
            if np.any(absent):
                k = int(np.argmax(absent))
                raise IngestError(
                    f"{where}: {int(absent.sum())} of {len(arr)} messages on {self.imu_topic} mark "
                    f"{field} as absent ({field}_covariance[0] = -1, REP 145; first: message {k}); "
                    "their values are not data"
                )
        if len(self.frames) > 1:
            names = ", ".join(f"{f!r} ({n})" for f, n in sorted(self.frames.items())[:3])
            raise IngestError(
                f"{where}: topic {self.imu_topic} carries {len(self.frames)} frame_ids ({names}): "
                "two sensors on one topic? record one sensor per topic"
            )
        if self.frames:
            report.details["frame_id"] = next(iter(self.frames))  # the outputs' frame_id (process)
        q = arr[:, 6:10]
        marked = arr[:, 10] != -1.0
        norm = np.linalg.norm(q, axis=1)
        valid = marked & (norm > 0.5)
        unusable = int(np.count_nonzero(marked & ~(norm > 0.5)))
        report.notes += orientation_notes(unusable, bool(np.any(valid)), len(arr))
        raw = RawImu(
            gyro=arr[:, 0:3],
            accel=arr[:, 3:6],
            header_ns=np.asarray(self.stamps, dtype=np.int64),
            log_ns=np.asarray(self.logs, dtype=np.int64),
            orientation=q,
            orientation_valid=valid,
        )
        if self.mag is not None:
            t = raw.header_ns if report.time_source == "header" else raw.log_ns
            assert t is not None
            raw.mag = mag_on_imu(Path(report.path), self.mag, t, report.details.get("frame_id"), report)
        poses = [
            RawPose(
                topic=t,
                msgtype=self.pose_topics[t],
                quaternion=np.asarray(rows, dtype=np.float64).reshape(-1, 4),
                header_ns=np.asarray(stamps, dtype=np.int64),
                log_ns=np.asarray(logs, dtype=np.int64),
            )
            for t, (rows, stamps, logs) in self.poses.items()
        ]
        return raw, poses


@dataclass
class Bag:
    """An open bag (:func:`open_bag`): the topics chosen and their messages in the reader's order."""

    imu_topic: str
    pose_topics: dict[str, str]
    mag: MagCollect | None
    #: ``(topic, decoded message, log time in ns)``, each message of the topics read, once.
    messages: Iterator[tuple[str, Any, int]]
    #: ``mcap-ros2-support`` or ``rosbags`` (the ingest report's ``decoder``).
    decoder: str
    #: A ROS 2 bag's messages undecoded (an MCAP's records' bytes, CRCs checked; a sqlite3 bag's
    #: rows), for a reader that decodes blocks itself (:mod:`testbench.recording.ingest_ros_stream`);
    #: None for a ROS 1 bag.
    raw: RawBag | None = None


@dataclass
class RawBag:
    """An open ROS 2 bag's messages as bytes, in the order of :attr:`Bag.messages`, and their decoder."""

    #: ``(topic, CDR bytes, log time in ns)`` of the topics read; iterate instead of ``Bag.messages``.
    messages: Iterator[tuple[str, bytes, int]]
    #: Each topic's schema text (``ros2msg``, the bag's own definition).
    schema_texts: dict[str, str]
    #: ``decode(topic, data)``: as :attr:`Bag.messages` decodes it, errors the same IngestError
    #: (a rosbags bag's: raised inside :func:`open_bag`'s context, which turns them into it).
    decode: Callable[[str, bytes], Any]


def read_ros(
    path: Path, fmt: str, topic: str | None, report: IngestReport, mag: str | None = None
) -> tuple[RawImu, list[RawPose]]:
    """Read the IMU topic, every pose topic and the magnetometer topic (``mag``: ``--mag``, see
    :func:`testbench.recording.ingest_mag.select_mag`) of a ROS bag (``fmt`` from :func:`detect_format`)."""
    with open_bag(path, fmt, topic, report, mag) as bag:
        collect = _Collect(bag.imu_topic, bag.pose_topics, bag.mag)
        for name, msg, log_ns in bag.messages:
            collect.add(name, msg, log_ns)
    report.details["decoder"] = bag.decoder
    return collect.result(report)


@contextmanager
def open_bag(
    path: Path, fmt: str, topic: str | None, report: IngestReport, mag: str | None = None
) -> Iterator[Bag]:
    """A ROS bag opened, its IMU topic chosen (``topic``, checked; it fills ``report.topic``), its pose
    topics and magnetometer topic found; :attr:`Bag.messages` iterates their messages once. Every
    reader's error is an :class:`IngestError` (:func:`read_ros`, and each pass of a streamed bag:
    :mod:`testbench.recording.ingest_ros_stream`)."""
    if fmt == "mcap-ros2":
        with _open_mcap(path, topic, report, mag) as bag:
            yield bag
    else:
        with _open_rosbags(path, fmt, topic, report, mag) as bag:
            yield bag


def _mag_collect(
    path: Path, types: dict[str, str], mag: str | None, report: IngestReport
) -> MagCollect | None:
    chosen = select_mag(path, types, mag, report)
    return None if chosen is None else MagCollect(chosen, explicit=mag is not None)


@contextmanager
def _open_mcap(path: Path, topic: str | None, report: IngestReport, mag: str | None = None) -> Iterator[Bag]:
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    from testbench.recording.mcap_order import file_order_messages, in_log_time_order

    try:
        from mcap_ros2.decoder import DecoderFactory
    except ImportError:
        _need("mcap-ros2-support")
    with path.open("rb") as fh:
        try:
            reader = make_reader(fh, validate_crcs=True, decoder_factories=[DecoderFactory()])
            summary = reader.get_summary()
        except (McapError, EOFError, ValueError) as exc:
            raise IngestError(
                f"{path}: truncated or damaged MCAP file ({type(exc).__name__}: {exc})"
            ) from None
        if summary is None:
            raise IngestError(f"{path}: MCAP file without a summary (truncated?); cannot be read")
        types: dict[str, str] = {}
        for channel in summary.channels.values():
            schema = summary.schemas.get(channel.schema_id)
            types[channel.topic] = _normalise(schema.name) if schema is not None else "(no schema)"
        chosen = _select(path, types, topic, report)
        enc = summary.channels[
            next(k for k, c in summary.channels.items() if c.topic == chosen)
        ].message_encoding
        if enc != "cdr":
            raise IngestError(f"{path}: topic {chosen} is encoded as {enc!r}, not ROS 2 CDR")
        pose_topics = {
            t: ty
            for t, ty in types.items()
            if ty in POSE_TYPES
            and summary.channels[
                next(k for k, c in summary.channels.items() if c.topic == t)
            ].message_encoding
            == "cdr"
        }
        mags = _mag_collect(path, types, mag, report)
        if mags is not None:
            cid = next(k for k, c in summary.channels.items() if c.topic == mags.topic)
            if summary.channels[cid].message_encoding != "cdr":
                raise IngestError(f"{path}: magnetometer topic {mags.topic} is not encoded as ROS 2 CDR")
        wanted = [chosen, *pose_topics, *([mags.topic] if mags is not None else [])]

        damaged = (McapError, EOFError, ValueError, KeyError, IndexError, struct.error)
        # the file's order where it is the log-time order (mcap_order: the same sequence, no heap)
        ids = [k for k, c in summary.channels.items() if c.topic in wanted]
        file_order = in_log_time_order(fh, summary, ids)

        def messages() -> Iterator[tuple[str, Any, int]]:
            try:
                for _schema, channel, message, msg in reader.iter_decoded_messages(topics=wanted):
                    yield channel.topic, msg, message.log_time
            except damaged as exc:
                raise IngestError(  # struct.error: a CDR payload cut short (the decoder reads past its end)
                    f"{path}: truncated or damaged MCAP file ({type(exc).__name__}: {exc})"
                ) from None

        def raw() -> Iterator[tuple[str, bytes, int]]:
            try:
                undecoded = (
                    file_order_messages(fh, summary, ids)
                    if file_order
                    else ((c, m) for _s, c, m in reader.iter_messages(topics=wanted))
                )
                for channel, message in undecoded:
                    yield channel.topic, message.data, message.log_time
            except damaged as exc:
                raise IngestError(
                    f"{path}: truncated or damaged MCAP file ({type(exc).__name__}: {exc})"
                ) from None

        by_topic: dict[str, Any] = {}
        for c in summary.channels.values():
            by_topic.setdefault(c.topic, c)
        one_each = len(by_topic) == len(summary.channels)  # else a topic's decoder is per channel
        decoders: dict[str, Callable[[bytes], Any]] = {}

        def decode(name: str, data: bytes) -> Any:  # as iter_decoded_messages: one decoder a channel
            try:
                if name not in decoders:
                    channel = by_topic[name]
                    made = DecoderFactory().decoder_for(
                        channel.message_encoding, summary.schemas.get(channel.schema_id)
                    )
                    if made is None:
                        raise McapError(f"no decoder for {channel.message_encoding} on {name}")
                    decoders[name] = made
                return decoders[name](data)
            except damaged as exc:
                raise IngestError(
                    f"{path}: truncated or damaged MCAP file ({type(exc).__name__}: {exc})"
                ) from None

        texts = {}
        for name in wanted:
            schema = summary.schemas.get(by_topic[name].schema_id)
            texts[name] = bytes(schema.data).decode("utf-8", "replace") if schema is not None else ""
        fast = RawBag(raw(), texts, decode) if one_each else None
        yield Bag(chosen, pose_topics, mags, messages(), "mcap-ros2-support", fast)


def _rosbags_paths(path: Path, fmt: str) -> list[Path]:
    if fmt == "sqlite" and (path.parent / "metadata.yaml").is_file():
        return [path.parent]
    return [path]


def any_reader(paths: list[Path]) -> Any:
    """rosbags' ``AnyReader`` of ``paths``, a ROS 1 bag's reader holding no message index where the
    bag is in time order (:class:`~testbench.recording.ros1_index.TimeOrderedReader1`: the same
    messages in the same order)."""
    from rosbags.highlevel import AnyReader

    reader = AnyReader(paths)
    if not reader.is2:  # its constructor made (and checked) rosbags' readers; these open instead
        from testbench.recording.ros1_index import TimeOrderedReader1

        reader.readers = [TimeOrderedReader1(p) for p in paths]
    return reader


@contextmanager
def _open_rosbags(
    path: Path, fmt: str, topic: str | None, report: IngestReport, mag: str | None = None
) -> Iterator[Bag]:
    try:
        from rosbags.highlevel import AnyReaderError
    except ImportError:
        _need("rosbags")
    try:
        with any_reader(_rosbags_paths(path, fmt)) as reader:
            types = {c.topic: _normalise(c.msgtype) for c in reader.connections}
            chosen = _select(path, types, topic, report)
            pose_topics = {t: ty for t, ty in types.items() if ty in POSE_TYPES}
            mags = _mag_collect(path, types, mag, report)
            topics = (chosen, *pose_topics, *([mags.topic] if mags is not None else []))
            wanted: Iterable[Any] = [c for c in reader.connections if c.topic in topics]

            def messages() -> Iterator[tuple[str, Any, int]]:
                for conn, log_ns, data in reader.messages(connections=wanted):
                    yield conn.topic, reader.deserialize(data, conn.msgtype), log_ns

            def raw() -> Iterator[tuple[str, bytes, int]]:
                for conn, log_ns, data in reader.messages(connections=wanted):
                    yield conn.topic, data, log_ns

            conns = {c.topic: c for c in wanted}
            texts = {t: str(getattr(c.msgdef, "data", "") or "") for t, c in conns.items()}
            cdr = len(conns) == len(wanted) and all(  # one connection a topic, each CDR: ROS 2
                getattr(c.ext, "serialization_format", None) == "cdr" for c in wanted
            )
            fast = RawBag(raw(), texts, lambda t, d: reader.deserialize(d, conns[t].msgtype)) if cdr else None
            yield Bag(chosen, pose_topics, mags, messages(), "rosbags", fast)
    except IngestError:
        raise
    except AnyReaderError as exc:
        raise IngestError(f"{path}: cannot read the bag ({exc})") from None
    except Exception as exc:  # a damaged database or bag: rosbags raises several kinds
        raise IngestError(f"{path}: truncated or damaged bag ({type(exc).__name__}: {exc})") from None


def foreign_recording(path: Path) -> bool:
    """Whether ``path`` is a recording ``testbench process`` reads but the other commands do not
    (a ROS bag, a CSV or an MCAP not written by testbench); False for anything else.

    Light on purpose: ``testbench run`` asks it first, and the ``process`` command's module
    (matplotlib included) is not imported for that."""
    try:  # only a readable regular file can be a recording; anything else is the caller's to report
        if not path.is_file():
            return False
        fmt = detect_format(path)
    except (IngestError, OSError, ValueError):
        return False
    if fmt == "mcap":
        return not is_testbench_mcap(path)
    if fmt == "csv":
        return path.suffix.lower() in (".csv", ".tsv")
    return True
