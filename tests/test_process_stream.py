"""``testbench process`` streams (issue 24, item 4): the scores accumulated chunk by chunk equal the
whole-run scores, and a run cut into tiny chunks gives the very same bytes as one cut into large ones."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).parent))
from ingest_bags import write_csv, write_ros2_mcap  # noqa: E402

from testbench.application.process import process_file  # noqa: E402
from testbench.evaluation import recording_stream  # noqa: E402
from testbench.evaluation.recording_report import (  # noqa: E402
    estimate_summary,
    imu_statistics,
    reference_scores,
    scored_mask,
)

G = 9.80665
RATE = 200.0
N = 3001
T0 = 1_700_000_000_000_000_000


def _motion() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A gentle roll/pitch/yaw motion in FLU/ENU with a little noise: times, gyro, accel, truth."""
    rng = np.random.default_rng(7)
    t = np.arange(N) / RATE
    rot = Rotation.from_euler(
        "ZYX",
        np.column_stack([25 * np.sin(0.4 * t), 9 * np.sin(0.9 * t), 14 * np.sin(1.3 * t)]),
        degrees=True,
    )
    drot = rot[:-1].inv() * rot[1:]
    w = np.vstack([drot.as_rotvec(), drot[-1:].as_rotvec()]) * RATE + rng.normal(0, 0.01, (N, 3))
    f = rot.inv().apply([0.0, 0.0, G]) + rng.normal(0, 0.05, (N, 3))
    t_ns = np.arange(N, dtype=np.int64) * 5_000_000
    return t_ns, w, f, rot.as_quat()[:, [3, 0, 1, 2]]


def _csv(path: Path) -> Path:
    t_ns, w, f, q = _motion()
    rows = [[str(int(t_ns[k])), *w[k].tolist(), *f[k].tolist(), *q[k].tolist()] for k in range(N)]
    header = ["time_ns", "gx", "gy", "gz", "ax", "ay", "az", "qw", "qx", "qy", "qz"]
    return write_csv(path, header, rows)


@pytest.fixture
def small_blocks(monkeypatch):
    """Scoring blocks of 256 samples: a 3001-sample run crosses a dozen block boundaries."""
    monkeypatch.setattr(recording_stream, "SCORE_BLOCK", 256)


# rfu: our frames, where the scorer joins the Euler angles the MCAP writer cached on each chunk
@pytest.mark.parametrize("body", ["flu", "rfu"])
def test_streamed_scores_equal_the_whole_run_scores(tmp_path, small_blocks, body) -> None:
    csv = _csv(tmp_path / "log.csv")
    res = process_file(
        csv, tmp_path / "out", body_frame=body, estimators=["cf", "acf"], warmup_s=1.5, keep_run=True,
        chunk_samples=300,
    )  # fmt: skip
    run, ref = res.run, res.reference
    assert ref is not None and len(run.recording) == N
    mask = scored_mask(run, 1.5, ref)
    assert res.metrics["scored_samples"] == int(mask.sum())
    want_imu = imu_statistics(run)
    for group in ("gyro_rad_s", "accel_m_s2"):
        for ax in "xyz":
            for stat in ("mean", "std", "min", "max"):
                got = res.metrics["imu"][group][ax][stat]
                assert got == pytest.approx(want_imu[group][ax][stat], rel=1e-9, abs=1e-12), (group, ax, stat)
    for stat in ("mean", "std"):
        got = res.metrics["imu"]["accel_norm_m_s2"][stat]
        assert got == pytest.approx(want_imu["accel_norm_m_s2"][stat], rel=1e-9)
    want_summary = estimate_summary(run, mask)
    want_scores = reference_scores(run, ref, mask)
    got_summary, got_scores = res.metrics["estimates"], res.metrics["scores"]
    assert set(got_summary) == set(want_summary) == {"cf", "acf"}
    for name in want_summary:
        w, g = want_summary[name], got_summary[name]
        assert g["flagged_samples"] == w["flagged_samples"]
        assert g["final_deg"] == w["final_deg"]  # the last sample itself
        for a in ("roll", "pitch", "heading"):
            assert g["mean_deg"][a] == pytest.approx(w["mean_deg"][a], rel=1e-9, abs=1e-12)
        assert g["heading_drift_deg_s"] == pytest.approx(w["heading_drift_deg_s"], rel=1e-7)
        for a in ("roll", "pitch", "heading"):
            ws, gs = want_scores[name][a], got_scores[name][a]
            for stat in ("mean", "rmse", "max_abs", "std"):
                assert gs[stat] == pytest.approx(ws[stat], rel=1e-9, abs=1e-12), (name, a, stat)
            assert gs["settle_s"] == ws["settle_s"], (name, a)  # a sample time: exact


