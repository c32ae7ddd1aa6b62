"""Compiled (numba, ``cache=True``, no ``fastmath``) re-implementations of the ahrs 0.4.0 peers' batch
loops: ``Mahony.updateIMU``, ``Madgwick.updateIMU`` and ``EKF.update`` (IMU mode), run as
:class:`testbench.evaluation.peers.PeerFilter` runs them -- ``Q[k] = update(Q[k-1], gyro[k], accel[k])``
for ``k`` from ``start`` -- with the filter state (Mahony's bias integral ``b``, the EKF's covariance
``P``) updated in place so that consecutive chunks equal one call.

Each kernel is a line-by-line transcription of ahrs' Python (ahrs/filters/{mahony,madgwick,ekf}.py,
ahrs/common/quaternion.py), keeping its operation order and its quirks:

- ``Quaternion(q)`` divides the a-priori ``q`` by its norm at the start of every update (the
  Madgwick update normalises it a second time for the Jacobian, and its ``q + qDot * dt`` is
  ``Quaternion.__add__``, a normalising constructor, before the explicit ``q_new /= norm``), and
  the zero-gyro trap (Mahony, Madgwick: ``|gyro| == 0`` returns that normalised ``q`` and leaves
  ``b`` alone) is kept; a zero
  accelerometer norm skips the correction (Mahony, Madgwick) or returns ``q`` and leaves ``P``
  unchanged (EKF), as in ahrs.
- NumPy's ``np.linalg.norm`` of a 3- or 4-vector is OpenBLAS ``ddot``: a sequential fused
  multiply-add from the first element (:func:`_norm3`, :func:`_norm4`, an LLVM ``fma``).
- ``x**2`` on a NumPy float64 scalar is libm ``pow(x, 2.0)``, which is *not* always ``x * x`` (it
  differs in the last bit for ~1 value in 1000): the kernels call ``math.pow(x, two)`` with
  ``two = 2.0`` passed in at run time so that LLVM cannot fold it to ``x * x``.
- Madgwick's ``J.T @ f`` (a 4x3 by 3 OpenBLAS ``dgemv``) is ``fma(J0, f0, J1 f1) + J2 f2`` per
  component (found by exhaustive comparison against NumPy on the OpenBLAS these kernels were written
  on; tests/test_peer_kernels.py checks the result to rounding, tests/README.md).

- The EKF's small matrix products are OpenBLAS ``dgemm``: a sequential fma over the inner index
  (:func:`_matmul`); its matrix-vector products are ``dgemv`` (orders in :func:`ekf_imu`) and its
  ``np.linalg.inv(S)`` is LAPACK ``dgesv`` as OpenBLAS implements it (:func:`inv3`).

All three therefore reproduced ahrs bit for bit on the NumPy / OpenBLAS build they were written on
(numpy's scipy-openblas 0.3.x, Haswell kernels). OpenBLAS picks its kernel per CPU, so elsewhere the
last bits differ (Madgwick by up to 2.4e-12 on an AMD EPYC): tests/test_peer_kernels.py asserts
equality within 8 times ahrs' own spread under 2-ulp input changes, which a gain off by 1e-6 exceeds
more than a hundredfold (the tolerance policy of tests/README.md).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types
from numba.extending import intrinsic

#: The exponent passed (as the ``two`` argument) to the kernels' ``math.pow``: a run-time value, so
#: that LLVM keeps libm's ``pow(x, 2.0)`` (NumPy's ``x**2``) instead of folding it to ``x * x``.
POW_TWO = 2.0


@intrinsic
def _fma(typingctx, a, b, c):  # type: ignore[no-untyped-def]
    """``a * b + c`` with one rounding (LLVM ``llvm.fma.f64``), as OpenBLAS' ``ddot`` kernel."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        return builder.fma(*args)

    return sig, codegen


@njit(cache=True, inline="always")
def _norm3(x0, x1, x2):  # type: ignore[no-untyped-def]
    """``np.linalg.norm`` of a 3-vector (OpenBLAS ``ddot``: sequential fma)."""
    return math.sqrt(_fma(x2, x2, _fma(x1, x1, x0 * x0)))


