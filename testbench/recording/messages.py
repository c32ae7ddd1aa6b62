"""Run-to-message mapping: a slice of a Recording or RunResult as the encoded messages of each channel.

The writer (:class:`testbench.recording.writer.McapRunWriter`) calls :func:`recording_slots` and
:func:`run_slots` per block of samples and interleaves the result in log-time order. Per sample the
slots come in the order the file carries them: ``/tf`` (one ``tf2_msgs/msg/TFMessage``: the truth
edges, then (runs) one ``world -> imu_<estimator>`` per estimator), ``/imu/raw``, (with a
magnetometer) ``/mag/raw``, ``/imu/truth``, (with a magnetometer) ``/mag/truth``,
``/attitude/truth``, ``/joints``, (runs) ``/gyro/<denoiser>``, ``/attitude/<estimator>``,
``/filter/<estimator>/state``. A recording from elsewhere (:attr:`Recording.truth` not
``simulated``, ``testbench process``) has no ``/imu/truth``, ``/mag/truth``, ``/attitude/truth`` or
``/joints``: only ``/attitude/reference`` when it has a reference (after ``/imu/raw`` and
``/mag/raw``). Every block of a per-sample channel is encoded at once into its fixed CDR layout
(:meth:`testbench.recording.channels.ChannelSpec.layout`); ``/scene`` message by message.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from filters.conventions import (
    attitude_from_ours,
    body_from_ours,
    body_to_nav,
    estimate_from_ours,
    euler_in_frame,
    quat_multiply,
)
from testbench.core.frames import FrameSpec
from testbench.core.results import RAW, RunResult
from testbench.core.samples import JOINTS, TRUTH_NONE, TRUTH_REFERENCE, Recording
from testbench.recording import channels as ch

#: One slot: a topic and its messages, one per sample of the slice (a list of bytes, or with
#: ``rows=True`` an :class:`~testbench.recording.ros2_cdr.Unencoded` block: the writer encodes the
#: slots of each sample side by side in one array).
Slot = tuple[str, Any]

_NAME = re.compile(r"[a-z0-9_]+")


def check_finite(name: str, arr: NDArray[Any], owner: str = "Recording") -> None:
    """Raise ``ValueError`` naming the first sample of ``arr`` with a non-finite value (a recording
    of the testbench has none: a NaN would be a bug upstream, and the reader treats it as one)."""
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        bad = int(np.argmax(~np.isfinite(arr).reshape(len(arr), -1).all(axis=1)))
        raise ValueError(f"{owner}.{name} has a non-finite value at sample {bad}: not written")


def _xyz(prefix: str, v: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
    return {f"{prefix}.{c}": v[:, k] for k, c in enumerate("xyz")}


def _quat(prefix: str, q: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
    # geometry_msgs/Quaternion is x, y, z, w; testbench quaternions are scalar first.
    return {f"{prefix}.{c}": q[:, k] for k, c in zip((1, 2, 3, 0), "xyzw", strict=True)}


def _header(stamp: tuple[NDArray[np.int64], NDArray[np.int64]], prefix: str = "header.") -> dict[str, Any]:
    return {f"{prefix}stamp.sec": stamp[0], f"{prefix}stamp.nanosec": stamp[1]}


def _encode(spec: ch.ChannelSpec, n: int, values: dict[str, Any], rows: bool, **fixed: Any) -> Any:
    layout = spec.layout(**fixed)
    return layout.defer(n, values) if rows else layout.encode(n, values)


#: One extra ``/tf`` transform per sample: (parent, child, translation (N, 3), quaternion (N, 4)).
ExtraTransform = tuple[str, str, NDArray[np.float64], NDArray[np.float64]]


#: Per-sample variances of the IMU's white noise, gyro and accel (3 each): the diagonals of ``/imu/raw``.
ImuVariance = tuple[Sequence[float], Sequence[float]]
#: Per-sample variances of the magnetometer's white noise (3, tesla^2): the diagonal of ``/mag/raw``'s
#: ``magnetic_field_covariance`` (None: all 0, "unknown" in ``sensor_msgs/msg/MagneticField``'s words).
MagVariance = Sequence[float]


class OutFrames:
    """Our body vectors and attitudes as a file in frames ``frames`` carries them
    (:class:`~testbench.recording.channels.FileFrames`; None: ours).

    In our frames everything passes unchanged (the same arrays); otherwise vectors go through
    :func:`filters.conventions.body_from_ours` (exact) and attitudes through
    :func:`filters.conventions.attitude_from_ours` (to rounding), NaN rows (a reference outside its
    time range) staying NaN; Euler angles are :func:`filters.conventions.euler_in_frame` of the
    converted attitude.
    """

    def __init__(self, frames: ch.FileFrames | None) -> None:
        self.frames = frames or ch.FileFrames()
        self.ours = self.frames.ours

    def vec(self, v: NDArray[np.float64]) -> NDArray[np.float64]:
        return v if self.ours else body_from_ours(v, self.frames.body)

    def quat(self, q: NDArray[np.float64], estimate: bool = False) -> NDArray[np.float64]:
        """Attitudes in the file's frames; an ``estimate`` (heading zero arbitrary) with that frame's
        yaw zero (:func:`filters.conventions.estimate_from_ours`), a reference as it is."""
        if self.ours:
            return q
        convert = estimate_from_ours if estimate else attitude_from_ours
        ok = np.all(np.isfinite(q), axis=1)
        if ok.all():
            return convert(q, self.frames.body, self.frames.nav)
        out = np.full(q.shape, np.nan)
        if ok.any():
            out[ok] = convert(q[ok], self.frames.body, self.frames.nav)
        return out

    def euler(self, q_file: NDArray[np.float64]) -> NDArray[np.float64]:
        """Euler angles (rad) of attitudes already in the file's frames; NaN where a row is NaN."""
        if self.ours:
            return _euler_or_nan(q_file)
        ok = np.all(np.isfinite(q_file), axis=1)
        out = np.full((len(q_file), 3), np.nan)
        if ok.any():
            out[ok] = euler_in_frame(q_file[ok], self.frames.body)
        return out


