"""Synthetic IMU data (scipy only, no MuJoCo) and plain-numpy reference filters for the filter tests.

The helpers live in a test module so they are collected and checked themselves; other test modules
import them (``from test_filters_synthetic import ...``).

Sample timing matches ``filters``: ``gyro[k]`` is the constant rate that carries the truth from
``t_{k-1}`` to ``t_k`` exactly (rotation vector of ``C_{k-1}^T C_k`` over ``dt``), ``accel[k]`` is
the specific force at ``t_k``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from filters import conventions as cv

pytestmark = pytest.mark.numeric

G = cv.STANDARD_GRAVITY


@dataclass(frozen=True)
class ImuData:
    t: np.ndarray
    dt: float
    q_true: np.ndarray  # (N, 4)
    euler_true: np.ndarray  # (N, 3)
    gyro_true: np.ndarray  # (N, 3)
    accel_true: np.ndarray  # (N, 3)
    gyro: np.ndarray
    accel: np.ndarray


def make_imu(
    euler: np.ndarray,
    dt: float,
    *,
    gyro_noise: float = 0.0,
    gyro_bias: np.ndarray | tuple[float, float, float] = (0.0, 0.0, 0.0),
    accel_noise: float = 0.0,
    lin_accel_n: np.ndarray | None = None,
    seed: int = 0,
) -> ImuData:
    """IMU samples for an Euler trajectory ``[roll, pitch, heading]`` (N, 3) sampled every ``dt``."""
    n = euler.shape[0]
    t = np.arange(n) * dt
    rot = cv.euler_to_rotation(euler)
    q = cv.from_rotation(rot)
    gyro_true = np.empty((n, 3))
    gyro_true[1:] = (rot[:-1].inv() * rot[1:]).as_rotvec() / dt
    gyro_true[0] = gyro_true[1] if n > 1 else 0.0
    f_n = np.tile([0.0, 0.0, G], (n, 1))
    if lin_accel_n is not None:
        f_n = f_n + lin_accel_n
    accel_true = rot.inv().apply(f_n)
    rng = np.random.default_rng(seed)
    gyro = gyro_true + np.asarray(gyro_bias) + gyro_noise * rng.standard_normal((n, 3))
    accel = accel_true + accel_noise * rng.standard_normal((n, 3))
    return ImuData(t, dt, q, cv.quat_to_euler(q), gyro_true, accel_true, gyro, accel)


def swing(
    duration: float = 120.0,
    rate: float = 20.0,
    amp_deg: float = 20.0,
    peak_rate_deg: float = 5.0,
    **noise: float,
) -> ImuData:
    """The paper's swing: roll (about body y) = A sin(w t), A = 20 deg, A w = 5 deg/s (w = 0.25 rad/s)."""
    dt = 1.0 / rate
    t = np.arange(int(round(duration * rate))) * dt
    amp = np.deg2rad(amp_deg)
    w = np.deg2rad(peak_rate_deg) / amp
    euler = np.zeros((t.size, 3))
    euler[:, 0] = amp * np.sin(w * t)
    return make_imu(euler, dt, **noise)


def static(duration: float = 60.0, rate: float = 20.0, euler0=(0.0, 0.0, 0.0), **noise: float) -> ImuData:
    dt = 1.0 / rate
    n = int(round(duration * rate))
    return make_imu(np.tile(np.asarray(euler0, dtype=float), (n, 1)), dt, **noise)


#: Realistic MEMS errors at 20 Hz (per-sample sigmas; 3DM-E10A-like gyro, ~2 mg accelerometer).
REALISTIC = dict(gyro_noise=1.0e-3, gyro_bias=(2.0e-3, -3.0e-3, 1.5e-3), accel_noise=0.02)


# ------------------------------------------------------------------------------------------ references
def ref_exp_step(q: np.ndarray, w: np.ndarray, dt: float) -> np.ndarray:
    """q ⊗ exp([0, w dt/2]) with conventions.quat_multiply and scipy's rotation vector."""
    dq = cv.from_rotation(Rotation.from_rotvec(w * dt))
    dq = dq if np.dot(dq, [1, 0, 0, 0]) >= 0 else -dq
    r = cv.quat_multiply(q, dq)
    return r / np.linalg.norm(r)


