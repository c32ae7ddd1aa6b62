"""RLSDenoiser and RandomWeightedRLSDenoiser (eq. (12)-(21)) on synthetic signals.

==========================================  =====================================  =========================
test                                        bound                                  faults it catches
==========================================  =====================================  =========================
constant + white noise, w(0) = 0, M=1,2,4,8  RMSE ratio within 0.05 of 1/sqrt(M)    disabled update (ratio
                                                                                   10), flipped sign,
                                                                                   swapped axes
noise-free sinusoidal rate (swing gyro)     max error < 5e-5 rad/s after 30 s      output one sample late
                                                                                   (1e-3 rad/s), disabled
                                                                                   update, flipped sign
==========================================  =====================================  =========================
"""

from __future__ import annotations

import numpy as np
import pytest

import filters

pytestmark = pytest.mark.numeric

try:
    from test_filters_synthetic import REALISTIC, ref_rls, swing
except ImportError:  # pragma: no cover
    from tests.test_filters_synthetic import REALISTIC, ref_rls, swing

C = np.array([0.05, -0.03, 0.02])  # rad/s (SNR >= 10: the predictor's shrinkage is negligible)
SIGMA = 0.002  # rad/s


def _constant(n: int = 8000, seed: int = 0) -> np.ndarray:
    return C + SIGMA * np.random.default_rng(seed).standard_normal((n, 3))


def _ratio(y: np.ndarray, data: np.ndarray, start: int = 2000) -> np.ndarray:
    return np.sqrt(np.mean((y[start:] - C) ** 2, axis=0) / np.mean((data[start:] - C) ** 2, axis=0))


@pytest.mark.parametrize("order", [1, 2, 4, 8])
def test_rmse_reduction_consistent_with_order(order: int) -> None:
    """A predictor over M past samples of a constant + white noise averages them: RMSE / sqrt(M)."""
    data = _constant()
    den = filters.RLSDenoiser(order, 0.999, initial_weights=np.zeros(order))
    r = _ratio(den.run(data), data)
    assert np.all(np.abs(r - 1.0 / np.sqrt(order)) < 0.05), r
    np.testing.assert_allclose(den.weights, 1.0 / order, atol=0.1)


@pytest.mark.parametrize("fault", ["no_update", "flip_sign", "swap_axes"])
def test_rmse_bound_catches(fault: str) -> None:
    data = _constant(3000)
    y = ref_rls(data, 4, 0.999, 1e4, 1e8, w0=np.zeros(4), fault=fault)
    r = _ratio(y, data, 1000)
    assert np.any(np.abs(r - 0.5) >= 0.05), r


def _sine(n: int = 1200) -> np.ndarray:
    d = swing(duration=n / 20.0)
    return d.gyro_true  # 5 deg/s peak on y, zero on x and z


def test_tracks_noise_free_rate_without_lag() -> None:
    """An order >= 2 predictor is exact on a sinusoid: no lag, so a one-sample delay is visible."""
    g = _sine()
    y = filters.RLSDenoiser(4, 0.995).run(g)
    assert np.abs(y[600:] - g[600:]).max() < 5e-5


@pytest.mark.parametrize("fault", ["delay", "no_update", "flip_sign"])
def test_tracking_bound_catches(fault: str) -> None:
    g = _sine()
    good = filters.RLSDenoiser(4, 0.995).run(g)
    np.testing.assert_allclose(ref_rls(g, 4, 0.995, 1e4, 1e8), good, atol=1e-9)
    y = ref_rls(g, 4, 0.995, 1e4, 1e8, fault=fault)
    assert np.abs(y[600:] - g[600:]).max() > 5e-5


# ------------------------------------------------------------------ RW-RLS
def test_dirichlet_draws_are_numpy_dirichlet() -> None:
    """Normalised standard exponentials from a seeded Generator are numpy's Dirichlet(1,...,1) draws."""
    e = np.random.default_rng(42).standard_exponential((100, 20))
    v = np.random.default_rng(42).dirichlet(np.ones(20), size=100)
    np.testing.assert_allclose(e / e.sum(axis=1, keepdims=True), v, atol=1e-15)


