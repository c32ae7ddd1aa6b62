"""``testbench process`` writes its outputs in the input's frames (issue 24, item 2).

A REP-103 recording (``imu_link``: x forward, y left, z up; ENU) with a
``geometry_msgs/msg/QuaternionStamped`` reference of ``imu_link`` is written by an independent writer
(mcap-ros2-support), processed, and the output decoded by an independent reader (mcap-ros2-support's
decoder): every ``/attitude/*`` quaternion and every ``/imu/<estimator>/data`` orientation must agree
with the input's reference *in the input's frame* (scipy ``Rotation`` angle between them), and the
same check against the reference in our frame must fail by about 90 deg -- so a frame mix-up cannot
pass. The same for a CSV declared ``--body flu``; an undeclared CSV gets a one-line warning.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).parent))
from ingest_bags import IMU_MSGDEF, imu_message, write_csv  # noqa: E402

from filters.conventions import attitude_to_ours, body_to_ours  # noqa: E402
from testbench.application.cli import main  # noqa: E402
from testbench.recording.reader import read_run  # noqa: E402

G = 9.80665
T0 = 1_700_000_000_000_000_000
RATE = 100.0
N = 2000

QSTAMPED_MSGDEF = """std_msgs/Header header
geometry_msgs/Quaternion quaternion
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
================================================================================
MSG: geometry_msgs/Quaternion
float64 x
float64 y
float64 z
float64 w
"""

#: Estimate vs reference (deg): ideal data, the CF / ACF track a gentle motion well within this.
AGREE_DEG = 1.5
#: A 90 deg mix-up of the body axes is at least this far off (deg).
MIXUP_DEG = 60.0


def _motion() -> tuple[np.ndarray, np.ndarray, np.ndarray, Rotation]:
    """Roll, pitch and yaw of an FLU body in ENU (REP-103 ``Rz Ry Rx``): stamps, gyro, accel, attitude."""
    t = np.arange(N) / RATE
    roll = 12.0 * np.sin(0.5 * t)
    pitch = 7.0 * np.sin(0.3 * t + 0.4)
    yaw = 15.0 * np.sin(0.2 * t)
    rot = Rotation.from_euler("ZYX", np.column_stack([yaw, pitch, roll]), degrees=True)
    drot = rot[:-1].inv() * rot[1:]
    w = np.vstack([drot.as_rotvec(), drot[-1:].as_rotvec()]) * RATE
    f = rot.inv().apply([0.0, 0.0, G])
    t_ns = T0 + np.round(np.arange(N) * (1e9 / RATE)).astype(np.int64)
    return t_ns, w, f, rot


def _write_bag(path: Path, t_ns, w, f, rot: Rotation) -> Path:
    from mcap_ros2.writer import Writer

    q = rot.as_quat()  # x, y, z, w
    with path.open("wb") as fh:
        writer = Writer(fh)
        imu = writer.register_msgdef("sensor_msgs/msg/Imu", IMU_MSGDEF)
        qs = writer.register_msgdef("geometry_msgs/msg/QuaternionStamped", QSTAMPED_MSGDEF)
        for k in range(len(t_ns)):
            t = int(t_ns[k])
            writer.write_message("/imu/data_raw", imu, imu_message(t, w[k], f[k]), log_time=t, publish_time=t)
            msg = {
                "header": {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": "imu_link"},
                "quaternion": dict(zip("xyzw", map(float, q[k]), strict=True)),
            }
            writer.write_message("/ground_truth", qs, msg, log_time=t, publish_time=t)
        writer.finish()
    return path


def _decoded(path: Path) -> tuple[dict[str, list], dict[str, dict[str, str]]]:
    msgs: dict[str, list] = {}
    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _s, channel, _m, decoded in reader.iter_decoded_messages():
            msgs.setdefault(channel.topic, []).append(decoded)
        fh.seek(0)
        metadata = {m.name: dict(m.metadata) for m in make_reader(fh).iter_metadata()}
    return msgs, metadata


def _rotations(msgs: list, field: str) -> Rotation:
    return Rotation.from_quat([[getattr(m, field).x, getattr(m, field).y, getattr(m, field).z,
                                getattr(m, field).w] for m in msgs])  # fmt: skip


def _angle_deg(a: Rotation, b: Rotation, skip: int = 200) -> np.ndarray:
    """Rotation angle between ``a`` and ``b`` (deg) after the first ``skip`` samples (the filters settle)."""
    return np.degrees((a.inv() * b).magnitude())[skip:]


def _check_outputs(out_mcap: Path, rot: Rotation, w: np.ndarray, frame_id: str, body: str) -> None:
    msgs, metadata = _decoded(out_mcap)
    run_meta = metadata["testbench.frames"]
    got = (run_meta["body_frame"], run_meta["nav_frame"], run_meta["imu_frame_id"])
    assert got == (body, "enu", frame_id)
    assert "REP-103" in run_meta["frames"]
    ref = _rotations(msgs["/attitude/reference"], "quaternion")
    assert np.max(_angle_deg(ref, rot, 0)) < 1e-6  # the input's own reference, written back in its frame
    # Euler fields in REP-103's roll/pitch/yaw (ZYX) of the input's attitude
    rpy = np.array([[m.roll_deg, m.pitch_deg, m.heading_deg] for m in msgs["/attitude/reference"]])
    np.testing.assert_allclose(rpy, rot.as_euler("ZYX", degrees=True)[:, ::-1], atol=1e-6)
    ours = Rotation.from_quat(attitude_to_ours(rot.as_quat()[:, [3, 0, 1, 2]], body, "enu")[:, [1, 2, 3, 0]])
    for name in ("cf", "acf"):
        est = _rotations(msgs[f"/attitude/{name}"], "quaternion")
        assert np.max(_angle_deg(est, rot)) < AGREE_DEG, name
        assert np.min(_angle_deg(est, ours)) > MIXUP_DEG, name  # the test sees a frame mix-up
        imu = msgs[f"/imu/{name}/data"]
        assert {m.header.frame_id for m in imu} == {frame_id}
        orientation = _rotations(imu, "orientation")
        assert np.max(_angle_deg(orientation, est, 0)) < 1e-9
        assert np.max(_angle_deg(orientation, rot)) < AGREE_DEG
        assert all(list(m.orientation_covariance) == [0.0] * 9 for m in imu)
        got_w = np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z] for m in imu])
        np.testing.assert_array_equal(got_w, w)  # the input's gyro, in its frame, bit for bit
        tf_rot = Rotation.from_quat([
            [t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z, t.transform.rotation.w]
            for m in msgs["/tf"] for t in m.transforms if t.child_frame_id == f"imu_{name}"
        ])  # fmt: skip
        assert np.max(_angle_deg(tf_rot, est, 0)) < 1e-9
    raw = msgs["/imu/raw"]
    assert {m.header.frame_id for m in raw} == {frame_id}
    np.testing.assert_array_equal([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z]
                                   for m in raw], w)  # fmt: skip


def test_rep103_bag_outputs_agree_with_its_reference_in_its_frame(tmp_path, capsys) -> None:
    t_ns, w, f, rot = _motion()
    bag = _write_bag(tmp_path / "rep103.mcap", t_ns, w, f, rot)
    out = tmp_path / "out"
    assert main(["process", str(bag), "--out", str(out), "--estimators", "cf,acf", "--warmup", "2"]) == 0
    assert "warning" not in capsys.readouterr().err
    _check_outputs(out / "rep103.mcap", rot, w, "imu_link", "flu")
    # the testbench's reader brings the file back into our frames (report, info): tilt as the
    # reference's in ours (heading: our zero, 90 deg from REP-103's yaw zero), the gyro bit for bit
    run = read_run(out / "rep103.mcap")
    est_ours = Rotation.from_quat(run.estimates["cf"].quaternion[:, [1, 2, 3, 0]])
    q_ours = attitude_to_ours(rot.as_quat()[:, [3, 0, 1, 2]], "flu", "enu")
    ref_ours = Rotation.from_quat(q_ours[:, [1, 2, 3, 0]])
    up_est, up_ref = est_ours.inv().apply([0.0, 0.0, 1.0]), ref_ours.inv().apply([0.0, 0.0, 1.0])
    tilt = np.degrees(np.arccos(np.clip(np.sum(up_est * up_ref, axis=1), -1.0, 1.0)))[200:]
    assert np.max(tilt) < AGREE_DEG
    np.testing.assert_array_equal(run.recording.gyro, body_to_ours(w, "flu"))
    np.testing.assert_allclose(run.recording.quaternion, q_ours, rtol=0, atol=1e-15)
    # the processed file processed again: read back into ours, written out in the frames it names
    again = tmp_path / "again"
    assert (
        main(
            [
                "process",
                str(out / "rep103.mcap"),
                "--out",
                str(again),
                "--estimators",
                "cf,acf",
                "--warmup",
                "2",
            ]
        )
        == 0
    )
    _check_outputs(again / "rep103.mcap", rot, w, "imu_link", "flu")


@pytest.mark.parametrize("declared", [True, False])
def test_csv_declared_flu_outputs_in_flu_and_undeclared_is_warned(tmp_path, capsys, declared: bool) -> None:
    t_ns, w, f, rot = _motion()
    q = rot.as_quat()[:, [3, 0, 1, 2]]
    rows = [[str(int(t_ns[k] - T0)), *w[k].tolist(), *f[k].tolist(), *q[k].tolist()] for k in range(N)]
    header = ["time_ns", "gx", "gy", "gz", "ax", "ay", "az", "qw", "qx", "qy", "qz"]
    csv = write_csv(tmp_path / "log.csv", header, rows)
    out = tmp_path / "out"
    args = ["process", str(csv), "--out", str(out), "--estimators", "cf,acf", "--warmup", "2"]
    assert main(args + (["--body", "flu"] if declared else [])) == 0
    err = capsys.readouterr().err
    warnings = [ln for ln in err.splitlines() if "warning" in ln]
    if declared:
        assert not warnings
        _check_outputs(out / "log.mcap", rot, w, "imu", "flu")
    else:
        assert len(warnings) == 1 and "--body" in warnings[0] and "not declared" in warnings[0]
        _, metadata = _decoded(out / "log.mcap")
        assert metadata["testbench.frames"]["body_frame"] == "rfu"