@njit(cache=True, inline="always")
def _norm4(x0, x1, x2, x3):  # type: ignore[no-untyped-def]
    """``np.linalg.norm`` of a 4-vector (OpenBLAS ``ddot``: sequential fma)."""
    return math.sqrt(_fma(x3, x3, _fma(x2, x2, _fma(x1, x1, x0 * x0))))


@njit(cache=True, inline="always")
def _step(dts, k):  # type: ignore[no-untyped-def]
    """The step ending at sample ``k``: ``dts[0]`` when ``dts`` holds one value (uniform sampling,
    the filter's own ``Dt``: the same operations as a scalar, so the same bits), else ``dts[k]``
    (per-sample ``dt``, what ahrs' update methods take as their ``dt`` argument)."""
    return dts[0] if dts.shape[0] == 1 else dts[k]


@njit(cache=True)
def mahony_imu(q_prev, gyr, acc, b, k_p, k_i, dts, two, q_out, b_out, start):  # type: ignore[no-untyped-def]
    """ahrs 0.4.0 ``Mahony.updateIMU`` for ``k = start .. n-1`` from ``q_prev``; ``b`` (3,) in place.

    ``q_out[k]`` is the updated quaternion and ``b_out[k]`` the bias integral after sample ``k``.
    ``dts`` is the step: one value (the filter's ``Dt``, uniform sampling) or one per sample
    (``updateIMU(q, gyr, acc, dt=dts[k])``), see :func:`_step`.
    """
    p0, p1, p2, p3 = q_prev[0], q_prev[1], q_prev[2], q_prev[3]
    for k in range(start, gyr.shape[0]):
        dt = _step(dts, k)
        # q = Quaternion(q): divided by its norm
        nq = _norm4(p0, p1, p2, p3)
        w, x, y, z = p0 / nq, p1 / nq, p2 / nq, p3 / nq
        g0, g1, g2 = gyr[k, 0], gyr[k, 1], gyr[k, 2]
        if _norm3(g0, g1, g2) == 0.0:  # zero-gyro trap: return q.to_array()
            p0, p1, p2, p3 = w, x, y, z
        else:
            o0, o1, o2 = g0, g1, g2
            a0, a1, a2 = acc[k, 0], acc[k, 1], acc[k, 2]
            a_norm = _norm3(a0, a1, a2)
            if a_norm > 0.0:
                # v_a = R.T @ [0, 0, 1]: the third row of q.to_DCM()
                v0 = 2.0 * (x * z - w * y)
                v1 = 2.0 * (w * x + y * z)
                v2 = 1.0 - 2.0 * (math.pow(x, two) + math.pow(y, two))
                u0, u1, u2 = a0 / a_norm, a1 / a_norm, a2 / a_norm
                m0 = u1 * v2 - u2 * v1  # np.cross(acc / a_norm, v_a)
                m1 = u2 * v0 - u0 * v2
                m2 = u0 * v1 - u1 * v0
                nki = -k_i
                b[0] = b[0] + (nki * m0) * dt  # self.b += bDot * dt
                b[1] = b[1] + (nki * m1) * dt
                b[2] = b[2] + (nki * m2) * dt
                o0 = (o0 - b[0]) + k_p * m0  # Omega - self.b + self.k_P * omega_mes
                o1 = (o1 - b[1]) + k_p * m1
                o2 = (o2 - b[2]) + k_p * m2
            # qDot = 0.5 * q.product([0, *Omega])
            d0 = 0.5 * (w * 0.0 - x * o0 - y * o1 - z * o2)
            d1 = 0.5 * (w * o0 + x * 0.0 + y * o2 - z * o1)
            d2 = 0.5 * (w * o1 - x * o2 + y * 0.0 + z * o0)
            d3 = 0.5 * (w * o2 + x * o1 - y * o0 + z * 0.0)
            w, x, y, z = w + d0 * dt, x + d1 * dt, y + d2 * dt, z + d3 * dt
            nq = _norm4(w, x, y, z)
            p0, p1, p2, p3 = w / nq, x / nq, y / nq, z / nq
        q_out[k, 0] = p0
        q_out[k, 1] = p1
        q_out[k, 2] = p2
        q_out[k, 3] = p3
        b_out[k, 0] = b[0]
        b_out[k, 1] = b[1]
        b_out[k, 2] = b[2]


