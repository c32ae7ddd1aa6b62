"""The complementary filters' integration rule and bias bound (issue 23, items 3 and 4).

Integration rules (``integration`` = ``end_rate`` / ``trapezoid`` / ``midpoint``, module docstring of
:mod:`filters.complementary`) against independent computation: a constant rate and a fixed-axis ramp
against the analytic rotation, one step against scipy ``Rotation`` compositions, coning motion
against scipy's analytic attitude with the convergence order of each rule. The bias bound
(``bias_limit``) against its definition: a clamp that holds when on and changes no bit when off.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from tolerances import SAFETY, U

from filters import AdaptiveComplementaryFilter, ComplementaryFilter, GyroIntegrator, integrate_gyro
from filters.complementary import INTEGRATION_READINGS

RULES = INTEGRATION_READINGS
DT = 0.05
LEVEL = np.array([0.0, 0.0, 9.80665])
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
#: Roundings of one step (the exponential, the product, the normalisation; two for the trapezoid),
#: an upper estimate: the attitude error after n steps is below SAFETY * n * OPS_PER_STEP * U rad.
OPS_PER_STEP = 40


def _rot(q: np.ndarray) -> Rotation:
    return Rotation.from_quat(np.asarray(q), scalar_first=True)


def _angle(q: np.ndarray, truth: Rotation) -> np.ndarray:
    """Angle (rad) of the rotation between the estimate and the truth, per sample."""
    return (_rot(q).inv() * truth).magnitude()


def _integrate(rule: str, gyro: np.ndarray, dt: float, q0: np.ndarray = IDENTITY) -> np.ndarray:
    accel = np.tile(LEVEL, (len(gyro), 1))
    return GyroIntegrator(integration=rule, initial_quaternion=q0).run(gyro, accel, dt).quaternion


@pytest.mark.numeric
@pytest.mark.parametrize("rule", RULES)
def test_constant_rate_is_exact(rule: str) -> None:
    """A constant rate: every rule gives ``exp(w t)``, the analytic rotation, to rounding."""
    n = 400
    w = np.array([0.3, -0.7, 1.1])
    gyro = np.tile(w, (n, 1))
    q = _integrate(rule, gyro, DT)
    t = np.arange(n) * DT
    err = _angle(q, Rotation.from_rotvec(np.outer(t, w)))
    assert err.max() < SAFETY * n * OPS_PER_STEP * U


@pytest.mark.numeric
def test_linear_ramp_about_a_fixed_axis() -> None:
    """A rate ramping linearly about a fixed axis: the angle is the rate's integral. ``trapezoid`` and
    ``midpoint`` are exact to rounding; ``end_rate`` over-rotates by ``w' dt^2 / 2`` per step, so after
    ``k`` steps its angle is ``k w' dt^2 / 2`` ahead (the known bias of the right Riemann sum)."""
    n = 600
    axis = np.array([1.0, 2.0, -2.0]) / 3.0
    w0, wdot = 0.2, 0.05  # rad/s, rad/s^2
    t = np.arange(n) * DT
    rate = w0 + wdot * t
    gyro = np.outer(rate, axis)
    theta = w0 * t + 0.5 * wdot * t * t  # the analytic angle
    truth = Rotation.from_rotvec(np.outer(theta, axis))
    tol = SAFETY * n * OPS_PER_STEP * U
    for rule in ("trapezoid", "midpoint"):
        assert _angle(_integrate(rule, gyro, DT), truth).max() < tol, rule
    q = _integrate("end_rate", gyro, DT)
    # signed error angle along the axis: the error rotation's vector projected on it
    ahead = (truth.inv() * _rot(q)).as_rotvec() @ axis
    lead = np.arange(n) * wdot * DT * DT / 2.0
    np.testing.assert_allclose(ahead, lead, rtol=0.0, atol=tol)
    assert lead[-1] > 1e3 * tol  # the bias is far above rounding: the test can fail


