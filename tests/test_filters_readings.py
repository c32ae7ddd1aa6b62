"""Readings of the paper's ambiguous equations (issue 10): each option against a plain implementation.

Every reading of RLS (eq. (13): a-priori / a-posteriori output; regressor with / without a constant
term), RW-RLS (eq. (20)-(21): e* in eq. (16) or as a bias correction of the output; Dirichlet or
uniform weights), the ACF's beta (eq. (11)) and rule 2 is compared with a straightforward numpy
implementation written here, on short streams; ``update()`` equals ``run()`` for each. Also: the
shrinkage ratio ``sqrt(M (1 - lambda) / (1 + lambda))`` at zero truth, the divergence flag, the
hostile-input policy object and the paper CF.
"""

from __future__ import annotations

import itertools
import math
import warnings

import numpy as np
import pytest

import filters
from filters import InputPolicy, _kernels
from filters.rls import DivergenceWarning

pytestmark = pytest.mark.numeric

N = 200
G = 9.80665


def _stream(n: int = N, seed: int = 0) -> np.ndarray:
    """Constant + slow sine + white noise on 3 axes (rad/s)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.05
    base = np.array([0.01, -0.02, 0.0]) + np.outer(np.sin(0.5 * t), [0.0, 0.08, 0.01])
    return base + 0.002 * rng.standard_normal((n, 3))


def plain_rls(
    data: np.ndarray,
    order: int,
    lam: float,
    p0: float,
    *,
    output: str = "a_priori",
    constant: bool = False,
    reading: str = "rls",
    weights: np.ndarray | None = None,
) -> np.ndarray:
    """Per-axis RLS predictor, eq. (13)-(17), written plainly with numpy (no trace cap reached here).

    ``reading``: ``"rls"``, ``"e_star_in_update"`` (e* of eq. (21) in eq. (16)) or
    ``"e_star_bias_correction"`` (eq. (16) with e(n), output + e*); ``weights`` (n, N): raw weights
    of eq. (21) (normalised over the filled window).
    """
    n, na = data.shape
    m = order + int(constant)
    out = np.empty_like(data)
    for a in range(na):
        w = np.zeros(m)
        w[:order] = 1.0 / order
        p = p0 * np.eye(m)
        lags = np.full(order, data[0, a])
        errs: list[float] = []
        for k in range(n):
            d = data[k, a]
            x = np.concatenate([lags, [1.0]]) if constant else lags.copy()
            y = w @ x  # eq. (13)
            e = d - y  # eq. (15)
            e_star = 0.0
            if reading != "rls":
                errs = [e, *errs][: weights.shape[1]]
                v = weights[k, : len(errs)]
                e_star = float(v @ np.array(errs) / v.sum())  # eq. (21)
            k_gain = p @ x / (lam + x @ p @ x)  # eq. (14)
            w = w + k_gain * (e_star if reading == "e_star_in_update" else e)  # eq. (16)
            p = (p - np.outer(k_gain, x @ p)) / lam  # eq. (17), corrected
            o = w @ x if output == "a_posteriori" else y
            out[k, a] = o + (e_star if reading == "e_star_bias_correction" else 0.0)
            lags = np.concatenate([[d], lags[:-1]])
    return out


def _update_rows(den: filters.RLSDenoiser, data: np.ndarray) -> np.ndarray:
    den.reset()
    return np.array([den.update(row) for row in data])


# ------------------------------------------------------------------------------------------ RLS
@pytest.mark.parametrize("output,constant", list(itertools.product(filters.rls.RLS_OUTPUTS, [False, True])))
def test_rls_readings_equal_plain_implementation(output: str, constant: bool) -> None:
    data = _stream()
    den = filters.RLSDenoiser(4, 0.98, p0=100.0, output=output, constant_term=constant)
    y = den.run(data)
    ref = plain_rls(data, 4, 0.98, 100.0, output=output, constant=constant)
    np.testing.assert_allclose(y, ref, rtol=1e-9, atol=1e-14)
    np.testing.assert_array_equal(_update_rows(den, data), y)
    assert den.weights.shape == (3, 4 + int(constant))
    assert den.readings == {"output": output, "constant_term": constant}


def test_rls_readings_differ() -> None:
    """The readings are not the same filter in disguise."""
    data = _stream()
    outs = [
        filters.RLSDenoiser(4, 0.98, p0=100.0, output=o, constant_term=c).run(data)
        for o, c in itertools.product(filters.rls.RLS_OUTPUTS, [False, True])
    ]
    for a, b in itertools.combinations(outs, 2):
        assert np.max(np.abs(a[50:] - b[50:])) > 1e-5


def test_default_rls_reading_is_today() -> None:
    data = _stream()
    np.testing.assert_array_equal(
        filters.RLSDenoiser().run(data), filters.RLSDenoiser(output="a_priori", constant_term=False).run(data)
    )


@pytest.mark.parametrize(
    "order,lam", [(4, 0.995), (2, 0.99), (4, 0.98)], ids=["M4-l0.995", "M2-l0.99", "M4-l0.98"]
)
def test_shrinkage_ratio_at_zero_truth(order: int, lam: float) -> None:
    """Zero true rate, white error: the output is the weights' jitter, ratio sqrt(M(1-lambda)/(1+lambda)).

    Not 1/sqrt(M) (what "weights tend to 1/M" would give): the predictor shrinks towards zero.
    """
    d = np.random.default_rng(3).standard_normal((30000, 3))
    y = filters.RLSDenoiser(order, lam, p0=100.0).run(d)[3000:]
    ratio = float(np.sqrt(np.mean(y**2) / np.mean(d[3000:] ** 2)))
    expected = math.sqrt(order * (1.0 - lam) / (1.0 + lam))
    assert abs(ratio / expected - 1.0) < 0.06, (ratio, expected)
    assert ratio < 0.6 / math.sqrt(order)  # far from the "averaging" value 1/sqrt(M)
    assert np.all(np.abs(filters.RLSDenoiser(order, lam, p0=100.0).run(d)[-1]) < 1.0)


# ------------------------------------------------------------------------------------------ RW-RLS
@pytest.mark.parametrize(
    "reading,error_weights",
    list(itertools.product(filters.rls.RWRLS_READINGS, ["dirichlet", "uniform"])),
)
def test_rwrls_readings_equal_plain_implementation(reading: str, error_weights: str) -> None:
    data = _stream()
    win = 10
    den = filters.RandomWeightedRLSDenoiser(
        4, 0.98, window=win, seed=7, p0=100.0, reading=reading, error_weights=error_weights
    )
    y = den.run(data)
    if error_weights == "dirichlet":
        raw = np.random.default_rng(7).standard_exponential((N, win))  # one block: the same draws
    else:
        raw = np.ones((N, win))
    ref = plain_rls(data, 4, 0.98, 100.0, reading=reading, weights=raw)
    np.testing.assert_allclose(y, ref, rtol=1e-9, atol=1e-14)
    np.testing.assert_array_equal(_update_rows(den, data), y)
    assert den.readings["reading"] == reading and den.readings["error_weights"] == error_weights


def test_rwrls_bias_correction_output_is_rls_plus_e_star() -> None:
    """e_star_bias_correction keeps the plain RLS recursion: its weights equal RLS's, output = RLS + e*."""
    data = _stream()
    rls = filters.RLSDenoiser(4, 0.98, p0=100.0)
    y_rls = rls.run(data)
    rw = filters.RandomWeightedRLSDenoiser(
        4, 0.98, window=1, seed=0, p0=100.0, reading="e_star_bias_correction"
    )
    y = rw.run(data)
    np.testing.assert_array_equal(rw.weights, rls.weights)
    # window 1: e* = e(n) = d - y, so the corrected output is the measurement itself
    np.testing.assert_allclose(y, data, rtol=0, atol=1e-15)
    assert np.max(np.abs(y_rls - data)) > 1e-4


