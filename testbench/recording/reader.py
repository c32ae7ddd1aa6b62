"""Read testbench MCAP files back: the Recording or RunResult bit for bit, or one channel's messages.

:func:`read_recording` gives the :class:`~testbench.core.samples.Recording` back bit for bit,
:func:`read_run` the whole :class:`~testbench.core.results.RunResult`; :func:`read_channel` decodes one
topic. A complete, indexed file is read through its summary and chunk indexes (the mcap library's
seeking reader with ``topics=``), only the chunks holding the wanted channels, and each channel is
decoded in batches into its arrays (ROS 2 CDR: a batch in the fixed layout of its channel at once, as
numpy structured arrays; any other message by message with mcap-ros2-support): memory holds one chunk
and one batch besides the result. Files of format version 1 (JSON) are refused in one line
(:class:`~testbench.recording.channels.FormatVersionError`); :func:`read_provenance` still reads their
metadata and attachments. A
truncated or unindexed file falls back to a streaming scan (of its intact part, with ``recover``).

Every read checks the framing, the summary CRC, the CRC of every chunk it reads and the data-section CRC
(:mod:`~testbench.recording.integrity`); then the channel list against the contract
(:func:`channels.check_channels`) and every decoded message's fields; failures raise
:class:`~testbench.core.errors.McapFormatError` naming the failure (not an MCAP file, truncated, CRC
mismatch, missing channel, missing field).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Footer, Header, Message, Metadata, Schema
from numpy.typing import NDArray

from testbench.core.results import RAW, EstimateTrack, RunResult
from testbench.core.samples import JOINTS, Recording
from testbench.recording import channel_values, integrity, ros2_cdr
from testbench.recording import channels as ch
from testbench.recording.integrity import fail
from testbench.recording.mcap_order import file_order_messages

#: Messages decoded at a time per channel (bounds the memory of the CDR bytes held).
BATCH = 4096
_NS = 1_000_000_000


class _Decoded:
    """One channel being read: times and the wanted numeric fields (and string values), in batches.

    A batch whose messages all have the fixed CDR layout of the channel's first message (and a file
    whose definition is the contract's) is decoded at once (:class:`ros2_cdr.Layout`); any other
    batch message by message with the file's own definition (mcap-ros2-support).
    """

    def __init__(
        self, path: Path, topic: str, schema: tuple[str, str], fields: list[str], texts: list[str], keep: bool
    ):
        self.path, self.topic, self.fields, self.texts, self.keep = path, topic, fields, texts, keep
        self.schema_name, self.schema_text = schema
        self.times: list[int] = []
        self.pending: list[bytes] = []
        self.parts: dict[str, list[NDArray[np.float64]]] = {f: [] for f in fields}
        self.values: dict[str, set[str]] = {k: set() for k in texts}
        self.messages: list[dict[str, Any]] = []
        self.done = 0
        self._layout: Any = None
        self._contract = False
        try:
            self._contract = self.schema_text == ch.schema_text(self.schema_name)
        except KeyError:
            pass

    def add(self, log_time: int, data: bytes) -> None:
        self.times.append(log_time)
        self.pending.append(data)
        if len(self.pending) >= BATCH:
            self.flush()

    def _decode(self, k: int, data: bytes) -> dict[str, Any]:
        try:
            return ch.decode_message(self.schema_name, data, self.schema_text)
        except ValueError as exc:
            raise fail(self.path, f"channel {self.topic}: message {self.done + k}: {exc}") from None

    def flush(self) -> None:
        datas, self.pending = self.pending, []
        if not datas:
            return
        p, topic, first = self.path, self.topic, self.done
        if self._contract and self._layout is None and not self.keep:
            example = self._decode(0, datas[0])
            self._layout = (ros2_cdr.Layout(ch.registry(), self.schema_name, example), example)
        block = self._layout[0].decode(datas) if self._layout is not None else None
        if block is not None and all(f in block.dtype.fields for f in self.fields):
            for f in self.fields:
                self.parts[f].append(block[f].astype(np.float64))
            example = self._layout[1]
            for k in self.texts:
                self.values[k] |= channel_values.strings(p, topic, [example], k, first=first)
        else:
            msgs = [self._decode(k, d) for k, d in enumerate(datas)]
            for f in self.fields:
                self.parts[f].append(channel_values.columns(p, topic, msgs, *f.split("."), first=first))
            for k in self.texts:
                self.values[k] |= channel_values.strings(p, topic, msgs, k, first=first)
            if self.keep:
                self.messages.extend(msgs)
        self.done += len(datas)

    def finish(self, n: int | None) -> None:
        """Decode what is pending; keep the first ``n`` messages (None: all); sort by time."""
        self.flush()
        t = np.asarray(self.times, dtype=np.int64)
        cols = {f: (np.concatenate(v) if v else np.zeros(0)) for f, v in self.parts.items()}
        if n is not None:
            t = t[:n]
            cols = {f: v[:n] for f, v in cols.items()}
            del self.messages[n:]
        if len(t) > 1 and np.any(np.diff(t) < 0):
            order = np.argsort(t, kind="stable")
            t = t[order]
            cols = {f: v[order] for f, v in cols.items()}
            self.messages = [self.messages[i] for i in order.tolist()]
        self.t_ns, self.cols = t, cols

    def check_stamps(self) -> None:
        """Every message's ``header.stamp`` equals its log time."""
        stamp = self.cols["header.stamp.sec"].astype(np.int64) * _NS
        stamp = stamp + self.cols["header.stamp.nanosec"].astype(np.int64)
        if not np.array_equal(stamp, self.t_ns):
            k = int(np.argmax(stamp != self.t_ns))
            raise fail(
                self.path,
                f"channel {self.topic}: message {k} header.stamp differs from its log time {self.t_ns[k]} ns",
            )

    def vec(self, key: str, comps: str) -> NDArray[np.float64]:
        if len(self.t_ns) == 0:
            return np.zeros((0, len(comps)))
        return np.column_stack([self.cols[f"{key}.{c}"] for c in comps])

    def text(self, key: str) -> str:
        values = self.values[key]
        if len(values) > 1:
            raise fail(
                self.path, f"channel {self.topic}: field {key} changes within the run ({sorted(values)})"
            )
        return values.pop() if values else ""


