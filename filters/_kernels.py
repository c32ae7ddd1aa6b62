"""Compiled (numba, ``cache=True``) inner loops of quaternion kinematics and the PI filters.

Each estimator has exactly one *step* function (the maths of one sample) and one *loop* that calls
it; the per-sample ``update()`` methods call the step through numba's dispatcher and the batch
``run()`` methods call the loop, so both paths execute the same floating-point operations in the
same order (no ``fastmath``) and agree bit for bit. (The RLS loops are in :mod:`filters._rls_kernels`.)

The quaternion product and normalisation are written once (:func:`quat_mul`, :func:`quat_normalise`,
inlined by numba); the few other convention formulas inlined here for speed (the third row of
``C_b^n``, the tilt quaternion) are checked against :mod:`filters.conventions` by
``tests/test_filters_complementary.py`` (``test_kernel_equals_numpy_reference``) and
``tests/test_filters_hostile.py``. State and configuration vectors are addressed by the named
``ST_*`` and ``CFG_*`` indices below, never by raw numbers.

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


# --------------------------------------------------------------------------- quaternion algebra
@njit(cache=True, inline="always")
def quat_mul(a0, a1, a2, a3, b0, b1, b2, b3):
    """Hamilton product ``a ⊗ b`` of scalar-first quaternions (:func:`filters.conventions.quat_multiply`).

    The one copy of the product in the kernels (inlined by numba: no call overhead).
    """
    return (
        a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
        a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
        a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
        a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
    )


@njit(cache=True, inline="always")
def quat_normalise(q0, q1, q2, q3):
    """``q / |q|`` (the caller guarantees a finite, non-zero ``q``)."""
    inv = 1.0 / math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    return q0 * inv, q1 * inv, q2 * inv, q3 * inv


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
    r0, r1, r2, r3 = quat_mul(q0, q1, q2, q3, c, s * hx, s * hy, s * hz)
    return quat_normalise(r0, r1, r2, r3)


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
FLAG_DENOISER_DIVERGED = 512  # a gyro denoiser (RLS / RW-RLS) recursion diverged at this sample

# Rule-2 readings of the adaptive filter (CFG_RULE2; order of complementary.RULE2_READINGS).
RULE2_TAPER, RULE2_TAPER_H, RULE2_PRINTED = 0, 1, 2
# Integration rules of the prediction (CFG_INTEGRATION; order of complementary.INTEGRATION_READINGS).
INTEGRATION_END_RATE, INTEGRATION_TRAPEZOID, INTEGRATION_MIDPOINT = 0, 1, 2

# Layout of the configuration vector of pi_step (built once by the filter class).
CFG_KP, CFG_KI, CFG_GRAVITY, CFG_BETA, CFG_H, CFG_ADAPTIVE, CFG_FREEZE = 0, 1, 2, 3, 4, 5, 6
CFG_MIN_ACCEL, CFG_ACCEL_RANGE, CFG_GYRO_RANGE, CFG_MAX_DT, CFG_HOLD_BAD_DT, CFG_HAS_Q0 = 7, 8, 9, 10, 11, 12
CFG_Q0 = 13  # 4 entries
CFG_RULE2 = 17  # RULE2_* reading of rule 2
CFG_INTEGRATION = 18  # INTEGRATION_* rule of the prediction
CFG_BIAS_LIMIT = 19  # 3 entries: |b_i| <= limit_i after each integral update (inf = unbounded)
CFG_NO_CORRECTION = 22  # 1.0: gyro integration only (no accelerometer use after initialisation)
PI_CFG_SIZE = 23

# Layout of the PI filter state vector (float64, PI_STATE_SIZE).
ST_Q = 0  # posterior q_b^n, 4 entries
ST_BIAS = 4  # gyro bias estimate b (rad/s), 3 entries
ST_ERR = 7  # correction error e of the last sample, 3 entries
ST_Q_PRIOR = 10  # gyro-only prediction q- of the last sample, 4 entries
ST_INIT = 14  # 1.0 once the attitude is initialised
ST_PREV_GYRO = 15  # the previous sample's rate (clipped, bias not removed), 3 entries
ST_HAS_PREV = 18  # 1.0 when ST_PREV_GYRO holds a usable rate for the next step's interval
PI_STATE_SIZE = 19


@njit(cache=True, inline="always")
def _store4(state, at, a, b, c, d):
    state[at] = a
    state[at + 1] = b
    state[at + 2] = c
    state[at + 3] = d


@njit(cache=True, inline="always")
def _store3(state, at, a, b, c):
    state[at] = a
    state[at + 1] = b
    state[at + 2] = c


@njit(cache=True, inline="always")
def adaptive_gain(alpha, kp_max, beta, h, rule2):
    """Rules 1-3 of section 3.2. Returns ``(kp, motion_class)``.

    Rule 2 by reading (``rule2``, :func:`filters.complementary.adaptive_gain`): ``RULE2_TAPER``
    ``kp_max (h - alpha) / (h - beta)`` (erratum 4.4; continuous at beta and h), ``RULE2_TAPER_H``
    ``kp_max (1 - alpha/h)``, ``RULE2_PRINTED`` ``max(0, kp_max (1 - 3/(10 alpha)))``.
    """
    if alpha <= beta:
        return kp_max, MOTION_STATIC
    if alpha <= h:
        if rule2 == RULE2_TAPER:
            return kp_max * (h - alpha) / (h - beta), MOTION_LOW
        if rule2 == RULE2_TAPER_H:
            return kp_max * (1.0 - alpha / h), MOTION_LOW
        return max(0.0, kp_max * (1.0 - 0.3 / alpha)), MOTION_LOW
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
    r0, r1, r2, r3 = quat_mul(q0, q1, q2, q3, math.cos(half), k * ex, k * ey, k * ez)
    return quat_normalise(r0, r1, r2, r3)


@njit(cache=True, inline="always")
def _pi_step(state, gx, gy, gz, ax, ay, az, dt, cfg):
    """One sample of the quaternion PI (Mahony) complementary filter, in place on ``state``.

    ``state``: see the ``ST_*`` layout (posterior ``q_b^n``, gyro bias estimate, last correction
    error, last gyro-only prediction, initialised flag); ``cfg``: see the ``CFG_*`` layout.
    Returns ``(kp, alpha, motion_class, flags)``.

    Nominal sample:

    1. prior (eq. (4)-(5), exact exponential) by the ``CFG_INTEGRATION`` rule, with ``w_k`` this
       sample's rate, ``w_{k-1}`` the previous sample's (``ST_PREV_GYRO``) and ``b`` the bias before
       this sample's update: ``end_rate`` (the paper's) ``q- = q ⊗ exp([0, (w_k - b) dt / 2])``;
       ``midpoint`` ``q ⊗ exp([0, ((w_{k-1} + w_k)/2 - b) dt / 2])``; ``trapezoid``
       ``q ⊗ exp([0, (w_{k-1} - b) dt / 4]) ⊗ exp([0, (w_k - b) dt / 4])``. Without a usable
       previous rate (first step, a gap, after an unusable gyro or a held sample) the step uses
       ``end_rate``;
    2. eq. (10): ``alpha = | |a|/g - 1 |`` (g); ``kp`` fixed or from rules 1-3 (adaptive);
    3. error ``e = a/|a| x v(q-)``, ``v = C_n^b (0, 0, 1)`` = third row of ``C_b^n`` (eq. (2)-(3));
       the accelerometer at ``t_k`` is compared with the attitude predicted *for* ``t_k`` -- the
       common explicit form that uses ``q_{k-1}`` lags by one step (error ~ |w| dt);
    4. PI correction (eq. (8)-(9)): ``b <- clip(b - ki e dt, -limit, limit)`` per axis
       (``CFG_BIAS_LIMIT``, infinite by default: no bound);
       ``q = q- ⊗ exp([0, (kp e + ki e dt) dt / 2])``, i.e. to first order the Mahony rate
       ``w_gyro - b_new + kp e`` applied over the step. With ``CFG_NO_CORRECTION`` set (gyro
       integration only) steps 2-4 are skipped: ``kp = 0``, no error, no bias update, no gap
       re-alignment.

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
    if state[ST_INIT] == 0.0:
        if cfg[CFG_HAS_Q0] != 0.0:
            q0, q1, q2, q3 = cfg[CFG_Q0], cfg[CFG_Q0 + 1], cfg[CFG_Q0 + 2], cfg[CFG_Q0 + 3]
        elif accel_ok:
            inv = 1.0 / an
            q0, q1, q2, q3 = tilt_quaternion(ax * inv, ay * inv, az * inv)
        else:
            return math.nan, alpha, MOTION_NONE, flags | FLAG_UNINITIALISED | FLAG_ACCEL_REJECTED
        _store4(state, ST_Q, q0, q1, q2, q3)
        _store4(state, ST_Q_PRIOR, q0, q1, q2, q3)
        _store3(state, ST_ERR, 0.0, 0.0, 0.0)
        state[ST_INIT] = 1.0
        if gyro_ok:  # the rate at the start of the next step's interval
            _store3(state, ST_PREV_GYRO, gx, gy, gz)
            state[ST_HAS_PREV] = 1.0
        return math.nan, alpha, MOTION_NONE, flags | FLAG_REINITIALISED
    # ---- bad time step (only reached with on_bad_dt="hold"): hold everything
    if not (dt > 0.0 and dt < math.inf):
        state[ST_HAS_PREV] = 0.0  # the next step's interval does not start at a known sample
        _store3(state, ST_ERR, 0.0, 0.0, 0.0)
        _store4(state, ST_Q_PRIOR, state[ST_Q], state[ST_Q + 1], state[ST_Q + 2], state[ST_Q + 3])
        return 0.0, alpha, MOTION_NONE, flags | FLAG_DT_INVALID | FLAG_ACCEL_REJECTED
    # ---- prediction, eq. (4)-(5)
    bx = state[ST_BIAS]
    by = state[ST_BIAS + 1]
    bz = state[ST_BIAS + 2]
    q0 = state[ST_Q]
    q1 = state[ST_Q + 1]
    q2 = state[ST_Q + 2]
    q3 = state[ST_Q + 3]
    has_prev = state[ST_HAS_PREV] != 0.0 and dt <= cfg[CFG_MAX_DT]
    state[ST_HAS_PREV] = 0.0
    if gyro_ok:
        wx = (gx - bx) * dt
        wy = (gy - by) * dt
        wz = (gz - bz) * dt
        if wx * wx + wy * wy + wz * wz < math.inf:
            rule = cfg[CFG_INTEGRATION]
            if rule == INTEGRATION_END_RATE or not has_prev:
                q0, q1, q2, q3 = exp_step(q0, q1, q2, q3, gx - bx, gy - by, gz - bz, dt)
            elif rule == INTEGRATION_MIDPOINT:
                q0, q1, q2, q3 = exp_step(
                    q0, q1, q2, q3,
                    0.5 * state[ST_PREV_GYRO] + 0.5 * gx - bx,
                    0.5 * state[ST_PREV_GYRO + 1] + 0.5 * gy - by,
                    0.5 * state[ST_PREV_GYRO + 2] + 0.5 * gz - bz,
                    dt,
                )  # fmt: skip
            else:  # trapezoid: each end's rate over half the interval, in time order
                half = 0.5 * dt
                q0, q1, q2, q3 = exp_step(
                    q0, q1, q2, q3,
                    state[ST_PREV_GYRO] - bx, state[ST_PREV_GYRO + 1] - by, state[ST_PREV_GYRO + 2] - bz,
                    half,
                )  # fmt: skip
                q0, q1, q2, q3 = exp_step(q0, q1, q2, q3, gx - bx, gy - by, gz - bz, half)
            _store3(state, ST_PREV_GYRO, gx, gy, gz)
            state[ST_HAS_PREV] = 1.0
        else:  # the rotation increment overflows: no usable prediction
            flags |= FLAG_GYRO_INVALID
            gyro_clean = False
    _store4(state, ST_Q_PRIOR, q0, q1, q2, q3)
    # ---- motion class and gain
    if accel_ok:
        if adaptive:
            kp, mclass = adaptive_gain(alpha, kp_max, cfg[CFG_BETA], cfg[CFG_H], cfg[CFG_RULE2])
        else:
            kp = kp_max
            mclass = MOTION_NONE
    else:
        kp = 0.0
        mclass = MOTION_HIGH if adaptive else MOTION_NONE
    ex = 0.0
    ey = 0.0
    ez = 0.0
    if cfg[CFG_NO_CORRECTION] != 0.0:
        # ---- gyro integration only: the accelerometer is never used after the initialisation
        kp = 0.0
        flags |= FLAG_ACCEL_REJECTED
        if dt > cfg[CFG_MAX_DT]:
            flags |= FLAG_GAP
    elif dt > cfg[CFG_MAX_DT]:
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
                # anti-windup (bias_limit): the integral projected onto |b_i| <= limit_i; with the
                # default infinite limits min/max return nbx exactly (the unbounded paper filter)
                bx = min(cfg[CFG_BIAS_LIMIT], max(-cfg[CFG_BIAS_LIMIT], nbx))
                by = min(cfg[CFG_BIAS_LIMIT + 1], max(-cfg[CFG_BIAS_LIMIT + 1], nby))
                bz = min(cfg[CFG_BIAS_LIMIT + 2], max(-cfg[CFG_BIAS_LIMIT + 2], nbz))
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
    _store4(state, ST_Q, q0, q1, q2, q3)
    _store3(state, ST_BIAS, bx, by, bz)
    _store3(state, ST_ERR, ex, ey, ez)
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
            out_q[k, j] = state[ST_Q + j]
        for j in range(3):
            out_bias[k, j] = state[ST_BIAS + j]
            out_err[k, j] = state[ST_ERR + j]
        out_kp[k] = kp
        out_alpha[k] = alpha
        out_class[k] = mclass
        out_flags[k] = flags


