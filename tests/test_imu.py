"""Tests of the IMU error model (testbench/simulation/imu_model.py, design.md section 5).

Each check compares against an independent computation: explicit per-element arithmetic, scipy's
own filter response, allantools' overlapping Allan deviation, or the closed-form Allan variance.
"""

from __future__ import annotations

import math

import allantools
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal
from scipy.integrate import quad
from tolerances import rel_tol_for

from testbench.core.errors import ConfigError
from testbench.simulation.imu_config import imu_model_from_config
from testbench.simulation.imu_model import (
    BIAS_INSTABILITY_FLOOR,
    EARTH_RATE,
    ImuModel,
    ImuOutput,
    ImuSimulator,
    SensorModel,
    gauss_markov_terms,
    imu_sample_index,
    simulate_imu,
)
from testbench.simulation.imu_presets import PAPER_TABLE2_RAW_RMSE, PRESETS, get_preset

pytestmark = pytest.mark.numeric

G0 = 9.80665
DEG = math.pi / 180.0


def _rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


def _static(m: int) -> tuple[np.ndarray, np.ndarray]:
    return np.zeros((m, 3)), np.tile([0.0, 0.0, G0], (m, 1))


def _oadev(x: np.ndarray, rate: float, taus: list[float]) -> np.ndarray:
    """allantools overlapping ADEV at ``taus`` (each a whole number of samples here)."""
    t, ad, _, _ = allantools.oadev(x, rate=rate, data_type="freq", taus=np.asarray(taus, dtype=float))
    np.testing.assert_allclose(t, taus)
    return ad


def _gm_avar(x: np.ndarray) -> np.ndarray:
    """Closed-form Allan variance of a unit-variance first-order Gauss-Markov process, tau/T = x."""
    x = np.asarray(x, dtype=float)
    xs = np.maximum(x, 1e-3)
    exact = 2.0 / xs * (1.0 - (3.0 - 4.0 * np.exp(-xs) + np.exp(-2.0 * xs)) / (2.0 * xs))
    series = 2.0 * x / 3.0 - x**2 / 2.0 + 7.0 * x**3 / 30.0  # small x: avoids the cancellation
    return np.where(x < 1e-3, series, exact)


# --------------------------------------------------------------------------------------------------
# Sampling, ideal preset, determinism, chunking
# --------------------------------------------------------------------------------------------------


def test_sample_index_and_rate_check() -> None:
    np.testing.assert_array_equal(imu_sample_index(1001, 1000.0, 20.0), np.arange(0, 1001, 50))
    assert imu_sample_index(0, 1000.0, 20.0).size == 0
    with pytest.raises(ConfigError) as e:
        imu_sample_index(100, 1000.0, 30.0)
    assert e.value.key == "imu.output_rate_hz" and "does not divide" in e.value.problem
    with pytest.raises(ConfigError) as e:
        ImuSimulator(ImuModel(output_rate_hz=300.0), 1000.0, _rng())
    assert e.value.key == "imu.output_rate_hz"
    with pytest.raises(ConfigError):
        ImuSimulator(ImuModel(output_rate_hz=2000.0), 1000.0, _rng())


def test_ideal_is_truth_bit_for_bit() -> None:
    r = _rng(7)
    m = 10_007
    gyro = r.standard_normal((m, 3)) * 3.0
    accel = r.standard_normal((m, 3)) * 20.0
    gyro[5 * 50] = [-0.0, np.nextafter(0.0, 1.0), 1e300]  # signed zero, subnormal, huge survive
    out = simulate_imu(get_preset("ideal"), gyro, accel, 1000.0, _rng(1))
    idx = np.arange(0, m, 50)
    np.testing.assert_array_equal(out.sample_index, idx)
    assert out.gyro.tobytes() == gyro[idx].tobytes()
    assert out.accel.tobytes() == accel[idx].tobytes()
    np.testing.assert_array_equal(out.time, idx / 1000.0)
    assert not out.gyro_bias.any() and not out.accel_bias.any()


@pytest.mark.parametrize("preset", ["paper-3dm-e10a", "paper-3dm-e10a-white", "mpu-6050"])
def test_same_seed_same_output(preset: str) -> None:
    gyro, accel = _static(20_000)
    a = simulate_imu(get_preset(preset), gyro, accel, 1000.0, _rng(42))
    b = simulate_imu(get_preset(preset), gyro, accel, 1000.0, _rng(42))
    c = simulate_imu(get_preset(preset), gyro, accel, 1000.0, _rng(43))
    assert a.gyro.tobytes() == b.gyro.tobytes() and a.accel.tobytes() == b.accel.tobytes()
    assert not np.array_equal(a.gyro, c.gyro) and not np.array_equal(a.accel, c.accel)


