"""Filters on hostile streams (issue 5, items 3 and 6): each case has one defined behaviour.

The behaviour table is in the "Hostile input" section of ``filters/__init__.py``. Here each case is
pinned by a deterministic test (what the filter does, which :class:`filters.Flag` bits it reports),
then hypothesis mixes them all in random streams: no estimator ever returns NaN or a non-unit
quaternion, batch equals per-sample bit for bit (flags included), the RLS covariance stays finite,
symmetric and positive definite. Finally results do not depend on ``NUMBA_NUM_THREADS`` and the
slow tier runs 24 h at 100 Hz (8.64 M samples) through every estimator.
"""

from __future__ import annotations

import ast
import math
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import filters
from filters import _kernels
from filters import conventions as cv
from filters.complementary import MOTION_HIGH, MOTION_NONE

pytestmark = pytest.mark.numeric

Flag = filters.Flag
G = cv.STANDARD_GRAVITY
DT = 0.05
LEVEL = np.array([0.0, 0.0, G])
ROOT = pathlib.Path(__file__).resolve().parents[1]


def _started(cls: type = filters.ComplementaryFilter, **kw: object) -> filters.ComplementaryFilter:
    """A filter initialised on one level sample (plus one nominal step)."""
    f = cls(0.02, **kw) if cls is filters.AdaptiveComplementaryFilter else cls(**kw)
    f.update([0.0, 0.0, 0.0], LEVEL, DT)
    f.update([0.01, -0.02, 0.03], LEVEL, DT)
    return f


def _unit(q: np.ndarray, tol: float = 1e-12) -> bool:
    return bool(np.all(np.isfinite(q)) and np.all(np.abs(np.linalg.norm(q, axis=-1) - 1.0) < tol))


def _assert_spd(p: np.ndarray) -> None:
    assert np.all(np.isfinite(p))
    np.testing.assert_array_equal(p, np.swapaxes(p, -1, -2))
    np.linalg.cholesky(p)  # raises LinAlgError unless positive definite


BOTH = [filters.ComplementaryFilter, filters.AdaptiveComplementaryFilter]


# ------------------------------------------------------------------ gyro
@pytest.mark.parametrize("cls", BOTH)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_gyro_holds_the_prediction(cls: type, bad: float) -> None:
    f = _started(cls)
    q, b = f.quaternion, f.bias
    f.update([0.1, bad, 0.0], LEVEL, DT)
    np.testing.assert_array_equal(f.prior_quaternion, q)  # prediction skipped
    np.testing.assert_array_equal(f.bias, b)  # integral frozen: the error is not a bias error
    assert Flag.GYRO_INVALID in f.flags and Flag.ACCEL_REJECTED not in f.flags
    assert _unit(f.quaternion) and np.any(f.error != 0.0)  # the accelerometer still corrects
    f.update([0.0, 0.0, 0.0], LEVEL, DT)
    assert f.flags == Flag(0)


def test_overflowing_rotation_increment_is_invalid_gyro() -> None:
    f = _started()
    q = f.quaternion
    f.update([1e300, 0.0, 0.0], [0.0, 0.0, 0.0], 1e10)  # (w dt)^2 overflows
    assert Flag.GYRO_INVALID in f.flags
    np.testing.assert_array_equal(f.quaternion, q)
    np.testing.assert_array_equal(filters.exp_step(q, [1e300, 0, 0], 1e10), q)


def test_absurd_dt_without_gap_detection_stays_finite() -> None:
    """max_dt=None and dt near the float maximum: the bias integral and the correction would
    overflow; they are skipped instead, so bias and quaternion stay finite."""
    f = filters.AdaptiveComplementaryFilter(0.02, ki=10.0, max_dt=None)  # ki dt overflows
    f.update([0, 0, 0], LEVEL, DT)
    tilted = cv.gravity_specific_force(cv.euler_to_quat([1.4, 0.0, 0.0]))  # |e| = sin(80 deg)
    for _ in range(6):
        f.update([0.0, 0.0, 0.0], tilted, 1.7e308)
        assert np.all(np.isfinite(f.bias)) and _unit(f.quaternion)