@njit(cache=True)
def madgwick_imu(q_prev, gyr, acc, gain, dts, two, q_out, start):  # type: ignore[no-untyped-def]
    """ahrs 0.4.0 ``Madgwick.updateIMU`` for ``k = start .. n-1`` from ``q_prev`` (``dts``: :func:`_step`)."""
    p0, p1, p2, p3 = q_prev[0], q_prev[1], q_prev[2], q_prev[3]
    for k in range(start, gyr.shape[0]):
        dt = _step(dts, k)
        nq = _norm4(p0, p1, p2, p3)  # q = Quaternion(q)
        w, x, y, z = p0 / nq, p1 / nq, p2 / nq, p3 / nq
        g0, g1, g2 = gyr[k, 0], gyr[k, 1], gyr[k, 2]
        if _norm3(g0, g1, g2) == 0.0:  # zero-gyro trap
            p0, p1, p2, p3 = w, x, y, z
        else:
            # qDot = 0.5 * q.product([0, *gyr])  (eq. 12)
            d0 = 0.5 * (w * 0.0 - x * g0 - y * g1 - z * g2)
            d1 = 0.5 * (w * g0 + x * 0.0 + y * g2 - z * g1)
            d2 = 0.5 * (w * g1 - x * g2 + y * 0.0 + z * g0)
            d3 = 0.5 * (w * g2 + x * g1 - y * g0 + z * 0.0)
            a0, a1, a2 = acc[k, 0], acc[k, 1], acc[k, 2]
            a_norm = _norm3(a0, a1, a2)
            if a_norm > 0.0:
                u0, u1, u2 = a0 / a_norm, a1 / a_norm, a2 / a_norm
                n2 = _norm4(w, x, y, z)  # qw, qx, qy, qz = q / np.linalg.norm(q)
                qw, qx, qy, qz = w / n2, x / n2, y / n2, z / n2
                f0 = 2.0 * (qx * qz - qw * qy) - u0
                f1 = 2.0 * (qw * qx + qy * qz) - u1
                f2 = 2.0 * ((0.5 - math.pow(qx, two)) - math.pow(qy, two)) - u2
                if _norm3(f0, f1, f2) > 0.0:
                    # J rows: [-2qy, 2qz, -2qw, 2qx], [2qx, 2qw, 2qz, 2qy], [0, -4qx, -4qy, 0];
                    # gradient = J.T @ f (eq. 34), OpenBLAS dgemv order: fma(J0, f0, J1 f1) + J2 f2
                    r0 = _fma(-2.0 * qy, f0, (2.0 * qx) * f1) + 0.0 * f2
                    r1 = _fma(2.0 * qz, f0, (2.0 * qw) * f1) + (-4.0 * qx) * f2
                    r2 = _fma(-2.0 * qw, f0, (2.0 * qz) * f1) + (-4.0 * qy) * f2
                    r3 = _fma(2.0 * qx, f0, (2.0 * qy) * f1) + 0.0 * f2
                    nr = _norm4(r0, r1, r2, r3)
                    r0, r1, r2, r3 = r0 / nr, r1 / nr, r2 / nr, r3 / nr
                    d0 = d0 - gain * r0  # qDot -= self.gain * gradient  (eq. 33)
                    d1 = d1 - gain * r1
                    d2 = d2 - gain * r2
                    d3 = d3 - gain * r3
            # q_new = q + qDot * dt (eq. 13) is Quaternion.__add__, i.e. Quaternion(sum): normalised,
            # then q_new /= np.linalg.norm(q_new) normalises it a second time
            w, x, y, z = w + d0 * dt, x + d1 * dt, y + d2 * dt, z + d3 * dt
            nq = _norm4(w, x, y, z)
            w, x, y, z = w / nq, x / nq, y / nq, z / nq
            nq = _norm4(w, x, y, z)
            p0, p1, p2, p3 = w / nq, x / nq, y / nq, z / nq
        q_out[k, 0] = p0
        q_out[k, 1] = p1
        q_out[k, 2] = p2
        q_out[k, 3] = p3


@njit(cache=True)
def _matmul(a, b, out):  # type: ignore[no-untyped-def]
    """``out = a @ b`` as OpenBLAS ``dgemm`` sums these small products: a sequential fma over ``k``."""
    for i in range(a.shape[0]):
        for j in range(b.shape[1]):
            acc = a[i, 0] * b[0, j]
            for m in range(1, a.shape[1]):
                acc = _fma(a[i, m], b[m, j], acc)
            out[i, j] = acc