@dataclass
class _File:
    """A file's records other than messages, and the decoded channels."""

    path: Path
    header: Header | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)
    truncated: bool = False
    decoded: dict[str, _Decoded] = field(default_factory=dict)

    def topics(self) -> dict[str, str]:
        """Topic -> schema name, in channel-id order."""
        out = {}
        for cid in sorted(self.channels):
            c = self.channels[cid]
            out[c.topic] = self.schemas[c.schema_id].name if c.schema_id in self.schemas else "<none>"
        return out

    def record(self, name: str) -> dict[str, str] | None:
        found = [r for r in self.metadata if r.name == name]
        if not found:
            return None
        out: dict[str, str] = {}
        for r in found:
            out.update(r.metadata)
        return out

    def channel(self, topic: str) -> _Decoded:
        if topic not in self.decoded:
            have = ", ".join(sorted(c.topic for c in self.channels.values())) or "none"
            raise fail(self.path, f"missing channel {topic} (channels in the file: {have})")
        return self.decoded[topic]


Plan = Callable[[str, str], tuple[list[str], list[str]] | None]


def _NOTHING(_topic: str, _schema: str) -> None:  # noqa: N802 - a plan that decodes no channel
    return None


def _read(path: str | os.PathLike[str], plan: Plan, *, recover: bool = False, keep: bool = False) -> _File:
    """Read ``path``; ``plan(topic, schema)`` gives the numeric fields and string fields to decode of a
    channel (None: skip it). ``keep``: also keep the decoded messages."""
    p = Path(path)
    out = _File(path=p)
    with integrity.open_file(p) as fh:
        check = integrity.check_file(p, fh, recover=recover)
        out.truncated = check.truncated
        try:
            if check.truncated or not _read_indexed(out, fh, plan, keep):
                _read_streaming(out, fh, plan, keep, recover and check.truncated)
            integrity.check_data_crc(check, fh)
        except Exception as exc:
            raise integrity.read_error(p, exc) from exc
    if out.header is None:
        raise fail(p, "no MCAP header record")
    n = min((len(d.times) for d in out.decoded.values()), default=0) if out.truncated else None
    for d in out.decoded.values():
        d.finish(n)
    return out


