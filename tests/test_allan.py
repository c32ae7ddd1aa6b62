"""Allan deviation analysis (testbench/evaluation/allan.py): fit of N, B, K against configured IMU models.

Tolerances follow tests/test_imu.py's Allan checks: N within 5 %, K within 10 %, B within 20 %.
The synthetic series use ``bias_instability_tau_s = (0.1, 1000)`` so that the simulator's
Gauss-Markov sum is the flat IEEE floor over the whole analysed range (the fit model (1) is then
the simulator's model; outside ``[3 tau_min, tau_max]`` it is not, see the module docstring).
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from testbench.application.allan_inputs import allan_report, configured_model
from testbench.core.samples import Recording
from testbench.evaluation.allan import (
    AllanError,
    allan_from_recording,
    allan_from_series,
    compare_to_model,
    default_taus,
    fit_allan,
    ieee_adev,
    model_adev,
)
from testbench.evaluation.allan_outputs import plot_allan
from testbench.simulation.imu_model import ImuModel, SensorModel, simulate_imu
from testbench.simulation.imu_presets import get_preset

pytestmark = pytest.mark.numeric

RATE = 20.0
N_, B_, K_ = 1.5e-4, 3e-4, 1.1e-4  # white meets the floor at ~0.6 s, the floor meets K at ~10 s
SENSOR = SensorModel(
    noise_density=N_, bias_instability=B_, bias_instability_tau_s=(0.1, 1000.0), random_walk=K_
)
MODEL = ImuModel(
    name="synthetic", gyro=SENSOR, accel=replace(SENSOR, noise_density=2 * N_), output_rate_hz=RATE
)
RTOL = {"N": 0.05, "B": 0.20, "K": 0.10}


@pytest.fixture(scope="module")
def synthetic() -> tuple[np.ndarray, np.ndarray]:
    """4 h at 20 Hz of the model's output on zero input (static, truth = 0 rate / 0 force)."""
    n = int(4 * 3600 * RATE)
    zeros = np.zeros((n, 3))
    out = simulate_imu(MODEL, zeros, zeros, RATE, np.random.default_rng(2024))
    return out.gyro, out.accel


def test_fit_recovers_exact_curve() -> None:
    tau = default_taus(200_000, RATE)
    for n, b, k in [(1e-3, 2e-4, 3e-5), (5e-4, 0.0, 1e-5), (2e-3, 1e-4, 0.0)]:
        f = fit_allan(tau, ieee_adev(tau, n, b, k), 200_000, RATE)
        assert f.noise_density == pytest.approx(n, rel=1e-9)
        assert f.bias_instability == pytest.approx(b, rel=1e-7, abs=1e-10)
        assert f.random_walk == pytest.approx(k, rel=1e-7, abs=1e-10)
    # an absent term is zero to rounding (non-negative least squares), not a tangent line
    f = fit_allan(tau, ieee_adev(tau, 1e-3, 0.0, 0.0), 200_000, RATE)
    assert f.random_walk < 1e-9 * 1e-3 and f.bias_instability < 1e-8 * 1e-3
    # IEEE readings: N on the -1/2 line at 1 s, K on the +1/2 line at 3 s
    assert ieee_adev(1.0, 1e-3, 0.0, 0.0) == pytest.approx(1e-3)
    assert ieee_adev(3.0, 0.0, 0.0, 2e-5) == pytest.approx(2e-5)
    assert ieee_adev(10.0, 0.0, 1.0, 0.0) == pytest.approx(0.6643, abs=1e-4)


def test_fitted_terms_match_configured(synthetic: tuple[np.ndarray, np.ndarray]) -> None:
    gyro, accel = synthetic
    r = allan_from_series(gyro, accel, RATE)
    for sensor in ("gyro", "accel"):
        sm = getattr(MODEL, sensor)
        np.testing.assert_allclose(r.fitted(sensor, "N"), sm.noise_density, rtol=RTOL["N"])
        np.testing.assert_allclose(r.fitted(sensor, "B"), sm.bias_instability, rtol=RTOL["B"])
        np.testing.assert_allclose(r.fitted(sensor, "K"), sm.random_walk, rtol=RTOL["K"])
    cmp = compare_to_model(r, MODEL, RTOL)
    assert cmp["ok"], cmp["failures"]
    assert all(cmp[s][a][t]["identifiable"] for s in ("gyro", "accel") for a in "xyz" for t in "NBK")
    json.dumps(cmp)  # JSON-ready
    # the configured model's exact ADEV follows the measured curve (independent of the fit)
    c = r.curves[("gyro", "y")]
    well = c.tau <= len(gyro) / RATE / 300.0  # >= 300 averages: ADEV statistical error <~ 4 %
    np.testing.assert_allclose(c.adev[well], model_adev(SENSOR, c.tau[well])[:, 1], rtol=0.08)


def test_wrong_configuration_fails_the_comparison(synthetic: tuple[np.ndarray, np.ndarray]) -> None:
    gyro, accel = synthetic
    r = allan_from_series(gyro, accel, RATE)
    wrong_n = replace(MODEL, gyro=replace(SENSOR, noise_density=(N_, 1.1 * N_, N_)))
    cmp = compare_to_model(r, wrong_n, RTOL)
    assert not cmp["ok"]
    assert [f.split(":")[0] for f in cmp["failures"]] == ["gyro.y.N"]
    assert cmp["gyro"]["y"]["N"]["ratio"] == pytest.approx(1 / 1.1, rel=0.05)
    # a term present in the data but configured 0 is detected
    no_k = replace(MODEL, accel=replace(MODEL.accel, random_walk=0.0))
    cmp = compare_to_model(r, no_k, RTOL)
    assert sorted(f.split(":")[0] for f in cmp["failures"]) == ["accel.x.K", "accel.y.K", "accel.z.K"]
    # a 30 % wrong bias instability fails, too
    wrong_b = replace(MODEL, gyro=replace(SENSOR, bias_instability=1.3 * B_))
    assert not compare_to_model(r, wrong_b, RTOL)["ok"]