@njit(cache=True)
def _matmul_bt(a, b, out):  # type: ignore[no-untyped-def]
    """``out = a @ b.T`` (same order as :func:`_matmul`)."""
    for i in range(a.shape[0]):
        for j in range(b.shape[0]):
            acc = a[i, 0] * b[j, 0]
            for m in range(1, a.shape[1]):
                acc = _fma(a[i, m], b[j, m], acc)
            out[i, j] = acc


@njit(cache=True)
def inv3(s, lu, piv, out):  # type: ignore[no-untyped-def]
    """``out = np.linalg.inv(s)`` for a 3x3 ``s``, as NumPy's OpenBLAS computes it: ``dgesv(s, I)``,
    i.e. ``dgetf2`` (left-looking LU with partial pivoting, the column scaled by the pivot's
    reciprocal; ``ddot`` / ``dgemv`` as sequential fma) and ``dgetrs`` (the row swaps, then the
    unit-lower and upper ``dtrsm`` kernels: two rows solved together and the third after a
    ``dgemm`` update, the diagonal applied as its reciprocal). ``lu`` (3, 3) and ``piv`` (3,) int
    are scratch. (Operation order read from OpenBLAS' getf2/getrs/trsm kernels and confirmed bit for
    bit against NumPy by tests/test_peer_kernels.py, pivoting included.) A zero pivot raises
    ``ValueError("Singular matrix")`` (NumPy: ``LinAlgError``)."""
    for i in range(3):
        for j in range(3):
            lu[i, j] = s[i, j]
    for j in range(3):
        for i in range(j):  # the earlier row swaps, on column j
            pi = piv[i]
            if pi != i:
                lu[i, j], lu[pi, j] = lu[pi, j], lu[i, j]
        for i in range(1, j):  # unit-lower trsv on column j (ddot: sequential fma from 0)
            acc = 0.0
            for m in range(i):
                acc = _fma(lu[i, m], lu[m, j], acc)
            lu[i, j] = lu[i, j] - acc
        if j > 0:  # dgemv: lu[j:, j] -= lu[j:, :j] @ lu[:j, j]
            for i in range(j, 3):
                acc = 0.0
                for m in range(j):
                    acc = _fma(lu[i, m], lu[m, j], acc)
                lu[i, j] = lu[i, j] - acc
        jp = j
        for i in range(j + 1, 3):  # idamax: the first largest magnitude
            if abs(lu[i, j]) > abs(lu[jp, j]):
                jp = i
        piv[j] = jp
        if lu[jp, j] == 0.0:
            raise ValueError("Singular matrix")
        r = 1.0 / lu[jp, j]
        if jp != j:
            for m in range(j + 1):
                lu[j, m], lu[jp, m] = lu[jp, m], lu[j, m]
        for i in range(j + 1, 3):
            lu[i, j] = lu[i, j] * r
    r0, r1, r2 = 1.0 / lu[0, 0], 1.0 / lu[1, 1], 1.0 / lu[2, 2]
    for col in range(3):
        c0 = 1.0 if col == 0 else 0.0
        c1 = 1.0 if col == 1 else 0.0
        c2 = 1.0 if col == 2 else 0.0
        if piv[0] == 1:  # dlaswp on the identity
            c0, c1 = c1, c0
        elif piv[0] == 2:
            c0, c2 = c2, c0
        if piv[1] == 2:
            c1, c2 = c2, c1
        # unit lower: rows 0-1 solved together, row 2 after a dgemm update
        c1 = _fma(-c0, lu[1, 0], c1)
        c2 = c2 - _fma(lu[2, 1], c1, lu[2, 0] * c0)
        # upper, from the bottom: row 2, a dgemm update of rows 0-1, then rows 1 and 0
        x2 = c2 * r2
        c0 = c0 - lu[0, 2] * x2
        c1 = c1 - lu[1, 2] * x2
        x1 = c1 * r1
        c0 = _fma(-x1, lu[0, 1], c0)
        out[0, col] = c0 * r0
        out[1, col] = x1
        out[2, col] = x2