def _add_channel(out: _File, channel: Channel, plan: Plan, keep: bool) -> None:
    if channel.schema_id != 0 and channel.schema_id not in out.schemas:
        raise fail(out.path, f"channel {channel.topic} refers to unknown schema id {channel.schema_id}")
    out.channels[channel.id] = channel
    schema = out.schemas[channel.schema_id] if channel.schema_id else None
    name = schema.name if schema is not None else ""
    wanted = plan(channel.topic, name)
    if wanted is not None or plan is not _NOTHING:
        if channel.message_encoding == "json" and ch.spec_of(channel.topic) is not None:
            ch.check_encoding(out.path, channel.topic, "", "json")  # a format-1 file: one line naming it
    if wanted is not None:
        encoding = schema.encoding if schema is not None else ""
        ch.check_encoding(out.path, channel.topic, encoding, channel.message_encoding)
        assert schema is not None
        text = bytes(schema.data).decode("utf-8", errors="replace")
        out.decoded[channel.topic] = _Decoded(out.path, channel.topic, (name, text), *wanted, keep)


def _read_indexed(out: _File, fh: BinaryIO, plan: Plan, keep: bool) -> bool:
    """Read through the summary and chunk indexes; False if the file has none (nothing read)."""
    fh.seek(0)
    reader = SeekingReader(fh, validate_crcs=True, record_size_limit=None)
    summary = reader.get_summary()
    if summary is None or not summary.chunk_indexes:
        return False
    out.header = reader.get_header()
    out.schemas = dict(summary.schemas)
    for cid in sorted(summary.channels):
        _add_channel(out, summary.channels[cid], plan, keep)
    out.metadata = list(reader.iter_metadata())
    out.attachments = list(reader.iter_attachments())
    if out.decoded:
        by_id = {cid: out.decoded.get(c.topic) for cid, c in out.channels.items()}
        # the file's order, a chunk at a time (mcap's log_time_order=False holds every message first)
        ids = [cid for cid, dec in by_id.items() if dec is not None]
        for channel, message in file_order_messages(fh, summary, ids, check_order=False):
            dec = by_id[channel.id]
            assert dec is not None
            dec.add(message.log_time, message.data)
    return True


def _read_streaming(out: _File, fh: BinaryIO, plan: Plan, keep: bool, recover: bool) -> None:
    """Scan the file record by record (a truncated file: its intact part, with ``recover``)."""
    by_id: dict[int, _Decoded | None] = {}
    try:
        for record in integrity.stream_records(fh):
            if isinstance(record, Message):
                if record.channel_id not in out.channels:
                    raise fail(out.path, f"message on unknown channel id {record.channel_id}")
                dec = by_id[record.channel_id]
                if dec is not None:
                    dec.add(record.log_time, record.data)
            elif isinstance(record, Channel):
                if record.id not in out.channels:
                    _add_channel(out, record, plan, keep)
                    by_id[record.id] = out.decoded.get(record.topic)
            elif isinstance(record, Schema):
                out.schemas.setdefault(record.id, record)
            elif isinstance(record, Metadata):
                out.metadata.append(record)
            elif isinstance(record, Attachment):
                out.attachments.append(record)
            elif isinstance(record, Header):
                out.header = record
            elif isinstance(record, Footer):
                break
    except Exception:
        if not recover:
            raise


# --------------------------------------------------------------------------------------------------
# Recordings and runs.

_STAMP = ["header.stamp.sec", "header.stamp.nanosec"]
_VECTORS = {
    ch.IMU: (("angular_velocity", "xyz"), ("linear_acceleration", "xyz")),
    ch.MAGNETIC_FIELD: (("magnetic_field", "xyz"),),
    ch.ATTITUDE: (("quaternion", "wxyz"),),
    ch.ATTITUDE_ESTIMATE: (("quaternion", "wxyz"),),
    ch.GYRO_RATE: (("vector", "xyz"),),
    ch.FILTER_STATE: (("gyro_bias", "xyz"),),
}
_JOINT_FIELDS = ("angle_rad", "rate_rad_s", "reference_rad")
_STATE_FIELDS = ("kp", "alpha_g", "motion_class", "flags")
_DECODED = (
    ch.IMU,
    ch.MAGNETIC_FIELD,
    ch.ATTITUDE,
    ch.ATTITUDE_ESTIMATE,
    ch.GYRO_RATE,
    ch.FILTER_STATE,
    ch.JOINTS_SCHEMA,
)