@pytest.mark.parametrize("rate", [1e4, -3e6, 1e8])
def test_very_large_rates_stay_unit(rate: float) -> None:
    n = 20_000
    gyro = np.tile([rate, -0.7 * rate, 0.3 * rate], (n, 1))
    q = filters.integrate_gyro([1.0, 0, 0, 0], gyro, 0.01)
    assert _unit(q, 1e-12)
    for cls in BOTH:
        f = cls(0.02) if cls is filters.AdaptiveComplementaryFilter else cls()
        r = f.run(gyro, np.tile(LEVEL, (n, 1)), 0.01)
        assert _unit(r.quaternion, 1e-12) and np.all(np.isfinite(r.bias))
    # the map is exact: a constant rate for k steps equals one step of k dt (rounding grows ~ sqrt(k))
    w = np.array([1e4, 0.0, 0.0])
    one = filters.exp_step([1.0, 0, 0, 0], w, 1e-4 * 7)
    seven = filters.integrate_gyro([1.0, 0, 0, 0], np.tile(w, (8, 1)), 1e-4)[-1]
    np.testing.assert_allclose(seven, one, atol=1e-14)


@pytest.mark.parametrize("cls", BOTH)
def test_saturated_gyro_is_clipped_and_freezes_the_bias(cls: type) -> None:
    rng = 5.0
    f = _started(cls, gyro_range=rng)
    q, b = f.quaternion, f.bias
    f.update([7.0, -9.0, 1.0], LEVEL, DT)
    assert Flag.GYRO_SATURATED in f.flags and Flag.GYRO_INVALID not in f.flags
    expected = filters.exp_step(q, np.array([5.0, -5.0, 1.0]) - b, DT)
    np.testing.assert_allclose(f.prior_quaternion, expected, atol=1e-15)
    np.testing.assert_array_equal(f.bias, b)
    f.update([4.999, 0.0, 0.0], LEVEL, DT)
    assert Flag.GYRO_SATURATED not in f.flags


# ------------------------------------------------------------------ accelerometer
@pytest.mark.parametrize("cls", BOTH)
@pytest.mark.parametrize(
    "accel",
    [[math.nan, 0.0, G], [0.0, math.inf, G], [0.0, 0.0, 0.0], [0.0, 0.0, 0.05 * G], [1e200, 1e200, 0.0]],
    ids=["nan", "inf", "zero", "free-fall", "norm-overflow"],
)
def test_unusable_accel_skips_the_correction(cls: type, accel: list[float]) -> None:
    f = _started(cls)
    q, b = f.quaternion, f.bias
    w = np.array([0.2, -0.1, 0.05])
    out = f.update(w, accel, DT)
    np.testing.assert_array_equal(out, filters.exp_step(q, w - b, DT))  # gyro only
    np.testing.assert_array_equal(f.bias, b)
    assert np.all(f.error == 0.0) and f.kp == 0.0
    assert f.flags == Flag.ACCEL_INVALID | Flag.ACCEL_REJECTED
    assert f.motion_class == (MOTION_HIGH if cls is filters.AdaptiveComplementaryFilter else MOTION_NONE)


def test_free_fall_threshold_is_configurable() -> None:
    a = [0.0, 0.0, 0.05 * G]
    f = _started(min_accel_g=0.1)
    f.update([0, 0, 0], a, DT)
    assert Flag.ACCEL_INVALID in f.flags
    f = _started(min_accel_g=0.01)
    f.update([0, 0, 0], a, DT)
    assert f.flags == Flag(0) and f.kp == filters.KP_MAX


@pytest.mark.parametrize("cls", BOTH)
def test_saturated_accel_skips_the_correction(cls: type) -> None:
    f = _started(cls, accel_range=2.0 * G)
    q, b = f.quaternion, f.bias
    f.update([0.0, 0.0, 0.0], [0.0, 2.0 * G, 0.5 * G], DT)
    assert f.flags == Flag.ACCEL_SATURATED | Flag.ACCEL_REJECTED
    np.testing.assert_array_equal(f.quaternion, filters.exp_step(q, -b, DT))
    np.testing.assert_array_equal(f.bias, b)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_a_reading_exactly_at_full_scale_is_saturated_on_every_axis(axis: int) -> None:
    """A clipped sensor reads exactly its full-scale value, so ``|x_i| == range`` is saturated
    (``>=``), on each axis and either sign (issue 28: ``>`` on one axis survived the suite)."""
    f = _started(accel_range=2.0 * G, gyro_range=4.0)
    a = [0.3, 0.2, 0.5 * G]
    a[axis] = -2.0 * G
    f.update([0.0, 0.0, 0.0], a, DT)
    assert Flag.ACCEL_SATURATED in f.flags
    w = [0.0, 0.0, 0.0]
    w[axis] = 4.0
    f.update(w, LEVEL, DT)
    assert Flag.GYRO_SATURATED in f.flags and Flag.ACCEL_SATURATED not in f.flags


