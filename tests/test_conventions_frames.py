"""The foreign-frame Euler angles and the estimates' heading zero (filters.conventions, issue 24 item 2),
against rotation matrices built by hand (Rz Ry Rx) and scipy ``Rotation``."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from filters.conventions import (
    attitude_from_ours,
    estimate_from_ours,
    estimate_to_ours,
    euler_in_frame,
    heading_zero,
    quat_to_euler,
)


def _rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _ry(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rx(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _wxyz(r: Rotation) -> np.ndarray:
    return r.as_quat()[..., [3, 0, 1, 2]]


@pytest.mark.parametrize("body", ["flu", "frd"])
def test_foreign_euler_is_roll_pitch_yaw_of_rz_ry_rx(body: str) -> None:
    rng = np.random.default_rng(3)
    angles = np.column_stack(
        [rng.uniform(-3.0, 3.0, 50), rng.uniform(-1.5, 1.5, 50), rng.uniform(-3.0, 3.0, 50)]
    )  # roll, pitch, yaw
    mats = np.array([_rz(y) @ _ry(p) @ _rx(r) for r, p, y in angles])
    got = euler_in_frame(_wxyz(Rotation.from_matrix(mats)), body)
    np.testing.assert_allclose(got, angles, atol=1e-12)


def test_our_frame_keeps_eq7() -> None:
    q = _wxyz(Rotation.random(20, random_state=1))
    np.testing.assert_array_equal(euler_in_frame(q, "rfu"), quat_to_euler(q))


def test_heading_zero_of_each_frame() -> None:
    assert heading_zero("rfu", "enu") == 0.0
    assert heading_zero("flu", "enu") == pytest.approx(np.pi / 2, abs=1e-15)  # forward along north: yaw 90
    assert heading_zero("frd", "ned") == pytest.approx(0.0, abs=1e-15)  # forward along north: yaw 0


def test_estimates_start_at_the_frames_yaw_zero_and_keep_their_tilt() -> None:
    level = np.array([[1.0, 0.0, 0.0, 0.0]])
    np.testing.assert_allclose(np.abs(estimate_from_ours(level, "flu", "enu")), level, atol=1e-15)
    np.testing.assert_allclose(np.abs(estimate_from_ours(level, "frd", "ned")), level, atol=1e-15)
    q = _wxyz(Rotation.random(30, random_state=2))
    for body, nav, down in (("flu", "enu", 1.0), ("frd", "ned", -1.0)):
        est, ref = estimate_from_ours(q, body, nav), attitude_from_ours(q, body, nav)
        up = [0.0, 0.0, down]
        r_est, r_ref = Rotation.from_quat(est[:, [1, 2, 3, 0]]), Rotation.from_quat(ref[:, [1, 2, 3, 0]])
        np.testing.assert_allclose(r_est.inv().apply(up), r_ref.inv().apply(up), atol=1e-12)  # same tilt
        turn = (r_est * r_ref.inv()).as_rotvec()  # a turn about the nav vertical by -heading_zero
        np.testing.assert_allclose(turn, np.tile([0.0, 0.0, -heading_zero(body, nav)], (30, 1)), atol=1e-12)
        back = Rotation.from_quat(estimate_to_ours(est, body, nav)[:, [1, 2, 3, 0]])
        assert np.max((back.inv() * Rotation.from_quat(q[:, [1, 2, 3, 0]])).magnitude()) < 1e-12
