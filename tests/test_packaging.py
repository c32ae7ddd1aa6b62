"""The wheel ships everything the tool reads, and runs from a fresh venv outside the checkout (issue 21).

The test builds the wheel from a copy of the checkout (so the build leaves nothing in it), with no
setuptools warning, creates a fresh venv, installs the locked dependencies (``requirements.lock``,
hash-checked, as ``make`` does) and the wheel without its sources on ``sys.path``, then runs
``testbench info --presets``, ``testbench run swing --duration 30`` and ``testbench info`` on the
result from a directory that is not the checkout.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: Data files the tool reads at run time, relative to the installed ``testbench`` package.
SHIPPED_DATA = (
    "models/turntable.xml",
    "models/scene.xml",
    "experiments/paper.toml",
    "experiments/paper_reference.toml",
    "experiments/static.toml",
    "experiments/swing.toml",
    "experiments/motion_classes.toml",
    "experiments/foxglove-layout.json",
    "recording/foxglove_schemas/FrameTransform.json",
    "recording/foxglove_schemas/SceneUpdate.json",
    "recording/foxglove_schemas/ros2/SceneUpdate.msg",
)


def _source_copy(dest: Path) -> Path:
    """The checkout's tracked files (``git ls-files``), copied to ``dest``."""
    files = (
        subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True)
        .stdout.decode()
        .split("\0")
    )
    for name in filter(None, files):
        src = ROOT / name
        if src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)
    return dest


def _run(args: list[str], **kw) -> subprocess.CompletedProcess[str]:
    return subprocess.run(args, capture_output=True, text=True, timeout=900, **kw)


@pytest.mark.slow
def test_wheel_installs_in_a_fresh_venv_and_runs_outside_the_checkout(tmp_path: Path) -> None:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("needs a git checkout (the wheel is built from its tracked files)")
    src = _source_copy(tmp_path / "src")
    dist = tmp_path / "dist"
    build = _run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-v", "-w", str(dist),
         str(src)],
    )  # fmt: skip
    assert build.returncode == 0, build.stderr[-3000:]
    log = build.stdout + build.stderr
    assert "SetuptoolsDeprecationWarning" not in log and "Package would be ignored" not in log, log[-4000:]
    (wheel,) = dist.glob("*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    missing = [f for f in SHIPPED_DATA if f"testbench/{f}" not in names]
    assert not missing, missing

    venv = tmp_path / "venv"
    assert _run([sys.executable, "-m", "venv", str(venv)]).returncode == 0
    py = venv / "bin" / "python"
    deps = _run([str(py), "-m", "pip", "install", "--quiet", "--require-hashes", "-r",
                 str(ROOT / "requirements.lock")])  # fmt: skip
    assert deps.returncode == 0, deps.stderr[-3000:]
    inst = _run([str(py), "-m", "pip", "install", "--quiet", "--no-deps", str(wheel)])
    assert inst.returncode == 0, inst.stderr[-3000:]

    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["MPLBACKEND"] = "Agg"
    tb = str(venv / "bin" / "testbench")
    code = "import testbench, filters; print(testbench.__file__); print(filters.__file__)"
    where = _run([str(py), "-c", code], cwd=work, env=env)
    assert where.returncode == 0, where.stderr
    assert all(line.startswith(str(venv)) for line in where.stdout.splitlines()), where.stdout

    presets = _run([tb, "info", "--presets"], cwd=work, env=env)
    assert presets.returncode == 0, presets.stderr
    assert "paper-3dm-e10a" in presets.stdout
    run = _run([tb, "run", "swing", "--duration", "30", "--out", "out"], cwd=work, env=env)
    assert run.returncode == 0, run.stderr
    assert (work / "out" / "swing.mcap").is_file() and (work / "out" / "report.md").is_file()
    info = _run([tb, "info", "out/swing.mcap"], cwd=work, env=env)
    assert info.returncode == 0, info.stderr
    assert "/attitude/acf" in info.stdout and "/imu/raw" in info.stdout
    assert sorted(p.name for p in work.iterdir()) == ["out"]  # nothing written beside --out