def test_rwrls_deterministic_for_a_seed() -> None:
    data = _constant(3000)
    a = filters.RandomWeightedRLSDenoiser(seed=7).run(data)
    b = filters.RandomWeightedRLSDenoiser(seed=7).run(data)
    c = filters.RandomWeightedRLSDenoiser(seed=8).run(data)
    d = filters.RandomWeightedRLSDenoiser(seed=np.random.default_rng(7)).run(data)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, d)
    assert not np.array_equal(a, c)
    f = filters.RandomWeightedRLSDenoiser(seed=7)
    f.run(data[:100])
    f.reset()
    np.testing.assert_array_equal(f.run(data), a)


def test_rwrls_equals_numpy_reference() -> None:
    rng = np.random.default_rng(3)
    data = rng.normal(size=(600, 3)) * 0.05 + np.sin(np.arange(600) * 0.1)[:, None]
    expo = np.random.default_rng(5).standard_exponential((600, 10))
    den = filters.RandomWeightedRLSDenoiser(
        3, 0.98, window=10, seed=5, p0=50.0, trace_max=1e3, reading="e_star_in_update"
    )
    np.testing.assert_allclose(den.run(data), ref_rls(data, 3, 0.98, 50.0, 1e3, expo=expo), atol=1e-10)
    # eq. (15) errors kept newest first
    assert den.error_window.shape == (3, 10)


def test_rwrls_lowers_noise_of_a_constant() -> None:
    """eq. (21) in eq. (16): RW-RLS still averages the noise, though less than RLS in this reading."""
    data = _constant()
    rw = _ratio(filters.RandomWeightedRLSDenoiser(4, 0.999, window=20, seed=1).run(data), data)
    rls = _ratio(filters.RLSDenoiser(4, 0.999).run(data), data)
    assert np.all(rw < 0.8), rw
    assert np.all(rls < rw)  # recorded finding: the stale windowed error adds weight jitter


def test_rwrls_window_one_is_rls() -> None:
    data = _constant(2000)
    np.testing.assert_allclose(
        filters.RandomWeightedRLSDenoiser(window=1, reading="e_star_in_update").run(data),
        filters.RLSDenoiser().run(data),
        atol=1e-15,
    )


def test_rls_equals_numpy_reference_random_inputs() -> None:
    rng = np.random.default_rng(9)
    data = rng.normal(size=(500, 3))
    np.testing.assert_allclose(filters.RLSDenoiser(5, 0.97, p0=10.0, trace_max=200.0).run(data),
                               ref_rls(data, 5, 0.97, 10.0, 200.0), atol=1e-10)  # fmt: skip


@pytest.mark.parametrize(
    "make",
    [
        lambda: filters.RLSDenoiser(4, 0.99),
        lambda: filters.RandomWeightedRLSDenoiser(4, 0.99, window=20, seed=1),
    ],
)
def test_batch_equals_per_sample(make) -> None:  # noqa: ANN001
    data = _constant(16384 + 300, seed=4)  # crosses a chunk of pre-drawn weights
    batch = make().run(data)
    f = make()
    per = np.array([f.update(row) for row in data])
    np.testing.assert_array_equal(batch, per)
    g = make()
    split = np.r_[g.run(data[:5000]), g.run(data[5000:])]
    np.testing.assert_array_equal(split, batch)
    np.testing.assert_array_equal(g.covariance, f.covariance)
    np.testing.assert_array_equal(g.weights, f.weights)


# ------------------------------------------------------------------ covariance wind-up guard
def _assert_spd(p: np.ndarray) -> None:
    assert np.all(np.isfinite(p))
    np.testing.assert_array_equal(p, np.swapaxes(p, -1, -2))
    assert np.all(np.linalg.eigvalsh(p) > 0.0)


