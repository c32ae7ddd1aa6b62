"""MCAP output and input of a run (design.md section 6).

Writing: :class:`McapRunWriter` is a context manager that writes into a temporary file beside the
target and renames it into place only when the block ends without an exception, so a target file is
always a complete MCAP (zstd chunks, data / chunk / summary CRCs). :meth:`McapRunWriter.write_recording`
turns a slice of a :class:`~testbench.recording.Recording` into the channels

=====================  ===========================  ==================================================
topic                  schema                       messages per sample
=====================  ===========================  ==================================================
``/tf``                ``foxglove.FrameTransform``  one per tree edge (world->base->outer->platform->imu)
``/imu/raw``           ``testbench.Imu``            1 (measured gyro / accel)
``/imu/truth``         ``testbench.Imu``            1 (true body rate / specific force)
``/attitude/truth``    ``testbench.Attitude``       1
``/joints``            ``testbench.Joints``         1
=====================  ===========================  ==================================================

all with ``log_time = publish_time`` = the sample time in integer ns, in log-time order. Every file
also carries the run description (metadata record ``testbench.run``), a status record
(``testbench.status``: ``complete``, message count, writer versions) and attachments (MJCF, config).

Reading: :func:`read_recording` gives the :class:`~testbench.recording.Recording` back bit for bit;
:func:`read_channel` decodes one topic; :func:`file_summary` describes a file for ``testbench info``.
Every read validates the CRCs and raises :class:`~testbench.errors.McapFormatError` naming the
failure (not an MCAP file, truncated, CRC mismatch, missing channel, missing field).
"""

from __future__ import annotations

import io
import json
import os
import platform
import struct
import tempfile
import zlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import metadata as importlib_metadata
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from mcap.exceptions import EndOfFile, InvalidMagic, RecordLengthLimitExceeded
from mcap.records import Attachment, Channel, Chunk, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer
from numpy.typing import NDArray

from filters.conventions import quat_to_euler
from testbench import mcap_schemas as ms
from testbench.errors import McapFormatError, TestbenchError
from testbench.recording import JOINTS, Recording
from testbench.tf import FrameSpec

TOPIC_TF = "/tf"
TOPIC_IMU_RAW = "/imu/raw"
TOPIC_IMU_TRUTH = "/imu/truth"
TOPIC_ATTITUDE_TRUTH = "/attitude/truth"
TOPIC_JOINTS = "/joints"

#: Topic -> schema name of the channels :meth:`McapRunWriter.write_recording` writes.
RECORDING_CHANNELS: dict[str, str] = {
    TOPIC_TF: ms.FOXGLOVE_FRAME_TRANSFORM,
    TOPIC_IMU_RAW: ms.IMU,
    TOPIC_IMU_TRUTH: ms.IMU,
    TOPIC_ATTITUDE_TRUTH: ms.ATTITUDE,
    TOPIC_JOINTS: ms.JOINTS_SCHEMA,
}

#: ``frame_id`` of the IMU messages (the child frame of the last ``/tf`` edge).
IMU_FRAME = "imu"

#: Metadata record holding :attr:`Recording.metadata` (config, seed, versions, ...).
RUN_METADATA = "testbench.run"
#: Metadata record written on close: ``complete`` ("true"/"false"), ``reason``, ``messages``, versions.
STATUS_METADATA = "testbench.status"

_NS = 1_000_000_000
_MAGIC = b"\x89MCAP0\r\n"
_FOOTER_LEN = 1 + 8 + 8 + 8 + 4  # opcode, record length, summary_start, summary_offset_start, crc

_MEDIA_TYPES = {
    ".xml": "application/xml",
    ".toml": "application/toml",
    ".json": "application/json",
    ".md": "text/markdown",
    ".txt": "text/plain",
    ".csv": "text/csv",
    ".png": "image/png",
    ".stl": "model/stl",
    ".obj": "model/obj",
}