@pytest.mark.numeric
def test_one_step_against_scipy_compositions() -> None:
    """One step from ``q0`` with non-parallel end rates: ``midpoint`` is one exponential of the mean
    rate, ``trapezoid`` the product of the two half-interval exponentials (scipy compositions), and
    the two differ by the commutator ``(dt^2 / 8) w1 x w2`` of rotation vector to leading order."""
    rng = np.random.default_rng(7)
    q0 = _rot(Rotation.random(random_state=rng).as_quat(scalar_first=True)).as_quat(scalar_first=True)
    w1 = np.array([0.4, -0.2, 0.9])
    w2 = np.array([-0.5, 0.8, 0.1])
    gyro = np.array([w1, w2])
    r0 = _rot(q0)
    expect = {
        "end_rate": r0 * Rotation.from_rotvec(w2 * DT),
        "midpoint": r0 * Rotation.from_rotvec(0.5 * (w1 + w2) * DT),
        "trapezoid": r0 * Rotation.from_rotvec(w1 * DT / 2) * Rotation.from_rotvec(w2 * DT / 2),
    }
    got = {rule: _integrate(rule, gyro, DT, q0)[1] for rule in RULES}
    for rule in RULES:
        assert _angle(got[rule][None], expect[rule])[0] < SAFETY * OPS_PER_STEP * U, rule
    diff = (_rot(got["midpoint"]).inv() * _rot(got["trapezoid"])).as_rotvec()
    comm = DT * DT / 8.0 * np.cross(w1, w2)
    # leading order: the next BCH terms are O(|w dt|^3) = O(1e-3) relative to the commutator here
    np.testing.assert_allclose(diff, comm, rtol=0.0, atol=0.05 * np.linalg.norm(comm))


def _coning(dt: float, duration: float = 10.0, rate: float = 2.0, half_angle: float = 0.3):
    """Classic coning: ``C_b^n(t) = Rz(W t) Rx(b) Rz(-W t)``, whose body rate is
    ``W (C^T e_z - e_z)`` (from ``C^T dC/dt``); the truth and the rates both through scipy."""
    t = np.arange(0.0, duration + dt / 2, dt)
    ez = np.array([0.0, 0.0, 1.0])
    truth = (
        Rotation.from_rotvec(np.outer(rate * t, ez))
        * Rotation.from_rotvec([half_angle, 0.0, 0.0])
        * Rotation.from_rotvec(np.outer(-rate * t, ez))
    )
    gyro = rate * (truth.inv().apply(ez) - ez)
    return truth, gyro


@pytest.mark.numeric
def test_coning_against_scipy_and_convergence_orders() -> None:
    """Coning motion on grids of 50, 25 and 12.5 ms against scipy's analytic attitude: ``end_rate``
    converges at first order, ``midpoint`` and ``trapezoid`` at second; ``trapezoid`` (which has a
    commutation term) beats ``midpoint`` (which has none), and both beat ``end_rate``."""
    errs: dict[str, list[float]] = {rule: [] for rule in RULES}
    dts = (0.05, 0.025, 0.0125)
    for dt in dts:
        truth, gyro = _coning(dt)
        q0 = truth[0].as_quat(scalar_first=True)
        for rule in RULES:
            errs[rule].append(float(_angle(_integrate(rule, gyro, dt, q0), truth).max()))
    for rule, order in (("end_rate", 1.0), ("midpoint", 2.0), ("trapezoid", 2.0)):
        observed = np.log2(np.array(errs[rule][:-1]) / np.array(errs[rule][1:]))
        np.testing.assert_allclose(observed, order, atol=0.1, err_msg=rule)
    for i in range(len(dts)):
        assert errs["trapezoid"][i] < 0.5 * errs["midpoint"][i] < 0.5 * errs["end_rate"][i]


def test_end_rate_is_the_default_and_equals_integrate_gyro() -> None:
    """``end_rate`` is the default (the paper's filters unchanged) and the gyro-only estimator with it
    is :func:`filters.integrate_gyro`, bit for bit (the same kernel step, zero bias)."""
    rng = np.random.default_rng(3)
    n = 500
    gyro = rng.normal(scale=0.5, size=(n, 3))
    accel = np.tile(LEVEL, (n, 1)) + rng.normal(scale=0.05, size=(n, 3))
    a = ComplementaryFilter().run(gyro, accel, DT)
    b = ComplementaryFilter(integration="end_rate").run(gyro, accel, DT)
    assert a.quaternion.tobytes() == b.quaternion.tobytes()
    q0 = rng.normal(size=4)
    q0 /= np.linalg.norm(q0)
    only = GyroIntegrator(initial_quaternion=q0).run(gyro, accel, DT)
    assert only.quaternion.tobytes() == integrate_gyro(q0, gyro, DT).tobytes()
    assert not only.bias.any() and not only.error.any() and not only.kp[1:].any()  # kp[0]: NaN at init


