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
from testbench.evaluation.recording_report import estimate_summary, reference_scores, scored_mask  # noqa: E402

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


def test_streamed_scores_equal_the_whole_run_scores(tmp_path, small_blocks) -> None:
    csv = _csv(tmp_path / "log.csv")
    res = process_file(
        csv, tmp_path / "out", body_frame="flu", estimators=["cf", "acf"], warmup_s=1.5, keep_run=True,
        chunk_samples=300,
    )  # fmt: skip
    run, ref = res.run, res.reference
    assert ref is not None and len(run.recording) == N
    mask = scored_mask(run, 1.5, ref)
    assert res.metrics["scored_samples"] == int(mask.sum())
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