def test_white_noise_only_reports_no_bias_terms() -> None:
    n = int(2 * 3600 * RATE)
    zeros = np.zeros((n, 3))
    model = ImuModel(gyro=SensorModel(noise_density=2e-4), accel=SensorModel(noise_density=1e-3))
    out = simulate_imu(model, zeros, zeros, RATE, np.random.default_rng(5))
    r = allan_from_series(out.gyro, out.accel, RATE)
    np.testing.assert_allclose(r.fitted("gyro", "N"), 2e-4, rtol=0.03)
    cmp = compare_to_model(r, model)
    assert cmp["ok"], cmp["failures"]
    assert cmp["gyro"]["x"]["B"]["configured"] == 0.0 and cmp["gyro"]["x"]["B"]["ratio"] is None


def _recording(gyro: np.ndarray, accel: np.ndarray, metadata: dict[str, str]) -> Recording:
    n = gyro.shape[0]
    z3, z2 = np.zeros((n, 3)), np.zeros((n, 2))
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    f = np.tile([0.0, 0.0, 9.80665], (n, 1))
    t_ns = np.arange(n, dtype=np.int64) * int(1e9 / RATE)
    return Recording(t_ns, q, z3, f, z2, z2.copy(), z2.copy(), gyro, accel + f, metadata=metadata)


def test_recording_plot_and_configured_model(
    tmp_path: Path, synthetic: tuple[np.ndarray, np.ndarray]
) -> None:
    gyro, accel = synthetic
    m = 36_000  # 30 min
    table = {
        "experiment": {"duration_s": 1800.0},
        "imu": {"preset": "paper-3dm-e10a", "gyro": {"noise_density": 1.0e-4}},
        "motion": {"main": {"profile": "static"}, "pitch": {"profile": "static"}},
    }
    rec = _recording(gyro[:m], accel[:m], {"config_json": json.dumps(table), "imu_preset": "paper-3dm-e10a"})
    model = configured_model(rec)
    assert model is not None and model.gyro.noise_density == (1e-4,) * 3  # the override, not the preset
    assert model.accel == get_preset("paper-3dm-e10a").accel
    assert configured_model(_recording(gyro[:50], accel[:50], {"imu_preset": "mpu-6050"})) == get_preset(
        "mpu-6050"
    )
    assert configured_model(_recording(gyro[:50], accel[:50], {})) is None
    r = allan_from_recording(rec)
    assert r.static and r.rate_hz == RATE and r.n_samples == m
    np.testing.assert_allclose(r.fitted("gyro", "N"), N_, rtol=0.05)  # truth subtracted (accel had +g)
    png = plot_allan(r, tmp_path / "sub" / "allan.png", model)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in png.parent.iterdir()) == ["allan.png"]  # no temp file left
    moving = _recording(gyro[:m] + 0.1, accel[:m], {})
    moving.body_rate[:] = 0.1
    moving.body_rate[::2] = 0.0
    assert not allan_from_recording(moving).static
    with pytest.raises(AllanError):
        allan_from_recording(_recording(gyro[:15], accel[:15], {}))


@pytest.mark.slow
def test_allan_report_on_simulated_mcap(tmp_path: Path) -> None:
    """End to end: MuJoCo static run (paper preset, 20 min) -> MCAP -> allan_report."""
    from testbench.application.config import load_config
    from testbench.application.runner import simulate_recording
    from testbench.core.paths import resolve_experiment
    from testbench.recording.writer import write_recording_file
    from testbench.simulation.simulator import load_model_for

    cfg = load_config(resolve_experiment("static"), duration_s=1200.0)
    table = load_model_for(cfg)
    path = write_recording_file(tmp_path / "s.mcap", simulate_recording(cfg, table=table), table.frames())
    d = allan_report(path, tmp_path / "allan")
    assert all(Path(f).is_file() for f in d["files"]) and d["against"] == "truth"
    assert d["imu_preset"] == "paper-3dm-e10a" and d["static"]
    paper = get_preset("paper-3dm-e10a")
    assert d["configured"]["gyro"]["N"] == list(paper.gyro.noise_density)
    n_fit = [d["gyro"][a]["N"] for a in "xyz"]
    np.testing.assert_allclose(n_fit, paper.gyro.noise_density, rtol=0.05)
    assert all(d["comparison"]["gyro"][a]["N"]["ok"] for a in "xyz")
    json.dumps(d)


def test_n_read_at_one_second_matches_ieee() -> None:
    """Sanity of the units: white noise of density N has ADEV N at tau = 1 s (one-sided density)."""
    n = int(3600 * RATE)
    x = np.random.default_rng(1).standard_normal((n, 3)) * 2e-3 * math.sqrt(RATE)
    r = allan_from_series(x, x, RATE)
    c = r.curves[("gyro", "x")]
    assert float(np.interp(1.0, c.tau, c.adev)) == pytest.approx(2e-3, rel=0.03)
    np.testing.assert_allclose(r.fitted("gyro", "N"), 2e-3, rtol=0.03)
