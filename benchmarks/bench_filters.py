"""Throughput of the ``filters`` estimators, with ahrs 0.4.0 ``Mahony`` batch mode as the yardstick.

Run::

    taskset -c 1 .venv/bin/python benchmarks/bench_filters.py [n_samples]

(``taskset`` pins one core; the targets are for one core.) :func:`run_benchmarks` returns one dict
per measurement; ``testbench bench`` can print them.

What is measured
----------------
- ``<name> run``: the public batch call (``run(gyro, accel, dt)`` / ``run(gyro)``) on ``n_samples``
  samples of a 20 Hz swing with realistic noise: input validation, output allocation and the compiled
  loop. Euler angles of the result are lazy and not included. Best of ``repeats`` after a warm-up
  (numba compiles once per machine; ``cache=True`` keeps the machine code in ``__pycache__``).
- ``<name> update``: per-sample ``update()`` calls per second from a Python loop.
- ``ahrs Mahony``: ``ahrs.filters.Mahony(gyr, acc, frequency=20)`` batch mode on a prefix of the same
  data (it runs ~2e4 samples/s, so ``ahrs_samples`` of them are enough); ``ahrs_ratio`` is each
  batch figure divided by it.

The ahrs run uses its own defaults (``k_P = 1``, ``k_I = 0.3``): the cost per sample does not depend
on the gains.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

import filters
from filters import conventions as cv

#: Targets (samples/s or calls/s on one core of the reference 2-core machine), issue 3.
TARGETS = {"cf": 5e6, "acf": 5e6, "rls": 2e6, "rwrls": 5e5, "update": 2e5}
AHRS_RATIO_TARGET = 100.0


def _data(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, float]:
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


def _best(fn: Callable[[], Any], repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _ahrs_rate(gyro: np.ndarray, accel: np.ndarray, n: int) -> float | None:
    try:
        from ahrs.filters import Mahony
    except ImportError:  # ahrs is a dev/benchmark extra only
        return None
    g, a = gyro[:n].copy(), accel[:n].copy()
    Mahony(gyr=g[:100], acc=a[:100], frequency=20.0)
    return n / _best(lambda: Mahony(gyr=g, acc=a, frequency=20.0), 1)


def run_benchmarks(
    n_samples: int = 1_000_000, *, repeats: int = 3, update_calls: int = 100_000, ahrs_samples: int = 20_000
) -> list[dict]:
    """Measure every estimator; returns a list of dicts.

    Keys: ``name``, ``kind`` (``"batch"`` or ``"update"``), ``samples_per_s``, ``target``,
    ``meets_target``, ``ahrs_ratio`` (batch only; None without ahrs), ``ahrs_ratio_target``,
    ``n_samples``.
    """
    gyro, accel, dt = _data(n_samples)
    sigma = 0.02
    makers: dict[str, Callable[[], Any]] = {
        "cf": filters.ComplementaryFilter,
        "acf": lambda: filters.AdaptiveComplementaryFilter(sigma),
        "rls": lambda: filters.RLSDenoiser(order=4),
        "rwrls": lambda: filters.RandomWeightedRLSDenoiser(order=4, window=20, seed=0),
    }
    ahrs_rate = _ahrs_rate(gyro, accel, min(ahrs_samples, n_samples))
    m = min(update_calls, n_samples)
    g_rows = list(gyro[:m])
    a_rows = list(accel[:m])
    rows: list[dict] = []
    for name, make in makers.items():
        est = make()
        attitude = name in ("cf", "acf")

        def batch(est: Any = est, attitude: bool = attitude) -> None:
            est.reset()
            if attitude:
                est.run(gyro, accel, dt)
            else:
                est.run(gyro)

        est.run(gyro[:100], accel[:100], dt) if attitude else est.run(gyro[:100])  # warm-up / compile
        rate = n_samples / _best(batch, repeats)
        rows.append(
            {
                "name": f"{name} run",
                "kind": "batch",
                "samples_per_s": rate,
                "target": TARGETS[name],
                "meets_target": rate >= TARGETS[name],
                "ahrs_ratio": None if ahrs_rate is None else rate / ahrs_rate,
                "ahrs_ratio_target": AHRS_RATIO_TARGET,
                "n_samples": n_samples,
            }
        )

        def per_sample(est: Any = est, attitude: bool = attitude) -> None:
            est.reset()
            if attitude:
                upd = est.update
                for g, a in zip(g_rows, a_rows, strict=True):
                    upd(g, a, dt)
            else:
                upd = est.update
                for g in g_rows:
                    upd(g)

        rate = m / _best(per_sample, 1)
        rows.append(
            {
                "name": f"{name} update",
                "kind": "update",
                "samples_per_s": rate,
                "target": TARGETS["update"],
                "meets_target": rate >= TARGETS["update"],
                "ahrs_ratio": None,
                "ahrs_ratio_target": None,
                "n_samples": m,
            }
        )
    if ahrs_rate is not None:
        rows.append(
            {
                "name": "ahrs 0.4.0 Mahony (batch)",
                "kind": "reference",
                "samples_per_s": ahrs_rate,
                "target": None,
                "meets_target": None,
                "ahrs_ratio": 1.0,
                "ahrs_ratio_target": None,
                "n_samples": min(ahrs_samples, n_samples),
            }
        )
    return rows


def format_table(rows: list[dict]) -> str:
    """Plain-text table of :func:`run_benchmarks` rows."""
    head = f"{'estimator':<28}{'samples/s':>14}{'target':>12}{'ok':>5}{'x ahrs':>10}{'n':>11}"
    lines = [head, "-" * len(head)]
    for r in rows:
        tgt = "" if r["target"] is None else f"{r['target']:.3g}"
        ok = "" if r["meets_target"] is None else ("yes" if r["meets_target"] else "NO")
        ratio = "" if r["ahrs_ratio"] is None else f"{r['ahrs_ratio']:.0f}"
        low = r["ahrs_ratio_target"] and r["ahrs_ratio"] is not None
        if low and r["ahrs_ratio"] < r["ahrs_ratio_target"]:
            ratio += "!"
        lines.append(
            f"{r['name']:<28}{r['samples_per_s']:>14.4g}{tgt:>12}{ok:>5}{ratio:>10}{r['n_samples']:>11}"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    n = int(float(args[0])) if args else 1_000_000
    print(format_table(run_benchmarks(n)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
