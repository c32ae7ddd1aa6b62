"""Resource bounds of one run, checked before any work starts (docs/reliability.md).

:func:`estimate` turns a validated :class:`~testbench.application.config.ExperimentConfig` into the
planned work -- physics steps, output samples -- and an estimate of its wall time, memory and disk
from the rates measured in the README's Performance section (2-core VM, rounded down: a faster
machine is quicker). :func:`check_budget` refuses (:class:`ConfigError`, exit 2, naming the key)

- a run estimated above :data:`LIMITS` (time, memory, RW-RLS window, RLS order) unless
  ``allow_large`` (``--allow-large``) accepts it on purpose;
- a run whose files would not fit in the free space of the output's file system (always: it would
  fail anyway, after the work).

The hard limits that no flag lifts (a run that cannot be represented) are in the config itself
(``MAX_PHYSICS_STEPS``, ``MAX_GRAVITY``).
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from testbench.core.errors import ConfigError

if TYPE_CHECKING:
    from testbench.application.config import ExperimentConfig

#: Limits above which a run is refused without ``--allow-large``.
LIMITS = {
    "time_s": 3600.0,  # estimated wall time of one run
    "memory_bytes": 4 << 30,  # estimated peak memory held by the run (beyond the interpreter)
    "window": 10_000,  # RW-RLS window (the denoiser keeps window x 3 axes of history)
    "order": 64,  # RLS predictor order (an order x order covariance per axis)
}

#: Measured rates (README Performance, rounded down).
PHYSICS_STEPS_PER_S = 150_000.0
OUTPUT_SAMPLES_PER_S_MCAP = 3_000.0  # writing a run's channels (about 30 messages per sample)
SAMPLES_PER_S_FILTERS = 50_000.0  # every chain of the default config together
BYTES_PER_SAMPLE_SIMULATE = 260  # MCAP bytes per sample, simulation only
BYTES_PER_SAMPLE_RUN = 1500  # MCAP bytes per sample with denoisers and estimates
BYTES_PER_SAMPLE_MEMORY = 700  # output-rate arrays kept for the report
BYTES_PER_WINDOW = 24  # RW-RLS memory per window entry (3 axes; 1e9 tried 22 GiB)


@dataclass(frozen=True)
class Estimate:
    """Planned work of one run and what it is expected to cost."""

    physics_steps: int
    samples: int
    time_s: float
    memory_bytes: int
    disk_bytes: int

    def describe(self) -> str:
        return (
            f"{self.physics_steps:.3g} physics steps, {self.samples:.3g} samples: about "
            f"{_duration(self.time_s)}, {_size(self.memory_bytes)} memory, {_size(self.disk_bytes)} disk"
        )


def _size(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if n < 1024 or unit == "TiB":
            return f"{n:.3g} {unit}"
        n /= 1024
    raise AssertionError


def _duration(s: float) -> str:
    if s < 120:
        return f"{s:.3g} s"
    if s < 7200:
        return f"{s / 60:.3g} min"
    if s < 172_800:
        return f"{s / 3600:.3g} h"
    return f"{s / 86400:.3g} days"


def estimate(config: ExperimentConfig, *, estimated: bool = True, in_memory: bool = True) -> Estimate:
    """The planned work of ``config`` (``estimated``: with its chains; ``in_memory``: kept for a report)."""
    steps = config.duration_s * config.physics_rate_hz
    samples = config.n_output
    time_s = steps / PHYSICS_STEPS_PER_S
    memory = 0.0
    if estimated:
        time_s += samples / SAMPLES_PER_S_FILTERS + samples / OUTPUT_SAMPLES_PER_S_MCAP
        windows = [d.window for d in config.estimation.denoisers.values() if d.kind == "rwrls"]
        memory += sum(windows) * BYTES_PER_WINDOW
    else:
        time_s += samples / (10 * OUTPUT_SAMPLES_PER_S_MCAP)
    if in_memory:
        memory += samples * BYTES_PER_SAMPLE_MEMORY
    disk = samples * (BYTES_PER_SAMPLE_RUN if estimated else BYTES_PER_SAMPLE_SIMULATE)
    return Estimate(int(steps), int(samples), float(time_s), int(memory), int(disk))


def free_bytes(path: Path) -> int | None:
    """Free space of the file system ``path`` (or its nearest existing parent) is on; None if unknown."""
    p = Path(os.path.abspath(path))
    while not p.exists() and p != p.parent:
        p = p.parent
    try:
        return shutil.disk_usage(p).free
    except OSError:
        return None


def check_budget(
    config: ExperimentConfig,
    out: Path | None,
    *,
    allow_large: bool = False,
    estimated: bool = True,
    in_memory: bool = True,
) -> Estimate:
    """Refuse a run above :data:`LIMITS` (unless ``allow_large``) or beyond the free disk at ``out``.

    Raises
    ------
    ConfigError
        Naming the key that drives the cost (``experiment.duration_s``, ``denoisers.<n>.window``, ...),
        the estimate and the limit, and how to accept it (``--allow-large``).
    """
    hint = "; pass --allow-large to run it anyway"
    if estimated and not allow_large:
        for name, spec in config.estimation.denoisers.items():
            if spec.kind == "rwrls" and spec.window > LIMITS["window"]:
                raise ConfigError(
                    f"denoisers.{name}.window", f"{spec.window} is above the limit {LIMITS['window']}{hint}"
                )
            if spec.order > LIMITS["order"]:
                raise ConfigError(
                    f"denoisers.{name}.order", f"{spec.order} is above the limit {LIMITS['order']}{hint}"
                )
    plan = estimate(config, estimated=estimated, in_memory=in_memory)
    key = "experiment.duration_s"
    if not allow_large and plan.time_s > LIMITS["time_s"]:
        raise ConfigError(
            key,
            f"planned work too large ({plan.describe()}; the limit is {_duration(LIMITS['time_s'])} "
            f"of estimated wall time at simulation.physics_rate_hz = {config.physics_rate_hz:g}){hint}",
        )
    if not allow_large and plan.memory_bytes > LIMITS["memory_bytes"]:
        raise ConfigError(
            key, f"planned work too large ({plan.describe()}; the memory limit is "
            f"{_size(LIMITS['memory_bytes'])}){hint}",
        )  # fmt: skip
    if out is not None:
        free = free_bytes(out)
        if free is not None and plan.disk_bytes > free:
            raise ConfigError(
                key, f"planned output ({_size(plan.disk_bytes)}) does not fit in the free space at {out} "
                f"({_size(free)})",
            )  # fmt: skip
    return plan
