"""Tests of the part's output chain and the drawn geometry (testbench/simulation/imu_model.py, issue 10).

Each check compares against an independent computation: the filter's response from
``scipy.signal.butter(..., output="ba")`` with ``freqz``/``lfilter`` (the model uses the SOS form
and ``sosfilt``), white noise filtered and decimated here, ``scipy.signal.welch``, allantools,
``scipy.spatial.transform.Rotation`` (the model uses its own Rodrigues formula), and the old
``paper-3dm-e10a`` preset written out by hand.
"""

from __future__ import annotations

import hashlib
import math

import allantools
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal
from scipy.spatial.transform import Rotation

from testbench.core.errors import ConfigError
from testbench.simulation.imu_config import imu_model_from_config
from testbench.simulation.imu_model import (
    ImuModel,
    ImuOutput,
    ImuSimulator,
    SensorModel,
    chain_impulse_response,
    rotation_matrix,
    simulate_imu,
)
from testbench.simulation.imu_presets import (
    PAPER_TABLE2_RAW_RMSE,
    PAPER_TABLE4_RAW_RMSE,
    calibrated_noise_density,
    get_preset,
    paper_swing_coupling,
)

pytestmark = pytest.mark.numeric

G0 = 9.80665
DEG = math.pi / 180.0
FS = 1000.0  # physics rate of every test here


def _rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


def _static(m: int) -> tuple[np.ndarray, np.ndarray]:
    return np.zeros((m, 3)), np.tile([0.0, 0.0, G0], (m, 1))


def _geometry_draws(seed: int) -> np.ndarray:
    """The 18 geometry normals, re-drawn here in the documented order (module doc, Random numbers)."""
    r = _rng(seed)
    r.standard_normal(3)
    r.standard_normal(3)
    r.integers(0, 2**63 - 1, size=6, dtype=np.int64)
    return r.standard_normal(18)


def _ba_impulse(order: int, bw: float, fs: float, n: int) -> np.ndarray:
    """Impulse response of the Butterworth low-pass in transfer-function form via lfilter."""
    b, a = signal.butter(order, bw, fs=fs)
    x = np.zeros(n)
    x[0] = 1.0
    return signal.lfilter(b, a, x)


def _acf(x: np.ndarray, lags: int) -> np.ndarray:
    x = x - x.mean()
    return np.array([np.dot(x[: x.size - k], x[k:]) / np.dot(x, x) for k in range(1, lags + 1)])


CHAIN = SensorModel(noise_density=(2e-4, 5e-4, 1e-3), internal_rate_hz=FS, bandwidth_hz=5.0, filter_order=2)


# --------------------------------------------------------------------------------------------------
# Output chain: variance, autocorrelation, PSD against the configured filter
# --------------------------------------------------------------------------------------------------


def test_white_sigma_of_the_chain_is_parseval_of_freqz() -> None:
    """sigma^2 = N^2 * integral |H(f)|^2 df over (-f_int/2, f_int/2) (two-sided density N^2)."""
    b, a = signal.butter(2, 5.0, fs=FS)
    f = np.linspace(0.0, FS / 2, 400_001)
    _, h = signal.freqz(b, a, worN=f, fs=FS)
    integral = 2.0 * np.trapezoid(np.abs(h) ** 2, f)
    np.testing.assert_allclose(CHAIN.white_sigma(20.0), np.asarray(CHAIN.noise_density) * math.sqrt(integral))
    h_model = chain_impulse_response(CHAIN)
    np.testing.assert_allclose(h_model, _ba_impulse(2, 5.0, FS, h_model.size), rtol=1e-9, atol=1e-15)
    long = _ba_impulse(2, 5.0, FS, 20_000)
    assert np.sum(long[h_model.size :] ** 2) < 1e-22 * np.sum(long**2)  # truncated where it has decayed
    # without a filter the chain's sigma is the internal sigma; the white reading is N sqrt(f_out)
    bare = SensorModel(noise_density=1e-3, internal_rate_hz=200.0)
    np.testing.assert_allclose(bare.white_sigma(20.0), 1e-3 * math.sqrt(200.0))
    np.testing.assert_allclose(SensorModel(noise_density=1e-3).white_sigma(20.0), 1e-3 * math.sqrt(20.0))