@njit(cache=True, inline="always")
def _quat_norm(w, x, y, z):  # type: ignore[no-untyped-def]
    """``sqrt(x^2 + y^2 + z^2 + w^2)``, summed in ``Rotation.from_quat``'s order."""
    return math.sqrt(x * x + y * y + z * z + w * w)


@njit(cache=True, inline="always")
def dcm_into(w, x, y, z, norm, m):  # type: ignore[no-untyped-def]
    """``m = C_b^n`` (3x3) of the scalar-first quaternion ``(w, x, y, z)`` in scipy's arithmetic:
    ``Rotation.from_quat``'s normalisation by ``norm`` (:func:`_quat_norm`, positive: the callers
    check it), then ``as_matrix``'s entries."""
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    m[0, 0] = x2 - y2 - z2 + w2
    m[0, 1] = 2.0 * (x * y - z * w)
    m[0, 2] = 2.0 * (x * z + y * w)
    m[1, 0] = 2.0 * (x * y + z * w)
    m[1, 1] = -x2 + y2 - z2 + w2
    m[1, 2] = 2.0 * (y * z - x * w)
    m[2, 0] = 2.0 * (x * z - y * w)
    m[2, 1] = 2.0 * (y * z + x * w)
    m[2, 2] = -x2 - y2 + z2 + w2


