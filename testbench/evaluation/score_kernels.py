"""Compiled error statistics of the scores, equal to NumPy's (bit for bit where NumPy sums as below;
tested to the pairwise-sum rounding bound, tests/README.md).

A sweep scores ten estimators per run; their statistics were some 60 small NumPy calls each.
These kernels compute the same numbers in one pass per estimator and reproduce NumPy's arithmetic
exactly: :func:`pairwise_sum` is NumPy's pairwise summation (blocks of up to 128 summed with eight
accumulators, longer runs split in halves at a multiple of eight, ``-0.0`` start below eight), so
``mean = sum / n``, ``rmse = sqrt(sum(e * e) / n)`` and ``std = sqrt(sum(d * d) / n)`` with
``d = e - mean`` are ``np.mean``, ``np.sqrt(np.mean(e * e))`` and ``np.std``; the maximum of ``|e|``
propagates NaN as ``np.max`` does. tests/test_score_kernels.py checks every one against NumPy on
lengths around the block sizes, with NaN and infinities.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: NumPy's pairwise-summation block (``PW_BLOCKSIZE``).
PW_BLOCKSIZE = 128


@njit(cache=True)
def _block_sum(a, lo, n):  # type: ignore[no-untyped-def]
    """NumPy's pairwise sum of ``a[lo:lo + n]`` for ``n <= PW_BLOCKSIZE`` (one leaf of the tree)."""
    if n < 8:
        res = -0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    end = n - (n % 8)
    while i < end:
        j = lo + i
        r0 += a[j]
        r1 += a[j + 1]
        r2 += a[j + 2]
        r3 += a[j + 3]
        r4 += a[j + 4]
        r5 += a[j + 5]
        r6 += a[j + 6]
        r7 += a[j + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(cache=True)
def pairwise_sum(a, lo, n):  # type: ignore[no-untyped-def]
    """``np.sum(a[lo:lo + n])`` for a float64 array, NumPy's pairwise summation order.

    NumPy recurses: a run longer than :data:`PW_BLOCKSIZE` is the sum of its two halves (split at a
    multiple of eight). The same tree is walked here with an explicit stack (numba's cache does not
    keep a recursive function intact: a cached recursive kernel crashed when loaded).
    """
    if n <= PW_BLOCKSIZE:
        return _block_sum(a, lo, n)
    los = np.empty(64, np.int64)
    ns = np.empty(64, np.int64)
    phase = np.zeros(64, np.int64)  # 1: summing the left half, 2: the right half
    left = np.empty(64)
    top = 0
    los[0], ns[0], phase[0] = lo, n, 0
    while True:
        half = ns[top] // 2
        half -= half % 8
        if phase[top] == 0:
            phase[top] = 1
            child_lo, child_n = los[top], half
        else:
            phase[top] = 2
            child_lo, child_n = los[top] + half, ns[top] - half
        if child_n > PW_BLOCKSIZE:
            top += 1
            los[top], ns[top], phase[top] = child_lo, child_n, 0
            continue
        v = _block_sum(a, child_lo, child_n)
        while True:  # hand v to the frame whose child it is
            if phase[top] == 1:
                left[top] = v
                break
            v = left[top] + v
            top -= 1
            if top < 0:
                return v


@njit(cache=True)
def _moments(e, buf, out, at):  # type: ignore[no-untyped-def]
    """``out[at:at + 4]`` = mean, rmse, max |e|, std of the contiguous 1-D ``e`` (NumPy's bits)."""
    n = e.shape[0]
    mean = pairwise_sum(e, 0, n) / n
    big = 0.0
    nan = False
    for i in range(n):
        buf[i] = e[i] * e[i]
        v = abs(e[i])
        if v != v:
            nan = True
        elif v > big:
            big = v
    out[at] = mean
    out[at + 1] = math.sqrt(pairwise_sum(buf, 0, n) / n)
    out[at + 2] = np.nan if nan else big
    for i in range(n):
        d = e[i] - mean
        buf[i] = d * d
    out[at + 3] = math.sqrt(pairwise_sum(buf, 0, n) / n)


@njit(cache=True)
def angle_stats(err, first, threshold, out):  # type: ignore[no-untyped-def]
    """Per column ``k`` of ``err`` (N, 3): ``out[k]`` = mean, rmse, max |e|, std over rows
    ``first:`` (the scored window) and the last row of the whole track with ``|e| > threshold``
    (-1 when none: the settle time of :func:`~testbench.evaluation.metrics.time_to_stay_within`)."""
    n = err.shape[0]
    col = np.empty(n - first)
    buf = np.empty(n - first)
    for k in range(err.shape[1]):
        for i in range(first, n):
            col[i - first] = err[i, k]
        _moments(col, buf, out[k], 0)
        last = -1
        for i in range(n - 1, -1, -1):
            if abs(err[i, k]) > threshold:
                last = i
                break
        out[k, 4] = last


@njit(cache=True)
def class_stats(err, rows, bounds, columns, out):  # type: ignore[no-untyped-def]
    """``out[c, a]`` = rmse, mean, max |e| of ``err[rows[bounds[c]:bounds[c + 1]], columns[a]]`` per
    class ``c`` and angle ``a`` (NaN for an empty class; the rows in the given order)."""
    m = rows.shape[0]
    col = np.empty(m)
    buf = np.empty(m)
    tmp = np.empty(4)
    for c in range(bounds.shape[0] - 1):
        lo, hi = bounds[c], bounds[c + 1]
        for a in range(columns.shape[0]):
            if hi == lo:
                out[c, a, 0] = np.nan
                out[c, a, 1] = np.nan
                out[c, a, 2] = np.nan
                continue
            for i in range(lo, hi):
                col[i - lo] = err[rows[i], columns[a]]
            _moments(col[: hi - lo], buf, tmp, 0)
            out[c, a, 0] = tmp[1]
            out[c, a, 1] = tmp[0]
            out[c, a, 2] = tmp[2]


def warm_up() -> None:
    """Call the kernels once on a few zeros, with the argument types scoring uses: numba loads them
    from its cache now rather than in the first run's scores (a run or sweep worker does it while
    MuJoCo steps the physics)."""
    err = np.zeros((9, 3))
    angle_stats(err, 1, 0.1, np.empty((3, 5)))
    rows, bounds = np.arange(8, dtype=np.int64), np.array([0, 4, 8, 8])
    class_stats(err, rows, bounds, np.array([0, 1]), np.empty((3, 2, 3)))


__all__ = ["PW_BLOCKSIZE", "angle_stats", "class_stats", "pairwise_sum", "warm_up"]
