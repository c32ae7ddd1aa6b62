"""Compiled (numba, ``cache=True``) inner loops of the filters.

Each estimator has exactly one *step* function (the maths of one sample) and one *loop* that calls
it; the per-sample ``update()`` methods call the step through numba's dispatcher and the batch
``run()`` methods call the loop, so both paths execute the same floating-point operations in the
same order (no ``fastmath``) and agree bit for bit.

The few convention formulas inlined here for speed (quaternion product, the third row of
``C_b^n``) are checked against :mod:`filters.conventions` by ``tests/test_filters_kernels.py``.

Nothing in this module validates its inputs: the public classes do that.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Motion classes of the adaptive filter (paper section 3.2, rules 1-3).
MOTION_STATIC = 0  # rule 1: alpha <= beta (static or uniform motion)
MOTION_LOW = 1  # rule 2: beta < alpha <= h (low acceleration)
MOTION_HIGH = 2  # rule 3: alpha > h (high acceleration, accelerometer rejected)
MOTION_NONE = -1  # fixed-gain filter: no classification

# Layout of the PI filter state vector.
PI_STATE_SIZE = 14  # q (4) | gyro bias estimate (3) | last error e (3) | prior q (4)


# --------------------------------------------------------------------------- quaternion kinematics
@njit(cache=True, inline="always")
def exp_step(q0, q1, q2, q3, wx, wy, wz, dt):
    """``q ⊗ exp([0, w dt / 2])`` renormalised: exact solution of eq. (4) for constant ``w``.

    ``exp([0, h]) = [cos|h|, sin|h| h/|h|]``; ``sin|h|/|h|`` uses its Taylor series below 1e-4 rad
    (error < 1e-17). The product is ``q ⊗ dq`` (body-frame rate, right multiplication: eq. (4)).
    """
    hx = 0.5 * wx * dt
    hy = 0.5 * wy * dt
    hz = 0.5 * wz * dt
    th2 = hx * hx + hy * hy + hz * hz
    th = math.sqrt(th2)
    if th < 1e-4:
        s = 1.0 - th2 / 6.0
        c = 1.0 - 0.5 * th2 + th2 * th2 / 24.0
    else:
        s = math.sin(th) / th
        c = math.cos(th)
    dx = s * hx
    dy = s * hy
    dz = s * hz
    r0 = q0 * c - q1 * dx - q2 * dy - q3 * dz
    r1 = q0 * dx + q1 * c + q2 * dz - q3 * dy
    r2 = q0 * dy - q1 * dz + q2 * c + q3 * dx
    r3 = q0 * dz + q1 * dy - q2 * dx + q3 * c
    inv = 1.0 / math.sqrt(r0 * r0 + r1 * r1 + r2 * r2 + r3 * r3)
    return r0 * inv, r1 * inv, r2 * inv, r3 * inv


@njit(cache=True)
def propagate_loop(q_init, gyro, dt, out):
    """Integrate eq. (4) over a gyro stream: ``out[0] = q_init``, ``out[k] = out[k-1] ⊗ exp(w_k dt_k/2)``."""
    n = gyro.shape[0]
    scalar_dt = dt.shape[0] == 1
    q0, q1, q2, q3 = q_init[0], q_init[1], q_init[2], q_init[3]
    if n > 0:
        out[0, 0], out[0, 1], out[0, 2], out[0, 3] = q0, q1, q2, q3
    for k in range(1, n):
        h = dt[0] if scalar_dt else dt[k]
        q0, q1, q2, q3 = exp_step(q0, q1, q2, q3, gyro[k, 0], gyro[k, 1], gyro[k, 2], h)
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = q0, q1, q2, q3


# --------------------------------------------------------------------------- PI complementary filter
@njit(cache=True, inline="always")
def adaptive_gain(alpha, kp_max, beta, h):
    """Rules 1-3 of section 3.2 (erratum 4.4 reading). Returns ``(kp, motion_class)``.

    Rule 2 is the linear taper from ``beta`` to ``h``: ``kp = kp_max (h - alpha) / (h - beta)``,
    continuous with rule 1 at ``alpha = beta`` and with rule 3 at ``alpha = h``.
    """
    if alpha <= beta:
        return kp_max, MOTION_STATIC
    if alpha <= h:
        return kp_max * (h - alpha) / (h - beta), MOTION_LOW
    return 0.0, MOTION_HIGH


@njit(cache=True)
def pi_step(state, gx, gy, gz, ax, ay, az, dt, kp_max, ki, adaptive, gravity, beta, h, freeze_rejected):
    """One sample of the quaternion PI (Mahony) complementary filter, in place on ``state``.

    ``state = [q (4), b (3), e (3), q_prior (4)]``: posterior ``q_b^n``, gyro bias estimate, last
    correction error, last gyro-only prediction. Returns ``(kp, alpha, motion_class)``.

    1. prior (eq. (4)-(5), exact exponential): ``q- = q ⊗ exp([0, (w_gyro - b) dt / 2])``;
    2. eq. (10): ``alpha = | |a|/g - 1 |`` (g); ``kp`` fixed or from rules 1-3 (``adaptive``);
    3. error ``e = a/|a| x v(q-)``, ``v = C_n^b (0, 0, 1)`` = third row of ``C_b^n`` (eq. (2)-(3));
       the accelerometer at ``t_k`` is compared with the attitude predicted *for* ``t_k`` -- the
       common explicit form that uses ``q_{k-1}`` lags by one step (error ~ |w| dt);
    4. PI correction (eq. (8)-(9)): ``b <- b - ki e dt``; ``q = q- ⊗ exp([0, (kp e + ki e dt) dt / 2])``,
       i.e. to first order the Mahony rate ``w_gyro - b_new + kp e`` applied over the step.

    An accelerometer sample with zero or non-finite norm gives no correction. In class 2
    (``alpha > h``) ``kp = 0`` and, if ``freeze_rejected``, the integral is frozen too (eq. (8) with
    ``kp = 0`` is the undamped ``ki / (s^2 + ki)``).
    """
    bx = state[4]
    by = state[5]
    bz = state[6]
    q0, q1, q2, q3 = exp_step(state[0], state[1], state[2], state[3], gx - bx, gy - by, gz - bz, dt)
    state[10] = q0
    state[11] = q1
    state[12] = q2
    state[13] = q3
    an = math.sqrt(ax * ax + ay * ay + az * az)
    ex = 0.0
    ey = 0.0
    ez = 0.0
    if an > 0.0 and math.isfinite(an):
        alpha = abs(an / gravity - 1.0)
        if adaptive:
            kp, mclass = adaptive_gain(alpha, kp_max, beta, h)
        else:
            kp = kp_max
            mclass = MOTION_NONE
        if not (freeze_rejected and mclass == MOTION_HIGH):
            inv = 1.0 / an
            mx = ax * inv
            my = ay * inv
            mz = az * inv
            vx = 2.0 * (q1 * q3 - q0 * q2)
            vy = 2.0 * (q2 * q3 + q0 * q1)
            vz = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
            ex = my * vz - mz * vy
            ey = mz * vx - mx * vz
            ez = mx * vy - my * vx
            kidt = ki * dt
            bx = bx - kidt * ex
            by = by - kidt * ey
            bz = bz - kidt * ez
            gain = kp + kidt
            q0, q1, q2, q3 = exp_step(q0, q1, q2, q3, gain * ex, gain * ey, gain * ez, dt)
    else:
        alpha = math.nan
        kp = 0.0
        mclass = MOTION_HIGH if adaptive else MOTION_NONE
    state[0] = q0
    state[1] = q1
    state[2] = q2
    state[3] = q3
    state[4] = bx
    state[5] = by
    state[6] = bz
    state[7] = ex
    state[8] = ey
    state[9] = ez
    return kp, alpha, mclass


@njit(cache=True)
def pi_loop(
    state, gyro, accel, dt, kp_max, ki, adaptive, gravity, beta, h, freeze_rejected,
    out_q, out_bias, out_err, out_kp, out_alpha, out_class,
):  # fmt: skip
    """Run :func:`pi_step` over samples ``0..n-1`` of ``gyro``/``accel`` (``dt`` of length 1 or n)."""
    n = gyro.shape[0]
    scalar_dt = dt.shape[0] == 1
    for k in range(n):
        h_k = dt[0] if scalar_dt else dt[k]
        kp, alpha, mclass = pi_step(
            state, gyro[k, 0], gyro[k, 1], gyro[k, 2], accel[k, 0], accel[k, 1], accel[k, 2],
            h_k, kp_max, ki, adaptive, gravity, beta, h, freeze_rejected,
        )  # fmt: skip
        for j in range(4):
            out_q[k, j] = state[j]
        for j in range(3):
            out_bias[k, j] = state[4 + j]
            out_err[k, j] = state[7 + j]
        out_kp[k] = kp
        out_alpha[k] = alpha
        out_class[k] = mclass


# --------------------------------------------------------------------------- RLS / RW-RLS
@njit(cache=True, inline="always")
def _rls_axis(d, w, p, x, ewin, count, head, v, lam, inv_lam, trace_max, random_weighted, px):
    """One sample of eq. (13)-(17) (eq. (21) if ``random_weighted``) for one axis, in place.

    ``x`` is the regressor (the last M measured samples, newest first; shifted here after the
    update), ``w`` the weights, ``p`` the M x M covariance (exactly symmetric), ``ewin`` the circular
    window of a-priori errors (``head``: slot of this sample's error, ``count``: filled slots
    including it), ``v`` this sample's raw exponential draws (Dirichlet(1,...,1) after
    normalisation), ``px`` scratch (M,). Returns ``y(n)``.
    """
    m = w.shape[0]
    # eq. (13): output y(n) = w^T(n-1) x(n); eq. (15): a-priori error e(n) = d(n) - y(n).
    y = 0.0
    for i in range(m):
        y += w[i] * x[i]
    e = d - y
    if random_weighted:
        nwin = ewin.shape[0]
        ewin[head] = e
        # eq. (21): e* = sum_i v_i e_i, v = E / sum(E) with E_i ~ Exp(1) i.i.d., i.e.
        # v ~ Dirichlet(1,...,1); v_j weighs the error of j samples ago. While the window is
        # still filling (count < N) the weights are renormalised over the filled slots.
        num = 0.0
        den = 0.0
        for j in range(count):
            slot = head - j
            if slot < 0:
                slot += nwin
            num += v[j] * ewin[slot]
            den += v[j]
        e_used = num / den
    else:
        e_used = e
    # eq. (14): k(n) = P x / (lambda + x^T P x)   (k = px / den).
    quad = 0.0
    for i in range(m):
        acc = 0.0
        for j in range(m):
            acc += p[i, j] * x[j]
        px[i] = acc
        quad += x[i] * acc
    inv_den = 1.0 / (lam + quad)
    # eq. (16): w(n) = w(n-1) + k(n) e(n)   (e* of eq. (21) for RW-RLS).
    ke = inv_den * e_used
    for i in range(m):
        w[i] += px[i] * ke
    # eq. (17), corrected (erratum 4.5): P(n) = (P - k x^T P) / lambda = (P - Px (Px)^T / den) / lambda,
    # written from the upper triangle and mirrored, so P stays exactly symmetric.
    tr = 0.0
    for i in range(m):
        pxi = px[i] * inv_den
        for j in range(i, m):
            val = (p[i, j] - pxi * px[j]) * inv_lam
            p[i, j] = val
            p[j, i] = val
        tr += p[i, i]
    # Wind-up guard (design.md 4.5): with lambda < 1 and no excitation P grows like lambda^-n.
    # Cap its trace by uniform scaling (keeps P symmetric positive definite).
    if tr > trace_max:
        scale = trace_max / tr
        for i in range(m):
            for j in range(m):
                p[i, j] *= scale
    # The current measurement becomes the newest past sample of the regressor.
    for i in range(m - 1, 0, -1):
        x[i] = x[i - 1]
    x[0] = d
    return y


@njit(cache=True, inline="always")
def _window_slot(n_seen, nwin):
    """(head, count) of the error window for the sample that follows ``n_seen`` samples."""
    head = n_seen % nwin
    count = n_seen + 1
    if count > nwin:
        count = nwin
    return head, count


@njit(cache=True)
def rls_loop(data, w, p, x, ewin, counters, expo, lam, trace_max, random_weighted, out):
    """Run eq. (13)-(17)/(21) over ``data`` (n, n_axes) -> ``out``; state arrays updated in place.

    Axis-outer loop (the axes are independent; they share only the per-sample draws ``expo``
    (n, N), shape (n, 0) and unused for plain RLS). ``counters[0]`` counts samples seen. On the
    very first sample the regressor is pre-filled with that sample (the paper's initial ``x(0)``),
    so the output starts at the first measurement. :meth:`update` runs this loop with n = 1.
    """
    n = data.shape[0]
    n_axes = w.shape[0]
    m = w.shape[1]
    nwin = ewin.shape[1]
    n0 = counters[0]
    inv_lam = 1.0 / lam
    px = np.empty(m)
    for a in range(n_axes):
        wa = w[a]
        pa = p[a]
        xa = x[a]
        ea = ewin[a]
        for k in range(n):
            if n0 + k == 0:
                for i in range(m):
                    xa[i] = data[0, a]
            head, count = _window_slot(n0 + k, nwin)
            out[k, a] = _rls_axis(
                data[k, a], wa, pa, xa, ea, count, head, expo[k], lam, inv_lam, trace_max, random_weighted, px
            )
    counters[0] = n0 + n