@pytest.mark.parametrize("cls", [filters.RLSDenoiser, filters.RandomWeightedRLSDenoiser])
def test_covariance_guard_on_long_static_run(cls: type) -> None:
    """1e6 samples of a quantised static gyro (constant: no excitation) with lambda = 0.99."""
    n = 1_000_000
    den = cls(4, 0.99)
    data = np.tile([1e-3, -2e-3, 0.0], (n, 1))
    y = den.run(data)
    p = den.covariance
    _assert_spd(p)
    tr = np.trace(p, axis1=1, axis2=2)
    assert np.all(tr <= 1e8 * (1 + 1e-12)) and np.all(tr > 0.99e8)  # the guard is what holds it
    np.testing.assert_allclose(y[-1], data[-1], atol=1e-12)
    assert np.all(np.isfinite(den.weights))


def test_covariance_stays_spd_with_realistic_static_noise() -> None:
    n = 1_000_000  # 14 h at 20 Hz; truth is zero rate
    rng = np.random.default_rng(2)
    gyro = np.asarray(REALISTIC["gyro_bias"]) + REALISTIC["gyro_noise"] * rng.standard_normal((n, 3))
    den = filters.RLSDenoiser(4, 0.995)
    y = den.run(gyro)
    _assert_spd(den.covariance)
    assert np.all(np.isfinite(y))
    assert np.all(np.sqrt(np.mean(y**2, axis=0)) < np.sqrt(np.mean(gyro**2, axis=0)))


# ------------------------------------------------------------------ API
def test_state_and_reset() -> None:
    den = filters.RLSDenoiser(3, n_axes=2)
    y0 = den.update([1.0, 2.0])
    np.testing.assert_array_equal(y0, [1.0, 2.0])  # x(0) pre-filled with the first sample
    assert den.n_samples == 1 and den.regressor.shape == (2, 3) and den.covariance.shape == (2, 3, 3)
    den.reset()
    assert den.n_samples == 0
    np.testing.assert_array_equal(den.weights, np.full((2, 3), 1 / 3))


@pytest.mark.parametrize(
    ("call", "exc"),
    [
        (lambda: filters.RLSDenoiser(0), ValueError),
        (lambda: filters.RLSDenoiser(2.5), TypeError),
        (lambda: filters.RLSDenoiser(4, 1.01), ValueError),
        (lambda: filters.RLSDenoiser(4, 0.0), ValueError),
        (lambda: filters.RLSDenoiser(4, p0=-1.0), ValueError),
        (lambda: filters.RLSDenoiser(4, p0=10.0, trace_max=5.0), ValueError),
        (lambda: filters.RLSDenoiser(4, initial_weights=[1.0, 2.0]), ValueError),
        (lambda: filters.RandomWeightedRLSDenoiser(window=0), ValueError),
        (lambda: filters.RandomWeightedRLSDenoiser(seed="x"), TypeError),
        (lambda: filters.RLSDenoiser().run(np.zeros((4, 2))), ValueError),
        (lambda: filters.RLSDenoiser().update([1.0, 2.0]), ValueError),
    ],
)
def test_parameter_validation(call, exc) -> None:  # noqa: ANN001
    with pytest.raises(exc):
        call()


def test_rwrls_bias_correction_adds_the_windowed_error() -> None:
    """``reading="e_star_bias_correction"``: eq. (16) is the plain RLS recursion, and the output is
    ``y(n) + e*(n)`` with ``e*`` eq. (21) over the plain RLS's own a-priori errors ``e = d - y``,
    the Dirichlet weights ``v`` those of the same seed (newest error first). Computed here from the
    numpy reference RLS. Catches the correction's sign (``y - e*``: off by ``2 e*``, about the
    noise level), e* of the wrong errors (``y - d``) and a window or weight order off by one."""
    rng = np.random.default_rng(3)
    n, order, lam, nwin = 600, 3, 0.98, 10
    data = rng.normal(size=(n, 3)) * 0.05 + np.sin(np.arange(n) * 0.1)[:, None]
    den = filters.RandomWeightedRLSDenoiser(
        order, lam, window=nwin, seed=5, p0=50.0, trace_max=1e3, reading="e_star_bias_correction"
    )
    out = den.run(data)
    y = ref_rls(data, order, lam, 50.0, 1e3)  # the plain RLS: eq. (16) with e(n)
    err = data - y
    v = np.random.default_rng(5).standard_exponential((n, nwin))
    e_star = np.empty_like(data)
    for k in range(n):
        m = min(k + 1, nwin)
        window = err[k - np.arange(m)]  # newest first
        e_star[k] = v[k, :m] @ window / v[k, :m].sum()
    assert np.abs(e_star[50:]).mean() > 0.005  # the premise: a correction well above the tolerance
    np.testing.assert_allclose(out, y + e_star, rtol=0, atol=1e-10)


