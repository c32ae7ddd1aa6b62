"""``testbench process``: foreign recordings in (ROS 2 MCAP, ROS 2 sqlite3, CSV, testbench MCAP).

The bags are written by independent writers (mcap-ros2-support, rosbags: :mod:`ingest_bags`), read
back through the CLI into estimates, report and MCAP; broken recordings get one line and exit 2 with
no output; a simulated recording exported to a ROS 2 bag and a CSV gives the pipeline's estimates.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).parent))
from ingest_bags import write_csv, write_ros2_mcap, write_ros2_sqlite  # noqa: E402

from filters.conventions import attitude_to_ours, body_from_ours, body_to_ours, quat_to_euler, tilt_from_accel  # noqa: E402  # noqa: E402
from testbench.application.cli import main  # noqa: E402
from testbench.recording.ingest import CsvOptions, IngestError, load_recording  # noqa: E402
from testbench.recording.reader import read_run  # noqa: E402

G = 9.80665
T0 = 1_700_000_000_000_000_000  # a ROS epoch stamp (ns)


def _tilting(n: int = 300, rate_hz: float = 50.0):
    """A physical motion in ROS frames (FLU body, ENU world): a slow roll and pitch wobble, with the
    ideal gyro and specific force of that motion and its q (scalar first)."""
    t = np.arange(n) / rate_hz
    roll = np.radians(10.0) * np.sin(0.5 * t)  # about x (forward)
    pitch = np.radians(5.0) * np.sin(0.3 * t)  # about y (left)
    rot = Rotation.from_euler("ZYX", np.column_stack([np.zeros(n), pitch, roll]))
    # body rate: finite difference of the rotation (exact enough for a filter input)
    drot = rot[:-1].inv() * rot[1:]
    w = np.vstack([drot.as_rotvec() * rate_hz, drot[-1:].as_rotvec() * rate_hz])
    f = rot.inv().apply([0.0, 0.0, G])
    q = rot.as_quat()[:, [3, 0, 1, 2]]
    t_ns = T0 + np.round(np.arange(n) * (1e9 / rate_hz)).astype(np.int64)
    return t_ns, w, f, q


def _run_cli(args: list[str], capsys) -> tuple[int, str, str]:
    code = main(args)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


# --------------------------------------------------------------------------------------------------
# Conventions


def test_flu_attitude_and_vectors_map_onto_ours_consistently():
    """A ROS roll (about x forward) is our roll (about y forward), and ROS yaw 0 (x forward facing
    east) is our heading -90 deg (ours: y forward facing north, heading counter-clockwise); the tilt
    of the converted specific force agrees with the converted attitude (tilt_from_accel)."""
    rot = Rotation.from_euler("x", 30.0, degrees=True)
    q = rot.as_quat()[[3, 0, 1, 2]][None, :]
    ours = attitude_to_ours(q, "flu", "enu")
    np.testing.assert_allclose(np.degrees(quat_to_euler(ours))[0], [30.0, 0.0, -90.0], atol=1e-9)
    _, _, f, qs = _tilting(50)
    f_ours = body_to_ours(f, "flu")
    np.testing.assert_allclose(
        tilt_from_accel(f_ours), quat_to_euler(attitude_to_ours(qs, "flu", "enu"))[:, :2], atol=1e-9
    )
    v = np.random.default_rng(1).normal(size=(20, 3))
    for frame in ("flu", "frd", "rfu"):
        assert np.array_equal(body_to_ours(body_from_ours(v, frame), frame), v)


# --------------------------------------------------------------------------------------------------
# Good recordings through the CLI


def test_ros2_mcap_with_orientation_through_cli(tmp_path, capsys):
    t_ns, w, f, q = _tilting()
    bag = write_ros2_mcap(tmp_path / "imu.mcap", t_ns, w, f, quat=q)
    out = tmp_path / "out"
    code, stdout, err = _run_cli(
        ["process", str(bag), "--out", str(out), "--estimators", "cf,acf", "--warmup", "2"], capsys
    )
    assert code == 0, err
    assert "reference: /imu/data orientation" in stdout
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["input"]["format"] == "mcap-ros2" and metrics["input"]["body_frame"] == "flu"
    assert metrics["input"]["rate_hz"] == pytest.approx(50.0)
    # ideal data of a gentle motion: the CF tracks the reference to well under a degree
    for name in ("cf", "acf"):
        for angle in ("roll", "pitch"):
            assert metrics["scores"][name][angle]["rmse"] < 0.5
    assert (out / "figures" / "attitude_error.png").is_file()
    assert "## Against the reference" in (out / "report.md").read_text()
    run = read_run(out / "imu.mcap")
    assert list(run.estimates) == ["cf", "acf"]
    np.testing.assert_array_equal(run.recording.time_ns, t_ns)
    np.testing.assert_array_equal(run.recording.gyro, body_to_ours(w, "flu"))


def test_ros2_sqlite_bag_through_cli(tmp_path, capsys):
    t_ns, w, f, _ = _tilting(200)
    bag = write_ros2_sqlite(tmp_path / "bag", t_ns, w, f, topic="/sensors/imu")
    out = tmp_path / "out"
    code, stdout, err = _run_cli(["process", str(bag), "--out", str(out), "--estimators", "cf"], capsys)
    assert code == 0, err
    assert "reference: none" in stdout
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["input"]["topic"] == "/sensors/imu" and "scores" not in metrics
    assert read_run(out / "bag.mcap").recording.gyro.shape == (200, 3)


def test_csv_with_units_and_reference_columns_through_cli(tmp_path, capsys):
    t_ns, w, f, q = _tilting(250, 100.0)
    w_r, f_r = body_to_ours(w, "flu"), body_to_ours(f, "flu")
    q_r = attitude_to_ours(q, "flu", "enu")
    rows = [
        [
            str((t_ns[k] - T0) // 1_000_000),
            *np.degrees(w_r[k]).tolist(),
            *(f_r[k] / G).tolist(),
            *q_r[k].tolist(),
        ]
        for k in range(len(t_ns))
    ]
    header = ["time_ms", "gyro_x [deg/s]", "gyro_y [deg/s]", "gyro_z [deg/s]", "acc_x", "acc_y", "acc_z"]
    csv = write_csv(tmp_path / "log.csv", header + ["qw", "qx", "qy", "qz"], rows)
    out = tmp_path / "out"
    code, _, err = _run_cli(
        ["process", str(csv), "--out", str(out), "--units", "accel=g", "--estimators", "cf", "--warmup", "1"],
        capsys,
    )
    assert code == 0, err
    m = json.loads((out / "metrics.json").read_text())
    assert m["input"]["details"]["units"] == {"gyro": "deg/s", "accel": "g", "time": "ms"}
    assert m["input"]["rate_hz"] == pytest.approx(100.0)
    assert m["scores"]["cf"]["roll"]["rmse"] < 0.5
    rec = read_run(out / "log.mcap").recording
    np.testing.assert_allclose(rec.gyro, w_r, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(rec.accel, f_r, rtol=1e-12)


def test_topic_selection_and_time_handling(tmp_path):
    t_ns, w, f, _ = _tilting(60)
    two = write_ros2_mcap(tmp_path / "two.mcap", t_ns, w, f, extra_imu_topic="/imu/other")
    with pytest.raises(IngestError, match=r"several sensor_msgs/msg/Imu topics \(/imu/data, /imu/other\)"):
        load_recording(two)
    rec, _, rep = load_recording(two, "/imu/other")
    assert rep.topic == "/imu/other" and len(rec) == 60
    # log times that lag the stamps with jitter: --time log uses them, and says it is not uniform
    log = t_ns + 3_000_000 + (np.arange(60) % 3) * 1_000_000
    lagged = write_ros2_mcap(tmp_path / "lag.mcap", t_ns, w, f, log_ns=log)
    rec, _, rep = load_recording(lagged, time="log")
    np.testing.assert_array_equal(rec.time_ns, log)
    assert not rep.uniform and np.ndim(rep.dt) == 1
    # a gap is kept and reported
    gap = np.concatenate([t_ns[:30], t_ns[30:] + 500_000_000])
    rec, _, rep = load_recording(write_ros2_mcap(tmp_path / "gap.mcap", gap, w, f))
    assert rep.gaps == 1 and rep.gap_max_s == pytest.approx(0.52)
    # unsorted and repeated stamps: refused, or fixed and counted with fix_time
    bad = t_ns.copy()
    bad[10], bad[11] = bad[11], bad[10]
    bad[40] = bad[39]
    # (the recorder logged them in order: the MCAP reader yields log-time order)
    path = write_ros2_mcap(tmp_path / "unsorted.mcap", bad, w, f, log_ns=t_ns)
    with pytest.raises(IngestError, match=r"header time of sample 11 \(1700000000.200000000 s\) is unsorted"):
        load_recording(path)
    rec, _, rep = load_recording(path, fix_time=True)
    assert rep.reordered == 2 and rep.duplicates_dropped == 1 and len(rec) == 59
    assert np.all(np.diff(rec.time_ns) > 0)


def test_csv_column_errors_name_the_column(tmp_path):
    t_ns, w, f, _ = _tilting(40)
    rows = [[repr(k * 0.02), *w[k].tolist(), *(f[k] / G).tolist()] for k in range(40)]
    path = write_csv(tmp_path / "g.csv", ["t", "gx", "gy", "gz", "ax", "ay", "az"], rows)
    with pytest.raises(IngestError, match=r"columns ax, ay, az: median \|a\| = 1 m/s\^2 looks like g"):
        load_recording(path)
    rec, _, _ = load_recording(path, csv=CsvOptions(units={"accel": "g"}))
    np.testing.assert_allclose(np.linalg.norm(rec.accel, axis=1), G, rtol=1e-9)
    with pytest.raises(IngestError, match=r"no column for gz \(gyro z\)"):
        load_recording(
            write_csv(tmp_path / "m.csv", ["t", "gx", "gy", "ax", "ay", "az"], [r[:3] + r[4:] for r in rows])
        )
    with pytest.raises(IngestError, match=r"--columns gz=wz: no such column"):
        load_recording(path, csv=CsvOptions(columns={"gz": "wz"}))
    deg = [[r[0], *np.degrees(w[k] * 100).tolist(), *r[4:]] for k, r in enumerate(rows)]
    with pytest.raises(IngestError, match=r"column 'gx' \(gx\) reaches .* rad/s.*--units gyro=deg/s"):
        load_recording(
            write_csv(tmp_path / "d.csv", ["t", "gx", "gy", "gz", "ax", "ay", "az"], deg),
            csv=CsvOptions(units={"accel": "g"}),
        )
    with pytest.raises(IngestError, match=r"column 't' \(time\) read in ns gives .* samples/s"):
        load_recording(path, csv=CsvOptions(units={"time": "ns", "accel": "g"}))
    rec, _, rep = load_recording(
        path,
        csv=CsvOptions(
            columns={"time": "0", "gx": "1", "gy": "2", "gz": "3"}, units={"accel": "g"}, rate_hz=50
        ),
    )
    assert rep.rate_hz == pytest.approx(50.0) and "ignored" in rep.notes[0]


# --------------------------------------------------------------------------------------------------
# Broken recordings: one line, exit 2, nothing written


def _broken(tmp_path: Path) -> dict[str, tuple[Path, list[str], str]]:
    t_ns, w, f, _ = _tilting(40)
    cases: dict[str, tuple[Path, list[str], str]] = {}
    from ingest_bags import IMU_MSGDEF
    from mcap.writer import Writer as McapWriter

    with (tmp_path / "s.mcap").open("wb") as fh:  # an Imu channel without messages
        mw = McapWriter(fh)
        mw.start(profile="ros2")
        sid = mw.register_schema("sensor_msgs/msg/Imu", "ros2msg", IMU_MSGDEF.encode())
        mw.register_channel("/imu/data", "cdr", sid)
        mw.finish()
    cases["empty mcap"] = (tmp_path / "s.mcap", [], "no IMU samples on /imu/data")
    from mcap_ros2.writer import Writer

    with (tmp_path / "noimu.mcap").open("wb") as fh:
        wr = Writer(fh)
        s = wr.register_msgdef("std_msgs/msg/String", "string data\n")
        wr.write_message("/chatter", s, {"data": "hi"}, log_time=1, publish_time=1)
        wr.finish()
    cases["no imu topic"] = (tmp_path / "noimu.mcap", [], r"no sensor_msgs/msg/Imu topic \(topics: /chatter")
    both = write_ros2_mcap(tmp_path / "both.mcap", t_ns, w, f, string_topic="/chatter")
    cases["wrong type"] = (both, ["--topic", "/chatter"], "topic /chatter has type std_msgs/msg/String, not")
    nan = w.copy()
    nan[7, 1] = np.nan
    cases["nan row"] = (
        write_ros2_mcap(tmp_path / "nan.mcap", t_ns, nan, f),
        [],
        "non-finite value at sample 7",
    )
    bad = t_ns.copy()
    bad[5] = bad[3]
    cases["unsorted"] = (
        write_ros2_mcap(tmp_path / "uns.mcap", bad, w, f, log_ns=t_ns),
        [],
        "sample 5 .* unsorted",
    )
    good = write_ros2_mcap(tmp_path / "good.mcap", t_ns, w, f).read_bytes()
    (tmp_path / "cut.mcap").write_bytes(good[: len(good) // 2])
    cases["truncated mcap"] = (tmp_path / "cut.mcap", [], "truncated or damaged MCAP")
    (tmp_path / "zero.mcap").write_bytes(b"")
    cases["empty file"] = (tmp_path / "zero.mcap", [], "empty file")
    rows = [[repr(k * 0.02), *w[k].tolist(), *f[k].tolist()] for k in range(40)]
    head = ["t", "gx", "gy", "gz", "ax", "ay", "az"]
    text = write_csv(tmp_path / "c.csv", head, rows).read_text()
    (tmp_path / "cut.csv").write_text(text[: len(text) - 30])
    cases["truncated csv"] = (
        tmp_path / "cut.csv",
        [],
        r"line 41 has \d fields, the header 7 \(truncated file\?\)",
    )
    rows[12][4] = "nan"
    cases["nan csv"] = (write_csv(tmp_path / "n.csv", head, rows), [], r"line 14 column 'ax' \(ax\) is nan")
    (tmp_path / "h.csv").write_text(",".join(head) + "\n")
    cases["header only csv"] = (tmp_path / "h.csv", [], "no IMU samples")
    return cases


def test_broken_recordings_one_line_exit_2_no_output(tmp_path, capsys):
    for name, (path, extra, pattern) in _broken(tmp_path).items():
        out = tmp_path / f"out-{name.replace(' ', '-')}"
        code, stdout, err = _run_cli(["process", str(path), "--out", str(out), *extra], capsys)
        assert code == 2, (name, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("testbench: error: "), (name, err)
        import re

        assert re.search(pattern, lines[0]), (name, lines[0])
        assert not out.exists(), name
        assert stdout == ""


def test_report_and_run_name_the_process_command(tmp_path, capsys):
    t_ns, w, f, _ = _tilting(20)
    bag = write_ros2_mcap(tmp_path / "imu.mcap", t_ns, w, f)
    for cmd in ("report", "run"):
        code, _, err = _run_cli([cmd, str(bag), "--out", str(tmp_path / "o")], capsys)
        assert code == 2
        assert f"use `testbench process {bag} --out DIR`" in err and len(err.strip().splitlines()) == 1


def test_a_constant_pose_reference_is_used_with_a_note(tmp_path):
    """A pose topic that repeats one quaternion bit for bit (a placeholder) is still the reference
    the user's bag offers, but the ingest report says so in one note; a changing one gets none."""
    t_ns, w, f, q = _tilting(120)
    for name, pq, noted in (
        ("constant", np.tile([0.6, 0.0, 0.8, 0.0], (len(t_ns), 1)), True),
        ("real", q, False),
    ):
        bag = write_ros2_mcap(tmp_path / f"{name}.mcap", t_ns, w, f, pose=(t_ns, pq))
        _, _, report = load_recording(bag)
        assert report.reference == "/pose (geometry_msgs/msg/PoseStamped)"
        notes = [n for n in report.notes if "same quaternion in all 120 messages" in n]
        assert len(notes) == noted, report.notes