@pytest.mark.parametrize("rule", RULES)
def test_update_chunks_and_batch_agree(rule: str) -> None:
    """Per-sample ``update``, two chunks and one batch give the same bits (the previous rate is state)."""
    rng = np.random.default_rng(11)
    n = 300
    gyro = rng.normal(scale=0.8, size=(n, 3))
    accel = np.tile(LEVEL, (n, 1)) + rng.normal(scale=0.3, size=(n, 3))
    kw = {"integration": rule, "bias_limit": 0.01}
    whole = AdaptiveComplementaryFilter(0.01, **kw).run(gyro, accel, DT).quaternion
    f = AdaptiveComplementaryFilter(0.01, **kw)
    parts = np.vstack(
        [f.run(gyro[:137], accel[:137], DT).quaternion, f.run(gyro[137:], accel[137:], DT).quaternion]
    )
    g = AdaptiveComplementaryFilter(0.01, **kw)
    each = np.array([g.update(gyro[k], accel[k], DT) for k in range(n)])
    assert whole.tobytes() == parts.tobytes() == each.tobytes()
    if rule != "end_rate":  # the rule acts
        assert not np.array_equal(whole, AdaptiveComplementaryFilter(0.01).run(gyro, accel, DT).quaternion)


def test_second_order_rules_fall_back_to_end_rate_without_a_previous_rate() -> None:
    """The first step after the initialisation and a step after an unusable gyro sample have no
    previous rate: they are integrated with ``end_rate`` (a NaN is never interpolated)."""
    w = np.array([[0.1, 0.2, 0.3], [0.5, -0.4, 0.2], [np.nan, 0.0, 0.0], [0.3, 0.3, -0.6], [0.2, 0.1, 0.0]])
    q = {rule: _integrate(rule, w, DT) for rule in RULES}
    for rule in ("trapezoid", "midpoint"):
        assert np.isfinite(q[rule]).all()
        # step 1 interpolates between samples 0 and 1; step 3 follows the NaN sample: end rate
        assert not np.array_equal(q[rule][1], q["end_rate"][1])
        r = _rot(q[rule][2]) * Rotation.from_rotvec(w[3] * DT)
        assert _angle(q[rule][3][None], r)[0] < SAFETY * OPS_PER_STEP * U


def test_bad_integration_and_bias_limit_are_refused() -> None:
    with pytest.raises(ValueError, match="integration must be one of"):
        ComplementaryFilter(integration="simpson")
    with pytest.raises(TypeError, match="integration must be a str"):
        ComplementaryFilter(integration=1)  # type: ignore[arg-type]
    for bad in (0.0, -1.0, float("nan"), [0.1, 0.0, 0.1]):
        with pytest.raises(ValueError, match="bias_limit must be > 0"):
            ComplementaryFilter(bias_limit=bad)
    with pytest.raises(ValueError, match="initial_bias .* exceeds bias_limit"):
        ComplementaryFilter(initial_bias=[0.2, 0.0, 0.0], bias_limit=0.1)


def _tilted_bias_run(**kw: object):
    """A CF on a still, level IMU whose gyro reads a large constant bias on x and y (0.5 rad/s,
    about 29 deg/s): the unbounded integral converges to it; a bound of 0.1 rad/s clamps it."""
    n = 2000
    rng = np.random.default_rng(5)
    gyro = np.array([0.5, -0.5, 0.0]) + rng.normal(scale=1e-3, size=(n, 3))
    accel = np.tile(LEVEL, (n, 1)) + rng.normal(scale=0.02, size=(n, 3))
    return ComplementaryFilter(**kw).run(gyro, accel, DT)  # type: ignore[arg-type]


def test_bias_clamp_holds_when_on() -> None:
    """With ``bias_limit`` the estimate never leaves the box and sits on its edge where the
    unbounded integral goes beyond it; the unbounded one converges to the true bias."""
    free = _tilted_bias_run()
    np.testing.assert_allclose(free.bias[-200:, :2].mean(axis=0), [0.5, -0.5], atol=5e-3)
    limit = np.array([0.1, 0.1, 0.2])
    held = _tilted_bias_run(bias_limit=limit)
    assert np.all(np.abs(held.bias) <= limit)
    assert held.bias[-1, 0] == 0.1 and held.bias[-1, 1] == -0.1  # exactly on the bound
    # the clamped filter still tracks a tilt error from the unremoved bias, but bounded: its posterior
    # differs from the free one's
    assert not np.array_equal(held.quaternion, free.quaternion)


def test_bias_clamp_is_inactive_when_off_or_not_reached() -> None:
    """``bias_limit=None`` (the default) and a bound never reached change no bit of any output."""
    ref = _tilted_bias_run()
    for kw in ({"bias_limit": None}, {"bias_limit": 10.0}, {"bias_limit": float("inf")}):
        got = _tilted_bias_run(**kw)
        for field in ("quaternion", "bias", "error", "kp"):
            assert getattr(got, field).tobytes() == getattr(ref, field).tobytes(), (kw, field)
    assert ComplementaryFilter().bias_limit is None
    np.testing.assert_array_equal(ComplementaryFilter(bias_limit=0.1).bias_limit, [0.1, 0.1, 0.1])
