"""The streaming, atomic MCAP writer of a run (design.md section 6): a ROS 2 bag in MCAP.

Profile ``ros2``, schema encoding ``ros2msg``, message encoding ``cdr`` (see
:mod:`testbench.recording.channels`), so ROS 2 tools and viewers decode every channel.

:class:`McapRunWriter` is a context manager that writes into a temporary file beside the target
(:mod:`testbench.core.outputs`) and renames it into place only when the block ends without an
exception, so a target file is always a complete MCAP (zstd chunks, data / chunk / summary CRCs).
:meth:`McapRunWriter.write_recording` turns a slice of a :class:`~testbench.core.samples.Recording`
into the recording channels, :meth:`McapRunWriter.write_run` a slice of a
:class:`~testbench.core.results.RunResult` into those plus the estimation channels (the mapping:
:mod:`testbench.recording.messages`; the channels: :mod:`testbench.recording.channels`). Memory is
bounded by the slice: the mcap Writer holds one chunk and up to ``chunk_pipeline.DEPTH`` ended ones
being compressed on a worker thread (docs/mcap-write-speed.md); the rest goes to the file.

All messages have ``log_time = publish_time`` = the sample time in integer ns, in log-time order.
Every message is in the frames of the writer's ``frames`` (:class:`~testbench.recording.channels.FileFrames`;
default ours; ``testbench process``: its input's), which every file names in its first metadata
record ``testbench.frames`` (``body_frame``, ``nav_frame``, ``imu_frame_id`` and the sentence
``frames``).
Every file also carries the run description (metadata record ``testbench.run``), a status record
(``testbench.status``: ``complete``, message count, writer versions) and attachments (MJCF, config);
run files also the record ``testbench.estimation`` (:attr:`RunResult.settings`).
:func:`write_recording_file` and :func:`write_run_file` write a whole file in one call.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO

import numpy as np
from mcap.writer import CompressionType, Writer
from numpy.typing import NDArray

from testbench.core.frames import FrameSpec
from testbench.core.outputs import commit_temp, create_temp_beside, discard_temp, refuse_existing
from testbench.core.provenance import package_versions
from testbench.core.results import RunResult
from testbench.core.samples import TRUTH_REFERENCE, Recording
from testbench.recording import channels as ch
from testbench.recording import ros2_msgs
from testbench.recording.channels import ESTIMATION_METADATA, RUN_METADATA, SCENE_PERIOD_S, STATUS_METADATA
from testbench.recording.chunk_pipeline import DEPTH, OUTPUT_ZSTD_LEVEL
from testbench.recording.message_adder import MessageAdder, SampleRecords
from testbench.recording.messages import (
    ImuVariance,
    MagVariance,
    OutFrames,
    check_run,
    recording_slots,
    run_slots,
)
from testbench.recording.ros2_cdr import Unencoded
from testbench.recording.schemas import FOXGLOVE_SCHEMAS_VERSION

_MEDIA_TYPES = {
    ".xml": "application/xml", ".toml": "application/toml", ".json": "application/json",
    ".md": "text/markdown", ".txt": "text/plain", ".csv": "text/csv", ".png": "image/png",
    ".stl": "model/stl", ".obj": "model/obj",
}  # fmt: skip


def guess_media_type(name: str) -> str:
    """Media type of an attachment from its file name (``application/octet-stream`` if unknown)."""
    return _MEDIA_TYPES.get(Path(name).suffix.lower(), "application/octet-stream")


def writer_versions() -> dict[str, str]:
    """Versions of the software that writes a file (recorded in the status metadata):
    :func:`testbench.core.provenance.package_versions` plus the vendored Foxglove schemas' version."""
    versions = package_versions(("mcap", "mcap-ros2-support", "zstandard", "numpy", "scipy"))
    versions["foxglove_schemas"] = FOXGLOVE_SCHEMAS_VERSION
    return versions


