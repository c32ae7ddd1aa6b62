"""The map of where adaptation pays (testbench/evaluation/adaptation_map.py, `testbench map`).

Verdicts are checked against an independent Student-t interval (scipy) on hand-made ratios; one
real cell is recomputed here from the filters and scipy's rotations; bad input is one line, exit 2,
and writes nothing.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats
from scipy.spatial.transform import Rotation

from filters import AdaptiveComplementaryFilter, ComplementaryFilter
from testbench.application.cli import main
from testbench.application.config import config_from_table, read_toml
from testbench.application.map_command import compute_map, render_map, scaled_table
from testbench.core.errors import ConfigError
from testbench.core.paths import experiments_dir
from testbench.evaluation.adaptation_map import findings, map_cells, map_table
from testbench.simulation.simulator import measure, simulate_truth

pytestmark = pytest.mark.numeric


def _records(ratios: dict[tuple[str, float], list[float]]) -> list[dict]:
    out = []
    for (preset, scale), rs in ratios.items():
        for i, r in enumerate(rs):
            out.append(
                {
                    "acf": "acf", "cf": "cf", "preset": preset, "scale": scale, "seed": i, "ratio": r,
                    "acf_tilt_rmse_deg": r, "cf_tilt_rmse_deg": 1.0, "alpha_true_max_g": scale,
                    "high_share": 0.0,
                }
            )  # fmt: skip
    return out


def test_cells_verdicts_against_an_independent_interval() -> None:
    ratios = {
        ("a", 0.5): [0.90, 0.92, 0.91],  # below 1
        ("a", 1.0): [1.10, 1.12, 1.09],  # above 1
        ("b", 0.5): [1.001, 0.999, 1.000],  # at 1 (within +-0.5 %)
        ("b", 1.0): [0.90, 1.10, 1.00],  # undecided
    }
    cells = {(c["preset"], c["scale"]): c for c in map_cells(_records(ratios))}
    expect = {("a", 0.5): "below 1", ("a", 1.0): "above 1", ("b", 0.5): "at 1", ("b", 1.0): "inconclusive"}
    for key, rs in ratios.items():
        c = cells[key]
        assert c["where"] == expect[key], key
        logs = np.log(rs)
        half = stats.t.ppf(0.975, len(rs) - 1) * np.std(logs, ddof=1) / math.sqrt(len(rs))
        assert c["ratio"]["mean"] == pytest.approx(math.exp(np.mean(logs)), rel=1e-12)
        assert c["ratio"]["ci95"] == pytest.approx(
            [math.exp(np.mean(logs) - half), math.exp(np.mean(logs) + half)]
        )
    text = "\n".join(map_table(list(cells.values()), "acf") + findings(list(cells.values()), "acf"))
    assert "**worse**" in text and "`a` x 1 (1.103)" in text  # the ACF being worse is said plainly
    assert "| 0.5 | 0.500 | 0.0 % | 0.910 [" in text


def test_scaled_table_scales_rates_and_ramps() -> None:
    base = read_toml(experiments_dir() / "motion_steps.toml")
    t = scaled_table(base, 0.5)
    for axis in ("main", "pitch"):
        assert t["motion"][axis]["rates_deg_s"] == [0.5 * r for r in base["motion"][axis]["rates_deg_s"]]
        assert t["motion"][axis]["accel_deg_s2"] == 0.5 * base["motion"][axis]["accel_deg_s2"]
        assert t["motion"][axis]["hold_s"] == base["motion"][axis]["hold_s"]
    with pytest.raises(ConfigError, match="motion"):
        scaled_table(read_toml(experiments_dir() / "swing.toml"), 0.5)


def _tilt_rmse_scipy(q_est: np.ndarray, q_true: np.ndarray, scored: np.ndarray) -> float:
    """Frame-free tilt RMSE from scipy rotations: the angle between the nav vertical seen in each
    body (``R^-1 e_z`` of ``q_b^n``, scalar first here, scalar last in scipy), RMS in degrees."""

    def up(q: np.ndarray) -> np.ndarray:
        return Rotation.from_quat(q[:, [1, 2, 3, 0]]).inv().apply([0.0, 0.0, 1.0])

    cos = np.clip(np.einsum("ij,ij->i", up(q_est), up(q_true)), -1.0, 1.0)
    e = np.degrees(np.arccos(cos))[scored]
    return math.sqrt(float(np.mean(e * e)))


def test_one_cell_recomputed_independently() -> None:
    path = experiments_dir() / "motion_steps.toml"
    records = compute_map(path, scales=(0.5,), presets=("paper-3dm-e10a",), seeds=2, duration_s=30.0)
    assert {r["acf"] for r in records} == {"acf", "acf_printed"} and len(records) == 4
    rec0 = next(r for r in records if r["acf"] == "acf" and r["seed"] == 11001)
    table = scaled_table(read_toml(path), 0.5)
    table["experiment"]["duration_s"] = 30.0
    table["imu"]["preset"] = "paper-3dm-e10a"
    cfg = config_from_table(table, base_dir=path.parent)
    rec = measure(simulate_truth(cfg), cfg.imu, cfg.physics_rate_hz, 11001)
    scored = rec.time >= rec.time[0] + cfg.estimation.warmup_s
    spec = cfg.estimation.estimators["acf"]
    cf = ComplementaryFilter().run(rec.gyro, rec.accel, rec.dt).quaternion
    acf = (
        AdaptiveComplementaryFilter(
            spec.accel_noise_std, beta_reading="k_sigma_norm", accel_bias=spec.accel_bias
        )
        .run(rec.gyro, rec.accel, rec.dt)
        .quaternion
    )
    a, c = _tilt_rmse_scipy(acf, rec.quaternion, scored), _tilt_rmse_scipy(cf, rec.quaternion, scored)
    assert rec0["acf_tilt_rmse_deg"] == pytest.approx(a, rel=1e-9)
    assert rec0["cf_tilt_rmse_deg"] == pytest.approx(c, rel=1e-9)
    assert rec0["ratio"] == pytest.approx(a / c, rel=1e-9)
    text, doc = render_map(records, "testbench map ...", "motion_steps")
    assert "## `acf` / `cf`" in text and "## `acf_printed` / `cf`" in text
    json.dumps(doc, allow_nan=False)


@pytest.mark.parametrize(
    ("args", "key"),
    [
        (["--scales", "0,1"], "--scales"),
        (["--scales", "a"], "--scales"),
        (["--presets", "nope"], "--presets"),
        (["--seeds", "0"], "--seeds"),
        (["--config", "swing"], "motion"),
    ],
)
def test_bad_input_one_line_exit_2_nothing_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], key: str
) -> None:
    out = tmp_path / "map"
    assert main(["map", "--out", str(out), "--duration", "25", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0], err
    assert not out.exists()
