"""The testbench's pytest plugin (entry point ``pytest11``: active wherever the package is installed).

Fixtures:

- ``testbench_recording`` (session scope): ``testbench_recording("swing", seed=3, duration=60,
  imu=None) -> testbench.Recording``; each distinct call is simulated once per test session (the
  physics once per process and configuration, :func:`testbench.simulate`).
- ``assert_scores``: :func:`testbench.testing.assert_scores` (limits on scores; the failure message
  is a table of estimator, metric, limit, value, seed).

The plugin imports nothing heavy until a fixture is used.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest


@pytest.fixture(scope="session")
def testbench_recording() -> Callable[..., Any]:
    """``testbench_recording(experiment, *, seed=None, duration=None, imu=None)``: a simulated
    :class:`testbench.Recording`, cached for the session by its arguments."""
    cache: dict[tuple[str, Any, Any, Any], Any] = {}

    def get(
        experiment: str, *, seed: int | None = None, duration: float | None = None, imu: str | None = None
    ) -> Any:
        import testbench

        key = (str(experiment), seed, duration, imu)
        if key not in cache:
            cache[key] = testbench.simulate(experiment, seed=seed, duration=duration, imu=imu)
        return cache[key]

    return get


@pytest.fixture
def assert_scores() -> Callable[..., None]:
    """:func:`testbench.testing.assert_scores`."""
    from testbench.testing import assert_scores as helper

    return helper
