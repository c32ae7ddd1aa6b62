"""Kalibr imu.yaml interop (testbench/simulation/kalibr.py): reader, writer, mapping to the IMU model,
round trips."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from testbench.simulation.imu_config import imu_model_from_config
from testbench.simulation.imu_model import ImuModel, SensorModel, simulate_imu
from testbench.simulation.imu_presets import PRESETS, get_preset
from testbench.simulation.kalibr import (
    KalibrFormatError,
    KalibrImu,
    export_kalibr,
    format_kalibr_yaml,
    imu_model_from_kalibr,
    imu_model_to_kalibr_yaml,
    kalibr_from_imu_model,
    kalibr_imu_table,
    load_kalibr,
    parse_kalibr_yaml,
    read_kalibr_yaml,
    yaml_float,
)

pytestmark = pytest.mark.numeric

SAMPLE = Path(__file__).parent / "data" / "kalibr_imu.yaml"  # ethz-asl/kalibr working_directory/imu.yaml
ADIS16448 = """\
accelerometer_noise_density: 0.006   # m/s^2/sqrt(Hz)
accelerometer_random_walk:   0.0002  # m/s^3/sqrt(Hz)
gyroscope_noise_density:     0.0004  # rad/s/sqrt(Hz)
gyroscope_random_walk:       4.0e-06 # rad/s^2/sqrt(Hz)
update_rate:                 200.0   # Hz
rostopic:                    /imu0
"""  # the ADIS16448 example of Kalibr's documentation (imu.yaml reference page)


def _without_warnings(text: str) -> str:
    return "".join(line for line in text.splitlines(keepends=True) if not line.startswith("# WARNING"))


def test_real_world_sample_gives_the_right_numbers() -> None:
    k = read_kalibr_yaml(SAMPLE)
    assert k.accelerometer_noise_density == 1.86e-03
    assert k.accelerometer_random_walk == 4.33e-04
    assert k.gyroscope_noise_density == 1.87e-04
    assert k.gyroscope_random_walk == 2.66e-05
    assert k.update_rate == 500.0
    assert k.rostopic == "/imu0"
    m = load_kalibr(SAMPLE)
    assert m.name == "kalibr-kalibr_imu"
    assert m.output_rate_hz == 500.0
    assert m.gyro.noise_density == (1.87e-04,) * 3
    assert m.gyro.random_walk == (2.66e-05,) * 3
    assert m.accel.noise_density == (1.86e-03,) * 3
    assert m.accel.random_walk == (4.33e-04,) * 3
    # every other term is zero / off
    for s in (m.gyro, m.accel):
        assert s == SensorModel(noise_density=s.noise_density, random_walk=s.random_walk)
    assert not m.earth_rate
    d = parse_kalibr_yaml(ADIS16448)
    assert (d.gyroscope_noise_density, d.gyroscope_random_walk, d.update_rate) == (4e-4, 4e-6, 200.0)
    assert (d.accelerometer_noise_density, d.accelerometer_random_walk) == (6e-3, 2e-4)


def test_units_mapping_matches_kalibr_discretisation() -> None:
    """Kalibr: sigma_d = sigma / sqrt(dt) for the noise, sigma_b sqrt(dt) per step for the bias walk.
    The loaded model must produce exactly those per-sample statistics."""
    k = parse_kalibr_yaml(ADIS16448)
    m = imu_model_from_kalibr(k)
    n = 200 * 600
    zeros = np.zeros((n, 3))
    out = simulate_imu(m, zeros, zeros, 200.0, np.random.default_rng(3))
    dt = 1.0 / k.update_rate
    white = out.gyro - out.gyro_bias
    np.testing.assert_allclose(white.std(axis=0), k.gyroscope_noise_density / math.sqrt(dt), rtol=0.02)
    steps = np.diff(out.gyro_bias, axis=0)
    np.testing.assert_allclose(steps.std(axis=0), k.gyroscope_random_walk * math.sqrt(dt), rtol=0.02)
    steps = np.diff(out.accel_bias, axis=0)
    np.testing.assert_allclose(steps.std(axis=0), k.accelerometer_random_walk * math.sqrt(dt), rtol=0.02)


@pytest.mark.parametrize("name", PRESETS)
@pytest.mark.parametrize("reduce", ["max", "rms"])
def test_export_load_export_round_trip(name: str, reduce: str) -> None:
    model = get_preset(name)
    text = imu_model_to_kalibr_yaml(model, reduce=reduce)
    # text level: our reader and writer are inverses on everything we write
    assert format_kalibr_yaml(parse_kalibr_yaml(text)) == text

    # model level: the reloaded model re-exports the same file, minus the warnings about what it lost
    def export_of_loaded(t: str) -> str:
        return imu_model_to_kalibr_yaml(imu_model_from_kalibr(parse_kalibr_yaml(t), name), reduce=reduce)

    again = export_of_loaded(text)
    assert _without_warnings(again) == _without_warnings(text)
    kept = set(again.splitlines())
    assert again.splitlines() == [line for line in text.splitlines() if line in kept]  # only lines removed
    assert export_of_loaded(again) == again  # fixed point after one pass
    if "WARNING" not in text:
        assert again == text


def test_lossless_round_trip_is_identical(tmp_path: Path) -> None:
    m = load_kalibr(SAMPLE, name="s")
    p = export_kalibr(m, tmp_path / "imu.yaml")
    text = p.read_text()
    assert "WARNING" not in text
    m2 = load_kalibr(p, name="s")
    assert m2 == m
    assert export_kalibr(m2, tmp_path / "imu2.yaml").read_text() == text
    assert sorted(x.name for x in tmp_path.iterdir()) == ["imu.yaml", "imu2.yaml"]  # no temp files left


def test_export_reduction_and_warnings() -> None:
    m = get_preset("paper-3dm-e10a-white")  # the paper preset before its output chain (issue 10)
    nd = m.gyro.noise_density
    k_max = kalibr_from_imu_model(m)
    k_rms = kalibr_from_imu_model(m, reduce="rms")
    assert k_max.gyroscope_noise_density == max(nd)
    assert k_rms.gyroscope_noise_density == pytest.approx(math.sqrt(sum(x * x for x in nd) / 3), rel=1e-15)
    assert k_max.update_rate == 20.0
    text = format_kalibr_yaml(k_max)
    assert "max over x, y, z" in text
    assert "# WARNING: gyro noise_density differs between axes" in text
    assert "# WARNING: gyro terms dropped (not in Kalibr's model): bias_instability, bandwidth_hz." in text
    assert "accel terms dropped (not in Kalibr's model): bias_instability, turn_on_bias_sigma" in text
    assert "Kalibr rejects values <= 0" in text  # random walk 0 in this preset
    chain = format_kalibr_yaml(kalibr_from_imu_model(get_preset("paper-3dm-e10a")))
    dropped = "bias_instability, turn_on_bias_sigma, bandwidth_hz, internal_rate_hz"
    assert (
        f"# WARNING: gyro terms dropped (not in Kalibr's model): {dropped}, misalignment_sigma_deg, " in chain
    )
    assert f"# WARNING: accel terms dropped (not in Kalibr's model): {dropped}." in chain
    # equal axes, nothing dropped: no warnings
    clean = ImuModel(
        name="c",
        gyro=SensorModel(noise_density=1e-4, random_walk=1e-6),
        accel=SensorModel(noise_density=1e-3, random_walk=1e-5),
    )
    assert "WARNING" not in imu_model_to_kalibr_yaml(clean)
    with pytest.raises(ValueError):
        kalibr_from_imu_model(clean, reduce="mean")  # type: ignore[arg-type]


def test_written_floats_are_yaml11_floats() -> None:
    """PyYAML (Kalibr) reads '1e-05' as a string: the writer must always emit a mantissa dot."""
    assert yaml_float(1e-5) == "1.0e-05"
    assert yaml_float(2.66e-05) == "2.66e-05"
    assert yaml_float(1e16) == "1.0e+16"
    assert yaml_float(500.0) == "500.0"
    assert yaml_float(0.1 + 0.2) == "0.30000000000000004"  # exact
    yaml11_float = r"^[-+]?([0-9][0-9_]*)?\.[0-9.]*([eE][-+][0-9]+)?$"  # YAML 1.1 float regex (PyYAML)
    import re

    for x in (1e-5, 3e-300, 0.0014709974999999999, 20.0, 1.5e22, 0.0):
        assert re.match(yaml11_float, yaml_float(x)), yaml_float(x)
        assert float(yaml_float(x)) == x


def test_config_table_equivalent() -> None:
    k = read_kalibr_yaml(SAMPLE)
    assert imu_model_from_config(kalibr_imu_table(k, "x")) == imu_model_from_kalibr(k, "x")


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (ADIS16448.replace("update_rate:                 200.0   # Hz\n", ""), "missing key"),
        (ADIS16448 + "update_rate: 100.0\n", "duplicate key"),
        (ADIS16448.replace("0.0004 ", "-0.0004"), ">= 0"),
        (ADIS16448.replace("0.0004 ", "abc    "), "expected a number"),
        (ADIS16448.replace("0.0004 ", ".nan   "), "expected a number"),
        (ADIS16448.replace("200.0", "0.0  "), "update_rate: must be > 0"),
        ("imu0:\n  " + ADIS16448.replace("\n", "\n  "), "nested"),
        (ADIS16448.replace("/imu0", "[a, b]"), "flat scalars only"),
    ],
)
def test_bad_files_raise(text: str, match: str) -> None:
    with pytest.raises(KalibrFormatError, match=match):
        parse_kalibr_yaml(text)


def test_reader_subset_details() -> None:
    text = "---\n" + ADIS16448.replace("/imu0", "'/my imu # 1'") + "extra_key: 3  # ignored\n"
    k = parse_kalibr_yaml(text)
    assert k.rostopic == "/my imu # 1"
    assert k.extra == {"extra_key": "3"}
    assert parse_kalibr_yaml(format_kalibr_yaml(k)).rostopic == "/my imu # 1"  # quoted on output
    assert parse_kalibr_yaml(ADIS16448.replace("4.0e-06", "4e-6")).gyroscope_random_walk == 4e-6
    with pytest.raises(KalibrFormatError):
        KalibrImu(1.0, 1.0, 1.0, 1.0, update_rate=float("inf"))


def test_flow_style_and_other_valid_yaml() -> None:
    """Issue 12: valid YAML that the old hand-written reader refused (PyYAML reads it now)."""
    ref = parse_kalibr_yaml(ADIS16448)
    flow = (
        "{accelerometer_noise_density: 0.0018, accelerometer_random_walk: 0.0004, "
        "gyroscope_noise_density: 0.00018, gyroscope_random_walk: 4.0e-06, rostopic: /imu0, "
        "update_rate: 200.0}"
    )
    k = parse_kalibr_yaml(flow)
    assert (k.gyroscope_noise_density, k.accelerometer_random_walk, k.update_rate) == (0.00018, 0.0004, 200.0)
    indented_comment = ADIS16448.replace("rostopic:", "  # an indented comment\nrostopic:")
    assert parse_kalibr_yaml(indented_comment) == ref
    anchors = "rate: &r 200.0\n" + ADIS16448.replace("update_rate:                 200.0", "update_rate: *r")
    assert parse_kalibr_yaml(anchors).update_rate == 200.0


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("{a: 1", "not valid YAML"),
        ("- 1\n- 2\n", "expected a mapping"),
        ("{gyroscope_noise_density: 1.0, gyroscope_noise_density: 2.0}", "duplicate key"),
    ],
)
def test_invalid_yaml_is_one_line(text: str, match: str) -> None:
    with pytest.raises(KalibrFormatError, match=match) as exc:
        parse_kalibr_yaml(text)
    assert "\n" not in str(exc.value)