class McapRunWriter:
    """Write one run's MCAP file atomically.

    Parameters
    ----------
    path : str or Path
        Target file. Written as a temporary file beside it
        (:func:`testbench.core.outputs.create_temp_beside`: mode from the umask) and renamed onto
        ``path`` by :meth:`close`; an exception inside the ``with`` block (or :meth:`abort`) deletes
        the temporary file and leaves ``path`` untouched.
    force : bool
        Overwrite an existing ``path``. Without it an existing file raises
        :class:`~testbench.core.outputs.OutputExistsError` (a ``FileExistsError`` and a
        ``TestbenchError``), at open and again before the rename.
    chunk_size, zstd_level : int
        Uncompressed chunk size in bytes; the chunks' zstd level (``chunk_pipeline``).
    pipeline_depth : int
        Chunks compressed on the worker or waiting to be written at most
        (:data:`~testbench.recording.chunk_pipeline.DEPTH`; ``testbench process`` holds more,
        ``PROCESS_PIPELINE_DEPTH``, so its encoder can go on with the next stream chunk while the
        worker compresses this one's records).
    library : str, optional
        MCAP header ``library`` string; default ``testbench <version>; mcap-python <version>``.
    imu_variance : (gyro (3,), accel (3,)), optional
        Per-sample variances of the IMU's white noise (``SensorModel.white_sigma`` squared): the
        diagonals of ``/imu/raw``'s angular velocity and linear acceleration covariances. None: 0
        (unknown, the ROS convention).
    mag_variance : (3,), optional
        Per-sample variance of the magnetometer's white noise (tesla^2): the diagonal of
        ``/mag/raw``'s ``magnetic_field_covariance``. None: 0 (unknown).

    Examples
    --------
    >>> with McapRunWriter("run.mcap") as w:                                # doctest: +SKIP
    ...     w.add_metadata(RUN_METADATA, rec.metadata)
    ...     w.add_attachment("turntable.xml", mjcf_bytes, "application/xml")
    ...     w.write_recording(rec, frames)
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        force: bool = False,
        chunk_size: int = 1024 * 1024,
        zstd_level: int = OUTPUT_ZSTD_LEVEL,
        pipeline_depth: int = DEPTH,
        library: str | None = None,
        imu_variance: ImuVariance | None = None,
        frames: ch.FileFrames | None = None,
        mag_variance: MagVariance | None = None,
    ) -> None:
        self.path = Path(path)
        self.imu_variance = imu_variance
        self.mag_variance = mag_variance
        self.force = force
        self.chunk_size, self.zstd_level, self.pipeline_depth = chunk_size, zstd_level, pipeline_depth
        self.library = library
        self._tmp: Path | None = None
        self._file: BinaryIO | None = None
        self._writer: Writer | None = None
        self._schema_ids: dict[str, tuple[int, bytes]] = {}
        self._channels: dict[str, tuple[int, str]] = {}
        self._last_time = -1
        self._messages = 0
        self._complete = True
        self._reason = ""
        self._closed = False
        self._out = OutFrames(frames)
        self._records: dict[tuple[tuple[int, Any], ...], SampleRecords] = {}  # per channels and layouts

    # -- lifecycle ---------------------------------------------------------------------------------

    def open(self) -> McapRunWriter:
        """Create the temporary file and start the MCAP stream (``with`` does this for you)."""
        if self._writer is not None or self._closed:
            raise RuntimeError("McapRunWriter.open() called twice")
        self._check_target()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp, self._file = create_temp_beside(self.path)
        try:
            self._writer = Writer(
                self._file,
                chunk_size=self.chunk_size,
                compression=CompressionType.ZSTD,
                enable_crcs=True,
                enable_data_crcs=True,
            )
            versions = writer_versions()
            library = self.library or f"testbench {versions['testbench']}; mcap-python {versions['mcap']}"
            self._writer.start(profile=ros2_msgs.PROFILE, library=library)
            self._writer.add_metadata(ch.FRAMES_METADATA, self._out.frames.metadata())
            # add_message's bytes, cheaper; full chunks compressed on a worker thread (ChunkPipeline)
            self._adder = MessageAdder(self._writer, level=self.zstd_level, depth=self.pipeline_depth)
        except BaseException:
            self.abort()
            raise
        return self

    def close(self) -> Path:
        """Write the status record and the summary, and rename the file onto the target.

        Returns
        -------
        Path
            The target path.
        """
        writer = self._require_open()
        try:
            status = {
                "complete": "true" if self._complete else "false",
                "reason": self._reason,
                "messages": str(self._messages),
                "format_version": str(ch.FORMAT_VERSION),
                **{f"version.{k}": v for k, v in writer_versions().items()},
            }
            writer.add_metadata(STATUS_METADATA, status)
            writer.finish()
            assert self._file is not None and self._tmp is not None
            self._check_target()
            commit_temp(self._tmp, self._file, self.path)
        except BaseException:
            self.abort()
            raise
        self._writer = None
        self._file = None
        self._tmp = None
        self._closed = True
        return self.path

    def abort(self) -> None:
        """Discard the file being written: close and delete the temporary file; the target is untouched."""
        adder = getattr(self, "_adder", None)
        if adder is not None:  # its compression worker, with the chunks in flight
            adder.close()
        self._writer = None
        self._closed = True
        discard_temp(self._tmp, self._file)
        self._file = None
        self._tmp = None

    def __enter__(self) -> McapRunWriter:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def mark_incomplete(self, reason: str = "interrupted") -> None:
        """Record in the status metadata that the run did not finish (e.g. stopped by the user).

        The file is still closed and renamed normally; readers see ``complete = "false"``.
        """
        self._complete = False
        self._reason = reason

    @property
    def complete(self) -> bool:
        """Whether the file will be marked complete when closed."""
        return self._complete

    @property
    def message_count(self) -> int:
        """Messages written so far."""
        return self._messages

    @property
    def last_time_ns(self) -> int:
        """Log time of the last message written (-1 before the first)."""
        return self._last_time

    def _check_target(self) -> None:
        refuse_existing([self.path], self.force)

    def _require_open(self) -> Writer:
        if self._writer is None:
            raise RuntimeError("McapRunWriter is not open (use it as a context manager or call open())")
        return self._writer

    # -- generic records ---------------------------------------------------------------------------

    def register(self, topic: str, schema_name: str, definition: str | None = None) -> int:
        """Register channel ``topic`` with ROS 2 message type ``schema_name``; return its channel id.

        ``definition`` (concatenated ``ros2msg`` text) defaults to the contract's definition of that
        type (:func:`testbench.recording.channels.schema_text`). Registering a topic again with the same
        type returns the existing id; a different definition for a known type, or another type for a
        known topic, raises ``ValueError``.
        """
        writer = self._require_open()
        data = (definition if definition is not None else ch.schema_text(schema_name)).encode("utf-8")
        known = self._schema_ids.get(schema_name)
        if known is None:
            schema_id = writer.register_schema(schema_name, ros2_msgs.SCHEMA_ENCODING, data)
            self._schema_ids[schema_name] = (schema_id, data)
        elif known[1] != data:
            raise ValueError(f"schema {schema_name!r} is already registered with a different definition")
        else:
            schema_id = known[0]
        if topic in self._channels:
            channel_id, name = self._channels[topic]
            if name != schema_name:
                raise ValueError(f"topic {topic} is already registered with schema {name}")
            return channel_id
        channel_id = writer.register_channel(topic, ros2_msgs.MESSAGE_ENCODING, schema_id)
        self._channels[topic] = (channel_id, schema_name)
        return channel_id

    def _channel_id(self, topic: str) -> int:
        try:
            return self._channels[topic][0]
        except KeyError:
            raise KeyError(f"topic {topic} is not registered (call register() first)") from None

    def _check_time(self, time_ns: int, what: str) -> None:
        if time_ns < 0:
            raise ValueError(f"{what}: negative time {time_ns} ns")
        if time_ns < self._last_time:
            raise ValueError(
                f"{what}: time {time_ns} ns is before the last message written ({self._last_time} ns); "
                "messages must be written in log-time order"
            )

    def write(self, topic: str, time_ns: int, payload: Mapping[str, Any]) -> None:
        """Write one message (nested mappings, CDR-encoded with the topic's definition) on a
        registered ``topic`` at ``time_ns`` (log = publish time).

        Times must not decrease from one message to the next (the file is in log-time order).
        """
        self.write_encoded(topic, time_ns, self._encode(topic, payload))

    def _encode(self, topic: str, payload: Mapping[str, Any]) -> bytes:
        self._channel_id(topic)
        schema_name = self._channels[topic][1]
        data = self._schema_ids[schema_name][1].decode("utf-8")
        from testbench.recording.ros2_cdr import encode_one

        return encode_one(schema_name, data, payload)

    def write_encoded(self, topic: str, time_ns: int, data: bytes) -> None:
        """Write one already-encoded CDR message (see :meth:`write`)."""
        self._require_open()
        channel_id = self._channel_id(topic)
        t = int(time_ns)
        self._check_time(t, topic)
        self._adder.add(channel_id, t, data)
        self._last_time = t
        self._messages += 1

    def write_merged(
        self, streams: Iterable[tuple[str, Sequence[int] | NDArray[np.int64], Sequence[Any]]]
    ) -> None:
        """Write several topics' message series interleaved in log-time order.

        Parameters
        ----------
        streams : iterable of (topic, time_ns, payloads)
            ``payloads[k]`` (nested mappings, or CDR bytes already encoded) is written on ``topic`` at
            ``time_ns[k]``. Messages with equal times keep the order of ``streams``, then of ``payloads``.
            Each series must be sorted by time; the earliest must not precede :attr:`last_time_ns`.
        """
        self._require_open()
        ids: list[int] = []
        times: list[NDArray[np.int64]] = []
        datas: list[Sequence[Any]] = []
        topics: list[str] = []
        for topic, t, payloads in streams:
            t = np.asarray(t, dtype=np.int64)
            if t.ndim != 1 or len(t) != len(payloads):
                raise ValueError(f"{topic}: {len(payloads)} payloads for {t.size} times")
            if len(t) and np.any(np.diff(t) < 0):
                raise ValueError(f"{topic}: times are not sorted")
            ids.append(self._channel_id(topic))
            topics.append(topic)
            times.append(t)
            datas.append(payloads)
        if not times:
            return
        all_t = np.concatenate(times)
        if all_t.size == 0:
            return
        which = np.concatenate([np.full(len(t), i, dtype=np.int64) for i, t in enumerate(times)])
        index = np.concatenate([np.arange(len(t), dtype=np.int64) for t in times])
        order = np.argsort(all_t, kind="stable")
        self._check_time(int(all_t[order[0]]), topics[int(which[order[0]])])
        encoded = []
        for w, k in zip(which[order].tolist(), index[order].tolist(), strict=True):
            payload = datas[w][k]
            encoded.append(payload if isinstance(payload, bytes) else self._encode(topics[w], payload))
        self._adder.add_block(np.asarray(ids, dtype=np.int64)[which[order]], all_t[order], encoded)
        self._last_time = int(all_t[order[-1]])
        self._messages += int(all_t.size)

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Write a metadata record (string keys and values, e.g. config text, seed, versions)."""
        writer = self._require_open()
        bad = [k for k, v in data.items() if not isinstance(k, str) or not isinstance(v, str)]
        if bad:
            raise TypeError(f"metadata {name!r}: keys and values must be str (bad keys: {bad})")
        if name == STATUS_METADATA:
            raise ValueError(f"metadata name {STATUS_METADATA!r} is reserved for the writer")
        if name == ch.FRAMES_METADATA:  # written by open() from frames=; a copy of it is no news
            if dict(data) != self._out.frames.metadata():
                raise ValueError(f"metadata {ch.FRAMES_METADATA!r} differs from the writer's frames=")
            return
        writer.add_metadata(name, dict(data))

    def add_attachment(
        self, name: str, data: bytes, media_type: str | None = None, log_time_ns: int = 0
    ) -> None:
        """Attach a file (MJCF, config, ...); ``media_type`` defaults to a guess from the name."""
        writer = self._require_open()
        writer.add_attachment(
            create_time=0,
            log_time=int(log_time_ns),
            name=name,
            media_type=media_type or guess_media_type(name),
            data=bytes(data),
        )

    # -- the recording channels --------------------------------------------------------------------

    def register_recording_channels(self, rec: Recording | None = None) -> None:
        """Register the recording channels (done by :meth:`write_recording`): the five of
        :data:`~testbench.recording.channels.RECORDING_CHANNELS`, or for a recording from elsewhere
        (``rec.truth`` not ``simulated``) only ``/tf``, ``/imu/raw`` and, with a reference,
        ``/attitude/reference``; with a magnetometer also ``/mag/raw`` (and, simulated,
        ``/mag/truth``). In the order of :data:`~testbench.recording.channels.CHANNELS`."""
        if rec is None or rec.has_truth:
            topics = dict(ch.RECORDING_CHANNELS)
        else:
            topics = dict(ch.PROCESSED_CHANNELS)
            if rec.truth == TRUTH_REFERENCE:
                topics[ch.TOPIC_ATTITUDE_REFERENCE] = ch.ATTITUDE_REFERENCE.schema_name
        if rec is not None and rec.mag is not None:
            topics |= ch.mag_channels(rec.has_truth)
        order = [c.topic for c in ch.CHANNELS]
        for topic, name in sorted(topics.items(), key=lambda item: order.index(item[0])):
            self.register(topic, name)

    def write_recording(
        self, rec: Recording, frames: Sequence[FrameSpec], start: int = 0, stop: int | None = None
    ) -> int:
        """Write samples ``start:stop`` of ``rec`` on all five channels, in log-time order.

        Per sample, in this order: one ``/tf`` TFMessage with one transform per edge of ``frames``
        (the hinge angles from ``rec.joint_angle``), ``/imu/raw``, ``/imu/truth``, ``/attitude/truth``,
        ``/joints``.
        Consecutive slices (a streaming runner) give the same file content as one call.

        Parameters
        ----------
        rec : Recording
            The run's data (only the message arrays are used; write ``rec.metadata`` and
            ``rec.attachments`` with :meth:`add_metadata` / :meth:`add_attachment`, or use
            :func:`write_recording_file`).
        frames : sequence of FrameSpec
            Edges of the truth tree, parents before children (world -> base -> outer -> platform -> imu).
        start, stop : int
            Sample slice to write.

        Returns
        -------
        int
            Number of messages written.
        """
        self._require_open()
        self.register_recording_channels(rec)
        sl = slice(start, stop)
        t_ns = self._slice_times(rec, sl)
        slots = recording_slots(
            rec,
            frames,
            sl,
            imu_variance=self.imu_variance,
            out=self._out,
            mag_variance=self.mag_variance,
            rows=True,
        )
        return self._emit(t_ns, slots, [])

    def register_run_channels(self, run: RunResult, *, scene: bool = False) -> None:
        """Register the channels of :meth:`write_run`: the recording's, then ``/scene`` (if ``scene``),
        ``/gyro/<denoiser>``, ``/attitude/<estimator>`` and ``/filter/<estimator>/state``."""
        self.register_recording_channels(run.recording)
        if scene:
            self.register(ch.TOPIC_SCENE, ch.SCENE.schema_name)
        for name in run.denoised:
            self.register(ch.gyro_topic(name), ch.GYRO.schema_name)
        for name in run.estimates:
            self.register(ch.attitude_topic(name), ch.ATTITUDE_EST.schema_name)
        for name in run.estimates:
            self.register(ch.filter_state_topic(name), ch.FILTER.schema_name)
        if not run.recording.has_truth:
            for name in run.estimates:
                self.register(ch.IMU_EST.topic_for(name), ch.IMU_EST.schema_name)

    def write_run(
        self,
        run: RunResult,
        frames: Sequence[FrameSpec],
        start: int = 0,
        stop: int | None = None,
        *,
        scene: Mapping[str, Any] | None = None,
        scene_period_s: float | None = SCENE_PERIOD_S,
    ) -> int:
        """Write samples ``start:stop`` of a whole run: the recording channels plus every estimate.

        Per sample, in this order: ``/scene`` when one is due (see below), ``/tf`` (one TFMessage:
        the truth edges, then one ``world -> imu_<estimator>`` per estimator: translation = the true
        IMU position in world composed from ``frames``, rotation = the estimated ``q_b^n``),
        ``/imu/raw``, ``/imu/truth``, ``/attitude/truth``, ``/joints``, ``/gyro/<denoiser>`` per
        denoiser, ``/attitude/<estimator>`` and ``/filter/<estimator>/state`` per estimator.
        Consecutive slices (a streaming runner) give the same file content as one call.

        Parameters
        ----------
        run : RunResult
            Recording, denoised gyro streams and estimates (all with one row per recording sample).
        frames : sequence of FrameSpec
            Edges of the truth tree, parents before children; the last child is the IMU frame.
        start, stop : int
            Sample slice to write.
        scene : dict, optional
            A ``foxglove_msgs/msg/SceneUpdate`` message (:func:`testbench.recording.scene.scene_update`) for
            ``/scene``.
            It is written at the run's first sample time and again every ``scene_period_s`` of
            simulated time (entity timestamps set to the message time), so that a viewer that seeks
            into the middle of the file finds the geometry in the last few seconds.
        scene_period_s : float or None
            Repeat period of ``/scene`` (s); None or 0 writes it once.

        Returns
        -------
        int
            Number of messages written.

        Raises
        ------
        ValueError
            If an array has the wrong shape or a non-finite value, a name is not a valid channel
            name, or an estimator reads a gyro stream that ``run.denoised`` does not carry.
        """
        self._require_open()
        sl = slice(start, stop)
        check_run(run, sl)
        self.register_run_channels(run, scene=scene is not None)
        t_ns = self._slice_times(run.recording, sl)
        slots, extra = run_slots(
            run, frames, sl, scene, scene_period_s, self.imu_variance, self._out, self.mag_variance, rows=True
        )
        return self._emit(t_ns, slots, extra)

    def _slice_times(self, rec: Recording, sl: slice) -> NDArray[np.int64]:
        """Sample times of ``rec[sl]``, checked sorted and not before the last message written."""
        t_ns = np.asarray(rec.time_ns[sl], dtype=np.int64)
        if len(t_ns):
            if np.any(np.diff(t_ns) < 0):
                raise ValueError("Recording.time_ns is not sorted")
            self._check_time(int(t_ns[0]), "write_recording")
        return t_ns

    def _emit(
        self,
        t_ns: NDArray[np.int64],
        topic_slots: Sequence[tuple[str, Sequence[bytes]]],
        topic_extra: Sequence[tuple[int, str, bytes]],
    ) -> int:
        """Write sample ``i`` of every slot at ``t_ns[i]``; each ``(time, topic, data)`` of
        ``extra`` (sorted by time) goes before the first sample at or after its time.

        Slots of :class:`~testbench.recording.ros2_cdr.Unencoded` blocks (``rows=True`` of the slot
        functions) are encoded side by side (:class:`SampleRecords`, one per set of channels and
        layouts) and go to :meth:`MessageAdder.add_samples` between the extras, lists of bytes to
        :meth:`MessageAdder.add_block`: the same bytes either way."""
        self._require_open()
        n = len(t_ns)
        if n == 0:
            return 0
        slots = [(self._channel_id(topic), msgs) for topic, msgs in topic_slots]
        extra = [(t, self._channel_id(topic), data) for t, topic, data in topic_extra]
        if extra:
            self._check_time(int(extra[0][0]), "write")
        if all(isinstance(msgs, Unencoded) for _, msgs in slots):
            self._emit_samples(t_ns, slots, extra)
        else:
            self._emit_block(t_ns, slots, extra)
        count = n * len(slots) + len(extra)
        self._last_time = int(t_ns[-1])
        self._messages += count
        return count

    def _emit_samples(
        self, t_ns: NDArray[np.int64], slots: list[Any], extra: list[tuple[int, int, bytes]]
    ) -> None:
        """:meth:`_emit` of unencoded slots: encoded at once, those between two extras in one add."""
        key = tuple((cid, msgs.layout) for cid, msgs in slots)
        if (records := self._records.get(key)) is None:
            records = self._records[key] = SampleRecords(*zip(*key, strict=True))
        rows = records.encode(t_ns, [msgs for _, msgs in slots])
        first = 0
        for b, (t, cid, data) in zip(_extra_positions(t_ns, extra).tolist(), extra, strict=True):
            if b > first:
                self._adder.add_samples(records, t_ns[first:b], rows[first:b])
            self._adder.add(cid, int(t), data)
            first = b
        self._adder.add_samples(records, t_ns[first:], rows[first:])

    def _emit_block(
        self,
        t_ns: NDArray[np.int64],
        slots: list[tuple[int, Sequence[bytes]]],
        extra: list[tuple[int, int, bytes]],
    ) -> None:
        """:meth:`_emit` of slots of bytes lists: every message in one ``add_block``."""
        n = len(t_ns)
        width = len(slots)
        cids = np.tile(np.array([cid for cid, _ in slots], dtype=np.int64), n)
        times = np.repeat(t_ns, width)
        datas: list[bytes] = [b""] * (n * width)
        for s, (_, msgs) in enumerate(slots):
            datas[s::width] = msgs  # sample i's message of slot s at i * width + s
        if extra:
            at = _extra_positions(t_ns, extra) * width
            cids = np.insert(cids, at, [cid for _, cid, _ in extra])
            times = np.insert(times, at, [t for t, _, _ in extra])
            for p, (_, _, data) in zip((at + np.arange(len(extra))).tolist(), extra, strict=True):
                datas.insert(p, data)
        self._adder.add_block(cids, times, datas)


def _extra_positions(t_ns: NDArray[np.int64], extra: Sequence[tuple[int, int, bytes]]) -> NDArray[np.intp]:
    """The sample each extra message goes before: the first at or after its time (and not before the
    previous extra's)."""
    before = np.maximum.accumulate(
        np.searchsorted(t_ns, np.array([t for t, _, _ in extra], dtype=np.int64), side="left")
    )
    if len(before) and before[-1] >= len(t_ns):
        raise ValueError("extra messages after the last sample of the slice")  # pragma: no cover
    return before


def write_recording_file(
    path: str | os.PathLike[str],
    rec: Recording,
    frames: Sequence[FrameSpec],
    *,
    force: bool = False,
    media_types: Mapping[str, str] | None = None,
) -> Path:
    """Write a whole recording to ``path``: run metadata, attachments, then all channels.

    ``rec.metadata`` goes to the metadata record :data:`RUN_METADATA`; each of ``rec.attachments`` to
    an attachment with the media type from ``media_types`` or guessed from its name.
    """
    media_types = media_types or {}
    with McapRunWriter(path, force=force) as w:
        w.add_metadata(RUN_METADATA, rec.metadata)
        for name, data in rec.attachments.items():
            w.add_attachment(name, data, media_types.get(name))
        w.write_recording(rec, frames)
    return Path(path)


def write_run_file(
    path: str | os.PathLike[str],
    run: RunResult,
    frames: Sequence[FrameSpec],
    scene: Mapping[str, Any] | None = None,
    *,
    force: bool = False,
    media_types: Mapping[str, str] | None = None,
    scene_period_s: float | None = SCENE_PERIOD_S,
    block: int = 2000,
) -> Path:
    """Write a whole run to ``path``: everything :func:`write_recording_file` writes, plus the
    estimates (:meth:`McapRunWriter.write_run`), the ``/scene`` geometry and the metadata record
    :data:`ESTIMATION_METADATA` holding ``run.settings``.

    Parameters
    ----------
    path : path-like
        Target file (written atomically, see :class:`McapRunWriter`).
    run : RunResult
        The run.
    frames : sequence of FrameSpec
        The truth tree (``Turntable.frames()``).
    scene : dict, optional
        ``foxglove_msgs/msg/SceneUpdate`` message (:func:`testbench.recording.scene.scene_update`); None: no
        ``/scene``.
    force : bool
        Overwrite an existing file.
    media_types : mapping, optional
        Attachment name -> media type (default: guessed from the name).
    scene_period_s : float or None
        Repeat period of ``/scene`` (s); None writes it once.
    block : int
        Samples per :meth:`McapRunWriter.write_run` call (memory bound; the file is the same for any
        block size).
    """
    check_run(run)
    media_types = media_types or {}
    rec = run.recording
    with McapRunWriter(path, force=force) as w:
        w.add_metadata(RUN_METADATA, rec.metadata)
        w.add_metadata(ESTIMATION_METADATA, run.settings)
        for name, data in rec.attachments.items():
            w.add_attachment(name, data, media_types.get(name))
        w.register_run_channels(run, scene=scene is not None)
        for start in range(0, len(rec), max(1, int(block))):
            w.write_run(run, frames, start, start + block, scene=scene, scene_period_s=scene_period_s)
    return Path(path)