def recording_slots(
    rec: Recording,
    frames: Sequence[FrameSpec],
    sl: slice,
    extra_tf: Sequence[ExtraTransform] = (),
    imu_variance: ImuVariance | None = None,
    out: OutFrames | None = None,
    mag_variance: MagVariance | None = None,
    *,
    rows: bool = False,
) -> list[Slot]:
    """The recording channels' messages of samples ``sl`` (times already checked by the writer);
    ``extra_tf`` are appended to each ``/tf`` message after the truth edges (already in the file's
    frames); ``imu_variance`` fills the diagonals of ``/imu/raw``'s ``angular_velocity_covariance``
    and ``linear_acceleration_covariance`` (None: 0, unknown); ``out`` the file's frames (None:
    ours; a recording from elsewhere only -- simulated truth is always written in ours).

    With a magnetometer (:attr:`Recording.mag` set) also ``/mag/raw`` (the measured field in the
    file's body frame, frame_id that of ``/imu/raw``; ``mag_variance`` the covariance diagonal, None:
    all 0) and, for simulated truth, ``/mag/truth`` (:attr:`Recording.magnetic_field`, covariance 0:
    exact), both ``sensor_msgs/msg/MagneticField`` in tesla.

    ``rows``: each slot's messages as an :class:`~testbench.recording.ros2_cdr.Unencoded` block
    (:meth:`~testbench.recording.ros2_cdr.Layout.defer`: encoded by the writer, the same bytes)
    instead of a list of bytes."""
    out = out or OutFrames(None)
    if rec.has_truth and not out.ours:
        raise ValueError("a simulated recording is written in the testbench's own frames")
    t_ns = np.asarray(rec.time_ns[sl], dtype=np.int64)
    n = len(t_ns)
    if n == 0:
        return []
    arrays = {
        name: np.asarray(getattr(rec, name)[sl], dtype=np.float64) for name in Recording.ARRAY_FIELDS[1:]
    }
    truth_arrays = {"body_rate", "specific_force", "joint_angle", "joint_rate", "joint_reference"}
    for name, arr in arrays.items():
        unknown = not rec.has_truth and (name in truth_arrays or name == "quaternion")
        if not unknown:  # a recording from elsewhere: its unknown truth is NaN and not written
            check_finite(name, arr)
    stamp = ch.stamps(t_ns)
    q = arrays["quaternion"]
    ja, jr, jref = arrays["joint_angle"], arrays["joint_rate"], arrays["joint_reference"]

    transforms: list[dict[str, Any]] = []
    tf_values: dict[str, Any] = {}
    edges: list[ExtraTransform] = []
    for frame in frames:
        if frame.joint is None:
            fq = np.broadcast_to(frame.quaternions(0.0), (n, 4))
        else:
            if frame.joint not in JOINTS:
                raise ValueError(f"frame {frame.child}: unknown joint {frame.joint!r} (have {JOINTS})")
            fq = frame.quaternions(ja[:, JOINTS.index(frame.joint)])
        offset = np.broadcast_to(np.asarray(frame.translation, dtype=np.float64), (n, 3))
        edges.append((frame.parent, frame.child, offset, np.asarray(fq)))
    for k, (parent, child, pos, fq) in enumerate([*edges, *extra_tf]):
        transforms.append({"header": {"frame_id": parent}, "child_frame_id": child})
        p = f"transforms[{k}]."
        tf_values |= _header(stamp, p + "header.")
        tf_values |= _xyz(p + "transform.translation", pos) | _quat(p + "transform.rotation", fq)
    slots: list[Slot] = []
    if transforms:
        slots.append((ch.TOPIC_TF, _encode(ch.TF, n, tf_values, rows, transforms=transforms)))
    imu = {"header": {"frame_id": out.frames.imu_frame_id}}
    raw = imu_values(stamp, out.vec(arrays["gyro"]), out.vec(arrays["accel"]), imu_variance)
    raw["orientation_covariance[0]"] = -1.0  # REP 145: no orientation estimate
    slots.append((ch.TOPIC_IMU_RAW, _encode(ch.IMU_RAW, n, raw, rows, **imu)))
    if rec.mag is not None:
        mag = np.asarray(rec.mag[sl], dtype=np.float64)
        check_finite("mag", mag)
        values = _header(stamp) | _xyz("magnetic_field", out.vec(mag))
        if mag_variance is not None:
            for k in range(3):
                values[f"magnetic_field_covariance[{4 * k}]"] = float(mag_variance[k])
        slots.append((ch.TOPIC_MAG_RAW, _encode(ch.MAG_RAW, n, values, rows, **imu)))
    world = {"header": {"frame_id": ch.WORLD_FRAME}}
    if not rec.has_truth:
        if rec.truth == TRUTH_REFERENCE:
            q_file = out.quat(q)
            att = _attitude(stamp, q_file, out.euler(q_file))
            slots.append((ch.TOPIC_ATTITUDE_REFERENCE, _encode(ch.ATTITUDE_REFERENCE, n, att, rows, **world)))
        return slots
    truth = _header(stamp) | _quat("orientation", q)
    truth |= _xyz("angular_velocity", arrays["body_rate"]) | _xyz(
        "linear_acceleration", arrays["specific_force"]
    )
    slots.append((ch.TOPIC_IMU_TRUTH, _encode(ch.IMU_TRUTH, n, truth, rows, **imu)))
    if rec.magnetic_field is not None:
        field = np.asarray(rec.magnetic_field[sl], dtype=np.float64)
        check_finite("magnetic_field", field)
        values = _header(stamp) | _xyz("magnetic_field", field)
        slots.append((ch.TOPIC_MAG_TRUTH, _encode(ch.MAG_TRUTH, n, values, rows, **imu)))
    slots.append((ch.TOPIC_ATTITUDE_TRUTH, _encode(ch.ATTITUDE_TRUTH, n, _attitude(stamp, q), rows, **world)))
    joints = _header(stamp)
    for j, name in enumerate(JOINTS):
        for key, arr in (("angle", ja), ("rate", jr), ("reference", jref)):
            unit_rad, unit_deg = ("rad_s", "deg_s") if key == "rate" else ("rad", "deg")
            joints[f"{name}.{key}_{unit_rad}"] = arr[:, j]
            joints[f"{name}.{key}_{unit_deg}"] = np.degrees(arr[:, j])
    base = frames[0].child if frames else ch.WORLD_FRAME
    slots.append((ch.TOPIC_JOINTS, _encode(ch.JOINTS, n, joints, rows, header={"frame_id": base})))
    return slots