@njit(cache=True)
def ekf_imu(q_prev, gyr, acc, p_cov, g_noise, a_noise, a_ref, dts, two, q_out, start):  # type: ignore[no-untyped-def]
    """ahrs 0.4.0 ``EKF.update`` without magnetometer for ``k = start .. n-1``; ``p_cov`` (4, 4) in place.

    ``a_ref`` is the EKF's gravity reference (``(0, 0, 1)`` for ``frame='NED'``); ``g_noise`` and
    ``a_noise`` its ``var_gyr`` and ``var_acc`` (``R = a_noise I_3``); ``dts`` the step
    (:func:`_step`: ``update(q, gyr, acc, dt=dts[k])``). Every matrix product is in
    ahrs' association order with OpenBLAS' summation order (:func:`_matmul`; ``A @ x`` of a
    C-ordered 4x4 is ``(p0 + p2) + (p1 + p3)``, of a 4x3 ``fma(a2, x2, fma(a0, x0, a1 x1))``, of a
    transposed 3x3 ``fma(a0, x0, a1 x1) + a2 x2``) and ``inv`` is :func:`inv3`. Arrays are written
    element by element (no slice or tuple targets: numba compiles those several times slower).
    """
    q = q_prev.copy()
    f_mat = np.empty((4, 4))
    w_mat = np.empty((4, 3))
    gw = np.empty((4, 3))
    fp = np.empty((4, 4))
    p_t = np.empty((4, 4))
    h_mat = np.empty((3, 4))
    hp = np.empty((3, 4))
    s = np.empty((3, 3))
    lu = np.empty((3, 3))
    piv = np.zeros(3, dtype=np.int64)
    s_inv = np.empty((3, 3))
    ph = np.empty((4, 3))
    k_gain = np.empty((4, 3))
    kh = np.empty((4, 4))
    q_t = np.empty(4)
    r0, r1, r2 = a_ref[0], a_ref[1], a_ref[2]
    for k in range(start, gyr.shape[0]):
        a0, a1, a2 = acc[k, 0], acc[k, 1], acc[k, 2]
        a_norm = _norm3(a0, a1, a2)
        if a_norm == 0.0:  # ahrs: return q (P unchanged)
            for i in range(4):
                q_out[k, i] = q[i]
            continue
        z0, z1, z2 = a0 / a_norm, a1 / a_norm, a2 / a_norm
        h = 0.5 * _step(dts, k)
        x0, x1, x2 = h * gyr[k, 0], h * gyr[k, 1], h * gyr[k, 2]
        # ----- prediction: q_t = (I + dt/2 Omega(g)) @ q ; F = I + Omega(dt/2 g) (the same matrix)
        f_mat[0, 0] = 1.0
        f_mat[0, 1] = -x0
        f_mat[0, 2] = -x1
        f_mat[0, 3] = -x2
        f_mat[1, 0] = x0
        f_mat[1, 1] = 1.0
        f_mat[1, 2] = x2
        f_mat[1, 3] = -x1
        f_mat[2, 0] = x1
        f_mat[2, 1] = -x2
        f_mat[2, 2] = 1.0
        f_mat[2, 3] = x0
        f_mat[3, 0] = x2
        f_mat[3, 1] = x1
        f_mat[3, 2] = -x0
        f_mat[3, 3] = 1.0
        for i in range(4):
            q_t[i] = (f_mat[i, 0] * q[0] + f_mat[i, 2] * q[2]) + (f_mat[i, 1] * q[1] + f_mat[i, 3] * q[3])
        # W = dt/2 [[-q_v^T], [q_w I + [q_v]x]] ; Q_t = (g_noise * W) @ W.T
        w_mat[0, 0] = -q[1]
        w_mat[0, 1] = -q[2]
        w_mat[0, 2] = -q[3]
        w_mat[1, 0] = q[0]
        w_mat[1, 1] = -q[3]
        w_mat[1, 2] = q[2]
        w_mat[2, 0] = q[3]
        w_mat[2, 1] = q[0]
        w_mat[2, 2] = -q[1]
        w_mat[3, 0] = -q[2]
        w_mat[3, 1] = q[1]
        w_mat[3, 2] = q[0]
        for i in range(4):
            for j in range(3):
                w_mat[i, j] = h * w_mat[i, j]
                gw[i, j] = g_noise * w_mat[i, j]
        # P_t = (F @ P) @ F.T + Q_t
        _matmul(f_mat, p_cov, fp)
        _matmul_bt(fp, f_mat, p_t)
        _matmul_bt(gw, w_mat, kh)  # Q_t (kh is scratch here)
        for i in range(4):
            for j in range(4):
                p_t[i, j] = p_t[i, j] + kh[i, j]
        # ----- correction: y = h(q_t) = C(q_t / |q_t|).T @ a_ref
        nq = _norm4(q_t[0], q_t[1], q_t[2], q_t[3])
        w, x, yq, zq = q_t[0] / nq, q_t[1] / nq, q_t[2] / nq, q_t[3] / nq
        c00 = 1.0 - 2.0 * (math.pow(yq, two) + math.pow(zq, two))
        c01 = 2.0 * (x * yq - w * zq)
        c02 = 2.0 * (x * zq + w * yq)
        c10 = 2.0 * (x * yq + w * zq)
        c11 = 1.0 - 2.0 * (math.pow(x, two) + math.pow(zq, two))
        c12 = 2.0 * (yq * zq - w * x)
        c20 = 2.0 * (x * zq - w * yq)
        c21 = 2.0 * (w * x + yq * zq)
        c22 = 1.0 - 2.0 * (math.pow(x, two) + math.pow(yq, two))
        y0 = _fma(c00, r0, c10 * r1) + c20 * r2
        y1 = _fma(c01, r0, c11 * r1) + c21 * r2
        y2 = _fma(c02, r0, c12 * r1) + c22 * r2
        v0, v1, v2 = z0 - y0, z1 - y1, z2 - y2
        # H = dhdq(q_t) (the unnormalised q_t), 'normal' mode, no magnetometer
        qw, qx, qy, qz = q_t[0], q_t[1], q_t[2], q_t[3]
        h_mat[0, 0] = 2.0 * (r0 * qw + r1 * qz - r2 * qy)
        h_mat[0, 1] = 2.0 * (r0 * qx + r1 * qy + r2 * qz)
        h_mat[0, 2] = 2.0 * (-r0 * qy + r1 * qx - r2 * qw)
        h_mat[0, 3] = 2.0 * (-r0 * qz + r1 * qw + r2 * qx)
        h_mat[1, 0] = 2.0 * (-r0 * qz + r1 * qw + r2 * qx)
        h_mat[1, 1] = 2.0 * (r0 * qy - r1 * qx + r2 * qw)
        h_mat[1, 2] = 2.0 * (r0 * qx + r1 * qy + r2 * qz)
        h_mat[1, 3] = 2.0 * (-r0 * qw - r1 * qz + r2 * qy)
        h_mat[2, 0] = 2.0 * (r0 * qy - r1 * qx + r2 * qw)
        h_mat[2, 1] = 2.0 * (r0 * qz - r1 * qw - r2 * qx)
        h_mat[2, 2] = 2.0 * (r0 * qw + r1 * qz - r2 * qy)
        h_mat[2, 3] = 2.0 * (r0 * qx + r1 * qy + r2 * qz)
        # S = (H @ P_t) @ H.T + R ; K = (P_t @ H.T) @ inv(S)
        _matmul(h_mat, p_t, hp)
        _matmul_bt(hp, h_mat, s)
        for i in range(3):
            for j in range(3):
                s[i, j] = s[i, j] + (a_noise if i == j else 0.0)
        inv3(s, lu, piv, s_inv)
        _matmul_bt(p_t, h_mat, ph)
        _matmul(ph, s_inv, k_gain)
        # P = (I - K @ H) @ P_t
        _matmul(k_gain, h_mat, kh)
        for i in range(4):
            for j in range(4):
                kh[i, j] = (1.0 if i == j else 0.0) - kh[i, j]
        _matmul(kh, p_t, p_cov)
        # q = q_t + K @ v, normalised
        for i in range(4):
            q[i] = q_t[i] + _fma(k_gain[i, 2], v2, _fma(k_gain[i, 0], v0, k_gain[i, 1] * v1))
        nq = _norm4(q[0], q[1], q[2], q[3])
        for i in range(4):
            q[i] = q[i] / nq
        for i in range(4):
            q_out[k, i] = q[i]


__all__ = ["POW_TWO", "ekf_imu", "inv3", "madgwick_imu", "mahony_imu"]
