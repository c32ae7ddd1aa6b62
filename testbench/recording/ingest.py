"""Recordings in: a user's own IMU log as a :class:`~testbench.core.samples.Recording`.

:func:`load_recording` is the one entry point (``testbench process``, ``testbench allan``). It reads

- a ROS 2 bag in MCAP (``sensor_msgs/msg/Imu``, decoded with mcap-ros2-support),
- a ROS 2 sqlite3 bag (a ``.db3`` file or its bag directory) or a ROS 1 ``.bag`` (rosbags' ``AnyReader``),
- a CSV file as recorders write it (:class:`CsvOptions`, :mod:`testbench.recording.ingest_csv`),
- a testbench MCAP (``testbench simulate`` / ``run`` / ``process`` output, through the reader),

and returns the recording, the reference attitude when there is one (:class:`Reference`) and an
:class:`IngestReport` saying what was read and how time was handled. Every problem that makes the
input unusable raises :class:`IngestError` (exit code 2) with one line naming the file and the
problem: no IMU topic, an ambiguous or wrong-typed topic, a NaN row, unsorted or repeated stamps,
no samples, a truncated or unreadable file, a CSV column that does not fit.

Time (:func:`regularise_time`): ROS messages carry a header stamp (the sensor's time) and a log time
(when the recorder received it); ``time="header"`` (default) uses the stamps, ``time="log"`` the log
times. Stamps must increase strictly; with ``fix_time`` unsorted samples are sorted (stable) and
repeated stamps dropped (the first kept), and both are counted in the report. Gaps (an interval
above 1.5x the median) are kept and reported (count, longest, where); the estimators get the true
interval of every sample, so a gap is bridged by the filters (``filters`` ``max_dt``; the peers
take it as one step), not hidden. A CSV has one time column (``time="log"`` is refused for it);
``CsvOptions.rate_hz`` (``--rate``) replaces the stamps by ``t0 + k / rate`` for a CSV and a bag
alike (:func:`fixed_rate`). docs/real_clocks.md has the whole story.

No truth is invented: a foreign recording has no simulated truth, so its Recording says so
(:attr:`Recording.truth` ``"reference"`` or ``"none"``, also in the run metadata ``truth``, with
``source = "recording"`` and ``reference``): ``quaternion`` is the reference (NaN outside its time
range), NaN without one; ``body_rate``, ``specific_force`` and the
joint arrays are NaN. The MCAP writer writes only what is real (``/imu/raw``, the reference on
``/attitude/reference``, the estimates; no ``/imu/truth``, ``/attitude/truth``, ``/joints``).
"""

from __future__ import annotations

import dataclasses
import os
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from filters.conventions import BODY_FRAMES, NAV_FRAMES, attitude_to_ours, body_to_ours
from testbench.core.errors import TestbenchError
from testbench.core.samples import Recording
from testbench.core.validate import ACCEL_LIMIT_M_S2, GYRO_LIMIT_RAD_S
from testbench.recording.foreign import absent, foreign_recording, recording_metadata
from testbench.recording.intervals import GAP_FACTOR, GAPS_LISTED, timing  # noqa: F401 (re-exported)

FloatArray = NDArray[np.float64]

#: ``time=``: header stamps or log (receive) times.
TIME_SOURCES = ("header", "log")
MCAP_MAGIC = b"\x89MCAP0\r\n"
SQLITE_MAGIC = b"SQLite format 3\x00"
ROS1_MAGIC = b"#ROSBAG V2.0"


class IngestError(TestbenchError):
    """A recording that cannot be used as given (the message names the file and the problem)."""


