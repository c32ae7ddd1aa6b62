"""The filtered internal noise drawn at the read instants only (testbench.simulation.chain_noise).

Checked against independent computation: scipy's ``sosfilt`` run sample by sample on the same white
noise (the linear maps), the impulse response's sums (the stationary moments), a plain-numpy loop
(the compiled kernel), and the IMU model with and without the seed-shared filtered truth.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal
from tolerances import SAFETY, U, rel_tol_for

from testbench.simulation.chain_noise import (
    ChainNoise,
    decay_length,
    gap_map,
    psd_factor,
    response_terms,
    sos_state_space,
    stationary_start,
)
from testbench.simulation.imu_model import ImuSimulator, SensorModel, chain_impulse_response
from testbench.simulation.imu_presets import get_preset

pytestmark = pytest.mark.numeric

FS = 1000.0
FILTERS = [(1, 2.0), (2, 5.0), (4, 3.0), (6, 3.0)]


def _sos(order: int, bw: float) -> np.ndarray:
    return signal.butter(order, bw, fs=FS, output="sos")


@pytest.mark.parametrize(("order", "bw"), FILTERS)
def test_state_space_is_sosfilts_impulse_response(order: int, bw: float) -> None:
    sos = _sos(order, bw)
    a, b, c, d = sos_state_space(sos)
    impulse = np.zeros(400)
    impulse[0] = 1.0
    ref = signal.sosfilt(sos, impulse)
    s = np.zeros(a.shape[0])
    mine = []
    for x in impulse:
        mine.append(c @ s + d * x)
        s = a @ s + b * x
    np.testing.assert_allclose(mine, ref, rtol=0, atol=1e-14)  # h <= 1


@pytest.mark.parametrize(("order", "bw"), FILTERS)
@pytest.mark.parametrize("gaps", [(1, 1, 2), (50, 50, 50), (49, 137, 3, 50)])
def test_gap_map_is_sosfilt_on_the_same_noise(order: int, bw: float, gaps: tuple[int, ...]) -> None:
    """[s_g; e_g] = F_d s_g' + M_d w, against sosfilt's own state and output on the same white noise."""
    sos = _sos(order, bw)
    ss = sos_state_space(sos)
    rng = np.random.default_rng(order)
    w = rng.standard_normal(sum(gaps) + 5)
    zi = rng.standard_normal((sos.shape[0], 2))
    y, _ = signal.sosfilt(sos, w, zi=zi)
    state, prev = zi.ravel(), -1
    for gap in gaps:
        g = prev + gap
        f, m = gap_map(ss, gap)
        v = f @ state + m @ w[prev + 1 : g + 1]
        _, z_g = signal.sosfilt(sos, w[: g + 1], zi=zi)
        scale = max(1.0, np.abs(z_g).max())
        assert abs(v[-1] - y[g]) <= 1e-11 * scale
        np.testing.assert_allclose(v[:-1], z_g.ravel(), rtol=0, atol=1e-11 * scale)
        state, prev = v[:-1], g


@pytest.mark.parametrize(("order", "bw"), FILTERS)
def test_stationary_and_lagged_moments_are_the_impulse_sums(order: int, bw: float) -> None:
    """Var e = sum h^2 and Cov(e_k, e_{k+50}) = sum h_j h_{j+50} (the decimated chain's law), and the
    stationary law is invariant under the 50-step transition -- to error-propagation bounds.

    The tolerances (tests/README.md) are scaled to the filter's condition, because a low-bandwidth,
    high-order Butterworth is ill-conditioned: ``Q = R^T R`` (the sum of the ``N`` impulse-response
    outer products, :func:`response_terms`) has eigenvalues from 1e-2 down to rounding (order 6,
    3 Hz: 1e-20), so its factor (Cholesky, or the clipped ``eigh`` where rounding makes ``Q``
    indefinite -- which of the two runs depends on the CPU's LAPACK) reproduces ``Q`` only to
    ``~n u ||Q||`` in *every* direction, and the 50-step map ``F = [A^50; C A^49]`` of the
    non-normal cascade amplifies that by ``||C A^49|| ||Q|| / |Cov|`` (1e8 at order 6) in the lag
    covariance and by ``||F||^2`` (3e15) in the transported law. The bounds are therefore
    ``rel_tol_for(cond, n)`` of each step: the sums' ``N`` roundings (condition ``sum |terms| /
    |sum|``) plus the factor's ``n_s + 1`` (condition above); the invariance is checked on ``Q``
    itself (its factor separately), with the running-error bound ``N u (|F| |R^T||R| |F^T| + |M||M^T|)``.
    Measured here: 1e-16 to 7e-9 relative for the lag covariance against bounds of 3e-15 to 7e-7,
    the invariance 5e-15 against 1e-10 absolute; a wrong gap (49 for 50) moves the lag covariance by
    ~0.5 %, a wrong transition matrix by O(1)."""
    sos = _sos(order, bw)
    ss = sos_state_space(sos)
    ns = ss[0].shape[0]
    sensor = SensorModel(noise_density=1.0, internal_rate_hz=FS, bandwidth_hz=bw, filter_order=order)
    h = chain_impulse_response(sensor)
    n = decay_length(sos)
    r = response_terms(ss, n)
    q = r.T @ r  # the stationary joint covariance of [s_g; e_g] as stationary_start sums it
    q_abs = np.abs(r).T @ np.abs(r)
    factor = stationary_start(sos)
    q0 = factor @ factor.T  # what the sampler draws from
    norm_q = np.linalg.norm(q, 2)
    # the factor's backward error: L L^T = Q + dQ, ||dQ|| <= (n_s + 1) u ||Q|| (Cholesky or eigh)
    np.testing.assert_allclose(q0, q, rtol=0, atol=rel_tol_for(1.0, ns + 1) * norm_q)
    var = np.dot(h, h)
    var_tol = rel_tol_for(1.0, n) + rel_tol_for(norm_q / var, ns + 1)  # sums of squares: cond 1
    assert q0[ns, ns] == pytest.approx(var, rel=var_tol)
    f, m = gap_map(ss, 50)
    lag1 = f[ns] @ q0[:ns, ns]  # Cov(e_{g+50}, e_g): the innovation is independent of the past
    lag_ref = np.dot(h[:-50], h[50:])
    cond_sum = np.abs(h[:-50] * h[50:]).sum() / abs(lag_ref)
    cond_abs = (np.abs(f[ns]) @ q_abs[:ns, ns]) / abs(lag_ref)  # the sums' errors through f[ns]
    cond_factor = np.linalg.norm(f[ns]) * norm_q / abs(lag_ref)  # the factor's error through f[ns]
    lag_tol = rel_tol_for(cond_sum + cond_abs, n) + rel_tol_for(cond_factor, ns + 1)
    assert lag1 == pytest.approx(lag_ref, rel=lag_tol)
    assert lag_tol < 1e-6  # still sharp: a wrong gap is ~5e-3 off
    # the stationary law is invariant under the 50-step transition
    q1 = f @ q[:ns, :ns] @ f.T + m @ m.T
    bound = n * SAFETY * U * (np.abs(f) @ q_abs[:ns, :ns] @ np.abs(f).T + np.abs(m) @ np.abs(m).T)
    assert np.all(np.abs(q1 - q) <= bound), np.abs(q1 - q).max()
    assert bound.max() < 1e-7 * np.abs(q).max()


def sample_reference(sos: np.ndarray | None, index: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Plain-numpy loop of ChainNoise on given draws ``z`` ``(n, 3, n_s + 1)``: what its compiled
    kernel is checked against."""
    ss = sos_state_space(sos)
    ns = ss[0].shape[0]
    out = np.empty((len(index), 3))
    state = np.zeros((ns, 3))
    for k, g in enumerate(index):
        if k == 0:
            v = stationary_start(sos) @ z[0].T  # (ns + 1, 3)
        elif g == index[k - 1]:
            out[k] = out[k - 1]
            continue
        else:
            f, m = gap_map(ss, int(g - index[k - 1]))
            v = f @ state + psd_factor(m @ m.T) @ z[k].T
        state = v[:ns]
        out[k] = v[ns]
    return out


def test_compiled_kernel_equals_the_numpy_loop_and_chunking_does_not_matter() -> None:
    sos = _sos(2, 5.0)
    ns = sos_state_space(sos)[0].shape[0]
    idx = np.array([0, 0, 0, 10, 60, 110, 160, 161, 211, 211, 400], dtype=np.int64)
    cn = ChainNoise(sos, np.random.default_rng(5))
    got = np.concatenate([cn.sample(idx[:3]), cn.sample(idx[3:7]), cn.sample(idx[7:])])
    z = np.random.default_rng(5).standard_normal((idx.size, 3, ns + 1))
    np.testing.assert_allclose(got, sample_reference(sos, idx, z), rtol=0, atol=1e-13)
    whole = ChainNoise(sos, np.random.default_rng(5)).sample(idx)
    assert whole.tobytes() == got.tobytes()
    assert np.all(got[1] == got[0]) and np.all(got[9] == got[8])  # gap 0 repeats the sample
    with pytest.raises(ValueError, match="must not decrease"):
        ChainNoise(sos, np.random.default_rng(5)).sample(np.array([5, 4], dtype=np.int64))


def test_white_grid_noise_without_a_filter_is_plain_white() -> None:
    cn = ChainNoise(None, np.random.default_rng(1))
    out = cn.sample(np.arange(0, 200_000, 50, dtype=np.int64))
    assert out.std() == pytest.approx(1.0, rel=0.02)
    assert abs(np.corrcoef(out[:-1, 0], out[1:, 0])[0, 1]) < 0.03


def test_the_shared_filtered_truth_gives_the_same_bits() -> None:
    """measure()'s signal cache: the filtered truth computed once serves every seed bit for bit."""
    model = get_preset("paper-3dm-e10a")
    rng = np.random.default_rng(3)
    x = np.cumsum(rng.standard_normal((20_001, 3)), axis=0) * 1e-3
    f = x + [0.0, 0.0, 9.80665]
    cache: dict = {}
    for seed in (1, 2, 1):
        plain = ImuSimulator(model, FS, np.random.default_rng(seed)).process(x, f)
        shared = ImuSimulator(model, FS, np.random.default_rng(seed)).process(x, f, signal_cache=cache)
        assert plain.gyro.tobytes() == shared.gyro.tobytes()
        assert plain.accel.tobytes() == shared.accel.tobytes()
    assert len(cache) == 2  # one filtered truth per chain, computed once
    sim = ImuSimulator(model, FS, np.random.default_rng(1))
    sim.process(x[:100], f[:100])
    with pytest.raises(ValueError, match="whole record"):
        sim.process(x[100:], f[100:], signal_cache={})
