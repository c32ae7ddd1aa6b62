"""The compiled score statistics against NumPy's (testbench/evaluation/score_kernels.py).

The kernels transcribe NumPy's pairwise summation, so on x86-64 they match it bit for bit today,
but NumPy's summation tree is its implementation detail (another NumPy, another SIMD target may
change it): tests/README.md's policy compares them to the summation error bound instead. Two
summation orders of the same terms differ by at most ``2 gamma_k sum |x|``, ``k`` the depth of the
longest rounding chain (16 sequential adds per accumulator in a 128-block, 3 to combine the eight
accumulators, one per tree level above): :func:`sum_tol`. ``max |e|`` and the last index outside a
bound are exact on any machine (no rounding) and stay bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest
from tolerances import rel_tol_for

from testbench.evaluation import score_kernels as sk

pytestmark = pytest.mark.numeric

SIZES = [*range(1, 140), 255, 256, 257, 1023, 1024, 1025, 8191, 8192, 8193, 8600, 16385, 20001, 1_000_003]


def _data(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.normal(size=n) * np.exp(4.0 * rng.normal(size=n))


def depth(n: int) -> int:
    """The longest chain of roundings of a pairwise sum of ``n`` terms (see the module docstring)."""
    return 16 + 3 + max(0, int(np.ceil(np.log2(max(n, 1) / 128))))


def sum_tol(x: np.ndarray) -> float:
    """Absolute tolerance between two summation orders of ``x``: ``2 gamma_k sum |x|``."""
    return 2.0 * rel_tol_for(1.0, depth(x.size)) * float(np.abs(x).sum())


def test_pairwise_sum_is_numpys_sum() -> None:
    rng = np.random.default_rng(0)
    for n in SIZES:
        x = _data(rng, n + 5)
        assert abs(sk.pairwise_sum(x, 0, n) - np.sum(x[:n])) <= sum_tol(x[:n])
        assert abs(sk.pairwise_sum(x, 5, n) - np.sum(x[5:])) <= sum_tol(x[5:])  # from an offset
        # not vacuous: dropping the last term is outside the tolerance
        assert abs(sk.pairwise_sum(x, 0, n - 1) - np.sum(x[:n])) > sum_tol(x[:n]) or abs(x[n - 1]) < sum_tol(
            x[:n]
        )


@pytest.mark.parametrize("special", [None, np.nan, np.inf, -np.inf])
def test_angle_stats_are_numpys(special) -> None:
    rng = np.random.default_rng(1)
    for n in (1, 7, 9, 130, 8600, 9000):
        err = np.stack([_data(rng, n), _data(rng, n) * 1e-3, rng.normal(size=n) * 0.05], axis=1)
        if special is not None:
            err[n // 2, 1] = special
        first = n // 5
        out = np.empty((3, 5))
        sk.angle_stats(err, first, 0.1, out)
        for k in range(3):
            e = err[first:, k]
            with np.errstate(invalid="ignore"):
                ref = [np.mean(e), np.sqrt(np.mean(e * e)), np.max(np.abs(e)), np.std(e)]
                rel = rel_tol_for(1.0, depth(e.size) + 3)  # sums of squares: condition 1; / n, sqrt
                mean_atol = sum_tol(e) / e.size
            np.testing.assert_allclose(out[k, 0], ref[0], rtol=0, atol=mean_atol)
            np.testing.assert_allclose(out[k, [1, 3]], [ref[1], ref[3]], rtol=rel, atol=0)
            assert out[k, 2] == ref[2] or (np.isnan(out[k, 2]) and np.isnan(ref[2]))  # max: exact
            outside = np.flatnonzero(np.abs(err[:, k]) > 0.1)
            assert out[k, 4] == (outside[-1] if outside.size else -1)


def test_class_stats_are_numpys_per_class_selection() -> None:
    rng = np.random.default_rng(2)
    n = 8600
    err = rng.normal(size=(n, 3)) * 0.3
    cls = rng.integers(0, 3, n).astype(np.int8)
    cls[cls == 2] = 1  # class 2 empty
    scored = np.arange(n) >= 400
    c = cls[scored]
    order = np.argsort(c, kind="stable")
    bounds = np.searchsorted(c[order], np.arange(4))
    rows = np.flatnonzero(scored)[order]
    out = np.empty((3, 2, 3))
    sk.class_stats(err, rows, bounds, np.array([0, 1]), out)
    for code in range(3):
        for a in range(2):
            e = err[scored][c == code, a]
            if e.size == 0:
                assert np.isnan(out[code, a]).all()
                continue
            ref = [np.sqrt(np.mean(e * e)), np.mean(e), np.max(np.abs(e))]
            np.testing.assert_allclose(out[code, a, 0], ref[0], rtol=rel_tol_for(1.0, depth(e.size) + 3))
            np.testing.assert_allclose(out[code, a, 1], ref[1], rtol=0, atol=sum_tol(e) / e.size)
            assert out[code, a, 2] == ref[2]  # max |e|: exact


def test_the_kernels_run_when_loaded_from_numbas_cache() -> None:
    """Run twice in fresh processes: the second loads the compiled kernels from numba's cache (a
    recursive kernel once crashed exactly there)."""
    import subprocess
    import sys

    code = (
        "import numpy as np; from testbench.evaluation import score_kernels as sk; "
        "e = np.zeros((5, 3)); e[:, 0] = [10, 1, -1, 3, 0.05]; out = np.empty((3, 5)); "
        "sk.angle_stats(e, 1, 0.1, out); assert out[0, 0] == 0.7625 and out[0, 4] == 3; "
        "x = np.arange(1000.0); assert sk.pairwise_sum(x, 0, 1000) == np.sum(x)"
    )
    for _ in range(2):
        subprocess.run([sys.executable, "-c", code], check=True)


def test_warm_up_runs_the_kernels_with_the_scoring_types() -> None:
    sk.warm_up()  # no error, and the dispatchers now hold the signatures scoring calls with
    assert len(sk.angle_stats.signatures) >= 1 and len(sk.class_stats.signatures) >= 1