@dataclass
class CsvOptions:
    """How to read a CSV file (:mod:`testbench.recording.ingest_csv`).

    Attributes
    ----------
    columns : dict of str to str
        Role -> header name or 0-based column index (as text). Roles: ``time``, ``gx``, ``gy``,
        ``gz`` (gyro), ``ax``, ``ay``, ``az`` (accelerometer), ``qw``, ``qx``, ``qy``, ``qz``
        (a reference attitude, optional). Roles not given are found by header name
        (``gyro_x``, ``wx``, ``angular_velocity_x``, ``acc_x``, ``timestamp`` ...).
    units : dict of str to str
        Role or group (``gyro``, ``accel``, ``time``) -> unit: ``rad/s`` | ``deg/s``, ``m/s^2`` | ``g``,
        ``s`` | ``ms`` | ``us`` | ``ns``. Default: a unit written in the header (``gx [deg/s]``,
        ``acc_x_g``, ``time_ms``), else rad/s, m/s^2, s.
    rate_hz : float or None
        A fixed sample rate instead of a time column (the first sample at t = 0).
    delimiter : str or None
        Field separator; None: sniffed from the header (``,``, ``;``, tab or spaces).
    mag : bool
        Read the magnetometer columns (roles ``mx``, ``my``, ``mz``; units ``mag=uT|gauss|nT|T|mG``,
        required: :mod:`testbench.recording.ingest_csv_mag`); False (``--mag none``): ignore them.
    """

    columns: dict[str, str] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)
    rate_hz: float | None = None
    delimiter: str | None = None
    mag: bool = True


@dataclass
class RawImu:
    """IMU samples as a reader found them (file order, the file's own axes and units made SI).

    ``orientation`` (N, 4) scalar first with ``orientation_valid`` (N,) when the IMU messages carry
    one (REP-145: ``orientation_covariance[0] == -1`` means none). ``mag`` (N, 3): the magnetometer
    on the same samples (tesla, the file's body axes), when the recording has one (issue 26).
    """

    gyro: FloatArray
    accel: FloatArray
    header_ns: NDArray[np.int64] | None
    log_ns: NDArray[np.int64] | None
    orientation: FloatArray | None = None
    orientation_valid: NDArray[np.bool_] | None = None
    mag: FloatArray | None = None
    details: dict[str, Any] = field(default_factory=dict)


@dataclass
class RawPose:
    """Attitude samples of a reference topic (PoseStamped, QuaternionStamped, ...), file order."""

    topic: str
    msgtype: str
    quaternion: FloatArray
    header_ns: NDArray[np.int64] | None
    log_ns: NDArray[np.int64] | None


@dataclass
class Reference:
    """A reference attitude on the recording's samples, in our frames (``q_b^n``, ENU, rfu body).

    Attributes
    ----------
    source : str
        Where it came from (``/imu orientation``, a pose topic, ``simulated truth``).
    quaternion : (N, 4)
        Reference ``q_b^n`` at each IMU sample (slerp-interpolated for a pose topic).
    valid : (N,) bool
        Samples inside the reference's time range (only those are scored).
    heading_observable : bool
        True for simulated truth (our estimators and it share the nav frame); False for a foreign
        reference, whose heading has an arbitrary offset from ours (removed before scoring).
    in_chunks : bool
        The quaternions are not held here (``quaternion`` is a placeholder): each chunk's
        ``Recording.quaternion`` is the reference on its samples (a streamed CSV's,
        :mod:`testbench.recording.ingest_csv_stream`; the scorer takes it from the chunks).
    """

    source: str
    quaternion: FloatArray
    valid: NDArray[np.bool_]
    heading_observable: bool = False
    in_chunks: bool = False


@dataclass
class IngestReport:
    """What :func:`load_recording` read and did (JSON-ready; printed in the process report)."""

    path: str
    format: str
    topic: str | None = None
    msgtype: str | None = None
    time_source: str = "header"
    body_frame: str = "rfu"
    reference_nav: str = "enu"
    reference: str = "none"
    samples: int = 0
    messages: int = 0
    start_s: float = 0.0
    duration_s: float = 0.0
    rate_hz: float = 0.0
    uniform: bool = True
    dt_median_s: float = 0.0
    dt_jitter_s: float = 0.0
    gaps: int = 0
    gap_max_s: float = 0.0
    gap_total_s: float = 0.0
    #: Where the gaps are: seconds from the first sample to the sample *before* each gap (the
    #: first :data:`GAPS_LISTED`), and to the one before the longest.
    gap_at_s: list[float] = field(default_factory=list)
    gap_longest_at_s: float = 0.0
    reordered: int = 0
    duplicates_dropped: int = 0
    notes: list[str] = field(default_factory=list)
    details: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__ if not k.startswith("_")}

    @property
    def dt(self) -> float | FloatArray:
        """What the estimators get: the scalar interval of a uniform recording, else per sample."""
        return self._dt

    _dt: Any = field(default=0.0, repr=False)