def test_acf_rule3_sets_accel_rejected() -> None:
    f = _started(filters.AdaptiveComplementaryFilter)
    f.update([0, 0, 0], [0.0, 0.0, 1.5 * G], DT)
    assert f.flags == Flag.ACCEL_REJECTED and f.motion_class == MOTION_HIGH


# ------------------------------------------------------------------ initialisation
@pytest.mark.parametrize("cls", BOTH)
def test_waits_for_a_usable_sample_to_initialise(cls: type) -> None:
    rng = np.random.default_rng(0)
    n = 40
    gyro = rng.normal(scale=0.1, size=(n, 3))
    accel = np.tile(cv.gravity_specific_force(cv.euler_to_quat([0.2, -0.1, 0.0])), (n, 1))
    accel[:3] = [[math.nan, 0, 0], [0, 0, 0], [0, 0, 0.01]]
    gyro[1] = math.nan
    make = (lambda: cls(0.02)) if cls is filters.AdaptiveComplementaryFilter else cls
    f = make()
    r = f.run(gyro, accel, DT)
    np.testing.assert_array_equal(r.quaternion[:3], np.tile([1.0, 0, 0, 0], (3, 1)))
    assert np.all(r.flags[:3] & Flag.UNINITIALISED) and r.flags[3] == Flag.REINITIALISED
    assert np.all(np.isnan(r.kp[:4])) and np.all(r.motion_class[:4] == MOTION_NONE)
    later = make().run(gyro[3:], accel[3:], DT)  # starts exactly like a filter that never saw 0..2
    np.testing.assert_array_equal(r.quaternion[3:], later.quaternion)
    np.testing.assert_array_equal(r.flags[3:], later.flags)
    f.reset()
    assert not f.initialised
    np.testing.assert_array_equal(f.quaternion, [1.0, 0, 0, 0])
    np.testing.assert_array_equal(f.update(gyro[0], accel[0], DT), [1.0, 0, 0, 0])
    assert f.flags & Flag.UNINITIALISED and not f.initialised


def test_initial_quaternion_initialises_whatever_the_accel() -> None:
    q0 = cv.euler_to_quat([0.1, 0.2, 0.3])
    f = filters.ComplementaryFilter(initial_quaternion=q0)
    np.testing.assert_array_equal(f.update([0, 0, 0], [math.nan] * 3, DT), q0)
    assert f.flags == Flag.ACCEL_INVALID | Flag.REINITIALISED and f.initialised


def test_tilt_initialisation_matches_conventions_near_90_deg() -> None:
    for e in ([0.3, 1.2, 0.0], [-2.9, -1.5707963, 0.0], [1.0, 0.0, 0.0], [0.0, 1.5707963267948966, 0.0]):
        f_b = cv.gravity_specific_force(cv.euler_to_quat(e))
        q = np.array(_kernels.tilt_quaternion(*(f_b / np.linalg.norm(f_b))))
        np.testing.assert_allclose(cv.gravity_specific_force(q), f_b, atol=1e-12)
        assert abs(cv.quat_to_euler(q)[2]) < 1e-9 or abs(abs(e[1]) - np.pi / 2) < 1e-6


# ------------------------------------------------------------------ time steps
@pytest.mark.parametrize("cls", BOTH)
@pytest.mark.parametrize("dt", [0.0, -0.05, math.nan, math.inf])
def test_bad_dt_raises_per_sample_and_leaves_the_state(cls: type, dt: float) -> None:
    f = _started(cls)
    state = f._state.copy()
    with pytest.raises(ValueError, match="dt must be finite and > 0"):
        f.update([0.1, 0.0, 0.0], LEVEL, dt)
    np.testing.assert_array_equal(f._state, state)