def _busy_model() -> ImuModel:
    """Every term on, incl. filter, latency not a multiple of D, temperature ramp, Earth rate."""
    base = get_preset("mpu-6050")
    gyro = SensorModel(**{**base.gyro.__dict__, "latency_s": 0.013, "random_walk": (1e-4, 2e-4, 3e-4)})
    accel = SensorModel(**{**base.accel.__dict__, "latency_s": 0.05, "random_walk": 1e-3, "range": None})
    return ImuModel(
        name="busy",
        gyro=gyro,
        accel=accel,
        earth_rate=True,
        temperature_c=20.0,
        temperature_rate_c_per_s=0.01,
    )


def _moving(m: int, rate: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from filters.conventions import euler_to_quat, gravity_specific_force

    t = np.arange(m) / rate
    roll = 20 * DEG * np.sin(2 * np.pi * 0.1 * t)
    euler = np.stack([roll, 0.3 * roll, 0.1 * t * DEG], axis=1)
    q = euler_to_quat(euler)
    gyro = np.stack([np.cos(t), np.sin(0.7 * t), 0.01 * t], axis=1)
    return gyro, gravity_specific_force(q) + 0.1 * np.sin(3 * t)[:, None], q


def test_chunked_equals_one_shot_bit_for_bit() -> None:
    model = _busy_model()
    m = 23_456
    gyro, accel, q = _moving(m, 1000.0)
    one = simulate_imu(model, gyro, accel, 1000.0, _rng(5), quaternion=q)
    sim = ImuSimulator(model, 1000.0, _rng(5))
    cuts = [0, 1237, 1238, 1238, 6000, 6049, 17_777, m]
    parts = [sim.process(gyro[a:b], accel[a:b], q[a:b]) for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
    joined = ImuOutput.concatenate(parts)
    for name in ("gyro", "accel", "sample_index", "time", "gyro_bias", "accel_bias"):
        assert getattr(joined, name).tobytes() == getattr(one, name).tobytes(), name
    assert len(one) == len(imu_sample_index(m, 1000.0, 20.0))


@settings(max_examples=25, deadline=None)
@given(cuts=st.lists(st.integers(min_value=0, max_value=3000), max_size=6), seed=st.integers(0, 2**32 - 1))
def test_chunking_property(cuts: list[int], seed: int) -> None:
    """Any split of the physics samples (empty chunks included) gives the one-shot output."""
    model = _busy_model()
    m = 3000
    gyro, accel, q = _moving(m, 1000.0)
    one = simulate_imu(model, gyro, accel, 1000.0, _rng(seed), quaternion=q)
    sim = ImuSimulator(model, 1000.0, _rng(seed))
    edges = [0, *sorted(cuts), m]
    parts = [sim.process(gyro[a:b], accel[a:b], q[a:b]) for a, b in zip(edges[:-1], edges[1:], strict=True)]
    joined = ImuOutput.concatenate(parts)
    assert joined.gyro.tobytes() == one.gyro.tobytes()
    assert joined.accel.tobytes() == one.accel.tobytes()
    np.testing.assert_array_equal(joined.sample_index, one.sample_index)


def test_terms_have_independent_streams() -> None:
    """Switching the white noise on does not change the bias-instability or turn-on realisation."""
    gyro, accel = _static(50_000)
    a = SensorModel(bias_instability=1e-4, turn_on_bias_sigma=1e-3)
    b = SensorModel(bias_instability=1e-4, turn_on_bias_sigma=1e-3, noise_density=1e-3)
    oa = simulate_imu(ImuModel(gyro=a, accel=a), gyro, accel, 1000.0, _rng(3))
    ob = simulate_imu(ImuModel(gyro=b, accel=b), gyro, accel, 1000.0, _rng(3))
    assert oa.gyro_bias.tobytes() == ob.gyro_bias.tobytes()
    assert oa.accel_bias.tobytes() == ob.accel_bias.tobytes()
    assert not np.array_equal(oa.gyro, ob.gyro)


def test_turn_on_bias_drawn_once_with_its_sigma() -> None:
    sig = np.array([1e-3, 2e-3, 5e-3])
    model = ImuModel(gyro=SensorModel(turn_on_bias_sigma=sig), accel=SensorModel(bias_mean=(0.1, -0.2, 0.3)))
    gyro, accel = _static(2000)
    out = simulate_imu(model, gyro, accel, 1000.0, _rng(0))
    assert np.all(out.gyro_bias == out.gyro_bias[0])  # constant over the run
    np.testing.assert_array_equal(out.gyro, out.gyro_bias)
    # draw order: the first 3 normals of the generator are the gyro turn-on bias
    np.testing.assert_array_equal(out.gyro_bias[0], sig * _rng(0).standard_normal(3))
    np.testing.assert_allclose(out.accel - accel[::50], np.tile([0.1, -0.2, 0.3], (len(out), 1)), atol=1e-15)
    draws = np.array([ImuSimulator(model, 1000.0, _rng(s)).gyro.const_bias for s in range(4000)])
    np.testing.assert_allclose(draws.std(axis=0), sig, rtol=0.05)


# --------------------------------------------------------------------------------------------------
# Deterministic terms
# --------------------------------------------------------------------------------------------------


def test_scale_factor_and_cross_axis_as_i_plus_s_plus_m() -> None:
    ppm = (1000.0, -2000.0, 3000.0)
    cross = ((0.0, 0.01, -0.02), (0.03, 0.0, 0.04), (-0.05, 0.06, 0.0))
    sensor = SensorModel(scale_factor_ppm=ppm, cross_axis=cross)
    x = np.array([0.3, -0.7, 1.1])
    gyro = np.tile(x, (1000, 1))
    out = simulate_imu(ImuModel(gyro=sensor, accel=sensor), gyro, gyro.copy(), 1000.0, _rng())
    # y_i = (1 + s_i) x_i + sum_{j != i} M_ij x_j, written out element by element
    expected = [
        (1 + ppm[i] * 1e-6) * x[i] + sum(cross[i][j] * x[j] for j in range(3) if j != i) for i in range(3)
    ]
    np.testing.assert_allclose(out.gyro, np.tile(expected, (len(out), 1)), rtol=0, atol=1e-15)
    np.testing.assert_allclose(out.accel, out.gyro, rtol=0, atol=0)
    # one input axis: column j of (I+S+M) appears in the output (row = output axis)
    e_y = np.tile([0.0, 1.0, 0.0], (100, 1))
    out = simulate_imu(ImuModel(gyro=sensor, accel=sensor), e_y, e_y, 1000.0, _rng())
    np.testing.assert_allclose(out.gyro[0], [0.01, 1 - 0.002, 0.06], atol=1e-15)


def test_g_sensitivity_sign_and_axes() -> None:
    gs = ((0.0, 0.0, 1e-4), (0.0, 0.0, -2e-4), (3e-5, 0.0, 0.0))
    model = ImuModel(gyro=SensorModel(g_sensitivity=gs))
    gyro, accel = _static(500)
    out = simulate_imu(model, gyro, accel, 1000.0, _rng())
    np.testing.assert_allclose(out.gyro[0], [1e-4 * G0, -2e-4 * G0, 0.0], atol=1e-18)
    accel_x = np.tile([2.0, 0.0, 0.0], (500, 1))  # specific force along +x -> G[:, 0]
    out = simulate_imu(model, gyro, accel_x, 1000.0, _rng())
    np.testing.assert_allclose(out.gyro[0], [0.0, 0.0, 6e-5], atol=1e-18)
    with pytest.raises(ConfigError) as e:
        ImuModel(accel=SensorModel(g_sensitivity=gs))
    assert e.value.key == "accel.g_sensitivity"


def test_saturation_and_quantisation_exact() -> None:
    rng_ = np.array([1.0, 2.0, 0.5])
    lsb = np.array([0.01, 0.003, 1.0 / 1024])
    sensor = SensorModel(range=rng_, resolution=lsb)
    x = np.linspace(-3.0, 3.0, 6000)[:, None] * np.array([1.0, 1.3, -0.7])
    out = simulate_imu(ImuModel(gyro=sensor, accel=sensor), x, x, 1000.0, _rng())
    xs = x[::50]
    expected = np.empty_like(xs)
    for k in range(xs.shape[0]):
        for i in range(3):
            v = min(max(xs[k, i], -rng_[i]), rng_[i])
            expected[k, i] = round(v / lsb[i]) * lsb[i]
    np.testing.assert_array_equal(out.gyro, expected)
    assert np.all(np.abs(out.gyro.max(axis=0) - rng_) <= lsb / 2 + 1e-15)


def test_temperature_linear_bias_and_scale() -> None:
    sensor = SensorModel(temp_bias_coeff=(1e-3, -2e-3, 0.0), temp_scale_ppm_per_k=(0.0, 0.0, 100.0))
    model = ImuModel(gyro=sensor, accel=SensorModel(), temperature_c=20.0, temperature_rate_c_per_s=0.5)
    m = 4000
    gyro = np.tile([1.0, 1.0, 2.0], (m, 1))
    out = simulate_imu(model, gyro, np.zeros((m, 3)), 1000.0, _rng())
    dtemp = 20.0 + 0.5 * out.time - 25.0
    np.testing.assert_allclose(out.gyro[:, 0], 1.0 + 1e-3 * dtemp, atol=1e-15)
    np.testing.assert_allclose(out.gyro[:, 1], 1.0 - 2e-3 * dtemp, atol=1e-15)
    np.testing.assert_allclose(out.gyro[:, 2], 2.0 * (1 + 100e-6 * dtemp), atol=1e-15)
    temp = np.full(m, 35.0)  # an explicit temperature array overrides the profile
    out = simulate_imu(model, gyro, np.zeros((m, 3)), 1000.0, _rng(), temperature=temp)
    np.testing.assert_allclose(out.gyro[:, 0], 1.0 + 1e-2, atol=1e-15)


@pytest.mark.parametrize("lat_deg", [36.06, -45.0, 0.0])
def test_earth_rate_level_heading_zero(lat_deg: float) -> None:
    model = ImuModel(earth_rate=True, latitude_deg=lat_deg)
    gyro, accel = _static(200)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (200, 1))
    out = simulate_imu(model, gyro, accel, 1000.0, _rng(), quaternion=q)
    lat = lat_deg * DEG
    np.testing.assert_allclose(
        out.gyro, np.tile([0.0, EARTH_RATE * math.cos(lat), EARTH_RATE * math.sin(lat)], (4, 1)), atol=1e-20
    )
    # heading +90 deg (CCW): body x points North, body y points West
    qz = np.tile([math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)], (200, 1))
    out = simulate_imu(model, gyro, accel, 1000.0, _rng(), quaternion=qz)
    np.testing.assert_allclose(
        out.gyro[0], [EARTH_RATE * math.cos(lat), 0.0, EARTH_RATE * math.sin(lat)], atol=1e-18
    )
    with pytest.raises(ValueError, match="quaternion"):
        simulate_imu(model, gyro, accel, 1000.0, _rng())