class McapExistsError(TestbenchError, FileExistsError):
    """The output file exists and overwriting was not asked for (``force=True`` / ``--force``)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        Exception.__init__(self, f"{path}: output file exists (use --force to overwrite it)")

    def __str__(self) -> str:
        return str(self.args[0])


def guess_media_type(name: str) -> str:
    """Media type of an attachment from its file name (``application/octet-stream`` if unknown)."""
    return _MEDIA_TYPES.get(Path(name).suffix.lower(), "application/octet-stream")


def _version(dist: str) -> str:
    try:
        return importlib_metadata.version(dist)
    except importlib_metadata.PackageNotFoundError:
        return "not installed"


def writer_versions() -> dict[str, str]:
    """Versions of the software that writes a file (recorded in the status metadata)."""
    from testbench import __version__

    return {
        "testbench": __version__,
        "python": platform.python_version(),
        "mcap": _version("mcap"),
        "zstandard": _version("zstandard"),
        "numpy": _version("numpy"),
        "scipy": _version("scipy"),
        "foxglove_schemas": ms.FOXGLOVE_SCHEMAS_VERSION,
    }


# --------------------------------------------------------------------------------------------------
# Fast message encoding. The templates give byte for byte what ``json.dumps(payload,
# separators=(",", ":"))`` gives for the payload dicts documented in testbench.mcap_schemas
# (floats through ``float.__repr__``, the shortest string that parses back to the same double);
# tests/test_mcap.py pins that equivalence.

_TS = b'{"timestamp":{"sec":%d,"nsec":%d},'
_IMU_TEMPLATE = (
    _TS + b'"frame_id":"' + IMU_FRAME.encode() + b'","angular_velocity":{"x":%r,"y":%r,"z":%r},'
    b'"linear_acceleration":{"x":%r,"y":%r,"z":%r}}'
)
_ATTITUDE_TEMPLATE = (
    _TS + b'"quaternion":{"w":%r,"x":%r,"y":%r,"z":%r},"roll_deg":%r,"pitch_deg":%r,"heading_deg":%r}'
)
_JOINT = (
    b'{"angle_deg":%r,"rate_deg_s":%r,"reference_deg":%r,"angle_rad":%r,"rate_rad_s":%r,"reference_rad":%r}'
)
_JOINTS_TEMPLATE = _TS + b'"main":' + _JOINT + b',"pitch":' + _JOINT + b"}"


def _tf_template(frame: FrameSpec) -> bytes:
    tx, ty, tz = (float(v) for v in frame.translation)
    head = json.dumps(
        {"parent_frame_id": frame.parent, "child_frame_id": frame.child}, separators=(",", ":")
    )[1:-1]
    trans = f'"translation":{{"x":{tx!r},"y":{ty!r},"z":{tz!r}}}'
    return _TS + f"{head},{trans}".encode() + b',"rotation":{"x":%r,"y":%r,"z":%r,"w":%r}}'


def _check_finite(name: str, arr: NDArray[np.float64]) -> None:
    if not np.all(np.isfinite(arr)):
        bad = int(np.argmax(~np.isfinite(arr).reshape(len(arr), -1).all(axis=1)))
        raise ValueError(f"Recording.{name} has a non-finite value at sample {bad}: JSON cannot carry it")


def _encode(payload: Mapping[str, Any]) -> bytes:
    try:
        return json.dumps(payload, separators=(",", ":"), allow_nan=False).encode("utf-8")
    except ValueError as exc:
        raise ValueError(f"message cannot be encoded as JSON ({exc}); NaN and infinity are not JSON") from exc


def split_ns(time_ns: int) -> dict[str, int]:
    """The ``{sec, nsec}`` timestamp object of an integer ns time (>= 0)."""
    sec, nsec = divmod(int(time_ns), _NS)
    return {"sec": sec, "nsec": nsec}


# --------------------------------------------------------------------------------------------------
# Writer.


class McapRunWriter:
    """Write one run's MCAP file atomically.

    Parameters
    ----------
    path : str or Path
        Target file. Written as a temporary file ``.<name>.<random>.partial`` in the same directory
        and renamed onto ``path`` (``os.replace``) by :meth:`close`; an exception inside the ``with``
        block (or :meth:`abort`) deletes the temporary file and leaves ``path`` untouched.
    force : bool
        Overwrite an existing ``path``. Without it an existing file raises :class:`McapExistsError`
        (a ``FileExistsError`` and a ``TestbenchError``), at open and again before the rename.
    chunk_size : int
        Uncompressed chunk size in bytes (zstd-compressed chunks).
    library : str, optional
        MCAP header ``library`` string; default ``testbench <version>; mcap-python <version>``.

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
        library: str | None = None,
    ) -> None:
        self.path = Path(path)
        self.force = force
        self.chunk_size = chunk_size
        self.library = library
        self._tmp: Path | None = None
        self._file: io.BufferedWriter | None = None
        self._writer: Writer | None = None
        self._schema_ids: dict[str, tuple[int, bytes]] = {}
        self._channels: dict[str, tuple[int, str]] = {}
        self._last_time = -1
        self._messages = 0
        self._complete = True
        self._reason = ""
        self._closed = False

    # -- lifecycle ---------------------------------------------------------------------------------

    def open(self) -> McapRunWriter:
        """Create the temporary file and start the MCAP stream (``with`` does this for you)."""
        if self._writer is not None or self._closed:
            raise RuntimeError("McapRunWriter.open() called twice")
        self._check_target()
        directory = self.path.parent
        directory.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".partial", dir=directory)
        self._tmp = Path(tmp)
        self._file = os.fdopen(fd, "wb", buffering=1 << 20)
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
            self._writer.start(profile="", library=library)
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
                **{f"version.{k}": v for k, v in writer_versions().items()},
            }
            writer.add_metadata(STATUS_METADATA, status)
            writer.finish()
            assert self._file is not None and self._tmp is not None
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
            self._check_target()
            os.replace(self._tmp, self.path)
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
        self._writer = None
        self._closed = True
        if self._file is not None:
            try:
                self._file.close()
            except OSError:
                pass
            self._file = None
        if self._tmp is not None:
            self._tmp.unlink(missing_ok=True)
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
        if not self.force and self.path.exists():
            raise McapExistsError(self.path)

    def _require_open(self) -> Writer:
        if self._writer is None:
            raise RuntimeError("McapRunWriter is not open (use it as a context manager or call open())")
        return self._writer

    # -- generic records ---------------------------------------------------------------------------

    def register(self, topic: str, schema_name: str, schema_dict: Mapping[str, Any] | None = None) -> int:
        """Register channel ``topic`` with JSON schema ``schema_name``; return its channel id.

        ``schema_dict`` defaults to the testbench / vendored Foxglove schema of that name
        (:func:`testbench.mcap_schemas.schema`). Registering a topic again with the same schema returns
        the existing id; a different schema for a known topic or schema name raises ``ValueError``.
        """
        writer = self._require_open()
        data = ms.schema_bytes(dict(schema_dict) if schema_dict is not None else ms.schema(schema_name))
        known = self._schema_ids.get(schema_name)
        if known is None:
            schema_id = writer.register_schema(schema_name, ms.SCHEMA_ENCODING, data)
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
        channel_id = writer.register_channel(topic, ms.MESSAGE_ENCODING, schema_id)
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
        """Write one JSON message on a registered ``topic`` at ``time_ns`` (log = publish time).

        Times must not decrease from one message to the next (the file is in log-time order).
        """
        self.write_encoded(topic, time_ns, _encode(payload))

    def write_encoded(self, topic: str, time_ns: int, data: bytes) -> None:
        """Write one already-encoded JSON message (see :meth:`write`)."""
        writer = self._require_open()
        channel_id = self._channel_id(topic)
        t = int(time_ns)
        self._check_time(t, topic)
        writer.add_message(channel_id, log_time=t, data=data, publish_time=t)
        self._last_time = t
        self._messages += 1

    def write_merged(
        self, streams: Iterable[tuple[str, Sequence[int] | NDArray[np.int64], Sequence[Any]]]
    ) -> None:
        """Write several topics' message series interleaved in log-time order.

        Parameters
        ----------
        streams : iterable of (topic, time_ns, payloads)
            ``payloads[k]`` (a dict, or bytes already encoded) is written on ``topic`` at
            ``time_ns[k]``. Messages with equal times keep the order of ``streams``, then of ``payloads``.
            Each series must be sorted by time; the earliest must not precede :attr:`last_time_ns`.
        """
        writer = self._require_open()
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
        add = writer.add_message
        for t, w, k in zip(all_t[order].tolist(), which[order].tolist(), index[order].tolist(), strict=True):
            payload = datas[w][k]
            data = payload if isinstance(payload, bytes) else _encode(payload)
            add(ids[w], log_time=t, data=data, publish_time=t)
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

    def register_recording_channels(self) -> None:
        """Register the five channels of :data:`RECORDING_CHANNELS` (done by :meth:`write_recording`)."""
        for topic, name in RECORDING_CHANNELS.items():
            self.register(topic, name)

    def write_recording(
        self, rec: Recording, frames: Sequence[FrameSpec], start: int = 0, stop: int | None = None
    ) -> int:
        """Write samples ``start:stop`` of ``rec`` on all five channels, in log-time order.

        Per sample, in this order: one ``/tf`` FrameTransform per edge of ``frames`` (the hinge angles
        from ``rec.joint_angle``), ``/imu/raw``, ``/imu/truth``, ``/attitude/truth``, ``/joints``.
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
        writer = self._require_open()
        self.register_recording_channels()
        sl = slice(start, stop)
        t_ns = np.asarray(rec.time_ns[sl], dtype=np.int64)
        n = len(t_ns)
        if n == 0:
            return 0
        if np.any(np.diff(t_ns) < 0):
            raise ValueError("Recording.time_ns is not sorted")
        self._check_time(int(t_ns[0]), "write_recording")
        arrays = {
            name: np.asarray(getattr(rec, name)[sl], dtype=np.float64) for name in Recording.ARRAY_FIELDS[1:]
        }
        for name, arr in arrays.items():
            _check_finite(name, arr)

        # One float64 table per channel: [sec, nsec, fields...]; ``%d`` prints the integer-valued
        # sec / nsec exactly (< 2**53), ``%r`` prints each double as its shortest round-trip repr.
        sec, nsec = np.divmod(t_ns, _NS)
        stamp = np.column_stack([sec, nsec]).astype(np.float64)

        def encode(template: bytes, *cols: NDArray[np.float64]) -> list[bytes]:
            return [template % tuple(row) for row in np.column_stack([stamp, *cols]).tolist()]

        q = arrays["quaternion"]
        euler_deg = np.degrees(quat_to_euler(q))
        ja, jr, jref = arrays["joint_angle"], arrays["joint_rate"], arrays["joint_reference"]
        joint_cols = []
        for j in range(len(JOINTS)):
            joint_cols += [np.degrees(ja[:, j]), np.degrees(jr[:, j]), np.degrees(jref[:, j])]
            joint_cols += [ja[:, j], jr[:, j], jref[:, j]]

        per_sample: list[list[bytes]] = []  # encoded messages, one list per message slot of a sample
        for frame in frames:
            template = _tf_template(frame)
            if frame.joint is None:
                fq = np.broadcast_to(frame.quaternions(0.0), (n, 4))
            else:
                if frame.joint not in JOINTS:
                    raise ValueError(f"frame {frame.child}: unknown joint {frame.joint!r} (have {JOINTS})")
                fq = frame.quaternions(ja[:, JOINTS.index(frame.joint)])
            # foxglove.Quaternion names its fields x, y, z, w; FrameSpec quaternions are scalar first.
            per_sample.append(encode(template, fq[:, 1:], fq[:, :1]))
        per_sample.append(encode(_IMU_TEMPLATE, arrays["gyro"], arrays["accel"]))
        per_sample.append(encode(_IMU_TEMPLATE, arrays["body_rate"], arrays["specific_force"]))
        per_sample.append(encode(_ATTITUDE_TEMPLATE, q, euler_deg))
        per_sample.append(encode(_JOINTS_TEMPLATE, *joint_cols))

        ids = [self._channel_id(TOPIC_TF)] * len(frames) + [
            self._channel_id(t) for t in (TOPIC_IMU_RAW, TOPIC_IMU_TRUTH, TOPIC_ATTITUDE_TRUTH, TOPIC_JOINTS)
        ]
        add = writer.add_message
        for i, t in enumerate(t_ns.tolist()):
            for cid, msgs in zip(ids, per_sample, strict=True):
                add(cid, log_time=t, data=msgs[i], publish_time=t)
        count = n * len(ids)
        self._last_time = int(t_ns[-1])
        self._messages += count
        return count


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


# --------------------------------------------------------------------------------------------------
# Reader.


@dataclass
class _Scan:
    """Everything in a file, after CRC validation (messages still encoded)."""

    path: Path
    size: int
    header: Header | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    times: dict[int, list[int]] = field(default_factory=dict)
    datas: dict[int, list[bytes]] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    first_ns: dict[int, int] = field(default_factory=dict)
    last_ns: dict[int, int] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)
    chunks: int = 0
    compression: set[str] = field(default_factory=set)
    chunk_crcs: bool = True
    data_crc: bool = False
    summary_crc: bool = False
    in_order: bool = True

    def topic_ids(self) -> dict[str, int]:
        return {c.topic: cid for cid, c in self.channels.items()}


def _fail(path: Path, problem: str) -> McapFormatError:
    return McapFormatError(f"{path}: {problem}")


def _scan(path: str | os.PathLike[str], keep: Iterable[str] | None = ()) -> _Scan:
    """Read and CRC-check the whole file; keep the message data of topics ``keep`` (None: all)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise _fail(p, "no such file") from None
    except OSError as exc:
        raise _fail(p, f"cannot read ({exc.strerror})") from exc
    scan = _Scan(path=p, size=len(data))
    if len(data) < 2 * len(_MAGIC) or data[: len(_MAGIC)] != _MAGIC:
        raise _fail(p, "not an MCAP file (no MCAP magic at the start)")
    if data[-len(_MAGIC) :] != _MAGIC or len(data) < 2 * len(_MAGIC) + _FOOTER_LEN:
        raise _fail(p, "truncated or unfinished MCAP file (no footer and magic at the end)")

    # Summary CRC (the Python reader does not check it): CRC32 of the summary section and the footer
    # fields up to the CRC, per the MCAP specification.
    footer_at = len(data) - len(_MAGIC) - _FOOTER_LEN
    opcode, length, summary_start, _summary_offset_start, summary_crc = struct.unpack_from(
        "<BQQQI", data, footer_at
    )
    if opcode != 0x02 or length != _FOOTER_LEN - 9:
        raise _fail(p, "truncated or damaged MCAP file (no footer record before the end magic)")
    if summary_crc != 0:
        begin = summary_start if summary_start else footer_at
        if not 0 < begin <= footer_at:
            raise _fail(p, f"damaged footer (summary start {summary_start} outside the file)")
        actual = zlib.crc32(data[begin : footer_at + _FOOTER_LEN - 4])
        if actual != summary_crc:
            raise _fail(p, f"summary CRC mismatch (stored {summary_crc:#010x}, computed {actual:#010x})")
        scan.summary_crc = True

    keep_all = keep is None
    keep_set = set() if keep is None else set(keep)
    keep_ids: set[int] = set()
    last_time = -1
    try:
        reader = StreamReader(
            io.BytesIO(data), validate_crcs=True, emit_chunks=True, record_size_limit=len(data)
        )
        for record in _records_with_chunks(reader, scan):
            if isinstance(record, Message):
                cid = record.channel_id
                if cid not in scan.channels:
                    raise _fail(p, f"message on unknown channel id {cid}")
                if scan.counts[cid] == 0:
                    scan.first_ns[cid] = record.log_time
                scan.counts[cid] += 1
                scan.last_ns[cid] = record.log_time
                if record.log_time < last_time:
                    scan.in_order = False
                last_time = record.log_time
                if cid in keep_ids:
                    scan.times[cid].append(record.log_time)
                    scan.datas[cid].append(record.data)
            elif isinstance(record, Channel):
                if record.id not in scan.channels:
                    if record.schema_id != 0 and record.schema_id not in scan.schemas:
                        raise _fail(
                            p, f"channel {record.topic} refers to unknown schema id {record.schema_id}"
                        )
                    scan.channels[record.id] = record
                    scan.counts[record.id] = 0
                    if keep_all or record.topic in keep_set:
                        keep_ids.add(record.id)
                        scan.times[record.id] = []
                        scan.datas[record.id] = []
            elif isinstance(record, Schema):
                scan.schemas.setdefault(record.id, record)
            elif isinstance(record, Metadata):
                scan.metadata.append(record)
            elif isinstance(record, Attachment):
                scan.attachments.append(record)
            elif isinstance(record, Header):
                scan.header = record
            elif isinstance(record, DataEnd):
                scan.data_crc = record.data_section_crc != 0
            elif isinstance(record, Footer):
                break
    except McapFormatError:
        raise
    except CRCValidationError as exc:
        what = type(exc.record).__name__
        where = "data section" if what == "DataEnd" else what.lower()
        raise _fail(
            p,
            f"{where} CRC mismatch (stored {exc.expected:#010x}, computed {exc.actual:#010x}): "
            "the file is damaged",
        ) from exc
    except InvalidMagic as exc:
        raise _fail(p, f"not a valid MCAP file ({exc})") from exc
    except (EndOfFile, RecordLengthLimitExceeded) as exc:
        raise _fail(p, f"truncated or damaged MCAP file ({type(exc).__name__}: {exc})") from exc
    except Exception as exc:  # zstd errors, struct errors, bad UTF-8 in a record, ...
        raise _fail(p, f"damaged MCAP file ({type(exc).__name__}: {exc})") from exc
    if scan.header is None:
        raise _fail(p, "no MCAP header record")
    return scan


