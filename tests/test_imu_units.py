"""IMU terms in datasheet units (issue 12, item 4): converted once to SI, mismatches named."""

from __future__ import annotations

import math

import pytest

from testbench.application.cli import main
from testbench.core.errors import ConfigError
from testbench.simulation.imu_config import describe_si, imu_model_from_config, parse_unit
from testbench.simulation.imu_presets import PRESETS, get_preset

pytestmark = pytest.mark.numeric

DEG = math.pi / 180.0
G0 = 9.80665


@pytest.mark.parametrize(
    ("field", "value", "si"),
    [
        ("noise_density", "0.005 deg/s/sqrt(Hz)", 0.005 * DEG),
        ("noise_density", "0.3 deg/sqrt(h)", 0.3 * DEG / 60.0),  # ARW: sqrt(3600 s) = 60
        ("noise_density", "0.005 °/s/√Hz", 0.005 * DEG),
        ("bias_instability", "10 deg/h", 10.0 * DEG / 3600.0),
        ("random_walk", "2 deg/h/sqrt(h)", 2.0 * DEG / 3600.0 / 60.0),
        ("scale_factor_ppm", "0.5 %", 5000.0),
        ("scale_factor_ppm", "300 ppm", 300.0),
        ("temp_scale_ppm_per_k", "0.02 %/K", 200.0),
        ("misalignment_sigma_deg", "1 mrad", 1e-3 / DEG),
        ("cross_axis_sigma", "2 %", 0.02),
        ("latency_s", "5 ms", 0.005),
    ],
)
def test_gyro_value_strings(field: str, value: str, si: float) -> None:
    m = imu_model_from_config({"preset": "ideal", "gyro": {field: value}})
    got = getattr(m.gyro, field)
    assert (got[0] if isinstance(got, tuple) else got) == pytest.approx(si, rel=1e-12)


@pytest.mark.parametrize(
    ("key", "value", "field", "si"),
    [
        ("noise_density_ug_sqrt_hz", 400.0, "noise_density", 400e-6 * G0),
        ("noise_density_m_s2_sqrt_hz", 0.004, "noise_density", 0.004),
        ("noise_density_m_s_sqrt_h", 0.06, "noise_density", 0.06 / 60.0),  # VRW m/s/sqrt(h)
        ("turn_on_bias_sigma_mg", 3.0, "turn_on_bias_sigma", 3e-3 * G0),
        ("bias_instability_ug", 50.0, "bias_instability", 50e-6 * G0),
        ("scale_factor_pct", 1.0, "scale_factor_ppm", 1e4),
        ("range_g", 2.0, "range", 2.0 * G0),
    ],
)
def test_accel_unit_in_key(key: str, value: float, field: str, si: float) -> None:
    m = imu_model_from_config({"preset": "ideal", "accel": {key: [value, value, value]}})
    assert getattr(m.accel, field) == pytest.approx((si,) * 3, rel=1e-12)


def test_mixed_units_per_axis_and_top_level() -> None:
    m = imu_model_from_config(
        {
            "preset": "ideal",
            "output_rate_hz": "0.1 kHz",
            "gyro": {"noise_density": ["1 deg/sqrt(h)", 1e-4, "0"]},
        }
    )
    assert m.output_rate_hz == 100.0
    assert m.gyro.noise_density == pytest.approx((DEG / 60.0, 1e-4, 0.0))


def test_plain_numbers_stay_si() -> None:
    a = imu_model_from_config({"preset": "ideal", "gyro": {"noise_density": 1e-3}})
    b = imu_model_from_config({"preset": "ideal", "gyro": {"noise_density": "1e-3 rad/s/sqrt(Hz)"}})
    assert a == b