# --------------------------------------------------------------------------------------------------
# Signal chain: anti-alias filter and latency
# --------------------------------------------------------------------------------------------------


def test_anti_alias_passes_1hz_with_designed_gain_and_phase() -> None:
    fs, bw, order = 1000.0, 8.0, 2
    sensor = SensorModel(bandwidth_hz=bw, filter_order=order)
    m = 10_000
    t = np.arange(m) / fs
    x = np.sin(2 * np.pi * 1.0 * t)[:, None] * np.ones(3)
    out = simulate_imu(ImuModel(gyro=sensor, accel=sensor), x, x, fs, _rng())
    sos = signal.butter(order, bw, fs=fs, output="sos")
    _, h = signal.sosfreqz(sos, worN=[1.0], fs=fs)
    expected = abs(h[0]) * np.sin(2 * np.pi * out.time + np.angle(h[0]))
    steady = out.time > 2.0
    np.testing.assert_allclose(out.gyro[steady, 0], expected[steady], atol=1e-9)
    assert 0.9 < abs(h[0]) < 1.01 and np.angle(h[0]) < -0.1  # a real, causal lag


def test_anti_alias_no_start_transient_and_400hz_attenuated() -> None:
    fs = 1000.0
    sensor = SensorModel(bandwidth_hz=8.0)
    const = np.tile([0.5, -2.0, 9.8], (2000, 1))
    out = simulate_imu(ImuModel(gyro=sensor, accel=sensor), const, const, fs, _rng())
    np.testing.assert_allclose(out.gyro, const[::50], rtol=1e-12)
    # 400 Hz sampled at 20 Hz aliases to DC: unfiltered, every sample would read the amplitude
    t = np.arange(20_000) / fs
    tone = np.cos(2 * np.pi * 400.0 * t)[:, None] * np.ones(3)
    raw = simulate_imu(ImuModel(), tone, tone, fs, _rng())
    np.testing.assert_allclose(raw.gyro, 1.0)
    filt = simulate_imu(ImuModel(gyro=sensor, accel=sensor), tone, tone, fs, _rng())
    _, h = signal.sosfreqz(signal.butter(2, 8.0, fs=fs, output="sos"), worN=[400.0], fs=fs)
    assert np.abs(filt.gyro[20:]).max() < 1.5 * abs(h[0]) < 1e-3


