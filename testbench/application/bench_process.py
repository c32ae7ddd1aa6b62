"""``testbench bench --process-rows N``: peak RSS and samples/s of ``testbench process`` (issue 24, item 4).

A 1 kHz CSV of ``N`` rows (time in s, gyro in rad/s, accelerometer in m/s^2: a slow tilt with white
noise, seeded) is written to a temporary directory and processed by ``testbench process --estimators
cf,acf --body rfu`` in a fresh process (:func:`testbench.application.bench_memory.measure_child`: its
own ``ru_maxrss`` and wall time), once at :data:`BASE_ROWS` rows and once at ``N``. The small run is
the command's fixed cost (interpreter, imports, compiled kernels, matplotlib); the difference of the
two gives the marginal throughput and memory per sample, the figures that say whether the command
streams: a bounded process grows by the input it holds (8 bytes per number of the gyro, accelerometer
and time), not by its outputs.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np

#: Rows of the run that measures the fixed cost.
BASE_ROWS = 10_000
#: Sample rate of the generated CSV (Hz).
RATE_HZ = 1000.0
#: Rows written per block when generating the CSV.
_WRITE_BLOCK = 100_000


def write_bench_csv(path: Path, rows: int, seed: int = 0) -> Path:
    """A ``rows``-row 1 kHz CSV (``time,gx,gy,gz,ax,ay,az``), written block by block."""
    rng = np.random.default_rng(seed)
    g = 9.80665
    with path.open("w", encoding="utf-8") as fh:
        fh.write("time,gx,gy,gz,ax,ay,az\n")
        for lo in range(0, rows, _WRITE_BLOCK):
            k = np.arange(lo, min(rows, lo + _WRITE_BLOCK))
            t = k / RATE_HZ
            tilt = 0.3 * np.sin(2 * np.pi * 0.05 * t)
            rate = 0.3 * 2 * np.pi * 0.05 * np.cos(2 * np.pi * 0.05 * t)
            m = len(k)
            gyro = np.column_stack([rate, np.zeros(m), np.zeros(m)]) + rng.normal(0.0, 0.002, (m, 3))
            accel = np.column_stack([np.zeros(m), g * np.sin(tilt), g * np.cos(tilt)])
            accel += rng.normal(0.0, 0.02, (m, 3))
            np.savetxt(fh, np.column_stack([t, gyro, accel]), delimiter=",", fmt=["%.3f"] + ["%.7f"] * 6)
    return path


def process_benchmarks(rows: int, workdir: Path) -> dict[str, Any]:
    """Measure ``testbench process`` on generated CSVs of :data:`BASE_ROWS` and ``rows`` rows.

    Returns
    -------
    dict
        ``runs`` (per size: rows, file MiB, wall s, peak RSS MiB, samples/s end to end) and
        ``marginal`` (samples/s and bytes of peak RSS per sample between the two sizes).
    """
    from testbench.application.bench_memory import measure_child

    runs = []
    for n in sorted({BASE_ROWS, int(rows)}):
        csv = write_bench_csv(workdir / f"bench-{n}.csv", n)
        out = workdir / f"process-{n}"
        argv = [sys.executable, "-m", "testbench", "process", str(csv), "--out", str(out)]
        argv += ["--estimators", "cf,acf", "--body", "rfu", "--force"]
        m = measure_child(argv)
        runs.append(
            {
                "rows": n,
                "file_mib": csv.stat().st_size / 2**20,
                "wall_s": m["wall_s"],
                "peak_rss_mib": m["peak_rss_mib"],
                "samples_per_s": n / m["wall_s"],
            }
        )
        csv.unlink()
    marginal = None
    if len(runs) == 2:
        a, b = runs
        dn = b["rows"] - a["rows"]
        marginal = {
            "samples_per_s": dn / (b["wall_s"] - a["wall_s"]) if b["wall_s"] > a["wall_s"] else None,
            "rss_bytes_per_sample": (b["peak_rss_mib"] - a["peak_rss_mib"]) * 2**20 / dn,
        }
    return {"rate_hz": RATE_HZ, "estimators": "cf,acf", "runs": runs, "marginal": marginal}


def format_process(result: dict[str, Any]) -> list[str]:
    """The ``[process]`` table of :func:`process_benchmarks`."""
    out = [f"testbench process --estimators {result['estimators']} on a {result['rate_hz']:g} Hz CSV"]
    head = ["rows", "file MiB", "wall s", "peak RSS MiB", "samples/s (end to end)"]
    rows = [
        [
            str(r["rows"]),
            f"{r['file_mib']:.1f}",
            f"{r['wall_s']:.2f}",
            f"{r['peak_rss_mib']:.0f}",
            f"{r['samples_per_s']:,.0f}",
        ]
        for r in result["runs"]
    ]
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]
    out.append("  ".join(h.rjust(w) for h, w in zip(head, widths, strict=True)))
    out += ["  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    m = result.get("marginal")
    if m:
        rate = f"{m['samples_per_s']:,.0f}" if m["samples_per_s"] else "n/a"
        out.append(
            f"marginal (between the two sizes): {rate} samples/s, "
            f"{m['rss_bytes_per_sample']:.0f} bytes of peak RSS per sample"
        )
    return out