@njit(cache=True)
def dcm_entries_loop(q, which, out):  # type: ignore[no-untyped-def]
    """``out[e, k] = C_b^n[which[e] // 3, which[e] % 3]`` of ``q[k]`` ((N, 4) -> (len(which), N),
    one contiguous row per entry): :func:`dcm_into` row by row, the arithmetic of
    :func:`filters.conventions.quat_to_dcm`. Returns False, at the first quaternion whose norm is
    not positive (zero or NaN), with the rest of ``out`` unwritten."""
    m = np.empty((3, 3))
    for r in range(q.shape[0]):
        w, x, y, z = q[r, 0], q[r, 1], q[r, 2], q[r, 3]
        norm = _quat_norm(w, x, y, z)
        if not norm > 0.0:
            return False
        dcm_into(w, x, y, z, norm, m)
        for e in range(which.shape[0]):
            out[e, r] = m[which[e] // 3, which[e] % 3]
    return True


@njit(cache=True)
def quat_via_dcm_loop(q, out):  # type: ignore[no-untyped-def]
    """``out[k] = canonical(rotation_dcm_to_quat(quat_to_dcm(q[k])))`` (filters.conventions), row by
    row in those functions' operation order: scipy's ``from_quat`` normalisation and ``as_matrix``
    entries, then Shepperd's branch on the first largest of the diagonal and the trace, the
    sequential norm of the four components, and ``w >= 0`` (tests/test_conventions.py: bit for bit)."""
    m = np.empty((3, 3))
    v = np.empty(4)
    for r in range(q.shape[0]):
        w, x, y, z = q[r, 0], q[r, 1], q[r, 2], q[r, 3]
        dcm_into(w, x, y, z, _quat_norm(w, x, y, z), m)
        trace = m[0, 0] + m[1, 1] + m[2, 2]
        choice, best = 0, m[0, 0]
        for c in range(1, 3):
            if m[c, c] > best:
                choice, best = c, m[c, c]
        if trace > best:
            choice = 3
        if choice < 3:
            i = choice
            j, k = (i + 1) % 3, (i + 2) % 3
            v[i] = 1 - trace + 2 * m[i, i]
            v[j] = m[j, i] + m[i, j]
            v[k] = m[k, i] + m[i, k]
            v[3] = m[k, j] - m[j, k]
        else:
            v[0] = m[2, 1] - m[1, 2]
            v[1] = m[0, 2] - m[2, 0]
            v[2] = m[1, 0] - m[0, 1]
            v[3] = 1 + trace
        n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2] + v[3] * v[3])
        sign = -1.0 if v[3] / n < 0.0 else 1.0
        out[r, 0] = (v[3] / n) * sign
        out[r, 1] = (v[0] / n) * sign
        out[r, 2] = (v[1] / n) * sign
        out[r, 3] = (v[2] / n) * sign


@njit(cache=True)
def wrap_difference_loop(a, b, out):  # type: ignore[no-untyped-def]
    """``out[k] = ((a[k] - b[k]) + pi) - pi`` where ``(a[k] - b[k]) + pi`` lies in ``[0, 2 pi)``:
    :func:`filters.conventions.wrap_angle` of the difference, whose remainder is the identity there
    (the same operations, so the same bits). Returns how many elements lie outside (NaN included);
    their ``out`` is not the wrapped value, and the caller takes :func:`wrap_angle`'s own path."""
    outside = 0
    two_pi = 2.0 * math.pi
    for k in range(a.shape[0]):
        x = (a[k] - b[k]) + math.pi
        if x >= 0.0 and x < two_pi:
            out[k] = x - math.pi
        else:
            outside += 1
    return outside