def _fields(schema: str) -> tuple[list[str], list[str]]:
    """What the readers decode of a contract channel: its stamp and the exact-value fields."""
    fields = list(_STAMP)
    for key, comps in _VECTORS.get(schema, ()):
        fields += [f"{key}.{c}" for c in comps]
    if schema == ch.JOINTS_SCHEMA:
        fields += [f"{j}.{f}" for j in JOINTS for f in _JOINT_FIELDS]
    texts: list[str] = []
    if schema == ch.FILTER_STATE:
        fields += list(_STATE_FIELDS)
        texts = ["filter", "gyro_source"]
    return fields, texts


_READ_TOPICS = (*ch.RECORDING_TOPICS, ch.TOPIC_ATTITUDE_REFERENCE, *ch.MAG_TOPICS)


def _recording_plan(topic: str, schema: str) -> tuple[list[str], list[str]] | None:
    return _fields(schema) if topic in _READ_TOPICS and schema in _DECODED else None


def _run_plan(topic: str, schema: str) -> tuple[list[str], list[str]] | None:
    hit = ch.spec_of(topic)
    if hit is None or hit[0].schema_name != schema or schema not in _DECODED or hit[0] is ch.IMU_EST:
        return None  # /imu/<estimator>/data repeats /attitude/<estimator> and /imu/raw: not decoded
    return _fields(schema)


def read_recording(
    path: str | os.PathLike[str], *, require_complete: bool = False, recover: bool = False
) -> Recording:
    """Load a testbench MCAP file back into the :class:`Recording` it was written from, bit for bit.

    Arrays come from ``/imu/raw`` (gyro, accel), ``/imu/truth`` (body rate, specific force),
    ``/attitude/truth`` (quaternion), ``/joints`` (the ``_rad`` fields) and, when the file has them,
    ``/mag/raw`` (mag) and ``/mag/truth`` (magnetic_field; None without them); ``metadata`` is the
    ``testbench.run`` record and ``attachments`` all attachments by name. ``/tf`` must be present but
    is derived data and is not decoded.

    A processed recording (``testbench process``, run metadata ``source = recording``) has no
    simulated truth: its Recording says so (:attr:`Recording.truth` ``"reference"``, with
    ``quaternion`` from ``/attitude/reference``, or ``"none"``) and its other truth arrays are NaN.

    Parameters
    ----------
    path : str or Path
        The file.
    require_complete : bool
        Raise if the writer marked the file incomplete (:meth:`McapRunWriter.mark_incomplete`).
    recover : bool
        Read a truncated file up to its last intact chunk (the samples every channel has) instead of
        raising :class:`~testbench.core.errors.TruncatedMcapError`.

    Raises
    ------
    McapFormatError
        Not an MCAP file, truncated, a CRC mismatch, a missing channel or field, or channels whose
        sample times disagree. The message names the failure.
    """
    f = _read(path, _recording_plan, recover=recover)
    contract = {t for t in f.topics() if ch.spec_of(t) is not None and not ch.spec_of(t)[0].run_only}
    ch.check_channels(f.path, {t: s for t, s in f.topics().items() if t in contract}, _source(f))
    return _recording(f, require_complete)


def _source(f: _File) -> str | None:
    return (f.record(ch.RUN_METADATA) or {}).get("source")