def test_bandwidth_above_physics_nyquist_rejected() -> None:
    with pytest.raises(ConfigError) as e:
        ImuSimulator(ImuModel(gyro=SensorModel(bandwidth_hz=600.0)), 1000.0, _rng())
    assert e.value.key == "imu.gyro.bandwidth_hz"


@pytest.mark.parametrize("latency_s", [0.1, 0.013])
def test_latency_shifts_by_configured_samples(latency_s: float) -> None:
    fs = 1000.0
    r = _rng(2)
    x = np.cumsum(r.standard_normal((5000, 3)), axis=0)
    lag = round(latency_s * fs)
    out = simulate_imu(ImuModel(gyro=SensorModel(latency_s=latency_s)), x, x, fs, _rng())
    src = np.maximum(out.sample_index - lag, 0)  # held at the first sample before the start
    np.testing.assert_array_equal(out.gyro, x[src])
    np.testing.assert_array_equal(out.accel, x[::50])
    # with the filter: delayed copy of the filtered physics-rate signal
    sensor = SensorModel(latency_s=latency_s, bandwidth_hz=5.0)
    out = simulate_imu(ImuModel(gyro=sensor), x, x, fs, _rng())
    sos = signal.butter(2, 5.0, fs=fs, output="sos")
    filt, _ = signal.sosfilt(sos, x, axis=0, zi=signal.sosfilt_zi(sos)[:, :, None] * x[0][None, None, :])
    np.testing.assert_allclose(out.gyro, filt[src], rtol=0, atol=1e-12)


