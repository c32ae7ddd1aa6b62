"""MCAP output and input (design.md section 6): exact round trip, schemas, atomic writes, damage.

The Node tests run the independent TypeScript reader (``tests/js/verify_mcap.mjs``, @mcap/core and
@foxglove/schemas). They need ``node`` and ``npm ci --prefix tests/js``; without them they are skipped,
except under ``CI=true`` where they fail.
"""

from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from scipy.spatial.transform import Rotation

from filters.conventions import euler_to_quat, quat_multiply
from testbench import errors
from testbench import mcap_io as mi
from testbench import mcap_schemas as ms
from testbench.errors import McapFormatError
from testbench.recording import JOINTS, Recording
from testbench.tf import FrameSpec

JS_DIR = Path(__file__).resolve().parent / "js"
N = 300


def skip_or_fail(reason: str) -> None:
    """Skip with ``reason``; under ``CI=true`` fail instead (CI must run every check)."""
    if os.environ.get("CI", "").lower() in ("true", "1", "yes"):
        pytest.fail(f"CI requires this check: {reason}")
    pytest.skip(reason)


def need_jsonschema() -> Any:
    try:
        import jsonschema
    except ImportError:
        skip_or_fail("the Python package jsonschema is not installed (pip install 'jsonschema>=4')")
    return jsonschema


# --------------------------------------------------------------------------------------------------
# Fixtures: a hand-made truth tree and a random but valid recording whose attitude is that tree's.


def make_frames() -> list[FrameSpec]:
    """world -> base -> outer (main hinge, body y) -> platform (pitch hinge, body x) -> imu."""
    return [
        FrameSpec("world", "base", (0.0, 0.0, 0.05)),
        FrameSpec("base", "outer", (0.0, 0.0, 0.3), joint="main", axis=(0.0, 1.0, 0.0)),
        FrameSpec(
            "outer",
            "platform",
            (0.01, 0.0, 0.02),
            rotation=tuple(euler_to_quat([0.001, -0.002, 0.003])),
            joint="pitch",
            axis=(1.0, 0.0, 0.0),
        ),
        FrameSpec(
            "platform", "imu", (0.02, -0.01, 0.015), rotation=tuple(euler_to_quat([0.004, 0.002, -0.03]))
        ),
    ]


def make_recording(n: int = N, seed: int = 1) -> Recording:
    rng = np.random.default_rng(seed)
    frames = make_frames()
    time_ns = np.arange(n, dtype=np.int64) * 50_000_000 + 1_999_999_999  # crosses whole seconds
    joint_angle = np.column_stack([rng.uniform(-0.6, 0.6, n), rng.uniform(-0.4, 0.4, n)])
    q = None
    for f in frames:
        fq = f.quaternions(joint_angle[:, JOINTS.index(f.joint)] if f.joint else np.zeros(n))
        q = fq if q is None else quat_multiply(q, fq)

    def noise(*shape: int) -> np.ndarray:
        return rng.standard_normal(shape)

    gyro = noise(n, 3) * 0.01
    # awkward doubles that a lossy encoder would not carry: signed zero, subnormal, huge, tiny, 0.1
    gyro[0] = [-0.0, 5e-324, 1e300]
    gyro[1] = [1e-17, 0.1, -2.0 / 3.0]
    return Recording(
        time_ns=time_ns,
        quaternion=q,
        body_rate=noise(n, 3) * 0.1,
        specific_force=noise(n, 3) + [0.0, 0.0, 9.80665],
        joint_angle=joint_angle,
        joint_rate=noise(n, 2) * 0.1,
        joint_reference=joint_angle + 1e-3 * noise(n, 2),
        gyro=gyro,
        accel=noise(n, 3) + [0.0, 0.0, 9.80665],
        metadata={
            "config": 'name = "swing"\n[motion]\namplitude_deg = 20.0\n',
            "seed": "42",
            "versions": "x",
        },
        attachments={
            "turntable.xml": b"<mujoco model='turntable'/>\n",
            "swing.toml": b'name = "swing"\n',
        },
    )


