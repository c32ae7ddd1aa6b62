"""The cost of a user's Python estimator against the same filter built in (issue 22).

Run::

    .venv/bin/python benchmarks/bench_plugins.py [seeds] [repeats]

Two sweeps of the paper's swing experiment (430 s, 20 Hz, 8,600 samples a run) with ``seeds``
replicas each (default 100) on 2 local workers, identical but for one estimator: our compiled CF
(``filter = "cf"``) or the same CF behind the plugin contract (``filter = "module:callable"``,
a class whose ``run`` calls ``filters.ComplementaryFilter.run``, so every step of the plugin path --
the import, the chunking probe, read-only inputs, the output checks -- is paid). Each repeat runs
both sweeps back to back in fresh ``testbench sweep`` processes (old and new interleaved: this
VM's speed drifts); the figure is the best of ``repeats`` (default 3) of each. The issue's target:
the plugin sweep within 10 % of the built-in one. It also times the plugin adapter alone against
the CF on one 8,600-sample run, in process (best of 50).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

PLUGIN = """
from filters import ComplementaryFilter


class WrappedCF:
    def __init__(self, kp=1.66145, ki=0.690104, gravity=9.80665):
        self.cf = ComplementaryFilter(kp, ki, gravity=gravity)

    def run(self, gyro, accel, dt):
        return self.cf.run(gyro, accel, dt)
"""


def _config(estimator: str) -> str:
    swing = (ROOT / "experiments" / "swing.toml").read_text()
    head = swing.split("# Gyro denoisers")[0]
    return head + textwrap.dedent(estimator) + "\n[scoring]\nwarmup_s = 20.0\n"


def _sweep(cfg: Path, out: Path, seeds: int) -> float:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "testbench", "sweep", str(cfg), "--seeds", str(seeds), "--workers", "2",
         "--out", str(out), "--force"],
        check=True, capture_output=True, env=env,
    )  # fmt: skip
    return time.perf_counter() - t0


def main(seeds: int = 100, repeats: int = 3) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        (d / "wrapped_cf.py").write_text(PLUGIN)
        (d / "builtin.toml").write_text(_config('[estimators.cf]\nfilter = "cf"\n'))
        (d / "plugin.toml").write_text(_config('[estimators.cf]\nfilter = "wrapped_cf:WrappedCF"\n'))
        times: dict[str, list[float]] = {"builtin": [], "plugin": []}
        for r in range(repeats):
            for kind in ("builtin", "plugin"):
                times[kind].append(_sweep(d / f"{kind}.toml", d / f"out_{kind}", seeds))
                print(
                    f"repeat {r + 1}: {kind:8s} sweep of {seeds} seeds: {times[kind][-1]:.2f} s", flush=True
                )
        a, b = min(times["builtin"]), min(times["plugin"])
        print(f"sweep, {seeds} seeds x 8,600 samples, 2 workers, best of {repeats}: built-in CF {a:.2f} s, "
              f"plugin CF {b:.2f} s, overhead {100 * (b / a - 1):+.1f} % (target <= 10 %)")  # fmt: skip

        sys.path.insert(0, str(d))
        from wrapped_cf import WrappedCF

        import testbench
        from filters import ComplementaryFilter
        from testbench.evaluation.plugins import PluginFilter

        rec = testbench.simulate("swing", seed=1)
        cf_t, pl_t = [], []
        for _ in range(50):
            cf = ComplementaryFilter(1.66145, 0.690104)
            t0 = time.perf_counter()
            q1 = cf.run(rec.gyro, rec.accel, rec.dt).quaternion
            cf_t.append(time.perf_counter() - t0)
            plug = PluginFilter("cf", WrappedCF(), {})
            t0 = time.perf_counter()
            q2 = plug.run(rec.gyro, rec.accel, rec.dt).quaternion
            pl_t.append(time.perf_counter() - t0)
        assert np.array_equal(q1, q2)
        c, p = 1e3 * min(cf_t), 1e3 * min(pl_t)
        print(f"one run in process ({len(rec)} samples, best of 50): CF {c:.3f} ms, "
              f"through the plugin adapter {p:.3f} ms (+{p - c:.3f} ms)")  # fmt: skip


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:3]))