def test_default_rwrls_reading_is_the_bias_correction() -> None:
    """Default: e* as a bias correction of the ordinary RLS (the least-squares-preserving reading)."""
    data = _stream()
    a = filters.RandomWeightedRLSDenoiser(seed=2).run(data)
    b = filters.RandomWeightedRLSDenoiser(
        seed=2, reading="e_star_bias_correction", error_weights="dirichlet"
    ).run(data)
    np.testing.assert_array_equal(a, b)
    c = filters.RandomWeightedRLSDenoiser(seed=2, reading="e_star_in_update").run(data)
    assert not np.array_equal(a, c)


def test_bad_reading_names_are_refused() -> None:
    with pytest.raises(ValueError, match="reading"):
        filters.RandomWeightedRLSDenoiser(reading="e_star")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="error_weights"):
        filters.RandomWeightedRLSDenoiser(error_weights="flat")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="output"):
        filters.RLSDenoiser(output="posterior")  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------------ divergence
def plain_divergence(data: np.ndarray, out: np.ndarray, window: int, ratio: float) -> np.ndarray:
    """The divergence test written plainly: EW mean/variance of d, EW power of out - d (per axis)."""
    a = 1.0 / window
    flags = np.zeros(data.shape[0], dtype=bool)
    for ax in range(data.shape[1]):
        mean = var = pow_ = 0.0
        for k in range(data.shape[0]):
            d, err = data[k, ax], out[k, ax] - data[k, ax]
            if k == 0:
                mean, var, pow_ = d, 0.0, err * err
            else:
                delta = d - mean
                mean += a * delta
                var = (1 - a) * (var + a * delta * delta)
                pow_ += a * (err * err - pow_)
            if k + 1 > window and pow_ > ratio * max(var, 1e-12 * mean * mean):
                flags[k] = True
    return flags


