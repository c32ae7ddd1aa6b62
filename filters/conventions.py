"""The one place that owns frames, quaternion order and the Euler sequence.

Everything else in ``filters`` and ``testbench`` calls these functions; nothing else converts
between quaternions, direction-cosine matrices and Euler angles.

Conventions (design.md section 3, pinned by ``tests/test_conventions.py``)
-------------------------------------------------------------------------
- Navigation frame n: ENU (x East, y North, z Up). MuJoCo world axes are ENU.
- Body frame b: x right, y forward, z up. On the turntable at its zero position the main axis
  (roll) is body y and the pitch axis is body x.
- Quaternion: scalar first ``[w, x, y, z]``, rotating body vectors into n, i.e. ``q_b^n`` with
  ``v^n = C_b^n v^b``. This is MuJoCo's ``framequat`` / ``xquat`` and the paper's convention.
  scipy's ``Rotation`` is scalar last; :func:`to_rotation` and :func:`from_rotation` are the only
  places that reorder.
- Euler angles (paper eq. (6), erratum 4.1 of design.md): heading psi about z, pitch theta about x,
  roll gamma about y, ``C_b^n = Rz(psi) Rx(theta) Ry(gamma)`` (scipy intrinsic ``"ZXY"``).
  Extraction (paper eq. (7), erratum 4.2 -- the print's ``arctan(-T32/T33)`` and ``arctan(T12/T22)``
  are wrong): ``theta = asin(T32)``, ``gamma = atan2(-T31, T33)``, ``psi = atan2(-T12, T22)``.
  Heading is positive counter-clockwise seen from above.
- Euler arrays are ordered ``[roll, pitch, heading]`` (the order of the paper's tables), radians.
- Accelerometer reads specific force ``f = C_n^b (a - g_vec)``: ``+g`` on body z when level.

Foreign conventions (recordings in, users' estimators)
------------------------------------------------------
Other software presents the same physics in other frames; these maps are exact (signed axis
permutations, no rounding), so data taken out into a foreign frame and back are bit for bit ours.

- Body frames (:data:`BODY_FRAMES`): ``rfu`` (ours: x right, y forward, z up; alias ``ours``),
  ``flu`` (ROS REP-103: x forward, y left, z up), ``frd`` (aerospace, PX4: x forward, y right,
  z down). A body vector in frame ``f`` is ours as ``v_ours = P_f v_f``.
- Navigation frames (:data:`NAV_FRAMES`): ``enu`` (ours, ROS) and ``ned``; ``v_ours = N_m v_m``.
- An attitude ``C_f^m`` (foreign body in foreign nav) is ours as ``C_b^n = N_m C_f^m P_f^T``
  (:func:`attitude_to_ours`).
- Quaternion order (:data:`QUATERNION_ORDERS`): ``wxyz`` (ours, MuJoCo, ahrs, Fusion) or ``xyzw``
  (scipy, ROS messages, Eigen's coeffs()); what it maps (:data:`QUATERNION_MAPS`): ``body_to_nav``
  (ours, ``v^n = C(q) v^b``) or ``nav_to_body`` (its conjugate). :func:`quaternion_to_ours` undoes
  both, then the frames.
- Euler angles of a foreign frame (:func:`euler_in_frame`): REP-103 / aerospace roll about x,
  pitch about y, yaw about z (``Rz Ry Rx``) for ``flu`` and ``frd``; ours for ``rfu``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:  # imported where used: scipy.spatial costs ~0.3 s of every command's start
    from scipy.spatial.transform import Rotation

#: Default local gravity magnitude (m/s^2); configs may override it.
STANDARD_GRAVITY = 9.80665

#: Euler sequence for scipy: intrinsic z (heading), x (pitch), y (roll).
EULER_SEQUENCE = "ZXY"

#: Column order of every Euler array in the project.
EULER_NAMES = ("roll", "pitch", "heading")

FloatArray = NDArray[np.float64]


def _real(a: ArrayLike, name: str) -> FloatArray:
    """``a`` as float64; ``TypeError`` unless it holds real numbers (the input contract of :mod:`filters`)."""
    arr = np.asarray(a)
    if arr.dtype.kind not in "fiu":
        raise TypeError(f"{name} must hold real numbers (a float or int dtype), got dtype {arr.dtype}")
    return arr.astype(np.float64, copy=False)


def rotation_class() -> type[Rotation]:
    """scipy's ``Rotation``, imported on first use: ``scipy.spatial`` (with ``scipy.sparse``,
    ``scipy.special`` and ``scipy.linalg``) takes about 0.3 s to import, which a command that never
    builds a ``Rotation`` (``testbench process`` in our frames, for one) need not pay."""
    from scipy.spatial.transform import Rotation

    return Rotation


def to_rotation(q: ArrayLike) -> Rotation:
    """scipy ``Rotation`` from scalar-first quaternion(s) ``q_b^n`` of shape (4,) or (N, 4)."""
    q = _real(q, "q")
    return rotation_class().from_quat(q[..., [1, 2, 3, 0]])


def from_rotation(r: Rotation) -> FloatArray:
    """Scalar-first quaternion(s) ``[w, x, y, z]`` from a scipy ``Rotation``, with ``w >= 0``."""
    q = r.as_quat()[..., [3, 0, 1, 2]]
    return canonical(q)


def canonical(q: ArrayLike) -> FloatArray:
    """Return the quaternion(s) with a non-negative scalar part (``q`` and ``-q`` are one rotation)."""
    q = _real(q, "q")
    sign = np.where(q[..., :1] < 0.0, -1.0, 1.0)
    return q * sign


def quat_to_dcm(q: ArrayLike) -> FloatArray:
    """Direction-cosine matrix ``C_b^n`` (paper eq. (2)-(3), erratum 4.1: the standard form).

    Parameters
    ----------
    q : array_like, shape (4,) or (N, 4)
        Scalar-first unit quaternion(s) ``q_b^n``.

    Returns
    -------
    ndarray, shape (3, 3) or (N, 3, 3)
        ``C_b^n`` such that ``v^n = C_b^n @ v^b``; entry ``[i-1, j-1]`` is the paper's ``T_ij``.
    """
    q = _real(q, "q")
    entries = _dcm_entries(q, [(i, j) for i in range(3) for j in range(3)])
    return np.stack(entries, axis=-1).reshape(q.shape[:-1] + (3, 3))


def _dcm_entries(q: FloatArray, which: list[tuple[int, int]]) -> list[FloatArray]:
    """Entries ``[i, j]`` (0-based) of ``C_b^n`` from quaternion(s) ``q`` (float64, scalar first),
    each a contiguous array of shape ``q.shape[:-1]``.

    scipy's own arithmetic (``Rotation.from_quat`` normalises by ``sqrt(x^2 + y^2 + z^2 + w^2)``,
    then ``as_matrix``), in one compiled pass (:func:`filters._kernels.dcm_entries_loop`): the same
    bits (tests/test_conventions.py), and only the entries asked for (:func:`quat_to_euler` needs
    five).
    """
    from filters._kernels import dcm_entries_loop

    if q.shape[-1:] != (4,):
        raise ValueError(f"Expected `quat` to have shape (..., 4), got {q.shape}.")
    flat = np.ascontiguousarray(q.reshape(-1, 4))
    out = np.empty((len(which), flat.shape[0]))
    if not dcm_entries_loop(flat, np.array([3 * i + j for i, j in which], dtype=np.int64), out):
        raise ValueError("Found zero norm quaternions in `quat`.")
    return [row.reshape(q.shape[:-1]) for row in out]


def dcm_to_quat(c: ArrayLike) -> FloatArray:
    """Scalar-first quaternion(s) ``q_b^n`` from ``C_b^n`` of shape (3, 3) or (N, 3, 3)."""
    return from_rotation(rotation_class().from_matrix(_real(c, "c")))


def rotation_dcm_to_quat(c: ArrayLike) -> FloatArray:
    """Scalar-first ``q_b^n`` (``w >= 0``) from ``C_b^n`` known to be a rotation matrix (built from a
    unit quaternion, say): :func:`dcm_to_quat` without its determinant and orthogonality checks.

    scipy's ``Rotation.from_matrix(c, assume_valid=True)`` arithmetic written out (Shepperd's method:
    the branch of the largest of the diagonal and the trace, then normalised), so the same bits at a
    fraction of the cost (tests/test_conventions.py).
    """
    c = _real(c, "c")
    if c.shape[-2:] != (3, 3):
        raise ValueError(f"Expected `matrix` to have shape (..., 3, 3), got {c.shape}.")
    m = c.reshape(-1, 3, 3)
    trace = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    choice = np.argmax(np.stack([m[:, 0, 0], m[:, 1, 1], m[:, 2, 2], trace], axis=-1), axis=-1)
    q = np.empty((m.shape[0], 4))  # scalar last, as scipy builds it
    for i in range(3):
        sel = choice == i
        if not sel.any():
            continue
        j, k = (i + 1) % 3, (i + 2) % 3
        s = m[sel]
        q[sel, i] = 1 - trace[sel] + 2 * s[:, i, i]
        q[sel, j] = s[:, j, i] + s[:, i, j]
        q[sel, k] = s[:, k, i] + s[:, i, k]
        q[sel, 3] = s[:, k, j] - s[:, j, k]
    sel = choice == 3
    if sel.any():
        s = m[sel]
        q[sel, 0] = s[:, 2, 1] - s[:, 1, 2]
        q[sel, 1] = s[:, 0, 2] - s[:, 2, 0]
        q[sel, 2] = s[:, 1, 0] - s[:, 0, 1]
        q[sel, 3] = 1 + trace[sel]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return canonical(q[:, [3, 0, 1, 2]].reshape(c.shape[:-2] + (4,)))


def quat_via_dcm(q: ArrayLike) -> FloatArray:
    """``rotation_dcm_to_quat(quat_to_dcm(q))``: quaternion(s) ``(N, 4)`` through ``C_b^n`` and back,
    normalised with ``w >= 0``, in one compiled pass with those functions' arithmetic (the same
    bits; tests/test_conventions.py). How an estimate in another library's quaternion convention
    comes back into ours when the frames coincide (the peers)."""
    from filters._kernels import quat_via_dcm_loop

    q = np.ascontiguousarray(_real(q, "q"))
    if q.ndim != 2 or q.shape[1] != 4:
        raise ValueError(f"Expected `quat` to have shape (N, 4), got {q.shape}.")
    if not np.all(np.linalg.norm(q, axis=1) > 0.0):
        raise ValueError("Found zero norm quaternions in `quat`.")
    out = np.empty_like(q)
    quat_via_dcm_loop(q, out)
    return out


#: Below this ``cos(pitch)`` (pitch within 1e-4 rad = 0.006 deg of +-90 deg) :func:`dcm_to_euler`
#: switches from eq. (7) to its gimbal-lock-safe form.
GIMBAL_LOCK_COS = 1e-4


def dcm_to_euler(c: ArrayLike) -> FloatArray:
    """Euler angles ``[roll, pitch, heading]`` (rad) from ``C_b^n`` (paper eq. (7), erratum 4.2).

    ``pitch = asin(T32)``, ``roll = atan2(-T31, T33)``, ``heading = atan2(-T12, T22)``; ``T32`` is
    clipped to [-1, 1] so rounding (a slightly non-orthonormal input) never gives NaN.

    Near gimbal lock (``cos(pitch) = hypot(T31, T33) < GIMBAL_LOCK_COS``) roll and heading are
    ill-conditioned in eq. (7) (rounding / cos(pitch)), so there the same angles are computed in a
    form that is exact to rounding: ``heading = atan2(-T12, T22)`` (any value at exact lock), then
    ``M = Rz(heading)^T C = Rx(pitch) Ry(roll)`` gives ``roll = atan2(M13, M11)`` and
    ``pitch = atan2(T32, hypot(T12, T22))``. So ``euler_to_dcm(dcm_to_euler(C))`` reproduces ``C``
    everywhere, including exactly at +-90 deg, where roll and heading are not separable and the
    split is the one with ``heading = atan2(-T12, T22)`` (``0`` or ``pi`` when both are exactly 0).
    """
    c = _real(c, "c")
    return _euler_of(*[c[..., i, j] for i, j in _EQ7], lambda: [c[..., i, j] for i, j in _LOCK])


#: The entries ``[i, j]`` eq. (7) reads (T31, T32, T33, T12, T22), and those its gimbal-lock form adds.
_EQ7 = [(2, 0), (2, 1), (2, 2), (0, 1), (1, 1)]
_LOCK = [(0, 0), (1, 0), (0, 2), (1, 2)]


def _euler_of(
    t31: FloatArray,
    t32: FloatArray,
    t33: FloatArray,
    t12: FloatArray,
    t22: FloatArray,
    lock_entries: Callable[[], list[FloatArray]],
) -> FloatArray:
    """:func:`dcm_to_euler` from the entries it reads (``lock_entries()``: T11, T21, T13, T23)."""
    pitch = np.arcsin(np.clip(t32, -1.0, 1.0))
    roll = np.arctan2(-t31, t33)
    heading = np.arctan2(-t12, t22)
    lock = np.hypot(t31, t33) < GIMBAL_LOCK_COS
    if np.any(lock):
        t11, t21, t13, t23 = lock_entries()
        ch, sh = np.cos(heading), np.sin(heading)
        m11 = ch * t11 + sh * t21
        m13 = ch * t13 + sh * t23
        roll = np.where(lock, np.arctan2(m13, m11), roll)
        pitch = np.where(lock, np.arctan2(t32, np.hypot(t12, t22)), pitch)
    return np.stack([roll, pitch, heading], axis=-1)


def quat_to_euler(q: ArrayLike) -> FloatArray:
    """Euler angles ``[roll, pitch, heading]`` (rad) from scalar-first ``q_b^n`` (eq. (2), (7)):
    ``dcm_to_euler(quat_to_dcm(q))``, computing only the entries eq. (7) reads (the same bits)."""
    q = _real(q, "q")
    return _euler_of(*_dcm_entries(q, _EQ7), lambda: _dcm_entries(q, _LOCK))


def euler_to_dcm(euler: ArrayLike) -> FloatArray:
    """``C_b^n = Rz(heading) Rx(pitch) Ry(roll)`` (eq. (6), erratum 4.1) from ``[roll, pitch, heading]``."""
    return euler_to_rotation(euler).as_matrix()


def euler_to_rotation(euler: ArrayLike) -> Rotation:
    """scipy ``Rotation`` for ``[roll, pitch, heading]`` (rad), shape (3,) or (N, 3)."""
    e = _real(euler, "euler")
    return rotation_class().from_euler(EULER_SEQUENCE, e[..., [2, 1, 0]])


def euler_to_quat(euler: ArrayLike) -> FloatArray:
    """Scalar-first ``q_b^n`` from ``[roll, pitch, heading]`` (rad)."""
    return from_rotation(euler_to_rotation(euler))


def quat_multiply(p: ArrayLike, q: ArrayLike) -> FloatArray:
    """Hamilton product ``p ⊗ q`` of scalar-first quaternions (broadcast over leading axes)."""
    p = _real(p, "p")
    q = _real(q, "q")
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def quat_conjugate(q: ArrayLike) -> FloatArray:
    """Conjugate (inverse for unit quaternions) of scalar-first quaternion(s)."""
    q = np.array(_real(q, "q"))
    q[..., 1:] *= -1.0
    return q


def body_to_nav(q: ArrayLike, v_b: ArrayLike) -> FloatArray:
    """Rotate body-frame vector(s) into the navigation frame: ``v^n = C_b^n v^b``.

    ``q`` unit quaternion(s) ``q_b^n`` (..., 4), scalar first; ``v_b`` (..., 3); broadcast. Computed
    row by row as ``v + w t + u x t`` with ``t = 2 u x v`` (``q = [w, u]``) in plain numpy, so each
    row's bits do not depend on how many rows are rotated together (scipy's ``Rotation.apply`` rounds
    a single rotation differently from a batch); equal to ``Rotation.apply`` to rounding (tested).
    """
    q = _real(q, "q")
    v = _real(v_b, "v_b")
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def nav_to_body(q: ArrayLike, v_n: ArrayLike) -> FloatArray:
    """Rotate navigation-frame vector(s) into the body frame: ``v^b = C_n^b v^n = (C_b^n)^T v^n``."""
    return body_to_nav(quat_conjugate(q), v_n)


def gravity_specific_force(q: ArrayLike, gravity: float = STANDARD_GRAVITY) -> FloatArray:
    """Specific force of a body at rest: ``C_n^b (0, 0, g)`` (reads ``+g`` on body z when level)."""
    if isinstance(gravity, bool) or not isinstance(gravity, int | float | np.integer | np.floating):
        raise TypeError(f"gravity must be a real number (float or int), got {type(gravity).__name__}")
    q = _real(q, "q")
    up = np.zeros(q.shape[:-1] + (3,))
    up[..., 2] = gravity
    return nav_to_body(q, up)


def wrap_angle(a: ArrayLike) -> FloatArray:
    """Wrap angle(s) in radians to ``[-pi, pi)``: ``(a + pi) mod 2 pi - pi``.

    The floating-point remainder is taken only where ``a + pi`` lies outside ``[0, 2 pi)`` (and only
    of those elements); inside, it is ``a + pi`` itself, so the result is bit for bit
    ``(a + pi) % (2 pi) - pi`` at a fraction of the cost (scoring wraps every error track;
    tests/test_conventions.py checks the identity).
    """
    a = _real(a, "a")
    x = np.asarray(a + np.pi)
    inside = (x >= 0.0) & (x < 2.0 * np.pi)
    if not np.all(inside):
        outside = ~inside
        x[outside] = np.remainder(x[outside], 2.0 * np.pi)
    return x - np.pi


def euler_error(estimate: ArrayLike, truth: ArrayLike) -> FloatArray:
    """Euler error ``estimate - truth`` (rad), each angle wrapped to ``[-pi, pi)`` (heading wrap).

    ``wrap_angle(estimate - truth)``; for two arrays of one shape the difference and the wrap are
    one compiled pass (:func:`filters._kernels.wrap_difference_loop`, the same operations), which
    hands over to :func:`wrap_angle` when an element needs its remainder (or is NaN): the same bits
    either way (tests/test_conventions.py).
    """
    e, t = _real(estimate, "estimate"), _real(truth, "truth")
    if e.shape == t.shape and e.ndim and e.size:
        from filters._kernels import wrap_difference_loop

        out = np.empty(e.shape)
        if wrap_difference_loop(np.ravel(e), np.ravel(t), out.reshape(-1)) == 0:
            return out
    return wrap_angle(e - t)


# --------------------------------------------------------------------------------------------------
# Foreign conventions (module docstring): exact maps between other software's frames and ours

#: Body frames: ``(source axis, sign)`` for each of our axes x (right), y (forward), z (up).
BODY_FRAMES: dict[str, tuple[tuple[int, float], tuple[int, float], tuple[int, float]]] = {
    "rfu": ((0, 1.0), (1, 1.0), (2, 1.0)),  # ours: taken as is
    "flu": ((1, -1.0), (0, 1.0), (2, 1.0)),  # ROS REP-103: right = -left, forward = x
    "frd": ((1, 1.0), (0, 1.0), (2, -1.0)),  # aerospace: right = y, forward = x, up = -down
}
#: Other names of a body frame (``ours`` is ``rfu``).
BODY_FRAME_ALIASES = {"ours": "rfu"}
#: Navigation frames: the same form, for our nav axes x (east), y (north), z (up).
NAV_FRAMES: dict[str, tuple[tuple[int, float], tuple[int, float], tuple[int, float]]] = {
    "enu": ((0, 1.0), (1, 1.0), (2, 1.0)),  # ours and ROS REP-103
    "ned": ((1, 1.0), (0, 1.0), (2, -1.0)),  # east = y, north = x, up = -down
}
#: Component orders of a quaternion array: scalar first (ours) or scalar last.
QUATERNION_ORDERS = ("wxyz", "xyzw")
#: What a quaternion rotates: body vectors into nav (ours, ``q_b^n``) or nav vectors into body.
QUATERNION_MAPS = ("body_to_nav", "nav_to_body")


def body_frame_name(frame: str) -> str:
    """The canonical name of body frame ``frame`` (``ours`` -> ``rfu``); ``ValueError`` if unknown."""
    name = BODY_FRAME_ALIASES.get(frame, frame)
    if name not in BODY_FRAMES:
        known = ", ".join([*BODY_FRAMES, *BODY_FRAME_ALIASES])
        raise ValueError(f"unknown body frame {frame!r} (known: {known})")
    return name


def _axes_matrix(axes: tuple[tuple[int, float], ...]) -> FloatArray:
    m = np.zeros((3, 3))
    for row, (col, sign) in enumerate(axes):
        m[row, col] = sign
    return m


def body_to_ours(v: ArrayLike, frame: str) -> FloatArray:
    """Body vectors ``(N, 3)`` given in ``frame`` (:data:`BODY_FRAMES`) as our body axes, exactly."""
    v = _real(v, "v")
    axes = BODY_FRAMES[body_frame_name(frame)]
    out = np.empty_like(v, dtype=np.float64)
    for row, (col, sign) in enumerate(axes):
        out[..., row] = v[..., col] if sign > 0 else -v[..., col]
    return out


def body_from_ours(v: ArrayLike, frame: str) -> FloatArray:
    """The inverse of :func:`body_to_ours`: our body vectors ``(N, 3)`` in frame ``frame``, exactly."""
    v = _real(v, "v")
    axes = BODY_FRAMES[body_frame_name(frame)]
    out = np.empty_like(v, dtype=np.float64)
    for row, (col, sign) in enumerate(axes):
        out[..., col] = v[..., row] if sign > 0 else -v[..., row]
    return out


def attitude_to_ours(q: ArrayLike, body: str, nav: str) -> FloatArray:
    """Attitudes ``q_f^m`` (N, 4, scalar first) of body frame ``body`` in nav ``nav`` as our ``q_b^n``:
    ``C_b^n = N_m C_f^m P_f^T``."""
    p = _axes_matrix(BODY_FRAMES[body_frame_name(body)])
    n = _axes_matrix(NAV_FRAMES[nav])
    return dcm_to_quat(n @ quat_to_dcm(_real(q, "q")) @ p.T)


def attitude_from_ours(q: ArrayLike, body: str, nav: str) -> FloatArray:
    """The inverse of :func:`attitude_to_ours`: our ``q_b^n`` as ``q_f^m`` (scalar first)."""
    p = _axes_matrix(BODY_FRAMES[body_frame_name(body)])
    n = _axes_matrix(NAV_FRAMES[nav])
    return dcm_to_quat(n.T @ quat_to_dcm(_real(q, "q")) @ p)


def is_our_convention(body: str, nav: str, order: str, maps: str) -> bool:
    """Whether these are exactly our frames and quaternion convention (then nothing is converted)."""
    return body_frame_name(body) == "rfu" and nav == "enu" and order == "wxyz" and maps == "body_to_nav"


def quaternion_to_ours(q: ArrayLike, *, body: str, nav: str, order: str, maps: str) -> FloatArray:
    """Quaternions (N, 4) in a foreign convention as our ``q_b^n`` ``[w, x, y, z]``.

    ``order`` (:data:`QUATERNION_ORDERS`) is undone first (``xyzw`` -> ``wxyz``), then ``maps``
    (:data:`QUATERNION_MAPS`; ``nav_to_body`` is conjugated into ``q_f^m``), then the frames
    (:func:`attitude_to_ours`). Our own convention is returned as given (the same array, no copy).
    """
    if order not in QUATERNION_ORDERS:
        raise ValueError(f"unknown quaternion order {order!r} (known: {', '.join(QUATERNION_ORDERS)})")
    if maps not in QUATERNION_MAPS:
        raise ValueError(f"unknown quaternion map {maps!r} (known: {', '.join(QUATERNION_MAPS)})")
    if nav not in NAV_FRAMES:
        raise ValueError(f"unknown navigation frame {nav!r} (known: {', '.join(NAV_FRAMES)})")
    q = _real(q, "q")
    if is_our_convention(body, nav, order, maps):
        return q
    if order == "xyzw":
        q = q[..., [3, 0, 1, 2]]
    if maps == "nav_to_body":
        q = quat_conjugate(q)
    if body_frame_name(body) == "rfu" and nav == "enu":
        return np.array(q)
    return attitude_to_ours(q, body, nav)


def quaternion_from_ours(q: ArrayLike, *, body: str, nav: str, order: str, maps: str) -> FloatArray:
    """The inverse of :func:`quaternion_to_ours` (our ``q_b^n`` in a foreign convention)."""
    q = _real(q, "q")
    if is_our_convention(body, nav, order, maps):
        return q
    if not (body_frame_name(body) == "rfu" and nav == "enu"):
        q = attitude_from_ours(q, body, nav)
    if maps == "nav_to_body":
        q = quat_conjugate(q)
    return np.array(q[..., [1, 2, 3, 0]] if order == "xyzw" else q)


#: Euler sequence (scipy, intrinsic) of a foreign body frame's own angles: yaw about z, pitch about
#: y, roll about x -- REP-103's roll/pitch/yaw (tf2 ``getRPY``) of an FLU body in ENU and the
#: aerospace 3-2-1 angles of an FRD body in NED. Ours (``rfu``) keep eq. (6) (:data:`EULER_SEQUENCE`).
FOREIGN_EULER_SEQUENCE = "ZYX"


def euler_in_frame(q: ArrayLike, body: str) -> FloatArray:
    """Euler angles ``[roll, pitch, heading]`` (rad) of attitudes ``q_f^m`` (N, 4, scalar first) of body
    frame ``body`` in the convention that frame's users read.

    ``rfu`` (ours): eq. (6)-(7) (:func:`quat_to_euler`: roll about body y, pitch about body x).
    ``flu`` / ``frd``: ``C_f^m = Rz(yaw) Ry(pitch) Rx(roll)`` (:data:`FOREIGN_EULER_SEQUENCE`): roll
    about the forward axis x, pitch about y (REP-103: y left, so nose down is positive pitch; FRD:
    y right, nose up positive), yaw about z (FLU/ENU counter-clockwise, FRD/NED clockwise from
    above). Roll in ``[-pi, pi]``, pitch in ``[-pi/2, pi/2]``, yaw in ``[-pi, pi]``.
    """
    q = _real(q, "q")
    if body_frame_name(body) == "rfu":
        return quat_to_euler(q)
    zyx = to_rotation(q).as_euler(FOREIGN_EULER_SEQUENCE)
    return np.asarray(zyx[..., ::-1], dtype=np.float64)


def heading_zero(body: str, nav: str) -> float:
    """The heading (rad, :func:`euler_in_frame`) our zero attitude has in frame ``body`` / ``nav``.

    Ours: body y (forward) along north is heading 0. An FLU body in ENU has yaw 0 with x (forward)
    along east, so our zero is its yaw +90 deg; FRD in NED shares our zero (forward along north).
    """
    return float(euler_in_frame(attitude_from_ours(np.array([[1.0, 0.0, 0.0, 0.0]]), body, nav), body)[0, 2])


def estimate_from_ours(q: ArrayLike, body: str, nav: str) -> FloatArray:
    """An estimate ``q_b^n`` whose heading zero is arbitrary (no magnetometer) in frame ``body`` / ``nav``:
    :func:`attitude_from_ours`, then turned about the nav vertical by ``-heading_zero(body, nav)`` so
    that our heading zero is that frame's yaw zero (an FLU estimate starts at yaw 0, as ROS AHRS
    filters without a magnetometer start). Tilt is unchanged; a reference (a real heading) is
    converted with :func:`attitude_from_ours` alone."""
    out = attitude_from_ours(q, body, nav)
    h0 = heading_zero(body, nav)
    if h0 == 0.0:
        return out
    turn = np.array([np.cos(-h0 / 2.0), 0.0, 0.0, np.sin(-h0 / 2.0)])
    return canonical(quat_multiply(turn, out))


def estimate_to_ours(q: ArrayLike, body: str, nav: str) -> FloatArray:
    """The inverse of :func:`estimate_from_ours` (to rounding)."""
    q = _real(q, "q")
    h0 = heading_zero(body, nav)
    if h0 != 0.0:
        q = quat_multiply(np.array([np.cos(h0 / 2.0), 0.0, 0.0, np.sin(h0 / 2.0)]), q)
    return attitude_to_ours(q, body, nav)


def tilt_from_accel(accel: ArrayLike) -> FloatArray:
    """Roll and pitch (rad) of a body at rest from its specific force, heading undefined.

    From ``f^b = C_n^b (0, 0, g)`` and eq. (6): ``f^b / |f| = (T31, T32, T33)`` gives
    ``pitch = asin(f_y/|f|)``, ``roll = atan2(-f_x, f_z)``.

    Returns
    -------
    ndarray, shape (..., 2)
        ``[roll, pitch]``.
    """
    f = _real(accel, "accel")
    norm = np.linalg.norm(f, axis=-1)
    pitch = np.arcsin(np.clip(f[..., 1] / norm, -1.0, 1.0))
    roll = np.arctan2(-f[..., 0], f[..., 2])
    return np.stack([roll, pitch], axis=-1)


def heading_from_mag(q: ArrayLike, mag: ArrayLike, declination: float = 0.0) -> FloatArray:
    """Heading (rad, ``[-pi, pi)``) of a body with the tilt of ``q`` from its magnetometer reading:
    the tilt-compensated compass.

    ``mag`` (..., 3) is the field in the body frame, any unit (only its direction is used); ``q``
    (..., 4) supplies roll and pitch (its heading is ignored). The field is levelled with the tilt,
    ``m_L = Rx(pitch) Ry(roll) m`` (eq. (6) without its heading factor), and with a field of
    declination ``D`` (rad, east of north positive, as the World Magnetic Model gives it) the local
    field points at ``(sin D, cos D)`` (east, north) horizontally, so ``Rz(-psi) (sin D, cos D) =
    m_L / |m_L|`` horizontally: ``psi = atan2(m_Lx, m_Ly) - D``. Body y (forward) along magnetic
    north reads ``-D``; along geographic north 0.
    """
    e = quat_to_euler(_real(q, "q"))
    e[..., 2] = 0.0
    level = body_to_nav(euler_to_quat(e), _real(mag, "mag"))
    return wrap_angle(np.arctan2(level[..., 0], level[..., 1]) - float(declination))