def _recording(f: _File, require_complete: bool) -> Recording:
    p = f.path
    status = f.record(ch.STATUS_METADATA)
    if status is None and not f.truncated:  # a cut file lost its closing status record
        raise fail(p, f"no {ch.STATUS_METADATA} metadata record: not written by testbench")
    if require_complete and (status is None or status.get("complete") != "true"):
        raise fail(p, f"run is marked incomplete ({(status or {}).get('reason') or 'no reason given'})")
    time_ns = f.channel(ch.TOPIC_IMU_RAW).t_ns
    metadata = f.record(ch.RUN_METADATA) or {}
    if _source(f) == ch.SOURCE_RECORDING:
        return _processed(f, time_ns, metadata)
    for topic in ch.RECORDING_TOPICS:
        _same_times(f, topic, time_ns)
    joints = f.channel(ch.TOPIC_JOINTS)

    def joint(key: str) -> NDArray[np.float64]:
        if len(time_ns) == 0:
            return np.zeros((0, len(JOINTS)))
        return np.column_stack([joints.cols[f"{j}.{key}"] for j in JOINTS])

    return Recording(
        time_ns=time_ns,
        quaternion=f.channel(ch.TOPIC_ATTITUDE_TRUTH).vec("quaternion", "wxyz"),
        body_rate=f.channel(ch.TOPIC_IMU_TRUTH).vec("angular_velocity", "xyz"),
        specific_force=f.channel(ch.TOPIC_IMU_TRUTH).vec("linear_acceleration", "xyz"),
        joint_angle=joint("angle_rad"),
        joint_rate=joint("rate_rad_s"),
        joint_reference=joint("reference_rad"),
        gyro=f.channel(ch.TOPIC_IMU_RAW).vec("angular_velocity", "xyz"),
        accel=f.channel(ch.TOPIC_IMU_RAW).vec("linear_acceleration", "xyz"),
        metadata=metadata,
        attachments={a.name: bytes(a.data) for a in f.attachments},
        **_mag(f, time_ns, True),
    )


def _mag(f: _File, time_ns: NDArray[np.int64], simulated: bool) -> dict[str, Any]:
    """``mag`` and ``magnetic_field`` of a file: from ``/mag/raw`` (in our frames) and, simulated,
    ``/mag/truth``; a processed recording's field is NaN (unknown); None without ``/mag/raw``."""
    if ch.TOPIC_MAG_RAW not in f.topics():
        return {}
    mag = _InFrames(f).vec(_same_times(f, ch.TOPIC_MAG_RAW, time_ns).vec("magnetic_field", "xyz"))
    if simulated:
        field = _same_times(f, ch.TOPIC_MAG_TRUTH, time_ns).vec("magnetic_field", "xyz")
    else:
        field = np.broadcast_to(np.full(3, np.nan), (len(time_ns), 3))
    return {"mag": mag, "magnetic_field": field}


class _InFrames:
    """A file's body vectors and attitudes back in our frames (the inverse of the writer's
    :class:`~testbench.recording.messages.OutFrames`): vectors exactly, attitudes to rounding;
    a file in our frames is read as is (bit for bit)."""

    def __init__(self, f: _File) -> None:
        self.frames = ch.FileFrames.of(f.record(ch.FRAMES_METADATA) or {})

    def vec(self, v: NDArray[np.float64]) -> NDArray[np.float64]:
        from filters.conventions import body_to_ours

        return v if self.frames.ours else body_to_ours(v, self.frames.body)

    def quat(self, q: NDArray[np.float64], estimate: bool = False) -> NDArray[np.float64]:
        from filters.conventions import attitude_to_ours, estimate_to_ours

        if self.frames.ours:
            return q
        convert = estimate_to_ours if estimate else attitude_to_ours
        ok = np.all(np.isfinite(q), axis=1)
        out = np.full(q.shape, np.nan)
        if ok.any():
            out[ok] = convert(q[ok], self.frames.body, self.frames.nav)
        return out


def _processed(f: _File, time_ns: NDArray[np.int64], metadata: dict[str, str]) -> Recording:
    """A processed recording: the IMU, the reference if any, NaN for the truth it does not have;
    in our frames whatever frames the file is in (:class:`_InFrames`)."""
    n = len(time_ns)
    inf = _InFrames(f)
    raw = _same_times(f, ch.TOPIC_IMU_RAW, time_ns)
    if ch.TOPIC_ATTITUDE_REFERENCE in f.topics():
        quaternion, truth = (
            inf.quat(_same_times(f, ch.TOPIC_ATTITUDE_REFERENCE, time_ns).vec("quaternion", "wxyz")),
            "reference",
        )
    else:
        quaternion, truth = np.full((n, 4), np.nan), "none"
    return Recording(
        time_ns=time_ns,
        quaternion=quaternion,
        body_rate=np.full((n, 3), np.nan),
        specific_force=np.full((n, 3), np.nan),
        joint_angle=np.full((n, len(JOINTS)), np.nan),
        joint_rate=np.full((n, len(JOINTS)), np.nan),
        joint_reference=np.full((n, len(JOINTS)), np.nan),
        gyro=inf.vec(raw.vec("angular_velocity", "xyz")),
        accel=inf.vec(raw.vec("linear_acceleration", "xyz")),
        metadata=metadata,
        attachments={a.name: bytes(a.data) for a in f.attachments},
        truth=truth,
        **_mag(f, time_ns, False),
    )