def test_divergence_flagged_on_a_diverging_setting() -> None:
    d = 1e-3 * np.random.default_rng(1).standard_normal((4000, 3))
    with pytest.warns(DivergenceWarning, match="forgetting"):
        den = filters.RandomWeightedRLSDenoiser(8, 0.8, window=20, seed=1, reading="e_star_in_update")
    y = den.run(d)
    flagged = (den.last_flags & filters.Flag.DENOISER_DIVERGED) != 0
    assert flagged.mean() > 0.5 and np.all(den.n_diverged > 1000)
    np.testing.assert_array_equal(flagged, plain_divergence(d, y, 100, 9.0))
    assert np.sqrt(np.mean(y[2000:] ** 2)) > 10 * 1e-3  # it does amplify
    den.reset()
    rows = [den.update(r) for r in d[:300]]
    np.testing.assert_array_equal(np.array(rows), y[:300])
    assert den.flags == filters.Flag(int(den.last_flags[-1]))


@pytest.mark.parametrize("make", ["rls", "rwrls"])
def test_divergence_not_flagged_on_defaults(make: str) -> None:
    rng = np.random.default_rng(2)
    static = 1e-3 * rng.standard_normal((6000, 3))
    t = np.arange(6000) * 0.05
    swing = static + np.outer(np.deg2rad(5.0) * np.cos(0.25 * t), [0.0, 1.0, 0.0])
    for data in (static, swing, static + 0.01):
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # the defaults do not warn either
            den = filters.RLSDenoiser() if make == "rls" else filters.RandomWeightedRLSDenoiser(seed=0)
        den.run(data)
        assert not den.last_flags.any() and not den.n_diverged.any()


def test_pipeline_carries_the_divergence_flag() -> None:
    rng = np.random.default_rng(1)
    n = 3000
    gyro = 1e-3 * rng.standard_normal((n, 3))
    accel = np.tile([0.0, 0.0, G], (n, 1)) + 0.01 * rng.standard_normal((n, 3))
    with pytest.warns(DivergenceWarning):
        den = filters.RandomWeightedRLSDenoiser(8, 0.8, seed=1, reading="e_star_in_update")
    res = filters.Pipeline(filters.ComplementaryFilter(), den).run(gyro, accel, 0.05)
    bit = filters.Flag.DENOISER_DIVERGED
    np.testing.assert_array_equal((res.attitude.flags & bit) != 0, (den.last_flags & bit) != 0)
    assert ((res.attitude.flags & bit) != 0).any()


