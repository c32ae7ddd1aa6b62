"""ComplementaryFilter and AdaptiveComplementaryFilter on synthetic data (scipy only, no MuJoCo).

Every accuracy bound is checked twice: the real filter must pass it, and the plain-numpy reference
filter (``ref_pi_filter``) with one injected fault -- or the real filter fed faulty data -- must fail
it. Bounds (deg; RMSE over the stated window, or max |error|):

==============================  ==================================  ======================================
test                            bound                               faults it catches
==============================  ==================================  ======================================
convergence from 10 deg         tilt error < 1 deg after 4 s,       flipped sign, swapped axes,
                                < 0.1 deg after 8 s (noise-free)    disabled correction
static, constant gyro bias      max tilt error < 0.05 deg after     disabled integral (0.3 deg),
                                20 s; bias x/y within 5e-4 rad/s    disabled correction, flipped sign
swing 20 deg / 5 deg/s,         roll and pitch RMSE < 0.04 deg      flipped sign, swapped axes, lagged
realistic noise + bias          (t > 10 s)                          accelerometer (one-sample delay),
                                                                    output one sample late, disabled
                                                                    correction / integral, gyro x<->y,
                                                                    gyro sign
swing, noise-free               max error < 1e-6 deg                gyro one sample late, lagged accel
agreement with ahrs 0.4.0       ahrs == lagged reference < 1e-4 deg (cross-check of frames and signs)
high acceleration (ACF)         max tilt error < 0.15 deg           CF (no adaptation) errs > 5 deg
==============================  ==================================  ======================================
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from scipy import signal

import filters
from filters import _kernels
from filters import conventions as cv

pytestmark = pytest.mark.numeric

try:
    from test_filters_synthetic import REALISTIC, G, make_imu, ref_pi_filter, rmse_deg, static, swing
except ImportError:  # pragma: no cover - when tests/ is a package
    from tests.test_filters_synthetic import REALISTIC, G, make_imu, ref_pi_filter, rmse_deg, static, swing

SIGMA_A = REALISTIC["accel_noise"]
Estimator = Callable[[np.ndarray, np.ndarray, float, np.ndarray | None], np.ndarray]


def tilt_err_deg(euler: np.ndarray, truth: np.ndarray) -> np.ndarray:
    return np.rad2deg(np.abs(cv.euler_error(euler, truth))[:, :2])


# ------------------------------------------------------------------ estimators under test
def run_cf(gyro, accel, dt, q0=None):  # noqa: ANN001, ANN201
    return filters.ComplementaryFilter(initial_quaternion=q0).run(gyro, accel, dt).euler


def run_acf(gyro, accel, dt, q0=None):  # noqa: ANN001, ANN201
    return filters.AdaptiveComplementaryFilter(SIGMA_A, initial_quaternion=q0).run(gyro, accel, dt).euler


def faulty(fault: str) -> Estimator:
    def run(gyro, accel, dt, q0=None):  # noqa: ANN001, ANN202
        q, _, _ = ref_pi_filter(gyro, accel, dt, filters.KP_MAX, filters.KI_DEFAULT, q0=q0, fault=fault)
        return cv.quat_to_euler(q)

    return run


def gyro_fault(kind: str) -> Estimator:
    def run(gyro, accel, dt, q0=None):  # noqa: ANN001, ANN202
        g = {"swap_xy": gyro[:, [1, 0, 2]], "sign": -gyro, "delay": np.r_[gyro[:1], gyro[:-1]]}[kind]
        return run_cf(g, accel, dt, q0)

    return run


def output_delayed(gyro, accel, dt, q0=None):  # noqa: ANN001, ANN201
    e = run_cf(gyro, accel, dt, q0)
    return np.r_[e[:1], e[:-1]]


GOOD = {"cf": run_cf, "acf": run_acf, "numpy-reference": faulty(None)}  # type: ignore[arg-type]


# ------------------------------------------------------------------ eq. (8)-(9)
def test_pi_loop_default_gains() -> None:
    loop = filters.pi_loop(filters.KP_MAX, filters.KI_DEFAULT)
    assert math.isclose(filters.KP_MAX, 0.707 * 2.35)
    assert math.isclose(loop.damping, 1.0) and math.isclose(loop.natural_frequency, filters.KP_MAX / 2)
    assert math.isclose(loop.natural_frequency, 0.8307, abs_tol=1e-4)
    assert math.isclose(loop.crossover, 1.710, abs_tol=1e-3)
    w = np.array([loop.crossover])
    _, f1 = signal.freqs([loop.kp, loop.ki], [1.0, loop.kp, loop.ki], worN=w)
    _, f2 = signal.freqs([1.0, 0.0, 0.0], [1.0, loop.kp, loop.ki], worN=w)
    assert np.isclose(abs(f1[0]), abs(f2[0]))
    assert np.isclose(f1[0] + f2[0], 1.0)  # complementary: F1 + F2 = 1
    assert filters.ComplementaryFilter().loop == loop


# ------------------------------------------------------------------ convergence
@pytest.mark.parametrize("e0", [(10.0, 0.0, 0.0), (0.0, -10.0, 0.0), (7.07, 7.07, 0.0)])
@pytest.mark.parametrize("name", list(GOOD))
def test_converges_from_10deg(name: str, e0: tuple[float, float, float]) -> None:
    d = static(duration=12.0)
    e = GOOD[name](d.gyro, d.accel, d.dt, cv.euler_to_quat(np.deg2rad(e0)))
    err = tilt_err_deg(e, d.euler_true)
    assert np.hypot(*err[0]) > 9.99
    assert err[d.t >= 4.0].max() < 1.0
    assert err[d.t >= 8.0].max() < 0.1


@pytest.mark.parametrize("fault", ["flip_sign", "swap_axes", "no_correction"])
def test_convergence_bound_catches(fault: str) -> None:
    d = static(duration=12.0)
    e = faulty(fault)(d.gyro, d.accel, d.dt, cv.euler_to_quat(np.deg2rad([10.0, 0.0, 0.0])))
    assert tilt_err_deg(e, d.euler_true)[d.t >= 8.0].max() > 0.1


def test_converges_with_realistic_noise() -> None:
    d = static(duration=20.0, seed=3, **REALISTIC)
    e = run_acf(d.gyro, d.accel, d.dt, cv.euler_to_quat(np.deg2rad([10.0, 0.0, 0.0])))
    assert tilt_err_deg(e, d.euler_true)[d.t >= 10.0].max() < 0.12


# ------------------------------------------------------------------ static with gyro bias
BIAS = (0.01, -0.008, 0.005)  # rad/s (0.57, -0.46, 0.29 deg/s)


def _static_bias_data():  # noqa: ANN202
    return static(duration=60.0, gyro_bias=BIAS, gyro_noise=1e-3, accel_noise=0.005, seed=1)


@pytest.mark.parametrize("cls", [filters.ComplementaryFilter, filters.AdaptiveComplementaryFilter])
def test_static_bias_is_learned(cls: type) -> None:
    d = _static_bias_data()
    f = cls() if cls is filters.ComplementaryFilter else cls(0.005)
    r = f.run(d.gyro, d.accel, d.dt)
    after = d.t >= 20.0
    assert tilt_err_deg(r.euler, d.euler_true)[after].max() < 0.05
    np.testing.assert_allclose(r.bias[after, :2], np.broadcast_to(BIAS[:2], (after.sum(), 2)), atol=5e-4)
    # heading is unobservable without a magnetometer: the z bias is not learned when level
    assert np.all(np.abs(r.bias[:, 2]) < 1e-4)
    np.testing.assert_allclose(f.bias, r.bias[-1])


@pytest.mark.parametrize("fault", ["no_integral", "no_correction", "flip_sign"])
def test_static_bias_bound_catches(fault: str) -> None:
    d = _static_bias_data()
    e = faulty(fault)(d.gyro, d.accel, d.dt)
    assert tilt_err_deg(e, d.euler_true)[d.t >= 20.0].max() > 0.05


# ------------------------------------------------------------------ swing
SWING_BOUND_DEG = 0.04  # roll and pitch RMSE, t > 10 s; the filters give ~0.028 deg


@pytest.fixture(scope="module")
def swing_data():  # noqa: ANN201
    return swing(duration=120.0, seed=0, **REALISTIC)


@pytest.mark.parametrize("name", list(GOOD))
def test_swing_rmse(swing_data, name: str) -> None:  # noqa: ANN001
    d = swing_data
    e = GOOD[name](d.gyro, d.accel, d.dt)
    r = rmse_deg(e[d.t > 10.0], d.euler_true[d.t > 10.0])
    assert r[0] < SWING_BOUND_DEG and r[1] < SWING_BOUND_DEG, r


SWING_FAULTS: dict[str, Estimator] = {
    "flip_sign": faulty("flip_sign"),
    "swap_axes": faulty("swap_axes"),
    "lagged_accel": faulty("lagged"),  # the explicit form comparing accel[k] with q[k-1]
    "no_correction": faulty("no_correction"),
    "no_integral": faulty("no_integral"),
    "gyro_swap_xy": gyro_fault("swap_xy"),
    "gyro_sign": gyro_fault("sign"),
    "output_one_sample_late": output_delayed,
}


@pytest.mark.parametrize("fault", list(SWING_FAULTS))
def test_swing_bound_catches(swing_data, fault: str) -> None:  # noqa: ANN001
    d = swing_data
    e = SWING_FAULTS[fault](d.gyro, d.accel, d.dt)
    r = rmse_deg(e[d.t > 10.0], d.euler_true[d.t > 10.0])
    assert max(r[0], r[1]) > SWING_BOUND_DEG * 1.5, r


def test_swing_noise_free_is_exact() -> None:
    """With exact interval rates the filter reproduces the truth; a one-sample delay shows at once."""
    d = swing(duration=60.0)
    for run in (run_cf, run_acf, faulty(None)):
        assert tilt_err_deg(run(d.gyro, d.accel, d.dt), d.euler_true).max() < 1e-6
    assert tilt_err_deg(gyro_fault("delay")(d.gyro, d.accel, d.dt), d.euler_true).max() > 0.01
    assert tilt_err_deg(faulty("lagged")(d.gyro, d.accel, d.dt), d.euler_true).max() > 0.1


# ------------------------------------------------------------------ known traps / adaptive behaviour
def test_zero_gyro_stream_still_converges() -> None:
    """ahrs 0.4.0 Mahony returns q unchanged when |gyro| == 0; the correction must still act."""
    d = static(duration=15.0, euler0=np.deg2rad([10.0, -5.0, 0.0]))
    zero = np.zeros_like(d.gyro)
    for f in (filters.ComplementaryFilter(initial_quaternion=[1, 0, 0, 0]),
              filters.AdaptiveComplementaryFilter(0.0, initial_quaternion=[1, 0, 0, 0])):  # fmt: skip
        r = f.run(zero, d.accel, d.dt)
        assert tilt_err_deg(r.euler, d.euler_true)[d.t >= 8.0].max() < 0.1


def test_zero_gyro_trap_in_ahrs() -> None:
    ahrs = pytest.importorskip("ahrs")
    d = static(duration=5.0, euler0=np.deg2rad([10.0, -5.0, 0.0]))
    m = ahrs.filters.Mahony(gyr=np.zeros_like(d.gyro), acc=d.accel, frequency=20.0, q0=[1.0, 0, 0, 0])
    np.testing.assert_allclose(m.Q[-1], [1, 0, 0, 0])  # never moves: the trap our test guards against


def test_agrees_with_ahrs_mahony(swing_data) -> None:  # noqa: ANN001
    """Independent check of frames, signs and gains: ahrs 0.4.0 Mahony equals our reference with the
    explicit (lagged) error form; it lags by one sample and so fails the swing bound ours meets."""
    ahrs = pytest.importorskip("ahrs")
    d = swing_data
    kp, ki = filters.KP_MAX, filters.KI_DEFAULT
    m = ahrs.filters.Mahony(gyr=d.gyro, acc=d.accel, frequency=1.0 / d.dt, k_P=kp, k_I=ki, q0=d.q_true[0])
    lagged, _, _ = ref_pi_filter(d.gyro, d.accel, d.dt, kp, ki, q0=d.q_true[0], fault="lagged")
    e_ahrs = cv.quat_to_euler(m.Q)
    assert tilt_err_deg(e_ahrs, cv.quat_to_euler(lagged)).max() < 1e-4
    late = d.t > 10.0
    assert rmse_deg(e_ahrs[late], d.euler_true[late])[0] > SWING_BOUND_DEG * 1.5
    ours = run_cf(d.gyro, d.accel, d.dt, d.q_true[0])
    assert rmse_deg(ours[late], d.euler_true[late])[0] < SWING_BOUND_DEG


def _high_accel_data():  # noqa: ANN202
    dt, n = 0.05, 1200
    t = np.arange(n) * dt
    lin = np.zeros((n, 3))
    lin[(t % 10.0 > 5.0) & (t % 10.0 < 6.0), 0] = 1.0 * G  # 1 g East for 1 s every 10 s
    return make_imu(np.zeros((n, 3)), dt, lin_accel_n=lin, seed=2, **REALISTIC)


def test_acf_rejects_high_acceleration() -> None:
    d = _high_accel_data()
    acf = filters.AdaptiveComplementaryFilter(SIGMA_A).run(d.gyro, d.accel, d.dt)
    cf = filters.ComplementaryFilter().run(d.gyro, d.accel, d.dt)
    after = d.t >= 10.0
    assert tilt_err_deg(acf.euler, d.euler_true)[after].max() < 0.15
    assert tilt_err_deg(cf.euler, d.euler_true)[after].max() > 5.0
    high = acf.motion_class == 2
    lin_on = np.linalg.norm(d.accel_true, axis=1) > 1.2 * G
    np.testing.assert_array_equal(high, lin_on)
    assert np.all(acf.kp[high] == 0.0)
    # the bias integral is frozen while the accelerometer is rejected
    k = np.nonzero(high)[0]
    np.testing.assert_array_equal(acf.bias[k], acf.bias[k - 1])
    assert set(np.unique(acf.motion_class[1:])) <= {0, 1, 2} and np.all(cf.motion_class == -1)


def test_acf_diagnostics() -> None:
    d = _high_accel_data()
    f = filters.AdaptiveComplementaryFilter(SIGMA_A)
    r = f.run(d.gyro, d.accel, d.dt)
    alpha = np.abs(np.linalg.norm(d.accel, axis=1) / G - 1.0)
    np.testing.assert_allclose(r.alpha, alpha, rtol=1e-12)
    kp, cls = filters.adaptive_gain(alpha[1:], f.beta, f.h)
    np.testing.assert_array_equal(r.kp[1:], kp)
    np.testing.assert_array_equal(r.motion_class[1:], cls)
    assert math.isnan(r.kp[0]) and r.motion_class[0] == -1
    assert math.isclose(f.beta, 3 * (SIGMA_A / G) ** 2)
    assert (f.kp, f.alpha, f.motion_class) == (r.kp[-1], r.alpha[-1], r.motion_class[-1])


@pytest.mark.parametrize("gain", ["numpy", "kernel"])
def test_acf_kp_continuous_at_beta_and_h(gain: str) -> None:
    beta, h, kmax = 1e-4, 0.3, filters.KP_MAX

    def kp(a: float) -> float:
        if gain == "numpy":
            return float(filters.adaptive_gain(a, beta, h)[0])
        return _kernels.adaptive_gain(a, kmax, beta, h, _kernels.RULE2_TAPER)[0]

    eps = 1e-9
    slope = kmax / (h - beta)
    assert kp(beta) == kmax and abs(kp(beta + eps) - kmax) <= 1.01 * slope * eps
    assert abs(kp(h)) <= 1e-12 and kp(h + eps) == 0.0 and abs(kp(h - eps)) <= 1.01 * slope * eps
    a = np.linspace(0.0, 0.5, 5001)
    k = np.array([kp(x) for x in a])
    assert np.all(np.diff(k) <= 0) and np.max(np.abs(np.diff(k))) <= slope * (a[1] - a[0]) * 1.0001
    # the printed rule 2, 0.707 w_am (1 - 3/(10 alpha)), is negative on the whole interval (erratum 4.4)
    printed = kmax * (1.0 - 3.0 / (10.0 * a[(a > beta) & (a < h)]))
    assert np.all(printed < 0)


def test_acf_kp_continuity_through_filter() -> None:
    """Feed accelerometer magnitudes just either side of beta and h and read the gain used."""
    sigma = 0.05
    f = filters.AdaptiveComplementaryFilter(sigma)
    beta, h = f.beta, f.h
    f.update([0, 0, 0], [0, 0, G], 0.05)
    gains = {}
    for a in (beta - 1e-9, beta + 1e-9, h - 1e-9, h + 1e-9):
        f.update([0, 0, 0], [0, 0, G * (1.0 + a)], 0.05)
        gains[a] = (f.kp, f.motion_class)
    assert gains[beta - 1e-9] == (filters.KP_MAX, 0)
    assert gains[beta + 1e-9][1] == 1 and abs(gains[beta + 1e-9][0] - filters.KP_MAX) < 1e-7
    assert gains[h - 1e-9][1] == 1 and abs(gains[h - 1e-9][0]) < 1e-7
    assert gains[h + 1e-9] == (0.0, 2)


# ------------------------------------------------------------------ batch vs per sample, kernels vs reference
def _random_stream(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    gyro = rng.normal(scale=1.0, size=(n, 3))
    accel = rng.normal(size=(n, 3))
    accel *= (G * rng.uniform(0.5, 1.5, size=n) / np.linalg.norm(accel, axis=1))[:, None]
    dt = rng.uniform(0.005, 0.1, size=n)
    return gyro, accel, dt


@pytest.mark.parametrize("make", [lambda: filters.ComplementaryFilter(kp=2.0, ki=0.3),
                                  lambda: filters.AdaptiveComplementaryFilter([0.3, 0.4, 0.5])])  # fmt: skip
def test_batch_equals_per_sample(make) -> None:  # noqa: ANN001
    gyro, accel, dt = _random_stream(500, 5)
    batch = make().run(gyro, accel, dt)
    f = make()
    q = np.array([f.update(g, a, h) for g, a, h in zip(gyro, accel, dt, strict=True)])
    np.testing.assert_array_equal(batch.quaternion, q)
    # a batch split in two continues exactly
    f2 = make()
    r1 = f2.run(gyro[:123], accel[:123], dt[:123])
    r2 = f2.run(gyro[123:], accel[123:], dt[123:])
    np.testing.assert_array_equal(np.r_[r1.quaternion, r2.quaternion], batch.quaternion)
    np.testing.assert_array_equal(np.r_[r1.kp, r2.kp], batch.kp)
    np.testing.assert_array_equal(f2.bias, f.bias)
    np.testing.assert_array_equal(f2.prior_quaternion, f.prior_quaternion)


@pytest.mark.parametrize("adaptive", [False, True])
def test_kernel_equals_numpy_reference(adaptive: bool) -> None:
    """Also checks the kernel's inlined quaternion product and C_b^n row against conventions.py."""
    rng = np.random.default_rng(11)
    n = 400
    gyro, accel, _ = _random_stream(n, 6)
    dt = 0.02
    q0 = cv.canonical(rng.normal(size=4))
    q0 /= np.linalg.norm(q0)
    kp, ki = 1.3, 0.4
    if adaptive:
        f = filters.AdaptiveComplementaryFilter(0.4, kp_max=kp, ki=ki, initial_quaternion=q0)
        ref = ref_pi_filter(gyro, accel, dt, kp, ki, q0=q0, adaptive=True, beta=f.beta, h=f.h)
    else:
        f = filters.ComplementaryFilter(kp=kp, ki=ki, initial_quaternion=q0)
        ref = ref_pi_filter(gyro, accel, dt, kp, ki, q0=q0)
    r = f.run(gyro, accel, dt)
    np.testing.assert_allclose(r.quaternion * np.sign(r.quaternion @ [1, 0, 0, 0])[:, None],
                               cv.canonical(ref[0]), atol=1e-12)  # fmt: skip
    np.testing.assert_allclose(r.bias, ref[1], atol=1e-12)
    np.testing.assert_allclose(r.kp[1:], ref[2][1:], atol=1e-15)