def _same_times(f: _File, topic: str, time_ns: NDArray[np.int64]) -> _Decoded:
    d = f.channel(topic)
    if not np.array_equal(d.t_ns, time_ns):
        raise fail(
            f.path,
            f"channel {topic} has {len(d.t_ns)} samples at times that differ from "
            f"{ch.TOPIC_IMU_RAW} ({len(time_ns)} samples)",
        )
    d.check_stamps()
    return d


def read_run(
    path: str | os.PathLike[str], *, require_complete: bool = False, recover: bool = False
) -> RunResult:
    """Load a file written by :func:`~testbench.recording.writer.write_run_file` back into its
    :class:`RunResult`, bit for bit (a processed recording in its input's frames: back in ours,
    the vectors bit for bit, the attitudes to rounding).

    The recording comes from the channels :func:`read_recording` reads; ``denoised[name]`` from
    ``/gyro/<name>``; ``estimates[name]`` from ``/attitude/<name>`` (quaternion) and
    ``/filter/<name>/state`` (filter, gyro_source, kp, alpha, motion_class, bias); ``settings`` from
    the ``testbench.estimation`` record (empty if the file has none). Denoisers and estimators come
    in the order the writer registered their channels. A file from
    :func:`~testbench.recording.writer.write_recording_file` gives a RunResult without estimates.
    ``/tf`` and ``/scene`` are derived data and are not decoded.

    Raises
    ------
    McapFormatError
        Everything :func:`read_recording` raises for, plus: an estimator channel with the wrong schema
        or without its partner (``/attitude/<e>`` and ``/filter/<e>/state`` come in pairs), samples
        at other times than ``/imu/raw``, a missing or non-numeric field, a ``filter`` /
        ``gyro_source`` that is not one string for the whole run, a ``motion_class`` that is not a
        small integer, or an estimator reading a gyro stream the file does not carry.
    """
    f = _read(path, _run_plan, recover=recover)
    p = f.path
    found = ch.check_channels(p, f.topics(), _source(f))
    rec = _recording(f, require_complete)
    inf = _InFrames(f)
    denoised = {
        name: inf.vec(_same_times(f, ch.gyro_topic(name), rec.time_ns).vec("vector", "xyz"))
        for name in found.denoisers
    }
    estimates = {}
    for name in found.estimators:
        a_topic, s_topic = ch.attitude_topic(name), ch.filter_state_topic(name)
        att, st = _same_times(f, a_topic, rec.time_ns), _same_times(f, s_topic, rec.time_ns)
        mc = st.cols["motion_class"]
        if np.any(mc != np.round(mc)) or np.any(np.abs(mc) > 127):
            raise fail(p, f"channel {s_topic}: field motion_class is not a small integer in every message")
        flags = st.cols["flags"]
        if np.any(flags != np.round(flags)) or np.any(flags < 0) or np.any(flags > 65535):
            raise fail(p, f"channel {s_topic}: field flags is not a 16-bit unsigned integer in every message")
        source = st.text("gyro_source") or RAW
        if source != RAW and source not in denoised:
            raise fail(
                p,
                f"estimator {name!r} reads gyro stream {source!r}, "
                f"but the file has no {ch.gyro_topic(source)}",
            )
        estimates[name] = EstimateTrack(
            name=name,
            filter=st.text("filter"),
            gyro_source=source,
            quaternion=inf.quat(att.vec("quaternion", "wxyz"), estimate=True),
            bias=inf.vec(st.vec("gyro_bias", "xyz")),
            kp=st.cols["kp"],
            alpha=st.cols["alpha_g"],
            motion_class=mc.astype(np.int8),
            flags=flags.astype(np.uint16),
        )
    settings = f.record(ch.ESTIMATION_METADATA) or {}
    return RunResult(recording=rec, denoised=denoised, estimates=estimates, settings=settings)