def _records_with_chunks(reader: StreamReader, scan: _Scan) -> Iterable[Any]:
    """The records of a chunk-emitting reader, chunks counted, CRC-checked and broken up."""
    for record in reader.records:
        if isinstance(record, Chunk):
            scan.chunks += 1
            scan.compression.add(record.compression or "none")
            if record.uncompressed_crc == 0:
                scan.chunk_crcs = False
            yield from breakup_chunk(record, validate_crc=True)
        else:
            yield record


def _decode_all(scan: _Scan, topic: str) -> tuple[NDArray[np.int64], list[dict[str, Any]]]:
    ids = scan.topic_ids()
    if topic not in ids:
        have = ", ".join(sorted(ids)) or "none"
        raise _fail(scan.path, f"missing channel {topic} (channels in the file: {have})")
    cid = ids[topic]
    channel = scan.channels[cid]
    if channel.message_encoding != ms.MESSAGE_ENCODING:
        raise _fail(
            scan.path, f"channel {topic} has message encoding {channel.message_encoding!r}, expected json"
        )
    times = np.asarray(scan.times[cid], dtype=np.int64)
    datas = scan.datas[cid]
    decoded: list[Any] | None = None
    try:  # one parse of the whole channel is ~2x faster than one per message
        decoded = json.loads(b"[" + b",".join(datas) + b"]")
    except (ValueError, UnicodeDecodeError):
        pass
    if decoded is None or len(decoded) != len(datas):
        decoded = []
        for k, raw in enumerate(datas):
            try:
                decoded.append(json.loads(raw))
            except (ValueError, UnicodeDecodeError) as exc:
                raise _fail(scan.path, f"channel {topic}: message {k} is not valid JSON ({exc})") from exc
    if not all(isinstance(m, dict) for m in decoded):
        raise _fail(scan.path, f"channel {topic}: a message is not a JSON object")
    if len(times) > 1 and np.any(np.diff(times) < 0):
        order = np.argsort(times, kind="stable")
        times = times[order]
        decoded = [decoded[i] for i in order.tolist()]
    return times, decoded


