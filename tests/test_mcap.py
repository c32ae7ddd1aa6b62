"""MCAP output and input (design.md section 6): exact round trip, schemas, atomic writes, damage.

The Node tests run the independent TypeScript reader (``tests/js/verify_mcap.mjs``, @mcap/core and
@foxglove/schemas). They need ``node`` and ``npm ci --prefix tests/js``; without them they are skipped,
except under ``CI=true`` where they fail.
"""

from __future__ import annotations

import json
import re
import struct
import subprocess
import sys
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_check import JS_DIR, node_or_skip, run_verifier, skip_or_fail  # tests/mcap_check.py
from scipy.spatial.transform import Rotation

from filters.conventions import euler_to_quat, quat_multiply
from testbench.core import errors
from testbench.core.errors import McapFormatError
from testbench.core.frames import FrameSpec
from testbench.core.outputs import OutputExistsError
from testbench.core.paths import default_model_path
from testbench.core.results import EstimateTrack, RunResult
from testbench.core.samples import JOINTS, Recording
from testbench.recording import channels as chn
from testbench.recording import messages, reader, summary, writer
from testbench.recording import schemas as ms
from testbench.recording.scene import scene_update
from testbench.simulation.model import Turntable, load_turntable

N = 300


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
    writer.write_recording_file(path, rec, make_frames())
    return path


def assert_bit_equal(a: np.ndarray, b: np.ndarray, name: str) -> None:
    assert a.dtype == b.dtype and a.shape == b.shape, name
    assert a.tobytes() == b.tobytes(), f"{name} differs"


def chunk_offsets(path: Path) -> list[tuple[int, int]]:
    """(start of compressed data, its length) of every chunk, from the summary."""
    with open(path, "rb") as f:
        index = make_reader(f).get_summary()
    out = []
    for ci in index.chunk_indexes:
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
    back = reader.read_recording(written, require_complete=True)
    for name in Recording.ARRAY_FIELDS:
        assert_bit_equal(getattr(rec, name), getattr(back, name), name)
    assert back.metadata == rec.metadata
    assert back.attachments == rec.attachments


def test_streamed_slices_equal_one_shot(tmp_path: Path, rec: Recording, written: Path) -> None:
    path = tmp_path / "streamed.mcap"
    frames = make_frames()
    with writer.McapRunWriter(path) as w:
        w.add_metadata(chn.RUN_METADATA, rec.metadata)
        for name, data in rec.attachments.items():
            w.add_attachment(name, data)
        for start in range(0, N, 70):
            w.write_recording(rec, frames, start, min(start + 70, N))
    back = reader.read_recording(path)
    for name in Recording.ARRAY_FIELDS:
        assert_bit_equal(getattr(rec, name), getattr(back, name), name)
    a, b = reader.read_channel(path, chn.TOPIC_TF), reader.read_channel(written, chn.TOPIC_TF)
    assert np.array_equal(a[0], b[0]) and a[1] == b[1]


def test_metadata_attachments_and_summary(written: Path, rec: Recording) -> None:
    s = summary.file_summary(written)
    assert s["complete"] is True
    assert s["message_count"] == 5 * N
    assert s["profile"] == "ros2"
    assert {c["topic"]: (c["schema"], c["message_encoding"], c["count"]) for c in s["channels"]} == {
        "/tf": ("tf2_msgs/msg/TFMessage", "cdr", N),
        "/imu/raw": ("sensor_msgs/msg/Imu", "cdr", N),
        "/imu/truth": ("sensor_msgs/msg/Imu", "cdr", N),
        "/attitude/truth": ("testbench_msgs/msg/Attitude", "cdr", N),
        "/joints": ("testbench_msgs/msg/Joints", "cdr", N),
    }
    assert s["start_ns"] == rec.time_ns[0] and s["end_ns"] == rec.time_ns[-1]
    assert s["duration_s"] == pytest.approx((N - 1) * 0.05)
    assert s["metadata"][chn.RUN_METADATA] == rec.metadata
    status = s["metadata"][chn.STATUS_METADATA]
    assert status["complete"] == "true" and status["messages"] == str(5 * N)
    assert status["format_version"] == "2"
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
    with writer.McapRunWriter(path) as w:
        w.add_metadata(chn.RUN_METADATA, rec.metadata)
        w.write_recording(rec, make_frames(), 0, 10)
        w.mark_incomplete("stopped by user")
    assert summary.file_summary(path)["complete"] is False
    assert len(reader.read_recording(path)) == 10
    with pytest.raises(McapFormatError, match="incomplete.*stopped by user"):
        reader.read_recording(path, require_complete=True)


def test_writer_rejects_time_going_backwards_and_nan(tmp_path: Path, rec: Recording) -> None:
    with writer.McapRunWriter(tmp_path / "order.mcap") as w:
        w.write_recording(rec, make_frames(), 0, 10)
        with pytest.raises(ValueError, match="log-time order"):
            w.write_recording(rec, make_frames(), 5, 10)
        w.register("/note", chn.GYRO_RATE)
        with pytest.raises(ValueError, match="log-time order"):
            w.write("/note", int(rec.time_ns[0]), {})
    bad = make_recording(5)
    bad.gyro[3, 1] = np.inf
    with pytest.raises(ValueError, match="gyro.*sample 3"):
        writer.write_recording_file(tmp_path / "nan.mcap", bad, make_frames())
    assert not (tmp_path / "nan.mcap").exists()


def test_write_merged_interleaves_by_time(tmp_path: Path) -> None:
    path = tmp_path / "merged.mcap"
    with writer.McapRunWriter(path) as w:
        w.register("/a", chn.GYRO_RATE)
        w.register("/b", chn.GYRO_RATE)

        def msg(t: int) -> dict[str, Any]:
            return {"header": {"stamp": chn.split_ns(t), "frame_id": "imu"}, "vector": {"z": float(t)}}

        ta, tb = [0, 20, 40], [10, 20, 30]
        w.write_merged([("/a", ta, [msg(t) for t in ta]), ("/b", tb, [msg(t) for t in tb])])
        w.write("/a", 40, msg(40))
    with open(path, "rb") as f:
        seen = [(c.topic, m.log_time) for _, c, m in make_reader(f).iter_messages(log_time_order=False)]
    assert seen == [("/a", 0), ("/b", 10), ("/a", 20), ("/b", 20), ("/b", 30), ("/a", 40), ("/a", 40)]
    t, msgs = reader.read_channel(path, "/b")
    assert [m["vector"] for m in msgs] == [{"x": 0.0, "y": 0.0, "z": float(k)} for k in tb]
    assert [_stamp_ns(m) for m in msgs] == tb


