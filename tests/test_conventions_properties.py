"""Round-trip properties of filters.conventions (quaternion / DCM / Euler), including gimbal lock.

Complements ``tests/test_conventions.py`` (which pins the conventions themselves): here hypothesis
checks that the conversions invert each other everywhere, that near and exactly at gimbal lock
(pitch within 1e-6 deg of +-90 deg) the Euler angles are finite and still reproduce the rotation,
and that slightly non-orthonormal matrices (``|T32|`` a little above 1) never give NaN.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from filters import conventions as cv

pytestmark = pytest.mark.numeric

unit_quat = (
    st.tuples(*[st.floats(-1.0, 1.0)] * 4)
    .filter(lambda q: np.linalg.norm(q) > 1e-3)
    .map(lambda q: np.asarray(q) / np.linalg.norm(q))
)
roll = st.floats(-math.pi, math.pi)
heading = st.floats(-math.pi, math.pi)
pitch_regular = st.floats(-math.pi / 2 + 1e-3, math.pi / 2 - 1e-3)
# pitch within 1e-6 deg of +-90 deg, exactly 90 deg included
near_lock = st.tuples(st.sampled_from([-1.0, 1.0]), st.floats(0.0, math.radians(1e-6))).map(
    lambda s: s[0] * (math.pi / 2 - s[1])
)

SETTINGS = settings(max_examples=200, deadline=None)


def _same_rotation(p: np.ndarray, q: np.ndarray, atol: float) -> None:
    """``p`` and ``q`` are one rotation: equal up to sign."""
    sign = 1.0 if float(np.dot(p, q)) >= 0.0 else -1.0
    np.testing.assert_allclose(sign * p, q, atol=atol)


@SETTINGS
@given(unit_quat)
def test_quat_dcm_quat(q: np.ndarray) -> None:
    c = cv.quat_to_dcm(q)
    np.testing.assert_allclose(c @ c.T, np.eye(3), atol=1e-14)
    assert math.isclose(np.linalg.det(c), 1.0, abs_tol=1e-14)
    back = cv.dcm_to_quat(c)
    assert back[0] >= 0.0
    _same_rotation(back, q, 1e-14)


@SETTINGS
@given(unit_quat)
def test_quat_euler_quat_up_to_sign(q: np.ndarray) -> None:
    e = cv.quat_to_euler(q)
    assert np.all(np.isfinite(e))
    assert -math.pi <= e[0] <= math.pi and -math.pi / 2 <= e[1] <= math.pi / 2 and -math.pi <= e[2] <= math.pi
    _same_rotation(cv.euler_to_quat(e), q, 1e-11)


@SETTINGS
@given(roll, pitch_regular, heading)
def test_euler_quat_euler_away_from_gimbal_lock(r: float, p: float, h: float) -> None:
    e = np.array([r, p, h])
    back = cv.quat_to_euler(cv.euler_to_quat(e))
    np.testing.assert_allclose(cv.wrap_angle(back - e), 0.0, atol=1e-11)  # roll +-pi alike
    back_dcm = cv.dcm_to_euler(cv.euler_to_dcm(e))
    np.testing.assert_allclose(cv.wrap_angle(back_dcm - e), 0.0, atol=1e-11)


@SETTINGS
@given(roll, near_lock, heading)
def test_near_gimbal_lock_dcm_round_trip(r: float, p: float, h: float) -> None:
    """Roll and heading are not separable at +-90 deg; the angles must still be finite and rebuild C."""
    c = cv.euler_to_dcm([r, p, h])
    e = cv.dcm_to_euler(c)
    assert np.all(np.isfinite(e))
    assert abs(abs(e[1]) - math.pi / 2) < 1e-7  # pitch itself is well determined
    np.testing.assert_allclose(cv.euler_to_dcm(e), c, atol=1e-12)
    q = cv.dcm_to_quat(c)
    eq = cv.quat_to_euler(q)
    assert np.all(np.isfinite(eq))
    _same_rotation(cv.euler_to_quat(eq), q, 1e-12)
    # the combination that is determined: heading + roll at +90 deg, heading - roll at -90 deg
    s = 1.0 if p > 0 else -1.0
    err = cv.wrap_angle((e[2] + s * e[0]) - (h + s * r))
    assert abs(err) < 1e-6


@settings(max_examples=100, deadline=None)
@given(unit_quat, st.floats(0.0, 1e-9))
def test_dcm_to_euler_survives_slightly_non_orthonormal_input(q: np.ndarray, eps: float) -> None:
    c = cv.quat_to_dcm(q) * (1.0 + eps)  # e.g. an integrated DCM that drifted off SO(3)
    e = cv.dcm_to_euler(c)
    assert np.all(np.isfinite(e))
    c[2, 1] = math.copysign(1.0 + eps, c[2, 1] if c[2, 1] != 0 else 1.0)  # |T32| slightly above 1
    e = cv.dcm_to_euler(c)
    assert np.all(np.isfinite(e)) and abs(abs(e[1]) - math.pi / 2) < 1e-4


def test_exactly_at_gimbal_lock_and_vectorised() -> None:
    angles = np.array(
        [[0.3, math.pi / 2, 1.1], [-2.0, -math.pi / 2, 0.4], [0.0, math.pi / 2, 0.0], [1.0, 0.2, 3.0]]
    )
    c = cv.euler_to_dcm(angles)
    e = cv.dcm_to_euler(c)
    assert e.shape == (4, 3) and np.all(np.isfinite(e))
    np.testing.assert_allclose(cv.euler_to_dcm(e), c, atol=1e-12)
    np.testing.assert_allclose(e[3], angles[3], atol=1e-14)  # regular rows are untouched
    for k in range(4):  # vectorised == one at a time
        np.testing.assert_array_equal(cv.dcm_to_euler(c[k]), e[k])
    # a hand-made lock matrix with exact zeros
    exact = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    e = cv.dcm_to_euler(exact)
    np.testing.assert_allclose(cv.euler_to_dcm(e), exact, atol=1e-15)


@settings(max_examples=100, deadline=None)
@given(roll, st.floats(-math.pi / 2, math.pi / 2))
def test_tilt_from_accel_inverts_gravity_specific_force(r: float, p: float) -> None:
    assume(abs(abs(p) - math.pi / 2) > 1e-6)
    f = cv.gravity_specific_force(cv.euler_to_quat([r, p, 0.0]))
    t = cv.tilt_from_accel(f)
    np.testing.assert_allclose(cv.gravity_specific_force(cv.euler_to_quat([t[0], t[1], 0.0])), f, atol=1e-9)
