"""The timing of an Allan input: evenness checks and the resampling of jittered stamps
(:func:`even_series`, docs/real_clocks.md), for :mod:`testbench.evaluation.allan`."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from testbench.core.errors import TestbenchError

FloatArray = NDArray[np.float64]

#: An interval above this multiple of the median is a gap (the Allan deviation needs even samples).
GAP_FACTOR = 1.5
#: Stamps whose every interval is within this fraction of the median are uniform (the ingest rule,
#: :func:`testbench.recording.ingest.timing`): the series is used as it is, sample by sample.
UNIFORM_TOL = 0.01
#: Limits of the resampling (:func:`even_series`, docs/real_clocks.md): refused beyond them.
#: The standard deviation of the intervals, relative to their median:
MAX_INTERVAL_SPREAD = 0.5
#: The longest gap bridged, in median intervals:
MAX_GAP_INTERVALS = 10.0
#: The time bridged over gaps, as a fraction of the record:
MAX_BRIDGED_FRACTION = 0.01
#: A resampled series is fitted from this many median intervals up (:func:`even_series`: below,
#: the interpolation's loss of white noise, modelled in the fit, is more than a quarter of it).
RESAMPLED_FIT_MIN_INTERVALS = 2


class AllanError(TestbenchError):
    """Allan analysis impossible (record too short or uneven, no noise at all, allantools missing)."""


def check_even_sampling(time_ns: ArrayLike, source: str = "recording") -> float:
    """Sample rate (Hz) of evenly spaced stamps; :class:`AllanError` at the first gap.

    The strict test (no longer used by :func:`allan_from_recording`, which resamples uneven stamps
    with :func:`even_series`): an interval above :data:`GAP_FACTOR` times the median (a dropped
    sample, a pause) is refused, naming where it is; jitter below that is ignored.
    """
    t = np.asarray(time_ns, dtype=np.int64)
    d = np.diff(t).astype(np.float64)
    if d.size == 0 or np.any(d <= 0):
        raise AllanError(f"{source}: time stamps must increase strictly")
    med = float(np.median(d))
    gaps = np.flatnonzero(d > GAP_FACTOR * med)
    if gaps.size:
        k = int(gaps[0])
        raise AllanError(
            f"{source}: {gaps.size} gap(s) in the samples (first at t = {(t[k] - t[0]) * 1e-9:.6g} s, "
            f"{d[k] * 1e-9:.6g} s against {med * 1e-9:.6g} s): the Allan deviation needs evenly "
            "spaced samples; analyse a gap-free part"
        )
    return 1e9 / med


#: :attr:`AllanResult.timing` ``method`` values.
AS_RECORDED = "as recorded (uniform stamps)"
RESAMPLED = "resampled to the median rate: linear interpolation of the integrated signal"


def even_series(
    time_ns: ArrayLike, series: Sequence[ArrayLike], source: str = "recording"
) -> tuple[float, list[FloatArray], dict[str, Any]]:
    """Evenly spaced versions of ``series`` (each (N, k)) stamped ``time_ns``: ``(rate_hz, series,
    timing)``.

    Uniform stamps (every interval within :data:`UNIFORM_TOL` of the median ``T``) are used as they
    are, at ``1 / T`` -- today's result, bit for bit. Otherwise (jitter, gaps) each series is
    **resampled to the median rate by linear interpolation of its integral**: sample ``k`` is taken
    as the mean over its own interval ``(t[k-1], t[k]]`` (what a rate or specific-force sample
    is, and how the filters integrate it: ``dt[k]`` ends at sample ``k``), so the integral
    ``S(t[k]) = sum_{j<=k} x[j] (t[j] - t[j-1])`` (an angle, a velocity) is known at the stamps;
    it is interpolated linearly at ``t[0] + i T`` and differenced, ``x'[i] = (S(t0 + iT) -
    S(t0 + (i-1)T)) / T``. A white noise of density ``N`` keeps ``sigma(tau) = N / sqrt(tau)``
    (its integral is a random walk, sampled, not filtered, where a stamp falls on the grid; in
    between the interpolation takes the walk's mean, which lowers the Allan variance at ``m``
    intervals by the factor ``1 - (1 + s^2)/(2m)`` (``s`` the intervals' relative spread): the walk
    minus its interpolation is a Brownian bridge of mean variance ``N^2 E[h^2] / (6 E[h])`` at each
    grid point (``h`` the stamp interval around it, length-biased), three of which enter a second
    difference with weights 1, -2, 1; ADEV measured 0.69, 0.86, 0.91, 0.97 of theory at 1, 2, 3,
    10 intervals). That loss is known: the white term of the Allan variance is ``N^2 (1/tau -
    d/tau^2)`` with ``d = T (1 + s^2) / 2`` (``timing["white_deficit_s"]``), and
    :func:`allan_from_recording` fits that (:func:`fit_allan`'s ``white_deficit_s``) from
    :data:`RESAMPLED_FIT_MIN_INTERVALS` intervals up, so the fitted ``N`` is the sensor's. A gap
    is bridged by the interpolation (its missing samples get the mean of the integral across it).

    Refused (:class:`AllanError`, one line) past the stated limits: interval spread (standard
    deviation / median) above :data:`MAX_INTERVAL_SPREAD`, a gap longer than
    :data:`MAX_GAP_INTERVALS` median intervals, or more than :data:`MAX_BRIDGED_FRACTION` of the
    record bridged. ``timing`` (JSON-ready) reports the method, the stamps' jitter (relative
    standard deviation and largest deviation from the median of the intervals that are not gaps),
    the gaps and the time bridged.
    """
    t = np.asarray(time_ns, dtype=np.int64)
    d_ns = np.diff(t)
    if d_ns.size == 0 or np.any(d_ns <= 0):
        raise AllanError(f"{source}: time stamps must increase strictly")
    d = d_ns.astype(np.float64)
    med = float(np.median(d))
    is_gap = d > GAP_FACTOR * med
    gaps = np.flatnonzero(is_gap)
    rel = d[~is_gap] / med - 1.0  # the jitter: the intervals but the gaps (reported apart)
    timing: dict[str, Any] = {
        "median_interval_s": med * 1e-9,
        "jitter_rel_std": float(np.std(rel)),
        "jitter_rel_max": float(np.abs(rel).max()),
        "gaps": int(gaps.size),
        "gap_longest_intervals": float(d.max() / med) if gaps.size else 0.0,
        "bridged_s": float((d[gaps] - med).sum()) * 1e-9,
        "samples_in": int(t.size),
    }
    if np.all(np.abs(d - med) <= UNIFORM_TOL * med):
        timing.update(method=AS_RECORDED, samples_out=int(t.size))
        return 1e9 / med, [np.asarray(x, dtype=np.float64) for x in series], timing
    if timing["jitter_rel_std"] > MAX_INTERVAL_SPREAD:
        raise AllanError(
            f"{source}: the sample intervals spread by {100 * timing['jitter_rel_std']:.3g} % (std / "
            f"median {med * 1e-9:.6g} s), above the {100 * MAX_INTERVAL_SPREAD:g} % this analysis "
            "resamples; not a sampling clock (check the time column and its unit)"
        )
    long = gaps[d[gaps] > MAX_GAP_INTERVALS * med]
    if long.size:
        k = int(long[0])
        raise AllanError(
            f"{source}: a gap of {d[k] * 1e-9:.6g} s ({d[k] / med:.3g} intervals of {med * 1e-9:.6g} s) at "
            f"t = {(t[k] - t[0]) * 1e-9:.6g} s, longer than the {MAX_GAP_INTERVALS:g} intervals bridged "
            f"({long.size} such); analyse a part without it"
        )
    duration = float(t[-1] - t[0])
    if timing["bridged_s"] * 1e9 > MAX_BRIDGED_FRACTION * duration:
        raise AllanError(
            f"{source}: {gaps.size} gaps leave {timing['bridged_s']:.6g} s of {duration * 1e-9:.6g} s "
            f"unsampled, more than the {100 * MAX_BRIDGED_FRACTION:g} % bridged; analyse a part without them"
        )
    ts = (t - t[0]).astype(np.float64) * 1e-9  # exact integer ns differences, then seconds
    period = med * 1e-9
    m = int(np.floor((t[-1] - t[0]) / med + 1e-9))
    grid = np.arange(m + 1) * period
    out: list[FloatArray] = []
    for x in series:
        v = np.asarray(x, dtype=np.float64)
        integral = np.zeros((v.shape[0],) + v.shape[1:])
        integral[1:] = np.cumsum(v[1:] * (d * 1e-9).reshape((-1,) + (1,) * (v.ndim - 1)), axis=0)
        flat = integral.reshape(v.shape[0], -1)
        at = np.column_stack([np.interp(grid, ts, flat[:, j]) for j in range(flat.shape[1])])
        out.append((np.diff(at, axis=0) / period).reshape((m,) + v.shape[1:]))
    spread = timing["jitter_rel_std"]
    timing.update(method=RESAMPLED, samples_out=m, white_deficit_s=0.5 * period * (1.0 + spread * spread))
    return 1e9 / med, out, timing


def timing_note(timing: Mapping[str, Any]) -> str:
    """One line on how the stamps were made even (:func:`even_series`), for the result's notes."""
    return (
        f"time stamps {timing['method']}: interval jitter {100 * timing['jitter_rel_std']:.3g} % rms "
        f"(max {100 * timing['jitter_rel_max']:.3g} %) of the median {timing['median_interval_s']:.6g} s, "
        f"{timing['gaps']} gaps bridged ({timing['bridged_s']:.6g} s); "
        f"{timing['samples_in']} samples in, {timing['samples_out']} out"
        + (f"; fitted from tau = {timing['fit_tau_min_s']:.4g} s" if "fit_tau_min_s" in timing else "")
    )
