"""RLS and random-weighted RLS gyro denoising (paper section 4, eq. (12)-(21)).

Reading of the paper (erratum 4.5): each axis is an adaptive **one-step linear predictor** of order
``M``. The regressor is the last ``M`` measured samples of that axis,
``x(n) = [d(n-1), ..., d(n-M)]^T``; the desired signal is the current measurement ``d(n)``; the
denoised output is the a-priori prediction ``y(n) = w^T(n-1) x(n)`` (eq. (13)). White noise is not
predictable from the past, so the predictor passes the predictable part (the rate signal) and
averages the noise: for a constant plus white noise the weights tend to ``1/M`` each and the output
noise variance drops by ``M`` (RMSE by ``sqrt(M)``). The price is a lag of about ``(M+1)/2`` samples
on a moving signal.

Per sample (for each axis):

- eq. (13) ``y(n) = w^T(n-1) x(n)``;
- eq. (14) ``k(n) = P(n-1) x(n) / (lambda + x^T(n) P(n-1) x(n))``;
- eq. (15) ``e(n) = d(n) - w^T(n-1) x(n)`` (a-priori error);
- eq. (16) ``w(n) = w(n-1) + k(n) e(n)``;
- eq. (17) corrected (the print has ``k(n) w(n) P(n-1)``):
  ``P(n) = (P(n-1) - k(n) x^T(n) P(n-1)) / lambda``, computed as the exactly symmetric
  ``(P - P x (P x)^T / (lambda + x^T P x)) / lambda``.

Wind-up guard: with ``lambda < 1`` and no excitation (a static table with a quantised or very quiet
gyro makes ``x(n)`` nearly constant) ``P`` grows like ``lambda^-n`` in the unexcited directions.
After each update, if ``trace(P) > trace_max``, ``P`` is scaled down to ``trace(P) = trace_max``;
uniform scaling keeps it symmetric positive definite.

Random-weighted RLS (eq. (18)-(21)): the last ``N`` a-priori errors of eq. (15) are kept; at each
sample a weight vector ``v ~ Dirichlet(1, ..., 1)`` is drawn and ``e* = sum_i v_i e_i`` (eq. (21))
replaces ``e(n)`` in eq. (16). ``v`` is drawn as ``E / sum(E)`` with ``E_i ~ Exp(1)`` i.i.d. from the
seeded ``numpy.random.Generator`` (``Generator.standard_exponential``); that *is* the Dirichlet(1,...,1)
distribution (and the construction numpy's own ``Generator.dirichlet`` uses for unit parameters).
One vector per sample is shared by the axes; ``v_j`` weighs the error of ``j`` samples ago; while the
window fills the weights are renormalised over the errors available. Batch runs draw the same numbers
in the same order (in chunks), so ``run`` equals repeated ``update`` bit for bit.

Start-up: ``w(0) = [1/M, ..., 1/M]`` (the predictor starts as a moving average), ``P(0) = p0 I``,
and the regressor is pre-filled with the first sample (the paper's ``x(0)``).

Hostile input (per axis; the axes are independent):

- a NaN/Inf sample is skipped: the output is the prediction ``w^T x`` from the unchanged state
  (0 before the first finite sample of that axis), and ``w``, ``P``, the regressor and the error
  window are not touched -- no NaN poisoning (:attr:`RLSDenoiser.n_skipped` counts them);
- every update is transactional: the new ``w`` and ``P`` are committed only if all their entries
  are finite and ``trace(P) > 0``, and for a badly conditioned step (``x^T P x > 1e8 lambda``, e.g.
  huge inputs) only if ``P`` passes a Cholesky check. A finite sample the update cannot absorb
  re-initialises that axis from it (``w(0)``, ``P(0)``, regressor filled with the sample, output =
  the sample; :attr:`RLSDenoiser.n_resets`), so ``P`` stays finite, symmetric and positive definite.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from filters import _kernels
from filters._checks import positive
from filters.conventions import FloatArray

__all__ = ["RLSDenoiser", "RandomWeightedRLSDenoiser"]

_CHUNK = 16384  # samples per block of pre-drawn random weights (bounds memory in batch runs)


class RLSDenoiser:
    """Per-axis adaptive RLS predictor (eq. (12)-(17)) used as a gyro denoiser.

    Parameters
    ----------
    order : int, default 4
        Predictor order ``M`` (number of past samples in the regressor).
    forgetting : float, default 0.995
        Forgetting factor ``lambda`` of eq. (12), ``0 < lambda <= 1`` (memory ~ 1/(1-lambda) samples).
    p0 : float, default 1e4
        ``P(0) = p0 I``. Should be large against ``1 / signal power`` (gyro rates of 1e-3..1e-1 rad/s).
    trace_max : float, default 1e8
        Wind-up guard: cap on ``trace(P)`` (must be ``>= order * p0``).
    n_axes : int, default 3
        Number of independent channels (columns of the input).
    initial_weights : array_like (M,), optional
        ``w(0)`` for every axis; default ``[1/M] * M``.
    """

    _random_weighted = False

    def __init__(
        self,
        order: int = 4,
        forgetting: float = 0.995,
        *,
        p0: float = 1e4,
        trace_max: float = 1e8,
        n_axes: int = 3,
        initial_weights: ArrayLike | None = None,
    ) -> None:
        if isinstance(order, bool) or not isinstance(order, int | np.integer) or order < 1:
            raise ValueError(f"order must be an integer >= 1, got {order!r}")
        if isinstance(n_axes, bool) or not isinstance(n_axes, int | np.integer) or n_axes < 1:
            raise ValueError(f"n_axes must be an integer >= 1, got {n_axes!r}")
        lam = positive(forgetting, "forgetting")
        if lam > 1.0:
            raise ValueError(f"forgetting must be in (0, 1], got {forgetting!r}")
        self._m = int(order)
        self._n_axes = int(n_axes)
        self._lam = lam
        self._p0 = positive(p0, "p0")
        self._trace_max = positive(trace_max, "trace_max")
        if self._trace_max < self._m * self._p0:
            raise ValueError(f"trace_max ({trace_max}) must be >= order * p0 ({self._m * self._p0})")
        if initial_weights is None:
            self._w0 = np.full(self._m, 1.0 / self._m)
        else:
            self._w0 = np.array(initial_weights, dtype=np.float64).reshape(-1)
            if self._w0.shape != (self._m,) or not np.all(np.isfinite(self._w0)):
                raise ValueError(f"initial_weights must be {self._m} finite values")
        self._window = 1
        self._setup()
        self.reset()

    def _setup(self) -> None:
        na, m = self._n_axes, self._m
        self._w = np.empty((na, m))
        self._p = np.empty((na, m, m))
        self._x = np.empty((na, m))
        self._ewin = np.empty((na, self._window))
        self._counters = np.zeros((na, 3), dtype=np.int64)  # used | skipped | resets, per axis
        self._ylast = np.zeros(na)
        self._out1 = np.empty((1, na))
        self._no_draws = np.empty((1, 0))

    def reset(self) -> None:
        """Back to ``w(0)``, ``P(0)``; the next finite sample re-initialises the regressor."""
        self._w[:] = self._w0
        self._p[:] = self._p0 * np.eye(self._m)
        self._x[:] = 0.0
        self._ewin[:] = 0.0
        self._counters[:] = 0
        self._ylast[:] = 0.0

    # ------------------------------------------------------------------ state
    @property
    def order(self) -> int:
        return self._m

    @property
    def forgetting(self) -> float:
        return self._lam

    @property
    def weights(self) -> FloatArray:
        """``w(n)`` per axis, (n_axes, M) (copy)."""
        return self._w.copy()

    @property
    def covariance(self) -> FloatArray:
        """``P(n)`` per axis, (n_axes, M, M) (copy)."""
        return self._p.copy()

    @property
    def regressor(self) -> FloatArray:
        """Regressor for the *next* sample, ``[d(n), ..., d(n-M+1)]`` per axis, (n_axes, M) (copy)."""
        return self._x.copy()

    @property
    def n_samples(self) -> int:
        """Samples processed since construction or reset."""
        return int(self._counters[0, _kernels.RLS_N_USED] + self._counters[0, _kernels.RLS_N_SKIPPED])

    @property
    def n_skipped(self) -> np.ndarray:
        """Non-finite samples skipped per axis (n_axes,) since construction or reset."""
        return self._counters[:, _kernels.RLS_N_SKIPPED].copy()

    @property
    def n_resets(self) -> np.ndarray:
        """Axis re-initialisations forced by a sample the update could not absorb, per axis (n_axes,)."""
        return self._counters[:, _kernels.RLS_N_RESET].copy()

    # ------------------------------------------------------------------ processing
    def _check_rows(self, data: ArrayLike) -> FloatArray:
        d = np.ascontiguousarray(data, dtype=np.float64)
        if d.ndim != 2 or d.shape[1] != self._n_axes:
            raise ValueError(f"data must have shape (N, {self._n_axes}), got {d.shape}")
        return d

    def update(self, sample: ArrayLike) -> FloatArray:
        """Denoise one sample (n_axes,); returns ``y(n)`` (n_axes,), eq. (13), always finite.

        A NaN/Inf entry is skipped on its axis (output = prediction, state unchanged)."""
        d = np.asarray(sample, dtype=np.float64)
        if d.shape != (self._n_axes,):
            raise ValueError(f"sample must have shape ({self._n_axes},), got {d.shape}")
        _kernels.rls_loop(
            d.reshape(1, -1), self._w, self._p, self._x, self._ewin, self._counters, self._ylast, self._w0,
            self._p0, self._draw_one(), self._lam, self._trace_max, self._random_weighted, self._out1,
        )  # fmt: skip
        return self._out1[0].copy()

    def _draw_one(self) -> np.ndarray:
        return self._no_draws

    def run(self, data: ArrayLike) -> FloatArray:
        """Denoise a batch (N, n_axes) -> (N, n_axes); continues from the current state.

        Identical to calling :meth:`update` on each row (NaN/Inf entries skipped the same way).
        """
        d = self._check_rows(data)
        out = np.empty_like(d)
        n = d.shape[0]
        for s in range(0, n, _CHUNK):  # blocks bound the memory of RW-RLS's pre-drawn weights
            e = min(n, s + _CHUNK)
            _kernels.rls_loop(
                d[s:e], self._w, self._p, self._x, self._ewin, self._counters, self._ylast, self._w0,
                self._p0, self._draw_block(e - s), self._lam, self._trace_max, self._random_weighted,
                out[s:e],
            )  # fmt: skip
        return out

    def _draw_block(self, n: int) -> np.ndarray:
        """Random weights for the next ``n`` samples: none for plain RLS."""
        return np.empty((n, 0))

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(order={self._m}, forgetting={self._lam}, p0={self._p0}, "
            f"trace_max={self._trace_max}, n_axes={self._n_axes})"
        )


class RandomWeightedRLSDenoiser(RLSDenoiser):
    """Random-weighted RLS (eq. (18)-(21)): ``e*`` of the last ``window`` a-priori errors in eq. (16).

    Parameters
    ----------
    order, forgetting, p0, trace_max, n_axes, initial_weights : see :class:`RLSDenoiser`.
    window : int, default 20
        ``N``, the number of a-priori errors in the moving window of eq. (20)-(21).
    seed : int or numpy.random.Generator, default 0
        Source of the Dirichlet weights. With an int the filter owns ``default_rng(seed)`` and
        :meth:`reset` restarts it (a reset filter reproduces its output); a ``Generator`` is used as
        is and is not rewound by :meth:`reset`.
    """

    _random_weighted = True

    def __init__(
        self,
        order: int = 4,
        forgetting: float = 0.995,
        *,
        window: int = 20,
        seed: int | np.random.Generator = 0,
        p0: float = 1e4,
        trace_max: float = 1e8,
        n_axes: int = 3,
        initial_weights: ArrayLike | None = None,
    ) -> None:
        if isinstance(window, bool) or not isinstance(window, int | np.integer) or window < 1:
            raise ValueError(f"window must be an integer >= 1, got {window!r}")
        if isinstance(seed, np.random.Generator):
            self._seed: int | None = None
            self._rng = seed
        elif isinstance(seed, int | np.integer) and not isinstance(seed, bool):
            self._seed = int(seed)
            self._rng = np.random.default_rng(self._seed)
        else:
            raise TypeError(f"seed must be an int or a numpy.random.Generator, got {seed!r}")
        self._nwin = int(window)
        super().__init__(
            order, forgetting, p0=p0, trace_max=trace_max, n_axes=n_axes, initial_weights=initial_weights
        )

    def _setup(self) -> None:
        self._window = self._nwin
        super()._setup()

    def reset(self) -> None:
        super().reset()
        if self._seed is not None:
            self._rng = np.random.default_rng(self._seed)

    @property
    def window(self) -> int:
        return self._nwin

    @property
    def error_window(self) -> FloatArray:
        """The last ``N`` a-priori errors per axis, newest first (n_axes, N); zeros not yet filled."""
        heads = (self._counters[:, _kernels.RLS_N_USED] - 1) % self._nwin
        idx = (heads[:, None] - np.arange(self._nwin)[None, :]) % self._nwin
        return np.take_along_axis(self._ewin, idx, axis=1)

    def _draw_one(self) -> np.ndarray:
        return self._rng.standard_exponential((1, self._nwin))

    def _draw_block(self, n: int) -> np.ndarray:
        return self._rng.standard_exponential((n, self._nwin))

    def __repr__(self) -> str:
        return super().__repr__()[:-1] + f", window={self._nwin}, seed={self._seed})"
