"""Input validation shared by the filters (clear ``ValueError`` / ``TypeError`` messages)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from filters.conventions import FloatArray


def positive(value: float, name: str, *, allow_zero: bool = False) -> float:
    """``value`` as a finite float > 0 (or >= 0 with ``allow_zero``)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(v) or v < 0.0 or (v == 0.0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be finite and {bound}, got {value!r}")
    return v


def as_samples(a: ArrayLike, name: str, n: int | None = None) -> FloatArray:
    """C-contiguous float64 array of shape (N, 3); ``n`` checks the length."""
    arr = np.ascontiguousarray(a, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise ValueError(f"{name} has {arr.shape[0]} samples, expected {n}")
    return arr


def as_dt(dt: float | ArrayLike, n: int, *, allow_bad: bool = False) -> FloatArray:
    """Time step(s) as a float64 array of length 1 (scalar) or ``n``.

    ``dt[k]`` is the step ending at sample ``k``. A scalar must always be finite and > 0. An array
    must be too (``dt[0]`` included, though an initialising sample never uses it), else
    ``ValueError`` names the first bad index -- unless ``allow_bad`` (the filters'
    ``on_bad_dt="hold"``), which passes bad entries on to the compiled loop.
    """
    d = np.asarray(dt, dtype=np.float64)
    if d.ndim == 0:
        if not (math.isfinite(float(d)) and float(d) > 0.0):
            raise ValueError(f"dt must be finite and > 0 (seconds), got {float(d)!r}")
        return d.reshape(1).copy()
    if d.ndim != 1 or d.shape[0] != n:
        raise ValueError(f"dt must be a scalar or have shape ({n},), got {d.shape}")
    d = np.ascontiguousarray(d)
    if not allow_bad:
        bad = ~(np.isfinite(d) & (d > 0.0))
        if bad.any():
            k = int(np.argmax(bad))
            raise ValueError(
                f"dt[{k}] = {float(d[k])!r} is not finite and > 0 (seconds; {int(bad.sum())} bad entries; "
                "non-monotonic or repeated timestamps give dt <= 0); pass on_bad_dt='hold' to hold "
                "the state over such samples"
            )
    return d


def as_quaternion(q: ArrayLike, name: str, *, normalise: bool = True) -> FloatArray:
    """Scalar-first quaternion (4,) with finite entries, normalised (it must be near unit norm)."""
    arr = np.array(q, dtype=np.float64).reshape(-1)
    if arr.shape != (4,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a finite scalar-first quaternion [w, x, y, z]")
    norm = float(np.linalg.norm(arr))
    if normalise:
        if abs(norm - 1.0) > 1e-6:
            raise ValueError(f"{name} must be a unit quaternion, |q| = {norm}")
        arr = arr / norm
    return arr


def as_vector3(v: ArrayLike, name: str) -> FloatArray:
    """Finite float64 vector of shape (3,)."""
    arr = np.array(v, dtype=np.float64).reshape(-1)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a finite vector of 3 elements")
    return arr