# --------------------------------------------------------------------------------------------------
# Schemas.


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
    with pytest.raises(RuntimeError, match="boom"), writer.McapRunWriter(path) as w:
        w.write_recording(rec, make_frames(), 0, 50)
        assert any(p.name.endswith(".partial") for p in tmp_path.iterdir())
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_existing_target_is_kept_without_force(tmp_path: Path, rec: Recording) -> None:
    path = tmp_path / "run.mcap"
    path.write_bytes(b"precious")
    with pytest.raises(FileExistsError) as info:
        writer.write_recording_file(path, rec, make_frames())
    assert isinstance(info.value, errors.TestbenchError)
    assert "exists" in str(info.value) and "--force" in str(info.value)
    assert path.read_bytes() == b"precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]
    writer.write_recording_file(path, rec, make_frames(), force=True)
    assert len(reader.read_recording(path)) == N
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]


def test_target_appearing_during_write_is_not_clobbered(tmp_path: Path, rec: Recording) -> None:
    path = tmp_path / "race.mcap"
    with pytest.raises(OutputExistsError), writer.McapRunWriter(path) as w:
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
        reader.read_recording(bad)


def test_flipped_chunk_crc_names_the_crc(tmp_path: Path, written: Path) -> None:
    start, _ = chunk_offsets(written)[0]
    crc_at = start - (8 + 4 + len("zstd") + 4)  # uncompressed_crc field of the chunk record
    bad = damaged_copy(written, tmp_path / "crc.mcap", crc_at)
    with pytest.raises(McapFormatError, match="chunk CRC mismatch"):
        reader.read_recording(bad)


def test_flipped_byte_outside_chunks_fails_data_section_crc(tmp_path: Path, written: Path) -> None:
    data = written.read_bytes()
    at = data.index(b"amplitude_deg")  # inside the run metadata record, not in a chunk
    bad = damaged_copy(written, tmp_path / "meta.mcap", at)
    with pytest.raises(McapFormatError, match="data section CRC mismatch"):
        summary.file_summary(bad)


def test_flipped_byte_in_summary(tmp_path: Path, written: Path) -> None:
    data = written.read_bytes()
    summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 29 + 9)[0]
    bad = damaged_copy(written, tmp_path / "summary.mcap", summary_start + 30)
    with pytest.raises(McapFormatError, match="summary CRC mismatch"):
        reader.read_recording(bad)


@pytest.mark.parametrize("keep", [0.5, 0.999])
def test_truncated_file(tmp_path: Path, written: Path, keep: float) -> None:
    data = written.read_bytes()
    bad = tmp_path / "cut.mcap"
    bad.write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(McapFormatError, match="truncated"):
        reader.read_recording(bad)


def test_not_an_mcap_file(tmp_path: Path) -> None:
    bad = tmp_path / "notes.mcap"
    bad.write_text("hello, this is not MCAP\n" * 10)
    with pytest.raises(McapFormatError, match="not an MCAP file"):
        reader.read_recording(bad)
    with pytest.raises(McapFormatError, match="no such file"):
        summary.file_summary(tmp_path / "missing.mcap")


def test_missing_channel(tmp_path: Path, rec: Recording) -> None:
    path = tmp_path / "nojoints.mcap"
    with writer.McapRunWriter(path) as w:
        for topic, name in chn.RECORDING_CHANNELS.items():
            if topic != "/joints":
                w.register(topic, name)
    with pytest.raises(McapFormatError, match="missing channel /joints"):
        reader.read_recording(path)
    with pytest.raises(McapFormatError, match="missing channel /nope"):
        reader.read_channel(path, "/nope")


# --------------------------------------------------------------------------------------------------
# The independent TypeScript reader.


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


# --------------------------------------------------------------------------------------------------
# Whole runs: estimates, denoised gyro, filter state, estimated frames, scene (write_run_file / read_run).

ESTIMATORS = {
    "cf": ("cf", "raw"),
    "acf": ("acf", "raw"),
    "rls_acf": ("acf", "rls"),
    "rwrls_acf": ("acf", "rwrls"),
}


def make_run(
    rec: Recording, seed: int = 2, estimators: dict[str, tuple[str, str]] | None = None
) -> RunResult:
    """A synthetic RunResult on ``rec``: estimates near the truth, awkward doubles, every motion class."""
    rng = np.random.default_rng(seed)
    n = len(rec)
    denoised = {name: rec.gyro + 1e-4 * rng.standard_normal((n, 3)) for name in ("rls", "rwrls")}
    denoised["rls"][0] = [-0.0, 5e-324, 1e-300]
    estimates = {}
    for k, (name, (kind, source)) in enumerate((estimators or ESTIMATORS).items()):
        small = Rotation.from_rotvec(0.02 * rng.standard_normal((n, 3)))
        q = (Rotation.from_quat(rec.quaternion[:, [1, 2, 3, 0]]) * small).as_quat()[:, [3, 0, 1, 2]]
        kp = np.full(n, 1.66145) if kind == "cf" else rng.uniform(0.0, 1.66145, n)
        kp[0] = 0.0
        motion = np.full(n, -1, dtype=np.int8) if kind == "cf" else rng.integers(0, 3, n).astype(np.int8)
        motion[0] = -1
        estimates[name] = EstimateTrack(
            name=name,
            filter=kind,
            gyro_source=source,
            quaternion=q,
            bias=1e-3 * rng.standard_normal((n, 3)) + k * 1e-17,
            kp=kp,
            alpha=np.abs(rng.standard_normal(n)) * 0.01,
            motion_class=motion,
        )
    settings = {"estimators": json.dumps({k: list(v) for k, v in ESTIMATORS.items()}), "warmup_s": "20.0"}
    return RunResult(recording=rec, denoised=denoised, estimates=estimates, settings=settings)


@pytest.fixture(scope="module")
def run(rec: Recording) -> RunResult:
    return make_run(rec)


@pytest.fixture(scope="module")
def turntable() -> Turntable:
    return load_turntable()


@pytest.fixture(scope="module")
def scene(turntable: Turntable) -> dict[str, Any]:
    return scene_update(turntable)


@pytest.fixture(scope="module")
def run_written(tmp_path_factory: pytest.TempPathFactory, run: RunResult, scene: dict[str, Any]) -> Path:
    path = tmp_path_factory.mktemp("run") / "run.mcap"
    writer.write_run_file(path, run, make_frames(), scene)
    return path


