"""The suite's tolerance policy and its helpers (the policy in full: tests/README.md).

Two kinds of comparison, never mixed:

**Bit for bit** (``np.array_equal``, ``assert_array_equal``, ``tobytes() ==``) only for the
project's own invariants on one machine: ``update`` == ``run``, chunked feeding == one call,
local == Dask, the same seed == the same output, a re-run or another process, one function on the
same input twice, a stored array read back. Both sides run the same code on the same CPU, so any
difference is a bug. Also bit for bit: results that IEEE 754 defines uniquely whatever the machine
(``+ - * /``, ``sqrt``, ``fma``, ``fmod`` and conversions, in a fixed order, with no library
reduction, BLAS/LAPACK call or transcendental function in between): e.g. ``wrap_angle`` against
``(a + pi) % 2 pi - pi``.

A compiled kernel against the project's **own** NumPy reference is an own invariant only if both
sides run the same correctly rounded operations in the same order. As soon as one side goes through
NumPy's SIMD-dispatched loops (``np.sin``, ``np.exp``, ``np.arctan2``, ...), a pairwise or BLAS
reduction (``np.sum``, ``np.dot``, ``@``, ``np.linalg.norm``) or LAPACK, its bits depend on the
CPU's kernels, and the comparison is a library comparison (below).

**Against another library's numbers** (NumPy/OpenBLAS/LAPACK -- ``np.linalg.inv``, ``@``,
pairwise ``np.sum`` --, scipy -- ``signal.lfilter``/``sosfilt``, ``Rotation`` --, ahrs, imufusion,
allantools) a stated tolerance scaled to the computation, with its reason in a comment:

- an elementwise, well-conditioned formula: a few ulps (:func:`assert_close_ulps`);
- a recursion or a linear-algebra result: the forward-error bound ``SAFETY * n_ops * u * cond``
  (:func:`rel_tol_for`; ``u`` = :data:`U`, ``cond`` the problem's condition number and ``n_ops``
  the length of the longest chain of roundings);
- a filter whose sensitivity has no closed form (a peer estimator over N samples): the reference's
  own spread under input perturbations of a few ulps, times :data:`SAFETY`
  (:func:`perturbation_spread`). A correct re-implementation in a different operation order is the
  reference on inputs perturbed at rounding level (backward stability), so it lies within that
  spread; a real bug (a gain off by 1e-6 relative) is orders of magnitude outside it.

Every such test is marked ``@pytest.mark.numeric`` and runs a second time with a different code
path for the compiled and vectorised kernels (``make test-other-cpu``: numba compiled for a
generic x86-64, NumPy's dispatched SIMD features disabled).

Imported as ``from tolerances import ...``: pytest's default ``prepend`` import mode puts ``tests/``
(which has no ``__init__.py``) on ``sys.path``, as for ``ingest_bags``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: The unit roundoff of float64, ``2**-53`` (half an ulp of 1.0).
U = float(np.finfo(np.float64).eps) / 2.0

#: Factor between a first-order rounding-error estimate and the tolerance asserted: the estimates
#: drop second-order terms and constants of order one, and the spread is sampled from few draws.
SAFETY = 8.0


def rel_tol_for(cond: float, n_ops: int, *, u: float = U, safety: float = SAFETY) -> float:
    """Relative tolerance of a result with condition number ``cond`` after ``n_ops`` roundings.

    The standard forward-error bound ``|x_hat - x| / |x| <= gamma_n * cond`` with
    ``gamma_n ~ n u`` (Higham, *Accuracy and Stability of Numerical Algorithms*, ch. 3), times
    ``safety``.

    Parameters
    ----------
    cond : float
        The condition number of the computed quantity (``>= 1`` for a well-posed comparison;
        e.g. ``sum |terms| / |sum|`` for a sum, ``kappa(A)`` for a linear solve).
    n_ops : int
        The length of the longest chain of roundings (e.g. the number of terms of a sum).
    u : float, optional
        The unit roundoff (:data:`U` for float64, ``2**-24`` for float32).
    safety : float, optional
        See :data:`SAFETY`.

    Returns
    -------
    float
        ``safety * n_ops * u * cond``.
    """
    if cond < 0 or n_ops < 1:
        raise ValueError(f"need cond >= 0 and n_ops >= 1, got {cond}, {n_ops}")
    return safety * n_ops * u * cond


def ulp_distance(a: ArrayLike, b: ArrayLike) -> NDArray[np.int64]:
    """The number of representable floats between ``a`` and ``b``, elementwise (0: the same value).

    ``+0.0`` and ``-0.0`` are 0 apart; a NaN is 0 from a NaN and ``2**62`` from anything else; the
    inputs are compared in their common float dtype (float32 or float64).
    """
    x, y = np.broadcast_arrays(np.asarray(a), np.asarray(b))
    dtype = np.result_type(x.dtype, y.dtype, np.float32)
    if dtype not in (np.float32, np.float64):
        raise TypeError(f"ulp_distance needs float32 or float64 values, got {dtype}")
    ints = np.int32 if dtype == np.float32 else np.int64
    x = np.ascontiguousarray(x, dtype=dtype)
    y = np.ascontiguousarray(y, dtype=dtype)

    def ordered(v: NDArray[np.floating]) -> NDArray[np.int64]:
        i = v.view(ints).astype(np.int64)
        return np.where(i < 0, np.iinfo(ints).min - i, i)  # monotone in the float's value

    d = np.abs(ordered(x) - ordered(y))
    nan_x, nan_y = np.isnan(x), np.isnan(y)
    d = np.where(nan_x | nan_y, np.int64(2**62), d)
    return np.where(nan_x & nan_y, np.int64(0), d)


def assert_close_ulps(actual: ArrayLike, desired: ArrayLike, ulps: int, *, err_msg: str = "") -> None:
    """Assert that ``actual`` and ``desired`` have one shape and differ by at most ``ulps`` ulps.

    For an elementwise formula whose every step is well conditioned (each rounding moves the
    result by at most half an ulp): the number of roundings on the longest path is the bound.
    NaNs must sit at the same places, infinities must agree in sign.
    """
    a, d = np.asarray(actual), np.asarray(desired)
    assert a.shape == d.shape, f"shapes differ: {a.shape} != {d.shape}. {err_msg}"
    dist = ulp_distance(a, d)
    if dist.size and dist.max() > ulps:
        k = np.unravel_index(int(dist.argmax()), dist.shape)
        raise AssertionError(
            f"{int(dist.max())} ulps > {ulps} at {k}: {a[k]!r} vs {d[k]!r} "
            f"({int((dist > ulps).sum())} of {dist.size} elements). {err_msg}"
        )


def perturbation_spread(
    fn: Callable[..., Sequence[ArrayLike] | ArrayLike],
    inputs: Sequence[ArrayLike],
    *,
    ulps: float = 2.0,
    draws: int = 2,
    seed: int = 0,
) -> list[float]:
    """The max abs change of each output of ``fn(*inputs)`` when every input element moves by up
    to ``ulps`` ulps (relative, uniform random), over ``draws`` draws.

    The sensitivity of the computation to rounding at its inputs, measured on the reference
    implementation itself: the tolerance for comparing another implementation of the same
    computation with it is :data:`SAFETY` times this (see the module docstring).

    Returns
    -------
    list of float
        One spread per output of ``fn`` (a single output: a list of one).
    """
    rng = np.random.default_rng(seed)
    arrays = [np.asarray(x, dtype=np.float64) for x in inputs]

    def outputs(args: list[NDArray[np.float64]]) -> list[NDArray[np.float64]]:
        out = fn(*args)
        seq = out if isinstance(out, tuple | list) else [out]
        return [np.asarray(o, dtype=np.float64) for o in seq]

    ref = outputs(arrays)
    spread = [0.0] * len(ref)
    for _ in range(draws):
        moved = [x * (1.0 + ulps * 2 * U * rng.uniform(-1.0, 1.0, x.shape)) for x in arrays]
        for i, (o, r) in enumerate(zip(outputs(moved), ref, strict=True)):
            spread[i] = max(spread[i], float(np.abs(o - r).max(initial=0.0)))
    return spread