def test_scalar_dt_equals_array_dt_and_prior() -> None:
    gyro, accel, _ = _random_stream(200, 7)
    a = filters.ComplementaryFilter().run(gyro, accel, 0.01)
    f = filters.ComplementaryFilter()
    b = f.run(gyro, accel, np.full(200, 0.01))
    np.testing.assert_array_equal(a.quaternion, b.quaternion)
    # prior = gyro-only prediction from the previous posterior with the previous bias
    prior = filters.exp_step(b.quaternion[-2], gyro[-1] - b.bias[-2], 0.01)
    np.testing.assert_allclose(f.prior_quaternion, prior, atol=1e-15)
    assert not np.allclose(f.prior_quaternion, f.quaternion, atol=1e-9)


# ------------------------------------------------------------------ initialisation, reset, validation
def test_initialisation_from_accel_and_given_quaternion() -> None:
    d = static(duration=1.0, euler0=np.deg2rad([12.0, -7.0, 40.0]))
    r = filters.ComplementaryFilter().run(d.gyro, d.accel, d.dt)
    np.testing.assert_allclose(r.euler[0], np.deg2rad([12.0, -7.0, 0.0]), atol=1e-12)
    q0 = d.q_true[0]
    f = filters.AdaptiveComplementaryFilter(0.01, initial_quaternion=q0)
    np.testing.assert_allclose(f.update(d.gyro[0], d.accel[0], d.dt), q0)
    np.testing.assert_allclose(f.euler, d.euler_true[0], atol=1e-12)
    assert f.initialised
    f.reset()
    assert not f.initialised
    np.testing.assert_array_equal(f.run(d.gyro, d.accel, d.dt).quaternion,
                                  filters.AdaptiveComplementaryFilter(0.01, initial_quaternion=q0)
                                  .run(d.gyro, d.accel, d.dt).quaternion)  # fmt: skip