def test_a_placeholder_orientation_is_not_the_reference(tmp_path, capsys):
    """A driver that fills every Imu orientation with one constant quaternion (the identity with
    covariance 0, as a public Razor IMU bag does) has no attitude to score against: by default no
    reference and a note saying why; ``--reference imu`` uses it, with a note."""
    t_ns, w, f, _ = _tilting(120)
    placeholder = np.tile([1.0, 0.0, 0.0, 0.0], (len(t_ns), 1))
    bag = write_ros2_mcap(tmp_path / "razor.mcap", t_ns, w, f, quat=placeholder)
    code, stdout, err = _run_cli(
        ["process", str(bag), "--out", str(tmp_path / "out"), "--estimators", "cf", "--warmup", "0"], capsys
    )
    assert code == 0, err
    assert "reference: none" in stdout
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert "scores" not in metrics
    assert any("same quaternion in all 120 messages" in n for n in metrics["input"]["notes"])
    code, stdout, err = _run_cli(
        ["process", str(bag), "--out", str(tmp_path / "forced"), "--estimators", "cf", "--warmup", "0",
         "--reference", "imu"],
        capsys,
    )  # fmt: skip
    assert code == 0, err
    assert "reference: /imu/data orientation" in stdout
    forced = json.loads((tmp_path / "forced" / "metrics.json").read_text())
    assert any("used as asked" in n for n in forced["input"]["notes"]) and "scores" in forced
    # a measured orientation (it changes) is the reference as before
    t_ns, w, f, q = _tilting(120)
    bag = write_ros2_mcap(tmp_path / "real.mcap", t_ns, w, f, quat=q)
    code, stdout, err2 = _run_cli(
        ["process", str(bag), "--out", str(tmp_path / "real"), "--estimators", "cf", "--warmup", "0"], capsys
    )
    assert code == 0, err2
    assert "reference: /imu/data orientation" in stdout
