"""Read time of the CSV reader (``testbench.recording.ingest_csv.read_csv``) on a 1 kHz IMU CSV.

Run::

    .venv/bin/python benchmarks/bench_csv.py [n_rows] [runs] [--module PATH]

It writes two CSVs of ``n_rows`` rows (default 1,000,000: 1000 s at 1 kHz, 7 columns, ``%.3f`` times
and ``%.6f`` values, 64 MB) into a temporary directory: a plain one, and a fully quoted one
(``csv.QUOTE_ALL``). It reads each ``runs`` times (default 3), every run in a fresh interpreter, and
prints the CPU time (``time.process_time``, which is steadier than wall time on a shared machine)
and the wall time of ``read_csv``. ``--module PATH`` reads with another copy of ``ingest_csv.py``
instead, for a before/after comparison, e.g. the hand-split reader::

    git show 8972874:testbench/recording/ingest_csv.py > /tmp/old_ingest_csv.py
    .venv/bin/python benchmarks/bench_csv.py 1000000 3 --module /tmp/old_ingest_csv.py

A reader that refuses a file prints its one-line message instead of times.
"""

from __future__ import annotations

import csv
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

_ONE = r"""
import importlib.util, sys, time
from pathlib import Path
from testbench.recording.ingest import CsvOptions, IngestError, IngestReport
if sys.argv[2]:
    spec = importlib.util.spec_from_file_location("ingest_csv_under_test", sys.argv[2])
    mod = importlib.util.module_from_spec(spec); spec.loader.exec_module(mod)
else:
    import testbench.recording.ingest_csv as mod
p = Path(sys.argv[1])
c0, w0 = time.process_time(), time.perf_counter()
try:
    imu, _ = mod.read_csv(p, CsvOptions(), IngestReport(path=str(p), format="csv"))
except IngestError as exc:
    print("refused", exc)
else:
    print(time.process_time() - c0, time.perf_counter() - w0, len(imu.gyro))
"""


def write_csvs(directory: Path, n: int) -> dict[str, Path]:
    """The plain and the fully quoted CSV of ``n`` rows (deterministic: seed 0)."""
    rng = np.random.default_rng(0)
    t = np.arange(n) / 1000.0
    g = 0.01 * rng.standard_normal((n, 3))
    a = np.array([0.0, 0.0, 9.81]) + 0.05 * rng.standard_normal((n, 3))
    plain = directory / "plain.csv"
    with plain.open("w") as fh:
        fh.write("time,gx,gy,gz,ax,ay,az\n")
        np.savetxt(fh, np.column_stack([t, g, a]), delimiter=",", fmt=["%.3f"] + ["%.6f"] * 6)
    quoted = directory / "quoted.csv"
    with plain.open() as src, quoted.open("w", newline="") as dst:
        csv.writer(dst, quoting=csv.QUOTE_ALL).writerows(csv.reader(src))
    return {"plain": plain, "fully quoted": quoted}


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else list(argv)
    module = ""
    if "--module" in args:
        i = args.index("--module")
        module = str(Path(args[i + 1]).resolve())
        del args[i : i + 2]
    n = int(float(args[0])) if args else 1_000_000
    runs = int(args[1]) if len(args) > 1 else 3
    with tempfile.TemporaryDirectory(prefix="bench-csv-") as tmp:
        for name, path in write_csvs(Path(tmp), n).items():
            cpu, wall = [], []
            for _ in range(runs):
                out = subprocess.run(
                    [sys.executable, "-c", _ONE, str(path), module],
                    capture_output=True,
                    text=True,
                    check=True,
                ).stdout.strip()
                if out.startswith("refused"):
                    print(f"{name}: {out}")
                    break
                c, w, rows = out.split()
                cpu.append(float(c))
                wall.append(float(w))
            else:
                print(
                    f"{name}: {rows} rows, CPU min {min(cpu):.2f} s (median {statistics.median(cpu):.2f} s), "
                    f"wall min {min(wall):.2f} s, {runs} runs"
                )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
