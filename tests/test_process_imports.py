"""``testbench process`` imports neither MuJoCo nor the physics, and in our frames not scipy's
``Rotation`` either (issue 24, item 4: its fixed cost; ``filters.conventions.rotation_class``)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

_PHYSICS = ("mujoco", *(f"testbench.simulation.{m}" for m in ("simulator", "model", "mounting")))
#: Imported on first use only (about 0.3 s): a run in our frames (rfu) builds no ``Rotation``.
_LAZY = ("scipy.spatial",)

_CHECK = f"""
import sys
from pathlib import Path
from testbench.application.bench_process import write_bench_csv
from testbench.application.process import process_file
csv = write_bench_csv(Path(sys.argv[1]) / "x.csv", 3000)
process_file(csv, Path(sys.argv[1]) / "out", estimators=["cf", "acf"], body_frame="rfu", figures=False)
print(",".join(m for m in {_PHYSICS!r} if m in sys.modules) or "none")
print(",".join(m for m in {_LAZY!r} if m in sys.modules) or "none")
"""


def test_process_runs_without_mujoco(tmp_path: Path) -> None:
    out = subprocess.run(
        [sys.executable, "-c", _CHECK, str(tmp_path)], capture_output=True, text=True, check=True
    )
    physics, lazy = out.stdout.strip().splitlines()[-2:]
    assert physics == "none"
    assert lazy == "none"
    assert (tmp_path / "out" / "x.mcap").is_file()


def test_a_foreign_frame_still_gets_scipys_rotation(tmp_path: Path) -> None:
    """The lazy import is only deferred: an FLU run's Euler angles (``euler_in_frame``) import it."""
    check = _CHECK.replace('body_frame="rfu"', 'body_frame="flu"')
    out = subprocess.run(
        [sys.executable, "-c", check, str(tmp_path)], capture_output=True, text=True, check=True
    )
    assert out.stdout.strip().splitlines()[-1] == "scipy.spatial"