@pytest.mark.parametrize(
    ("table", "key", "words"),
    [
        ({"gyro": {"noise_density": "0.005 deg/h"}}, "imu.gyro.noise_density", "does not fit"),
        ({"accel": {"noise_density": "1 deg/s/sqrt(Hz)"}}, "imu.accel.noise_density", "does not fit"),
        ({"gyro": {"bias_instability": "3 parsecs"}}, "imu.gyro.bias_instability", "unknown unit"),
        ({"gyro": {"noise_density_furlong": 1.0}}, "imu.gyro.noise_density_furlong", "unknown unit"),
        ({"gyro": {"noise_density_deg_h": 1.0}}, "imu.gyro.noise_density_deg_h", "does not fit"),
        ({"gyro": {"noise_density": 1e-3, "noise_density_deg_s_sqrt_hz": 1.0}}, "noise_density", "twice"),
        ({"gyro": {"noise_density_deg_s_sqrt_hz": "1 deg/s/sqrt(Hz)"}}, "imu.gyro.noise_density", "both"),
        ({"gyro": {"filter_order": "2 Hz"}}, "imu.gyro.filter_order", "integer"),
        ({"gyro": {"noise_density": "fast"}}, "imu.gyro.noise_density", "number"),
    ],
)
def test_bad_units_name_the_key(table: dict, key: str, words: str) -> None:
    with pytest.raises(ConfigError) as exc:
        imu_model_from_config({"preset": "ideal", **table})
    assert key in exc.value.key and words in str(exc.value)


def test_parse_unit_dimensions_against_hand_values() -> None:
    f, d = parse_unit("deg/sqrt(h)")
    f2, d2 = parse_unit("rad/s/sqrt(Hz)")
    assert d == d2 and f == pytest.approx(DEG / 60.0)
    assert parse_unit("m/s2")[1] == parse_unit("m/s^2")[1] == parse_unit("g")[1]
    assert parse_unit("µg/√Hz")[0] == pytest.approx(1e-6 * G0)


def test_overrides_are_labelled() -> None:
    m = imu_model_from_config({"preset": "ideal", "gyro": {"noise_density": "0.005 deg/s/sqrt(Hz)"}})
    assert m.name == "ideal+overrides(gyro.noise_density)"
    assert imu_model_from_config({"preset": "ideal", "output_rate_hz": 20}).name == "ideal"  # same value
    assert (
        imu_model_from_config({"preset": "ideal", "name": "mine", "gyro": {"noise_density": 1.0}}).name
        == "mine"
    )


def test_describe_si_lists_every_term() -> None:
    m = get_preset("mpu-6050")
    lines = describe_si(m)
    keys = {line.split(" = ")[0] for line in lines}
    assert {"gyro.noise_density", "accel.random_walk", "gyro.g_sensitivity", "output_rate_hz"} <= keys
    assert len(lines) == 6 + 2 * 19
    assert f"gyro.noise_density = {0.005 * DEG:.4g} rad/s/sqrt(Hz)" in lines


def test_info_presets_prints_every_term(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", "--presets"]) == 0
    out = capsys.readouterr().out
    for name in PRESETS:
        assert f"{name}:" in out
    assert out.count("gyro.noise_density =") == len(PRESETS)
    assert "accel.turn_on_bias_sigma" in out and "m/s^2" in out


def test_simulate_reports_the_override_label(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text(
        '[experiment]\nname = "s"\nduration_s = 1.0\n[imu]\npreset = "ideal"\n'
        '[imu.gyro]\nnoise_density = "0.005 deg/s/sqrt(Hz)"\n[motion.main]\nprofile = "static"\n'
    )
    assert main(["simulate", str(cfg), "--out", str(tmp_path / "s.mcap")]) == 0
    assert "imu=ideal+overrides(gyro.noise_density)" in capsys.readouterr().out
    bad = tmp_path / "b.toml"
    bad.write_text(cfg.read_text().replace("deg/s/sqrt(Hz)", "deg/h"))
    assert main(["simulate", str(bad), "--out", str(tmp_path / "b.mcap")]) == 2
    assert not (tmp_path / "b.mcap").exists()


def test_report_echoes_the_terms_in_si() -> None:
    import json

    from testbench.evaluation.report_tables import run_section
    from testbench.simulation.imu_config import imu_si_summary

    table = {
        "imu": {"preset": "ideal", "gyro": {"noise_density": "0.005 deg/s/sqrt(Hz)", "bias_mean_deg_h": 36}}
    }
    line = imu_si_summary(json.dumps(table))
    assert line is not None
    assert f"gyro.noise_density = {0.005 * DEG:.4g} rad/s/sqrt(Hz)" in line
    assert f"gyro.bias_mean = {36 * DEG / 3600:.4g} rad/s" in line and "accel.noise_density" not in line
    assert imu_si_summary(None) is None and imu_si_summary("{not json") is None
    text = "\n".join(run_section("static", {"run": {"imu_preset": "ideal+overrides", "imu_si": line}}))
    assert "IMU terms (SI)" in text and "rad/s/sqrt(Hz)" in text
