"""The scores of ``testbench process`` accumulated as the chunks come (issue 24, item 4).

:class:`RecordingScorer` is a sink of the pipeline (:class:`testbench.application.pipeline.Sink`):
it sees every chunk of estimates once and keeps only running sums and a decimated copy for the
figures, so scoring a recording takes memory independent of its length (the estimates themselves
are never joined). The recording's own values (time stamps, gyro, accelerometer, and the rows the
figures draw) are taken from the chunks too: the scorer keeps the input's length, first time stamp
and metadata, never the input, so a producer that reads the input chunk by chunk (a streamed CSV)
needs no whole copy of it for the scores.

What it computes is what :func:`testbench.evaluation.recording_report.imu_statistics`,
:func:`~testbench.evaluation.recording_report.estimate_summary` and
:func:`~testbench.evaluation.recording_report.reference_scores` compute from a whole run (tested to
rounding in tests/test_process_stream.py):

- the IMU's per-axis mean, standard deviation, min and max, and the mean and deviation of ``|a|``;
- per estimator: mean Euler angles over the scored samples, the final ones, the heading drift (the
  least-squares slope of the unwrapped heading: centred sums, with time taken from the first scored
  sample), the count of samples carrying each flag;
- against a reference: per angle the mean, RMSE, max ``|e|``, standard deviation and settle time
  of ``estimate - reference`` (the reference turned about the vertical at the first scored sample,
  :func:`~testbench.evaluation.recording_report.aligned_reference`).

Bit for bit the same whatever the chunking: the chunks are re-cut into fixed blocks of
:data:`SCORE_BLOCK` samples (counted from the first sample) before anything is summed, each block is
reduced with NumPy, and the blocks are combined in order (means and standard deviations by Chan's
pairwise update, whose result depends only on the block boundaries). The figures get every
``step``-th sample (``step = ceil(N / MAX_POINTS)``, the figure module's own decimation), also
independent of the chunking.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from filters import Flag
from filters.conventions import (
    EULER_NAMES,
    euler_error,
    euler_to_quat,
    quat_multiply,
    quat_to_euler,
    wrap_angle,
)
from testbench.core.results import EstimateTrack, RunResult
from testbench.core.samples import Recording
from testbench.evaluation.metrics import SETTLE_THRESHOLD_DEG
from testbench.recording.ingest import Reference

FloatArray = NDArray[np.float64]

#: Samples per scoring block (the unit of every sum; fixed, so chunking never changes a bit). The
#: block's estimates of every estimator are held and joined before they are reduced: at 65,536 that
#: was about 45 MB for the default chains (``process`` without ``--estimators``: 313 MiB peak at a
#: million samples); at 8,192, 268 MiB. The sums' last bits depend on it (pairwise within a block,
#: Chan's update across blocks), not their accuracy.
SCORE_BLOCK = 1 << 13


@dataclass
class Moments:
    """Count, mean, sum of squared deviations (Chan et al.'s pairwise update), sum of squares and
    max ``|x|`` of columns, fed block by block."""

    width: int
    n: int = 0
    mean: FloatArray = field(default_factory=lambda: np.zeros(0))
    m2: FloatArray = field(default_factory=lambda: np.zeros(0))
    sumsq: FloatArray = field(default_factory=lambda: np.zeros(0))
    max_abs: FloatArray = field(default_factory=lambda: np.zeros(0))
    low: FloatArray = field(default_factory=lambda: np.zeros(0))
    high: FloatArray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        self.mean = np.zeros(self.width)
        self.m2 = np.zeros(self.width)
        self.sumsq = np.zeros(self.width)
        self.max_abs = np.full(self.width, -np.inf)
        self.low = np.full(self.width, np.inf)
        self.high = np.full(self.width, -np.inf)

    def add(self, x: FloatArray) -> None:
        """Add the rows of ``x`` (m, width)."""
        m = len(x)
        if m == 0:
            return
        # column by column on a contiguous copy: NumPy's pairwise sums run along each column (a
        # reduction over axis 0 of an (m, 3) array adds the rows one after another, 4x slower)
        xt = np.ascontiguousarray(np.asarray(x).T)
        mean_b = np.mean(xt, axis=1)
        d = xt - mean_b[:, None]
        m2_b = np.sum(d * d, axis=1)
        n = self.n + m
        delta = mean_b - self.mean
        self.mean = self.mean + delta * (m / n)
        self.m2 = self.m2 + m2_b + delta * delta * (self.n * m / n)
        self.sumsq = self.sumsq + np.sum(xt * xt, axis=1)
        low, high = np.min(xt, axis=1), np.max(xt, axis=1)
        self.max_abs = np.maximum(self.max_abs, np.maximum(-low, high))  # max |x|, NaN kept
        self.low = np.minimum(self.low, low)
        self.high = np.maximum(self.high, high)
        self.n = n

    @property
    def std(self) -> FloatArray:
        return np.sqrt(self.m2 / self.n) if self.n else np.full(self.width, np.nan)

    @property
    def rms(self) -> FloatArray:
        return np.sqrt(self.sumsq / self.n) if self.n else np.full(self.width, np.nan)


class Decimated:
    """Every ``step``-th row of named arrays, filled in place into arrays made once for ``rows`` rows.

    One allocation per field for the whole run: a list of small per-chunk copies (the old way) left
    a few long-lived blocks behind every chunk, scattered through the C heap, which then could not
    give its pages back -- about 8 bytes of resident memory per sample on a long recording.
    """

    def __init__(self, rows: int) -> None:
        self.rows = rows
        self.filled = 0
        self.arrays: dict[str, NDArray[Any]] = {}

    def append(self, part: dict[str, NDArray[Any]]) -> None:
        """Add the rows of ``part`` (every field the same number of rows, the same fields each time)."""
        m = len(next(iter(part.values()))) if part else 0
        for k, v in part.items():
            v = np.asarray(v)
            if k not in self.arrays:
                self.arrays[k] = np.empty((self.rows, *v.shape[1:]), dtype=v.dtype)
            self.arrays[k][self.filled : self.filled + m] = v
        self.filled += m

    def result(self) -> dict[str, NDArray[Any]]:
        """The rows added so far (the arrays themselves when full)."""
        return {k: v if self.filled == self.rows else v[: self.filled] for k, v in self.arrays.items()}


@dataclass
class _Track:
    """The running state of one estimator."""

    name: str
    filter: str
    gyro_source: str
    decimated: Decimated  # every step-th row of its estimates, for the figures
    euler: Moments = field(default_factory=lambda: Moments(3))
    euler_all: Moments = field(default_factory=lambda: Moments(3))  # when nothing is scored
    error: Moments = field(default_factory=lambda: Moments(3))
    final: FloatArray | None = None
    flags: dict[str, int] = field(default_factory=dict)
    # heading unwrap carried across blocks (raw and unwrapped last value)
    last_raw: float | None = None
    last_unwrapped: float = 0.0
    # drift: sums of t, e, t*t, t*e over the scored samples, t from the first scored sample
    sums: FloatArray = field(default_factory=lambda: np.zeros(4))
    drift_n: int = 0
    sums_all: FloatArray = field(default_factory=lambda: np.zeros(4))  # t from the first sample
    drift_all_n: int = 0
    heading_offset: float | None = None  # the reference's turn about the vertical (rad)
    settle: list[float | None] = field(default_factory=lambda: [None, None, None])
    pending: list[bool] = field(default_factory=lambda: [False, False, False])
    # the largest |b_i| after the warm-up (the bias check), NaN once a non-finite bias is seen
    bias_peak: FloatArray = field(default_factory=lambda: np.zeros(3))


class RecordingScorer:
    """Scores and figure series of a processed recording, chunk by chunk (module docstring).

    Parameters
    ----------
    recording : Recording
        The input, or any recording with its length, first time stamp, metadata and truth kind: only
        those are read here (the values come with the chunks, :meth:`write`), nothing is kept.
    reference : Reference or None
        The reference attitude on the recording's samples (indexed per block), or one
        :attr:`~testbench.recording.ingest.Reference.in_chunks`: then each chunk's
        ``recording.quaternion`` is the reference on its samples, valid where finite (a streamed
        CSV's or ROS bag's; NaN outside a pose topic's time range).
    warmup_s : float
        Samples before ``t0 + warmup_s`` are not scored.
    max_points : int
        Most samples kept per figure series (the figures' decimation).
    """

    label = ""
    stage: str | None = "metrics"

    def __init__(
        self, recording: Recording, reference: Reference | None, warmup_s: float, max_points: int = 20_000
    ) -> None:
        self.n_samples = len(recording)
        self.t0_ns = int(recording.time_ns[0])
        self.metadata = recording.metadata
        self.truth = recording.truth
        self.ref = reference
        self._ref_in_chunks = reference is not None and reference.in_chunks
        self.warmup_ns = int(round(warmup_s * 1e9))
        self.step = max(1, math.ceil(self.n_samples / max_points))
        self.first_scored_ns: int | None = None
        self.decimated_rec = Decimated(self._kept_rows())  # every step-th row of the input
        self.tracks: dict[str, _Track] = {}
        self._pending: list[RunResult] = []
        self._pending_n = 0
        self._done = 0  # samples scored so far (a multiple of SCORE_BLOCK until finish)
        self.first_scored: int | None = None
        self.scored = 0
        self.imu = {"gyro_rad_s": Moments(3), "accel_m_s2": Moments(3), "accel_norm_m_s2": Moments(1)}

    def _kept_rows(self) -> int:
        """Rows of each figure series: the samples ``k`` with ``k % step == 0``."""
        return -(-self.n_samples // self.step)

    # -- the sink protocol ----------------------------------------------------------------------------

    def begin(self, header: Any) -> None:
        pass

    def write(self, part: RunResult) -> None:
        self._pending.append(part)
        self._pending_n += len(part.recording)
        while self._pending_n >= SCORE_BLOCK:
            self._block(SCORE_BLOCK)

    def finish(self, incomplete: str | None) -> None:
        if self._pending_n:
            self._block(self._pending_n)

    def abort(self) -> None:
        self._pending = []
        self._pending_n = 0

    # -- the blocks -----------------------------------------------------------------------------------

    def _take(self, m: int) -> tuple[dict[str, NDArray[Any]], dict[str, dict[str, NDArray[Any]]]]:
        """The next ``m`` samples of the input (time, gyro, accelerometer) and of every estimate,
        joined from the pending chunks; the input's every ``step``-th row kept for the figures."""
        taken: list[tuple[RunResult, int, int]] = []
        need = m
        while need:
            part = self._pending[0]
            n = len(part.recording)
            if n <= need:
                taken.append((part, 0, n))
                self._pending.pop(0)
                need -= n
            else:
                taken.append((part, 0, need))
                self._pending[0] = _tail(part, need)
                need = 0
        self._pending_n -= m
        pos = self._done
        for p, a, b in taken:
            sel = np.arange(pos, pos + b - a)
            sel = sel[sel % self.step == 0] - pos + a
            self.decimated_rec.append({k: getattr(p.recording, k)[sel] for k in Recording.ARRAY_FIELDS})
            pos += b - a
        fields = (
            ("time_ns", "gyro", "accel", "quaternion")
            if self._ref_in_chunks
            else ("time_ns", "gyro", "accel")
        )
        rec = {k: np.concatenate([getattr(p.recording, k)[a:b] for p, a, b in taken]) for k in fields}
        out: dict[str, dict[str, NDArray[Any]]] = {}
        first = taken[0][0]
        for name, track in first.estimates.items():
            if name not in self.tracks:
                rows = Decimated(self._kept_rows())
                self.tracks[name] = _Track(name, track.filter, track.gyro_source, rows)
            out[name] = {
                key: np.concatenate([getattr(p.estimates[name], key)[a:b] for p, a, b in taken])
                for key in ("quaternion", "bias", "kp", "alpha", "motion_class", "flags", "euler")
            }  # euler: each chunk's cached angles (the MCAP sink computed them), not computed again
        return rec, out

    def _block(self, m: int) -> None:
        lo, hi = self._done, self._done + m
        rec, data = self._take(m)
        t_ns = rec["time_ns"]
        accel = rec["accel"]
        self.imu["gyro_rad_s"].add(rec["gyro"])
        self.imu["accel_m_s2"].add(accel)
        self.imu["accel_norm_m_s2"].add(np.linalg.norm(accel, axis=1)[:, None])
        mask = (t_ns - self.t0_ns) >= self.warmup_ns
        if self.ref is not None:
            # in chunks: valid where the chunk's reference is (NaN outside a pose topic's time range)
            mask &= np.isfinite(rec["quaternion"][:, 0]) if self._ref_in_chunks else self.ref.valid[lo:hi]
        if self.first_scored is None and np.any(mask):
            self.first_scored = lo + int(np.argmax(mask))
            self.first_scored_ns = int(t_ns[int(np.argmax(mask))])
        self.scored += int(np.count_nonzero(mask))
        keep = np.arange(lo, hi)
        keep = keep[keep % self.step == 0] - lo
        t = t_ns.astype(np.float64) * 1e-9
        for name, d in data.items():
            tr = self.tracks[name]
            q = d["quaternion"]
            euler = d.pop("euler")  # quat_to_euler(q), row by row: the same bits joined or not
            e_deg = np.degrees(euler)
            tr.euler.add(e_deg[mask])
            tr.euler_all.add(e_deg)
            tr.final = e_deg[-1]
            flags = np.asarray(d["flags"])
            for f in Flag:
                if f.name:
                    c = int(np.count_nonzero(flags & int(f)))
                    tr.flags[f.name.lower()] = tr.flags.get(f.name.lower(), 0) + c
            after = (t_ns - self.t0_ns) >= self.warmup_ns
            if np.any(after):  # the bias check's rows: after the warm-up (as recording_metrics)
                b = np.asarray(d["bias"], dtype=np.float64)[after]
                peak = np.max(np.abs(b), axis=0) if np.all(np.isfinite(b)) else np.full(3, np.nan)
                tr.bias_peak = np.fmax(tr.bias_peak, peak) if np.all(np.isfinite(peak)) else peak
            self._drift(tr, t, euler[:, 2], mask)
            if self.ref is not None:
                q_ref = rec["quaternion"] if self._ref_in_chunks else self.ref.quaternion[lo:hi]
                self._errors(tr, t, euler, q, q_ref, mask)
            tr.decimated.append({k: v[keep] for k, v in d.items()})
        self._done = hi

    def _drift(self, tr: _Track, t: FloatArray, heading: FloatArray, mask: NDArray[np.bool_]) -> None:
        if tr.last_raw is None:
            unwrapped = np.unwrap(heading)
        else:
            unwrapped = np.unwrap(np.concatenate([[tr.last_raw], heading]))[1:] + (
                tr.last_unwrapped - tr.last_raw
            )
        tr.last_raw, tr.last_unwrapped = float(heading[-1]), float(unwrapped[-1])
        e_all = np.degrees(unwrapped)
        ta = t - float(self.t0_ns) * 1e-9
        tr.sums_all += np.array([np.sum(ta), np.sum(e_all), np.dot(ta, ta), np.dot(ta, e_all)])
        tr.drift_all_n += len(ta)
        if not np.any(mask):
            return
        assert self.first_scored_ns is not None
        t0 = float(self.first_scored_ns) * 1e-9
        ts, e = t[mask] - t0, e_all[mask]
        tr.sums += np.array([np.sum(ts), np.sum(e), np.dot(ts, ts), np.dot(ts, e)])
        tr.drift_n += len(ts)

    def _errors(
        self,
        tr: _Track,
        t: FloatArray,
        euler: FloatArray,
        q: FloatArray,
        q_ref: FloatArray,
        mask: NDArray[np.bool_],
    ) -> None:
        """Add the block's errors against ``q_ref``, the reference on its samples."""
        assert self.ref is not None
        if not np.any(mask):
            return
        if not self.ref.heading_observable:
            if tr.heading_offset is None:
                k = int(np.argmax(mask))
                tr.heading_offset = float(wrap_angle(euler[k, 2] - quat_to_euler(q_ref[k])[2]))
            q_ref = quat_multiply(euler_to_quat([0.0, 0.0, tr.heading_offset]), q_ref[mask])
        else:
            q_ref = q_ref[mask]
        err = np.degrees(euler_error(euler[mask], quat_to_euler(q_ref)))
        tr.error.add(err)
        ts = t[mask]
        for k in range(3):  # settle: the scored sample after the last one outside the threshold
            outside = np.flatnonzero(np.abs(err[:, k]) > SETTLE_THRESHOLD_DEG)
            if tr.settle[k] is None and not tr.pending[k]:
                tr.settle[k] = float(ts[0])
            if outside.size:
                last = int(outside[-1])
                if last + 1 < len(ts):
                    tr.settle[k], tr.pending[k] = float(ts[last + 1]), False
                else:
                    tr.settle[k], tr.pending[k] = None, True
            elif tr.pending[k]:
                tr.settle[k], tr.pending[k] = float(ts[0]), False

    # -- the results ----------------------------------------------------------------------------------

    def imu_statistics(self) -> dict[str, Any]:
        """:func:`~testbench.evaluation.recording_report.imu_statistics`'s dict, from the sums."""
        out: dict[str, Any] = {}
        for name in ("gyro_rad_s", "accel_m_s2"):
            m = self.imu[name]
            out[name] = {
                ax: {"mean": _f(m.mean[k]), "std": _f(m.std[k]), "min": _f(m.low[k]), "max": _f(m.high[k])}
                for k, ax in enumerate("xyz")
            }
        norm = self.imu["accel_norm_m_s2"]
        out["accel_norm_m_s2"] = {"mean": _f(norm.mean[0]), "std": _f(norm.std[0])}
        return out

    def bias_peaks(self) -> dict[str, FloatArray]:
        """Each estimator's largest |b_i| per axis after the warm-up (NaN: a non-finite bias seen),
        as one row for :func:`testbench.evaluation.bias_check.check_biases`."""
        return {name: tr.bias_peak[None, :] for name, tr in self.tracks.items()}

    def estimate_summary(self) -> dict[str, Any]:
        """:func:`~testbench.evaluation.recording_report.estimate_summary`'s dict, from the sums."""
        out: dict[str, Any] = {}
        for name, tr in self.tracks.items():
            scored = tr.euler.n > 0  # else over every sample (a warm-up as long as the recording)
            n = tr.drift_n if scored else tr.drift_all_n
            s_t, s_e, s_tt, s_te = tr.sums if scored else tr.sums_all
            den = s_tt - s_t * s_t / n if n >= 2 else 0.0
            drift = (s_te - s_t * s_e / n) / den if den > 0.0 else float("nan")
            final = tr.final if tr.final is not None else np.full(3, np.nan)
            mean = (tr.euler if scored else tr.euler_all).mean
            out[name] = {
                "filter": tr.filter,
                "gyro_source": tr.gyro_source,
                "mean_deg": {k: _f(mean[i]) for i, k in enumerate(EULER_NAMES)},
                "final_deg": {k: _f(final[i]) for i, k in enumerate(EULER_NAMES)},
                "heading_drift_deg_s": _f(drift),
                "flagged_samples": {k: v for k, v in tr.flags.items() if v},
            }
        return out

    def reference_scores(self) -> dict[str, Any]:
        """:func:`~testbench.evaluation.recording_report.reference_scores`'s dict, from the sums."""
        if self.ref is None or not self.scored:
            return {}
        out: dict[str, Any] = {}
        for name, tr in self.tracks.items():
            m = tr.error
            out[name] = {
                a: {
                    "mean": _f(m.mean[k]),
                    "rmse": _f(m.rms[k]),
                    "max_abs": _f(m.max_abs[k]),
                    "std": _f(m.std[k]),
                    "settle_s": _f(np.nan if tr.settle[k] is None else tr.settle[k]),
                }
                for k, a in enumerate(EULER_NAMES)
            }
        return out

    def release(self) -> None:
        """Let go of the reference (the results need only the sums and the decimated copy; the input
        itself is never held)."""
        if self.ref is not None:
            r = self.ref
            self.ref = Reference(r.source, r.quaternion[:1].copy(), r.valid[:1].copy(), r.heading_observable)

    def figure_run(self) -> tuple[RunResult, Reference | None, NDArray[np.bool_]]:
        """Every ``step``-th sample (copies, not views of the input): the run, reference and scored
        mask the figures draw."""
        sl = slice(None, None, self.step)
        small = Recording(
            **self.decimated_rec.result(),
            metadata=self.metadata,
            truth=self.truth,
        )
        estimates = {}
        for name, tr in self.tracks.items():
            d = tr.decimated.result()
            estimates[name] = EstimateTrack(name=name, filter=tr.filter, gyro_source=tr.gyro_source, **d)
        ref = None
        if self.ref is not None and self._ref_in_chunks:  # the decimated input's quaternion
            valid = np.isfinite(small.quaternion[:, 0])
            held = _held(small.quaternion, valid)
            ref = Reference(self.ref.source, held, valid, self.ref.heading_observable)
        elif self.ref is not None:
            ref = Reference(
                self.ref.source,
                np.array(self.ref.quaternion[sl]),
                np.array(self.ref.valid[sl]),
                self.ref.heading_observable,
            )
        t = small.time_ns
        mask = (t - self.t0_ns) >= self.warmup_ns
        if ref is not None:
            mask &= ref.valid
        return RunResult(recording=small, estimates=estimates), ref, mask


def _held(q: FloatArray, valid: NDArray[np.bool_]) -> FloatArray:
    """A reference taken from the chunks (NaN outside a pose topic's time range), each invalid row
    given the next valid one (the last valid one after the range; identity if none): finite for the
    figures, which draw and score only the valid rows (the whole-file path holds the topic's end
    values there)."""
    out = np.array(q)
    if np.all(valid):
        return out
    if not np.any(valid):
        out[:] = [1.0, 0.0, 0.0, 0.0]
        return out
    k = np.flatnonzero(valid)
    nearest = k[np.minimum(np.searchsorted(k, np.arange(len(q))), len(k) - 1)]
    out[~valid] = out[nearest[~valid]]
    return out


def _tail(part: RunResult, start: int) -> RunResult:
    """Samples ``start:`` of a chunk (views)."""
    n = len(part.recording)
    rec = part.recording.slice(start, n)
    estimates = {
        name: EstimateTrack(
            name=t.name,
            filter=t.filter,
            gyro_source=t.gyro_source,
            quaternion=t.quaternion[start:],
            bias=t.bias[start:],
            kp=t.kp[start:],
            alpha=t.alpha[start:],
            motion_class=t.motion_class[start:],
            flags=t.flags[start:],
        )
        for name, t in part.estimates.items()
    }
    for name, t in part.estimates.items():
        if "euler" in t.__dict__:  # the chunk's cached Euler angles (a cached_property) carried over
            estimates[name].__dict__["euler"] = t.euler[start:]
    return RunResult(recording=rec, estimates=estimates)


def _f(x: float) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None