def read_channel(path: str | os.PathLike[str], topic: str) -> tuple[NDArray[np.int64], list[dict[str, Any]]]:
    """Log times (int64 ns) and decoded JSON messages of one topic, CRCs validated.

    Raises
    ------
    McapFormatError
        If the file is not a valid MCAP file, fails a CRC check, or has no channel ``topic``.
    """
    return _decode_all(_scan(path, keep=[topic]), topic)


def read_channels(
    path: str | os.PathLike[str], topics: Iterable[str]
) -> dict[str, tuple[NDArray[np.int64], list[dict[str, Any]]]]:
    """:func:`read_channel` for several topics in one pass over the file."""
    topics = list(topics)
    scan = _scan(path, keep=topics)
    return {t: _decode_all(scan, t) for t in topics}


def _column(path: Path, topic: str, msgs: list[dict[str, Any]], *keys: str) -> NDArray[np.float64]:
    """One numeric field of every message as a float64 array (exact: JSON floats are repr strings)."""
    try:
        if len(keys) == 1:
            (a,) = keys
            vals = [m[a] for m in msgs]
        elif len(keys) == 2:
            a, b = keys
            vals = [m[a][b] for m in msgs]
        else:
            vals = []
            for m in msgs:
                v: Any = m
                for k in keys:
                    v = v[k]
                vals.append(v)
    except (KeyError, TypeError):
        for k, m in enumerate(msgs):
            v = m
            for depth, key in enumerate(keys):
                if not isinstance(v, dict) or key not in v:
                    name = ".".join(keys[: depth + 1])
                    raise _fail(path, f"channel {topic}: message {k} is missing field {name}") from None
                v = v[key]
        raise
    arr = np.asarray(vals)
    if arr.dtype.kind not in "fi" or arr.ndim != 1:
        raise _fail(path, f"channel {topic}: field {'.'.join(keys)} is not a number in every message")
    return arr.astype(np.float64)


