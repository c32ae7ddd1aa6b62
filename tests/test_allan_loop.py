"""Allan for real data (issue 12, item 3): fit -> Kalibr yaml / TOML preset -> simulate -> fit again.

The loop: an IMU preset is simulated static, its N, B, K are fitted from raw minus the mean (as a
user's log allows), written as ``imu.toml`` and a Kalibr ``imu.yaml``, simulated again from those
files and fitted again: every term must agree within 3 of the fit's stated 1-sigma.
"""

from __future__ import annotations

import json
import math
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from testbench.application.cli import main
from testbench.evaluation.allan import AXES, SENSORS, TERMS, AllanError, AllanResult, allan_from_series
from testbench.evaluation.allan_outputs import fitted_model, fitted_preset_toml
from testbench.simulation.imu_config import imu_model_from_config
from testbench.simulation.imu_model import ImuModel, simulate_imu
from testbench.simulation.kalibr import (
    format_kalibr_yaml,
    imu_model_from_kalibr,
    kalibr_from_imu_model,
    parse_kalibr_yaml,
)

pytestmark = pytest.mark.numeric

RATE = 20.0
G0 = 9.80665
#: A MEMS-like IMU given in datasheet units (item 4): N, B, K of each triad.
PRESET = {
    "preset": "ideal",
    "name": "loop",
    "output_rate_hz": RATE,
    "gyro": {
        "noise_density": "0.0172 deg/s/sqrt(Hz)",  # 3.0e-4 rad/s/sqrt(Hz)
        "bias_instability": "10.3 deg/h",  # 5.0e-5 rad/s
        "bias_instability_tau_s": [1.0, 1000.0],
        "random_walk": 1e-5,  # rad/s/sqrt(s): a plain SI number in the same table
    },
    "accel": {
        "noise_density_ug_sqrt_hz": 204.0,  # 2.0e-3 m/s^2/sqrt(Hz)
        "bias_instability": "30.6 ug",  # 3.0e-4 m/s^2
        "bias_instability_tau_s": [1.0, 1000.0],
        "random_walk": 5e-5,
    },
}