# --------------------------------------------------------------------------------------------------
# Stochastic terms against allantools / closed forms
# --------------------------------------------------------------------------------------------------


def test_gauss_markov_weight_derivation() -> None:
    """int_0^inf g(x) dx/x = 2 ln 2, so equal per-decade variances B^2 ln10/pi give 0.664 B."""
    integral = quad(lambda v: float(_gm_avar(np.exp(v))), -40, 40, limit=400)[0]
    assert integral == pytest.approx(2 * math.log(2), rel=1e-6)
    assert pytest.approx(0.664, abs=5e-4) == BIAS_INSTABILITY_FLOOR
    taus, sig = gauss_markov_terms([1.0, 2.0, 3.0], (1.0, 1000.0))
    np.testing.assert_allclose(taus, [1.0, 10.0, 100.0, 1000.0])
    np.testing.assert_allclose(sig[:, 0], math.sqrt(math.log(10) / math.pi))
    # the closed-form ADEV of the sum is flat to 8 % over [3 tau_min, tau_max], 2 % inside
    tau = np.logspace(math.log10(3.0), 3.0, 60)
    adev = np.sqrt(sum(s**2 * _gm_avar(tau / T) for T, s in zip(taus, sig[:, 0], strict=True)))
    assert np.all(np.abs(adev / BIAS_INSTABILITY_FLOOR - 1) < 0.08)
    inner = (tau >= 10.0) & (tau <= 300.0)
    assert np.all(np.abs(adev[inner] / BIAS_INSTABILITY_FLOOR - 1) < 0.025)


def test_white_noise_sigma_and_adev_at_1s() -> None:
    n_d = np.array([1e-3, 3e-3, 2e-4])
    sensor = SensorModel(noise_density=n_d)
    rate, dur = 100.0, 7200.0
    gyro, accel = _static(int(rate * dur))
    model = ImuModel(gyro=sensor, accel=sensor, output_rate_hz=rate)
    out = simulate_imu(model, gyro, accel, rate, _rng(11))
    np.testing.assert_allclose(out.gyro.std(axis=0), n_d * math.sqrt(rate), rtol=0.01)
    np.testing.assert_allclose(sensor.white_sigma(rate), n_d * math.sqrt(rate), rtol=1e-15)
    for i in range(3):
        assert _oadev(out.gyro[:, i], rate, [1.0])[0] == pytest.approx(n_d[i], rel=0.03)
        assert _oadev(out.accel[:, i] - G0 * (i == 2), rate, [1.0])[0] == pytest.approx(n_d[i], rel=0.03)
    # at the paper's 20 Hz the per-sample sigma is N sqrt(20)
    model20 = ImuModel(gyro=sensor, accel=sensor, output_rate_hz=20.0)
    g, a = _static(20 * 3600)
    out20 = simulate_imu(model20, g, a, 20.0, _rng(12))
    np.testing.assert_allclose(out20.gyro.std(axis=0), n_d * math.sqrt(20.0), rtol=0.02)


def test_white_noise_added_after_the_anti_alias_filter() -> None:
    """A 2 Hz sensor bandwidth does not reduce the per-sample white noise: it is added at f_out."""
    n_d = np.array([1e-3, 2e-3, 3e-3])
    sensor = SensorModel(noise_density=n_d, bandwidth_hz=2.0)
    gyro, accel = _static(1000 * 600)
    out = simulate_imu(ImuModel(gyro=sensor, accel=sensor), gyro, accel, 1000.0, _rng(13))
    np.testing.assert_allclose(out.gyro.std(axis=0), n_d * math.sqrt(20.0), rtol=0.03)
    lag1 = [np.corrcoef(out.gyro[:-1, i], out.gyro[1:, i])[0, 1] for i in range(3)]
    assert np.all(np.abs(lag1) < 0.05)  # white at the output rate


def test_random_walk_adev_at_3s_equals_k() -> None:
    k = np.array([1e-4, 5e-4, 2e-3])
    sensor = SensorModel(random_walk=k)
    rate, dur = 20.0, 6 * 3600.0
    gyro, accel = _static(int(rate * dur))
    out = simulate_imu(ImuModel(gyro=sensor, accel=sensor, output_rate_hz=rate), gyro, accel, rate, _rng(21))
    for i in range(3):
        ad = _oadev(out.gyro[:, i], rate, [3.0, 30.0])
        assert ad[0] == pytest.approx(k[i], rel=0.05)  # K sqrt(tau/3) at tau = 3 s
        assert ad[1] == pytest.approx(k[i] * math.sqrt(10.0), rel=0.15)  # slope +1/2
    # the bias diagnostic is the walk itself: increments have sigma K sqrt(dt)
    np.testing.assert_allclose(np.diff(out.gyro_bias, axis=0).std(axis=0), k / math.sqrt(rate), rtol=0.01)