def test_zero_norm_accel_sample_skips_correction() -> None:
    f = filters.ComplementaryFilter()
    f.update([0, 0, 0], [0, 0, G], 0.05)
    q = f.update([0.1, 0, 0], [0, 0, 0], 0.05)
    np.testing.assert_allclose(q, filters.exp_step([1, 0, 0, 0], [0.1, 0, 0], 0.05), atol=1e-15)
    assert np.all(np.isfinite(q)) and np.all(f.error == 0.0)


@pytest.mark.parametrize(
    ("call", "exc"),
    [
        (lambda: filters.ComplementaryFilter(kp=-1.0), ValueError),
        (lambda: filters.ComplementaryFilter(ki=float("nan")), ValueError),
        (lambda: filters.ComplementaryFilter(kp="a"), TypeError),
        (lambda: filters.ComplementaryFilter(initial_quaternion=[1, 1, 0, 0]), ValueError),
        (lambda: filters.ComplementaryFilter(initial_quaternion=[1, 0, 0]), ValueError),
        (lambda: filters.AdaptiveComplementaryFilter(-0.1), ValueError),
        (lambda: filters.AdaptiveComplementaryFilter(10.0), ValueError),  # beta >= h
        (lambda: filters.AdaptiveComplementaryFilter(0.01, h=0.0), ValueError),
        (lambda: filters.ComplementaryFilter().run(np.zeros((5, 3)), np.zeros((4, 3)), 0.1), ValueError),
        (lambda: filters.ComplementaryFilter().run(np.zeros((5, 2)), np.zeros((5, 2)), 0.1), ValueError),
        (lambda: filters.ComplementaryFilter().run(np.zeros((5, 3)), np.ones((5, 3)), -0.1), ValueError),
        (lambda: filters.ComplementaryFilter().run(np.zeros((5, 3)), np.ones((5, 3)), [1] * 4), ValueError),
        # an all-zero accelerometer no longer raises: the filter waits, flagged UNINITIALISED
        # (tests/test_filters_hostile.py)
        (lambda: filters.ComplementaryFilter().update([0, 0, 0], [0, 0, 1], 0.0), ValueError),
        (lambda: filters.ComplementaryFilter().update([0, 0], [0, 0, 1], 0.1), ValueError),
    ],
)
def test_parameter_validation(call, exc) -> None:  # noqa: ANN001
    with pytest.raises(exc):
        call()


