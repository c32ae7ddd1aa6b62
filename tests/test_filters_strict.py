"""The filters' input contract (issue 14, deliver 7): strict types, and refused calls change nothing.

Every public entry point of :mod:`filters` takes real floating (or integer) arrays and real scalars.
Object, string, bytes, complex, bool, datetime and structured arrays, strings, ``None``, ``True`` and
complex numbers are refused with ``TypeError`` (a malformed shape or a refused value with
``ValueError``), the message naming the argument -- never silently converted (``float("0.05")``,
``float(True)``, ``np.asarray(x, float)`` of an object array all "work", which is the bug).

A refused call is invisible: each hostile case below snapshots the complete state of the object --
the estimator's state vector and last-sample diagnostics, the denoiser's weights, covariance,
regressor, error window, counters, divergence monitor, flags and random generator -- before the call
and compares it after, then feeds the object and an untouched twin the same good samples and
requires bit-identical output (which would also catch state the snapshot does not list).
"""

from __future__ import annotations

import datetime
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import filters
from filters import conventions as cv
from filters.complementary import PIComplementaryFilter
from filters.ekf import GravityAidedEKF

pytestmark = pytest.mark.numeric

G = cv.STANDARD_GRAVITY
DT = 0.05
N = 8  # samples of a hostile batch
WARM = 40  # good samples every object has seen before the hostile call