def _static(model: ImuModel, duration_s: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    n = int(duration_s * RATE)
    f = np.tile([0.0, 0.0, G0], (n, 1))
    out = simulate_imu(model, np.zeros((n, 3)), f, RATE, np.random.default_rng(seed))
    return out.gyro, out.accel


def _fit_user_log(model: ImuModel, seed: int, duration_s: float = 2000.0) -> AllanResult:
    gyro, accel = _static(model, duration_s, seed)
    return allan_from_series(gyro - gyro.mean(0), accel - accel.mean(0), RATE, against="mean")


def _within(a: AllanResult, b: AllanResult, sensors=SENSORS, terms=TERMS, k: float = 3.0) -> list[str]:
    bad = []
    for sensor in sensors:
        for axis in AXES:
            fa, fb = a.curves[(sensor, axis)].fit, b.curves[(sensor, axis)].fit
            for t in terms:
                tol = k * math.hypot(fa.term_sigma(t), fb.term_sigma(t))
                if abs(fa.term(t) - fb.term(t)) > tol:
                    bad.append(
                        f"{sensor}.{axis}.{t}: {fa.term(t):.4g} vs {fb.term(t):.4g} (3 sigma {tol:.2g})"
                    )
    return bad


def test_datasheet_preset_is_the_si_model() -> None:
    m = imu_model_from_config(PRESET)
    assert m.gyro.noise_density[0] == pytest.approx(0.0172 * math.pi / 180.0)
    assert m.gyro.bias_instability[0] == pytest.approx(10.3 * math.pi / 180.0 / 3600.0)
    assert m.accel.noise_density[0] == pytest.approx(204e-6 * G0)
    assert m.accel.bias_instability[0] == pytest.approx(30.6e-6 * G0)


def test_fit_states_its_uncertainty_and_covers_the_preset() -> None:
    model = imu_model_from_config(PRESET)
    r = _fit_user_log(model, seed=1)
    for sensor in SENSORS:
        sm = getattr(model, sensor)
        for i, axis in enumerate(AXES):
            f = r.curves[(sensor, axis)].fit
            assert all(s > 0 and math.isfinite(s) for s in f.sigma)
            # white noise alone: sigma(N) / N is at least the 1 / sqrt(2 n) of a standard deviation
            assert f.term_sigma("N") >= f.noise_density / math.sqrt(2 * r.n_samples) * 0.999
            for t, conf in zip(
                TERMS, (sm.noise_density[i], sm.bias_instability[i], sm.random_walk[i]), strict=True
            ):
                assert abs(f.term(t) - conf) <= 3 * f.term_sigma(t), (sensor, axis, t, f.term(t), conf)


def test_loop_through_the_toml_preset(tmp_path: Path) -> None:
    first = _fit_user_log(imu_model_from_config(PRESET), seed=1)
    text = fitted_preset_toml(first, "fit-loop", "loop.csv")
    (tmp_path / "imu.toml").write_text(text)
    table = tomllib.loads((tmp_path / "imu.toml").read_text())["imu"]
    again = imu_model_from_config(table)
    assert again == fitted_model(first, "fit-loop")
    second = _fit_user_log(again, seed=2)
    assert _within(first, second) == []


def test_loop_through_the_kalibr_yaml() -> None:
    first = _fit_user_log(imu_model_from_config(PRESET), seed=3)
    yaml_text = format_kalibr_yaml(kalibr_from_imu_model(fitted_model(first, "fit")))
    k = parse_kalibr_yaml(yaml_text)
    model = imu_model_from_kalibr(k)
    second = _fit_user_log(model, seed=4)
    for sensor, n_key, k_key in (
        ("gyro", "gyroscope_noise_density", "gyroscope_random_walk"),
        ("accel", "accelerometer_noise_density", "accelerometer_random_walk"),
    ):
        # Kalibr keeps one value per sensor (the max over axes) and no bias instability
        worst = {t: max(first.curves[(sensor, a)].fit.term_sigma(t) for a in AXES) for t in TERMS}
        for axis in AXES:
            f = second.curves[(sensor, axis)].fit
            for t, target in (("N", getattr(k, n_key)), ("K", getattr(k, k_key)), ("B", 0.0)):
                tol = 3 * math.hypot(f.term_sigma(t), worst[t] if t != "B" else 0.0)
                assert abs(f.term(t) - target) <= tol, (sensor, axis, t, f.term(t), target, tol)


def test_ideal_imu_is_a_clear_error() -> None:
    z = np.zeros((2000, 3))
    with pytest.raises(AllanError, match="ideal"):
        allan_from_series(z, z, RATE, source="x.mcap")
    g = np.random.default_rng(0).standard_normal((2000, 3)) * 1e-3
    r = allan_from_series(g, z, RATE)  # a noisy gyro, an error-free accelerometer: zeros and a note
    assert r.fitted("accel", "N").tolist() == [0.0, 0.0, 0.0] and "accel.x" in r.notes[-1]


# --------------------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------------------


def _csv(path: Path, gyro: np.ndarray, accel: np.ndarray, drop: int | slice | None = None) -> Path:
    t = np.arange(len(gyro)) / RATE
    rows = np.column_stack([t, gyro, accel])
    if drop is not None:
        rows = np.delete(rows, drop, axis=0)
    np.savetxt(path, rows, delimiter=",", header="time,gx,gy,gz,ax,ay,az", comments="", fmt="%.9g")
    return path


def test_cli_allan_on_a_csv_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    model = imu_model_from_config(PRESET)
    gyro, accel = _static(model, 1000.0, seed=5)
    src = _csv(tmp_path / "log.csv", gyro, accel)
    assert main(["allan", str(src), "--out", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out
    assert "raw minus its mean" in out and "gyro N (x, y, z)" in out
    d = json.loads((tmp_path / "a" / "allan.json").read_text())
    assert d["against"] == "mean" and d["configured"] is None
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == [
        "allan.json",
        "allan.png",
        "imu.toml",
        "imu.yaml",
    ]
    for a in AXES:
        n, s = d["gyro"][a]["N"], d["gyro"][a]["sigma"]["N"]
        assert abs(n - model.gyro.noise_density[0]) <= 3 * s
    # the fitted preset drives a simulation through --imu, the yaml too
    for name in ("imu.toml", "imu.yaml"):
        sim = tmp_path / f"sim-{name}.mcap"
        assert (
            main(
                [
                    "simulate",
                    "static",
                    "--imu",
                    str(tmp_path / "a" / name),
                    "--duration",
                    "5",
                    "--out",
                    str(sim),
                ]
            )
            == 0
        )
    assert "imu=fit-log" in capsys.readouterr().out
    # an existing analysis is refused (exit 2, nothing changed), --against truth needs a truth
    assert main(["allan", str(src), "--out", str(tmp_path / "a")]) == 2
    assert main(["allan", str(src), "--out", str(tmp_path / "b"), "--against", "truth"]) == 2
    assert main(["allan", str(src), "--out", str(tmp_path / "b"), "--tau-min", "-1"]) == 2
    assert main(["allan", str(src), "--out", str(tmp_path / "b"), "--tau-min", "1e6"]) == 2
    assert not (tmp_path / "b").exists()


def test_cli_allan_refuses_gaps_and_ideal_without_output(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    gyro, accel = _static(imu_model_from_config(PRESET), 100.0, seed=6)
    # one dropped sample is bridged and reported (docs/real_clocks.md); 20 in a row are refused
    src = _csv(tmp_path / "drop.csv", gyro, accel, drop=500)
    assert main(["allan", str(src), "--out", str(tmp_path / "d")]) == 0
    assert "1 gaps bridged" in capsys.readouterr().out
    src = _csv(tmp_path / "gap.csv", gyro, accel, drop=slice(500, 520))
    assert main(["allan", str(src), "--out", str(tmp_path / "g")]) == 2
    assert "gap" in capsys.readouterr().err and not (tmp_path / "g").exists()
    ideal = tmp_path / "ideal.mcap"
    assert main(["simulate", "static", "--imu", "ideal", "--duration", "20", "--out", str(ideal)]) == 0
    capsys.readouterr()
    assert main(["allan", str(ideal), "--out", str(tmp_path / "i")]) == 2
    err = capsys.readouterr().err
    assert "ideal" in err and "no noise" in err and err.count("\n") == 1
    assert not (tmp_path / "i").exists()


def test_cli_imu_toml_errors_name_the_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "mine.toml"
    bad.write_text('[imu]\npreset = "ideal"\n[imu.gyro]\nnoise_density = "1 deg/h"\n')
    assert main(["simulate", "static", "--imu", str(bad), "--out", str(tmp_path / "x.mcap")]) == 2
    err = capsys.readouterr().err
    assert "mine.toml" in err and "imu.gyro.noise_density" in err
    (tmp_path / "no_imu.toml").write_text("[gyro]\nnoise_density = 1e-3\n")
    assert (
        main(
            ["simulate", "static", "--imu", str(tmp_path / "no_imu.toml"), "--out", str(tmp_path / "y.mcap")]
        )
        == 2
    )
    assert "[imu]" in capsys.readouterr().err
    assert not (tmp_path / "x.mcap").exists() and not (tmp_path / "y.mcap").exists()


@pytest.mark.slow
def test_cli_loop_on_the_turntable(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """preset -> simulate (MuJoCo, static) -> allan -> imu.toml / imu.yaml -> simulate -> allan."""
    preset = tmp_path / "mine.toml"
    preset.write_text(
        '[imu]\npreset = "ideal"\nname = "mine"\noutput_rate_hz = 20\n'
        '[imu.gyro]\nnoise_density = "0.0172 deg/s/sqrt(Hz)"\nbias_instability = "10.3 deg/h"\n'
        "bias_instability_tau_s = [1.0, 1000.0]\nrandom_walk = 1e-5\n"
        '[imu.accel]\nnoise_density = "204 ug/sqrt(Hz)"\nrandom_walk = 5e-5\n'
    )

    def sim_and_fit(imu: Path, tag: str, seed: int) -> dict:
        mcap = tmp_path / f"{tag}.mcap"
        args = ["simulate", "static", "--imu", str(imu), "--duration", "1500", "--seed", str(seed)]
        assert main([*args, "--out", str(mcap)]) == 0
        assert main(["allan", str(mcap), "--out", str(tmp_path / tag), "--against", "mean"]) == 0
        return json.loads((tmp_path / tag / "allan.json").read_text())

    first = sim_and_fit(preset, "first", 1)
    second = sim_and_fit(tmp_path / "first" / "imu.toml", "second", 2)
    third = sim_and_fit(tmp_path / "first" / "imu.yaml", "third", 3)
    for sensor in SENSORS:
        for a in AXES:
            for t in TERMS:
                f1, f2 = first[sensor][a], second[sensor][a]
                tol = 3 * math.hypot(f1["sigma"][t], f2["sigma"][t])
                assert abs(f1[t] - f2[t]) <= tol, (sensor, a, t, f1[t], f2[t], tol)
            f1, f3 = first[sensor][a], third[sensor][a]
            top = max(first[sensor][x]["N"] for x in AXES)  # Kalibr: the max over axes
            assert abs(f3["N"] - top) <= 3 * math.hypot(
                f3["sigma"]["N"], max(first[sensor][x]["sigma"]["N"] for x in AXES)
            )


def test_cli_allan_on_a_ros2_bag(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A ROS 2 bag written by mcap-ros2-support (an independent writer) goes through `allan`."""
    pytest.importorskip("mcap_ros2")
    sys.path.insert(0, str(Path(__file__).parent))
    from ingest_bags import write_ros2_mcap

    model = imu_model_from_config(PRESET)
    gyro, accel = _static(model, 200.0, seed=7)
    t_ns = np.arange(len(gyro), dtype=np.int64) * 50_000_000 + 1_700_000_000_000_000_000
    bag = write_ros2_mcap(tmp_path / "bag.mcap", t_ns, gyro, accel, topic="/imu/data")
    assert main(["allan", str(bag), "--out", str(tmp_path / "a")]) == 0
    d = json.loads((tmp_path / "a" / "allan.json").read_text())
    assert d["against"] == "mean" and d["configured"] is None and d["rate_hz"] == pytest.approx(RATE)
    assert "rostopic:                    /imu/data" in (tmp_path / "a" / "imu.yaml").read_text()
    for a in AXES:  # every axis has the same configured noise (the ROS body frame is permuted into ours)
        assert abs(d["gyro"][a]["N"] - model.gyro.noise_density[0]) <= 3 * d["gyro"][a]["sigma"]["N"]
        assert abs(d["accel"][a]["N"] - model.accel.noise_density[0]) <= 3 * d["accel"][a]["sigma"]["N"]
