"""A user's filters from a directory outside the checkout through every command (issue 22, done-when).

A Python filter (our CF behind the plugin contract, in scalar-last FLU conventions) and a compiled
C program (tests/data/programs/cf.c) defined in a temporary directory run through ``testbench run``,
``sweep``, ``process`` and ``map``; the run's ``metrics.json`` scores equal ``testbench.score`` on
``testbench.simulate``'s recording for the same seed, bit for bit (one machine). Then the example
project ``examples/my_filter`` passes its own tests, and each of its three mutants (an axis swap, a
sign flip, dt in milliseconds) fails them with a readable table.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import testbench

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "examples" / "my_filter"

USER_FILTER = '''
import numpy as np
from filters import ComplementaryFilter


class RosCF:
    """Our CF in ROS conventions: REP-103 body, quaternions x, y, z, w."""

    body_frame = "flu"
    quaternion_order = "xyzw"

    def __init__(self, kp=1.66145, ki=0.690104):
        self.cf = ComplementaryFilter(kp, ki)

    def run(self, gyro, accel, dt):
        flu_to_ours = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # rows: ours
        res = self.cf.run(gyro @ flu_to_ours.T, accel @ flu_to_ours.T, dt)
        from scipy.spatial.transform import Rotation
        c = Rotation.from_quat(res.quaternion[:, [1, 2, 3, 0]]).as_matrix() @ flu_to_ours
        return Rotation.from_matrix(c).as_quat()
'''


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["MPLBACKEND"] = "Agg"
    return env


def _tb(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    r = subprocess.run(
        [sys.executable, "-m", "testbench", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=_env(),
        timeout=900,
    )
    assert r.returncode == 0, r.stderr
    return r


@pytest.mark.slow
def test_a_users_filters_run_through_every_command(programs: dict[str, Path], tmp_path: Path) -> None:
    user = tmp_path / "user"
    (user / "build").mkdir(parents=True)
    (user / "rosfilt.py").write_text(USER_FILTER)
    shutil.copy(programs["cf"], user / "build" / "cf")
    steps = (ROOT / "experiments" / "motion_steps.toml").read_text()
    steps = steps.replace("[scoring]", textwrap.dedent(
        """
        [estimators.ros]
        filter = "rosfilt:RosCF"
        gyro = "raw"

        [estimators.fw]
        filter = "program"
        command = ["./build/cf", "--binary"]
        protocol = "binary"

        [scoring]
        """
    ))  # fmt: skip
    (user / "steps.toml").write_text(steps)
    work = tmp_path / "elsewhere"  # the commands run from a third directory
    work.mkdir()
    cfg = str(user / "steps.toml")

    _tb(["run", cfg, "--duration", "40", "--seed", "4", "--out", "run"], work)
    metrics = json.loads((work / "run" / "metrics.json").read_text())
    (exp,) = (
        metrics["experiments"]
        if isinstance(metrics["experiments"], list)
        else metrics["experiments"].values()
    )
    rec = testbench.simulate(cfg, duration=40, seed=4)
    sys.path.insert(0, str(user))
    try:
        import rosfilt  # noqa: PLC0415

        q_ros = testbench.run_filter(rosfilt.RosCF(), rec)
    finally:
        sys.path.remove(str(user))
    assert testbench.score(q_ros, rec).json_dict() == exp["attitude"]["ros"]["scores"]
    # the program is the CF's C port: its scores equal the CF's to rounding
    for key in ("tilt_rmse_deg", "roll_rmse_deg", "pitch_rmse_deg"):
        assert abs(exp["attitude"]["fw"]["scores"][key] - exp["attitude"]["cf"]["scores"][key]) < 1e-9
    (mcap,) = (work / "run").glob("*.mcap")
    info = _tb(["info", str(mcap)], work).stdout
    assert "/attitude/ros" in info and "/attitude/fw" in info and "/filter/fw/state" in info

    _tb(["sweep", cfg, "--duration", "40", "--seed", "4", "--seeds", "2", "--workers", "2", "--out", "sweep",
         "--grid", "estimators.ros.options.kp=1.0,1.66145"], work)  # fmt: skip
    with open(work / "sweep" / "sweep.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4
    # grid point kp = 1.66145 (the default) at seed 4 is the run above
    row = next(r for r in rows if r["seed"] == "4" and r["grid.estimators.ros.options.kp"] == "1.66145")
    assert (
        float(row["attitude.ros.scores.tilt_rmse_deg"]) == exp["attitude"]["ros"]["scores"]["tilt_rmse_deg"]
    )

    _tb(["process", str(mcap), "--experiment", cfg, "--estimators", "ros,fw", "--out", "proc"], work)
    proc = json.loads((work / "proc" / "metrics.json").read_text())
    assert {"ros", "fw"} <= set(json.dumps(proc).split('"')[1::2])

    _tb(["map", "--config", cfg, "--seeds", "2", "--duration", "40", "--scales", "1", "--presets", "ideal",
         "--estimators", "ros,fw", "--out", "map"], work)  # fmt: skip
    doc = json.loads((work / "map" / "map.json").read_text())
    ratios = {c["acf"]: c["ratio"]["mean"] for c in doc["cells"]}
    # both are the CF: the ratio is 1 to the rounding of their frame conversions (scipy's DCM round
    # trips, ~1e-16 rad, relative to tilt errors of a few mrad on the ideal IMU), far inside the
    # map's 0.5 % tie band that a different filter leaves
    assert abs(ratios["ros"] - 1.0) < 1e-6 and abs(ratios["fw"] - 1.0) < 1e-6
    assert sorted(p.name for p in work.iterdir()) == ["map", "proc", "run", "sweep"]
    assert {p.name for p in user.iterdir()} - {"__pycache__"} == {"build", "rosfilt.py", "steps.toml"}


MUTANTS = {
    # the gyro's x and y swapped where the filter reads it
    "axis_swap": ("rate = 0.5 * (gyro[k] + self.last_gyro)",
                  "rate = 0.5 * (gyro[k] + self.last_gyro)[[1, 0, 2]]"),  # fmt: skip
    # the accelerometer correction's sign flipped
    "sign_flip": ("omega = rate - self.b + self.kp * e", "omega = rate - self.b - self.kp * e"),
    # dt taken in milliseconds
    "dt_in_ms": ("dts = np.broadcast_to(np.asarray(dt, dtype=float), (n,))",
                 "dts = np.broadcast_to(np.asarray(dt, dtype=float) * 1000.0, (n,))"),
}  # fmt: skip


def _example_pytest(src: Path) -> subprocess.CompletedProcess[str]:
    env = _env()
    env["PYTHONPATH"] = str(src)  # this copy's my_filter, ahead of any installed one
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(src / "tests")],
        capture_output=True, text=True, cwd=src, env=env, timeout=600,
    )  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize("mutant", [None, *MUTANTS])
def test_the_example_project_passes_and_its_mutants_fail_with_a_table(
    tmp_path: Path, mutant: str | None
) -> None:
    src = tmp_path / "my_filter"
    shutil.copytree(EXAMPLE, src, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    if mutant is not None:
        path = src / "my_filter" / "__init__.py"
        text = path.read_text()
        old, new = MUTANTS[mutant]
        assert text.count(old) == 1, mutant
        path.write_text(text.replace(old, new))
    r = _example_pytest(src)
    if mutant is None:
        assert r.returncode == 0, r.stdout[-3000:]
        return
    assert r.returncode == 1, r.stdout[-3000:]
    out = r.stdout
    assert "limits failed" in out and "estimator  metric" in out and "FAIL" in out, out[-3000:]
    # the table names the metric, the limit and the value that failed
    fail_rows = [line for line in out.splitlines() if line.rstrip().endswith("FAIL")]
    assert fail_rows and all("my_mahony" in line for line in fail_rows)
