"""The bandwidth-sensitivity rows of the readings study: the preset at other chain bandwidths keeps
Table 2's raw RMSE, 5 Hz is the shipped preset, and the RLS/raw ratios follow the error's correlation."""

from __future__ import annotations

from dataclasses import asdict

import numpy as np
import pytest

from testbench.application.config import load_config
from testbench.core.paths import experiments_dir
from testbench.evaluation.bandwidth_sensitivity import bandwidth_json, bandwidth_markdown, bandwidth_rows
from testbench.evaluation.metrics import gyro_rmse
from testbench.simulation.imu_presets import PAPER_TABLE2_RAW_RMSE, get_preset, paper_preset_at_bandwidth
from testbench.simulation.simulator import measure, simulate_truth


@pytest.fixture(scope="module")
def static_truth():
    cfg = load_config(experiments_dir() / "static.toml", duration_s=120.0)
    return cfg, simulate_truth(cfg)


def test_5_hz_is_the_shipped_preset() -> None:
    assert asdict(paper_preset_at_bandwidth(5.0)) == asdict(get_preset("paper-3dm-e10a"))
    assert paper_preset_at_bandwidth(3.0).name == "paper-3dm-e10a@3Hz"


@pytest.mark.parametrize("bw", [3.0, 6.0])
def test_other_bandwidths_keep_table_2s_raw_rmse(static_truth, bw) -> None:
    """The noise density is recalibrated: the static raw RMSE matches Table 2 per axis within 10 %
    on one 120 s record (the preset's calibration is within 3 % on 430 s records; a shorter record
    and one seed spread more), while the density itself moves with the bandwidth."""
    cfg, trace = static_truth
    imu = paper_preset_at_bandwidth(bw)
    rec = measure(trace, imu, cfg.physics_rate_hz, cfg.seed)
    mask = rec.time >= rec.time[0] + cfg.estimation.warmup_s
    raw = gyro_rmse(rec.gyro, rec.body_rate, mask)
    np.testing.assert_allclose(raw, PAPER_TABLE2_RAW_RMSE, rtol=0.10)
    n5 = np.asarray(get_preset("paper-3dm-e10a").gyro.noise_density)
    assert np.all(np.abs(np.asarray(imu.gyro.noise_density) / n5 - 1.0) > 0.05)


def test_rows_fall_with_bandwidth_and_render(static_truth) -> None:
    """A wider chain low-pass leaves the error less correlated: the RLS predictor shrinks more at
    zero true rate and tracks a constant rate with less help, so both ratios fall from 3 to 6 Hz
    (measured on the 430 s study: 0.79 -> 0.37 and 0.96 -> 0.69)."""
    cfg, trace = static_truth
    rows = bandwidth_rows(trace, cfg.physics_rate_hz, cfg.seed, cfg.estimation.warmup_s, 2)
    assert list(rows) == ["3", "4", "5", "6"]
    for q in ("zero_rate", "constant_rate"):
        means = [np.mean(rows[b][q]) for b in rows]
        assert all(a > b for a, b in zip(means, means[1:], strict=False)), (q, means)
    assert all(len(rows[b]["zero_rate"]) == 2 for b in rows)
    doc = bandwidth_json(rows)
    assert doc["5"]["zero_rate"]["mean"] == pytest.approx(np.mean(rows["5"]["zero_rate"]), rel=1e-15)
    text = "\n".join(bandwidth_markdown(rows))
    assert "| 5 Hz (preset) |" in text and "not a property of the denoiser alone" in text