# --------------------------------------------------------------------------------------------------
# Single channels.


def read_channels(
    path: str | os.PathLike[str], topics: list[str] | tuple[str, ...]
) -> dict[str, tuple[NDArray[np.int64], list[dict[str, Any]]]]:
    """Log times (int64 ns) and decoded messages (nested dicts, ROS 2 field names; decoded one by
    one by mcap-ros2-support) of each of ``topics``, CRCs validated, in one
    pass over the file (through the chunk indexes).

    Raises
    ------
    McapFormatError
        If the file is not a valid MCAP file, fails a CRC check, or has no channel of ``topics``.
    """
    wanted = set(topics)
    f = _read(path, lambda topic, _schema: ([], []) if topic in wanted else None, keep=True)
    return {t: (f.channel(t).t_ns, f.channel(t).messages) for t in topics}


def read_channel(path: str | os.PathLike[str], topic: str) -> tuple[NDArray[np.int64], list[dict[str, Any]]]:
    """:func:`read_channels` for one topic."""
    return read_channels(path, [topic])[topic]


def read_provenance(path: str | os.PathLike[str]) -> tuple[dict[str, str], dict[str, bytes]]:
    """The ``testbench.run`` metadata record and the attachments of a testbench file, CRCs checked,
    without decoding any message: what ``testbench rerun`` needs, so it also re-creates files of
    format version 1 (JSON) in the current format.

    Raises
    ------
    McapFormatError
        If the file is not a valid MCAP file or has no ``testbench.run`` record.
    """
    f = _read(path, _NOTHING)
    metadata = f.record(ch.RUN_METADATA)
    if metadata is None:
        raise fail(f.path, f"no {ch.RUN_METADATA} metadata record: not written by testbench")
    return metadata, {a.name: bytes(a.data) for a in f.attachments}


def read_frames(path: str | os.PathLike[str]) -> ch.FileFrames:
    """The frames a testbench file's messages are in (its ``testbench.frames`` record; ours if none)."""
    return ch.FileFrames.of(_read(path, _NOTHING).record(ch.FRAMES_METADATA) or {})


# --------------------------------------------------------------------------------------------------
# Value checks of a decoded recording.

#: Fields of a :class:`Recording` and the channel each was decoded from.
_RECORDING_FIELDS = (
    ("quaternion", ch.TOPIC_ATTITUDE_TRUTH),
    ("body_rate", ch.TOPIC_IMU_TRUTH),
    ("specific_force", ch.TOPIC_IMU_TRUTH),
    ("joint_angle", ch.TOPIC_JOINTS),
    ("joint_rate", ch.TOPIC_JOINTS),
    ("joint_reference", ch.TOPIC_JOINTS),
    ("gyro", ch.TOPIC_IMU_RAW),
    ("accel", ch.TOPIC_IMU_RAW),
    ("magnetic_field", ch.TOPIC_MAG_TRUTH),
    ("mag", ch.TOPIC_MAG_RAW),
)


def check_finite_recording(path: str | os.PathLike[str], rec: Recording) -> None:
    """Refuse a recording with a NaN or infinite truth or IMU sample (a damaged or crafted file).

    Raises
    ------
    McapFormatError
        Naming the channel, the field and the time of the first non-finite sample.
    """
    for name, topic in _RECORDING_FIELDS:
        if not rec.has_truth and topic not in (ch.TOPIC_IMU_RAW, ch.TOPIC_MAG_RAW):
            continue  # truth a processed recording does not have (or a reference's gaps): NaN by design
        if getattr(rec, name) is None:
            continue  # no magnetometer
        values = np.asarray(getattr(rec, name))
        if values.size and not np.all(np.isfinite(values)):
            bad = int(np.argmax(~np.all(np.isfinite(values.reshape(len(values), -1)), axis=1)))
            raise fail(
                Path(path),
                f"channel {topic}: non-finite {name} sample at t = {rec.time_ns[bad] * 1e-9:.3f} s "
                "(the file is damaged or was not written by testbench)",
            )