def test_bad_dt_in_batch_names_the_first_index() -> None:
    n = 10
    dt = np.full(n, DT)
    dt[[4, 7]] = [-0.01, 0.0]  # a non-monotonic timestamp, then a repeated one
    f = _started()
    state = f._state.copy()
    with pytest.raises(ValueError, match=r"dt\[4\] = -0\.01 .*2 bad entries"):
        f.run(np.zeros((n, 3)), np.tile(LEVEL, (n, 1)), dt)
    np.testing.assert_array_equal(f._state, state)
    t = np.array([0.0, 0.05, 0.1, 0.08, 0.12])
    with pytest.raises(ValueError, match=r"dt\[3\]"):
        filters.ComplementaryFilter().run(np.zeros((5, 3)), np.tile(LEVEL, (5, 1)), np.r_[DT, np.diff(t)])
    for scalar in (0.0, math.nan):
        with pytest.raises(ValueError):
            filters.ComplementaryFilter(on_bad_dt="hold").run(
                np.zeros((5, 3)), np.tile(LEVEL, (5, 1)), scalar
            )
    with pytest.raises(ValueError, match="on_bad_dt"):
        filters.ComplementaryFilter(on_bad_dt="skip")  # type: ignore[arg-type]


@pytest.mark.parametrize("cls", BOTH)
def test_bad_dt_hold_mode(cls: type) -> None:
    rng = np.random.default_rng(1)
    n = 30
    gyro = rng.normal(scale=0.3, size=(n, 3))
    accel = np.tile(LEVEL, (n, 1)) + rng.normal(scale=0.2, size=(n, 3))
    dt = np.full(n, DT)
    dt[[5, 6, 20]] = [0.0, -1.0, math.nan]
    make = (
        (lambda: cls(0.02, on_bad_dt="hold"))
        if cls is filters.AdaptiveComplementaryFilter
        else (lambda: cls(on_bad_dt="hold"))
    )
    r = make().run(gyro, accel, dt)
    held = [5, 6, 20]
    np.testing.assert_array_equal(r.quaternion[held], r.quaternion[[4, 4, 19]])
    np.testing.assert_array_equal(r.bias[held], r.bias[[4, 4, 19]])
    assert np.all(r.flags[held] == Flag.DT_INVALID | Flag.ACCEL_REJECTED)
    assert np.all(r.kp[held] == 0.0) and np.all(r.motion_class[held] == MOTION_NONE)
    f = make()
    q = np.array([f.update(g, a, h) for g, a, h in zip(gyro, accel, dt, strict=True)])
    np.testing.assert_array_equal(q, r.quaternion)


@pytest.mark.parametrize("cls", BOTH)
def test_gap_propagates_exactly_and_realigns_the_tilt(cls: type) -> None:
    q_prev = cv.euler_to_quat([0.0, 0.0, 0.7])
    f = (
        cls(0.02, initial_quaternion=q_prev)
        if cls is filters.AdaptiveComplementaryFilter
        else cls(initial_quaternion=q_prev)
    )
    f.update([0.0, 0.0, 0.0], LEVEL, DT)  # initialises at q_prev
    b = f.bias
    w = np.array([0.0, 0.0, 0.02])  # a slow heading drift over the gap
    tilted = cv.gravity_specific_force(cv.euler_to_quat([0.3, 0.0, 0.0]))
    f.update(w, tilted, 5.0)
    assert f.flags == Flag.GAP | Flag.REINITIALISED
    np.testing.assert_allclose(f.prior_quaternion, filters.exp_step(q_prev, w - b, 5.0), atol=1e-15)
    np.testing.assert_allclose(cv.gravity_specific_force(f.quaternion), tilted, atol=1e-12)
    # smallest rotation: heading unchanged by a pure roll re-alignment
    assert abs(cv.euler_error(f.euler, cv.quat_to_euler(f.prior_quaternion))[2]) < 1e-12
    np.testing.assert_array_equal(f.bias, b)
    assert f.kp == 0.0


def test_gap_without_usable_accel_and_max_dt_none() -> None:
    f = _started(max_dt=1.0)
    q, b = f.quaternion, f.bias
    f.update([0.1, 0, 0], [0.0, 0.0, 1.5 * G], 3.0)  # alpha > h: not static enough to re-align
    assert f.flags == Flag.GAP | Flag.ACCEL_REJECTED
    np.testing.assert_array_equal(f.quaternion, filters.exp_step(q, np.array([0.1, 0, 0]) - b, 3.0))
    g = _started(max_dt=None)
    g.update([0.1, 0, 0], LEVEL, 3.0)
    assert g.flags == Flag(0)