def test_chain_autocorrelation_matches_the_filter() -> None:
    """Lag-k autocorrelation of the 20 Hz output error = sum h_j h_{j+50k} / sum h^2 (h via lfilter)."""
    gyro, accel = _static(int(FS * 3600))
    out = simulate_imu(ImuModel(gyro=CHAIN, accel=CHAIN), gyro, accel, FS, _rng(1))
    h = _ba_impulse(2, 5.0, FS, 20_000)
    theory = np.array([np.dot(h[: h.size - 50 * k], h[50 * k :]) for k in range(1, 5)]) / np.dot(h, h)
    assert theory[0] == pytest.approx(0.441, abs=1e-3)  # the paper preset's filter: lag-1 0.44
    for i in range(3):
        np.testing.assert_allclose(_acf(out.gyro[:, i], 4), theory, atol=0.015)
        np.testing.assert_allclose(_acf(out.accel[:, i] - G0 * (i == 2), 4), theory, atol=0.015)
    np.testing.assert_allclose(out.gyro.std(axis=0), CHAIN.white_sigma(20.0), rtol=0.02)
    # and the same against white noise filtered and decimated here (lfilter, transfer-function form)
    b, a = signal.butter(2, 5.0, fs=FS)
    w = _rng(99).standard_normal(int(FS * 3600)) * 1e-3 * math.sqrt(FS)
    ref = signal.lfilter(b, a, w)[::50]
    np.testing.assert_allclose(_acf(ref, 4), theory, atol=0.015)
    np.testing.assert_allclose(out.gyro[:, 2].std(), ref.std(), rtol=0.03)


def test_chain_psd_matches_folded_filter_response() -> None:
    """Welch PSD of the output error = 2 N^2 sum_m |H(f + m f_out)|^2 (one-sided, folded by decimation)."""
    n_d = 1e-3
    sensor = SensorModel(noise_density=n_d, internal_rate_hz=FS, bandwidth_hz=3.0, filter_order=4)
    gyro, accel = _static(int(FS * 7200))
    out = simulate_imu(ImuModel(gyro=sensor), gyro, accel, FS, _rng(2))
    f, p = signal.welch(out.gyro, fs=20.0, nperseg=256, axis=0)
    b, a = signal.butter(4, 3.0, fs=FS)
    folded = np.zeros_like(f)
    for m in range(-25, 25):  # the 50 images of the 20 Hz band inside (-500, 500) Hz
        _, h = signal.freqz(b, a, worN=np.abs(f + 20.0 * m), fs=FS)
        folded += np.abs(h) ** 2
    theory = 2.0 * n_d**2 * folded
    band = (f > 0.2) & (f < 4.0)  # where the PSD is well above the estimator's leakage floor
    for i in range(3):
        ratio = p[band, i] / theory[band]
        assert abs(np.median(ratio) - 1.0) < 0.03
        assert np.all(np.abs(ratio - 1.0) < 0.3)
    # the white reading: flat at 2 N^2
    white = simulate_imu(ImuModel(gyro=SensorModel(noise_density=n_d)), gyro, accel, FS, _rng(2))
    _, pw = signal.welch(white.gyro, fs=20.0, nperseg=256, axis=0)
    assert abs(np.median(pw[1:-1] / (2 * n_d**2)) - 1.0) < 0.03


def test_chain_allan_deviation_reads_n_beyond_the_filter_memory() -> None:
    """ADEV at tau >= 1 s still equals N / sqrt(tau): the filter passes the low frequencies."""
    gyro, accel = _static(int(FS * 7200))
    out = simulate_imu(ImuModel(gyro=CHAIN), gyro, accel, FS, _rng(3))
    taus = np.array([1.0, 3.0, 10.0])
    for i in range(3):
        t, ad, _, _ = allantools.oadev(out.gyro[:, i], rate=20.0, data_type="freq", taus=taus)
        np.testing.assert_allclose(ad * np.sqrt(t), CHAIN.noise_density[i], rtol=0.06)