# ------------------------------------------------------------------------------------------ ACF
ALPHAS = np.array([0.0005, 0.01, 0.1, 0.2, 0.29, 0.35, 0.45])


@pytest.mark.parametrize("rule2", ["taper", "taper_h", "printed"])
def test_rule2_readings_at_chosen_alphas(rule2: str) -> None:
    beta, h, km = 0.001, 0.5, filters.KP_MAX
    expected = {
        "taper": [km if a <= beta else km * (h - a) / (h - beta) for a in ALPHAS],
        "taper_h": [km if a <= beta else km * (1 - a / h) for a in ALPHAS],
        "printed": [km if a <= beta else max(0.0, km * (1 - 3 / (10 * a))) for a in ALPHAS],
    }[rule2]
    kp, cls = filters.adaptive_gain(ALPHAS, beta, h, rule2=rule2)
    np.testing.assert_allclose(kp, expected, rtol=1e-15)
    code = filters.gains.rule2_index(rule2)
    kern = [_kernels.adaptive_gain(a, km, beta, h, code)[0] for a in ALPHAS]
    np.testing.assert_array_equal(kern, kp)
    np.testing.assert_array_equal(cls, [0, 1, 1, 1, 1, 1, 1])


def test_rule2_printed_is_zero_on_the_papers_interval_and_taper_h_is_continuous_at_h() -> None:
    beta, h = 1e-4, 0.3
    alpha = np.linspace(2e-4, 0.3, 50)
    assert np.all(filters.adaptive_gain(alpha, beta, h, rule2="printed")[0] == 0.0)
    kp_h = filters.adaptive_gain(np.array([h, h + 1e-12]), beta, h, rule2="taper_h")[0]
    assert abs(kp_h[0]) < 1e-12 and kp_h[1] == 0.0
    # the two tapers differ by at most kp_max beta / h
    d = filters.adaptive_gain(alpha, beta, h)[0] - filters.adaptive_gain(alpha, beta, h, rule2="taper_h")[0]
    assert np.max(np.abs(d)) <= filters.KP_MAX * beta / h * (1 + 1e-9)


@pytest.mark.parametrize("rule2", ["taper", "taper_h", "printed"])
def test_acf_uses_its_rule2_reading(rule2: str) -> None:
    rng = np.random.default_rng(4)
    n = 400
    gyro = 1e-3 * rng.standard_normal((n, 3))
    scale = 1.0 + np.where(np.arange(n) % 40 < 20, 0.0, 0.5 * rng.random(n))  # low and high accel
    accel = np.outer(scale, [0.0, 0.0, G]) + 0.02 * rng.standard_normal((n, 3))
    acf = filters.AdaptiveComplementaryFilter(0.02, h=0.5, rule2=rule2)
    res = acf.run(gyro, accel, 0.05)
    used = (res.flags & filters.Flag.ACCEL_REJECTED) == 0
    used[0] = False
    kp, cls = filters.adaptive_gain(res.alpha[used], acf.beta, 0.5, rule2=rule2)
    np.testing.assert_array_equal(res.kp[used], kp)
    assert np.any(cls == 1) and acf.readings["rule2"] == rule2


def plain_beta(sigma: np.ndarray, reading: str, k: float = 3.0, bias: np.ndarray | None = None) -> float:
    s = np.asarray(sigma) / G
    b = np.zeros(3) if bias is None else np.asarray(bias) / G
    if reading == "variance_g2":
        return float(np.sum(s**2) + np.sum(b**2))
    extra = float(np.linalg.norm(b))
    if reading == "std_g":
        return float(np.linalg.norm(s)) + extra
    return k * float(np.sqrt(np.mean(s**2))) + extra


@pytest.mark.parametrize("reading", ["variance_g2", "std_g", "k_sigma_norm"])
@pytest.mark.parametrize("bias", [None, [0.02, -0.01, 0.05]], ids=["no-bias", "bias"])
def test_beta_readings(reading: str, bias: list[float] | None) -> None:
    sigma = np.array([0.02, 0.03, 0.025])
    kw = {} if bias is None else {"accel_bias": bias}
    expected = plain_beta(sigma, reading, 2.5, None if bias is None else np.array(bias))
    got = filters.accel_beta(sigma, G, reading=reading, k=2.5, **kw)
    assert got == pytest.approx(expected, rel=1e-13)
    acf = filters.AdaptiveComplementaryFilter(sigma, beta_reading=reading, beta_k=2.5, **kw)
    assert acf.beta == got and acf.readings["beta_reading"] == reading


