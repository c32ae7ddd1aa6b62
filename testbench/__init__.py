"""MuJoCo-simulated two-axis turntable testbench for MEMS attitude estimation.

The simulation side: turntable model, motion profiles, IMU error model, runner, MCAP I/O and the
``testbench`` command line. The estimators live in the separate :mod:`filters` package.

The public Python API (:mod:`testbench.api`; loaded on first use, so ``import testbench`` stays
cheap for the command line)::

    testbench.simulate(experiment, *, seed=None, duration=None, imu=None) -> testbench.Recording
    testbench.score(estimate, recording, *, warmup_s=None) -> testbench.Scores
    testbench.run(config_or_path, out=None, *, force=False) -> testbench.RunOutput
    testbench.run_filter(filter_object, recording, **conventions) -> (N, 4) q_b^n, as the bench runs it
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from testbench.core.version import __version__

if TYPE_CHECKING:  # the names for type checkers and IDEs (explicit re-exports)
    from testbench.api import Recording as Recording
    from testbench.api import RunOutput as RunOutput
    from testbench.api import Scores as Scores
    from testbench.api import TestbenchError as TestbenchError
    from testbench.api import Truth as Truth
    from testbench.api import run as run
    from testbench.api import run_filter as run_filter
    from testbench.api import score as score
    from testbench.api import simulate as simulate

#: The public API's names (``testbench.api.__all__``), resolved on first access.
_API = frozenset(
    ("Recording", "RunOutput", "Scores", "TestbenchError", "Truth", "run", "run_filter", "score", "simulate")
)


def __getattr__(name: str) -> Any:
    if name in _API:
        from testbench import api

        return getattr(api, name)
    raise AttributeError(f"module 'testbench' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_API])


__all__ = ["__version__", *sorted(_API)]