def _check_stamps(path: Path, topic: str, times: NDArray[np.int64], msgs: list[dict[str, Any]]) -> None:
    sec = _column(path, topic, msgs, "timestamp", "sec").astype(np.int64)
    nsec = _column(path, topic, msgs, "timestamp", "nsec").astype(np.int64)
    if not np.array_equal(sec * _NS + nsec, times):
        k = int(np.argmax(sec * _NS + nsec != times))
        raise _fail(path, f"channel {topic}: message {k} timestamp differs from its log time {times[k]} ns")


def read_recording(path: str | os.PathLike[str], *, require_complete: bool = False) -> Recording:
    """Load a testbench MCAP file back into the :class:`Recording` it was written from, bit for bit.

    Arrays come from ``/imu/raw`` (gyro, accel), ``/imu/truth`` (body rate, specific force),
    ``/attitude/truth`` (quaternion) and ``/joints`` (the ``_rad`` fields); ``metadata`` is the
    :data:`RUN_METADATA` record and ``attachments`` all attachments by name. ``/tf`` must be present but
    is derived data and is not decoded.

    Parameters
    ----------
    path : str or Path
        The file.
    require_complete : bool
        Raise if the writer marked the file incomplete (:meth:`McapRunWriter.mark_incomplete`).

    Raises
    ------
    McapFormatError
        Not an MCAP file, truncated, a CRC mismatch, a missing channel or field, or channels whose
        sample times disagree. The message names the failure.
    """
    topics = (TOPIC_IMU_RAW, TOPIC_IMU_TRUTH, TOPIC_ATTITUDE_TRUTH, TOPIC_JOINTS)
    scan = _scan(path, keep=topics)
    p = scan.path
    ids = scan.topic_ids()
    for topic, schema_name in RECORDING_CHANNELS.items():
        if topic not in ids:
            have = ", ".join(sorted(ids)) or "none"
            raise _fail(p, f"missing channel {topic}: not a testbench recording (channels: {have})")
        sid = scan.channels[ids[topic]].schema_id
        got = scan.schemas[sid].name if sid in scan.schemas else "<none>"
        if got != schema_name:
            raise _fail(p, f"channel {topic} has schema {got!r}, expected {schema_name!r}")
    status = _status(scan)
    if status is None:
        raise _fail(p, f"no {STATUS_METADATA} metadata record: not written by testbench")
    if require_complete and status.get("complete") != "true":
        raise _fail(p, f"run is marked incomplete ({status.get('reason') or 'no reason given'})")

    decoded = {t: _decode_all(scan, t) for t in topics}
    time_ns = decoded[TOPIC_IMU_RAW][0]
    for topic in topics:
        times, msgs = decoded[topic]
        if not np.array_equal(times, time_ns):
            raise _fail(
                p,
                f"channel {topic} has {len(times)} samples at times that differ from "
                f"{TOPIC_IMU_RAW} ({len(time_ns)} samples)",
            )
        _check_stamps(p, topic, times, msgs)

    def vec(topic: str, key: str, comps: str) -> NDArray[np.float64]:
        msgs = decoded[topic][1]
        n = len(msgs)
        if n == 0:
            return np.zeros((0, len(comps)))
        return np.column_stack([_column(p, topic, msgs, key, c) for c in comps])

    def joint(key: str) -> NDArray[np.float64]:
        msgs = decoded[TOPIC_JOINTS][1]
        if not msgs:
            return np.zeros((0, len(JOINTS)))
        return np.column_stack([_column(p, TOPIC_JOINTS, msgs, j, key) for j in JOINTS])

    meta = {}
    for record in scan.metadata:
        if record.name == RUN_METADATA:
            meta.update(record.metadata)
    return Recording(
        time_ns=time_ns,
        quaternion=vec(TOPIC_ATTITUDE_TRUTH, "quaternion", "wxyz"),
        body_rate=vec(TOPIC_IMU_TRUTH, "angular_velocity", "xyz"),
        specific_force=vec(TOPIC_IMU_TRUTH, "linear_acceleration", "xyz"),
        joint_angle=joint("angle_rad"),
        joint_rate=joint("rate_rad_s"),
        joint_reference=joint("reference_rad"),
        gyro=vec(TOPIC_IMU_RAW, "angular_velocity", "xyz"),
        accel=vec(TOPIC_IMU_RAW, "linear_acceleration", "xyz"),
        metadata=meta,
        attachments={a.name: bytes(a.data) for a in scan.attachments},
    )


