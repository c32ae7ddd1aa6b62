"""Quaternion kinematics, eq. (4)-(5), against conventions.py and scipy."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

import filters
from filters import _kernels
from filters import conventions as cv

pytestmark = pytest.mark.numeric

try:
    from test_filters_synthetic import ref_exp_step
except ImportError:  # pragma: no cover
    from tests.test_filters_synthetic import ref_exp_step

vec = st.tuples(*[st.floats(-20.0, 20.0)] * 3)
quat = st.tuples(*[st.floats(-1.0, 1.0)] * 4).filter(lambda q: np.linalg.norm(q) > 0.1)


@settings(max_examples=80, deadline=None)
@given(quat, vec)
def test_omega_matrix_is_right_product(q: tuple, w: tuple) -> None:
    """eq. (5): M'(w) q = q ⊗ [0, w] (conventions.quat_multiply)."""
    q = np.asarray(q)
    np.testing.assert_allclose(filters.omega_matrix(w) @ q, cv.quat_multiply(q, np.r_[0.0, w]), atol=1e-12)
    np.testing.assert_allclose(
        filters.quat_derivative(q, w), 0.5 * cv.quat_multiply(q, np.r_[0.0, w]), atol=1e-12
    )


@settings(max_examples=80, deadline=None)
@given(quat, vec, st.floats(1e-4, 0.2))
def test_exp_step_matches_scipy(q: tuple, w: tuple, dt: float) -> None:
    q = np.asarray(q) / np.linalg.norm(q)
    w = np.asarray(w)
    np.testing.assert_allclose(cv.canonical(filters.exp_step(q, w, dt)), cv.canonical(ref_exp_step(q, w, dt)),
                               atol=1e-12)  # fmt: skip
    # body-frame rate: C(t+dt) = C(t) Exp(w dt)
    expected = cv.quat_to_dcm(q) @ Rotation.from_rotvec(w * dt).as_matrix()
    np.testing.assert_allclose(cv.quat_to_dcm(filters.exp_step(q, w, dt)), expected, atol=1e-12)


def test_exp_step_small_angle_branch_is_continuous() -> None:
    q = np.array([0.9, 0.1, -0.3, 0.2])
    q /= np.linalg.norm(q)
    for th in (1e-9, 5e-5, 0.99999e-4, 1.00001e-4, 1e-3):
        w = np.array([0.3, -0.5, 0.81]) / np.linalg.norm([0.3, -0.5, 0.81]) * 2 * th / 0.01
        # scipy's from_rotvec (libm sin/cos, or the series) and one quaternion product: 2.7 u of unit values
        np.testing.assert_allclose(filters.exp_step(q, w, 0.01), ref_exp_step(q, w, 0.01), atol=3e-16, rtol=0)


def test_integrate_gyro_matches_ode_solution() -> None:
    """Exact exponential steps equal a tight numerical solution of eq. (4) for piecewise-constant rates."""
    rng = np.random.default_rng(0)
    n, dt = 50, 0.02
    gyro = rng.normal(scale=2.0, size=(n, 3))
    q0 = np.array([1.0, 0.0, 0.0, 0.0])
    q = filters.integrate_gyro(q0, gyro, dt)
    y = q0
    for k in range(1, n):
        rhs = lambda _t, s, w=gyro[k]: filters.quat_derivative(s, w)  # noqa: E731
        sol = solve_ivp(rhs, (0, dt), y, rtol=1e-12, atol=1e-14)
        y = sol.y[:, -1]
        y = y / np.linalg.norm(y)
    np.testing.assert_allclose(q[-1], y, atol=1e-9)
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)


def test_integrate_gyro_constant_rate_and_dt_array() -> None:
    w = np.array([0.0, 0.3, 0.0])
    n = 101
    q = filters.integrate_gyro([1, 0, 0, 0], np.tile(w, (n, 1)), np.full(n, 0.01))
    np.testing.assert_allclose(cv.quat_to_euler(q[-1]), [0.3, 0.0, 0.0], atol=1e-12)  # roll about body y
    q2 = filters.integrate_gyro([1, 0, 0, 0], np.tile(w, (n, 1)), 0.01)
    np.testing.assert_array_equal(q, q2)


def test_kernel_exp_step_equals_public() -> None:
    q = np.array([0.5, 0.5, -0.5, 0.5])
    out = _kernels.exp_step(*q, 0.1, 0.2, 0.3, 0.05)
    np.testing.assert_array_equal(out, filters.exp_step(q, [0.1, 0.2, 0.3], 0.05))


def test_kinematics_validation() -> None:
    with pytest.raises(ValueError):
        filters.integrate_gyro([1, 0, 0, 0], np.zeros((3, 2)), 0.1)
    with pytest.raises(ValueError):
        filters.integrate_gyro([1, 0, 0, 0], np.zeros((3, 3)), 0.0)
    with pytest.raises(ValueError):
        filters.integrate_gyro([2, 0, 0, 0], np.zeros((3, 3)), 0.1)


@settings(max_examples=60, deadline=None)
@given(quat, quat)
def test_kernel_quaternion_helpers_equal_conventions(a: tuple, b: tuple) -> None:
    """The kernels' one product and normalisation against conventions.quat_multiply and numpy."""
    np.testing.assert_allclose(
        _kernels.quat_mul(*a, *b), cv.quat_multiply(np.asarray(a), np.asarray(b)), atol=1e-15
    )
    np.testing.assert_allclose(_kernels.quat_normalise(*a), np.asarray(a) / np.linalg.norm(a), rtol=1e-15)