def _stream(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    gyro = 0.02 * rng.standard_normal((n, 3)) + [0.01, -0.02, 0.005]
    accel = np.tile([0.3, -0.2, G], (n, 1)) + 0.05 * rng.standard_normal((n, 3))
    return gyro, accel, np.full(n, DT)


GOOD_G, GOOD_A, GOOD_DT = _stream(N, 7)


# ------------------------------------------------------------------ objects and their complete state
def _acf() -> filters.AdaptiveComplementaryFilter:
    return filters.AdaptiveComplementaryFilter(0.02)


MAKERS: dict[str, Callable[[], Any]] = {
    "cf": filters.ComplementaryFilter,
    "acf": _acf,
    "rls": lambda: filters.RLSDenoiser(4, 0.99),
    "rwrls": lambda: filters.RandomWeightedRLSDenoiser(4, 0.99, window=5, seed=3),
    "rwrls-gen": lambda: filters.RandomWeightedRLSDenoiser(3, window=4, seed=np.random.default_rng(11)),
    "pipe": lambda: filters.Pipeline(_acf(), filters.RandomWeightedRLSDenoiser(window=5, seed=5)),
    "pipe-rls": lambda: filters.Pipeline(filters.ComplementaryFilter(gyro_range=30.0), filters.RLSDenoiser()),
    "pipe-bare": lambda: filters.Pipeline(_acf()),
    "ekf": lambda: GravityAidedEKF(1e-3, 0.02),
}


def _feed(obj: Any, gyro: np.ndarray, accel: np.ndarray, dt: np.ndarray) -> Any:
    """Run good samples through ``obj``; returns its output (comparable with assert_array_equal)."""
    if isinstance(obj, filters.RLSDenoiser):
        return obj.run(gyro)
    out = obj.run(gyro, accel, dt)
    if isinstance(out, filters.PipelineResult):
        return np.hstack([out.gyro, out.attitude.quaternion, out.attitude.bias])
    return np.hstack([out.quaternion, out.bias])


def _warm(name: str) -> Any:
    obj = MAKERS[name]()
    g, a, d = _stream(WARM, 1)
    _feed(obj, g, a, d)
    return obj


def state_of(obj: Any) -> dict[str, Any]:
    """Everything a sample can change in ``obj`` (copies)."""
    if isinstance(obj, filters.Pipeline):
        den = None if obj.denoiser is None else state_of(obj.denoiser)
        return {"estimator": state_of(obj.estimator), "denoiser": den}
    if isinstance(obj, PIComplementaryFilter):
        return {
            "state": obj._state.copy(), "kp": obj.kp, "alpha": obj.alpha, "cls": obj.motion_class,
            "flags": int(obj.flags),
        }  # fmt: skip
    if isinstance(obj, filters.RLSDenoiser):
        s = {
            "w": obj.weights, "P": obj.covariance, "x": obj.regressor, "ewin": obj._ewin.copy(),
            "counters": obj._counters.copy(), "mon": obj._mon.copy(), "last_flags": obj.last_flags.copy(),
        }  # fmt: skip
        if isinstance(obj, filters.RandomWeightedRLSDenoiser):
            s["rng"] = obj._rng.bit_generator.state
        return s
    if isinstance(obj, GravityAidedEKF):
        return {"state": obj._state.copy(), "cov": obj.covariance}
    raise AssertionError(type(obj))


def assert_refused_and_unchanged(name: str, call: Callable[[Any], Any], exc: type, match: str) -> None:
    obj, twin = _warm(name), _warm(name)
    before = state_of(obj)
    with pytest.raises(exc, match=match):
        call(obj)
    np.testing.assert_equal(state_of(obj), before)
    np.testing.assert_array_equal(_feed(obj, GOOD_G, GOOD_A, GOOD_DT), _feed(twin, GOOD_G, GOOD_A, GOOD_DT))


# ------------------------------------------------------------------ hostile values
HOSTILE_ARRAYS: dict[str, tuple[Callable[[int], Any], type, str]] = {
    # name: (value of the given length, exception, what the message must say besides the argument)
    "object": (lambda n: np.array([[0.0, 0.0, 0.0]] * n, dtype=object), TypeError, "dtype object"),
    "strings": (lambda n: [["0.1", "0.0", "0.0"]] * n, TypeError, "dtype <U3"),
    "complex": (lambda n: np.zeros((n, 3), dtype=complex), TypeError, "dtype complex128"),
    "bool": (lambda n: np.ones((n, 3), dtype=bool), TypeError, "bool"),
    "bytes": (lambda n: np.full((n, 3), b"1"), TypeError, "dtype"),
    "datetime": (lambda n: np.full((n, 3), np.datetime64("2020-01-01")), TypeError, "datetime64"),
    "none": (lambda n: None, TypeError, "dtype object"),
    "str": (lambda n: "0.1,0.2,0.3", TypeError, "got str"),
    "ragged": (lambda n: [[0.0, 0.0, 0.0]] * (n - 1) + [[0.0, 0.0]], ValueError, "rectangular"),
    "decimal-like": (lambda n: [[math.nan, 0.0, datetime.timedelta(1)]] * n, TypeError, "dtype object"),
}
BATCH_TARGETS = ["cf", "acf", "pipe", "pipe-rls", "pipe-bare", "ekf"]
SAMPLE_TARGETS = ["cf", "acf", "pipe", "pipe-bare", "ekf"]


def _one(value: Any) -> Any:
    """The per-sample version of a batch value: its first row (or the value itself)."""
    if isinstance(value, np.ndarray) and value.ndim == 2:
        return value[0]
    if isinstance(value, list):
        return value[0] if len(value[0]) == 3 else value[-1]
    return value


@pytest.mark.parametrize("target", BATCH_TARGETS)
@pytest.mark.parametrize("kind", list(HOSTILE_ARRAYS))
@pytest.mark.parametrize("arg", ["gyro", "accel"])
def test_batch_refuses_non_real_arrays(target: str, kind: str, arg: str) -> None:
    make, exc, what = HOSTILE_ARRAYS[kind]
    value = make(N)

    def call(obj: Any) -> Any:
        g, a = (value, GOOD_A) if arg == "gyro" else (GOOD_G, value)
        return obj.run(g, a, DT)

    assert_refused_and_unchanged(
        target, call, exc, rf"^{arg}\b.*{what}" if exc is TypeError else rf"^{arg}\b"
    )


@pytest.mark.parametrize("target", SAMPLE_TARGETS)
@pytest.mark.parametrize("kind", ["object", "strings", "complex", "bool", "none", "str", "ragged"])
@pytest.mark.parametrize("arg", ["gyro", "accel"])
def test_update_refuses_non_real_samples(target: str, kind: str, arg: str) -> None:
    make, exc, _ = HOSTILE_ARRAYS[kind]
    value = [[0.0, 0.0], [1.0, 2.0, 3.0]] if kind == "ragged" else _one(make(N))

    def call(obj: Any) -> Any:
        g, a = (value, GOOD_A[0]) if arg == "gyro" else (GOOD_G[0], value)
        return obj.update(g, a, DT)

    assert_refused_and_unchanged(target, call, exc, rf"^{arg}\b")


@pytest.mark.parametrize("target", ["rls", "rwrls", "rwrls-gen"])
@pytest.mark.parametrize("kind", ["object", "strings", "complex", "bool", "none", "ragged"])
def test_denoisers_refuse_non_real_data(target: str, kind: str) -> None:
    make, exc, _ = HOSTILE_ARRAYS[kind]
    assert_refused_and_unchanged(target, lambda d: d.run(make(N)), exc, r"^data\b")
    one = [[0.0, 0.0], [1.0, 2.0, 3.0]] if kind == "ragged" else _one(make(N))
    assert_refused_and_unchanged(target, lambda d: d.update(one), exc, r"^sample\b")


HOSTILE_DT: dict[str, tuple[Any, type]] = {
    "str": ("0.05", TypeError),
    "bytes": (b"0.05", TypeError),
    "true": (True, TypeError),
    "np-true": (np.True_, TypeError),
    "none": (None, TypeError),
    "complex": (0.05 + 0j, TypeError),
    "str-list": (["0.05"] * N, TypeError),
    "bool-array": (np.ones(N, dtype=bool), TypeError),
    "object-array": (np.full(N, 0.05, dtype=object), TypeError),
    "complex-array": (np.full(N, 0.05, dtype=complex), TypeError),
    "nan": (math.nan, ValueError),
    "zero": (0.0, ValueError),
    "negative": (-0.05, ValueError),
    "inf": (math.inf, ValueError),
    "short": (np.full(N - 1, DT), ValueError),
    "2d": (np.full((N, 1), DT), ValueError),
    "bad-index-3": (np.array([DT] * 3 + [-1.0] + [DT] * (N - 4)), ValueError),
    "nan-index-5": (np.array([DT] * 5 + [math.nan] + [DT] * (N - 6)), ValueError),
}


@pytest.mark.parametrize("target", BATCH_TARGETS)
@pytest.mark.parametrize("kind", list(HOSTILE_DT))
def test_batch_refuses_bad_dt(target: str, kind: str) -> None:
    value, exc = HOSTILE_DT[kind]
    match = (
        r"^dt\[3\] = -1\.0"
        if kind == "bad-index-3"
        else r"^dt\[5\] = nan"
        if kind == "nan-index-5"
        else r"^dt\b"
    )
    assert_refused_and_unchanged(target, lambda o: o.run(GOOD_G, GOOD_A, value), exc, match)


@pytest.mark.parametrize("target", SAMPLE_TARGETS)
@pytest.mark.parametrize(
    "kind", ["str", "bytes", "true", "np-true", "none", "complex", "nan", "zero", "negative"]
)
def test_update_refuses_bad_dt(target: str, kind: str) -> None:
    value, exc = HOSTILE_DT[kind]
    assert_refused_and_unchanged(target, lambda o: o.update(GOOD_G[0], GOOD_A[0], value), exc, r"^dt\b")


@pytest.mark.parametrize("target", ["pipe", "pipe-rls", "pipe-bare", "cf", "acf", "ekf"])
@pytest.mark.parametrize(
    ("case", "match"),
    [
        ("accel-short", r"^accel has 7 samples, expected 8"),
        ("gyro-2-columns", r"^gyro must have shape \(N, 3\)"),
        ("accel-1d", r"^accel must have shape \(N, 3\)"),
        ("update-gyro-2", r"^gyro must have 3 elements"),
        ("update-accel-4", r"^accel must have 3 elements"),
        ("update-gyro-row", r"^gyro must have 3 elements"),
    ],
)
def test_shape_errors_name_the_argument(target: str, case: str, match: str) -> None:
    calls = {
        "accel-short": lambda o: o.run(GOOD_G, GOOD_A[:-1], DT),
        "gyro-2-columns": lambda o: o.run(GOOD_G[:, :2], GOOD_A, DT),
        "accel-1d": lambda o: o.run(GOOD_G, GOOD_A.ravel(), DT),
        "update-gyro-2": lambda o: o.update(GOOD_G[0, :2], GOOD_A[0], DT),
        "update-accel-4": lambda o: o.update(GOOD_G[0], [0.0, 0.0, G, 1.0], DT),
        "update-gyro-row": lambda o: o.update(GOOD_G[:1], GOOD_A[0], DT),
    }
    assert_refused_and_unchanged(target, calls[case], ValueError, match)


# ------------------------------------------------------------------ failures after the checks: rolled back
@pytest.mark.parametrize("target", ["pipe", "pipe-rls"])
@pytest.mark.parametrize("error", [MemoryError, KeyboardInterrupt, RuntimeError])
@pytest.mark.parametrize("method", ["run"])
def test_pipeline_rolls_back_when_the_second_stage_fails(target: str, error: type, method: str) -> None:
    """The denoiser has already moved when the estimator fails: ``run`` puts it back (``update``
    takes no snapshot: its inputs are checked first, and a snapshot would cost more than a sample)."""

    def boom(*args: object, **kwargs: object) -> None:
        raise error("injected")

    def call(p: filters.Pipeline) -> Any:
        setattr(p.estimator, method, boom)  # instance attribute: shadows the method for this object only
        try:
            if method == "run":
                return p.run(GOOD_G, GOOD_A, DT)
            return p.update(GOOD_G[0], GOOD_A[0], DT)
        finally:
            delattr(p.estimator, method)

    assert_refused_and_unchanged(target, call, error, "injected")


def test_denoiser_run_rolls_back_between_blocks(monkeypatch: pytest.MonkeyPatch) -> None:
    """A failure in a later block of a long batch leaves the denoiser as it was before the call."""
    from filters import rls

    monkeypatch.setattr(rls, "_CHUNK", 4)
    den = filters.RandomWeightedRLSDenoiser(window=3, seed=2)
    den.run(_stream(10, 3)[0])
    before = state_of(den)
    calls = {"n": 0}
    draw = den._draw_block

    def failing_draw(n: int) -> np.ndarray:
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return draw(n)

    monkeypatch.setattr(den, "_draw_block", failing_draw)
    with pytest.raises(KeyboardInterrupt):
        den.run(_stream(12, 4)[0])
    assert calls["n"] == 3  # two blocks had run and drawn their random numbers
    np.testing.assert_equal(state_of(den), before)


# ------------------------------------------------------------------ constructor and function arguments
CONSTRUCTORS = [
    # (callable, exception, the argument the message names)
    (lambda: filters.ComplementaryFilter(kp="1.0"), TypeError, "kp"),
    (lambda: filters.ComplementaryFilter(kp=True), TypeError, "kp"),
    (lambda: filters.ComplementaryFilter(kp=1j), TypeError, "kp"),
    (lambda: filters.ComplementaryFilter(kp=None), TypeError, "kp"),
    (lambda: filters.ComplementaryFilter(kp=np.array([1.0])), TypeError, "kp"),
    (lambda: filters.ComplementaryFilter(ki="0.5"), TypeError, "ki"),
    (lambda: filters.ComplementaryFilter(ki=10**400), ValueError, "ki"),
    (lambda: filters.ComplementaryFilter(gravity="9.8"), TypeError, "gravity"),
    (
        lambda: filters.ComplementaryFilter(initial_quaternion=["1", "0", "0", "0"]),
        TypeError,
        "initial_quaternion",
    ),
    (lambda: filters.ComplementaryFilter(initial_quaternion=[1, 0, 0, 0j]), TypeError, "initial_quaternion"),
    (lambda: filters.ComplementaryFilter(initial_bias=[True, False, False]), TypeError, "initial_bias"),
    (lambda: filters.ComplementaryFilter(initial_bias="000"), TypeError, "initial_bias"),
    (lambda: filters.ComplementaryFilter(max_dt="1"), TypeError, "max_dt"),
    (lambda: filters.ComplementaryFilter(min_accel_g=True), TypeError, "min_accel_g"),
    (lambda: filters.ComplementaryFilter(gyro_range="35"), TypeError, "gyro_range"),
    (lambda: filters.ComplementaryFilter(accel_range=[40.0]), TypeError, "accel_range"),
    (lambda: filters.ComplementaryFilter(on_bad_dt=True), TypeError, "on_bad_dt"),
    (lambda: filters.ComplementaryFilter(on_bad_dt="skip"), ValueError, "on_bad_dt"),
    (lambda: filters.InputPolicy(on_bad_dt=np.array(["hold"])), TypeError, "on_bad_dt"),
    (lambda: filters.AdaptiveComplementaryFilter("0.02"), TypeError, "accel_noise_std"),
    (lambda: filters.AdaptiveComplementaryFilter(0.02j), TypeError, "accel_noise_std"),
    (lambda: filters.AdaptiveComplementaryFilter([0.01, 0.02]), ValueError, "accel_noise_std"),
    (
        lambda: filters.AdaptiveComplementaryFilter(np.array([0.02], dtype=object)),
        TypeError,
        "accel_noise_std",
    ),
    (lambda: filters.AdaptiveComplementaryFilter(0.02, kp_max="1.6"), TypeError, "kp"),
    (lambda: filters.AdaptiveComplementaryFilter(0.02, h="0.3"), TypeError, "h"),
    (lambda: filters.AdaptiveComplementaryFilter(0.02, beta_k="3"), TypeError, "beta_k"),
    (lambda: filters.AdaptiveComplementaryFilter(0.02, accel_bias="0.1"), TypeError, "accel_bias"),
    (lambda: filters.AdaptiveComplementaryFilter(0.02, rule2=np.array(["taper"])), TypeError, "rule2"),
    (lambda: filters.AdaptiveComplementaryFilter(0.02, rule2=None), TypeError, "rule2"),
    (lambda: filters.AdaptiveComplementaryFilter(0.02, beta_reading=b"std_g"), TypeError, "beta_reading"),
    (lambda: filters.AdaptiveComplementaryFilter(0.02, freeze_integral_when_rejected=1), TypeError, "freeze"),
    (
        lambda: filters.AdaptiveComplementaryFilter(0.02, freeze_integral_when_rejected="no"),
        TypeError,
        "freeze",
    ),
    (lambda: filters.RLSDenoiser(4.0), TypeError, "order"),
    (lambda: filters.RLSDenoiser("4"), TypeError, "order"),
    (lambda: filters.RLSDenoiser(True), TypeError, "order"),
    (lambda: filters.RLSDenoiser(4, "0.99"), TypeError, "forgetting"),
    (lambda: filters.RLSDenoiser(4, p0="1e4"), TypeError, "p0"),
    (lambda: filters.RLSDenoiser(4, trace_max=None), TypeError, "trace_max"),
    (lambda: filters.RLSDenoiser(4, n_axes=np.float64(3)), TypeError, "n_axes"),
    (lambda: filters.RLSDenoiser(4, initial_weights=["0.25"] * 4), TypeError, "initial_weights"),
    (lambda: filters.RLSDenoiser(4, output=b"a_priori"), TypeError, "output"),
    (lambda: filters.RLSDenoiser(4, constant_term=1), TypeError, "constant_term"),
    (lambda: filters.RLSDenoiser(4, divergence_ratio="9"), TypeError, "divergence_ratio"),
    (lambda: filters.RLSDenoiser(4, divergence_window=100.0), TypeError, "divergence_window"),
    (lambda: filters.RandomWeightedRLSDenoiser(window=True), TypeError, "window"),
    (lambda: filters.RandomWeightedRLSDenoiser(seed=1.5), TypeError, "seed"),
    (lambda: filters.RandomWeightedRLSDenoiser(seed=True), TypeError, "seed"),
    (lambda: filters.RandomWeightedRLSDenoiser(reading=None), TypeError, "reading"),
    (lambda: filters.RandomWeightedRLSDenoiser(error_weights=["uniform"]), TypeError, "error_weights"),
    (lambda: GravityAidedEKF("1e-3", 0.02), TypeError, "gyro_noise_density"),
    (lambda: GravityAidedEKF(1e-3, True), TypeError, "accel_noise_std"),
    (lambda: GravityAidedEKF(1e-3, 0.02, initial_quaternion=[1, 0, 0, "0"]), TypeError, "initial_quaternion"),
    (lambda: filters.pi_loop("1.0", 0.5), TypeError, "kp"),
    (lambda: filters.adaptive_gain(["0.1"], 0.01), TypeError, "alpha"),
    (lambda: filters.adaptive_gain([0.1], "0.01"), TypeError, "beta"),
    (lambda: filters.accel_beta("0.02"), TypeError, "accel_noise_std"),
    (lambda: filters.exp_step([1, 0, 0, 0], [0.1, 0, 0], "0.05"), TypeError, "dt"),
    (lambda: filters.exp_step([1, 0, 0, 0], [0.1, 0, 0j], 0.05), TypeError, "omega"),
    (lambda: filters.integrate_gyro([1, 0, 0, 0], np.zeros((3, 3), dtype=object), 0.1), TypeError, "gyro"),
    (lambda: filters.integrate_gyro([1, 0, 0, 0], np.zeros((3, 3)), True), TypeError, "dt"),
    (lambda: filters.omega_matrix(["1", "2", "3"]), TypeError, "omega"),
    (lambda: cv.quat_to_euler(["1", "0", "0", "0"]), TypeError, "q"),
    (lambda: cv.quat_to_dcm(np.array([1, 0, 0, 0], dtype=object)), TypeError, "q"),
    (lambda: cv.dcm_to_euler(np.eye(3, dtype=complex)), TypeError, "c"),
    (lambda: cv.euler_to_quat([True, False, False]), TypeError, "euler"),
    (lambda: cv.quat_multiply([1, 0, 0, 0], ["1", "0", "0", "0"]), TypeError, "q"),
    (lambda: cv.body_to_nav([1, 0, 0, 0], [1j, 0, 0]), TypeError, "v_b"),
    (lambda: cv.gravity_specific_force([1, 0, 0, 0], "9.8"), TypeError, "gravity"),
    (lambda: cv.euler_error([0.0, 0.0, 0.0], ["0", "0", "0"]), TypeError, "truth"),
    (lambda: cv.tilt_from_accel([None, 0.0, 9.8]), TypeError, "accel"),
    (lambda: filters.quat_derivative([1, 0, 0, 0], [True, False, True]), TypeError, "omega"),
]


@pytest.mark.parametrize(
    ("call", "exc", "arg"), CONSTRUCTORS, ids=[f"{i}-{c[2]}" for i, c in enumerate(CONSTRUCTORS)]
)
def test_arguments_are_refused_not_converted(call: Callable[[], Any], exc: type, arg: str) -> None:
    with pytest.raises(exc, match=rf"^{arg}"):
        call()


def test_messages_are_short_whatever_the_value() -> None:
    with pytest.raises(TypeError) as info:
        filters.ComplementaryFilter(kp="x" * 10_000)
    assert len(str(info.value)) < 200 and "\n" not in str(info.value)


# ------------------------------------------------------------------ what is accepted (and means the same)
@pytest.mark.parametrize(
    ("gyro", "accel", "dt"),
    [
        (GOOD_G.astype(np.float32).astype(np.float64), GOOD_A.astype(np.float32), np.float32(DT)),
        ((GOOD_G * 1000).round().astype(np.int64) / 1000, np.round(GOOD_A).astype(np.int32), np.array(DT)),
        (GOOD_G.tolist(), GOOD_A.tolist(), [DT] * N),
    ],
    ids=["float32", "int-arrays", "lists"],
)
def test_real_dtypes_are_read_as_float64(gyro: Any, accel: Any, dt: Any) -> None:
    ref = filters.ComplementaryFilter().run(
        np.asarray(gyro, dtype=np.float64), np.asarray(accel, dtype=np.float64), float(np.asarray(dt).flat[0])
    )
    got = filters.ComplementaryFilter().run(gyro, accel, dt)
    np.testing.assert_array_equal(got.quaternion, ref.quaternion)


def test_int_scalars_are_accepted() -> None:
    """Ints are real scalars (documented): ``dt=1``, ``kp=1``, ``order=np.int64(3)``."""
    a = filters.ComplementaryFilter(kp=1, ki=0).run(GOOD_G, GOOD_A, 1)
    b = filters.ComplementaryFilter(kp=1.0, ki=0.0).run(GOOD_G, GOOD_A, 1.0)
    np.testing.assert_array_equal(a.quaternion, b.quaternion)
    assert filters.RLSDenoiser(np.int64(3)).order == 3


# ------------------------------------------------------------------ refused calls are invisible in a stream
BAD_CALLS: list[Callable[[filters.Pipeline, np.ndarray, np.ndarray], Any]] = [
    lambda p, g, a: p.update(g, a, "0.05"),
    lambda p, g, a: p.update(g, a, -1.0),
    lambda p, g, a: p.update(g.astype(complex), a, DT),
    lambda p, g, a: p.update(g, a.astype(object), DT),
    lambda p, g, a: p.update(g[:2], a, DT),
    lambda p, g, a: p.run(np.tile(g, (4, 1)), np.tile(a, (3, 1)), DT),
    lambda p, g, a: p.run(np.tile(g, (4, 1)), np.tile(a, (4, 1)), [DT, DT, math.nan, DT]),
    lambda p, g, a: p.run(np.tile(g, (4, 1)), np.tile(a, (4, 1)), True),
]


@settings(max_examples=30, deadline=None)
@given(n=st.integers(1, 30), seed=st.integers(0, 2**16), bad=st.lists(st.integers(0, len(BAD_CALLS) - 1)))
def test_property_refused_calls_do_not_change_a_pipeline_stream(n: int, seed: int, bad: list[int]) -> None:
    gyro, accel, dt = _stream(n, seed)
    clean = filters.Pipeline(_acf(), filters.RandomWeightedRLSDenoiser(window=5, seed=seed))
    ref = clean.run(gyro, accel, dt).attitude.quaternion
    p = filters.Pipeline(_acf(), filters.RandomWeightedRLSDenoiser(window=5, seed=seed))
    rows = []
    for k in range(n):
        for i in bad[k::n] if bad else []:  # the refused calls land between samples
            with pytest.raises((TypeError, ValueError)):
                BAD_CALLS[i](p, gyro[k], accel[k])
        rows.append(p.update(gyro[k], accel[k], dt[k]))
    np.testing.assert_array_equal(np.array(rows), ref)  # batch == per-sample, refused calls or not


@pytest.mark.parametrize("kind", ["str", "true", "none", "complex", "str-list", "bool-array", "object-array"])
def test_hold_mode_still_refuses_types(kind: str) -> None:
    """``on_bad_dt="hold"`` holds bad *values*; a value of the wrong *type* is refused all the same."""
    value, _ = HOSTILE_DT[kind]
    make = lambda: filters.Pipeline(  # noqa: E731
        filters.AdaptiveComplementaryFilter(0.02, on_bad_dt="hold"), filters.RLSDenoiser()
    )
    p, twin = make(), make()
    _feed(p, *_stream(WARM, 1))
    _feed(twin, *_stream(WARM, 1))
    before = state_of(p)
    with pytest.raises(TypeError, match=r"^dt\b"):
        p.run(GOOD_G, GOOD_A, value)
    if np.ndim(value) == 0:
        with pytest.raises(TypeError, match=r"^dt\b"):
            p.update(GOOD_G[0], GOOD_A[0], value)
    np.testing.assert_equal(state_of(p), before)
    np.testing.assert_array_equal(_feed(p, GOOD_G, GOOD_A, GOOD_DT), _feed(twin, GOOD_G, GOOD_A, GOOD_DT))


def test_non_native_float_layouts_are_read_exactly() -> None:
    """Big-endian, strided and Fortran-ordered float64 inputs give the native result bit for bit."""
    ref = filters.ComplementaryFilter().run(GOOD_G, GOOD_A, GOOD_DT).quaternion
    for g, a, d in [
        (GOOD_G.astype(">f8"), GOOD_A.astype(">f8"), GOOD_DT.astype(">f8")),
        (np.asfortranarray(GOOD_G), np.asfortranarray(GOOD_A), GOOD_DT),
        (np.repeat(GOOD_G, 2, axis=0)[::2], np.repeat(GOOD_A, 2, axis=0)[::2], np.repeat(GOOD_DT, 2)[::2]),
    ]:
        np.testing.assert_array_equal(filters.ComplementaryFilter().run(g, a, d).quaternion, ref)
        f = filters.ComplementaryFilter()
        rows = np.array([f.update(g[k], a[k], d[k]) for k in range(N)])
        np.testing.assert_array_equal(rows, ref)