# ------------------------------------------------------------------ exact quantities (issue 28: mutants)
@pytest.mark.parametrize("accel", [(7.5, 0.0, 10.0), (0.0, 4.5, 6.0)], ids=["above_1g", "below_1g"])
def test_acf_class_at_alpha_exactly_h_is_low_with_the_integral_acting(accel: tuple[float, ...]) -> None:
    """Rule 2's upper bound is closed (``beta < alpha <= h``): at ``alpha == h`` exactly the ACF is
    in class 1, uses the accelerometer (``kp = 0`` there, so no ACCEL_REJECTED flag) and its bias
    integral acts -- as the vectorised reference ``filters.adaptive_gain`` says. ``|a| = 12.5`` and
    ``7.5`` m/s^2 with ``g = 10``: ``alpha = 0.25 = h`` exactly in floating point. Catches
    ``alpha <= h`` read as ``alpha < h`` in the kernel (class 2, accelerometer rejected, integral
    frozen on that sample)."""
    g, h = 10.0, 0.25
    f = filters.AdaptiveComplementaryFilter(0.01, h=h, gravity=g, initial_quaternion=[1.0, 0.0, 0.0, 0.0])
    n = 4
    r = f.run(np.zeros((n, 3)), np.tile(accel, (n, 1)), 0.01)
    assert np.all(r.alpha[1:] == h)  # the premise: the boundary hit exactly
    kp_ref, cls_ref = filters.adaptive_gain(r.alpha[1:], f.beta, f.h)
    assert np.all(cls_ref == 1) and np.all(kp_ref == 0.0)
    np.testing.assert_array_equal(r.motion_class[1:], cls_ref)
    np.testing.assert_array_equal(r.kp[1:], kp_ref)
    assert not np.any(r.flags[1:] & filters.Flag.ACCEL_REJECTED)
    # the integral acts on every boundary sample: the bias moves each step (frozen would repeat it)
    assert np.all(np.abs(np.diff(r.bias[:, :2], axis=0)).sum(axis=1) > 1e-6)


