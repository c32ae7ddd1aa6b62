"""White noise through the part's digital low-pass, drawn exactly at the instants that are read.

The IMU model (:mod:`testbench.simulation.imu_model`, design.md section 5) adds white noise
``w_j ~ N(0, sigma^2)`` at the part's internal rate ``f_int`` and runs it through the anti-alias
Butterworth before the output instants (every ``r = f_int / f_out``-th grid sample, 50 for the
paper's 1 kHz chain at 20 Hz) read it. The filter is linear, so the output is the filtered truth
plus the filtered noise, and only the noise part is random. Drawing ``r`` noise samples per output
sample and filtering them all is exact but costs ``r`` times more than needed; this module draws
the filtered noise *at the read instants only*, from its exact joint law:

State space of the filter (:func:`sos_state_space`, the transposed direct form II that
``scipy.signal.sosfilt`` runs, sections in series)::

    e_n = C s_{n-1} + D w_n          (filter output at grid sample n)
    s_n = A s_{n-1} + B w_n          (filter state after sample n)

Between two read instants ``g' < g = g' + d`` (:func:`gap_transition`)::

    [s_g; e_g] = [A^d; C A^{d-1}] s_{g'} + M_d w_{g'+1 .. g}

with ``M_d``'s column ``j`` (``j = 1 .. d``) ``[A^{d-j} B; C A^{d-1-j} B]`` (``D`` in the output row of
the last column). The innovation ``M_d w`` is Gaussian with covariance ``M_d M_d^T``; drawing it as
``L_d z`` (``L_d L_d^T = M_d M_d^T``, ``z`` standard normal of dimension ``n_s + 1``) gives the
filtered noise at the read instants with exactly the law of the sample-by-sample simulation --
every autocorrelation, cross-moment with the filter state and the stationary variance -- at a
cost independent of ``r``. The first instant is drawn from the stationary law (the part has been
running: :func:`stationary_start`, the sum over the impulse response). A gap of 0 (a latency that
reads the first grid sample several times) repeats the last value. Tests check ``M_d`` against
``sosfilt`` on the same white noise (bit-level agreement of the linear maps) and the sampler's
moments against the theory.

The recursion runs in a compiled kernel (:func:`_chain_kernel`), tested against a plain-numpy loop
(tests/test_chain_noise.py).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from testbench.simulation.butterworth import sos_poles

FloatArray = NDArray[np.float64]


def sos_state_space(sos: FloatArray | None) -> tuple[FloatArray, FloatArray, FloatArray, float]:
    """``(A, B, C, D)`` of ``sosfilt``'s cascade of transposed-direct-form-II sections.

    The state is ``sosfilt``'s ``zi`` flattened section by section (``[z_0^1, z_1^1, z_0^2, ...]``).
    Per section ``y = b0 x + z0``, ``z0' = (b1 - a1 b0) x - a1 z0 + z1``, ``z1' = (b2 - a2 b0) x - a2 z0``;
    sections in series: ``A = [[A1, 0], [B2 C1, A2]]``, ``B = [B1; B2 D1]``, ``C = [D2 C1, C2]``,
    ``D = D2 D1``. ``sos`` None (no filter): an empty state and ``D = 1``.
    """
    a = np.zeros((0, 0))
    b = np.zeros(0)
    c = np.zeros(0)
    d = 1.0
    if sos is None:
        return a, b, c, d
    for b0, b1, b2, a0, a1, a2 in np.asarray(sos, dtype=np.float64):
        b0, b1, b2, a1, a2 = b0 / a0, b1 / a0, b2 / a0, a1 / a0, a2 / a0
        a_s = np.array([[-a1, 1.0], [-a2, 0.0]])
        b_s = np.array([b1 - a1 * b0, b2 - a2 * b0])
        c_s = np.array([1.0, 0.0])
        n = a.shape[0]
        a_new = np.zeros((n + 2, n + 2))
        a_new[:n, :n] = a
        a_new[n:, :n] = np.outer(b_s, c)
        a_new[n:, n:] = a_s
        a = a_new
        b = np.concatenate([b, b_s * d])
        c = np.concatenate([b0 * c, c_s])
        d = b0 * d
    return a, b, c, float(d)


def gap_map(ss: tuple[FloatArray, FloatArray, FloatArray, float], gap: int) -> tuple[FloatArray, FloatArray]:
    """``(F_d, M_d)`` of a gap ``d >= 1``: ``[s_g; e_g] = F_d s_{g'} + M_d w_{g'+1 .. g}``.

    ``F_d = [A^d; C A^{d-1}]`` (``(n_s + 1, n_s)``); ``M_d`` (``(n_s + 1, d)``) has the column
    ``[X_{d-j}; h_{d-j}]`` for the noise sample ``g' + j`` (:func:`response_terms`).
    """
    a, _, c, _ = ss
    ns = a.shape[0]
    if gap < 1:
        raise ValueError(f"gap must be >= 1, got {gap}")
    m = response_terms(ss, gap)[::-1].T.copy()
    if not ns:
        return np.zeros((1, 0)), m
    a_dm1 = np.linalg.matrix_power(a, gap - 1)
    return np.vstack([a_dm1 @ a, (c @ a_dm1)[None, :]]), m


def psd_factor(q: FloatArray) -> FloatArray:
    """``L`` with ``L L^T = q`` (Cholesky; a symmetric square root where ``q`` is singular)."""
    q = 0.5 * (q + q.T)
    try:
        return np.linalg.cholesky(q)
    except np.linalg.LinAlgError:
        w, v = np.linalg.eigh(q)
        return v * np.sqrt(np.clip(w, 0.0, None))


#: Length of an impulse response (and of the stationary start of the chain's filter state): until
#: the slowest pole has decayed to this fraction of its initial amplitude.
CHAIN_DECAY = 1e-12


def decay_length(sos: FloatArray) -> int:
    """Samples until the slowest pole of ``sos`` has decayed to :data:`CHAIN_DECAY`."""
    r = float(np.max(np.abs(sos_poles(sos))))
    return int(math.ceil(math.log(CHAIN_DECAY) / math.log(r))) + 2 * sos.shape[0]


def response_terms(ss: tuple[FloatArray, FloatArray, FloatArray, float], n: int) -> FloatArray:
    """``[X_i; h_i]`` for ``i = 0 .. n-1`` (``(n, n_s + 1)``): state ``X_i = A^i B`` and output
    ``h_0 = D``, ``h_i = C A^{i-1} B`` responses to a unit impulse, by iteration (as ``sosfilt`` runs).

    ``s_g = sum_i X_i w_{g-i}`` and ``e_g = sum_i h_i w_{g-i}``, so every covariance the sampler
    needs is a sum of outer products of these rows: no Lyapunov solve, whose Kronecker system is
    ill-conditioned for high orders at low bandwidths.
    """
    a, b, c, d = ss
    ns = a.shape[0]
    out = np.empty((n, ns + 1))
    x = b.copy()
    prev = None
    for i in range(n):
        out[i, :ns] = x
        out[i, ns] = d if prev is None else float(c @ prev)
        prev = x
        x = a @ x
    return out


def stationary_start(sos: FloatArray | None) -> FloatArray:
    """Factor of the stationary joint covariance of ``[s_g; e_g]`` (unit-variance input noise):
    ``sum_i [X_i; h_i][X_i; h_i]^T`` over the impulse response's length (:func:`decay_length`)
    of the filter ``sos`` (None: white, ``[[1]]``)."""
    if sos is None:
        return np.ones((1, 1))
    r = response_terms(sos_state_space(sos), decay_length(sos))
    return psd_factor(r.T @ r)


@njit(cache=True)
def _chain_kernel(
    kind: NDArray[np.int64],
    f_stack: FloatArray,
    l_stack: FloatArray,
    l0: FloatArray,
    z: FloatArray,
    state: FloatArray,
    last: FloatArray,
    started: bool,
) -> FloatArray:  # pragma: no cover - compiled; tested against a numpy loop
    n = kind.shape[0]
    ns = state.shape[0]
    out = np.empty((n, 3))
    v = np.empty(ns + 1)
    for k in range(n):
        t = kind[k]
        for ax in range(3):
            if t == -1:  # gap 0: the same grid sample again
                out[k, ax] = last[ax]
                continue
            if t == -2 or not started:  # stationary start
                for i in range(ns + 1):
                    acc = 0.0
                    for j in range(ns + 1):
                        acc += l0[i, j] * z[k, ax, j]
                    v[i] = acc
                for i in range(ns):
                    state[i, ax] = v[i]
                e = v[ns]
            else:
                for i in range(ns + 1):
                    acc = 0.0
                    for j in range(ns + 1):
                        acc += l_stack[t, i, j] * z[k, ax, j]
                    for j in range(ns):
                        acc += f_stack[t, i, j] * state[j, ax]
                    v[i] = acc
                for i in range(ns):
                    state[i, ax] = v[i]
                e = v[ns]
            out[k, ax] = e
            last[ax] = e
        if t != -1:
            started = True
    return out


class _Factors:
    """The matrices of one filter (state space, stationary start, per-gap transitions), computed once."""

    def __init__(self, sos: FloatArray | None) -> None:
        self.ss = sos_state_space(sos)
        self.l0 = stationary_start(sos)
        self._gaps: dict[int, tuple[FloatArray, FloatArray]] = {}

    def gap(self, gap: int) -> tuple[FloatArray, FloatArray]:
        if gap not in self._gaps:
            f, m = gap_map(self.ss, gap)
            self._gaps[gap] = (f, psd_factor(m @ m.T))
        return self._gaps[gap]


#: Filters seen in this process (a handful: one per distinct part chain).
_FACTORS: dict[bytes | None, _Factors] = {}


class ChainNoise:
    """The unit-variance filtered noise of one triad at its read instants, carried across chunks.

    Parameters
    ----------
    sos : (n_sections, 6) array or None
        The part's low-pass at the grid rate (None: white at the grid rate).
    rng : numpy.random.Generator
        The stream of the draws: ``n_s + 1`` standard normals per read instant and axis, in order
        (read instant, axis, component), whatever the chunking.

    Notes
    -----
    :meth:`sample` on consecutive chunks of read indices equals one call on their concatenation,
    bit for bit. Multiply by the per-axis sigma for the noise itself.
    """

    def __init__(self, sos: FloatArray | None, rng: np.random.Generator) -> None:
        key = None if sos is None else np.asarray(sos, dtype=np.float64).tobytes()
        if key not in _FACTORS:  # the same filter, the same matrices
            _FACTORS[key] = _Factors(sos)
        self._factors = _FACTORS[key]
        self.ss = self._factors.ss
        self.ns = self.ss[0].shape[0]
        self.rng = rng
        self.l0 = self._factors.l0
        self._gaps: dict[int, int] = {}
        self._f: list[FloatArray] = []
        self._l: list[FloatArray] = []
        self.state = np.zeros((self.ns, 3))
        self.last = np.zeros(3)
        self.last_index: int | None = None

    def _gap_slot(self, gap: int) -> int:
        slot = self._gaps.get(gap)
        if slot is None:
            f, lf = self._factors.gap(gap)
            self._f.append(f)
            self._l.append(lf)
            slot = self._gaps[gap] = len(self._f) - 1
        return slot

    def kinds(self, index: NDArray[np.int64]) -> NDArray[np.int64]:
        """Per read instant: ``-2`` the stationary start, ``-1`` a repeat (gap 0), else a gap slot."""
        idx = np.asarray(index, dtype=np.int64)
        prev = np.concatenate([[idx[0] - 1 if self.last_index is None else self.last_index], idx[:-1]])
        gaps = idx - prev
        if idx.size and (gaps < 0).any():
            raise ValueError("read indices must not decrease")
        kinds = np.empty(idx.size, dtype=np.int64)
        for gap in np.unique(gaps):
            kinds[gaps == gap] = -1 if gap == 0 else self._gap_slot(int(gap))
        if self.last_index is None and idx.size:
            kinds[0] = -2
        return kinds

    def sample(self, index: NDArray[np.int64]) -> FloatArray:
        """Unit-variance filtered noise ``(n, 3)`` at the (non-decreasing) grid indices ``index``."""
        idx = np.asarray(index, dtype=np.int64)
        if idx.size == 0:
            return np.zeros((0, 3))
        kinds = self.kinds(idx)
        z = self.rng.standard_normal((idx.size, 3, self.ns + 1))
        f_stack = np.array(self._f) if self._f else np.zeros((1, self.ns + 1, self.ns))
        l_stack = np.array(self._l) if self._l else np.zeros((1, self.ns + 1, self.ns + 1))
        out = _chain_kernel(
            kinds, f_stack, l_stack, self.l0, z, self.state, self.last, self.last_index is not None
        )
        self.last_index = int(idx[-1])
        return out


__all__ = [
    "CHAIN_DECAY",
    "ChainNoise",
    "decay_length",
    "gap_map",
    "psd_factor",
    "response_terms",
    "sos_state_space",
    "stationary_start",
]
