"""Named mutants that the suite must kill (issue 28): a weakened test fails CI's slow tier.

Each mutant is the real source with one textual change (asserted to apply exactly once), written
into a copy of the checkout (``filters/``, ``testbench/``, ``tests/``, ``models/``,
``experiments/``, ``pyproject.toml``), and the tests that should kill it are run there by pytest in
a fresh process with an empty numba cache of its own -- so a mutant inside a numba kernel is
compiled (not run as Python), and no cached kernel of the unmutated source can stand in for it.
The unmutated copy passes the same tests (checked first), so what fails is the mutation. pytest's
``pythonpath = ["."]`` puts the copy's packages ahead of the editable install.

The first five are the ones issue 28 found surviving or narrowly caught; the RW-RLS sign was caught
only by the readings study, not by the RLS module's own tests. ``make mutate`` (mutation/run.py)
is the broad, sampled check; these are the fixed few that run on every CI.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
COPIED = ("filters", "testbench", "tests", "models", "experiments")


@dataclass(frozen=True)
class Mutant:
    """One textual change to one file and the tests (pytest node ids) that must kill it."""

    path: str
    old: str
    new: str
    tests: tuple[str, ...]


COMPLEMENTARY = "tests/test_filters_complementary.py::"
MUTANTS = {
    # the ACF's rule 2/3 boundary: class 2 (accelerometer rejected, integral frozen) at alpha == h
    "acf_class_boundary": Mutant(
        "filters/_kernels.py",
        "    if alpha <= h:\n",
        "    if alpha < h:\n",
        (COMPLEMENTARY + "test_acf_class_at_alpha_exactly_h_is_low_with_the_integral_acting",),
    ),
    # the truth's motion classes from the measured accelerometer, not the true specific force
    "truth_classes_from_accel": Mutant(
        "testbench/evaluation/class_scores.py",
        "alpha = truth_alpha(run.recording.specific_force, run_gravity(run))",
        "alpha = truth_alpha(run.recording.accel, run_gravity(run))",
        (
            "tests/test_class_scores.py::test_truth_classes_come_from_the_true_specific_force_not_the_accelerometer",
        ),
    ),
    # the bank's filters built with the standard gravity, not the config's
    "filters_standard_gravity": Mutant(
        "testbench/evaluation/estimators.py",
        "name: spec.build(gravity) for name, spec in estimation.estimators.items()",
        "name: spec.build(STANDARD_GRAVITY) for name, spec in estimation.estimators.items()",
        ("tests/test_estimators.py::test_the_bank_builds_every_filter_with_the_configs_gravity",),
    ),
    # the PI filter's bias integral (and its share of the correction) without dt
    "bias_integral_without_dt": Mutant(
        "filters/_kernels.py",
        "        kidt = ki * dt\n",
        "        kidt = ki\n",
        (COMPLEMENTARY + "test_one_correction_step_is_eq_8_9_with_dt",),
    ),
    # the EKF's gyro process noise scaled by dt^2 instead of dt
    "ekf_process_noise_dt2": Mutant(
        "filters/ekf.py",
        "cov[j, j] += sg * sg * dt\n",
        "cov[j, j] += sg * sg * dt * dt\n",
        ("tests/test_filters_ekf.py::test_prediction_adds_the_process_noise_of_continuous_densities",),
    ),
    # RW-RLS's bias correction subtracted: y - e* instead of y + e*
    "rwrls_bias_correction_sign": Mutant(
        "filters/_rls_kernels.py",
        "out += e_star",
        "out -= e_star",
        ("tests/test_filters_rls.py::test_rwrls_bias_correction_adds_the_windowed_error",),
    ),
}


@pytest.fixture(scope="module")
def tree(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A copy of the checkout's sources and tests (no caches, no node modules)."""
    dst = tmp_path_factory.mktemp("checkout")
    ignore = shutil.ignore_patterns("__pycache__", "node_modules", "*.pyc", ".hypothesis")
    for name in COPIED:
        shutil.copytree(ROOT / name, dst / name, ignore=ignore)
    shutil.copy2(ROOT / "pyproject.toml", dst / "pyproject.toml")
    return dst


def run_tests(tree: Path, tests: tuple[str, ...], cache: Path) -> subprocess.CompletedProcess[str]:
    """pytest on ``tests`` in ``tree``, a fresh process with its own (empty) numba cache."""
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_DISABLE_JIT", "PYTHONPATH")}
    env.update(NUMBA_CACHE_DIR=str(cache), MPLBACKEND="Agg", PYTHONDONTWRITEBYTECODE="1")
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-o", "addopts=", *tests]
    return subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, timeout=900)


@pytest.mark.slow
def test_the_unmutated_copy_passes_every_killing_test(tree: Path, tmp_path: Path) -> None:
    tests = tuple(t for m in MUTANTS.values() for t in m.tests)
    res = run_tests(tree, tests, tmp_path / "numba")
    assert res.returncode == 0, res.stdout[-4000:]
    assert f"{len(tests) + 3} passed" in res.stdout  # three of them are parametrized twice


@pytest.mark.slow
@pytest.mark.parametrize("name", list(MUTANTS))
def test_named_mutant_is_killed(tree: Path, tmp_path: Path, name: str) -> None:
    mutant = MUTANTS[name]
    path = tree / mutant.path
    original = path.read_text()
    assert original.count(mutant.old) == 1, f"mutation site of {name} not unique in {mutant.path}"
    path.write_text(original.replace(mutant.old, mutant.new))
    try:
        res = run_tests(tree, mutant.tests, tmp_path / "numba")
    finally:
        path.write_text(original)
    # killed by a failing assertion, not by a collection or import error
    assert res.returncode == 1, (name, res.returncode, res.stdout[-4000:])
    assert " failed" in res.stdout and "error" not in res.stdout.splitlines()[-1], res.stdout[-4000:]