def test_realign_is_the_smallest_rotation() -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        q = cv.canonical(rng.normal(size=4))
        q /= np.linalg.norm(q)
        m = rng.normal(size=3)
        m /= np.linalg.norm(m)
        r = np.array(_kernels.realign(*q, *m))
        assert _unit(r)
        np.testing.assert_allclose(cv.nav_to_body(r, [0, 0, 1]), m, atol=1e-12)
        v = cv.nav_to_body(q, [0, 0, 1])
        rel = cv.quat_multiply(cv.quat_conjugate(q), r)  # body rotation applied
        angle = 2 * math.atan2(np.linalg.norm(rel[1:]), abs(rel[0]))
        assert math.isclose(angle, math.acos(np.clip(v @ m, -1, 1)), abs_tol=1e-7)
    q = np.array([1.0, 0, 0, 0])
    r = np.array(_kernels.realign(*q, 0.0, 0.0, -1.0))  # antiparallel: any horizontal axis
    np.testing.assert_allclose(cv.nav_to_body(r, [0, 0, 1]), [0, 0, -1], atol=1e-12)
    np.testing.assert_array_equal(_kernels.realign(*q, 0.0, 0.0, 1.0), q)


# ------------------------------------------------------------------ RLS / RW-RLS
@pytest.mark.parametrize("cls", [filters.RLSDenoiser, filters.RandomWeightedRLSDenoiser])
def test_rls_skips_non_finite_samples_without_touching_the_state(cls: type) -> None:
    rng = np.random.default_rng(2)
    data = 0.05 + 0.002 * rng.standard_normal((200, 3))
    den = cls()
    den.run(data[:100])
    w, p, x = den.weights, den.covariance, den.regressor
    y = den.update([math.nan, math.inf, 0.05])
    np.testing.assert_array_equal(den.weights[:2], w[:2])
    np.testing.assert_array_equal(den.covariance[:2], p[:2])
    np.testing.assert_array_equal(den.regressor[:2], x[:2])
    np.testing.assert_array_equal(y[:2], np.sum(w[:2] * x[:2], axis=1))  # the prediction
    assert np.all(np.isfinite(y)) and list(den.n_skipped) == [1, 1, 0] and den.n_samples == 101


def test_rls_nan_sample_is_as_if_absent() -> None:
    """Plain RLS: skipping a NaN sample is exactly processing the stream without it."""
    rng = np.random.default_rng(4)
    data = np.sin(0.1 * np.arange(500))[:, None] + 0.01 * rng.standard_normal((500, 3))
    holes = data.copy()
    idx = rng.choice(np.arange(1, 500), size=60, replace=False)
    holes[idx, 1] = math.nan
    out = filters.RLSDenoiser(4, 0.99).run(holes)
    keep = np.ones(500, bool)
    keep[idx] = False
    ref = filters.RLSDenoiser(4, 0.99).run(data[keep])
    np.testing.assert_array_equal(out[keep, 1], ref[:, 1])
    np.testing.assert_array_equal(out[:, [0, 2]], filters.RLSDenoiser(4, 0.99).run(data)[:, [0, 2]])
    assert np.all(np.isfinite(out))


def test_rls_leading_nan_outputs_zero_then_starts_at_the_first_sample() -> None:
    den = filters.RLSDenoiser(3, n_axes=1)
    np.testing.assert_array_equal(den.run([[math.nan], [math.nan], [0.2], [0.2]])[:, 0], [0.0, 0.0, 0.2, 0.2])


@pytest.mark.parametrize("cls", [filters.RLSDenoiser, filters.RandomWeightedRLSDenoiser])
def test_rls_huge_samples_reset_the_axis_and_keep_p_spd(cls: type) -> None:
    rng = np.random.default_rng(5)
    data = 0.01 * rng.standard_normal((3000, 3))
    data[100::97, 0] = 1e300
    data[150::89, 1] = -1e200
    data[200::101, 2] = 1e6
    den = cls(4, 0.99)
    y = den.run(data)
    assert np.all(np.isfinite(y)) and den.n_resets[0] > 0 and den.n_resets[1] > 0
    _assert_spd(den.covariance)
    assert np.all(np.isfinite(den.weights))
    # after the last huge sample the denoiser works again (once it has left the RW-RLS error window)
    last = max(range(200, 3000, 101))
    tail = y[last + 40 :, 2]
    assert np.sqrt(np.mean(tail**2)) < 0.05


