"""Shared helpers of the ``testbench bench`` sections (:mod:`testbench.application.bench`): timing,
progress messages and the experiment every section measures."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

#: Called with a short message as each measurement starts.
Progress = Callable[[str], None]


def best_of(fn: Callable[[], Any], repeats: int) -> float:
    """Shortest wall time (s) of ``repeats`` calls of ``fn``."""
    best = np.inf
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return float(best)


def per_second(n: float, seconds: float) -> float:
    """``n / seconds`` (infinite for a zero time)."""
    return float(n) / seconds if seconds > 0 else float("inf")


def report_progress(progress: Progress | None, message: str) -> None:
    """Pass ``message`` to ``progress`` if there is one."""
    if progress is not None:
        progress(message)


def static_config_path() -> Path:
    """The shipped static experiment (``experiments/static.toml``, 1 kHz physics) the sections measure."""
    from testbench.core.paths import experiments_dir

    return experiments_dir() / "static.toml"


#: Integer additions of :func:`machine_probe` (about 0.14 s on this project's 2-core reference VM at
#: full speed, 0.21-0.25 s when it is throttled).
PROBE_ADDITIONS = 5_000_000


def machine_probe() -> float:
    """Wall time (s) of a fixed pure-Python loop of :data:`PROBE_ADDITIONS` integer additions.

    A shared or throttled VM's speed drifts by tens of percent within minutes. The sweep and
    reproduce sections read this probe after each timed repeat, so every figure is printed with the
    machine speed it was taken at; a figure is compared with another only beside its probe.
    """
    t0 = time.perf_counter()
    x = 0
    for i in range(PROBE_ADDITIONS):
        x += i
    return time.perf_counter() - t0


#: The clock of :func:`interleaved` (a name of its own so a test can replace it alone).
_clock = time.perf_counter


def interleaved(fns: dict[str, Callable[[], Any]], repeats: int) -> dict[str, dict[str, Any]]:
    """Time each of ``fns`` ``repeats`` times, interleaved (a, b, a, b, ...), probing the machine
    after each call.

    Interleaving puts every path's repeats in the same stretches of a drifting machine; the best
    (shortest) repeat of each path is its figure, as ``timeit`` advises (a slower repeat measures the
    machine, not the code).

    Returns
    -------
    dict
        Per name: ``walls_s`` and ``probes_s`` (each repeat's wall time and the probe right after it),
        ``best_s`` (the shortest wall), ``best_probe_s`` (the probe after it) and ``result`` (what the
        fastest call returned).
    """
    out: dict[str, dict[str, Any]] = {n: {"walls_s": [], "probes_s": []} for n in fns}
    for _ in range(max(1, repeats)):
        for name, fn in fns.items():
            t0 = _clock()
            got = fn()
            wall = _clock() - t0
            rec = out[name]
            rec["walls_s"].append(wall)
            rec["probes_s"].append(machine_probe())
            if wall <= min(rec["walls_s"]):
                rec["result"], rec["best_s"], rec["best_probe_s"] = got, wall, rec["probes_s"][-1]
    return out