def ref_pi_filter(
    gyro: np.ndarray,
    accel: np.ndarray,
    dt: float,
    kp: float,
    ki: float,
    *,
    q0: np.ndarray | None = None,
    adaptive: bool = False,
    beta: float = 0.0,
    h: float = 0.3,
    gravity: float = G,
    fault: str | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Plain numpy Mahony PI filter, predictor-corrector form of filters.complementary.

    ``fault`` injects one bug: ``"flip_sign"`` (e = v x a), ``"swap_axes"`` (x/y of the error swapped),
    ``"lagged"`` (accelerometer compared with ``q_{k-1}``: one-sample delay), ``"no_correction"``
    (kp = ki = 0), ``"no_integral"`` (ki = 0).
    Returns (quaternion (N,4), bias (N,3), kp (N,)).
    """
    n = gyro.shape[0]
    if fault == "no_correction":
        kp, ki = 0.0, 0.0
    if fault == "no_integral":
        ki = 0.0
    out_q = np.empty((n, 4))
    out_b = np.empty((n, 3))
    out_kp = np.full(n, np.nan)
    if q0 is None:
        roll, pitch = cv.tilt_from_accel(accel[0])
        q = cv.euler_to_quat([roll, pitch, 0.0])
    else:
        q = np.asarray(q0, dtype=float)
    b = np.zeros(3)
    out_q[0], out_b[0] = q, b
    for k in range(1, n):
        q_prev = q
        q = ref_exp_step(q, gyro[k] - b, dt)
        a = accel[k]
        an = np.linalg.norm(a)
        alpha = abs(an / gravity - 1.0)
        gain = kp
        if adaptive:
            gain = kp if alpha <= beta else (kp * (h - alpha) / (h - beta) if alpha <= h else 0.0)
            if alpha > h:
                out_q[k], out_b[k], out_kp[k] = q, b, 0.0
                continue
        v = cv.nav_to_body(q_prev if fault == "lagged" else q, [0.0, 0.0, 1.0])
        e = np.cross(a / an, v)
        if fault == "flip_sign":
            e = -e
        if fault == "swap_axes":
            e = e[[1, 0, 2]]
        b = b - ki * e * dt
        q = ref_exp_step(q, (gain + ki * dt) * e, dt)
        out_q[k], out_b[k], out_kp[k] = q, b, gain
    return out_q, out_b, out_kp


def ref_rls(
    data: np.ndarray,
    order: int,
    lam: float,
    p0: float,
    trace_max: float,
    *,
    expo: np.ndarray | None = None,
    w0: np.ndarray | None = None,
    fault: str | None = None,
) -> np.ndarray:
    """Plain numpy RLS predictor per column (eq. (13)-(17)); RW-RLS (eq. (21)) when ``expo`` is given.

    ``fault``: ``"flip_sign"`` (w -= k e), ``"no_update"`` (weights frozen), ``"swap_axes"`` (outputs
    of axes 0 and 1 exchanged), ``"delay"`` (output one sample late).
    """
    n, na = data.shape
    out = np.empty_like(data)
    for a in range(na):
        w = np.full(order, 1.0 / order) if w0 is None else np.array(w0, dtype=float)
        p = p0 * np.eye(order)
        x = np.full(order, data[0, a])
        errs: list[float] = []
        for k in range(n):
            d = data[k, a]
            y = w @ x
            e = d - y
            if expo is not None:
                errs.insert(0, e)
                errs = errs[: expo.shape[1]]
                v = expo[k, : len(errs)]
                e = float(v @ np.array(errs) / v.sum())
            px = p @ x
            kgain = px / (lam + x @ px)
            if fault != "no_update":
                w = w + (-kgain if fault == "flip_sign" else kgain) * e
            p = (p - np.outer(kgain, x @ p)) / lam
            p = 0.5 * (p + p.T)
            if np.trace(p) > trace_max:
                p *= trace_max / np.trace(p)
            out[k, a] = y
            x = np.concatenate([[d], x[:-1]])
    if fault == "swap_axes":
        out = out[:, [1, 0, *range(2, na)]]
    if fault == "delay":
        out = np.r_[out[:1], out[:-1]]
    return out


def rmse_deg(est_euler: np.ndarray, true_euler: np.ndarray) -> np.ndarray:
    """Per-angle RMSE (deg) of estimate - truth, wrapped (eq. (22) against the truth)."""
    return np.rad2deg(np.sqrt(np.mean(cv.euler_error(est_euler, true_euler) ** 2, axis=0)))


# ------------------------------------------------------------------------------------------ self-tests
def test_synthetic_gyro_integrates_to_truth() -> None:
    d = swing(duration=30.0)
    q = d.q_true[0]
    for k in range(1, d.t.size):
        q = ref_exp_step(q, d.gyro_true[k], d.dt)
    np.testing.assert_allclose(cv.canonical(q), d.q_true[-1], atol=1e-12)


def test_synthetic_swing_is_roll_about_body_y() -> None:
    d = swing(duration=10.0)
    assert np.allclose(d.gyro_true[:, [0, 2]], 0.0, atol=1e-12)
    assert np.isclose(np.max(np.abs(d.gyro_true[:, 1])), np.deg2rad(5.0), rtol=1e-3)
    np.testing.assert_allclose(d.accel_true[:, 0], -G * np.sin(d.euler_true[:, 0]), atol=1e-12)
