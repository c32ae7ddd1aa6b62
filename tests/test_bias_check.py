"""The integration floor and the bias readings in the estimator bank, and the runaway-bias flag
(issue 23, items 3 and 4): ``gyro_only``, ``integration`` and ``bias_limit`` config keys, the
plausible range of an IMU preset, the flag in ``testbench process`` with and without ``--imu``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from filters import GyroIntegrator
from testbench.application.cli import main
from testbench.application.config import config_from_table
from testbench.core.errors import ConfigError
from testbench.evaluation.bias_check import (
    BOUND_FLOOR_DEG_S,
    PLAUSIBLE_SIGMAS,
    RECORDING_DEFAULT_BOUND_DEG_S,
    check_biases,
    plausible_bias_bound,
)
from testbench.evaluation.estimators import EstimatorBank
from testbench.simulation.imu_presets import get_preset


def _config(estimators: dict) -> object:
    table = {"experiment": {"name": "t", "duration_s": 1.0}, "estimators": estimators}
    return config_from_table(table, default_name="t")


def test_plausible_bound_of_the_presets() -> None:
    """``|bias_mean| + 5 sqrt(turn_on^2 + B^2)`` per axis, floored; the MPU-6050's is its +-20 deg/s
    tolerance read as 3 sigma, times 5/3; the ideal preset gets the floor."""
    mpu = get_preset("mpu-6050").gyro
    expect = PLAUSIBLE_SIGMAS * np.hypot(mpu.turn_on_bias_sigma, mpu.bias_instability)
    np.testing.assert_allclose(plausible_bias_bound(get_preset("mpu-6050")), expect, rtol=1e-15)
    assert math.degrees(expect[0]) == pytest.approx(5 * math.hypot(20 / 3, 0.002), rel=1e-12)
    np.testing.assert_array_equal(plausible_bias_bound(get_preset("ideal")), math.radians(BOUND_FLOOR_DEG_S))


def test_check_flags_only_an_estimate_beyond_the_bound() -> None:
    n = 100
    small = np.full((n, 3), 1e-3)
    large = small.copy()
    large[60, 2] = -0.2  # beyond 0.1 on z, once, inside the scored rows
    early = small.copy()
    early[5, 0] = 1.0  # beyond, but in the warm-up
    rows = np.arange(n) >= 10
    got = check_biases(
        {"a": small, "b": large, "c": early, "floor": np.zeros((n, 3))}, [0.1, 0.1, 0.1], rows, "test"
    )
    assert got["flagged"] == ["b"]
    assert got["estimators"]["b"]["max_abs_rad_s"][2] == 0.2
    assert "floor" not in got["estimators"]  # no bias estimate (zero throughout)
    assert not got["estimators"]["c"]["exceeds"]


def test_gyro_only_is_a_default_estimator_and_the_readings_reach_the_filters() -> None:
    cfg = config_from_table({"experiment": {"name": "t", "duration_s": 1.0}}, default_name="t")
    assert cfg.estimation.estimators["gyro_only"].filter == "gyro_only"
    cfg = _config(
        {
            "floor": {"filter": "gyro_only", "integration": "midpoint"},
            "cf": {"filter": "cf", "integration": "trapezoid", "bias_limit": 0.01},
            "acf": {"filter": "acf", "bias_limit": "imu"},
            "acf3": {"filter": "acf", "bias_limit": [0.1, 0.2, 0.3]},
        }
    )
    bank = EstimatorBank(cfg.estimation, gravity=9.80665, rng=np.random.default_rng(0))
    f = bank.filters
    assert isinstance(f["floor"], GyroIntegrator) and f["floor"].integration == "midpoint"
    assert f["cf"].integration == "trapezoid"
    np.testing.assert_array_equal(f["cf"].bias_limit, [0.01] * 3)
    np.testing.assert_array_equal(f["acf"].bias_limit, plausible_bias_bound(cfg.imu))
    np.testing.assert_array_equal(f["acf3"].bias_limit, [0.1, 0.2, 0.3])
    assert f["acf"].integration == "end_rate"


@pytest.mark.parametrize(
    ("table", "key", "words"),
    [
        ({"filter": "cf", "integration": "simpson"}, "integration", "expected one of end_rate"),
        ({"filter": "acf", "integration": 2}, "integration", "expected a string"),
        ({"filter": "cf", "bias_limit": 0}, "bias_limit", "> 0"),
        ({"filter": "cf", "bias_limit": "on"}, "bias_limit", "expected 'off', 'imu'"),
        ({"filter": "cf", "bias_limit": [1, 2]}, "bias_limit", "list of 3"),
        ({"filter": "gyro_only", "bias_limit": 0.1}, "bias_limit", "no correction"),
        ({"filter": "gyro_only", "kp": 1.0}, "kp", "no correction"),
        ({"filter": "onboard", "integration": "midpoint"}, "integration", "not a parameter"),
    ],
)
def test_bad_values_are_refused_naming_the_key(table: dict, key: str, words: str) -> None:
    with pytest.raises(ConfigError) as exc:
        _config({"e": table})
    assert f"estimators.e.{key}" in str(exc.value) and words in str(exc.value)


def test_bad_integration_exits_2_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    exp = tmp_path / "bad.toml"
    exp.write_text(
        '[experiment]\nname = "bad"\nduration_s = 2.0\n'
        '[estimators.cf]\nfilter = "cf"\nintegration = "euler"\n'
    )
    assert main(["run", str(exp), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "estimators.cf.integration" in err[0]
    assert not (tmp_path / "out").exists()


def _still_csv(path: Path, bias_deg_s: float, n: int = 1200, rate: float = 20.0) -> Path:
    """A still, level IMU whose gyro x reads a constant ``bias_deg_s`` (plus a little noise)."""
    rng = np.random.default_rng(4)
    t = np.arange(n) / rate
    g = rng.normal(scale=0.01, size=(n, 3))
    g[:, 0] += bias_deg_s
    a = np.array([0.0, 0.0, 9.80665]) + rng.normal(scale=0.02, size=(n, 3))
    rows = ["time,gx [deg/s],gy [deg/s],gz [deg/s],ax,ay,az"]
    rows += [",".join(f"{v:.9g}" for v in (t[k], *g[k], *a[k])) for k in range(n)]
    path.write_text("\n".join(rows) + "\n")
    return path


def _process(tmp_path: Path, csv: Path, name: str, *extra: str) -> dict:
    out = tmp_path / name
    args = ["process", str(csv), "--out", str(out), "--estimators", "cf,gyro_only", "--warmup", "5"]
    assert main([*args, *extra]) == 0
    return json.loads((out / "metrics.json").read_text()), (out / "report.md").read_text()


def test_process_flags_a_crafted_large_bias(tmp_path: Path) -> None:
    """A gyro reading 1 deg/s of bias: the CF's estimate converges to it. Against the paper preset's
    range (``--imu``, 0.2 deg/s) it is flagged; against the stated default of 5 deg/s (no ``--imu``)
    it is not; a 20 deg/s bias is flagged against the default too."""
    csv = _still_csv(tmp_path / "one.csv", 1.0)
    with_imu, report = _process(tmp_path, csv, "imu", "--imu", "paper-3dm-e10a")
    check = with_imu["bias_check"]
    assert check["flagged"] == ["cf"] and "gyro_only" not in check["estimators"]
    assert math.degrees(check["estimators"]["cf"]["max_abs_rad_s"][0]) == pytest.approx(1.0, abs=0.05)
    assert "`paper-3dm-e10a`" in check["source"] and "**Flag:" in report
    default, report = _process(tmp_path, csv, "default")
    assert default["bias_check"]["flagged"] == []
    assert default["bias_check"]["bound_deg_s"] == [RECORDING_DEFAULT_BOUND_DEG_S] * 3
    assert "stated default 5 deg/s" in default["bias_check"]["source"] and "**Flag:" not in report
    big, _ = _process(tmp_path, _still_csv(tmp_path / "big.csv", 20.0), "big")
    assert big["bias_check"]["flagged"] == ["cf"]


def test_process_with_the_clamp_stays_in_range(tmp_path: Path) -> None:
    """The same 1 deg/s bias through a CF with ``bias_limit = "imu"``: the estimate stops exactly at
    the preset's bound, so nothing is flagged."""
    exp = tmp_path / "clamped.toml"
    exp.write_text(
        '[experiment]\nname = "clamped"\nduration_s = 1.0\n[denoisers]\n'
        '[estimators.cf]\nfilter = "cf"\nbias_limit = "imu"\n'
        '[estimators.gyro_only]\nfilter = "gyro_only"\n'
    )
    csv = _still_csv(tmp_path / "one.csv", 1.0)
    got, _ = _process(tmp_path, csv, "clamped", "--imu", "paper-3dm-e10a", "--experiment", str(exp))
    check = got["bias_check"]
    assert check["flagged"] == []
    assert check["estimators"]["cf"]["max_abs_rad_s"][0] == check["bound_rad_s"][0]


def test_simulated_run_flags_a_crafted_bias_in_metrics() -> None:
    """``score_run`` checks every bias estimate against the run's IMU preset: a still, ideal run's CF
    stays within the floor; the same run with the CF's bias track replaced by a crafted 1 deg/s is
    flagged (metrics ``bias_check.flagged``)."""
    import dataclasses

    from testbench import api
    from testbench.evaluation.metrics import score_run

    table = {
        "experiment": {"name": "still", "duration_s": 30.0},
        "imu": {"preset": "ideal"},
        "denoisers": {},
        "estimators": {"cf": {"filter": "cf"}, "gyro_only": {"filter": "gyro_only"}},
        "scoring": {"warmup_s": 5.0},
    }
    out = api.run(config_from_table(table, default_name="still"))
    run = out.results["still"]
    check = out.metrics["still"]["bias_check"]
    assert check["flagged"] == [] and "`ideal`" in check["source"]
    crafted = dataclasses.replace(
        run.estimates["cf"], bias=np.full_like(run.estimates["cf"].bias, math.radians(1.0))
    )
    run.estimates["cf"] = crafted
    assert score_run(run)["bias_check"]["flagged"] == ["cf"]
