"""The emulated on-board AHRS (filters/ekf.py): frames, gyro bias, accel-bias sharing, batch == update."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from filters.conventions import euler_error, euler_to_quat, gravity_specific_force
from filters.ekf import GravityAidedEKF

pytestmark = pytest.mark.numeric

DT = 0.05
SIGMA_G = 0.001  # rad/s per sample
SIGMA_A = 0.0066  # m/s^2 per sample


def _swing(n: int, rng: np.random.Generator, gyro_bias=(0.0, 0.0, 0.0), accel_bias=(0.0, 0.0, 0.0)):
    """20 deg roll swing about body y (the turntable's main axis), analytic truth and noisy IMU."""
    t = np.arange(n) * DT
    w = 0.25
    euler = np.zeros((n, 3))
    euler[:, 0] = np.deg2rad(20.0) * np.sin(w * t)
    rate = np.zeros((n, 3))
    rate[:, 1] = np.deg2rad(20.0) * w * np.cos(w * t)  # roll is about body y: omega_y = d(roll)/dt
    f = gravity_specific_force(euler_to_quat(euler))
    gyro = rate + np.asarray(gyro_bias) + rng.normal(0.0, SIGMA_G, (n, 3))
    accel = f + np.asarray(accel_bias) + rng.normal(0.0, SIGMA_A, (n, 3))
    return euler, gyro, accel


def _ekf() -> GravityAidedEKF:
    return GravityAidedEKF(SIGMA_G / np.sqrt(1.0 / DT), SIGMA_A)


def test_initial_tilt_matches_scipy_at_a_tilted_pose() -> None:
    # roll 30 deg about y, pitch -20 deg about x: C_b^n = Rx(pitch) Ry(roll) (scipy intrinsic "ZXY")
    q_true = Rotation.from_euler("ZXY", [0.0, -20.0, 30.0], degrees=True).as_quat(scalar_first=True)
    f = gravity_specific_force(q_true)
    res = _ekf().run(np.zeros((50, 3)), np.tile(f, (50, 1)), DT)
    np.testing.assert_allclose(np.rad2deg(res.euler[-1]), [30.0, -20.0, 0.0], atol=1e-9)
    assert res.accel_used[1:].all()


def test_swing_tracks_truth_and_estimates_the_gyro_bias() -> None:
    rng = np.random.default_rng(7)
    bias = (0.002, -0.003, 0.001)
    euler, gyro, accel = _swing(6000, rng, gyro_bias=bias)
    slow_bias = GravityAidedEKF(SIGMA_G / np.sqrt(1.0 / DT), SIGMA_A, gyro_bias_random_walk=1e-5)
    res = slow_bias.run(gyro, accel, DT)
    err = np.rad2deg(euler_error(res.euler, euler))[1200:, :2]
    rms = np.sqrt((err**2).mean(axis=0))
    assert (rms < 0.03).all(), rms  # a sign or frame error gives degrees
    # x and y bias are observable through gravity while tilting; z through the precession of the
    # tilted body (the vertical moves, so the update may act on the bias along it: filters/ekf.py,
    # "The update"), less well: checked against the filter's own sigma, which must have shrunk
    np.testing.assert_allclose(res.bias[-1, :2], bias[:2], atol=1e-4)
    sigma_z = math.sqrt(slow_bias.covariance[5, 5])
    assert abs(res.bias[-1, 2] - bias[2]) < 3.0 * sigma_z and sigma_z < 0.02 * slow_bias.initial_bias_std


def test_accelerometer_bias_tilts_the_estimate_as_it_tilts_an_onboard_ahrs() -> None:
    rng = np.random.default_rng(3)
    n = 4000
    bx = 0.03  # m/s^2 on body x, level table
    f = np.tile([0.0, 0.0, 9.80665], (n, 1)) + [bx, 0.0, 0.0] + rng.normal(0.0, SIGMA_A, (n, 3))
    res = _ekf().run(rng.normal(0.0, SIGMA_G, (n, 3)), f, DT)
    # roll = atan2(-f_x, f_z): the estimate shares the bias-induced tilt, -bx/g rad
    assert np.rad2deg(res.euler[2000:, 0]).mean() == pytest.approx(np.rad2deg(-bx / 9.80665), abs=0.01)


def test_update_equals_run_bit_for_bit() -> None:
    rng = np.random.default_rng(1)
    _, gyro, accel = _swing(300, rng, gyro_bias=(0.01, 0.0, -0.01))
    gyro[40] = np.nan
    accel[41] = [0.0, 0.0, 30.0]  # 2 g: rejected
    batch = _ekf().run(gyro, accel, DT)
    one = _ekf()
    rows = np.array([one.update(g, a, DT) for g, a in zip(gyro, accel, strict=True)])
    assert np.array_equal(rows, batch.quaternion)
    assert not batch.accel_used[41] and batch.accel_used[42]
    assert np.all(np.isfinite(batch.quaternion))


def test_bad_dt_names_the_sample() -> None:
    with pytest.raises(ValueError, match=r"dt\[2\]"):
        _ekf().run(np.zeros((4, 3)), np.tile([0, 0, 9.8], (4, 1)), [0.05, 0.05, 0.0, 0.05])
    with pytest.raises(ValueError, match="accel_noise_std"):
        GravityAidedEKF(1e-3, -1.0)


def _matrix_form_loop(gyro, accel, dt, state, cov, params):
    """The filter in plain matrix form (numpy products, ``np.linalg.solve``, scipy's DCM, the
    projection as a matrix): the reference the compiled loop's written-out products are checked
    against."""
    import math

    from filters._kernels import exp_step

    sg, sb, sa, grav, gate, reject, constrained, mean_s, still_k = params
    out_q, out_b, out_used, out_tilt, out_still = [], [], [], [], []

    def dcm(q):
        return Rotation.from_quat(q, scalar_first=True).as_matrix()

    for i in range(gyro.shape[0]):
        used = False
        a = accel[i]
        if state[7] == 0.0:
            norm = float(np.linalg.norm(a))
            if norm >= 0.1 * grav:
                pitch, roll = math.asin(min(1.0, max(-1.0, a[1] / norm))), math.atan2(-a[0], a[2])
                cx, sx = math.cos(pitch / 2), math.sin(pitch / 2)
                cy, sy = math.cos(roll / 2), math.sin(roll / 2)
                state[:4] = [cx * cy, sx * cy, cx * sy, sx * sy]
                state[7] = 1.0
        else:
            w = gyro[i] - state[4:7]
            state[:4] = exp_step(*state[:4], *w, dt)
            phi = np.eye(6)
            phi[:3, 3:] = -dt * dcm(state[:4])
            cov = phi @ cov @ phi.T + np.diag([sg * sg * dt] * 3 + [sb * sb * dt] * 3)
            alpha = abs(float(np.linalg.norm(a)) - grav) / grav
            if alpha <= reject:
                c = dcm(state[:4])
                h = grav * c[2]
                hm = np.zeros((3, 6))
                hm[:, 0], hm[:, 1] = grav * c[1], -grav * c[0]
                r = sa * sa * (1.0 + (alpha / gate) ** 2)
                gain = np.linalg.solve(hm @ cov @ hm.T + r * np.eye(3), hm @ cov).T
                v = h / np.linalg.norm(h)
                if not state[8:11].any():
                    state[8:11] = v
                still = bool(np.linalg.norm(v - state[8:11]) <= still_k * math.sqrt(cov[0, 0] + cov[1, 1]))
                state[8:11] += min(1.0, dt / mean_s) * (v - state[8:11])
                if constrained:
                    proj = np.eye(6)
                    proj[2, 2] = 0.0
                    if still:
                        proj[3:, 3:] -= np.outer(v, v)
                    gain = proj @ gain
                out_still.append((i, still))
                dx = gain @ (a - h)
                ikh = np.eye(6) - gain @ hm
                cov = ikh @ cov @ ikh.T + r * (gain @ gain.T)
                cov = 0.5 * (cov + cov.T)
                state[:4] = exp_step(*state[:4], *(c.T @ dx[:3]), 1.0)
                state[4:7] += dx[3:]
                used = True
        out_q.append(state[:4].copy() if state[7] else np.array([1.0, 0, 0, 0]))
        out_b.append(state[4:7].copy())
        out_used.append(used)
        out_tilt.append(np.sqrt([cov[0, 0], cov[1, 1]]))
    still_at = np.zeros(len(out_q), dtype=bool)
    for i, still in out_still:
        still_at[i] = still
    return np.array(out_q), np.array(out_b), np.array(out_used), np.array(out_tilt), still_at


@pytest.mark.parametrize("constrained", [True, False])
@pytest.mark.parametrize("gyro_bias", [(0.0, 0.0, 0.0), (0.02, -0.03, 0.01)])
def test_compiled_loop_equals_the_matrix_form(gyro_bias, constrained: bool) -> None:
    """The written-out products of the compiled loop equal the plain matrix form to rounding, on a
    noisy swing with accelerometer rejection (a 0.5 g push) and large gyro biases, with and
    without the observability-constrained gain."""
    rng = np.random.default_rng(11)
    _, gyro, accel = _swing(1500, rng, gyro_bias=gyro_bias)
    accel[700:720] *= 1.5  # rejected (alpha 0.5 g > 0.3 g)
    accel[800:820] *= 1.1  # de-weighted, used
    kw = {"observability_constrained": constrained}
    ekf = GravityAidedEKF(SIGMA_G / np.sqrt(1.0 / DT), SIGMA_A, **kw)
    res = ekf.run(gyro, accel, DT)
    ref = GravityAidedEKF(SIGMA_G / np.sqrt(1.0 / DT), SIGMA_A, **kw)
    state, cov = ref._state.copy(), ref._cov.copy()
    q, b, used, tilt, still = _matrix_form_loop(gyro, accel, DT, state, cov, ref._params)
    assert (res.accel_used == used).all() and not used[705] and used[805]
    # the still-vertical test: "still" at the start (the 0.05 rad tilt prior makes its threshold
    # wide), then moving with the +-20 deg swing; the same samples on both sides
    assert (res.vertical_still == still).all() and still[1] and not still[200:].any()
    # rounding only: heading is unobservable, so its last-bit differences random-walk (a few 1e-12
    # after 1,500 samples); any wrong term of the products moves the estimate by orders more
    np.testing.assert_allclose(res.quaternion, q, rtol=0, atol=1e-10)
    np.testing.assert_allclose(res.bias, b, rtol=0, atol=1e-11)
    np.testing.assert_allclose(res.tilt_std, tilt, rtol=1e-9, atol=0)


@pytest.mark.parametrize("seed", range(5))
def test_block_covariance_products_equal_the_dense_sandwich_bit_for_bit(seed: int) -> None:
    """The EKF's covariance products skip the zero blocks of ``Phi`` and ``I - K H``; on random
    finite inputs (exact zeros and negative zeros in ``P`` included) they give the dense 6x6
    loop's bits, so leaving the zero terms out changes no output."""
    from filters.ekf import _joseph_cov, _propagate_cov, _sandwich

    rng = np.random.default_rng(seed)
    for _ in range(200):
        a = rng.standard_normal((6, 6))
        p = rng.standard_normal((6, 6)) * 10.0 ** rng.integers(-12, 3)
        p = p @ p.T
        p[rng.random((6, 6)) < 0.15] = 0.0
        p[rng.random((6, 6)) < 0.05] = -0.0
        dt = float(rng.uniform(1e-4, 0.1))
        phi = np.eye(6)
        phi[:3, 3:] = -dt * a[:3, :3]  # [[I, -C dt], [0, I]], C a random 3x3
        dense, got, tmp = np.empty((6, 6)), np.empty((6, 6)), np.empty((6, 6))
        _sandwich(phi, p, dense, tmp)
        _propagate_cov(np.ascontiguousarray(phi[:3, 3:]), p, got, tmp)
        assert np.array_equal(got.view(np.uint64), dense.view(np.uint64))
        ikh = np.eye(6)
        ikh[:, :3] -= a[:, :3] * 0.3
        _sandwich(ikh, p, dense, tmp)
        _joseph_cov(ikh, p, got, tmp)
        assert np.array_equal(got.view(np.uint64), dense.view(np.uint64))


@pytest.mark.parametrize("dt", [0.01, 0.002])
def test_prediction_adds_the_process_noise_of_continuous_densities(dt: float) -> None:
    """Pure prediction (gyro zero, accelerometer NaN so no update, attitude given): per axis the
    error state ``(dtheta, db)`` has ``Phi = [[1, -dt], [0, 1]]`` and ``Q = diag(sg^2 dt, sb^2 dt)``,
    so ``P`` follows a 2x2 scalar recursion, computed here independently of the compiled loop; the
    bias block is also ``P_b0 + n sb^2 dt`` in closed form. Catches a process noise scaled by
    ``dt^2`` (the gyro-noise increments ``dt`` times too small: 1 - dt of them missing) or by 1,
    and a missing ``-I dt`` coupling block."""
    sg, sb, n = 0.01, 1e-3, 400
    # small priors (but heading's, fixed at pi^2): the tilt variance is mostly the process noise's
    ekf = GravityAidedEKF(sg, SIGMA_A, gyro_bias_random_walk=sb, initial_tilt_std=1e-4, initial_bias_std=1e-5,
                          initial_quaternion=[1.0, 0.0, 0.0, 0.0])  # fmt: skip
    p0 = np.diag(ekf.covariance).copy()
    res = ekf.run(np.zeros((n, 3)), np.full((n, 3), np.nan), dt)
    assert not res.accel_used.any()
    want = np.zeros((6, 6))
    for axis in range(3):
        a, c, d = p0[axis], 0.0, p0[3 + axis]  # P = [[a, c], [c, d]]
        for _ in range(n):
            a, c = a - 2.0 * dt * c + dt * dt * d + sg * sg * dt, c - dt * d
            d = d + sb * sb * dt
        want[axis, axis], want[3 + axis, 3 + axis] = a, d
        want[axis, 3 + axis] = want[3 + axis, axis] = c
    np.testing.assert_allclose(np.diag(want)[3:], p0[3:] + n * sb * sb * dt, rtol=1e-12)
    # the same 400-step recursion in another operation order: SAFETY n u ~ 4e-13 of well-conditioned
    # sums of positive terms, so rtol 1e-10 (a dt^2 process noise is 94 % off in the tilt block)
    np.testing.assert_allclose(ekf.covariance, want, rtol=1e-10, atol=1e-18)
    assert want[0, 0] > 2.0 * p0[0]  # the premise: the prediction's own noise dominates the tilt block
    np.testing.assert_allclose(res.tilt_std[-1], np.sqrt(np.diag(want)[:2]), rtol=1e-10)