def detect_format(path: Path) -> str:
    """``mcap``, ``sqlite``, ``ros1``, ``rosbag2-dir`` or ``csv``, from the first bytes (not the name)."""
    try:
        is_dir = path.is_dir()
    except OSError as exc:  # a name too long, a loop of links
        raise IngestError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if is_dir:
        if (path / "metadata.yaml").is_file():
            return "rosbag2-dir"
        raise IngestError(f"{path}: a directory without metadata.yaml is not a ROS 2 bag")
    try:  # O_NONBLOCK + fstat: a FIFO or a device is refused, never waited on or read without end
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise IngestError(f"{path}: cannot read ({exc.strerror or exc})") from None
    with os.fdopen(fd, "rb") as fh:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise IngestError(f"{path}: not a regular file (a FIFO, device or socket)")
        try:
            head = fh.read(16)
        except OSError as exc:
            raise IngestError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if not head:
        raise IngestError(f"{path}: empty file")
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    if head.startswith(SQLITE_MAGIC):
        return "sqlite"
    if head.startswith(ROS1_MAGIC):
        return "ros1"
    if b"\x00" in head:
        raise IngestError(f"{path}: not an MCAP, ROS bag or CSV file (binary content)")
    return "csv"


#: Rows checked at a time by :func:`check_finite_rows` / :func:`check_plausible_rows` (their
#: temporaries stay small for a long recording).
CHECK_BLOCK_ROWS = 1 << 16


def _first_row(arr: FloatArray, bad_rows: Any) -> int | None:
    """The first row of ``arr`` for which ``bad_rows(block)`` (a bool per row) is true, block by block."""
    for lo in range(0, len(arr), CHECK_BLOCK_ROWS):
        bad = bad_rows(arr[lo : lo + CHECK_BLOCK_ROWS])
        if np.any(bad):
            return lo + int(np.argmax(bad))
    return None


def check_finite_rows(
    path: Path, what: str, arr: FloatArray, where: str = "sample", offset: int = 0, total: int = 0
) -> None:
    """Refuse a NaN or infinite value, naming the first sample (or CSV row) that has one (``arr``:
    rows ``offset ..`` of ``total`` (a streamed CSV's block); default: the whole recording)."""
    k = _first_row(arr, lambda b: ~np.isfinite(b).reshape(len(b), -1).all(axis=1))
    if k is not None:
        raise IngestError(
            f"{path}: {what} has a non-finite value at {where} {offset + k} (of {total or len(arr)}); "
            "drop or fill such rows"
        )


def check_plausible_rows(
    path: Path,
    what: str,
    arr: FloatArray,
    limit: float,
    unit: str,
    where: str,
    offset: int = 0,
    total: int = 0,
) -> None:
    """Refuse a sensor value beyond ``limit`` (the recording-values policy,
    :data:`testbench.core.validate.GYRO_LIMIT_RAD_S` / ``ACCEL_LIMIT_M_S2``), naming the first sample."""
    k = _first_row(arr, lambda b: (np.abs(b) > limit).reshape(len(b), -1).any(axis=1))
    if k is not None:
        peak = float(np.abs(arr[k]).max())
        raise IngestError(
            f"{path}: {what} reads {peak:.4g} {unit} at {where} {offset + k} (of {total or len(arr)}), "
            f"beyond any MEMS sensor's range ({limit:g} {unit}); a corrupt value or a wrong unit"
        )


def _seconds(t_ns: int) -> str:
    """Integer ns as exact decimal seconds (no binary rounding of an epoch stamp)."""
    t = int(t_ns)
    sign, t = ("-", -t) if t < 0 else ("", t)
    return f"{sign}{t // 1_000_000_000}.{t % 1_000_000_000:09d}"