def all_messages(path: Path) -> list[tuple[str, int, bytes]]:
    with open(path, "rb") as f:
        return [
            (c.topic, m.log_time, bytes(m.data))
            for _, c, m in make_reader(f).iter_messages(log_time_order=False)
        ]


def assert_runs_bit_equal(a: RunResult, b: RunResult) -> None:
    for name in Recording.ARRAY_FIELDS:
        assert_bit_equal(getattr(a.recording, name), getattr(b.recording, name), name)
    assert list(a.denoised) == list(b.denoised)
    for name in a.denoised:
        assert_bit_equal(np.asarray(a.denoised[name]), b.denoised[name], f"denoised[{name}]")
    assert list(a.estimates) == list(b.estimates)
    for name, x in a.estimates.items():
        y = b.estimates[name]
        assert (x.name, x.filter, x.gyro_source) == (y.name, y.filter, y.gyro_source)
        for attr in ("quaternion", "bias", "kp", "alpha", "motion_class"):
            assert_bit_equal(getattr(x, attr), getattr(y, attr), f"{name}.{attr}")
    assert a.settings == b.settings


def test_run_round_trip_is_bit_exact(run_written: Path, run: RunResult) -> None:
    back = reader.read_run(run_written, require_complete=True)
    assert_runs_bit_equal(run, back)
    assert back.recording.metadata == run.recording.metadata
    assert back.recording.attachments == run.recording.attachments
    # the derived quantities agree too
    assert_bit_equal(run.attitude_error("acf"), back.attitude_error("acf"), "attitude_error")


def test_streamed_run_equals_one_shot(
    tmp_path: Path, run: RunResult, scene: dict[str, Any], run_written: Path
) -> None:
    path = tmp_path / "streamed.mcap"
    rec = run.recording
    with writer.McapRunWriter(path) as w:
        w.add_metadata(chn.RUN_METADATA, rec.metadata)
        w.add_metadata(chn.ESTIMATION_METADATA, run.settings)
        for name, data in rec.attachments.items():
            w.add_attachment(name, data)
        for start in range(0, N, 37):  # 37 samples = 1.85 s: scene times fall inside and between blocks
            w.write_run(run, make_frames(), start, start + 37, scene=scene)
    assert all_messages(path) == all_messages(run_written)
    other = tmp_path / "blocks.mcap"
    writer.write_run_file(other, run, make_frames(), scene, block=1)
    assert all_messages(other) == all_messages(run_written)


def test_scene_is_repeated_and_restamped(run_written: Path, run: RunResult, scene: dict[str, Any]) -> None:
    times, msgs = reader.read_channel(run_written, chn.TOPIC_SCENE)
    t0 = int(run.recording.time_ns[0])
    assert times.tolist() == [t0, t0 + 10_000_000_000]
    for t, m in zip(times.tolist(), msgs, strict=True):
        assert [e["id"] for e in m["entities"]] == [e["id"] for e in scene["entities"]]
        assert all(e["timestamp"] == chn.split_ns(t) for e in m["entities"])
        assert [e["cubes"] for e in m["entities"]] == [e["cubes"] for e in scene["entities"]]
    assert messages.scene_times(0, 25 * 10**9, 10.0) == [0, 10 * 10**9, 20 * 10**9]
    assert messages.scene_times(5, 10**12, None) == [5]


def test_scene_messages_are_the_general_encoding_bit_for_bit(scene: dict[str, Any]) -> None:
    """Re-stamping the once-encoded scene in place gives the serializer's own bytes at any time, for
    the turntable's scene, one with deletions and one with no stamps; a pair of encodings that
    differ elsewhere than in whole probe stamps is refused (every message is then encoded)."""
    times = [0, 1, 999_999_999, 10**9, 1_765_000_000_123_456_789, 2**31 * 10**9 - 1]
    deleted = {**scene, "deletions": [{"timestamp": chn.split_ns(0), "type": 1, "id": "x"}]}
    for sc in (scene, deleted, {"entities": [], "deletions": []}):
        want = [chn.encode_message(chn.SCENE_UPDATE, messages.restamp_scene(sc, t)) for t in times]
        assert messages.scene_messages(sc, times) == want
    assert messages.scene_messages(scene, []) == []
    pa, pb = b"\x11" * 8, b"\x22" * 8
    assert messages._stamp_offsets(b"ab" + pa + b"c", b"ab" + pb + b"c", pa, pb) == [2]
    assert messages._stamp_offsets(b"ab" + pa + b"c", b"ab" + pb + b"d", pa, pb) is None  # another byte
    assert messages._stamp_offsets(pa[:4] + b"zz" + pa, pb[:4] + b"zz" + pb, pa, pb) is None  # torn stamp
    assert messages._stamp_offsets(b"a" + pa, b"a" + pb + b"x", pa, pb) is None  # lengths


def test_read_run_of_a_recording_file_has_no_estimates(written: Path, rec: Recording) -> None:
    back = reader.read_run(written)
    assert back.estimates == {} and back.denoised == {} and back.settings == {}
    assert_bit_equal(back.recording.gyro, rec.gyro, "gyro")


def test_write_run_rejects_bad_runs(tmp_path: Path, rec: Recording) -> None:
    def bad(edit: Any, match: str) -> None:
        r = make_run(rec)
        edit(r)
        path = tmp_path / "bad.mcap"
        with pytest.raises(ValueError, match=match):
            writer.write_run_file(path, r, make_frames())
        assert not path.exists()

    bad(lambda r: r.estimates.__setitem__("truth", r.estimates.pop("cf")), "truth")
    bad(lambda r: setattr(r.estimates["acf"], "gyro_source", "kalman"), "gyro stream 'kalman'")
    bad(lambda r: setattr(r.estimates["acf"], "kp", r.estimates["acf"].kp[:-1]), r"acf'\]\.kp has shape")
    bad(lambda r: r.estimates["acf"].bias.__setitem__((7, 1), np.nan), r"acf'\]\.bias.*sample 7")
    bad(lambda r: r.denoised.__setitem__("RLS", r.denoised.pop("rls")), "not a channel name")
    bad(lambda r: setattr(r.estimates["acf"], "motion_class", r.estimates["acf"].kp), "integer")