def test_bias_instability_flat_floor() -> None:
    """ADEV of B alone ~ 0.664 B over the decades in range; with white noise the minimum is flat."""
    b = np.array([1e-4, 2e-4, 4e-4])
    rate, dur = 10.0, 12 * 3600.0
    gyro, accel = _static(int(rate * dur))
    taus_check = [3.0, 10.0, 30.0, 100.0]
    sensor = SensorModel(bias_instability=b, bias_instability_tau_s=(1.0, 100.0))
    out = simulate_imu(ImuModel(gyro=sensor, accel=sensor, output_rate_hz=rate), gyro, accel, rate, _rng(31))
    for i in range(3):
        ad = _oadev(out.gyro[:, i], rate, taus_check) / (BIAS_INSTABILITY_FLOOR * b[i])
        np.testing.assert_allclose(ad[:3], 1.0, atol=0.12)
        assert abs(ad[3] - 1.0) < 0.2  # tau = 100 s: only ~430 independent averages in 12 h
    # white noise + B: the ADEV falls as tau^-1/2, then bottoms out on a flat floor 0.664 B
    n_d = b.copy()  # white branch N / sqrt(tau) meets the floor near tau ~ 2 s
    sensor = SensorModel(bias_instability=b, bias_instability_tau_s=(1.0, 1000.0), noise_density=n_d)
    out = simulate_imu(ImuModel(gyro=sensor, accel=sensor, output_rate_hz=rate), gyro, accel, rate, _rng(32))
    taus = [0.1, 0.2, 0.5, 1.0, 2.0, 3.0, 5.0, 10.0, 20.0, 30.0, 50.0, 100.0, 200.0, 300.0, 500.0]
    for i in range(3):
        ad = _oadev(out.gyro[:, i], rate, taus) / (BIAS_INSTABILITY_FLOOR * b[i])
        floor = ad[(np.array(taus) >= 10.0) & (np.array(taus) <= 500.0)]
        assert ad[0] > 3.0 * ad.min()  # the white-noise branch above the floor
        assert abs(ad.min() - 1.0) < 0.15
        assert floor.max() / floor.min() < 1.25  # flat, not a single Gauss-Markov bump


def test_bias_instability_short_run_matches_closed_form() -> None:
    """Faster than the slow test: pooled over axes, ADEV at 3 s and 10 s vs the closed-form sum."""
    b = 2e-4
    rate, dur = 10.0, 3 * 3600.0
    sensor = SensorModel(bias_instability=b, bias_instability_tau_s=(1.0, 100.0))
    gyro, accel = _static(int(rate * dur))
    out = simulate_imu(ImuModel(gyro=sensor, accel=sensor, output_rate_hz=rate), gyro, accel, rate, _rng(33))
    taus, sig = gauss_markov_terms([b] * 3, (1.0, 100.0))
    for tau in (3.0, 10.0):
        theory = math.sqrt(
            sum(s**2 * _gm_avar(np.array(tau / T)) for T, s in zip(taus, sig[:, 0], strict=True))
        )
        est = np.sqrt(np.mean([_oadev(c, rate, [tau])[0] ** 2 for c in (*out.gyro.T, *out.accel.T)]))
        assert est == pytest.approx(theory, rel=0.1)
        assert theory == pytest.approx(BIAS_INSTABILITY_FLOOR * b, rel=0.08)


# --------------------------------------------------------------------------------------------------
# Presets
# --------------------------------------------------------------------------------------------------


def test_presets_and_unknown_name() -> None:
    assert PRESETS == ("ideal", "paper-3dm-e10a", "paper-3dm-e10a-white", "mpu-6050")
    for name in PRESETS:
        assert get_preset(name).name == name
        assert get_preset(name).output_rate_hz == 20.0
    assert get_preset("ideal").gyro.is_ideal and get_preset("ideal").accel.is_ideal
    with pytest.raises(ConfigError) as e:
        get_preset("x")
    assert e.value.key == "imu.preset"
    assert (
        e.value.problem == "unknown preset 'x' (known: ideal, paper-3dm-e10a, paper-3dm-e10a-white, mpu-6050)"
    )


def test_imu_modules_import_one_way_in_any_order() -> None:
    """model <- presets <- config: no circle, so any module may be imported first."""
    import subprocess
    import sys

    codes = (
        "import sys, testbench.simulation.imu_model; "
        "assert 'testbench.simulation.imu_presets' not in sys.modules",
        "import testbench.simulation.imu_presets as p; import testbench.simulation.imu_config as c; "
        "assert c.get_preset is p.get_preset",
        "import testbench.simulation.imu_config as c; import testbench.simulation.imu_presets as p; "
        "assert c.imu_model_from_config({}) == p.get_preset(c.DEFAULT_PRESET)",
    )
    for code in codes:
        subprocess.run([sys.executable, "-c", code], check=True)


