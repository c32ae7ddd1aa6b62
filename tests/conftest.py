"""Shared test helpers.

How to compare numbers (bit for bit only for the project's own invariants on one machine; against
another library's numbers a stated tolerance scaled to the computation) and the ``numeric`` marker
of the second-CPU pass (``make test-other-cpu``): tests/README.md; the helpers: tests/tolerances.py.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: A progress line on a stderr that is not a terminal (``testbench.application.progress``).
PROGRESS_LINE = re.compile(r"^\S.*: +\d+% \(\d+ of \d+\), (ETA|done in) \d+\.\d s$")


def _messages(err: str) -> list[str]:
    """The lines of ``err`` that are not progress lines; fails on anything else mixed in.

    Every non-progress line must start with ``testbench:`` (an error or interruption message).
    """
    lines = [line for line in err.strip().splitlines() if not PROGRESS_LINE.match(line)]
    assert all(line.startswith("testbench:") for line in lines), err
    return lines


def _interrupt_cli(args: list[str], watch: Path, min_bytes: int, sig: int, cwd: Path) -> tuple[int, str]:
    """Start ``testbench ARGS``, wait until its temporary MCAP in ``watch`` holds ``min_bytes``,
    send ``sig``; return the exit code and stderr."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "testbench", *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=cwd,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:  # wait until a few chunks are in the temporary file
        # the temporary MCAP: beside the target, or in a run's staging directory inside --out
        try:
            partial = [p for p in watch.rglob("*.partial") if p.is_file()] if watch.is_dir() else []
            if partial and partial[0].stat().st_size > min_bytes:
                break
        except OSError:  # a temporary file renamed while we looked
            pass
        time.sleep(0.05)
    else:
        proc.kill()
        pytest.fail(f"testbench {' '.join(args)} produced no data in time")
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err


@pytest.fixture
def interrupt_cli() -> Callable[[list[str], Path, int, int, Path], tuple[int, str]]:
    """``interrupt_cli(args, watch_dir, min_bytes, signal, cwd) -> (exit code, stderr)``."""
    return _interrupt_cli


@pytest.fixture
def stderr_messages() -> Callable[[str], list[str]]:
    """``stderr_messages(err)``: the non-progress lines of a command's stderr (each ``testbench: ...``)."""
    return _messages


#: C sources of the external-program tests (tests/data/programs).
PROGRAMS = Path(__file__).parent / "data" / "programs"


@pytest.fixture(scope="session")
def programs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """``cf`` and ``misbehaving`` compiled into a session directory."""
    cc = shutil.which("cc")
    if cc is None:
        pytest.skip("no C compiler (cc) on PATH: the external-program tests need one")
    out = tmp_path_factory.mktemp("programs")
    built = {}
    for name in ("cf", "misbehaving"):
        exe = out / name
        subprocess.run(
            [cc, "-O2", "-ffp-contract=off", "-std=c11", "-D_DEFAULT_SOURCE", "-Wall", "-Wextra", "-Werror",
             "-o", str(exe), str(PROGRAMS / f"{name}.c"), "-lm"],
            check=True,
        )  # fmt: skip
        built[name] = exe
    return built