def test_beta_default_is_today_and_bad_reading_refused() -> None:
    sigma = np.array([0.02, 0.03, 0.025])
    assert filters.AdaptiveComplementaryFilter(sigma).beta == float(np.sum((sigma / G) ** 2))
    with pytest.raises(ValueError, match="beta_reading"):
        filters.AdaptiveComplementaryFilter(sigma, beta_reading="var")
    with pytest.raises(ValueError, match="below h"):
        filters.AdaptiveComplementaryFilter(sigma, beta_reading="k_sigma_norm", beta_k=1e4)


# ------------------------------------------------------------------------------------------ CF
def test_paper_cf_is_slow_and_fixed_gain() -> None:
    cf = filters.ComplementaryFilter.paper_cf(initial_quaternion=[1.0, 0.0, 0.0, 0.0])
    assert cf.parameters["kp"] == filters.PAPER_CF_KP == 0.015 and cf.parameters["ki"] == 0.0
    assert cf.loop.crossover == pytest.approx(0.015)
    # from identity, tilted 5 deg about x: after 10 s a slow CF has removed ~14 % of the error
    n = 200
    tilt = np.deg2rad(5.0)
    accel = np.tile([0.0, G * math.sin(tilt), G * math.cos(tilt)], (n, 1))
    res = cf.run(np.zeros((n, 3)), accel, 0.05)
    remaining = res.pitch[-1] / tilt
    assert remaining == pytest.approx(1.0 - math.exp(-0.015 * 9.95), abs=0.01)


# ------------------------------------------------------------------------------------------ policy
def test_input_policy_object_equals_keywords() -> None:
    rng = np.random.default_rng(0)
    gyro = 0.01 * rng.standard_normal((300, 3))
    accel = np.tile([0.0, 0.0, G], (300, 1)) + 0.05 * rng.standard_normal((300, 3))
    gyro[50] = 9.0
    accel[60] = 0.0
    dt = np.full(300, 0.05)
    dt[100] = 2.0
    dt[120] = -1.0
    fields = {"gyro_range": 5.0, "accel_range": 30.0, "max_dt": 1.5, "on_bad_dt": "hold", "min_accel_g": 0.2}
    for cls, args in ((filters.ComplementaryFilter, ()), (filters.AdaptiveComplementaryFilter, (0.05,))):
        a = cls(*args, input_policy=InputPolicy(**fields)).run(gyro, accel, dt)
        b = cls(*args, **fields).run(gyro, accel, dt)
        c = cls(*args, input_policy=InputPolicy(max_dt=9.0), **fields).run(gyro, accel, dt)  # keywords win
        for x, y in ((a, b), (a, c)):
            np.testing.assert_array_equal(x.quaternion, y.quaternion)
            np.testing.assert_array_equal(x.flags, y.flags)
        f = cls(*args, input_policy=InputPolicy(**fields))
        assert f.input_policy == InputPolicy(**fields) and f.limits == fields


def test_input_policy_validation() -> None:
    with pytest.raises(ValueError, match="max_dt"):
        InputPolicy(max_dt=0.0)
    with pytest.raises(ValueError, match="on_bad_dt"):
        InputPolicy(on_bad_dt="skip")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="gyro_rnage"):
        filters.ComplementaryFilter(gyro_rnage=3.0)
    with pytest.raises(TypeError, match="input_policy"):
        filters.ComplementaryFilter(input_policy={"max_dt": 1.0})  # type: ignore[arg-type]
    p = InputPolicy(gyro_range=3)
    assert isinstance(p.gyro_range, float) and InputPolicy() == InputPolicy(min_accel_g=0.1, max_dt=1.0)
    with pytest.raises(AttributeError):
        p.max_dt = 2.0  # type: ignore[misc]