def test_partial_reference_scores_only_its_range(tmp_path, small_blocks) -> None:
    """A pose topic covering samples 400..2499 only: the scored mask and the statistics follow it."""
    t_ns, w, f, q = _motion()
    inner = slice(400, 2500)
    bag = write_ros2_mcap(tmp_path / "pose.mcap", t_ns + T0, w, f, pose=(t_ns[inner] + T0, q[inner]))
    res = process_file(
        bag, tmp_path / "out", estimators=["cf"], warmup_s=0.0, keep_run=True, chunk_samples=100
    )
    ref = res.reference
    assert ref is not None and ref.valid.sum() == 2100
    mask = scored_mask(res.run, 0.0, ref)
    want = reference_scores(res.run, ref, mask)["cf"]
    got = res.metrics["scores"]["cf"]
    for a in ("roll", "pitch", "heading"):
        for stat in ("mean", "rmse", "max_abs", "std"):
            assert got[a][stat] == pytest.approx(want[a][stat], rel=1e-9, abs=1e-12), (a, stat)
        assert got[a]["settle_s"] == want[a]["settle_s"]


def test_tiny_chunks_give_the_same_bytes(tmp_path) -> None:
    csv = _csv(tmp_path / "log.csv")
    outs = []
    for chunk in (7, 4096):
        out = tmp_path / f"out{chunk}"
        process_file(csv, out, body_frame="flu", estimators=["cf", "acf"], warmup_s=1.0, chunk_samples=chunk)
        outs.append(out)
    a, b = outs
    assert (a / "log.mcap").read_bytes() == (b / "log.mcap").read_bytes()
    assert json.loads((a / "metrics.json").read_text()) == json.loads((b / "metrics.json").read_text())
    for fig in ("imu.png", "attitude.png", "attitude_error.png"):
        assert (a / "figures" / fig).read_bytes() == (b / "figures" / fig).read_bytes(), fig


def test_csv_blocks_give_the_same_samples_and_name_the_line(tmp_path, monkeypatch) -> None:
    """The CSV reader consumes its rows in blocks: 7-row blocks give the arrays of one block, and a
    bad cell or a short row in a later block is named by its line in the file."""
    from testbench.recording import ingest_csv
    from testbench.recording.ingest import IngestError, load_recording

    csv = _csv(tmp_path / "log.csv")
    one, ref_one, _ = load_recording(csv, body_frame="flu")
    monkeypatch.setattr(ingest_csv, "CSV_BLOCK_ROWS", 7)
    many, ref_many, _ = load_recording(csv, body_frame="flu")
    for name in ("time_ns", "gyro", "accel", "quaternion"):
        np.testing.assert_array_equal(getattr(many, name), getattr(one, name))
    assert ref_one is not None and ref_many is not None
    np.testing.assert_array_equal(ref_many.quaternion, ref_one.quaternion)
    lines = csv.read_text().splitlines()
    bad = lines.copy()
    bad[40] = bad[40].replace(bad[40].split(",")[4], "x1", 1)  # line 41: ax is not a number
    (tmp_path / "bad.csv").write_text("\n".join(bad) + "\n")
    with pytest.raises(IngestError, match=r"line 41 column 'ax' \(ax\): 'x1' is not a number"):
        load_recording(tmp_path / "bad.csv")
    short = lines[:30] + [",".join(lines[30].split(",")[:5])] + lines[31:]
    (tmp_path / "short.csv").write_text("\n".join(short) + "\n")
    with pytest.raises(IngestError, match="line 31 has 5 fields, the header 11$"):
        load_recording(tmp_path / "short.csv")
    (tmp_path / "cut.csv").write_text("\n".join(lines[:-1] + [lines[-1][:9]]) + "\n")
    with pytest.raises(
        IngestError, match=rf"line {len(lines)} has 1 fields, the header 11 \(truncated file\?\)"
    ):
        load_recording(tmp_path / "cut.csv")
