"""Pin filters.conventions (design.md section 3) against scipy and hand-written matrices."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from tolerances import rel_tol_for

from filters import conventions as cv

pytestmark = pytest.mark.numeric

G = cv.STANDARD_GRAVITY


def rx(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def paper_eq6(roll: float, pitch: float, heading: float) -> np.ndarray:
    """Eq. (6) written out from Rz(psi) Rx(theta) Ry(gamma) (the print is garbled, erratum 4.1)."""
    g, t, p = roll, pitch, heading
    cg, sg, ct, st_, cp, sp = np.cos(g), np.sin(g), np.cos(t), np.sin(t), np.cos(p), np.sin(p)
    return np.array(
        [
            [cp * cg - sp * st_ * sg, -sp * ct, cp * sg + sp * st_ * cg],
            [sp * cg + cp * st_ * sg, cp * ct, sp * sg - cp * st_ * cg],
            [-ct * sg, st_, ct * cg],
        ]
    )


angles = st.tuples(
    st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1)
)  # roll, pitch (away from gimbal lock), heading


@settings(max_examples=60, deadline=None)
@given(angles)
def test_euler_to_dcm_is_rz_rx_ry_and_eq6(e: tuple[float, float, float]) -> None:
    roll, pitch, heading = e
    c = cv.euler_to_dcm([roll, pitch, heading])
    np.testing.assert_allclose(c, rz(heading) @ rx(pitch) @ ry(roll), atol=1e-12)
    np.testing.assert_allclose(c, paper_eq6(roll, pitch, heading), atol=1e-12)
    np.testing.assert_allclose(c, Rotation.from_euler("ZXY", [heading, pitch, roll]).as_matrix(), atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(angles)
def test_round_trips(e: tuple[float, float, float]) -> None:
    eul = np.array(e)
    q = cv.euler_to_quat(eul)
    assert q[0] >= 0.0 and abs(np.linalg.norm(q) - 1.0) < 1e-12
    np.testing.assert_allclose(cv.quat_to_euler(q), eul, atol=1e-9)
    np.testing.assert_allclose(cv.dcm_to_euler(cv.euler_to_dcm(eul)), eul, atol=1e-9)
    np.testing.assert_allclose(cv.dcm_to_quat(cv.quat_to_dcm(q)), q, atol=1e-12)


def test_quat_to_dcm_standard_form_and_scipy_boundary() -> None:
    rng = np.random.default_rng(3)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    c = np.stack(
        [
            np.stack([w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z], -1),
        ],
        axis=-2,
    )
    np.testing.assert_allclose(cv.quat_to_dcm(q), c, atol=1e-12)
    # scalar first here, scalar last in scipy
    # scipy's normalisation of a unit quaternion: a few roundings of values <= 1 (1e-15 = 9 u)
    np.testing.assert_allclose(cv.to_rotation(q).as_quat(), q[:, [1, 2, 3, 0]], atol=1e-15)
    np.testing.assert_allclose(cv.from_rotation(cv.to_rotation(q)), cv.canonical(q), atol=1e-15)


def test_quat_to_dcm_is_scipys_matrix() -> None:
    """The written-out form is scipy's ``Rotation.from_quat(...).as_matrix()`` arithmetic, for
    non-unit, single and stacked inputs; scipy's errors for a zero/NaN norm and a wrong shape.

    Against scipy (another library, tests/README.md): entries within ``rel_tol_for(1, 6)`` absolute
    (a sum of products of unit-quaternion components, each ``<= 1``: 6 roundings after the
    normalisation) -- today's scipy gives the same bits on x86-64, but its operation order is its
    own. Euler angles from the quaternion are ``dcm_to_euler`` of our own matrix bit for bit (one
    function on the same input: our invariant)."""
    rng = np.random.default_rng(11)
    q = rng.normal(size=(20000, 4)) * rng.uniform(0.3, 3.0, size=(20000, 1))
    ref = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()
    tol = rel_tol_for(1.0, 6)
    np.testing.assert_allclose(cv.quat_to_dcm(q), ref, rtol=0, atol=tol)
    np.testing.assert_allclose(cv.quat_to_dcm(q[7]), ref[7], rtol=0, atol=tol)
    np.testing.assert_array_equal(
        cv.quat_to_dcm(q[:12].reshape(3, 4, 4)), cv.quat_to_dcm(q[:12]).reshape(3, 4, 3, 3)
    )
    np.testing.assert_array_equal(cv.quat_to_euler(q), cv.dcm_to_euler(cv.quat_to_dcm(q)))
    at_lock = cv.euler_to_quat([[0.3, np.pi / 2, 0.2], [0.1, -np.pi / 2 + 1e-6, -1.0], [2.0, 1.5707, 3.0]])
    ref_lock = cv.dcm_to_euler(cv.quat_to_dcm(at_lock))  # the gimbal-lock form, row 0 and 1
    np.testing.assert_array_equal(cv.quat_to_euler(at_lock), ref_lock)
    for bad in (np.zeros(4), np.array([np.nan, 0.0, 0.0, 1.0]), np.array([[1.0, 0, 0, 0], [0, 0, 0, 0]])):
        with pytest.raises(ValueError, match="zero norm"):
            cv.quat_to_dcm(bad)
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 4\)"):
        cv.quat_to_dcm(np.zeros(3))


def test_rotation_dcm_to_quat_is_scipys_from_matrix() -> None:
    """Every Shepperd branch (each diagonal entry and the trace largest), single and stacked:
    ``from_rotation(Rotation.from_matrix(c, assume_valid=True))`` to rounding."""
    rng = np.random.default_rng(12)
    q = rng.normal(size=(40000, 4))
    q[:4] = np.eye(4)[[1, 2, 3, 0]] * 0.9 + 0.01  # near-pure x, y, z and w turns
    c = cv.quat_to_dcm(q)
    diag = np.stack([c[:, 0, 0], c[:, 1, 1], c[:, 2, 2], np.trace(c, axis1=1, axis2=2)], -1)
    assert set(np.argmax(diag, -1)) == {0, 1, 2, 3}
    ref = cv.from_rotation(Rotation.from_matrix(c, assume_valid=True))
    # against scipy: unit-quaternion components (<= 1) from one sqrt, a division and a normalisation
    # of sums of <= 4 matrix entries: rel_tol_for(1, 8) absolute (its bits are scipy's own order)
    tol = rel_tol_for(1.0, 8)
    np.testing.assert_allclose(cv.rotation_dcm_to_quat(c), ref, rtol=0, atol=tol)
    np.testing.assert_allclose(cv.rotation_dcm_to_quat(c[5]), ref[5], rtol=0, atol=tol)
    np.testing.assert_array_equal(  # stacked == flat: our invariant
        cv.rotation_dcm_to_quat(c[:6].reshape(2, 3, 3, 3)), cv.rotation_dcm_to_quat(c[:6]).reshape(2, 3, 4)
    )
    with pytest.raises(ValueError, match="3, 3"):
        cv.rotation_dcm_to_quat(np.eye(4))


def test_quat_via_dcm_is_the_numpy_round_trip_bit_for_bit() -> None:
    """The compiled round trip equals ``rotation_dcm_to_quat(quat_to_dcm(q))`` in every bit, over
    every Shepperd branch, non-unit and negative-w inputs; a zero norm is refused."""
    rng = np.random.default_rng(13)
    q = rng.normal(size=(50000, 4)) * rng.uniform(0.5, 2.0, size=(50000, 1))
    q[:4] = np.eye(4)[[1, 2, 3, 0]] * 0.9 + 0.01  # near-pure x, y, z and w turns
    q[4:8] = np.eye(4)  # exact axes: ties in Shepperd's choice
    ref = cv.rotation_dcm_to_quat(cv.quat_to_dcm(q))
    np.testing.assert_array_equal(cv.quat_via_dcm(q), ref)
    with pytest.raises(ValueError, match="zero norm"):
        cv.quat_via_dcm(np.zeros((2, 4)))


def test_eq7_extraction_erratum() -> None:
    """gamma = atan2(-T31, T33), psi = atan2(-T12, T22), theta = asin(T32) (erratum 4.2)."""
    roll, pitch, heading = 2.5, -0.4, -2.9  # quadrants where the printed arctan forms fail
    c = paper_eq6(roll, pitch, heading)
    np.testing.assert_allclose(cv.dcm_to_euler(c), [roll, pitch, heading], atol=1e-12)
    assert not np.isclose(np.arctan(-c[2, 1] / c[2, 2]), roll)  # printed eq. (7) roll is wrong


def test_quat_multiply_matches_scipy_composition() -> None:
    rng = np.random.default_rng(4)
    p, q = rng.normal(size=(2, 20, 4))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    pq = cv.quat_multiply(p, q)
    np.testing.assert_allclose(cv.quat_to_dcm(pq), cv.quat_to_dcm(p) @ cv.quat_to_dcm(q), atol=1e-12)
    identity = np.tile([1.0, 0, 0, 0], (20, 1))
    np.testing.assert_allclose(cv.quat_multiply(q, cv.quat_conjugate(q)), identity, atol=1e-12)


def test_frame_and_sign_level_and_roll_about_body_y() -> None:
    """Level: f = (0, 0, g). Roll about body y tilts f to (-g sin(roll), 0, g cos(roll))."""
    np.testing.assert_allclose(cv.gravity_specific_force([1, 0, 0, 0]), [0, 0, G], atol=1e-12)
    roll = np.deg2rad(20.0)
    q = cv.euler_to_quat([roll, 0.0, 0.0])
    f = cv.gravity_specific_force(q)
    np.testing.assert_allclose(f, [-G * np.sin(roll), 0.0, G * np.cos(roll)], atol=1e-12)
    # roll is a rotation about body y: the body y axis stays horizontal in n
    np.testing.assert_allclose(cv.body_to_nav(q, [0, 1, 0]), [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(cv.tilt_from_accel(f), [roll, 0.0], atol=1e-12)
    pitch = np.deg2rad(-15.0)
    f = cv.gravity_specific_force(cv.euler_to_quat([0.0, pitch, 0.0]))
    np.testing.assert_allclose(f, [0.0, G * np.sin(pitch), G * np.cos(pitch)], atol=1e-12)
    np.testing.assert_allclose(cv.tilt_from_accel(f), [0.0, pitch], atol=1e-12)
    # heading positive counter-clockwise from above: body y (forward) turns from North towards West
    fwd = cv.body_to_nav(cv.euler_to_quat([0.0, 0.0, np.deg2rad(90.0)]), [0, 1, 0])
    np.testing.assert_allclose(fwd, [-1, 0, 0], atol=1e-12)


@pytest.mark.parametrize("a", [np.pi, -np.pi, 3 * np.pi, 0.1, -7.0])
def test_wrap_angle(a: float) -> None:
    w = cv.wrap_angle(a)
    assert -np.pi <= w < np.pi
    assert np.isclose(np.cos(w), np.cos(a)) and np.isclose(np.sin(w), np.sin(a))


def test_body_to_nav_matches_scipy_and_does_not_depend_on_the_batch():
    """One owner of the rotation: scipy's result to rounding, the same bits row by row or in a batch."""
    import numpy as np
    from scipy.spatial.transform import Rotation

    from filters.conventions import body_to_nav, nav_to_body

    rng = np.random.default_rng(4)
    q = Rotation.random(500, random_state=5).as_quat(scalar_first=True)
    v = rng.normal(size=(500, 3))
    batch = body_to_nav(q, v)
    # scipy's rotation of |v| ~ 3: a 3x3 product, ~6 roundings of values <= 3|v| (1e-14 ~ 30 u |v|)
    np.testing.assert_allclose(batch, Rotation.from_quat(q, scalar_first=True).apply(v), atol=1e-14)
    rows = np.array([body_to_nav(q[i], v[i]) for i in range(500)])
    assert np.array_equal(rows, batch)
    np.testing.assert_allclose(nav_to_body(q, batch), v, atol=1e-14)