def test_mpu6050_datasheet_conversions() -> None:
    m = get_preset("mpu-6050")
    assert m.gyro.noise_density[0] == pytest.approx(0.005 * DEG)
    assert m.gyro.resolution[0] == pytest.approx(DEG / 131.0)
    assert m.gyro.range[0] == pytest.approx(250 * DEG)
    assert m.gyro.g_sensitivity[1][1] == pytest.approx(0.1 * DEG / G0)
    assert m.accel.noise_density[2] == pytest.approx(400e-6 * G0)
    assert m.accel.resolution[0] == pytest.approx(G0 / 16384)
    assert m.accel.turn_on_bias_sigma == pytest.approx((50e-3 * G0 / 3, 50e-3 * G0 / 3, 80e-3 * G0 / 3))
    assert max(abs(v) for row in m.gyro.cross_axis for v in row) <= 0.02
    assert max(abs(v) for v in m.gyro.scale_factor_ppm) <= 30_000


def test_paper_white_preset_expected_rmse_is_table2() -> None:
    """The white reading; the chain preset's calibration and both per-seed RMSEs: test_imu_chain.py."""
    m = get_preset("paper-3dm-e10a-white")
    _, sig = gauss_markov_terms(m.gyro.bias_instability, m.gyro.bias_instability_tau_s)
    expected = np.sqrt(np.asarray(m.gyro.noise_density) ** 2 * m.output_rate_hz + (sig**2).sum(axis=0))
    np.testing.assert_allclose(expected, PAPER_TABLE2_RAW_RMSE, rtol=1e-12)
    assert not any(m.gyro.turn_on_bias_sigma) and not any(m.gyro.bias_mean)


@pytest.mark.parametrize("preset", ["paper-3dm-e10a", "paper-3dm-e10a-white"])
def test_paper_preset_accel_assumption(preset: str) -> None:
    m = get_preset(preset)
    assert m.accel.noise_density == pytest.approx((150e-6 * G0,) * 3)
    assert m.accel.turn_on_bias_sigma == pytest.approx((3e-3 * G0,) * 3)


# --------------------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------------------


def test_config_overrides_on_preset() -> None:
    m = imu_model_from_config(
        {
            "preset": "mpu-6050",
            "output_rate_hz": 100,
            "earth_rate": True,
            "gyro": {"noise_density": 1e-3, "range": 0, "bias_instability_tau_s": [2, 200]},
            "accel": {"turn_on_bias_sigma": [0.1, 0.2, 0.3], "bandwidth_hz": "none"},
        }
    )
    assert m.name == (  # issue 12: a run with overrides is not labelled as the bare preset
        "mpu-6050+overrides(output_rate_hz,earth_rate,gyro.noise_density,gyro.bias_instability_tau_s,"
        "gyro.range,accel.turn_on_bias_sigma,accel.bandwidth_hz)"
    )
    assert m.output_rate_hz == 100.0 and m.earth_rate
    assert m.gyro.noise_density == (1e-3,) * 3
    assert m.gyro.range is None and m.gyro.bias_instability_tau_s == (2.0, 200.0)
    assert m.gyro.resolution == get_preset("mpu-6050").gyro.resolution  # untouched
    assert m.accel.turn_on_bias_sigma == (0.1, 0.2, 0.3) and m.accel.bandwidth_hz is None
    assert imu_model_from_config({"preset": "ideal"}) == get_preset("ideal")
    assert imu_model_from_config({}).name == "paper-3dm-e10a"


@pytest.mark.parametrize(
    ("table", "key", "words"),
    [
        ({"preset": "nope"}, "imu.preset", "unknown preset 'nope'"),
        ({"preset": 3}, "imu.preset", "string"),
        ({"colour": 1}, "imu.colour", "unknown key"),
        ({"gyro": {"noise": 1}}, "imu.gyro.noise", "unknown key"),
        ({"gyro": {"noise_density": -1e-3}}, "imu.gyro.noise_density", ">= 0"),
        ({"accel": {"noise_density": [1, 2, float("nan")]}}, "imu.accel.noise_density", "finite"),
        ({"gyro": {"noise_density": "big"}}, "imu.gyro.noise_density", "number"),
        ({"gyro": {"noise_density": [1, 2]}}, "imu.gyro.noise_density", "3 numbers"),
        ({"gyro": {"random_walk": True}}, "imu.gyro.random_walk", "number"),
        ({"gyro": {"cross_axis": [[1, 0, 0], [0, 0, 0], [0, 0, 0]]}}, "imu.gyro.cross_axis", "diagonal"),
        ({"gyro": {"cross_axis": [1, 2, 3]}}, "imu.gyro.cross_axis", "3x3"),
        (
            {"accel": {"g_sensitivity": [[0, 0, 1e-4], [0, 0, 0], [0, 0, 0]]}},
            "imu.accel.g_sensitivity",
            "gyro",
        ),
        ({"gyro": {"bias_instability_tau_s": [100, 1]}}, "imu.gyro.bias_instability_tau_s", "tau_min"),
        ({"gyro": {"latency_s": -0.01}}, "imu.gyro.latency_s", ">= 0"),
        ({"gyro": {"bandwidth_hz": -5}}, "imu.gyro.bandwidth_hz", "> 0"),
        ({"gyro": {"filter_order": 2.5}}, "imu.gyro.filter_order", "integer"),
        ({"gyro": {"range": [1, 0, 1]}}, "imu.gyro.range", "> 0"),
        ({"gyro": 5}, "imu.gyro", "table"),
        ({"output_rate_hz": -20}, "imu.output_rate_hz", "> 0"),
        ({"output_rate_hz": "fast"}, "imu.output_rate_hz", "number"),
        ({"earth_rate": 1}, "imu.earth_rate", "true/false"),
        ({"latitude_deg": 95}, "imu.latitude_deg", "[-90, 90]"),
        ({"temperature_c": float("inf")}, "imu.temperature_c", "finite"),
    ],
)
def test_config_errors_name_the_key(table: dict, key: str, words: str) -> None:
    with pytest.raises(ConfigError) as e:
        imu_model_from_config(table, key="imu")
    assert e.value.key == key
    assert words in e.value.problem
    assert str(e.value).startswith(key + ":")