def test_divergence_monitor_tracks_the_input_mean_and_variance() -> None:
    """The divergence test compares the output error power with the input's variance (design.md
    4.5); its exponentially weighted mean and variance (weight 1 / divergence_window, started at
    the first sample) and error power are computed here by the textbook recursion from the input
    and the denoiser's own output. A mean of 1 rad/s and sigma 0.1 make a sign error in the
    deviation (``d + mean``) move the variance by orders of magnitude."""
    from filters import _rls_kernels as rk

    data = 1.0 + 0.1 * np.random.default_rng(6).standard_normal((1500, 3))
    den = filters.RLSDenoiser(4, 0.995, divergence_window=50)
    y = den.run(data)
    a = 1.0 / 50
    mean, var, power = data[0].copy(), np.zeros(3), (y[0] - data[0]) ** 2
    for d, out in zip(data[1:], y[1:], strict=True):
        delta = d - mean
        mean, var = mean + a * delta, (1.0 - a) * (var + a * delta * delta)
        power = power + a * ((out - d) ** 2 - power)
    mon = den._mon
    np.testing.assert_allclose(mon[:, rk.MON_MEAN], mean, rtol=1e-12)
    np.testing.assert_allclose(mon[:, rk.MON_VAR], var, rtol=1e-9)
    np.testing.assert_allclose(mon[:, rk.MON_ERR_POW], power, rtol=1e-9)
    assert np.all(np.abs(var - 0.01) < 0.005)  # the premise: about sigma^2


def test_a_step_that_loses_positive_definiteness_reinitialises_the_axis() -> None:
    """The Cholesky guard of a badly conditioned step (``x^T P x > 1e8 lambda``, issue 28's last RLS
    survivor): with P(0) = 1e6 I and a regressor of 1000 rad/s samples the exact update of eq. (17)
    (rational arithmetic, no rounding) leaves a second Cholesky pivot below 1e-10 of the largest
    diagonal entry, so the kernel must refuse the step and re-initialise the axis on each sample."""
    from fractions import Fraction

    from filters._rls_kernels import _RLS_CHECK_QUAD, _RLS_PIVOT_MIN

    p0, lam, s = Fraction(10**6), Fraction(995, 1000), Fraction(1000)
    x = (s, s)
    quad = p0 * (x[0] ** 2 + x[1] ** 2)
    assert quad > _RLS_CHECK_QUAD * lam  # the badly conditioned branch
    p = [[(p0 * (i == j) - p0 * x[i] * p0 * x[j] / (lam + quad)) / lam for j in range(2)] for i in range(2)]
    pivot2 = p[1][1] - p[0][1] ** 2 / p[0][0]
    assert pivot2 > 0 and pivot2 / max(p[0][0], p[1][1]) < Fraction(_RLS_PIVOT_MIN)  # PD, but not usable
    d = filters.RLSDenoiser(order=2, forgetting=0.995, p0=1e6)
    out = d.run(np.full((3, 3), 1000.0))
    # every sample: the regressor starts filled with the first sample, so its update is this step too
    assert d.n_resets.tolist() == [3, 3, 3]
    assert np.array_equal(out, np.full((3, 3), 1000.0))  # a re-initialised axis outputs the sample
    assert np.array_equal(d.covariance, np.broadcast_to(1e6 * np.eye(2), (3, 2, 2)))