def rewrite(src: Path, dst: Path, edit: Any = None, schemas: dict[str, Any] | None = None) -> Path:
    """Copy ``src`` message by message; ``edit(topic, index, data)`` returns new bytes or None to drop
    the message; ``schemas`` maps a topic to another schema name, or to None to drop the channel."""
    schemas = schemas or {}
    with open(src, "rb") as f:
        src_reader = make_reader(f)
        index_ = src_reader.get_summary()
        topic_schema = {c.topic: index_.schemas[c.schema_id].name for c in index_.channels.values()}
        meta = [(m.name, m.metadata) for m in src_reader.iter_metadata()]
        msgs = [
            (c.topic, m.log_time, bytes(m.data)) for _, c, m in src_reader.iter_messages(log_time_order=False)
        ]
    index: dict[str, int] = {}
    with writer.McapRunWriter(dst, force=True) as w:
        for name, data in meta:
            if name != chn.STATUS_METADATA:
                w.add_metadata(name, data)
        for topic, name in topic_schema.items():
            if schemas.get(topic, name) is not None:
                w.register(topic, schemas.get(topic, name))
        for topic, t, data in msgs:
            if topic in schemas and schemas[topic] is None:
                continue
            k = index.get(topic, 0)
            index[topic] = k + 1
            new = edit(topic, k, data) if edit else data
            if new is not None:
                w.write_encoded(topic, t, new)
    return dst


def test_rewrite_helper_is_faithful(tmp_path: Path, run_written: Path, run: RunResult) -> None:
    assert_runs_bit_equal(run, reader.read_run(rewrite(run_written, tmp_path / "copy.mcap")))


@pytest.mark.parametrize(
    ("edit", "schemas", "match"),
    [
        (None, {"/filter/cf/state": None}, r"missing channel /filter/cf/state for estimator 'cf'"),
        (None, {"/attitude/acf": None}, r"missing channel /attitude/acf for estimator 'acf'"),
        (None, {"/imu/truth": None}, r"missing channel /imu/truth: not a testbench recording"),
        (lambda t, k, d: None if t == "/gyro/rls" and k == 9 else d, None, r"/gyro/rls has 299 samples"),
        (
            lambda t, k, d: d[:20] if t == "/attitude/rwrls_acf" and k == 2 else d,
            None,
            r"/attitude/rwrls_acf: message 2: not a valid CDR testbench_msgs/msg/AttitudeEstimate message",
        ),
        (
            lambda t, k, d: (
                d.replace(b"\x04\x00\x00\x00rls\x00", b"\x04\x00\x00\x00abc\x00")
                if t == "/filter/rls_acf/state" and k == 8
                else d
            ),
            None,
            r"gyro_source changes within the run",
        ),
        (None, {"/gyro/rwrls": None}, r"reads gyro stream 'rwrls', but the file has no /gyro/rwrls"),
        (
            None,
            {"/gyro/rls": chn.IMU},
            r"/gyro/rls has schema 'sensor_msgs/msg/Imu', expected 'geometry_msgs/msg/Vector3Stamped'",
        ),
        (None, {"/attitude/cf": chn.ATTITUDE}, r"/attitude/cf has schema"),
    ],
)
def test_read_run_names_damaged_channels(
    tmp_path: Path, run_written: Path, edit: Any, schemas: dict[str, Any] | None, match: str
) -> None:
    bad = rewrite(run_written, tmp_path / "bad.mcap", edit, schemas)
    with pytest.raises(McapFormatError, match=match):
        reader.read_run(bad)


# --------------------------------------------------------------------------------------------------
# The turntable's geometry as a foxglove.SceneUpdate (testbench.recording.scene).

VISUAL_BODIES = {"base": "base", "outer": "outer", "platform": "platform", "imu_body": "imu"}


def scene_geometry_problems(scene: dict[str, Any], model: Any) -> list[str]:
    """Where the scene's primitives differ from MuJoCo's own sizes (independent of testbench.recording.scene).

    Each entity names its geoms (metadata ``geoms``); the k-th box geom is the k-th cube, the k-th
    cylinder the k-th cylinder. Foxglove cubes take full extents, cylinders (diameter, diameter,
    height); MuJoCo stores half-extents and (radius, half-height).
    """
    problems = []
    for e in scene["entities"]:
        names = dict((m["key"], m["value"]) for m in e["metadata"])["geoms"].split(",")
        boxes = [n for n in names if model.geom(n).type[0] == 6]
        cyls = [n for n in names if model.geom(n).type[0] == 5]
        if len(boxes) != len(e["cubes"]) or len(cyls) != len(e["cylinders"]):
            problems.append(f"{e['id']}: primitive counts differ from the geoms")
            continue
        for name, cube in zip(boxes, e["cubes"], strict=True):
            want = 2.0 * model.geom(name).size
            got = [cube["size"][c] for c in "xyz"]
            if not np.allclose(got, want, rtol=0, atol=1e-12):
                problems.append(f"{name}: cube size {got}, MJCF full extents {want.tolist()}")
        for name, cyl in zip(cyls, e["cylinders"], strict=True):
            r, h = model.geom(name).size[:2]
            got = [cyl["size"][c] for c in "xyz"]
            if not np.allclose(got, [2 * r, 2 * r, 2 * h], rtol=0, atol=1e-12):
                problems.append(f"{name}: cylinder size {got}, MJCF radius {r} half-height {h}")
    return problems


def test_scene_sizes_match_the_mjcf(scene: dict[str, Any], turntable: Turntable) -> None:
    m = turntable.model
    assert scene_geometry_problems(scene, m) == []
    by_id = {e["id"]: e for e in scene["entities"]}
    # a few geoms by hand: base_plate box half-extents 0.24 0.36 0.015 -> cube 0.48 0.72 0.03
    plate = by_id["turntable/base"]["cubes"][0]
    assert [plate["size"][c] for c in "xyz"] == pytest.approx([0.48, 0.72, 0.03], abs=1e-12)
    assert [plate["pose"]["position"][c] for c in "xyz"] == pytest.approx(m.geom("base_plate").pos.tolist())
    # hub: cylinder radius 0.045, half-height 0.017 -> size 0.09 0.09 0.034
    hub = by_id["turntable/platform"]["cylinders"][0]
    assert [hub["size"][c] for c in "xyz"] == pytest.approx([0.09, 0.09, 0.034], abs=1e-12)
    assert hub["bottom_scale"] == hub["top_scale"] == 1.0
    # colours from the materials: base_paint 0.22 0.23 0.25, imu_orange 0.95 0.55 0.10
    assert plate["color"] == {"r": 0.22, "g": 0.23, "b": 0.25, "a": 1.0}
    case = by_id["turntable/imu_body"]["cubes"][0]
    assert case["color"] == {"r": 0.95, "g": 0.55, "b": 0.1, "a": 1.0}