def regularise_time(
    path: Path, t_ns: NDArray[np.int64], fix_time: bool, report: IngestReport, what: str
) -> NDArray[np.int64]:
    """Check the sample times; return the index order to keep (sorted, repeats dropped if ``fix_time``).

    Fills the report's timing fields. Without ``fix_time`` an unsorted or repeated stamp raises
    :class:`IngestError` naming the first such sample.
    """
    n = len(t_ns)
    d = np.diff(t_ns)
    order = np.arange(n)
    if np.any(d <= 0):
        k = int(np.argmax(d <= 0)) + 1
        kind = "unsorted" if d[k - 1] < 0 else "repeated"
        if not fix_time:
            raise IngestError(
                f"{path}: {what} of sample {k} ({_seconds(t_ns[k])} s) is {kind}: it is "
                f"{'before' if kind == 'unsorted' else 'equal to'} the previous one "
                f"({_seconds(t_ns[k - 1])} s); --fix-time sorts and drops repeats"
                + (
                    ""
                    if report.time_source == "log" or report.format == "csv"
                    else ", --time log uses log times"
                )
            )
        order = np.argsort(t_ns, kind="stable")
        report.reordered = int(np.count_nonzero(order != np.arange(n)))
        ts = t_ns[order]
        keep = np.concatenate([[True], np.diff(ts) > 0])
        report.duplicates_dropped = int(np.count_nonzero(~keep))
        order = order[keep]
        if report.reordered:
            report.notes.append(f"{report.reordered} samples were out of time order and were sorted")
        if report.duplicates_dropped:
            report.notes.append(f"{report.duplicates_dropped} samples repeated a time stamp and were dropped")
    return order


def fixed_rate(path: Path, raw: RawImu, rate_hz: float, time: str, report: IngestReport) -> RawImu:
    """``--rate`` on a ROS bag, as on a CSV: sample ``k`` (message order) at ``t0 + k / rate``.

    ``t0`` is the first message's ``time`` stamp (so a reference topic still lines up); the
    stamps' median rate must agree with ``rate_hz`` within 1 % (else which one is right?), the
    same rules as the CSV reader's (:mod:`testbench.recording.ingest_csv`).
    """
    if not 0.1 <= rate_hz <= 100_000.0:  # inf and nan too: the option is wrong, not the data
        raise IngestError(f"--rate: expected a rate of 0.1 .. 100000 Hz, got {rate_hz!r}")
    t = _pick_time(path, raw.header_ns, raw.log_ns, time, "the IMU samples")
    d = np.diff(t)
    d = d[d > 0]
    if len(d):
        stamps = 1e9 / float(np.median(d))
        if abs(stamps - rate_hz) > 0.01 * rate_hz:
            raise IngestError(
                f"{path}: --rate {rate_hz:g} Hz disagrees with the {time} times "
                f"({stamps:.4g} samples/s); give one of them"
            )
    fixed = int(t[0]) + np.round(np.arange(len(t)) * (1e9 / rate_hz)).astype(np.int64)
    report.details["time"] = f"fixed rate {rate_hz:g} Hz from the first {time} time"
    report.notes.append(f"{time} times ignored (but the first): --rate given")
    if time == "header":
        return dataclasses.replace(raw, header_ns=fixed)
    return dataclasses.replace(raw, log_ns=fixed)