def imu_values(
    stamp: tuple[NDArray[np.int64], NDArray[np.int64]],
    gyro: NDArray[np.float64],
    accel: NDArray[np.float64],
    imu_variance: ImuVariance | None,
) -> dict[str, Any]:
    """The stamp, gyro, accel and covariance diagonals of a block of ``sensor_msgs/msg/Imu``."""
    values = _header(stamp) | _xyz("angular_velocity", gyro) | _xyz("linear_acceleration", accel)
    if imu_variance is not None:
        for key, var in zip(("angular_velocity", "linear_acceleration"), imu_variance, strict=True):
            for k in range(3):
                values[f"{key}_covariance[{4 * k}]"] = float(var[k])
    return values


def _attitude(
    stamp: tuple[NDArray[np.int64], NDArray[np.int64]],
    q: NDArray[np.float64],
    euler_rad: NDArray[np.float64] | None = None,
) -> dict[str, Any]:
    euler = np.degrees(_euler_or_nan(q) if euler_rad is None else euler_rad)
    att = _header(stamp) | _quat("quaternion", q)
    return att | {f"{a}_deg": euler[:, k] for k, a in enumerate(("roll", "pitch", "heading"))}


def _euler_or_nan(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Euler angles (rad) of ``q``; NaN where a row is not finite (a reference's samples outside its
    time range: no reference there)."""
    ok = np.all(np.isfinite(q), axis=1)
    if ok.all():
        return ch.euler_angles(q)
    out = np.full((len(q), 3), np.nan)
    if ok.any():
        out[ok] = ch.euler_angles(q[ok])
    return out


def run_slots(
    run: RunResult,
    frames: Sequence[FrameSpec],
    sl: slice,
    scene: Mapping[str, Any] | None,
    scene_period_s: float | None,
    imu_variance: ImuVariance | None = None,
    out: OutFrames | None = None,
    mag_variance: MagVariance | None = None,
    *,
    rows: bool = False,
) -> tuple[list[Slot], list[tuple[int, str, bytes]]]:
    """All messages of samples ``sl`` of a run, and the ``/scene`` messages due in the slice.

    ``out``: the file's frames (None: ours); ``mag_variance`` and ``rows``: as :func:`recording_slots`
    takes them. A
    recording from elsewhere also gets ``/imu/<estimator>/data`` per estimator (after
    ``/filter/<estimator>/state``): the input's ``frame_id``, gyro and accel with ``/imu/raw``'s
    covariance diagonals, ``orientation`` = the estimate in the file's frames and
    ``orientation_covariance`` all 0 -- "covariance unknown" in ``sensor_msgs/msg/Imu``'s words, as
    imu_filter_madgwick publishes by default; ``-1`` in element 0 would say "no orientation" (REP-145) and
    consumers such as robot_localization would drop it. None of the estimators here gives an orientation
    covariance.

    Returns
    -------
    slots : list of (topic, messages)
        One message per sample per slot, in the order of the module docstring.
    extra : list of (time_ns, topic, data)
        ``/scene`` at the run's first sample time and every ``scene_period_s`` after it (entity
        timestamps set to the message time), those that fall in this slice.
    """
    rec = run.recording
    t_ns = np.asarray(rec.time_ns[sl], dtype=np.int64)
    n = len(t_ns)
    if n == 0:
        return [], []
    stamp = ch.stamps(t_ns)
    imu_frame = frames[-1].child if frames else ch.IMU_FRAME
    ja = np.asarray(rec.joint_angle[sl], dtype=np.float64)
    imu_pos = frame_poses_in_world(frames, ja)[imu_frame][0] if frames else np.zeros((n, 3))
    out = out or OutFrames(None)
    no_truth = rec.truth == TRUTH_NONE  # error fields NaN: nothing to compare with
    truth_euler = None if no_truth else out.euler(out.quat(np.asarray(rec.quaternion[sl], dtype=np.float64)))
    est_tf: list[ExtraTransform] = []
    att: list[Slot] = []
    state: list[Slot] = []
    imu_est: list[Slot] = []
    foreign = not rec.has_truth
    if foreign:
        body_frame = {"header": {"frame_id": out.frames.imu_frame_id}}
        gyro_in = out.vec(np.asarray(rec.gyro[sl], dtype=np.float64))
        accel_in = out.vec(np.asarray(rec.accel[sl], dtype=np.float64))
    for name, track in run.estimates.items():
        q = out.quat(np.asarray(track.quaternion[sl], dtype=np.float64), estimate=True)
        # ours: the track's own Euler angles (computed once a chunk, shared with the scorer), the
        # same bits as ch.euler_angles(q) of the slice (quat_to_euler is row by row)
        euler = out.euler(q) if not out.ours else track.euler[sl]
        err = np.full((n, 3), np.nan) if truth_euler is None else ch.euler_error_deg(euler, truth_euler)
        est_tf.append((ch.WORLD_FRAME, ch.estimate_frame_id(name), imu_pos, q))
        if foreign:
            values = imu_values(stamp, gyro_in, accel_in, imu_variance) | _quat("orientation", q)
            imu_est.append((ch.IMU_EST.topic_for(name), _encode(ch.IMU_EST, n, values, rows, **body_frame)))
        values = _header(stamp) | _quat("quaternion", q)
        for k, a in enumerate(("roll", "pitch", "heading")):
            values[f"{a}_deg"] = np.degrees(euler[:, k])
            values[f"{a}_error_deg"] = err[:, k]
        world = {"header": {"frame_id": ch.WORLD_FRAME}}
        att.append((ch.attitude_topic(name), _encode(ch.ATTITUDE_EST, n, values, rows, **world)))
        values = _header(stamp) | _xyz("gyro_bias", out.vec(np.asarray(track.bias[sl], dtype=np.float64)))
        values |= {
            "kp": np.asarray(track.kp[sl], dtype=np.float64),
            "alpha_g": np.asarray(track.alpha[sl], dtype=np.float64),
            "motion_class": np.asarray(track.motion_class[sl]),
            "flags": np.asarray(track.flags[sl]),
        }
        fixed = {
            "header": {"frame_id": out.frames.imu_frame_id},
            "filter": track.filter,
            "gyro_source": track.gyro_source,
        }
        state.append((ch.filter_state_topic(name), _encode(ch.FILTER, n, values, rows, **fixed)))
    gyro = [
        (
            ch.gyro_topic(k),
            _encode(
                ch.GYRO,
                n,
                _header(stamp) | _xyz("vector", out.vec(np.asarray(w[sl], dtype=np.float64))),
                rows,
                header={"frame_id": out.frames.imu_frame_id},
            ),
        )
        for k, w in run.denoised.items()
    ]
    slots = recording_slots(rec, frames, sl, est_tf, imu_variance, out, mag_variance, rows=rows)
    slots += gyro + att + state + imu_est
    extra: list[tuple[int, str, bytes]] = []
    if scene is not None:
        all_t = np.asarray(rec.time_ns, dtype=np.int64)
        first = sl.indices(len(all_t))[0]
        lo = int(all_t[first - 1]) if first > 0 else -1
        due = [t for t in scene_times(int(all_t[0]), int(t_ns[-1]), scene_period_s) if t > lo]
        extra = [(t, ch.TOPIC_SCENE, data) for t, data in zip(due, scene_messages(scene, due), strict=True)]
    return slots, extra


def check_run(run: RunResult, samples: slice = slice(None)) -> None:
    """Check that ``run`` can be written: names, shapes, finite values (of rows ``samples``), known
    gyro sources.

    Raises
    ------
    ValueError
        Naming the first problem found.
    """
    n = len(run.recording)
    for name, w in run.denoised.items():
        _check_name("denoiser", name)
        if name == RAW:
            raise ValueError(f"denoiser name {RAW!r} is reserved for the IMU's own gyro output")
        arr = np.asarray(w)
        if arr.shape != (n, 3):
            raise ValueError(f"denoised[{name!r}] has shape {arr.shape}, expected ({n}, 3)")
        check_finite(f"denoised[{name!r}]", arr[samples], "RunResult")
    for name, track in run.estimates.items():
        _check_name("estimator", name)
        if name in ("truth", "reference"):
            raise ValueError(f"estimator name {name!r} would collide with /attitude/{name}")
        if track.name != name:
            raise ValueError(f"estimates[{name!r}].name is {track.name!r}")
        if track.gyro_source != RAW and track.gyro_source not in run.denoised:
            have = ", ".join([RAW, *run.denoised])
            raise ValueError(f"estimator {name!r} reads gyro stream {track.gyro_source!r} (have {have})")
        for attr, width in (("quaternion", 4), ("bias", 3), ("kp", 0), ("alpha", 0), ("motion_class", 0)):
            arr = np.asarray(getattr(track, attr))
            want = (n, width) if width else (n,)
            if arr.shape != want:
                raise ValueError(f"estimates[{name!r}].{attr} has shape {arr.shape}, expected {want}")
            check_finite(f"estimates[{name!r}].{attr}", arr.reshape(n, -1)[samples], "RunResult")
        mc = np.asarray(track.motion_class)
        if mc.dtype.kind not in "iu":
            raise ValueError(f"estimates[{name!r}].motion_class must be an integer array, got {mc.dtype}")
        fl = np.asarray(track.flags)
        if fl.shape != (n,) or fl.dtype.kind not in "iu":
            raise ValueError(f"estimates[{name!r}].flags must be an ({n},) integer array")


def _check_name(kind: str, name: str) -> None:
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ValueError(f"{kind} name {name!r} is not a channel name (lower-case letters, digits, '_')")


def scene_times(first_ns: int, last_ns: int, period_s: float | None) -> list[int]:
    """Times (ns) at which :meth:`McapRunWriter.write_run` writes ``/scene``, up to ``last_ns``."""
    if last_ns < first_ns:
        return []
    if not period_s or period_s <= 0:
        return [first_ns]
    period = int(round(period_s * 1_000_000_000))
    return list(range(first_ns, last_ns + 1, period))


#: The two probe stamps of :func:`scene_messages` (``sec``, ``nanosec``): every byte differs.
_PROBE_STAMPS = ((0x11111111, 0x11111111), (0x22222222, 0x22222222))
_STAMP = struct.Struct("<iI")  # builtin_interfaces/Time in little-endian CDR: int32 sec, uint32 nanosec


def scene_messages(scene: Mapping[str, Any], times: Sequence[int]) -> list[bytes]:
    """``encode_message(SCENE_UPDATE, restamp_scene(scene, t))`` for each time ``t``, the same bytes.

    The scene is encoded at two probe stamps whose every byte differs; the bytes where the two
    encodings differ must then be whole stamps (8 bytes: ``int32 sec, uint32 nanosec``) holding the
    probes, and each message is the first encoding with its stamps rewritten -- a stamp is a
    fixed-size CDR field and nothing else of the message depends on it. When the probes do not show
    exactly that, every message is encoded on its own. (The general serializer took about 2.7 ms
    per message; the paper run writes about 47 per experiment.)
    """
    if not times:
        return []

    def encode(sec: int, nsec: int) -> bytes:
        return ch.encode_message(ch.SCENE_UPDATE, restamp_scene(scene, sec * 1_000_000_000 + nsec))

    (sa, na), (sb, nb) = _PROBE_STAMPS
    a, b = encode(sa, na), encode(sb, nb)
    offsets = _stamp_offsets(a, b, _STAMP.pack(sa, na), _STAMP.pack(sb, nb))
    if offsets is None:
        return [ch.encode_message(ch.SCENE_UPDATE, restamp_scene(scene, t)) for t in times]
    out = []
    for t in times:
        stamp = ch.split_ns(t)
        packed = _STAMP.pack(stamp["sec"], stamp["nanosec"])
        data = bytearray(a)
        for o in offsets:
            data[o : o + _STAMP.size] = packed
        out.append(bytes(data))
    return out


def _stamp_offsets(a: bytes, b: bytes, stamp_a: bytes, stamp_b: bytes) -> list[int] | None:
    """Offsets of the stamps in which encodings ``a`` and ``b`` differ (``stamp_a`` in ``a``,
    ``stamp_b`` in ``b``), or None unless they differ in exactly such whole stamps."""
    if len(a) != len(b):
        return None
    diff = np.flatnonzero(np.frombuffer(a, np.uint8) != np.frombuffer(b, np.uint8))
    size = len(stamp_a)
    if diff.size % size:
        return None
    offsets = [int(o) for o in diff[::size]]
    for k, o in enumerate(offsets):
        if list(diff[k * size : (k + 1) * size]) != list(range(o, o + size)):
            return None
        if a[o : o + size] != stamp_a or b[o : o + size] != stamp_b:
            return None
    return offsets


def restamp_scene(scene: Mapping[str, Any], time_ns: int) -> dict[str, Any]:
    """A copy of a SceneUpdate payload whose entities (and deletions) carry timestamp ``time_ns``."""
    stamp = ch.split_ns(time_ns)
    out = dict(scene)
    out["entities"] = [{**e, "timestamp": stamp} for e in scene.get("entities", [])]
    out["deletions"] = [{**d, "timestamp": stamp} for d in scene.get("deletions", [])]
    return out


def frame_poses_in_world(
    frames: Sequence[FrameSpec], joint_angle: NDArray[np.float64]
) -> dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """Pose in the root frame of every frame of the tree, per sample.

    A child's position is its parent's plus the edge translation rotated into the root frame by the
    parent's attitude (``C_b^n v``, :func:`filters.conventions.body_to_nav`); its attitude is the
    parent's composed with the edge rotation (:func:`filters.conventions.quat_multiply`).

    Parameters
    ----------
    frames : sequence of FrameSpec
        Edges, parents before children (the root is the first edge's parent, ``world``).
    joint_angle : (N, 2)
        Hinge angles, columns :data:`~testbench.core.samples.JOINTS`.

    Returns
    -------
    dict of str to (position (N, 3), quaternion (N, 4) scalar first)
    """
    n = len(joint_angle)
    poses: dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}
    for f in frames:
        if f.parent not in poses:
            if poses:
                raise ValueError(f"frame {f.child}: parent {f.parent!r} comes after it or is unknown")
            poses[f.parent] = (np.zeros((n, 3)), np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)))
        p_pos, p_q = poses[f.parent]
        angle = joint_angle[:, JOINTS.index(f.joint)] if f.joint else np.zeros(n)
        q_rel = f.quaternions(angle)
        offset = np.broadcast_to(np.asarray(f.translation, dtype=np.float64), (n, 3))
        poses[f.child] = (p_pos + body_to_nav(p_q, offset), quat_multiply(p_q, q_rel))
    return poses