def test_wrap_angle_is_the_plain_remainder_bit_for_bit() -> None:
    """The fast path (no remainder inside [-pi, pi)) equals ``(a + pi) % 2 pi - pi`` in every bit."""
    import numpy as np

    from filters.conventions import wrap_angle

    rng = np.random.default_rng(0)
    edges = np.array([-np.pi, np.pi, 0.0, -0.0, np.nextafter(np.pi, 0), np.nextafter(-np.pi, -4), 3 * np.pi])
    for a in (
        rng.uniform(-3.1, 3.1, 10_000),
        rng.uniform(-50, 50, 10_000),
        edges,
        np.array([np.nan, np.inf]),
    ):
        with np.errstate(invalid="ignore"):  # inf has no remainder (NaN either way)
            plain = (a + np.pi) % (2.0 * np.pi) - np.pi
            assert wrap_angle(a).tobytes() == plain.tobytes()
    assert float(wrap_angle(7.0)) == (7.0 + np.pi) % (2.0 * np.pi) - np.pi


def test_euler_error_is_the_plain_wrapped_difference_bit_for_bit() -> None:
    """The compiled pass and its hand-over to ``wrap_angle`` (an element outside [-pi, pi), a NaN)
    equal ``((a - b) + pi) % 2 pi - pi`` in every bit, for arrays of one shape, broadcast pairs and
    scalars, and keep the shape and type of the plain form."""
    rng = np.random.default_rng(3)
    a = rng.uniform(-np.pi, np.pi, (5000, 3))
    b = a + rng.normal(0.0, 1e-3, (5000, 3))
    edges = np.array([[np.pi, -np.pi, 0.0], [-0.0, 0.0, np.nextafter(np.pi, 0)], [1e-300, -1e-300, 2.0]])
    for x, y in (
        (a, b),  # every element inside: the compiled pass alone
        (a, rng.uniform(-np.pi, np.pi, (5000, 3))),  # wraps: handed over
        (edges, edges[::-1]),
        (a[:, ::2], b[:, ::2]),  # non-contiguous
        (np.array([[np.nan, 0.0, 1.0]]), np.zeros((1, 3))),
        (a, b[0]),  # broadcast
        (0.5, -3.0),
        (a.astype(np.float32), b.astype(np.float32)),
    ):
        with np.errstate(invalid="ignore"):
            xx, yy = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
            plain = ((xx - yy) + np.pi) % (2.0 * np.pi) - np.pi
            got = cv.euler_error(x, y)
        assert type(got) is type(plain) and np.shape(got) == np.shape(plain)
        assert np.asarray(got).tobytes() == np.asarray(plain).tobytes()


