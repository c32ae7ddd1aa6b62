"""Throughput of the external-program protocols (:mod:`testbench.evaluation.program_filter`).

Run::

    taskset -c 1 .venv/bin/python benchmarks/bench_program.py [n_samples] [chunk]

Compiles ``tests/data/programs/cf.c`` (the C port of our complementary filter) with ``cc -O2`` into a
temporary directory, then runs it through :class:`ProgramFilter` on ``n_samples`` synthetic samples
(default 2,000,000), in one call (``chunk`` 0, the default) or in chunks of ``chunk`` samples, over
the binary protocol and -- on a tenth of the samples -- the text one. Each figure is the best of
three runs of the whole life of the program (start, feeding, answers, validation, exit), in samples
per second; the target of issue 22 is >= 1 M samples/s for the binary protocol. For scale it also
times our numba CF on the same samples (``filters.ComplementaryFilter.run``).

``taskset`` pins the bench to one core; the program then shares it (as on a loaded machine) --
drop ``taskset`` to let the two run side by side.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from filters import KI_DEFAULT, KP_MAX, ComplementaryFilter
from testbench.evaluation.program_filter import ProgramFilter

SOURCE = Path(__file__).resolve().parent.parent / "tests" / "data" / "programs" / "cf.c"
TARGET_BINARY = 1e6  # samples/s


def _inputs(n: int) -> tuple[np.ndarray, np.ndarray, float]:
    rng = np.random.default_rng(0)
    gyro = rng.normal(0.0, 0.2, (n, 3))
    accel = np.array([0.5, -1.0, 9.7]) + rng.normal(0.0, 0.3, (n, 3))
    return gyro, accel, 0.005


def _run(exe: Path, protocol: str, gyro: np.ndarray, accel: np.ndarray, dt: float, chunk: int) -> float:
    """Seconds for one whole run of the program on the samples."""
    cmd = [str(exe), f"--{protocol}", "--kp", repr(KP_MAX), "--ki", repr(KI_DEFAULT)]
    n = len(gyro)
    step = chunk or n
    start = time.perf_counter()
    with ProgramFilter("cf_c", cmd, protocol=protocol, timeout_s=600.0) as prog:
        for a in range(0, n, step):
            prog.run(gyro[a : a + step], accel[a : a + step], dt)
    return time.perf_counter() - start


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    n = int(float(args[0])) if args else 2_000_000
    chunk = int(float(args[1])) if len(args) > 1 else 0
    cc = shutil.which("cc")
    if cc is None:
        print("bench_program: no C compiler (cc) on PATH", file=sys.stderr)
        return 2
    gyro, accel, dt = _inputs(n)
    with tempfile.TemporaryDirectory() as tmp:
        exe = Path(tmp) / "cf"
        subprocess.run([cc, "-O2", "-ffp-contract=off", "-o", str(exe), str(SOURCE), "-lm"], check=True)
        rows = []
        for protocol, m in (("binary", n), ("text", max(1, n // 10))):
            best = min(_run(exe, protocol, gyro[:m], accel[:m], dt, chunk) for _ in range(3))
            rows.append((f"program, {protocol} protocol", m, best))
        ComplementaryFilter().run(gyro[:10], accel[:10], dt)  # compile outside the timing
        best = min(_timed(lambda: ComplementaryFilter().run(gyro, accel, dt)) for _ in range(3))
        rows.append(("filters.ComplementaryFilter (numba, in process)", n, best))
    print(f"external-program protocols, cf.c, chunk = {chunk or 'all'}")
    for label, m, seconds in rows:
        print(f"  {label:<50} {m:>10,d} samples  {seconds:8.3f} s  {m / seconds / 1e6:8.2f} M samples/s")
    binary_rate = rows[0][1] / rows[0][2]
    verdict = "meets" if binary_rate >= TARGET_BINARY else "MISSES"
    print(f"  binary protocol {verdict} the target of {TARGET_BINARY / 1e6:g} M samples/s")
    return 0


def _timed(fn: object) -> float:
    start = time.perf_counter()
    fn()  # type: ignore[operator]
    return time.perf_counter() - start


if __name__ == "__main__":
    raise SystemExit(main())