# ------------------------------------------------------------------ pipeline
def test_pipeline_passes_hostile_gyro_rows_to_the_estimator() -> None:
    rng = np.random.default_rng(6)
    n = 200
    gyro = 0.01 * rng.standard_normal((n, 3))
    gyro[50, 1] = math.nan
    gyro[80] = [9.0, 0.0, 0.0]
    accel = np.tile(LEVEL, (n, 1))

    def make() -> filters.Pipeline:
        return filters.Pipeline(
            filters.AdaptiveComplementaryFilter(0.02, gyro_range=8.0), filters.RLSDenoiser()
        )

    r = make().run(gyro, accel, DT)
    assert r.attitude.flags[50] & Flag.GYRO_INVALID and r.attitude.flags[80] & Flag.GYRO_SATURATED
    np.testing.assert_array_equal(r.gyro[[50, 80]], gyro[[50, 80]])
    assert _unit(r.attitude.quaternion)
    p = make()
    q = np.array([p.update(g, a, DT) for g, a in zip(gyro, accel, strict=True)])
    np.testing.assert_array_equal(q, r.attitude.quaternion)


# ------------------------------------------------------------------ properties over random hostile streams
SPECIAL = [math.nan, math.inf, -math.inf, 0.0, -0.0, 1e300, -1e300, 1e-300, 1e4, -1e4, 1e8]
value = st.one_of(st.floats(-30.0, 30.0), st.sampled_from(SPECIAL))
# accelerometer values mostly near g so the correction path is exercised
accel_value = st.one_of(st.floats(-12.0, 12.0), st.floats(-12.0, 12.0), st.sampled_from(SPECIAL))
BAD_DT = [0.0, -0.01, -1e300, math.nan, math.inf, -math.inf]
good_dt = st.one_of(st.floats(1e-4, 0.1), st.sampled_from([1e-300, 2.0, 1e6, 1e300, 1.7e308]))
row = st.tuples(value, value, value)
accel_row = st.tuples(accel_value, accel_value, accel_value)