@pytest.fixture(scope="module")
def rec() -> Recording:
    return make_recording()


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory, rec: Recording) -> Path:
    path = tmp_path_factory.mktemp("mcap") / "run.mcap"
    mi.write_recording_file(path, rec, make_frames())
    return path


def assert_bit_equal(a: np.ndarray, b: np.ndarray, name: str) -> None:
    assert a.dtype == b.dtype and a.shape == b.shape, name
    assert a.tobytes() == b.tobytes(), f"{name} differs"


def chunk_offsets(path: Path) -> list[tuple[int, int]]:
    """(start of compressed data, its length) of every chunk, from the summary."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    out = []
    for ci in summary.chunk_indexes:
        head = 1 + 8 + 8 + 8 + 8 + 4 + 4 + len(ci.compression) + 8
        out.append((ci.chunk_start_offset + head, ci.compressed_size))
    return out


def damaged_copy(src: Path, dst: Path, offset: int) -> Path:
    data = bytearray(src.read_bytes())
    data[offset] ^= 0x5A
    dst.write_bytes(bytes(data))
    return dst


# --------------------------------------------------------------------------------------------------
# Round trip.


def test_round_trip_is_bit_exact(written: Path, rec: Recording) -> None:
    back = mi.read_recording(written, require_complete=True)
    for name in Recording.ARRAY_FIELDS:
        assert_bit_equal(getattr(rec, name), getattr(back, name), name)
    assert back.metadata == rec.metadata
    assert back.attachments == rec.attachments


def test_streamed_slices_equal_one_shot(tmp_path: Path, rec: Recording, written: Path) -> None:
    path = tmp_path / "streamed.mcap"
    frames = make_frames()
    with mi.McapRunWriter(path) as w:
        w.add_metadata(mi.RUN_METADATA, rec.metadata)
        for name, data in rec.attachments.items():
            w.add_attachment(name, data)
        for start in range(0, N, 70):
            w.write_recording(rec, frames, start, min(start + 70, N))
    back = mi.read_recording(path)
    for name in Recording.ARRAY_FIELDS:
        assert_bit_equal(getattr(rec, name), getattr(back, name), name)
    a, b = mi.read_channel(path, mi.TOPIC_TF), mi.read_channel(written, mi.TOPIC_TF)
    assert np.array_equal(a[0], b[0]) and a[1] == b[1]


def test_messages_are_compact_json_in_log_time_order(written: Path, rec: Recording) -> None:
    last = -1
    counts: dict[str, int] = {}
    with open(written, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            assert message.log_time >= last
            last = message.log_time
            assert message.publish_time == message.log_time
            payload = json.loads(message.data)
            # byte-identical to json.dumps with compact separators (the fast templates are faithful)
            assert message.data == json.dumps(payload, separators=(",", ":")).encode()
            ts = payload["timestamp"]
            assert ts["sec"] * 1_000_000_000 + ts["nsec"] == message.log_time
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts == {"/tf": 4 * N, "/imu/raw": N, "/imu/truth": N, "/attitude/truth": N, "/joints": N}


def test_channel_payloads(written: Path, rec: Recording) -> None:
    t, raw = mi.read_channel(written, "/imu/raw")
    assert_bit_equal(t, rec.time_ns, "time")
    assert raw[1] == {
        "timestamp": {"sec": 2, "nsec": 49_999_999},
        "frame_id": "imu",
        "angular_velocity": {"x": 1e-17, "y": 0.1, "z": -2.0 / 3.0},
        "linear_acceleration": dict(zip("xyz", rec.accel[1].tolist(), strict=True)),
    }
    _, att = mi.read_channel(written, "/attitude/truth")
    euler = np.degrees(rec.euler)
    assert list(att[5]["quaternion"]) == ["w", "x", "y", "z"]
    assert att[5]["quaternion"]["w"] == rec.quaternion[5, 0]
    assert [att[5][k] for k in ("roll_deg", "pitch_deg", "heading_deg")] == euler[5].tolist()
    _, joints = mi.read_channel(written, "/joints")
    m = joints[7]["main"]
    assert m["angle_rad"] == rec.joint_angle[7, 0] and m["reference_rad"] == rec.joint_reference[7, 0]
    assert m["angle_deg"] == np.degrees(rec.joint_angle[7, 0])
    assert joints[7]["pitch"]["rate_deg_s"] == np.degrees(rec.joint_rate[7, 1])


def test_tf_chain_composes_to_truth_attitude(written: Path, rec: Recording) -> None:
    times, tfs = mi.read_channel(written, mi.TOPIC_TF)
    edges = [(f.parent, f.child) for f in make_frames()]
    assert [(m["parent_frame_id"], m["child_frame_id"]) for m in tfs[:4]] == edges
    assert np.array_equal(times, np.repeat(rec.time_ns, 4))
    rot = Rotation.from_quat([[m["rotation"][c] for c in "xyzw"] for m in tfs])  # scalar last: foxglove order
    composed = rot[0::4] * rot[1::4] * rot[2::4] * rot[3::4]  # world->base->outer->platform->imu
    truth = Rotation.from_quat(rec.quaternion[:, [1, 2, 3, 0]])
    assert np.max((composed.inv() * truth).magnitude()) < 1e-12
    trans = [[m["translation"][c] for c in "xyz"] for m in tfs[:4]]
    assert trans == [list(f.translation) for f in make_frames()]


def test_metadata_attachments_and_summary(written: Path, rec: Recording) -> None:
    s = mi.file_summary(written)
    assert s["complete"] is True
    assert s["message_count"] == 8 * N
    assert {c["topic"]: (c["schema"], c["count"]) for c in s["channels"]} == {
        "/tf": ("foxglove.FrameTransform", 4 * N),
        "/imu/raw": ("testbench.Imu", N),
        "/imu/truth": ("testbench.Imu", N),
        "/attitude/truth": ("testbench.Attitude", N),
        "/joints": ("testbench.Joints", N),
    }
    assert s["start_ns"] == rec.time_ns[0] and s["end_ns"] == rec.time_ns[-1]
    assert s["duration_s"] == pytest.approx((N - 1) * 0.05)
    assert s["metadata"][mi.RUN_METADATA] == rec.metadata
    status = s["metadata"][mi.STATUS_METADATA]
    assert status["complete"] == "true" and status["messages"] == str(8 * N)
    assert status["version.mcap"] and status["version.foxglove_schemas"] == ms.FOXGLOVE_SCHEMAS_VERSION
    assert {a["name"]: a["media_type"] for a in s["attachments"]} == {
        "turntable.xml": "application/xml",
        "swing.toml": "application/toml",
    }
    assert s["compression"] == ["zstd"] and s["chunks"] >= 1
    assert s["crc"] == {"data_section": True, "chunks": True, "summary": True}
    assert s["in_log_time_order"] is True


def test_mark_incomplete(tmp_path: Path, rec: Recording) -> None:
    path = tmp_path / "partial.mcap"
    with mi.McapRunWriter(path) as w:
        w.add_metadata(mi.RUN_METADATA, rec.metadata)
        w.write_recording(rec, make_frames(), 0, 10)
        w.mark_incomplete("stopped by user")
    assert mi.file_summary(path)["complete"] is False
    assert len(mi.read_recording(path)) == 10
    with pytest.raises(McapFormatError, match="incomplete.*stopped by user"):
        mi.read_recording(path, require_complete=True)


def test_writer_rejects_time_going_backwards_and_nan(tmp_path: Path, rec: Recording) -> None:
    with mi.McapRunWriter(tmp_path / "order.mcap") as w:
        w.write_recording(rec, make_frames(), 0, 10)
        with pytest.raises(ValueError, match="log-time order"):
            w.write_recording(rec, make_frames(), 5, 10)
        w.register("/note", ms.GYRO_RATE)
        with pytest.raises(ValueError, match="log-time order"):
            w.write("/note", int(rec.time_ns[0]), {})
        with pytest.raises(ValueError, match="NaN"):
            w.write("/note", int(rec.time_ns[20]), {"x": float("nan")})
    bad = make_recording(5)
    bad.gyro[3, 1] = np.inf
    with pytest.raises(ValueError, match="gyro.*sample 3"):
        mi.write_recording_file(tmp_path / "nan.mcap", bad, make_frames())
    assert not (tmp_path / "nan.mcap").exists()


def test_write_merged_interleaves_by_time(tmp_path: Path) -> None:
    path = tmp_path / "merged.mcap"
    with mi.McapRunWriter(path) as w:
        w.register("/a", ms.GYRO_RATE)
        w.register("/b", ms.GYRO_RATE)

        def msg(t: int) -> dict[str, Any]:
            return {"timestamp": mi.split_ns(t), "angular_velocity": {"x": 0.0, "y": 0.0, "z": float(t)}}

        ta, tb = [0, 20, 40], [10, 20, 30]
        w.write_merged([("/a", ta, [msg(t) for t in ta]), ("/b", tb, [msg(t) for t in tb])])
        w.write("/a", 40, msg(40))
    with open(path, "rb") as f:
        seen = [(c.topic, m.log_time) for _, c, m in make_reader(f).iter_messages(log_time_order=False)]
    assert seen == [("/a", 0), ("/b", 10), ("/a", 20), ("/b", 20), ("/b", 30), ("/a", 40), ("/a", 40)]


# --------------------------------------------------------------------------------------------------
# Schemas.


def test_custom_schemas_obey_the_viewer_subset() -> None:
    jsonschema = need_jsonschema()

    def walk(node: Any, where: str) -> None:
        assert isinstance(node, dict), where
        for key in ("$ref", "oneOf", "anyOf", "allOf", "$defs", "definitions"):
            assert key not in node, f"{where}: {key}"
        assert isinstance(node.get("type"), str), f"{where}: type must be one string"
        if node["type"] == "object":
            assert isinstance(node.get("properties"), dict) and node["properties"], where
            for name, sub in node["properties"].items():
                walk(sub, f"{where}.{name}")
        elif node["type"] == "array":
            assert node["items"]["type"] != "array", f"{where}: nested array"
            walk(node["items"], f"{where}[]")

    assert set(ms.CUSTOM_SCHEMAS) == {
        ms.IMU,
        ms.ATTITUDE,
        ms.ATTITUDE_ESTIMATE,
        ms.JOINTS_SCHEMA,
        ms.GYRO_RATE,
        ms.FILTER_STATE,
    }
    for name, schema in ms.CUSTOM_SCHEMAS.items():
        assert schema["title"] == name
        walk(schema, name)
        assert ms.subset_violations(schema) == []
        jsonschema.validators.validator_for(schema).check_schema(schema)
        ts = schema["properties"]["timestamp"]["properties"]
        assert ts["sec"]["type"] == ts["nsec"]["type"] == "integer"


def test_subset_checker_catches_violations() -> None:
    bad = {
        "type": "object",
        "properties": {
            "a": {"type": ["number", "null"]},
            "b": {"$ref": "#/x", "type": "object", "properties": {"c": {"type": "number"}}},
            "d": {"oneOf": [{"type": "number"}]},
            "e": {"type": "array", "items": {"type": "array", "items": {"type": "number"}}},
            "f": {"type": "object"},
        },
    }
    problems = "\n".join(ms.subset_violations(bad))
    for fragment in ("a: 'type'", "b: uses $ref", "d: uses oneOf", "e: nested array", "f: object without"):
        assert fragment in problems


def test_tf_messages_validate_against_the_official_schema(written: Path) -> None:
    jsonschema = need_jsonschema()
    official = json.loads((ms.FOXGLOVE_SCHEMA_DIR / "FrameTransform.json").read_text())
    assert official["title"] == "foxglove.FrameTransform"
    assert set(official["properties"]["rotation"]["properties"]) == {"x", "y", "z", "w"}
    validator = jsonschema.validators.validator_for(official)(official)
    _, tfs = mi.read_channel(written, mi.TOPIC_TF)
    for m in tfs:
        validator.validate(m)
    with pytest.raises(jsonschema.ValidationError):
        validator.validate({**tfs[0], "rotation": {"x": 0.0, "y": 0.0, "z": 0.0}})
    # the schema the file carries for /tf is the vendored official one
    with open(written, "rb") as f:
        schemas = {s.name: s for s in make_reader(f).get_summary().schemas.values()}
    assert json.loads(schemas["foxglove.FrameTransform"].data) == official
    assert schemas["foxglove.FrameTransform"].encoding == "jsonschema"


def test_custom_messages_validate_against_their_schemas(written: Path) -> None:
    jsonschema = need_jsonschema()
    for topic, name in mi.RECORDING_CHANNELS.items():
        validator = jsonschema.Draft202012Validator(ms.schema(name))
        _, msgs = mi.read_channel(written, topic)
        for m in msgs[:50]:
            validator.validate(m)


def test_vendored_foxglove_schemas_load() -> None:
    jsonschema = need_jsonschema()
    for name in ms.FOXGLOVE_TYPES:
        s = ms.foxglove_schema(name)
        assert s["title"] == name
        jsonschema.validators.validator_for(s).check_schema(s)
    assert ms.FOXGLOVE_SCHEMAS_VERSION in (ms.FOXGLOVE_SCHEMA_DIR / "README.md").read_text()


# --------------------------------------------------------------------------------------------------
# Atomic writes.


def test_exception_leaves_no_target_and_no_temp(tmp_path: Path, rec: Recording) -> None:
    path = tmp_path / "boom.mcap"
    with pytest.raises(RuntimeError, match="boom"), mi.McapRunWriter(path) as w:
        w.write_recording(rec, make_frames(), 0, 50)
        assert any(p.name.endswith(".partial") for p in tmp_path.iterdir())
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_existing_target_is_kept_without_force(tmp_path: Path, rec: Recording) -> None:
    path = tmp_path / "run.mcap"
    path.write_bytes(b"precious")
    with pytest.raises(FileExistsError) as info:
        mi.write_recording_file(path, rec, make_frames())
    assert isinstance(info.value, errors.TestbenchError)
    assert "exists" in str(info.value) and "--force" in str(info.value)
    assert path.read_bytes() == b"precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]
    mi.write_recording_file(path, rec, make_frames(), force=True)
    assert len(mi.read_recording(path)) == N
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]


def test_target_appearing_during_write_is_not_clobbered(tmp_path: Path, rec: Recording) -> None:
    path = tmp_path / "race.mcap"
    with pytest.raises(mi.McapExistsError), mi.McapRunWriter(path) as w:
        w.write_recording(rec, make_frames(), 0, 5)
        path.write_bytes(b"other writer")
    assert path.read_bytes() == b"other writer"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["race.mcap"]


# --------------------------------------------------------------------------------------------------
# Damaged and foreign files.


def test_flipped_byte_in_chunk(tmp_path: Path, written: Path) -> None:
    start, size = chunk_offsets(written)[0]
    bad = damaged_copy(written, tmp_path / "flip.mcap", start + size // 2)
    with pytest.raises(McapFormatError, match="CRC|damaged"):
        mi.read_recording(bad)


def test_flipped_chunk_crc_names_the_crc(tmp_path: Path, written: Path) -> None:
    start, _ = chunk_offsets(written)[0]
    crc_at = start - (8 + 4 + len("zstd") + 4)  # uncompressed_crc field of the chunk record
    bad = damaged_copy(written, tmp_path / "crc.mcap", crc_at)
    with pytest.raises(McapFormatError, match="chunk CRC mismatch"):
        mi.read_recording(bad)


def test_flipped_byte_outside_chunks_fails_data_section_crc(tmp_path: Path, written: Path) -> None:
    data = written.read_bytes()
    at = data.index(b"amplitude_deg")  # inside the run metadata record, not in a chunk
    bad = damaged_copy(written, tmp_path / "meta.mcap", at)
    with pytest.raises(McapFormatError, match="data section CRC mismatch"):
        mi.file_summary(bad)


def test_flipped_byte_in_summary(tmp_path: Path, written: Path) -> None:
    data = written.read_bytes()
    summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 29 + 9)[0]
    bad = damaged_copy(written, tmp_path / "summary.mcap", summary_start + 30)
    with pytest.raises(McapFormatError, match="summary CRC mismatch"):
        mi.read_recording(bad)


@pytest.mark.parametrize("keep", [0.5, 0.999])
def test_truncated_file(tmp_path: Path, written: Path, keep: float) -> None:
    data = written.read_bytes()
    bad = tmp_path / "cut.mcap"
    bad.write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(McapFormatError, match="truncated"):
        mi.read_recording(bad)


def test_not_an_mcap_file(tmp_path: Path) -> None:
    bad = tmp_path / "notes.mcap"
    bad.write_text("hello, this is not MCAP\n" * 10)
    with pytest.raises(McapFormatError, match="not an MCAP file"):
        mi.read_recording(bad)
    with pytest.raises(McapFormatError, match="no such file"):
        mi.file_summary(tmp_path / "missing.mcap")


def test_missing_channel(tmp_path: Path, rec: Recording) -> None:
    path = tmp_path / "nojoints.mcap"
    with mi.McapRunWriter(path) as w:
        for topic, name in mi.RECORDING_CHANNELS.items():
            if topic != "/joints":
                w.register(topic, name)
    with pytest.raises(McapFormatError, match="missing channel /joints"):
        mi.read_recording(path)
    with pytest.raises(McapFormatError, match="missing channel /nope"):
        mi.read_channel(path, "/nope")


def test_missing_field(tmp_path: Path, written: Path) -> None:
    path = tmp_path / "nofield.mcap"
    channels = mi.read_channels(written, list(mi.RECORDING_CHANNELS))
    with mi.McapRunWriter(path) as w:
        for topic, name in mi.RECORDING_CHANNELS.items():
            w.register(topic, name)
        streams = []
        for topic, (times, msgs) in channels.items():
            if topic == "/joints":
                msgs = [dict(m) for m in msgs]
                msgs[3] = {
                    **msgs[3],
                    "pitch": {k: v for k, v in msgs[3]["pitch"].items() if k != "angle_rad"},
                }
            streams.append((topic, times, msgs))
        w.write_merged(streams)
    with pytest.raises(McapFormatError, match=r"/joints: message 3 is missing field pitch\.angle_rad"):
        mi.read_recording(path)


# --------------------------------------------------------------------------------------------------
# The independent TypeScript reader.


def node_or_skip() -> str:
    node = shutil.which("node")
    reason = None
    if node is None:
        reason = "node is not installed"
    elif not (JS_DIR / "node_modules" / "@mcap" / "core").is_dir():
        reason = f"{JS_DIR}/node_modules is missing: run `npm ci --prefix tests/js`"
    if reason is not None:
        skip_or_fail(reason)
    assert node is not None
    return node


def run_verifier(path: Path) -> tuple[int, dict[str, Any]]:
    node = node_or_skip()
    proc = subprocess.run(
        [node, str(JS_DIR / "verify_mcap.mjs"), str(path)], capture_output=True, text=True, timeout=60
    )
    try:
        report = json.loads(proc.stdout)
    except json.JSONDecodeError:
        pytest.fail(
            f"verifier printed no JSON (rc {proc.returncode}): {proc.stdout[-500:]} {proc.stderr[-1500:]}"
        )
    return proc.returncode, report


def test_node_verifier_accepts_written_file(written: Path) -> None:
    rc, report = run_verifier(written)
    assert rc == 0, report["errors"]
    assert report["ok"] and report["error_count"] == 0 and report["warnings"] == []
    assert report["messages"] == 8 * N
    assert report["topics"]["/tf"] == {
        "schema": "foxglove.FrameTransform",
        "count": 4 * N,
        "validated_against": "official foxglove.FrameTransform",
    }
    assert report["topics"]["/joints"]["validated_against"] == "embedded testbench.Joints"
    assert report["crc"] == {"data_section": "ok", "summary": "ok", "chunks": "ok"}
    assert report["compression"] == ["zstd"]
    assert {a["name"] for a in report["attachments"]} == {"turntable.xml", "swing.toml"}
    assert set(report["metadata"]) == {mi.RUN_METADATA, mi.STATUS_METADATA}


def test_node_verifier_rejects_flipped_chunk(tmp_path: Path, written: Path) -> None:
    start, size = chunk_offsets(written)[0]
    rc, report = run_verifier(damaged_copy(written, tmp_path / "flip.mcap", start + size // 2))
    assert rc == 1 and not report["ok"]
    assert any("CRC" in e or "decompress" in e.lower() for e in report["errors"]), report["errors"]


def test_node_verifier_rejects_truncated_file(tmp_path: Path, written: Path) -> None:
    bad = tmp_path / "cut.mcap"
    bad.write_bytes(written.read_bytes()[:-100])
    rc, report = run_verifier(bad)
    assert rc == 1 and not report["ok"]


def test_node_verifier_rejects_invalid_frame_transform(tmp_path: Path) -> None:
    path = tmp_path / "badtf.mcap"
    with mi.McapRunWriter(path) as w:
        w.add_metadata(mi.RUN_METADATA, {"seed": "1"})
        w.add_attachment("x.toml", b"")
        w.register("/tf", ms.FOXGLOVE_FRAME_TRANSFORM)
        w.write(
            "/tf",
            0,
            {
                "timestamp": {"sec": 0, "nsec": 0},
                "parent_frame_id": "world",
                "child_frame_id": "base",
                "translation": {"x": 0.0, "y": 0.0, "z": 0.0},
                "rotation": {"w": 1.0, "x": 0.0, "y": 0.0},  # no z
            },
        )
    rc, report = run_verifier(path)
    assert rc == 1
    assert any("foxglove.FrameTransform" in e and "z" in e for e in report["errors"]), report["errors"]


def test_vendored_schemas_equal_the_npm_package() -> None:
    node = node_or_skip()
    for name in ms.FOXGLOVE_TYPES:
        short = name.removeprefix("foxglove.")
        proc = subprocess.run(
            [node, str(JS_DIR / "dump_schemas.mjs"), "--print", short],
            capture_output=True,
            text=True,
            timeout=60,
            check=True,
        )
        assert json.loads(proc.stdout) == ms.foxglove_schema(name), f"{name}: vendored copy differs from npm"
    lock = json.loads((JS_DIR / "package-lock.json").read_text())
    assert lock["packages"]["node_modules/@foxglove/schemas"]["version"] == ms.FOXGLOVE_SCHEMAS_VERSION


def test_message_that_is_not_json(tmp_path: Path) -> None:
    path = tmp_path / "garbage.mcap"
    with mi.McapRunWriter(path) as w:
        w.register("/imu/raw", ms.IMU)
        w.write_encoded("/imu/raw", 0, b'{"timestamp":')
    with pytest.raises(McapFormatError, match=r"/imu/raw: message 0 is not valid JSON"):
        mi.read_channel(path, "/imu/raw")
