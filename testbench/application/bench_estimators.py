"""``testbench bench`` section ``estimators``: samples/s of every estimator, batch ``run()`` and
per-sample ``update()``, against ``ahrs`` Mahony batch mode (:func:`estimator_benchmarks`; also run
alone by ``benchmarks/bench_filters.py``)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from testbench.application.bench_timing import best_of
from testbench.core.provenance import distribution_version

#: Targets of the estimators (samples/s, or calls/s for ``update``; one core of the reference
#: 2-core machine, issue 3) and the minimum batch speed-up over ahrs Mahony.
TARGETS = {"cf": 5e6, "acf": 5e6, "rls": 2e6, "rwrls": 5e5, "update": 2e5}
AHRS_RATIO_TARGET = 100.0


def filter_data(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, float]:
    """Swing-like gyro / accelerometer data at 20 Hz (20 deg sine on roll, noise, gyro bias)."""
    from filters import conventions as cv

    dt = 0.05
    t = np.arange(n) * dt
    euler = np.zeros((n, 3))
    euler[:, 0] = np.deg2rad(20.0) * np.sin(0.25 * t)
    rng = np.random.default_rng(seed)
    gyro = np.zeros((n, 3))
    gyro[:, 1] = np.deg2rad(5.0) * np.cos(0.25 * t)
    gyro += np.array([2e-3, -3e-3, 1.5e-3]) + 1e-3 * rng.standard_normal((n, 3))
    accel = cv.gravity_specific_force(cv.euler_to_quat(euler)) + 0.02 * rng.standard_normal((n, 3))
    return gyro, accel, dt


def _ahrs_rate(gyro: np.ndarray, accel: np.ndarray, n: int) -> float | None:
    try:
        from ahrs.filters import Mahony
    except ImportError:  # ahrs is a dev/benchmark extra only
        return None
    g, a = gyro[:n].copy(), accel[:n].copy()
    Mahony(gyr=g[:100], acc=a[:100], frequency=20.0)
    return n / best_of(lambda: Mahony(gyr=g, acc=a, frequency=20.0), 1)


def _peer_rows(gyro: np.ndarray, accel: np.ndarray, dt: float, repeats: int) -> list[dict[str, Any]]:
    """Each peer through :func:`testbench.evaluation.peers.peer_speed`, ahrs' objects (one call per
    sample, one run) and the compiled kernels (best of ``repeats`` after a warm-up), same data."""
    from testbench.evaluation.peers import PEERS, PeersUnavailable, peer_speed, run_peer

    try:
        for p in PEERS:  # load the numba kernels / build imufusion before timing
            run_peer(p, gyro[:10], accel[:10], dt)
    except PeersUnavailable:  # the 'peers' extra is optional
        return []
    slow = peer_speed(gyro, accel, dt, repeats=1, implementation="ahrs")
    fast = peer_speed(gyro, accel, dt, repeats=repeats, implementation="compiled")
    rows = []
    for p in PEERS:
        for impl, rate in (("ahrs", slow[p]), ("compiled", fast[p])):
            label = f"{p} {impl}" + ("" if impl == "ahrs" else f" (x{fast[p] / slow[p]:.0f})")
            rows.append(
                {
                    "name": label,
                    "kind": "peer",
                    "samples_per_s": rate,
                    "target": None,
                    "meets_target": None,
                    "ahrs_ratio": None,
                    "ahrs_ratio_target": None,
                    "n_samples": int(gyro.shape[0]),
                    "implementation": impl,
                    "speedup": rate / slow[p],
                }
            )
    return rows


def estimator_benchmarks(
    n_samples: int = 1_000_000, *, repeats: int = 3, update_calls: int = 100_000, ahrs_samples: int = 20_000
) -> list[dict[str, Any]]:
    """Samples/s of every estimator, batch and per sample, against ahrs Mahony batch mode.

    - ``<name> run``: the batch ``run()`` over ``n_samples`` samples, best of ``repeats`` (after one
      short warm-up call that compiles the numba kernels).
    - ``<name> update``: per-sample ``update()`` calls per second from a Python loop
      (``update_calls`` of them).
    - ``ahrs <version> Mahony (batch)``: ``ahrs.filters.Mahony(gyr, acc, frequency=20)`` on the first
      ``ahrs_samples`` samples (it runs ~2e4 samples/s); ``ahrs_ratio`` of a batch row is its rate
      divided by this one. ahrs uses its own gains: the cost per sample does not depend on them.
    - ``<peer> ahrs`` / ``<peer> compiled (xN)`` (kind ``"peer"``): each peer of
      :mod:`testbench.evaluation.peers` on the first ``ahrs_samples`` samples through the whole
      adapter, with ahrs' objects (``implementation="ahrs"``) and with the compiled kernels (the
      default); ``speedup`` (the ``xN``) is compiled / ahrs objects. Omitted without the peers extra.

    Returns
    -------
    list of dict
        Keys ``name``, ``kind`` (``"batch"``, ``"update"`` or ``"reference"``), ``samples_per_s``,
        ``target``, ``meets_target``, ``ahrs_ratio`` (batch only; None without ahrs),
        ``ahrs_ratio_target``, ``n_samples`` (peer rows also ``implementation`` and ``speedup``).
    """
    import filters

    gyro, accel, dt = filter_data(n_samples)
    sigma = 0.02
    makers: dict[str, Callable[[], Any]] = {
        "cf": filters.ComplementaryFilter,
        "acf": lambda: filters.AdaptiveComplementaryFilter(sigma),
        "rls": lambda: filters.RLSDenoiser(order=4),
        "rwrls": lambda: filters.RandomWeightedRLSDenoiser(order=4, window=20, seed=0),
    }
    n_ahrs = min(ahrs_samples, n_samples)
    ahrs_rate = _ahrs_rate(gyro, accel, n_ahrs)
    m = min(update_calls, n_samples)
    g_rows = list(gyro[:m])
    a_rows = list(accel[:m])
    rows: list[dict[str, Any]] = []
    for name, make in makers.items():
        est = make()
        attitude = name in ("cf", "acf")

        def batch(est: Any = est, attitude: bool = attitude) -> None:
            est.reset()
            if attitude:
                est.run(gyro, accel, dt)
            else:
                est.run(gyro)

        if attitude:  # warm-up / compile
            est.run(gyro[:100], accel[:100], dt)
        else:
            est.run(gyro[:100])
        rate = n_samples / best_of(batch, repeats)
        rows.append(
            {
                "name": f"{name} run",
                "kind": "batch",
                "samples_per_s": rate,
                "target": TARGETS[name],
                "meets_target": rate >= TARGETS[name],
                "ahrs_ratio": None if ahrs_rate is None else rate / ahrs_rate,
                "ahrs_ratio_target": AHRS_RATIO_TARGET,
                "n_samples": int(n_samples),
            }
        )

        def per_sample(est: Any = est, attitude: bool = attitude) -> None:
            est.reset()
            upd = est.update
            if attitude:
                for g, a in zip(g_rows, a_rows, strict=True):
                    upd(g, a, dt)
            else:
                for g in g_rows:
                    upd(g)

        rate = m / best_of(per_sample, 1)
        rows.append(
            {
                "name": f"{name} update",
                "kind": "update",
                "samples_per_s": rate,
                "target": TARGETS["update"],
                "meets_target": rate >= TARGETS["update"],
                "ahrs_ratio": None,
                "ahrs_ratio_target": None,
                "n_samples": int(m),
            }
        )
    if ahrs_rate is not None:
        rows.append(
            {
                "name": f"ahrs {distribution_version('ahrs')} Mahony (batch)",
                "kind": "reference",
                "samples_per_s": ahrs_rate,
                "target": None,
                "meets_target": None,
                "ahrs_ratio": 1.0,
                "ahrs_ratio_target": None,
                "n_samples": int(n_ahrs),
            }
        )
    rows += _peer_rows(gyro[:n_ahrs], accel[:n_ahrs], dt, repeats)
    return rows


def format_estimator_table(rows: list[dict[str, Any]]) -> str:
    """Plain-text table of :func:`estimator_benchmarks` rows (``!`` marks a ratio below target)."""
    head = f"{'estimator':<28}{'samples/s':>14}{'target':>12}{'ok':>5}{'x ahrs':>10}{'n':>11}"
    lines = [head, "-" * len(head)]
    for r in rows:
        tgt = "" if r["target"] is None else f"{r['target']:.3g}"
        ok = "" if r["meets_target"] is None else ("yes" if r["meets_target"] else "NO")
        ratio = "" if r["ahrs_ratio"] is None else f"{r['ahrs_ratio']:.0f}"
        if (
            r["ahrs_ratio_target"]
            and r["ahrs_ratio"] is not None
            and r["ahrs_ratio"] < r["ahrs_ratio_target"]
        ):
            ratio += "!"
        lines.append(
            f"{r['name']:<28}{r['samples_per_s']:>14.4g}{tgt:>12}{ok:>5}{ratio:>10}{r['n_samples']:>11}"
        )
    return "\n".join(lines)
