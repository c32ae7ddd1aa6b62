"""The frame-free scores (tilt, heading) against scipy's Rotation, and the Euler mask near gimbal lock.

Conventions under test: ``q`` is ``q_b^n`` scalar first (filters.conventions), scipy's ``Rotation``
maps body vectors to the nav frame for the same rotation (scalar last). Tolerances: the two
computations of an angle from the same rotation (atan2 of cross/dot here, arccos in the test with
|cos| well below 1) agree to ~1e-15 rad x the conditioning of arccos; 1e-9 rad is 6 orders above that
and 7 orders below the smallest error scored (1e-2 deg).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from filters.conventions import euler_error, euler_to_quat, quat_multiply, quat_to_euler
from testbench.evaluation.attitude_scores import (
    EULER_DEFINED_PITCH_DEG,
    attitude_scores,
    euler_defined,
    heading_error,
    tilt_error,
)
from testbench.evaluation.metrics import attitude_stats_of_error

pytestmark = pytest.mark.numeric

ANGLE_TOL_RAD = 1e-9


def _q(r: Rotation) -> np.ndarray:
    return r.as_quat()[..., [3, 0, 1, 2]]


def _up_in_body(r: Rotation) -> np.ndarray:
    return r.inv().apply([0.0, 0.0, 1.0])


def test_tilt_is_the_angle_between_the_vertical_seen_in_each_body_scipy() -> None:
    rng = np.random.default_rng(5)
    truth = Rotation.random(500, random_state=rng)
    est = Rotation.from_rotvec(rng.normal(scale=0.6, size=(500, 3))) * truth
    cos = np.einsum("ij,ij->i", _up_in_body(est), _up_in_body(truth))
    assert np.max(np.abs(cos)) < 1.0 - 1e-6  # arccos well conditioned on this draw
    np.testing.assert_allclose(tilt_error(_q(est), _q(truth)), np.arccos(cos), rtol=0, atol=ANGLE_TOL_RAD)


def test_a_nav_frame_yaw_error_is_all_heading_and_no_tilt_at_any_attitude() -> None:
    rng = np.random.default_rng(6)
    truth = Rotation.random(200, random_state=rng)
    psi = rng.uniform(-3.0, 3.0, size=200)
    est = Rotation.from_euler("z", psi[:, None]) * truth  # an error rotation about the nav vertical
    np.testing.assert_allclose(tilt_error(_q(est), _q(truth)), 0.0, atol=ANGLE_TOL_RAD)
    np.testing.assert_allclose(heading_error(_q(est), _q(truth)), psi, rtol=0, atol=ANGLE_TOL_RAD)
    # the sign: counter-clockwise seen from above is positive; the opposite error flips it
    np.testing.assert_allclose(heading_error(_q(truth), _q(est)), -psi, rtol=0, atol=ANGLE_TOL_RAD)


def test_a_body_rotation_about_a_horizontal_axis_is_all_tilt() -> None:
    truth = Rotation.from_euler("z", [[0.3], [1.2], [-2.0]])  # level, any heading
    a = np.radians(2.5)
    est = truth * Rotation.from_rotvec([a, 0.0, 0.0])  # about the body x axis (horizontal when level)
    np.testing.assert_allclose(tilt_error(_q(est), _q(truth)), a, rtol=0, atol=ANGLE_TOL_RAD)
    np.testing.assert_allclose(heading_error(_q(est), _q(truth)), 0.0, atol=ANGLE_TOL_RAD)


def test_near_gimbal_lock_euler_roll_inflates_the_error_tilt_does_not() -> None:
    """At 89 deg pitch a 0.5 deg tilt about the body x axis is a ~10 deg Euler roll (and heading)
    error; tilt reports 0.5 deg and the Euler scores leave the sample out."""
    qt = euler_to_quat(np.radians([[10.0, 89.0, 30.0]] * 4))
    dq = _q(Rotation.from_rotvec([np.radians(0.5), 0.0, 0.0]))
    qe = quat_multiply(qt, np.broadcast_to(dq, qt.shape))
    roll_err = np.degrees(euler_error(quat_to_euler(qe), quat_to_euler(qt)))[:, 0]
    assert np.all(np.abs(roll_err) > 5.0)  # what an Euler headline would have called the error
    s = attitude_scores(np.arange(4.0), qe, qt, warmup_s=0.0)
    # exactly: the up direction rotated by 0.5 deg about body x, from scipy
    rt = Rotation.from_quat(qt[0, [1, 2, 3, 0]])
    up_t = _up_in_body(rt)
    up_e = Rotation.from_rotvec([np.radians(0.5), 0.0, 0.0]).inv().apply(up_t)
    expected = np.degrees(np.arccos(np.dot(up_t, up_e)))
    assert 0.49 < expected <= 0.5 and s.tilt_rmse_deg == pytest.approx(expected, abs=1e-6)
    assert s.roll_pitch_samples == 0 and np.isnan(s.roll_rmse_deg)


def test_the_euler_mask_is_15_deg_from_gimbal_lock() -> None:
    assert EULER_DEFINED_PITCH_DEG == 75.0
    pitch = np.radians([0.0, 74.9, 75.0, -74.9, -75.1, 89.0])
    euler = np.column_stack([np.zeros(6), pitch, np.zeros(6)])
    np.testing.assert_array_equal(euler_defined(euler), [True, True, False, True, False, False])


def test_masked_euler_statistics_are_those_of_the_defined_samples() -> None:
    rng = np.random.default_rng(7)
    t = np.arange(100) * 0.05
    err = rng.normal(size=(100, 3))
    defined = np.ones(100, dtype=bool)
    defined[[3, 40, 41, 90]] = False
    st = attitude_stats_of_error(t, err, 1.0, defined)
    rows = (t >= 1.0) & defined
    for k, name in enumerate(("roll", "pitch", "heading")):
        e = err[rows, k]
        assert st[name].rmse == pytest.approx(np.sqrt(np.mean(e * e)), rel=1e-12)
        assert st[name].mean == pytest.approx(np.mean(e), rel=1e-12)
        assert st[name].max_abs == np.max(np.abs(e))
    # all defined: the unmasked result, bit for bit (the same code path)
    full = attitude_stats_of_error(t, err, 1.0, np.ones(100, dtype=bool))
    plain = attitude_stats_of_error(t, err, 1.0)
    np.testing.assert_equal(
        {k: v.as_dict() for k, v in full.items()}, {k: v.as_dict() for k, v in plain.items()}
    )


def test_heading_drift_is_the_slope_of_the_unwrapped_nav_error() -> None:
    """A 2 deg/s heading error ramp over 400 s wraps the circle twice; the drift is still 2 deg/s
    (a slope of the wrapped Euler heading difference would not be)."""
    t = np.arange(0.0, 400.0, 0.05)
    truth = Rotation.from_euler("x", 0.2 * np.sin(0.3 * t)[:, None])
    est = Rotation.from_euler("z", np.radians(2.0 * t)[:, None]) * truth
    s = attitude_scores(t, _q(est), _q(truth), warmup_s=0.0)
    assert s.heading_drift_deg_per_s == pytest.approx(2.0, rel=1e-9)
    assert s.tilt_rmse_deg == pytest.approx(0.0, abs=1e-6)