def test_gauss_markov_kernel_is_lfilter_to_rounding() -> None:
    """The compiled Gauss-Markov sum against the scipy ``lfilter`` form it replaced, state carried
    across chunks (and an empty chunk), several terms summed in order.

    Tolerance (tests/README.md: another library's numbers): the kernel transcribes lfilter's
    direct form II transposed and matches it bit for bit on x86-64 today, but lfilter's bits are its
    C compiler's (an FMA-contracting build rounds ``x b0 + z`` once). The recursion
    ``u_k = g w_k + phi u_{k-1}`` with ``0 < phi < 1`` keeps a rounding of ``<= 2 u |u|`` per step
    and forgets it at the rate ``phi``, so it carries ``<= 2 u max|u| min(n, 1 / (1 - phi))``; each
    term enters ``b`` times ``sigma``, plus the ``taus.size + 1`` additions of ``b`` (``rel_tol_for``).
    A gain or ``phi`` off by 1e-9 is outside it."""
    from testbench.simulation import imu_model

    rng = np.random.default_rng(3)
    taus = np.array([0.5, 5.0, 50.0])
    dt = 0.001
    phi, gain = np.exp(-dt / taus), np.sqrt(-np.expm1(-2.0 * dt / taus))
    sigma = rng.uniform(1e-5, 1e-3, (3, 3))
    state0 = rng.standard_normal((3, 3))

    def reference(w, state):
        b = np.zeros((w.shape[0], 3)) + 0.25
        for i in range(taus.size):
            zi = (phi[i] * state[i])[None, :]
            u, _ = signal.lfilter([gain[i]], [1.0, -phi[i]], w[:, i, :], axis=0, zi=zi)
            u_max[i] = np.maximum(u_max[i], np.abs(u).max(axis=0, initial=0.0))
            if len(w):
                state[i] = u[-1]
            b += u * sigma[i]
        return b

    def tolerance(b_ref: np.ndarray, u_max: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
        memory = np.minimum(steps, 1.0 / (1.0 - phi))[:, None]  # (terms, 1)
        u_tol = rel_tol_for(1.0, 2) * u_max * memory  # (terms, 3)
        b_abs = np.abs(b_ref).max(axis=0, initial=0.0)
        b_tol = (sigma * u_tol).sum(axis=0) + rel_tol_for(1.0, taus.size + 1) * b_abs
        return b_tol, u_tol

    ref_state, state = state0.copy(), state0.copy()
    u_max, steps = np.abs(state0), 0  # max |u| per term and axis, updated by reference()
    for n in (5000, 0, 1, 777):
        w = rng.standard_normal((n, 3, 3))
        b = np.zeros((n, 3)) + 0.25
        imu_model._gauss_markov_into(w, phi, gain, sigma, state, b)
        b_ref = reference(w, ref_state)
        steps += n
        b_tol, u_tol = tolerance(b_ref, u_max, steps)
        assert b.shape == b_ref.shape
        assert np.all(np.abs(b - b_ref) <= b_tol), (np.abs(b - b_ref).max(axis=0), b_tol)
        assert np.all(np.abs(state - ref_state) <= u_tol)
    # not vacuous: phi off by 1e-9 (relative) is outside the tolerance
    w = rng.standard_normal((2000, 3, 3))
    b_ref = reference(w, ref_state.copy())
    off = np.zeros((2000, 3)) + 0.25
    imu_model._gauss_markov_into(w, phi * (1 - 1e-9), gain, sigma, ref_state.copy(), off)
    assert np.any(np.abs(off - b_ref) > tolerance(b_ref, u_max, steps + 2000)[0])