@pytest.mark.parametrize("dt", [0.01, 0.002])
def test_one_correction_step_is_eq_8_9_with_dt(dt: float) -> None:
    """One PI step from a known 5 deg roll error, gyro zero, computed independently: the error
    ``e = a/|a| x v(q)`` (``v`` the third row of ``C_b^n``), the bias integral
    ``b1 = -ki e dt`` and the posterior ``q ⊗ exp((kp + ki dt) e dt)`` (scipy's rotation vector).
    Catches a bias integral without ``dt`` (``b1`` off by ``1/dt``: 100x and 500x here) and a
    correction gain or step without its ``dt``."""
    from scipy.spatial.transform import Rotation

    kp, ki = 1.3, 0.4
    q0 = cv.euler_to_quat(np.deg2rad([5.0, 0.0, 0.0]))
    f = filters.ComplementaryFilter(kp=kp, ki=ki, initial_quaternion=q0)
    accel = np.tile([0.0, 0.0, G], (2, 1))
    r = f.run(np.zeros((2, 3)), accel, np.array([0.05, dt]))  # row 0 initialises, row 1 corrects
    e = np.cross(accel[1] / np.linalg.norm(accel[1]), cv.quat_to_dcm(q0)[2])
    assert np.linalg.norm(e) > 0.08  # sin(5 deg): a real error to integrate
    np.testing.assert_allclose(r.bias[1], -ki * e * dt, rtol=1e-12, atol=0)
    np.testing.assert_allclose(f.error, e, rtol=1e-12, atol=1e-15)
    # scipy's rotation vector (sin, cos) and product against the kernel's exp_step: a few dozen
    # roundings of unit values, so 1e-14 (the missing dt moves the posterior by about 3e-4)
    rot = Rotation.from_quat(q0, scalar_first=True) * Rotation.from_rotvec((kp + ki * dt) * e * dt)
    np.testing.assert_allclose(cv.canonical(r.quaternion[1]), cv.canonical(rot.as_quat(scalar_first=True)),
                               rtol=0, atol=1e-14)  # fmt: skip
