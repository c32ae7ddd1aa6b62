"""Compiled (numba, ``cache=True``) inner loops of the filters.

Each estimator has exactly one *step* function (the maths of one sample) and one *loop* that calls
it; the per-sample ``update()`` methods call the step through numba's dispatcher and the batch
``run()`` methods call the loop, so both paths execute the same floating-point operations in the
same order (no ``fastmath``) and agree bit for bit.

The few convention formulas inlined here for speed (quaternion product, the third row of
``C_b^n``, the tilt quaternion) are checked against :mod:`filters.conventions` by
``tests/test_filters_complementary.py`` (``test_kernel_equals_numpy_reference``) and
``tests/test_filters_hostile.py``.

Shapes and parameters are not validated here (the public classes do that); hostile sample
*values* (NaN/Inf, overflow, bad ``dt``) are handled here, in the steps, so that batch and
per-sample paths treat them identically. Every kernel is serial (no ``parallel=True``, no
``prange``): results cannot depend on ``NUMBA_NUM_THREADS``.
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


# --------------------------------------------------------------------------- quaternion kinematics
@njit(cache=True, inline="always")
def exp_step(q0, q1, q2, q3, wx, wy, wz, dt):
    """``q ⊗ exp([0, w dt / 2])`` renormalised: exact solution of eq. (4) for constant ``w``.

    ``exp([0, h]) = [cos|h|, sin|h| h/|h|]``; ``sin|h|/|h|`` uses its Taylor series below 1e-4 rad
    (error < 1e-17). The product is ``q ⊗ dq`` (body-frame rate, right multiplication: eq. (4)).
    Exact and unit for any finite increment (``|w| dt`` of 1e4 rad and more); a non-finite increment
    (NaN/Inf rate, or ``(w dt)^2`` overflowing) returns ``q`` unchanged.
    """
    hx = 0.5 * wx * dt
    hy = 0.5 * wy * dt
    hz = 0.5 * wz * dt
    th2 = hx * hx + hy * hy + hz * hz
    if not th2 < math.inf:  # NaN or infinite rate, or an increment that overflows: no rotation
        return q0, q1, q2, q3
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
# Per-sample status bits (``AttitudeResult.flags``; ``filters.Flag`` is the public IntFlag).
FLAG_GYRO_INVALID = 1  # gyro sample non-finite (or rotation increment overflows): prediction skipped
FLAG_GYRO_SATURATED = 2  # some |gyro_i| >= gyro_range: clipped to the range, bias integral frozen
FLAG_ACCEL_INVALID = 4  # accel non-finite, or |a| < min_accel_g * g (free fall): no correction
FLAG_ACCEL_SATURATED = 8  # some |accel_i| >= accel_range: no correction
FLAG_ACCEL_REJECTED = 16  # no accelerometer correction at this sample (any reason, incl. ACF rule 3)
FLAG_GAP = 32  # dt > max_dt: propagated with the exact exponential map, tilt re-aligned if possible
FLAG_REINITIALISED = 64  # attitude (re)initialised at this sample (first usable sample or gap re-align)
FLAG_DT_INVALID = 128  # dt <= 0 or non-finite with on_bad_dt="hold": state held unchanged
FLAG_UNINITIALISED = 256  # no usable sample yet: output is the identity placeholder

# Layout of the configuration vector of pi_step (built once by the filter class).
CFG_KP, CFG_KI, CFG_GRAVITY, CFG_BETA, CFG_H, CFG_ADAPTIVE, CFG_FREEZE = 0, 1, 2, 3, 4, 5, 6
CFG_MIN_ACCEL, CFG_ACCEL_RANGE, CFG_GYRO_RANGE, CFG_MAX_DT, CFG_HOLD_BAD_DT, CFG_HAS_Q0 = 7, 8, 9, 10, 11, 12
CFG_Q0 = 13  # 4 entries
PI_CFG_SIZE = 17

# Layout of the PI filter state vector.
PI_STATE_SIZE = 15  # q (4) | gyro bias estimate (3) | last error e (3) | prior q (4) | initialised (1)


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


@njit(cache=True, inline="always")
def _up_in_body(q0, q1, q2, q3):
    """``v = C_n^b (0, 0, 1)``: the third row of ``C_b^n`` (eq. (2)-(3))."""
    return 2.0 * (q1 * q3 - q0 * q2), 2.0 * (q2 * q3 + q0 * q1), q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3


@njit(cache=True, inline="always")
def tilt_quaternion(mx, my, mz):
    """``q_b^n`` with heading 0 whose up direction in body is the unit vector ``m``.

    ``pitch = asin(m_y)`` (computed as ``atan2(m_y, hypot(m_x, m_z))``, well conditioned near
    +-90 deg), ``roll = atan2(-m_x, m_z)`` (:func:`filters.conventions.tilt_from_accel`) and
    ``q = q_x(pitch) ⊗ q_y(roll)``, i.e. ``C_b^n = Rx(pitch) Ry(roll)`` (eq. (6) with psi = 0).
    """
    pitch = math.atan2(my, math.sqrt(mx * mx + mz * mz))
    roll = math.atan2(-mx, mz)
    cp = math.cos(0.5 * pitch)
    sp = math.sin(0.5 * pitch)
    cr = math.cos(0.5 * roll)
    sr = math.sin(0.5 * roll)
    return cp * cr, sp * cr, cp * sr, sp * sr


@njit(cache=True, inline="always")
def realign(q0, q1, q2, q3, mx, my, mz):
    """Smallest rotation of ``q`` (in body) that makes its up direction ``v`` equal the unit ``m``.

    ``q ⊗ [cos(a/2), sin(a/2) u]`` with ``u = (m x v)/|m x v|``, ``a = atan2(|m x v|, m . v)`` -- the
    Mahony error ``e = m x v`` applied with its full angle, so the heading changes as little as a tilt
    change allows. If ``m = -v`` any axis orthogonal to ``m`` is used.
    """
    vx, vy, vz = _up_in_body(q0, q1, q2, q3)
    ex = my * vz - mz * vy
    ey = mz * vx - mx * vz
    ez = mx * vy - my * vx
    s = math.sqrt(ex * ex + ey * ey + ez * ez)
    c = mx * vx + my * vy + mz * vz
    half = 0.5 * math.atan2(s, c)
    if s < 1e-15:
        if c > 0.0:
            return q0, q1, q2, q3
        # antiparallel: axis = m x (the basis vector least aligned with m)
        if abs(mx) <= abs(my) and abs(mx) <= abs(mz):
            ex, ey, ez = 0.0, mz, -my
        elif abs(my) <= abs(mz):
            ex, ey, ez = -mz, 0.0, mx
        else:
            ex, ey, ez = my, -mx, 0.0
        s = math.sqrt(ex * ex + ey * ey + ez * ez)
        half = 0.5 * math.pi
    k = math.sin(half) / s
    dw = math.cos(half)
    dx = k * ex
    dy = k * ey
    dz = k * ez
    r0 = q0 * dw - q1 * dx - q2 * dy - q3 * dz
    r1 = q0 * dx + q1 * dw + q2 * dz - q3 * dy
    r2 = q0 * dy - q1 * dz + q2 * dw + q3 * dx
    r3 = q0 * dz + q1 * dy - q2 * dx + q3 * dw
    inv = 1.0 / math.sqrt(r0 * r0 + r1 * r1 + r2 * r2 + r3 * r3)
    return r0 * inv, r1 * inv, r2 * inv, r3 * inv


@njit(cache=True, inline="always")
def _pi_step(state, gx, gy, gz, ax, ay, az, dt, cfg):
    """One sample of the quaternion PI (Mahony) complementary filter, in place on ``state``.

    ``state = [q (4), b (3), e (3), q_prior (4), initialised]``: posterior ``q_b^n``, gyro bias
    estimate, last correction error, last gyro-only prediction. ``cfg``: see the ``CFG_*`` layout.
    Returns ``(kp, alpha, motion_class, flags)``.

    Nominal sample:

    1. prior (eq. (4)-(5), exact exponential): ``q- = q ⊗ exp([0, (w_gyro - b) dt / 2])``;
    2. eq. (10): ``alpha = | |a|/g - 1 |`` (g); ``kp`` fixed or from rules 1-3 (adaptive);
    3. error ``e = a/|a| x v(q-)``, ``v = C_n^b (0, 0, 1)`` = third row of ``C_b^n`` (eq. (2)-(3));
       the accelerometer at ``t_k`` is compared with the attitude predicted *for* ``t_k`` -- the
       common explicit form that uses ``q_{k-1}`` lags by one step (error ~ |w| dt);
    4. PI correction (eq. (8)-(9)): ``b <- b - ki e dt``; ``q = q- ⊗ exp([0, (kp e + ki e dt) dt / 2])``,
       i.e. to first order the Mahony rate ``w_gyro - b_new + kp e`` applied over the step.

    Hostile samples (the ``FLAG_*`` bits; documented in :mod:`filters`): uninitialised -> initialise
    from ``q0`` or a usable accelerometer sample, else output the identity; bad ``dt`` (hold mode)
    -> state unchanged; unusable gyro -> no prediction; saturated gyro -> clipped, integral frozen;
    unusable accelerometer -> no correction (ACF class 2); ``dt > max_dt`` -> exact propagation and
    tilt re-alignment (:func:`realign`) when the accelerometer is usable and ``alpha <= h``. In class 2
    (``alpha > h``) ``kp = 0`` and, if the freeze option is set, the integral is frozen too.
    """
    kp_max = cfg[CFG_KP]
    ki = cfg[CFG_KI]
    gravity = cfg[CFG_GRAVITY]
    adaptive = cfg[CFG_ADAPTIVE] != 0.0
    flags = 0
    # ---- classify the accelerometer sample
    an = math.sqrt(ax * ax + ay * ay + az * az)
    alpha = abs(an / gravity - 1.0)  # NaN for a NaN sample, inf for an infinite norm
    accel_ok = True
    arange = cfg[CFG_ACCEL_RANGE]
    if not (an < math.inf) or not (an > 0.0) or an < cfg[CFG_MIN_ACCEL]:
        flags |= FLAG_ACCEL_INVALID
        accel_ok = False
    elif abs(ax) >= arange or abs(ay) >= arange or abs(az) >= arange:
        flags |= FLAG_ACCEL_SATURATED
        accel_ok = False
    # ---- classify the gyro sample
    gyro_ok = math.isfinite(gx) and math.isfinite(gy) and math.isfinite(gz)
    gyro_clean = gyro_ok  # usable for the bias integral
    if not gyro_ok:
        flags |= FLAG_GYRO_INVALID
    else:
        grange = cfg[CFG_GYRO_RANGE]
        if abs(gx) >= grange or abs(gy) >= grange or abs(gz) >= grange:
            flags |= FLAG_GYRO_SATURATED
            gyro_clean = False
            gx = min(grange, max(-grange, gx))
            gy = min(grange, max(-grange, gy))
            gz = min(grange, max(-grange, gz))
    # ---- initialisation
    if state[14] == 0.0:
        if cfg[CFG_HAS_Q0] != 0.0:
            q0, q1, q2, q3 = cfg[CFG_Q0], cfg[CFG_Q0 + 1], cfg[CFG_Q0 + 2], cfg[CFG_Q0 + 3]
        elif accel_ok:
            inv = 1.0 / an
            q0, q1, q2, q3 = tilt_quaternion(ax * inv, ay * inv, az * inv)
        else:
            return math.nan, alpha, MOTION_NONE, flags | FLAG_UNINITIALISED | FLAG_ACCEL_REJECTED
        state[0] = q0
        state[1] = q1
        state[2] = q2
        state[3] = q3
        state[10] = q0
        state[11] = q1
        state[12] = q2
        state[13] = q3
        state[7] = 0.0
        state[8] = 0.0
        state[9] = 0.0
        state[14] = 1.0
        return math.nan, alpha, MOTION_NONE, flags | FLAG_REINITIALISED
    # ---- bad time step (only reached with on_bad_dt="hold"): hold everything
    if not (dt > 0.0 and dt < math.inf):
        state[7] = 0.0
        state[8] = 0.0
        state[9] = 0.0
        state[10] = state[0]
        state[11] = state[1]
        state[12] = state[2]
        state[13] = state[3]
        return 0.0, alpha, MOTION_NONE, flags | FLAG_DT_INVALID | FLAG_ACCEL_REJECTED
    # ---- prediction, eq. (4)-(5)
    bx = state[4]
    by = state[5]
    bz = state[6]
    q0 = state[0]
    q1 = state[1]
    q2 = state[2]
    q3 = state[3]
    if gyro_ok:
        wx = (gx - bx) * dt
        wy = (gy - by) * dt
        wz = (gz - bz) * dt
        if wx * wx + wy * wy + wz * wz < math.inf:
            q0, q1, q2, q3 = exp_step(q0, q1, q2, q3, gx - bx, gy - by, gz - bz, dt)
        else:  # the rotation increment overflows: no usable prediction
            flags |= FLAG_GYRO_INVALID
            gyro_clean = False
    state[10] = q0
    state[11] = q1
    state[12] = q2
    state[13] = q3
    # ---- motion class and gain
    if accel_ok:
        if adaptive:
            kp, mclass = adaptive_gain(alpha, kp_max, cfg[CFG_BETA], cfg[CFG_H])
        else:
            kp = kp_max
            mclass = MOTION_NONE
    else:
        kp = 0.0
        mclass = MOTION_HIGH if adaptive else MOTION_NONE
    ex = 0.0
    ey = 0.0
    ez = 0.0
    if dt > cfg[CFG_MAX_DT]:
        # ---- gap: no PI correction; re-align the tilt when the accelerometer looks static
        flags |= FLAG_GAP
        kp = 0.0
        if accel_ok and alpha <= cfg[CFG_H]:
            inv = 1.0 / an
            q0, q1, q2, q3 = realign(q0, q1, q2, q3, ax * inv, ay * inv, az * inv)
            flags |= FLAG_REINITIALISED
        else:
            flags |= FLAG_ACCEL_REJECTED
    elif accel_ok and not (cfg[CFG_FREEZE] != 0.0 and mclass == MOTION_HIGH):
        # ---- PI correction, eq. (8)-(9)
        if mclass == MOTION_HIGH:
            flags |= FLAG_ACCEL_REJECTED  # kp = 0; only the integral acts (freeze option off)
        inv = 1.0 / an
        mx = ax * inv
        my = ay * inv
        mz = az * inv
        vx, vy, vz = _up_in_body(q0, q1, q2, q3)
        ex = my * vz - mz * vy
        ey = mz * vx - mx * vz
        ez = mx * vy - my * vx
        kidt = ki * dt
        if gyro_clean:
            nbx = bx - kidt * ex
            nby = by - kidt * ey
            nbz = bz - kidt * ez
            if abs(nbx) + abs(nby) + abs(nbz) < math.inf:
                bx = nbx
                by = nby
                bz = nbz
            else:
                kidt = 0.0
        else:
            kidt = 0.0
        gain = kp + kidt
        cx = gain * ex
        cy = gain * ey
        cz = gain * ez
        if (cx * cx + cy * cy + cz * cz) * dt * dt < math.inf:
            q0, q1, q2, q3 = exp_step(q0, q1, q2, q3, cx, cy, cz, dt)
    else:
        flags |= FLAG_ACCEL_REJECTED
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
    return kp, alpha, mclass, flags


@njit(cache=True)
def pi_step(state, gx, gy, gz, ax, ay, az, dt, cfg):
    """:func:`_pi_step` for one sample (the per-sample ``update()`` path; the same compiled maths)."""
    return _pi_step(state, gx, gy, gz, ax, ay, az, dt, cfg)


@njit(cache=True)
def pi_loop(state, gyro, accel, dt, cfg, out_q, out_bias, out_err, out_kp, out_alpha, out_class, out_flags):
    """Run :func:`pi_step` over samples ``0..n-1`` of ``gyro``/``accel`` (``dt`` of length 1 or n)."""
    n = gyro.shape[0]
    scalar_dt = dt.shape[0] == 1
    for k in range(n):
        h_k = dt[0] if scalar_dt else dt[k]
        kp, alpha, mclass, flags = _pi_step(
            state, gyro[k, 0], gyro[k, 1], gyro[k, 2], accel[k, 0], accel[k, 1], accel[k, 2], h_k, cfg
        )
        for j in range(4):
            out_q[k, j] = state[j]
        for j in range(3):
            out_bias[k, j] = state[4 + j]
            out_err[k, j] = state[7 + j]
        out_kp[k] = kp
        out_alpha[k] = alpha
        out_class[k] = mclass
        out_flags[k] = flags


# --------------------------------------------------------------------------- RLS / RW-RLS
# Columns of the per-axis counters array (int64, (n_axes, 3)).
RLS_N_USED, RLS_N_SKIPPED, RLS_N_RESET = 0, 1, 2
#: Above this ``x^T P x / lambda`` the covariance update is checked for positive definiteness
#: (Cholesky pivots); below it the rank-one downdate leaves a margin far above rounding.
_RLS_CHECK_QUAD = 1e8
_RLS_PIVOT_MIN = 1e-10  # relative pivot floor of that check


@njit(cache=True, inline="always")
def _rls_axis(d, w, p, x, ewin, count, head, v, lam, inv_lam, trace_max, random_weighted, px):
    """One sample of eq. (13)-(17) (eq. (21) if ``random_weighted``) for one axis, in place.

    ``x`` is the regressor (the last M used samples, newest first; shifted here after the update),
    ``w`` the weights, ``p`` the M x M covariance (exactly symmetric), ``ewin`` the circular window of
    a-priori errors (``head``: slot of this sample's error, ``count``: filled slots including it),
    ``v`` this sample's raw exponential draws (Dirichlet(1,...,1) after normalisation), ``px`` (M,)
    scratch. Returns ``(y(n), ok)``.

    ``ok`` is False when the update went bad: a non-finite value in ``y``, ``e``, ``w`` or ``P``, a
    non-positive trace or ``x^T P x``, or -- for a badly conditioned step (``x^T P x > 1e8 lambda``)
    -- a new ``P`` that fails a Cholesky check. The state is then garbage and the caller must
    re-initialise the axis (the regressor is not shifted).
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
    chk = y + e_used + inv_den
    for i in range(m):
        w[i] += px[i] * ke
        chk += w[i]
    # eq. (17), corrected (erratum 4.5): P(n) = (P - k x^T P) / lambda = (P - Px (Px)^T / den) / lambda,
    # written from the upper triangle and mirrored, so P stays exactly symmetric.
    tr = 0.0
    for i in range(m):
        pxi = px[i] * inv_den
        for j in range(i, m):
            val = (p[i, j] - pxi * px[j]) * inv_lam
            p[i, j] = val
            p[j, i] = val
            chk += val
        tr += p[i, i]
    if not (math.isfinite(chk) and tr > 0.0 and quad >= 0.0):
        return y, False
    if quad > _RLS_CHECK_QUAD * lam and not _is_pd(p, px):
        return y, False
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
    return y, True


@njit(cache=True)
def _is_pd(a, diag):
    """Cholesky of the symmetric ``a`` (read only; ``diag`` (M,) scratch); True if every pivot exceeds
    ``_RLS_PIVOT_MIN`` times the largest diagonal entry."""
    m = a.shape[0]
    l = np.zeros((m, m))  # noqa: E741
    amax = 0.0
    for i in range(m):
        amax = max(amax, a[i, i])
    floor = _RLS_PIVOT_MIN * amax
    for j in range(m):
        s = a[j, j]
        for k in range(j):
            s -= l[j, k] * l[j, k]
        if not s > floor:
            return False
        diag[j] = math.sqrt(s)
        l[j, j] = diag[j]
        for i in range(j + 1, m):
            t = a[i, j]
            for k in range(j):
                t -= l[i, k] * l[j, k]
            l[i, j] = t / diag[j]
    return True


@njit(cache=True, inline="always")
def _window_slot(n_seen, nwin):
    """(head, count) of the error window for the sample that follows ``n_seen`` used samples."""
    head = n_seen % nwin
    count = n_seen + 1
    if count > nwin:
        count = nwin
    return head, count


@njit(cache=True)
def rls_loop(data, w, p, x, ewin, counters, ylast, w0, p0, expo, lam, trace_max, random_weighted, out):
    """Run eq. (13)-(17)/(21) over ``data`` (n, n_axes) -> ``out``; state arrays updated in place.

    Axis-outer loop (the axes are independent; they share only the per-sample draws ``expo``
    (n, N), shape (n, 0) and unused for plain RLS). ``counters[a]`` = (used, skipped, reset) samples
    of axis ``a``; ``ylast[a]`` its last output. On an axis' first used sample the regressor is
    pre-filled with that sample (the paper's initial ``x(0)``), so the output starts at the first
    measurement. :meth:`update` runs this loop with n = 1.

    Hostile input, per axis: a non-finite sample is skipped -- output ``w^T x`` (the prediction from
    the unchanged state; ``ylast`` if that overflows), no state change (the draw of that sample is
    still consumed, so batch and per-sample runs stay aligned). A finite sample the update cannot
    absorb (:func:`_rls_axis` returns ``ok = False``) re-initialises the axis from it: ``w = w0``,
    ``P = p0 I``, regressor filled with the sample, error window cleared, output = the sample.
    """
    n = data.shape[0]
    n_axes = w.shape[0]
    m = w.shape[1]
    nwin = ewin.shape[1]
    inv_lam = 1.0 / lam
    px = np.empty(m)
    for a in range(n_axes):
        wa = w[a]
        pa = p[a]
        xa = x[a]
        ea = ewin[a]
        used = counters[a, RLS_N_USED]
        skipped = counters[a, RLS_N_SKIPPED]
        resets = counters[a, RLS_N_RESET]
        yl = ylast[a]
        for k in range(n):
            d = data[k, a]
            if not math.isfinite(d):
                y = 0.0
                for i in range(m):
                    y += wa[i] * xa[i]
                if not math.isfinite(y):
                    y = yl
                skipped += 1
            else:
                if used == 0:
                    for i in range(m):
                        xa[i] = d
                head, count = _window_slot(used, nwin)
                y, ok = _rls_axis(
                    d, wa, pa, xa, ea, count, head, expo[k], lam, inv_lam, trace_max, random_weighted, px
                )
                if ok:
                    used += 1
                else:
                    for i in range(m):
                        wa[i] = w0[i]
                        xa[i] = d
                        for j in range(m):
                            pa[i, j] = p0 if i == j else 0.0
                    for j in range(nwin):
                        ea[j] = 0.0
                    used = 1
                    resets += 1
                    y = d
            out[k, a] = y
            yl = y
        counters[a, RLS_N_USED] = used
        counters[a, RLS_N_SKIPPED] = skipped
        counters[a, RLS_N_RESET] = resets
        ylast[a] = yl