def interpolate_reference(
    t_ns: NDArray[np.int64], pose_t: NDArray[np.int64], pose_q: FloatArray
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Slerp reference attitudes onto ``t_ns``; outside the pose range hold the end value (invalid).

    scipy's ``Slerp`` takes float64 times: they are the stamps less the first pose's, subtracted in
    int64 first, so exact below 2**53 ns (104 days). Epoch nanoseconds themselves are 256 ns apart
    in float64 (two poses closer than that were one time to ``Slerp``, which refused them), and each
    sample's fraction between its two poses is then a ratio of exact differences, whatever the
    first key. So a stream that slerps a window of poses at a time gets the whole topic's bits,
    provided the window starts at a pose strictly before its first sample (or at the topic's first
    pose): ``Slerp`` puts a sample exactly on pose ``k > 0`` on the interval ``k-1 .. k`` at
    fraction 1, and a window starting at pose ``k`` would give it pose ``k`` itself, which can differ
    in the last bit.
    """
    from scipy.spatial.transform import Slerp

    from filters.conventions import from_rotation, to_rotation

    if len(pose_t) == 1:
        return np.tile(pose_q[0], (len(t_ns), 1)), t_ns == pose_t[0]
    origin = pose_t[0]
    slerp = Slerp((pose_t - origin).astype(np.float64), to_rotation(pose_q))
    tc = (np.clip(t_ns, pose_t[0], pose_t[-1]) - origin).astype(np.float64)
    valid = (t_ns >= pose_t[0]) & (t_ns <= pose_t[-1])
    return from_rotation(slerp(tc)), valid


def _pick_time(path: Path, raw_header: Any, raw_log: Any, time: str, what: str) -> NDArray[np.int64]:
    t = raw_header if time == "header" else raw_log
    if t is None:
        raise IngestError(f"{path}: {what} carry no {time} times")
    return np.asarray(t, dtype=np.int64)


def build_recording(
    path: Path,
    raw: RawImu,
    poses: list[RawPose],
    report: IngestReport,
    *,
    time: str,
    fix_time: bool,
    reference: str | None,
) -> tuple[Recording, Reference | None]:
    """Turn what a reader found into a Recording (our frames, sorted, checked) and its reference."""
    n = len(raw.gyro)
    if n == 0:
        raise IngestError(f"{path}: no IMU samples" + (f" on {report.topic}" if report.topic else ""))
    if n < 2:
        raise IngestError(f"{path}: only 1 IMU sample; at least 2 are needed")
    check_finite_rows(path, "the gyro", raw.gyro, "row" if report.format == "csv" else "sample")
    check_finite_rows(path, "the accelerometer", raw.accel, "row" if report.format == "csv" else "sample")
    where = "row" if report.format == "csv" else "sample"
    check_plausible_rows(path, "the gyro", raw.gyro, GYRO_LIMIT_RAD_S, "rad/s", where)
    check_plausible_rows(path, "the accelerometer", raw.accel, ACCEL_LIMIT_M_S2, "m/s^2", where)
    t_all = _pick_time(path, raw.header_ns, raw.log_ns, time, "the IMU samples")
    if np.any(t_all < 0):
        raise IngestError(f"{path}: negative sample time at sample {int(np.argmax(t_all < 0))}")
    order = regularise_time(path, t_all, fix_time, report, f"the {time} time")
    t_ns = t_all[order]
    if len(t_ns) < 2:
        raise IngestError(f"{path}: fewer than 2 distinct sample times")
    dt = timing(t_ns, report)
    report._dt = dt
    in_order = len(order) == n and bool(np.all(order[1:] > order[:-1]))  # nothing sorted or dropped
    gyro = body_to_ours(raw.gyro if in_order else raw.gyro[order], report.body_frame)
    raw.gyro = np.empty((0, 3))  # the reader's copy is not needed again: not held beside ours
    accel = body_to_ours(raw.accel if in_order else raw.accel[order], report.body_frame)
    raw.accel = np.empty((0, 3))
    mag = None
    if raw.mag is not None:
        check_finite_rows(path, "the magnetometer", raw.mag, where)
        mag = body_to_ours(raw.mag if in_order else raw.mag[order], report.body_frame)
        raw.mag = None
    ref = _reference(path, raw, order, poses, t_ns, report, time=time, choice=reference)
    m = len(t_ns)
    if ref is None:
        q = absent(m, 4)
    elif ref.valid.all():
        q = ref.quaternion  # the same values: not a second copy of a long recording
    else:  # outside the reference's time range there is none: NaN, not held values
        q = np.full((m, 4), np.nan)
        q[ref.valid] = ref.quaternion[ref.valid]
    metadata = recording_metadata(path, report, ref is not None)
    rec = foreign_recording(t_ns, gyro, accel, metadata, q, mag)
    return rec, ref


def _placeholder(q: FloatArray | None) -> bool:
    """Whether orientations ``q`` (N, 4) are one quaternion repeated bit for bit in every message: a
    driver's placeholder (an identity it always sends), not a measured attitude -- a real AHRS output
    changes in its last bits from sample to sample even at rest."""
    return q is not None and len(q) > 1 and bool(np.all(q == q[0]))


def placeholder_note(topic: str | None, n: int, choice: str | None) -> str:
    """The note on an Imu orientation that is a placeholder (:func:`_placeholder`) in all ``n`` messages:
    not used (``choice`` None, the default) or used as asked (``--reference imu``)."""
    what = (
        f"{topic} orientation is the same quaternion in all {n} messages "
        "(a driver's placeholder, not a measured attitude)"
    )
    if choice is None:
        return f"no reference used: {what}; --reference imu uses it anyway"
    return f"reference: {what}, used as asked (--reference imu)"


def several_poses_note(topics: list[str]) -> str:
    """The note when no reference is chosen among several pose topics."""
    return "no reference used: several pose topics (" + ", ".join(topics) + "); choose one with --reference"


def constant_reference_note(topic: str, n: int) -> str:
    """The ingest note of a reference (a pose topic, a CSV's quaternion columns) that is one
    quaternion repeated bit for bit in all ``n`` messages (:func:`_placeholder`): used as the user
    gave it, but said (issue 24: a constant orientation is not used without a note)."""
    return (
        f"reference: {topic} is the same quaternion in all {n} messages (a placeholder, not a measured "
        "attitude?), used as given; --reference none scores nothing"
    )


def _reference(
    path: Path,
    raw: RawImu,
    order: NDArray[np.intp],
    poses: list[RawPose],
    t_ns: NDArray[np.int64],
    report: IngestReport,
    *,
    time: str,
    choice: str | None,
) -> Reference | None:
    """The reference: ``choice`` None = the IMU's orientation if valid, else the only pose topic."""
    has_orientation = (
        raw.orientation is not None
        and raw.orientation_valid is not None
        and bool(raw.orientation_valid.all())
    )
    if choice == "none":
        report.reference = "none"
        return None
    if choice is None or choice == "imu":
        if has_orientation and _placeholder(raw.orientation):
            assert raw.orientation is not None
            report.notes.append(placeholder_note(report.topic, len(raw.orientation), choice))
            if choice is None:  # not scored against by default; --reference imu uses it, said so
                has_orientation = False
        if has_orientation:
            assert raw.orientation is not None
            q = attitude_to_ours(raw.orientation[order], report.body_frame, report.reference_nav)
            report.reference = f"{report.topic} orientation"
            return Reference(report.reference, q, np.ones(len(t_ns), dtype=bool))
        if choice == "imu":
            raise IngestError(
                f"{path}: {report.topic} carries no orientation (orientation_covariance[0] = -1 or a zero "
                "quaternion in some message); --reference none or a pose topic"
            )
        if len(poses) != 1:
            if poses:
                report.notes.append(several_poses_note([p.topic for p in poses]))
            report.reference = "none"
            return None
        pose = poses[0]
    else:
        hits = [p for p in poses if p.topic == choice]
        if not hits:
            have = ", ".join(f"{p.topic} ({p.msgtype})" for p in poses) or "none"
            raise IngestError(
                f"{path}: reference topic {choice} not found among the pose topics (have: {have})"
            )
        pose = hits[0]
    if len(pose.quaternion) == 0:
        raise IngestError(f"{path}: reference topic {pose.topic} has no messages")
    check_finite_rows(path, f"reference topic {pose.topic}", pose.quaternion)
    norms = np.linalg.norm(pose.quaternion, axis=1)
    if np.any(np.abs(norms - 1.0) > 1e-3):
        k = int(np.argmax(np.abs(norms - 1.0) > 1e-3))
        raise IngestError(f"{path}: reference topic {pose.topic}: message {k} is not a unit quaternion")
    if _placeholder(pose.quaternion):
        report.notes.append(constant_reference_note(pose.topic, len(pose.quaternion)))
    pt = _pick_time(path, pose.header_ns, pose.log_ns, time, f"the messages of {pose.topic}")
    po = np.argsort(pt, kind="stable")
    pt, pq = pt[po], pose.quaternion[po] / norms[po, None]
    keep = np.concatenate([[True], np.diff(pt) > 0])
    q_ref, valid = interpolate_reference(t_ns, pt[keep], pq[keep])
    if not np.any(valid):
        raise IngestError(f"{path}: reference topic {pose.topic} does not overlap the IMU samples in time")
    report.reference = f"{pose.topic} ({pose.msgtype})"
    return Reference(
        report.reference, attitude_to_ours(q_ref, report.body_frame, report.reference_nav), valid
    )


def default_body(fmt: str) -> str:
    return "flu" if fmt in ("mcap-ros2", "sqlite", "ros1", "rosbag2-dir") else "rfu"


def input_format(p: Path, time: str, body_frame: str | None, reference_nav: str) -> str:
    """The options every input kind shares and the path checked; the format (:func:`detect_format`)."""
    if time not in TIME_SOURCES:
        raise IngestError(f"--time: expected one of {', '.join(TIME_SOURCES)}, got {time!r}")
    if body_frame is not None and body_frame not in BODY_FRAMES:
        raise IngestError(f"--body: expected one of {', '.join(BODY_FRAMES)}, got {body_frame!r}")
    if reference_nav not in NAV_FRAMES:
        raise IngestError(f"--reference-nav: expected one of {', '.join(NAV_FRAMES)}, got {reference_nav!r}")
    try:
        exists = p.exists()
    except OSError as exc:  # a name too long, a loop of links
        raise IngestError(f"{p}: cannot read ({exc.strerror or exc})") from None
    if not exists:
        raise IngestError(f"{p}: no such file")
    return detect_format(p)


def load_recording(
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
) -> tuple[Recording, Reference | None, IngestReport]:
    """Read a recording of any supported kind (module docstring) into our frames and units.

    Parameters
    ----------
    path : path
        MCAP (ROS 2 or testbench), ROS 2 ``.db3`` or bag directory, ROS 1 ``.bag``, or CSV.
    topic : str, optional
        The ``sensor_msgs/msg/Imu`` topic; default: the only one (an error lists them otherwise).
    time : ``"header"`` or ``"log"``
        Sample times from the header stamps or the log (receive) times (ROS inputs).
    reference : str, optional
        ``"imu"`` (the IMU messages' orientation), a pose topic (``geometry_msgs/msg/PoseStamped``,
        ``QuaternionStamped``, ``PoseWithCovarianceStamped``, ``nav_msgs/msg/Odometry``), or
        ``"none"``. Default: the orientation when every message carries one, else the only pose topic.
    csv : CsvOptions, optional
        Column mapping, units and rate of a CSV input.
    body_frame : ``"flu"``, ``"rfu"`` or ``"frd"``, optional
        Axes of the input's body frame (``flu`` = ROS REP-103, default for ROS bags; ``rfu`` = ours,
        default for CSV and testbench files). Converted exactly into ours.
    reference_nav : ``"enu"`` or ``"ned"``
        Navigation frame of a foreign reference attitude (REP-103: ENU).
    fix_time : bool
        Sort unsorted samples and drop repeated stamps instead of refusing the file.
    mag : str, optional
        A ROS bag's ``sensor_msgs/msg/MagneticField`` topic, or ``"none"``; default: the only one
        (:mod:`testbench.recording.ingest_mag`: onto the IMU samples as :attr:`Recording.mag`).

    Returns
    -------
    recording : Recording
        Times (int64 ns), gyro (rad/s) and accelerometer (m/s^2) in our body frame; truth arrays are
        NaN or the reference (:attr:`Recording.truth`, module docstring) unless the input is a
        simulated testbench file.
    reference : Reference or None
    report : IngestReport

    Raises
    ------
    IngestError
        One line naming the file and the problem (exit code 2).
    """
    p = Path(path)
    fmt = input_format(p, time, body_frame, reference_nav)
    if fmt == "mcap":
        from testbench.recording.ingest_ros import is_testbench_mcap

        if is_testbench_mcap(p):
            from testbench.recording.ingest_testbench import load_testbench

            rec, ref, report = load_testbench(p, reference=reference)
            if mag not in (None, "none"):
                report.notes.append("--mag ignored: it chooses a ROS bag's MagneticField topic")
            return rec, ref, report
        fmt = "mcap-ros2"
    report = IngestReport(
        path=str(p),
        format=fmt,
        time_source=time if fmt != "csv" else "csv",
        body_frame=body_frame or default_body(fmt),
        reference_nav=reference_nav,
    )
    if fmt == "csv":
        from testbench.recording.ingest_csv import read_csv

        if time != "header":  # one time column: no second clock to choose
            raise IngestError(f"{p}: --time {time}: a CSV has one time column (--time is for ROS bags)")

        if mag not in (None, "none"):
            report.notes.append("--mag ignored: it chooses a ROS bag's MagneticField topic")
        opts = csv or CsvOptions()  # --mag none: the CSV's magnetometer columns ignored
        raw, poses = read_csv(p, dataclasses.replace(opts, mag=opts.mag and mag != "none"), report)
        time = "header"
    else:
        from testbench.recording.ingest_ros import read_ros

        if csv is not None and (csv.columns or csv.units):
            report.notes.append("CSV options ignored: the input is a ROS bag")
        raw, poses = read_ros(p, fmt, topic, report, mag)
        if csv is not None and csv.rate_hz is not None:
            raw = fixed_rate(p, raw, csv.rate_hz, time, report)
    rec, ref = build_recording(p, raw, poses, report, time=time, fix_time=fix_time, reference=reference)
    return rec, ref, report