@st.composite
def streams(draw: st.DrawFn, bad_dt: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = draw(st.integers(1, 40))
    gyro = np.array(draw(st.lists(row, min_size=n, max_size=n)), dtype=np.float64)
    accel = np.array(draw(st.lists(accel_row, min_size=n, max_size=n)), dtype=np.float64)
    dts = st.one_of(good_dt, st.sampled_from(BAD_DT)) if bad_dt else good_dt
    dt = np.array(draw(st.lists(dts, min_size=n, max_size=n)), dtype=np.float64)
    return gyro, accel, dt


FILTERS = {
    "cf": lambda hold: filters.ComplementaryFilter(on_bad_dt="hold" if hold else "raise"),
    "acf": lambda hold: filters.AdaptiveComplementaryFilter(0.05, on_bad_dt="hold" if hold else "raise"),
    "cf-ranges": lambda hold: filters.ComplementaryFilter(
        accel_range=4 * G, gyro_range=35.0, max_dt=0.5, on_bad_dt="hold" if hold else "raise"
    ),
    "acf-nofreeze-nogap": lambda hold: filters.AdaptiveComplementaryFilter(
        0.05, freeze_integral_when_rejected=False, max_dt=None, on_bad_dt="hold" if hold else "raise"
    ),
}


def _check_result(r: filters.AttitudeResult) -> None:
    assert _unit(r.quaternion, 1e-12), r.quaternion
    assert np.all(np.isfinite(r.bias)) and np.all(np.isfinite(r.error))
    uninit = (r.flags & Flag.UNINITIALISED) != 0
    np.testing.assert_array_equal(r.quaternion[uninit], np.tile([1.0, 0, 0, 0], (int(uninit.sum()), 1)))


@pytest.mark.parametrize("name", list(FILTERS))
@settings(max_examples=60, deadline=None)
@given(data=streams(bad_dt=True))
def test_property_hold_mode_never_nan_and_batch_equals_update(name: str, data: tuple) -> None:
    gyro, accel, dt = data
    r = FILTERS[name](True).run(gyro, accel, dt)
    _check_result(r)
    f = FILTERS[name](True)
    rows = []
    for g, a, h in zip(gyro, accel, dt, strict=True):
        rows.append((f.update(g, a, h), f.bias, f.kp, f.alpha, f.motion_class, int(f.flags)))
    np.testing.assert_array_equal(np.array([x[0] for x in rows]), r.quaternion)
    np.testing.assert_array_equal(np.array([x[1] for x in rows]), r.bias)
    np.testing.assert_array_equal(np.array([x[2] for x in rows]), r.kp)
    np.testing.assert_array_equal(np.array([x[3] for x in rows]), r.alpha)
    np.testing.assert_array_equal(np.array([x[4] for x in rows]), r.motion_class)
    np.testing.assert_array_equal(np.array([x[5] for x in rows]), r.flags)


@pytest.mark.parametrize("name", list(FILTERS))
@settings(max_examples=40, deadline=None)
@given(data=streams(bad_dt=True))
def test_property_raise_mode_bad_dt_is_an_error(name: str, data: tuple) -> None:
    gyro, accel, dt = data
    bad = ~(np.isfinite(dt) & (dt > 0))
    f = FILTERS[name](False)
    for k, (g, a, h) in enumerate(zip(gyro, accel, dt, strict=True)):
        if bad[k]:
            state = f._state.copy()
            with pytest.raises(ValueError):
                f.update(g, a, h)
            np.testing.assert_array_equal(f._state, state)
        else:
            assert _unit(f.update(g, a, h))
    if bad.any():
        with pytest.raises(ValueError, match=rf"dt\[{int(np.argmax(bad))}\]"):
            FILTERS[name](False).run(gyro, accel, dt)
    else:
        _check_result(FILTERS[name](False).run(gyro, accel, dt))


DENOISERS = {
    "none": lambda: None,
    "rls": lambda: filters.RLSDenoiser(4, 0.99),
    "rwrls": lambda: filters.RandomWeightedRLSDenoiser(4, 0.99, window=5, seed=1),
}


@pytest.mark.parametrize("den", list(DENOISERS))
@settings(max_examples=40, deadline=None)
@given(data=streams(bad_dt=False))
def test_property_pipeline_never_nan(den: str, data: tuple) -> None:
    gyro, accel, dt = data
    p = filters.Pipeline(filters.AdaptiveComplementaryFilter(0.05, gyro_range=1e3), DENOISERS[den]())
    r = p.run(gyro, accel, dt)
    _check_result(r.attitude)
    q = filters.Pipeline(filters.AdaptiveComplementaryFilter(0.05, gyro_range=1e3), DENOISERS[den]())
    per = np.array([q.update(g, a, h) for g, a, h in zip(gyro, accel, dt, strict=True)])
    np.testing.assert_array_equal(per, r.attitude.quaternion)
    if p.denoiser is not None:
        _assert_spd(p.denoiser.covariance)


@pytest.mark.parametrize("cls", [filters.RLSDenoiser, filters.RandomWeightedRLSDenoiser])
@settings(max_examples=60, deadline=None)
@given(data=st.lists(row, min_size=1, max_size=80))
def test_property_rls_finite_output_and_spd_covariance(cls: type, data: list) -> None:
    d = np.array(data, dtype=np.float64)
    den = cls(3, 0.98)
    y = den.run(d)
    assert np.all(np.isfinite(y))
    _assert_spd(den.covariance)
    assert np.all(np.isfinite(den.weights)) and np.all(np.isfinite(den.regressor))
    per = cls(3, 0.98)
    np.testing.assert_array_equal(np.array([per.update(r) for r in d]), y)
    np.testing.assert_array_equal(per.covariance, den.covariance)


# ------------------------------------------------------------------ threads
def test_no_kernel_is_parallel() -> None:
    """No ``parallel=True``, ``prange`` or threading in filters/: nothing can depend on thread count."""
    for path in (ROOT / "filters").glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.keyword) and node.arg == "parallel":
                raise AssertionError(f"{path.name}: parallel= keyword")
            if isinstance(node, ast.Name | ast.Attribute):
                name = node.id if isinstance(node, ast.Name) else node.attr
                assert name not in {"prange", "threading", "ThreadPoolExecutor"}, (path.name, name)