def test_scene_check_catches_a_corrupted_size(scene: dict[str, Any], turntable: Turntable) -> None:
    bad = json.loads(json.dumps(scene))
    cube = bad["entities"][1]["cubes"][2]
    cube["size"] = {c: v / 2 for c, v in cube["size"].items()}  # MuJoCo half-extents by mistake
    cyl = bad["entities"][2]["cylinders"][1]
    cyl["size"]["z"] /= 2  # half-height instead of height
    problems = scene_geometry_problems(bad, turntable.model)
    assert len(problems) == 2
    assert "ring_front: cube size" in problems[0] and "trunnion_right: cylinder size" in problems[1]


def variant_turntable(tmp_path: Path) -> Turntable:
    """The shipped MJCF with the IMU site offset and turned in its body, and the counterweight moved
    into a jointless child body of the platform (exercises the frame offset and the walk up the tree)."""
    xml = default_model_path().read_text()
    site = '<site name="imu" pos="0 0 0" size="0.006"/>'
    weight = (
        '<geom name="counterweight" class="visual" material="steel" pos="0 0 -0.035" size="0.04 0.04 0.013"/>'
    )
    assert site in xml and weight in xml
    xml = xml.replace(site, '<site name="imu" pos="0.004 -0.003 0.002" euler="0.1 0.2 -0.3" size="0.006"/>')
    xml = xml.replace(weight, f'<body name="ballast" pos="0 0.01 -0.02" euler="0 0.3 0.5">{weight}</body>')
    path = tmp_path / "variant.xml"
    path.write_text(xml)
    return load_turntable(path)


@pytest.mark.parametrize("variant", [False, True])
def test_scene_poses_match_mujoco_at_a_tilted_pose(
    tmp_path: Path, turntable: Turntable, variant: bool
) -> None:
    """Frame pose (from the tf tree) composed with each primitive's pose = MuJoCo's geom_xpos/xmat."""
    table = variant_turntable(tmp_path) if variant else turntable
    scene = scene_update(table)
    m = table.model
    data = table.make_data()
    angles = np.array([[0.7, -0.4]])
    for j, name in enumerate(JOINTS):
        data.qpos[m.joint(name).qposadr[0]] = angles[0, j]
    mujoco.mj_forward(m, data)
    frames = messages.frame_poses_in_world(table.frames(), angles)
    frames["world"] = (np.zeros((1, 3)), np.array([[1.0, 0.0, 0.0, 0.0]]))
    checked = 0
    for e in scene["entities"]:
        f_pos, f_q = frames[e["frame_id"]]
        f_rot = Rotation.from_quat(f_q[:, [1, 2, 3, 0]])[0]
        names = dict((x["key"], x["value"]) for x in e["metadata"])["geoms"].split(",")
        queues = {6: list(e["cubes"]), 5: list(e["cylinders"]), 2: list(e["spheres"])}
        for name in names:
            prim = queues[int(m.geom(name).type[0])].pop(0)
            p = prim["pose"]
            pos = f_pos[0] + f_rot.apply([p["position"][c] for c in "xyz"])
            rot = f_rot * Rotation.from_quat([p["orientation"][c] for c in "xyzw"])
            g = m.geom(name).id
            assert np.allclose(pos, data.geom_xpos[g], atol=1e-12), name
            xmat = data.geom_xmat[g].reshape(3, 3)
            # a box is symmetric, a cylinder is symmetric about z: compare the full rotation anyway
            assert np.allclose(rot.as_matrix(), xmat, atol=1e-12), name
            checked += 1
    assert checked == sum(
        1
        for g in range(m.ngeom)
        if m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0 and m.geom_group[g] == 2
    )
    if variant:
        by_id = {e["id"]: e["frame_id"] for e in scene["entities"]}
        assert by_id["turntable/ballast"] == "platform" and by_id["turntable/imu_body"] == "imu"