def _exact_chain_adev_ratio(order: int, bw: float, taus: np.ndarray) -> np.ndarray:
    """ADEV / (N / sqrt(tau)) of filtered (lfilter), 50:1 decimated white noise, from its autocovariance.

    Overlapping AVAR of averages of m samples: ``(1 / m^2) sum_{|k| < m} (m - |k|) (R_k - R_{m + k})``.
    """
    h = _ba_impulse(order, bw, FS, 60_000)
    m_max = int(round(taus.max() * 20.0))
    r = np.array([FS * np.dot(h[: h.size - 50 * k], h[50 * k :]) for k in range(2 * m_max + 1)])
    out = []
    for tau in taus:
        m = int(round(tau * 20.0))
        k = np.arange(-(m - 1), m)
        avar = np.sum((m - np.abs(k)) * (r[np.abs(k)] - r[m + k])) / m**2
        out.append(math.sqrt(avar * tau))
    return np.array(out)


@pytest.mark.parametrize(("order", "bw"), [(1, 2.0), (2, 5.0), (4, 3.0)])
def test_allan_tau_min_bounds_the_filter_deficit(order: int, bw: float) -> None:
    """From allan_tau_min_s on, the chain's exact ADEV is within 2.5 % of N / sqrt(tau); one sample is not."""
    sensor = SensorModel(noise_density=1.0, internal_rate_hz=FS, bandwidth_hz=bw, filter_order=order)
    t0 = sensor.allan_tau_min_s(20.0)
    taus = np.ceil(t0 * 20.0) / 20.0 * np.array([1.0, 2.0, 4.0])
    ratio = _exact_chain_adev_ratio(order, bw, taus)
    assert np.all(np.abs(ratio - 1.0) < 0.025), ratio
    assert _exact_chain_adev_ratio(order, bw, np.array([0.05]))[0] < 0.6
    assert SensorModel(noise_density=1.0, bandwidth_hz=bw).allan_tau_min_s(20.0) == 0.0  # white reading
    if (order, bw) == (2, 5.0):
        assert t0 == pytest.approx(0.90, abs=0.005)
        assert get_preset("paper-3dm-e10a").allan_tau_min_s() == pytest.approx(t0)


def test_chain_noise_starts_stationary() -> None:
    """Across seeds the first output samples already have the stationary sigma (no start transient)."""
    gyro, accel = _static(101)
    first = np.array([simulate_imu(ImuModel(gyro=CHAIN), gyro, accel, FS, _rng(s)).gyro for s in range(1500)])
    np.testing.assert_allclose(first[:, 0, :].std(axis=0), CHAIN.white_sigma(20.0), rtol=0.06)
    np.testing.assert_allclose(first[:, 2, :].std(axis=0), CHAIN.white_sigma(20.0), rtol=0.06)
    # and a constant signal passes the chain without a start transient (noise off)
    quiet = SensorModel(internal_rate_hz=200.0, bandwidth_hz=5.0)
    const = np.tile([0.5, -2.0, 9.8], (2000, 1))
    out = simulate_imu(ImuModel(gyro=quiet, accel=quiet), const, const, FS, _rng())
    np.testing.assert_allclose(out.gyro, const[::50], rtol=1e-12)