_THREAD_SCRIPT = r"""
import hashlib, math, numpy as np, filters
rng = np.random.default_rng(7)
n = 20000
gyro = rng.normal(scale=0.5, size=(n, 3)); accel = rng.normal(scale=6.0, size=(n, 3)) + [0, 0, 9.8]
gyro[::97] = math.nan; accel[::89] = 0.0; accel[::101, 1] = math.inf; gyro[::113, 2] = 1e4
dt = np.full(n, 0.01); dt[::211] = 0.0; dt[::307] = 3.0
h = hashlib.sha256()
for f in (filters.ComplementaryFilter(on_bad_dt="hold", gyro_range=50.0, accel_range=80.0),
          filters.AdaptiveComplementaryFilter(0.05, on_bad_dt="hold")):
    r = f.run(gyro, accel, dt)
    for a in (r.quaternion, r.bias, r.error, r.kp, r.alpha, r.motion_class, r.flags):
        h.update(np.ascontiguousarray(a).tobytes())
for d in (filters.RLSDenoiser(), filters.RandomWeightedRLSDenoiser(seed=3)):
    h.update(d.run(gyro).tobytes()); h.update(d.covariance.tobytes())
h.update(filters.integrate_gyro([1.0, 0, 0, 0], gyro, 0.01).tobytes())
print(h.hexdigest())
"""


def _digest(threads: int | None) -> str:
    env = dict(os.environ)
    env.pop("NUMBA_NUM_THREADS", None)
    if threads is not None:
        env["NUMBA_NUM_THREADS"] = str(threads)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    out = subprocess.run(
        [sys.executable, "-c", _THREAD_SCRIPT], env=env, cwd=ROOT, capture_output=True, text=True, check=True
    )
    return out.stdout.strip()


def test_results_do_not_depend_on_numba_threads() -> None:
    one, two = _digest(1), _digest(2)
    assert len(one) == 64 and one == two
    ns: dict = {}
    code = _THREAD_SCRIPT.replace("print(h.hexdigest())", "digest = h.hexdigest()")
    exec(compile(code, "<threads>", "exec"), ns)  # noqa: S102 - our own fixed script
    assert ns["digest"] == one  # and the same bytes in this process


# ------------------------------------------------------------------ 24 h at 100 Hz (slow tier)
@pytest.mark.slow
def test_24h_static_100hz_through_every_estimator() -> None:
    """8.64 M static samples (white noise, turn-on bias, slow bias random walk, 16-bit-like
    quantisation): every quaternion within 1e-9 of unit norm, RLS covariance finite/symmetric/PD."""
    n_total, dt, chunk = 8_640_000, 0.01, 1_000_000
    rng = np.random.default_rng(24)
    q_true = cv.euler_to_quat(np.deg2rad([1.5, -0.8, 0.0]))
    f_true = cv.gravity_specific_force(q_true)
    ests = {
        "cf": filters.ComplementaryFilter(),
        "acf": filters.AdaptiveComplementaryFilter(0.02),
    }
    dens = {
        "rls": filters.RLSDenoiser(4, 0.995),
        "rwrls": filters.RandomWeightedRLSDenoiser(4, 0.995, seed=1),
    }
    worst = dict.fromkeys(ests, 0.0)
    bias = np.array([2e-3, -3e-3, 1.5e-3])
    lsb_g, lsb_a = 1e-4, 1e-3
    done = 0
    while done < n_total:
        m = min(chunk, n_total - done)
        walk = bias + np.cumsum(1e-6 * rng.standard_normal((m, 3)), axis=0)
        bias = walk[-1]
        gyro = np.round((walk + 1e-3 * rng.standard_normal((m, 3))) / lsb_g) * lsb_g
        accel = np.round((f_true + 0.02 * rng.standard_normal((m, 3))) / lsb_a) * lsb_a
        for name, est in ests.items():
            q = est.run(gyro, accel, dt).quaternion
            worst[name] = max(worst[name], float(np.max(np.abs(np.linalg.norm(q, axis=1) - 1.0))))
        for den in dens.values():
            y = den.run(gyro)
            assert np.all(np.isfinite(y))
            _assert_spd(den.covariance)
        done += m
    for name, w in worst.items():
        assert w < 1e-9, (name, w)
        tilt = np.rad2deg(np.abs(cv.euler_error(ests[name].euler, cv.quat_to_euler(q_true))[:2]))
        assert np.all(tilt < 0.5), (name, tilt)  # and the estimate is still sane after 24 h
    for den in dens.values():
        assert den.n_samples == n_total and np.all(den.n_resets == 0) and np.all(den.n_skipped == 0)