def test_quat_multiply_broadcasts_over_stacks_of_any_depth() -> None:
    """``p ⊗ q`` on (2, 3, 4) stacks, on a (4,) against a (3, 4) stack and on single quaternions is
    scipy's composition element by element (as unit quaternions, up to the sign). Catches the
    component axis taken as axis 1 instead of the last (the same for (N, 4) inputs only)."""
    rng = np.random.default_rng(8)
    p = rng.normal(size=(2, 3, 4))
    q = rng.normal(size=(2, 3, 4))
    p /= np.linalg.norm(p, axis=-1, keepdims=True)
    q /= np.linalg.norm(q, axis=-1, keepdims=True)

    def scipy_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        r = Rotation.from_quat(a.reshape(-1, 4), scalar_first=True) * Rotation.from_quat(
            b.reshape(-1, 4), scalar_first=True
        )
        return cv.canonical(r.as_quat(scalar_first=True)).reshape(np.broadcast_shapes(a.shape, b.shape))

    got = cv.quat_multiply(p, q)
    assert got.shape == (2, 3, 4)
    np.testing.assert_allclose(cv.canonical(got), scipy_product(p, q), atol=1e-14)
    one = cv.quat_multiply(p[0, 0], q[1])
    np.testing.assert_allclose(
        cv.canonical(one), scipy_product(np.broadcast_to(p[0, 0], (3, 4)), q[1]), atol=1e-14
    )
    single = cv.quat_multiply(p[1, 2], q[0, 1])
    np.testing.assert_allclose(cv.canonical(single), scipy_product(p[1, 2], q[0, 1]), atol=1e-14)