def test_internal_rate_samples_every_rth_physics_sample_then_filters() -> None:
    """f_int = 200 Hz: the signal is taken at every 5th physics sample and filtered at 200 Hz."""
    r = _rng(4)
    x = np.cumsum(r.standard_normal((6000, 3)), axis=0)
    sensor = SensorModel(internal_rate_hz=200.0, bandwidth_hz=10.0, latency_s=0.013)
    out = simulate_imu(ImuModel(gyro=sensor), x, x, FS, _rng())
    b, a = signal.butter(2, 10.0, fs=200.0)
    xs = x[::5]
    zi = signal.lfilter_zi(b, a)
    filt = np.stack([signal.lfilter(b, a, xs[:, i], zi=zi * xs[0, i])[0] for i in range(3)], axis=1)
    lag = round(0.013 * 200.0)  # 3 internal samples
    src = np.maximum(np.arange(0, 6000, 50) // 5 - lag, 0)
    np.testing.assert_allclose(out.gyro, filt[src], rtol=0, atol=1e-9)


def test_chain_chunked_equals_one_shot_bit_for_bit() -> None:
    sensor = SensorModel(
        noise_density=1e-3,
        internal_rate_hz=200.0,
        bandwidth_hz=5.0,
        latency_s=0.013,
        misalignment_sigma_deg=1.0,
        cross_axis_sigma=0.01,
        bias_instability=1e-4,
        turn_on_bias_sigma=1e-3,
    )
    model = ImuModel(gyro=sensor, accel=sensor)
    m = 7_777
    x = np.cumsum(_rng(6).standard_normal((m, 3)), axis=0) * 1e-3
    one = simulate_imu(model, x, x, FS, _rng(5))
    sim = ImuSimulator(model, FS, _rng(5))
    cuts = [0, 1, 2, 3, 3, 50, 1237, 1238, 4001, m]
    parts = [sim.process(x[a:b], x[a:b]) for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
    joined = ImuOutput.concatenate(parts)
    assert joined.gyro.tobytes() == one.gyro.tobytes()
    assert joined.accel.tobytes() == one.accel.tobytes()


@settings(max_examples=20, deadline=None)
@given(cuts=st.lists(st.integers(min_value=0, max_value=3000), max_size=6), seed=st.integers(0, 2**32 - 1))
def test_chain_chunking_property(cuts: list[int], seed: int) -> None:
    model = get_preset("paper-3dm-e10a")
    m = 3000
    x = np.cumsum(_rng(7).standard_normal((m, 3)), axis=0) * 1e-3
    one = simulate_imu(model, x, x, FS, _rng(seed))
    sim = ImuSimulator(model, FS, _rng(seed))
    edges = [0, *sorted(cuts), m]
    parts = [sim.process(x[a:b], x[a:b]) for a, b in zip(edges[:-1], edges[1:], strict=True)]
    joined = ImuOutput.concatenate(parts)
    assert joined.gyro.tobytes() == one.gyro.tobytes()
    assert joined.accel.tobytes() == one.accel.tobytes()


def test_chain_determinism_and_independent_streams() -> None:
    gyro, accel = _static(20_000)
    model = get_preset("paper-3dm-e10a")
    a = simulate_imu(model, gyro, accel, FS, _rng(42))
    b = simulate_imu(model, gyro, accel, FS, _rng(42))
    c = simulate_imu(model, gyro, accel, FS, _rng(43))
    assert a.gyro.tobytes() == b.gyro.tobytes() and a.accel.tobytes() == b.accel.tobytes()
    assert not np.array_equal(a.gyro, c.gyro)
    # switching the drawn geometry on does not change the static output (zero true rate) nor the
    # bias realisation; switching the chain noise on does not change the bias realisation
    no_geo = SensorModel(**{**model.gyro.__dict__, "misalignment_sigma_deg": 0.0, "cross_axis_sigma": 0.0})
    d = simulate_imu(ImuModel(gyro=no_geo, accel=model.accel), gyro, accel, FS, _rng(42))
    assert d.gyro.tobytes() == a.gyro.tobytes()
    quiet = SensorModel(**{**model.gyro.__dict__, "noise_density": 0.0})
    e = simulate_imu(ImuModel(gyro=quiet, accel=model.accel), gyro, accel, FS, _rng(42))
    assert e.gyro_bias.tobytes() == a.gyro_bias.tobytes()


# --------------------------------------------------------------------------------------------------
# Drawn geometry: misalignment and cross-axis coupling
# --------------------------------------------------------------------------------------------------


def test_rotation_matrix_is_scipys() -> None:
    for v in ([0.0, 0.0, 0.0], [0.1, -0.2, 0.3], [1e-9, 0.0, 0.0], [2.0, 1.0, -0.5]):
        # scipy's from_rotvec: sin/cos (libm or NumPy's SIMD loop) and ~6 roundings of entries <= 1
        np.testing.assert_allclose(rotation_matrix(v), Rotation.from_rotvec(v).as_matrix(), atol=1e-15)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_misalignment_rotates_a_constant_rate_by_the_drawn_angles(seed: int) -> None:
    sig = np.array([1.0, 2.0, 3.0])
    model = ImuModel(
        gyro=SensorModel(misalignment_sigma_deg=sig), accel=SensorModel(misalignment_sigma_deg=0.5)
    )
    w = 0.5
    x = np.tile([0.0, w, 0.0], (200, 1))
    a = np.tile([0.0, 0.0, G0], (200, 1))
    sim = ImuSimulator(model, FS, _rng(seed))
    out = sim.process(x, a)
    z = _geometry_draws(seed)
    theta = sig * DEG * z[:3]
    np.testing.assert_allclose(sim.gyro.misalignment, theta, rtol=0, atol=0)
    expected = Rotation.from_rotvec(theta).inv().apply([0.0, w, 0.0])  # components on the rotated axes
    # scipy's rotation against ours: a few roundings of components <= w = 0.5 (1e-15 = 18 u w)
    np.testing.assert_allclose(out.gyro, np.tile(expected, (4, 1)), rtol=0, atol=1e-15)
    # to first order: a rate about y reads +theta_z w on x and -theta_x w on z
    np.testing.assert_allclose(out.gyro[0, [0, 2]], [theta[2] * w, -theta[0] * w], atol=w * (theta**2).sum())
    # the accelerometer has its own draw (normals 9..11)
    theta_a = 0.5 * DEG * z[9:12]
    np.testing.assert_allclose(
        out.accel[0], Rotation.from_rotvec(theta_a).inv().apply([0, 0, G0]), atol=1e-14
    )


def test_cross_axis_draws_and_the_full_linear_map() -> None:
    sig = np.array([0.01, 0.02, 0.03])
    ppm = (1000.0, -2000.0, 3000.0)
    fixed = ((0.0, 0.001, 0.0), (0.0, 0.0, -0.002), (0.003, 0.0, 0.0))
    mis = 2.0
    sensor = SensorModel(
        cross_axis_sigma=sig, scale_factor_ppm=ppm, cross_axis=fixed, misalignment_sigma_deg=mis
    )
    x = np.array([0.3, -0.7, 1.1])
    seed = 11
    out = simulate_imu(ImuModel(gyro=sensor), np.tile(x, (100, 1)), np.zeros((100, 3)), FS, _rng(seed))
    z = _geometry_draws(seed)
    md = np.zeros((3, 3))
    k = 3
    for i in range(3):
        for j in range(3):
            if i != j:
                md[i, j] = sig[i] * z[k]
                k += 1
    u = Rotation.from_rotvec(mis * DEG * z[:3]).inv().apply(x)
    expected = [
        (1 + ppm[i] * 1e-6) * u[i] + sum((fixed[i][j] + md[i, j]) * u[j] for j in range(3) if j != i)
        for i in range(3)
    ]
    np.testing.assert_allclose(out.gyro[0], expected, rtol=0, atol=1e-15)
    # over many seeds: each drawn element has its row's sigma, the diagonal none
    draws = np.array(
        [
            ImuSimulator(ImuModel(gyro=SensorModel(cross_axis_sigma=sig)), FS, _rng(s)).gyro.cross_axis_drawn
            for s in range(3000)
        ]
    )
    assert not draws[:, np.eye(3, dtype=bool)].any()
    for i in range(3):
        off = [j for j in range(3) if j != i]
        np.testing.assert_allclose(draws[:, i, off].std(axis=0), sig[i], rtol=0.06)


def test_geometry_off_leaves_the_linear_map_untouched() -> None:
    """Without misalignment or drawn cross-axis the model's own I + S + M is used as before."""
    base = get_preset("mpu-6050")
    sim = ImuSimulator(base, FS, _rng(0))
    np.testing.assert_array_equal(sim.gyro.linear, base.gyro.linear_matrix())
    assert ImuSimulator(get_preset("paper-3dm-e10a-white"), FS, _rng(0)).gyro.linear is None


# --------------------------------------------------------------------------------------------------
# Presets: the white reading is the old preset bit for bit; the chain preset's calibration
# --------------------------------------------------------------------------------------------------


def _old_paper_preset() -> ImuModel:
    """``paper-3dm-e10a`` as it was before issue 10, written out."""
    gyro = SensorModel(
        noise_density=calibrated_noise_density(PAPER_TABLE2_RAW_RMSE, 0.003 * DEG, (1.0, 100.0), 20.0),
        bias_instability=(0.003 * DEG,) * 3,
        bias_instability_tau_s=(1.0, 100.0),
        bandwidth_hz=8.0,
    )
    accel = SensorModel(
        noise_density=(150e-6 * G0,) * 3,
        turn_on_bias_sigma=(3e-3 * G0,) * 3,
        bias_instability=(0.03e-3 * G0,) * 3,
        bias_instability_tau_s=(1.0, 100.0),
        bandwidth_hz=8.0,
    )
    return ImuModel(name="paper-3dm-e10a", gyro=gyro, accel=accel, output_rate_hz=20.0)


#: sha256 of the gyro + accel bytes, seed 3, input :func:`_moving_input`, computed with the code before
#: issue 10 (main at e0501cf): the old ``paper-3dm-e10a`` and ``mpu-6050``.
OLD_DIGEST = {
    "paper-3dm-e10a": "2d02e4a6277139ccc88304dfec6eb721b654c93e03bb60102bb8fcf15a21d3af",
    "mpu-6050": "1094275d9a9b0c0231ee2f53bf7f8c88c023dc5bbcd5565441a11acddae38f94",
}


def _moving_input() -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(20_000) / FS
    gyro = np.stack([np.cos(t), 0.1 * np.sin(0.7 * t), 0.01 * t], axis=1)
    accel = np.stack([0.1 * np.sin(3 * t), 0.2 * np.cos(t), G0 + 0.05 * t], axis=1)
    return gyro, accel


def _digest(out: ImuOutput) -> str:
    return hashlib.sha256(out.gyro.tobytes() + out.accel.tobytes()).hexdigest()


def test_white_preset_is_the_old_preset_bit_for_bit() -> None:
    white = get_preset("paper-3dm-e10a-white")
    old = _old_paper_preset()
    assert white.gyro == old.gyro and white.accel == old.accel and white.output_rate_hz == 20.0
    gyro, accel = _moving_input()
    a = simulate_imu(white, gyro, accel, FS, _rng(3))
    b = simulate_imu(old, gyro, accel, FS, _rng(3))
    assert a.gyro.tobytes() == b.gyro.tobytes() and a.accel.tobytes() == b.accel.tobytes()
    assert _digest(a) == OLD_DIGEST["paper-3dm-e10a"]
    # and the untouched mpu-6050 is unchanged by the new terms and draws
    assert _digest(simulate_imu(get_preset("mpu-6050"), gyro, accel, FS, _rng(3))) == OLD_DIGEST["mpu-6050"]


def test_paper_chain_preset_expected_rmse_is_table2() -> None:
    m = get_preset("paper-3dm-e10a")
    g = m.gyro
    assert g.internal_rate_hz == 1000.0 and g.bandwidth_hz == 5.0 and g.filter_order == 2
    b2 = (0.003 * DEG) ** 2 * math.log(10.0) / math.pi  # per Gauss-Markov term, B^2 ln 10 / pi
    expected = np.sqrt(g.white_sigma(20.0) ** 2 + 3 * b2 + np.asarray(g.turn_on_bias_sigma) ** 2)
    np.testing.assert_allclose(expected, PAPER_TABLE2_RAW_RMSE, rtol=1e-12)
    np.testing.assert_allclose(g.turn_on_bias_sigma, np.asarray(g.noise_density) / math.sqrt(10.0))
    # expected coupling of the swing into each non-swing axis: sigma_m^2 + sigma_c^2 = c^2
    c = paper_swing_coupling()
    growth = [
        math.sqrt(t4**2 - t2**2)
        for t2, t4 in zip(PAPER_TABLE2_RAW_RMSE[1:], PAPER_TABLE4_RAW_RMSE[1:], strict=True)
    ]
    assert c == pytest.approx(math.sqrt((growth[0] ** 2 + growth[1] ** 2) / 2) / (5 * DEG / math.sqrt(2)))
    assert (g.misalignment_sigma_deg[0] * DEG) ** 2 + g.cross_axis_sigma[0] ** 2 == pytest.approx(c**2)
    assert 1.0 <= g.misalignment_sigma_deg[0] <= 1.7 and g.cross_axis_sigma[0] == pytest.approx(0.02 / 3)
    assert not any(m.accel.misalignment_sigma_deg) and not any(m.accel.cross_axis_sigma)


@pytest.mark.parametrize("preset", ["paper-3dm-e10a", "paper-3dm-e10a-white"])
def test_paper_presets_static_rmse_match_table2_per_seed(preset: str) -> None:
    """Scored window of the paper run: 430 s at 20 Hz, the first 20 s excluded."""
    m = get_preset(preset)
    gyro, accel = _static(430_000)
    rmse = []
    for seed in range(5):
        out = simulate_imu(m, gyro, accel, FS, _rng(seed))
        e = out.gyro[out.time >= 20.0]
        rmse.append(np.sqrt(np.mean(e**2, axis=0)))
    ratio = np.array(rmse) / np.array(PAPER_TABLE2_RAW_RMSE)
    assert np.all(np.abs(ratio - 1) < 0.05), ratio
    np.testing.assert_allclose(ratio.mean(axis=0), 1.0, atol=0.02)


def test_swing_coupling_over_draws_reproduces_the_papers_growth() -> None:
    """Mean square over seeds of the drawn y -> x and y -> z coupling equals c^2."""
    m = get_preset("paper-3dm-e10a")
    lin = np.array([ImuSimulator(m, FS, _rng(s)).gyro.linear for s in range(4000)])
    c = paper_swing_coupling()
    np.testing.assert_allclose(np.mean(lin[:, [0, 2], 1] ** 2, axis=0), c**2, rtol=0.06)


# --------------------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------------------


def test_chain_config_keys() -> None:
    m = imu_model_from_config(
        {
            "preset": "paper-3dm-e10a-white",
            "gyro": {"internal_rate_hz": 500, "misalignment_sigma_deg": [1, 2, 3], "cross_axis_sigma": 0.01},
            "accel": {"internal_rate_hz": "none"},
        }
    )
    assert m.gyro.internal_rate_hz == 500.0 and m.gyro.misalignment_sigma_deg == (1.0, 2.0, 3.0)
    assert m.gyro.cross_axis_sigma == (0.01,) * 3 and m.accel.internal_rate_hz is None
    assert (
        imu_model_from_config(
            {"preset": "paper-3dm-e10a", "gyro": {"internal_rate_hz": 0}}
        ).gyro.internal_rate_hz
        is None
    )


@pytest.mark.parametrize(
    ("table", "key", "words"),
    [
        ({"gyro": {"internal_rate_hz": -1}}, "imu.gyro.internal_rate_hz", "> 0"),
        ({"gyro": {"internal_rate_hz": "fast"}}, "imu.gyro.internal_rate_hz", "number"),
        (
            {"gyro": {"internal_rate_hz": 30}},
            "imu.output_rate_hz",
            "does not divide the gyro's internal rate 30",
        ),
        (
            {"accel": {"internal_rate_hz": 50}},
            "imu.output_rate_hz",
            "does not divide the accel's internal rate",
        ),
        ({"output_rate_hz": 300}, "imu.output_rate_hz", "does not divide the gyro's internal rate 1000"),
        ({"gyro": {"internal_rate_hz": 100, "bandwidth_hz": 50}}, "imu.gyro.bandwidth_hz", "internal rate"),
        ({"gyro": {"misalignment_sigma_deg": -1}}, "imu.gyro.misalignment_sigma_deg", ">= 0"),
        ({"gyro": {"cross_axis_sigma": [0.1, 0.1]}}, "imu.gyro.cross_axis_sigma", "3 numbers"),
    ],
)
def test_chain_config_errors_name_the_key(table: dict, key: str, words: str) -> None:
    with pytest.raises(ConfigError) as e:
        imu_model_from_config(table, key="imu")
    assert e.value.key == key and words in e.value.problem


def test_internal_rate_must_divide_the_physics_rate() -> None:
    model = ImuModel(gyro=SensorModel(internal_rate_hz=1000.0))
    with pytest.raises(ConfigError) as e:
        ImuSimulator(model, 500.0, _rng())
    assert (
        e.value.key == "imu.gyro.internal_rate_hz" and "does not divide the physics rate" in e.value.problem
    )
    ImuSimulator(model, 2000.0, _rng())  # every 2nd physics sample