def _foxglove_json(value: Any) -> Any:
    """A foxglove_msgs message in the shape of the official JSON schema (ROS time -> {sec, nsec})."""
    if isinstance(value, dict):
        if set(value) == {"sec", "nanosec"}:
            return {"sec": value["sec"], "nsec": value["nanosec"]}
        return {k: _foxglove_json(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_foxglove_json(v) for v in value]
    return value


def test_scene_validates_against_the_official_schema(scene: dict[str, Any]) -> None:
    """The /scene message, decoded from its CDR, is a valid foxglove.SceneUpdate (JSON shape)."""
    jsonschema = need_jsonschema()
    official = ms.foxglove_schema(ms.FOXGLOVE_SCENE_UPDATE)
    decoded = chn.decode_message(chn.SCENE_UPDATE, chn.encode_message(chn.SCENE_UPDATE, scene))
    as_json = _foxglove_json(decoded)
    assert as_json["entities"][0]["lifetime"] == {"sec": 0, "nsec": 0}
    jsonschema.validators.validator_for(official)(official).validate(as_json)
    broken = json.loads(json.dumps(as_json))
    broken["entities"][0]["frame_locked"] = "yes"
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(broken, official)


# --------------------------------------------------------------------------------------------------
# The channel contract: README tables, joint names, what `testbench info` checks and imports.

CHANNELS_DOC = Path(__file__).resolve().parents[1] / "docs" / "channels.md"
RECORDINGS_DOC = Path(__file__).resolve().parents[1] / "docs" / "recordings.md"


def readme_channel_rows() -> list[tuple[str, str, str]]:
    """(topic, schema, fields cell) of every row of the channel tables of docs/channels.md (the
    README links there)."""
    text = CHANNELS_DOC.read_text(encoding="utf-8")
    section = text[: text.index("\n## ")]
    rows = []
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 4 and cells[0].startswith("`/"):
            rows.append((cells[0].strip("`"), cells[1].strip("`"), cells[3]))
    return rows


def test_info_summary_says_what_it_checked_and_imports_no_filters(run_written: Path) -> None:
    code = (
        "import sys; from testbench.application.cli import main; "
        f"assert main(['info', {str(run_written)!r}]) == 0; "
        "heavy = [m for m in sys.modules if m.split('.')[0] in ('filters', 'scipy', 'numba', 'mujoco')]; "
        "assert not heavy, heavy"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr
    checked = [line for line in out.stdout.splitlines() if line.startswith("checked: ")]
    assert checked and "CRCs of data section, summary, all" in checked[0] and "chunks" in checked[0]
    assert "channel contract" in checked[0]
    s = summary.file_summary(run_written)
    assert s["contract"] is True and s["crc"] == {"data_section": True, "chunks": True, "summary": True}


def test_info_refuses_unequal_counts(tmp_path: Path, run_written: Path) -> None:
    bad = rewrite(
        run_written, tmp_path / "short.mcap", lambda t, k, d: None if t == "/gyro/rls" and k == 5 else d
    )
    with pytest.raises(McapFormatError, match="channel /gyro/rls has 299 messages"):
        summary.file_summary(bad)


# --------------------------------------------------------------------------------------------------
# ROS 2: payloads, independent decoders, the vectorised CDR kernels against the library serializers.


def _stamp_ns(m: dict[str, Any]) -> int:
    return m["header"]["stamp"]["sec"] * 1_000_000_000 + m["header"]["stamp"]["nanosec"]


def test_channel_payloads(written: Path, rec: Recording) -> None:
    t, raw = reader.read_channel(written, "/imu/raw")
    assert_bit_equal(t, rec.time_ns, "time")
    assert raw[1]["header"] == {"stamp": {"sec": 2, "nanosec": 49_999_999}, "frame_id": "imu"}
    assert raw[1]["angular_velocity"] == {"x": 1e-17, "y": 0.1, "z": -2.0 / 3.0}
    assert raw[1]["linear_acceleration"] == dict(zip("xyz", rec.accel[1].tolist(), strict=True))
    assert raw[1]["orientation_covariance"][0] == -1.0 and raw[1]["angular_velocity_covariance"] == [0.0] * 9
    assert all(_stamp_ns(m) == k for m, k in zip(raw, rec.time_ns.tolist(), strict=True))
    _, truth = reader.read_channel(written, "/imu/truth")
    assert [truth[3]["orientation"][c] for c in "wxyz"] == rec.quaternion[3].tolist()
    _, att = reader.read_channel(written, "/attitude/truth")
    euler = np.degrees(rec.euler)
    assert [att[5]["quaternion"][c] for c in "wxyz"] == rec.quaternion[5].tolist()
    assert [att[5][k] for k in ("roll_deg", "pitch_deg", "heading_deg")] == euler[5].tolist()
    _, joints = reader.read_channel(written, "/joints")
    m = joints[7]["main"]
    assert m["angle_rad"] == rec.joint_angle[7, 0] and m["reference_rad"] == rec.joint_reference[7, 0]
    assert m["angle_deg"] == np.degrees(rec.joint_angle[7, 0])
    assert joints[7]["pitch"]["rate_deg_s"] == np.degrees(rec.joint_rate[7, 1])


def test_tf_chain_composes_to_truth_attitude(written: Path, rec: Recording) -> None:
    times, tfs = reader.read_channel(written, chn.TOPIC_TF)
    assert np.array_equal(times, rec.time_ns)
    edges = [(f.parent, f.child) for f in make_frames()]
    assert [(x["header"]["frame_id"], x["child_frame_id"]) for x in tfs[0]["transforms"]] == edges
    rot = [
        Rotation.from_quat([[m["transforms"][k]["transform"]["rotation"][c] for c in "xyzw"] for m in tfs])
        for k in range(4)
    ]
    composed = rot[0] * rot[1] * rot[2] * rot[3]  # world->base->outer->platform->imu
    truth = Rotation.from_quat(rec.quaternion[:, [1, 2, 3, 0]])
    assert np.max((composed.inv() * truth).magnitude()) < 1e-12
    trans = [[x["transform"]["translation"][c] for c in "xyz"] for x in tfs[0]["transforms"]]
    assert trans == [list(f.translation) for f in make_frames()]


def test_estimated_frames_sit_on_the_true_imu(run_written: Path, run: RunResult) -> None:
    times, tfs = reader.read_channel(run_written, chn.TOPIC_TF)
    assert np.array_equal(times, run.recording.time_ns)
    assert [(x["header"]["frame_id"], x["child_frame_id"]) for x in tfs[0]["transforms"][4:]] == [
        ("world", f"imu_{name}") for name in ESTIMATORS
    ]
    pos = np.zeros((N, 3))
    rot = Rotation.identity(N)
    for k in range(4):
        edge = [m["transforms"][k]["transform"] for m in tfs]
        pos = pos + rot.apply([[e["translation"][c] for c in "xyz"] for e in edge])
        rot = rot * Rotation.from_quat([[e["rotation"][c] for c in "xyzw"] for e in edge])
    for j, name in enumerate(ESTIMATORS):
        est = [m["transforms"][4 + j]["transform"] for m in tfs]
        assert np.max(np.abs(np.array([[e["translation"][c] for c in "xyz"] for e in est]) - pos)) < 1e-15
        q = np.array([[e["rotation"][c] for c in "wxyz"] for e in est])
        assert_bit_equal(q, run.estimates[name].quaternion, name)


def test_run_channels_counts_and_order(run_written: Path, run: RunResult) -> None:
    s = summary.file_summary(run_written)
    topics = [c["topic"] for c in s["channels"]]
    assert topics[:6] == ["/tf", "/imu/raw", "/imu/truth", "/attitude/truth", "/joints", "/scene"]
    assert {c["count"] for c in s["channels"] if c["topic"] != "/scene"} == {N}
    _, att = reader.read_channel(run_written, "/attitude/acf")
    err = chn.euler_error_deg(chn.euler_angles(run.estimates["acf"].quaternion), run.recording.euler)
    got = np.array([[m[f"{a}_error_deg"] for a in ("roll", "pitch", "heading")] for m in att])
    assert_bit_equal(got, err, "errors")
    assert np.all(got[:, 2] >= -180.0) and np.all(got[:, 2] < 180.0)


def _rosbags_typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.LATEST)


@pytest.mark.parametrize("which", ["recording", "run"])
def test_rosbags_anyreader_decodes_every_message(which: str, written: Path, run_written: Path) -> None:
    from rosbags.highlevel import AnyReader

    path = written if which == "recording" else run_written
    counts: dict[str, int] = {}
    with AnyReader([path], default_typestore=_rosbags_typestore()) as r:
        for conn, t, data in r.messages():
            msg = r.deserialize(data, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if hasattr(msg, "header"):
                assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == t
    info = summary.file_summary(path)
    assert counts == {c["topic"]: c["count"] for c in info["channels"]}


@pytest.mark.parametrize("which", ["recording", "run"])
def test_mcap_ros2_decoder_decodes_every_message(which: str, written: Path, run_written: Path) -> None:
    from mcap_ros2.decoder import DecoderFactory

    path = written if which == "recording" else run_written
    n = 0
    with open(path, "rb") as f:
        for _s, channel, _message, decoded in make_reader(
            f, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages():
            n += 1
            assert decoded is not None, channel.topic
    assert n == summary.file_summary(path)["message_count"]


def test_schema_texts_equal_rosbags_definitions() -> None:
    from rosbags.typesys import get_types_from_msg

    store = _rosbags_typestore()
    for name in (chn.IMU, chn.TF_MESSAGE, chn.VECTOR3_STAMPED):
        assert chn.schema_text(name) == store.generate_msgdef(name, ros_version=2)[0], name
    for name, text in chn.CUSTOM.items():
        store.register(get_types_from_msg(text, name))
    for name in chn.CUSTOM:
        ours = chn.schema_text(name)
        theirs = store.generate_msgdef(name, ros_version=2)[0]
        # the same definitions, ours with the comments that carry the units
        strip = "\n".join(line.split("#")[0].rstrip() for line in ours.splitlines()) + "\n"
        assert re.sub(r"\n+", "\n", strip) == theirs, name


def test_vendored_foxglove_ros2_definition_equals_the_npm_package() -> None:
    node = node_or_skip()
    proc = subprocess.run(
        [node, str(JS_DIR / "dump_schemas.mjs"), "--ros2", "--print", "SceneUpdate"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    ours = chn.schema_text(chn.SCENE_UPDATE)
    assert ours.startswith(proc.stdout)  # then builtin_interfaces/Time and Duration (rosbag2 writes them)
    assert ours[len(proc.stdout) :].count("MSG: builtin_interfaces/") == 2


def _random_message(rng: np.random.Generator, layout: Any) -> dict[str, Any]:
    values = {}
    for path in layout.paths:
        kind = layout.dtype.fields[path][0]
        if kind.kind == "f":
            values[path] = rng.choice([rng.standard_normal(), -0.0, 5e-324, 1e300, 0.1])
        else:
            info = np.iinfo(kind)
            values[path] = int(rng.integers(max(info.min, -(2**31)), min(info.max, 2**31 - 1)))
    return values


def _nest(values: dict[str, Any], fixed: dict[str, Any]) -> dict[str, Any]:
    import copy

    out = copy.deepcopy(fixed)
    for path, v in values.items():
        node: Any = out
        parts = re.split(r"\.", path)
        for k, part in enumerate(parts):
            m = re.fullmatch(r"(\w+)\[(\d+)\]", part)
            last = k == len(parts) - 1
            if m:
                lst = node.setdefault(m[1], [])
                i = int(m[2])
                while len(lst) <= i:
                    lst.append({} if not last else 0.0)
                if last:
                    lst[i] = v
                else:
                    node = lst[i]
            elif last:
                node[part] = v
            else:
                node = node.setdefault(part, {})
    return out


FIXED = [
    (chn.IMU_RAW, {"header": {"frame_id": "imu"}}),
    (chn.GYRO, {"header": {"frame_id": "imu"}}),
    (chn.ATTITUDE_EST, {"header": {"frame_id": "world"}}),
    (chn.JOINTS, {"header": {"frame_id": "base"}}),
    (chn.FILTER, {"header": {"frame_id": "imu"}, "filter": "acf", "gyro_source": "rwrls"}),
    (
        chn.TF,
        {
            "transforms": [
                {"header": {"frame_id": "world"}, "child_frame_id": "base"},
                {"header": {"frame_id": "platform"}, "child_frame_id": "imu_rwrls_acf"},
            ]
        },
    ),
]


@pytest.mark.parametrize(("spec", "fixed"), FIXED, ids=[s.schema_name for s, _ in FIXED])
def test_vectorised_cdr_equals_the_library_serializers(spec: chn.ChannelSpec, fixed: dict[str, Any]) -> None:
    """The block encoder (numpy structured arrays) writes the bytes mcap-ros2-support's and rosbags'
    serializers write, on random messages, and decodes them back."""
    from mcap_ros2._dynamic import serialize_dynamic

    rng = np.random.default_rng(7)
    layout = spec.layout(**fixed)
    n = 25
    rows = [_random_message(rng, layout) for _ in range(n)]
    cols = {p: np.array([r[p] for r in rows], dtype=layout.dtype.fields[p][0]) for p in layout.paths}
    ours = layout.encode(n, cols)
    encode = serialize_dynamic(spec.schema_name, spec.schema_text())[spec.schema_name]
    store = _rosbags_typestore()
    from rosbags.typesys import get_types_from_msg

    for name, text in chn.CUSTOM.items():
        store.register(get_types_from_msg(text, name))
    for k, row in enumerate(rows):
        msg = _nest(row, fixed)
        assert ours[k] == bytes(encode(msg)), k
        decoded = store.deserialize_cdr(ours[k], spec.schema_name)
        assert store.serialize_cdr(decoded, spec.schema_name) == ours[k]
    back = layout.decode(ours)
    assert back is not None
    for p in layout.paths:
        assert back[p].tobytes() == cols[p].tobytes(), p
    assert layout.decode([ours[0] + b"\x00"]) is None  # another layout: the reader falls back


def test_json_file_of_format_1_gets_one_line_naming_the_version(tmp_path: Path) -> None:
    from mcap.writer import Writer

    path = tmp_path / "old.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="testbench 0.1.0")
        sid = w.register_schema("testbench.Imu", "jsonschema", b"{}")
        cid = w.register_channel("/imu/raw", "json", sid)
        w.add_message(cid, log_time=0, data=b"{}", publish_time=0)
        w.add_metadata(chn.RUN_METADATA, {"seed": "1"})
        w.finish()
    with pytest.raises(McapFormatError, match="format version 1") as exc:
        reader.read_recording(path)
    assert "\n" not in str(exc.value) and "testbench rerun" in str(exc.value)
    with pytest.raises(McapFormatError, match="format version 1"):
        summary.file_summary(path)
    # what `testbench rerun` reads of it (no message decoded): the run's provenance
    assert reader.read_provenance(path) == ({"seed": "1"}, {})


def test_node_verifier_accepts_written_file(written: Path) -> None:
    code, report = run_verifier(written)
    assert code == 0, report
    assert report["ok"] is True and report["crc"]["data_section"] == "ok"
    assert all(t["decoded"] == t["count"] for t in report["topics"].values())
    assert report["frames"] == ["base", "imu", "outer", "platform", "world"]


def test_node_verifier_accepts_run_file(run_written: Path) -> None:
    code, report = run_verifier(run_written)
    assert code == 0, report
    assert report["topics"]["/scene"]["validated_against"] == "official foxglove.SceneUpdate"
    assert all(t["decoded"] == t["count"] for t in report["topics"].values())


def test_node_verifier_rejects_a_bad_message(tmp_path: Path, run_written: Path) -> None:
    bad = rewrite(
        run_written, tmp_path / "bad.mcap", lambda t, k, d: d[:9] if t == "/joints" and k == 3 else d
    )
    code, report = run_verifier(bad)
    assert code == 1 and any("/joints" in e and "does not decode" in e for e in report["errors"]), report


def test_scene_has_one_entity_per_visual_body(scene: dict[str, Any], turntable: Turntable) -> None:
    model = turntable.model
    bodies = {int(model.geom_bodyid[g]) for g in range(model.ngeom) if model.geom_contype[g] == 0}
    ids = [e["id"] for e in scene["entities"]]
    assert len(ids) == len(set(ids)) and all(i.startswith("turntable/") for i in ids)
    assert len(ids) <= len(bodies)
    frames = {f.child for f in turntable.frames()} | {"world"}
    assert all(e["frame_id"] in frames and e["frame_locked"] for e in scene["entities"])
    data = chn.encode_message(chn.SCENE_UPDATE, scene)
    assert chn.decode_message(chn.SCENE_UPDATE, data)["entities"][0]["id"] == ids[0]


def test_readme_channel_tables_are_the_contract() -> None:
    from testbench.recording.channel_docs import processed_table, simulated_tables

    every, runs = simulated_tables()
    channels = CHANNELS_DOC.read_text(encoding="utf-8")
    assert every in channels and runs in channels
    assert processed_table() in RECORDINGS_DOC.read_text(encoding="utf-8")


def test_leaves_carry_units() -> None:
    units = {leaf.path: leaf.unit for leaf in chn.IMU_RAW.leaves()}
    assert units["angular_velocity.x"] == "rad/s" and units["linear_acceleration.z"] == "m/s^2"
    units = {leaf.path: leaf.unit for leaf in chn.FILTER.leaves()}
    assert units["kp"] == "rad/s" and units["gyro_bias.y"] == "rad/s" and units["alpha_g"] == "g"
    assert [leaf.path for leaf in chn.JOINTS.leaves()][2:5] == [
        "header.frame_id",
        "main.angle_deg",
        "main.rate_deg_s",
    ]
    assert {f"{j}.angle_rad" for j in JOINTS} <= {leaf.path for leaf in chn.JOINTS.leaves()}


def test_rerun_loader_decodes_every_channel(run_written: Path) -> None:
    """Rerun's MCAP loader (rerun-sdk, optional: a 170 MB wheel, not a dependency): its ROS 2
    reflection decoder turns every channel into rows, one per message; its semantic decoders take
    ``/imu/*`` (sensor_msgs/msg/Imu) and ``/tf`` (one row per transform)."""
    rerun_chunk = pytest.importorskip("rerun.chunk", reason="rerun-sdk is not installed (optional, large)")

    def rows(decoders: list[str] | None) -> dict[str, int]:
        out: dict[str, int] = {}
        for chunk in rerun_chunk.McapReader(run_written, decoders=decoders).stream():
            out[str(chunk.entity_path)] = out.get(str(chunk.entity_path), 0) + chunk.num_rows
        return out

    counts = {c["topic"]: c["count"] for c in summary.file_summary(run_written)["channels"]}
    assert rows(["ros2_reflection"]) == counts
    semantic = rows(["ros2msg"])
    assert semantic["/imu/raw"] >= counts["/imu/raw"] and semantic["/imu/truth"] >= counts["/imu/truth"]
    assert rows(None)["/tf"] >= counts["/tf"] * (4 + len(ESTIMATORS))


def test_rerun_re_creates_a_format_1_file(tmp_path: Path) -> None:
    """A JSON file of format 1 (its channels as format 1 wrote them) goes through `testbench rerun`
    into a format-2 file: rerun reads only the config and seed it carries."""
    from mcap.writer import Writer

    from testbench.application.cli import main
    from testbench.application.config import load_config
    from testbench.application.pipeline import run_metadata
    from testbench.core.paths import resolve_experiment

    config = load_config(resolve_experiment("static"), duration_s=1.0)
    old, new = tmp_path / "old.mcap", tmp_path / "new.mcap"
    with open(old, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="testbench 0.1.0; mcap-python 1.6.0")
        for topic, name in (("/tf", "foxglove.FrameTransform"), ("/imu/raw", "testbench.Imu")):
            cid = w.register_channel(topic, "json", w.register_schema(name, "jsonschema", b"{}"))
            w.add_message(cid, log_time=0, data=b"{}", publish_time=0)
        w.add_metadata(chn.RUN_METADATA, run_metadata(config))
        w.finish()
    assert main(["rerun", str(old), "--out", str(new)]) == 0
    rec = reader.read_recording(new, require_complete=True)
    assert len(rec) == 20 and rec.metadata["seed"] == str(config.seed)


@pytest.mark.parametrize("preset", ["paper-3dm-e10a", "ideal"])
def test_imu_raw_covariance_is_the_white_noise_variance(tmp_path: Path, preset: str) -> None:
    from testbench.application.cli import main
    from testbench.application.config import load_config
    from testbench.core.paths import resolve_experiment

    out = tmp_path / "sim.mcap"
    assert main(["simulate", "static", "--out", str(out), "--duration", "1", "--imu", preset]) == 0
    imu = load_config(resolve_experiment("static"), imu_preset=preset).imu
    _, raw = reader.read_channel(out, "/imu/raw")
    _, truth = reader.read_channel(out, "/imu/truth")
    for key, sensor in (("angular_velocity", imu.gyro), ("linear_acceleration", imu.accel)):
        cov = np.array(raw[3][f"{key}_covariance"]).reshape(3, 3)
        want = np.asarray(sensor.white_sigma(imu.output_rate_hz), dtype=np.float64) ** 2
        assert_bit_equal(np.diag(cov).copy(), want, key)
        assert np.count_nonzero(cov - np.diag(np.diag(cov))) == 0
        assert truth[3][f"{key}_covariance"] == [0.0] * 9
    assert (np.count_nonzero(want) == 0) == (preset == "ideal")