def _status(scan: _Scan) -> dict[str, str] | None:
    for record in scan.metadata:
        if record.name == STATUS_METADATA:
            return dict(record.metadata)
    return None


def file_summary(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Describe a file for ``testbench info`` (after validating its CRCs).

    Returns
    -------
    dict
        ``path``, ``size_bytes``, ``library``, ``profile``, ``complete`` (True / False / None if no
        status record), ``message_count``, ``start_ns``, ``end_ns``, ``duration_s``, ``in_log_time_order``,
        ``channels`` (list of ``{topic, schema, message_encoding, count, start_ns, end_ns}``),
        ``metadata`` (name -> dict), ``attachments`` (list of ``{name, media_type, size_bytes}``),
        ``chunks``, ``compression`` and ``crc`` (which CRCs the file carries: all were checked).
    """
    scan = _scan(path, keep=())
    channels = []
    for cid, ch in scan.channels.items():
        schema = scan.schemas.get(ch.schema_id)
        channels.append(
            {
                "topic": ch.topic,
                "schema": schema.name if schema else "",
                "message_encoding": ch.message_encoding,
                "count": scan.counts[cid],
                "start_ns": scan.first_ns.get(cid),
                "end_ns": scan.last_ns.get(cid),
            }
        )
    # In-order files have first_ns <= last_ns per channel; take min/max over all in any case.
    starts = list(scan.first_ns.values()) + list(scan.last_ns.values())
    ends = starts
    status = _status(scan)
    start = min(starts) if starts else None
    end = max(ends) if ends else None
    metadata: dict[str, dict[str, str]] = {}
    for record in scan.metadata:
        metadata.setdefault(record.name, {}).update(record.metadata)
    return {
        "path": str(scan.path),
        "size_bytes": scan.size,
        "library": scan.header.library if scan.header else "",
        "profile": scan.header.profile if scan.header else "",
        "complete": None if status is None else status.get("complete") == "true",
        "message_count": sum(scan.counts.values()),
        "start_ns": start,
        "end_ns": end,
        "duration_s": (end - start) * 1e-9 if start is not None and end is not None else 0.0,
        "in_log_time_order": scan.in_order,
        "channels": channels,
        "metadata": metadata,
        "attachments": [
            {"name": a.name, "media_type": a.media_type, "size_bytes": len(a.data)} for a in scan.attachments
        ],
        "chunks": scan.chunks,
        "compression": sorted(scan.compression),
        "crc": {
            "data_section": scan.data_crc,
            "chunks": scan.chunk_crcs and scan.chunks > 0,
            "summary": scan.summary_crc,
        },
    }
