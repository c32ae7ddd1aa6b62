"""The tuned leaderboard (``make tuned``): every filter at its best per IMU preset.

For each IMU preset every filter of :data:`TUNED` -- the CF, the raw-gyro ACF, ahrs' Mahony,
Madgwick and EKF, x-io's Fusion -- is tuned on all four motion-class experiments at once ("one set
of gains for these motions": ``testbench tune`` over several experiments,
:mod:`testbench.application.tune`), its keys on log ranges, objective ``tilt``, on tuning replicas;
each tuned filter and its untuned default (ours; the peers' published settings) are scored on the
same held-out replicas. The verdict on the paper's ACF at its best is the paired difference tuned
ACF - tuned CF over the held-out (experiment, replica) pairs, with its 95 % interval.

Writes ``DIR/leaderboard.md`` and ``DIR/leaderboard.json``; ``python -m
testbench.application.tuned_board --out DIR``. The committed copy is ``docs/tuned/``; the README's
table is generated from its JSON (:func:`readme_table`).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from testbench.evaluation.tuned_table import readme_table

EXPERIMENTS = ("motion_steps", "motion_aggressive", "vibration", "mission")
PRESETS = ("paper-3dm-e10a", "paper-3dm-e10a-white", "mpu-6050")
#: Every filter tuned and its searched keys (ours: kp/ki; the peers: their constructor settings).
TUNED: dict[str, tuple[str, ...]] = {
    "cf": ("kp=0.05:20:log", "ki=0.000001:2:log"),
    "acf": ("kp=0.05:20:log", "ki=0.000001:2:log"),
    "mahony": ("params.k_P=0.05:20:log", "params.k_I=0.000001:2:log"),
    "madgwick": ("params.gain=0.0005:1:log",),
    "ekf": ("params.var_gyr=0.000001:1:log", "params.var_acc=0.0001:100:log"),
    "fusion": ("params.gain=0.01:5:log",),
}
SEEDS, HOLDOUT, BUDGET, SEED = 3, 3, 100, 0


def _ci(values: Sequence[float]) -> dict[str, Any]:
    from testbench.evaluation.statistics import summarize

    s = summarize(values)
    return {"mean": s.mean, "ci95": [s.ci_low, s.ci_high] if s.n > 1 else None, "values": list(values)}


def compute(
    presets: Sequence[str] = PRESETS,
    experiments: Sequence[str] = EXPERIMENTS,
    *,
    seeds: int = SEEDS,
    holdout: int = HOLDOUT,
    budget: int = BUDGET,
    duration_s: float | None = None,
) -> dict[str, Any]:
    """The leaderboard's JSON (module docstring)."""
    from testbench.application.tune import Objective, Problem, parse_param, tune

    out: dict[str, Any] = {
        "experiments": list(experiments),
        "ranges": {name: list(r) for name, r in TUNED.items()},
        "seeds": seeds,
        "holdout": holdout,
        "budget": budget,
        "optimiser_seed": SEED,
        "presets": {},
    }
    for preset in presets:
        cell: dict[str, Any] = {}
        held: dict[str, list[float]] = {}
        for name, ranges in TUNED.items():
            problem = Problem(
                list(experiments), name, [parse_param(t) for t in ranges], seeds=seeds, holdout=holdout,
                objective=Objective("tilt"), duration_s=duration_s, imu=preset, peers=True,
            )  # fmt: skip
            r = tune(problem, seed=SEED, budget=budget)
            held[name] = r.held_tuned
            cell[name] = {
                "tuned": r.best,
                "default": r.default,
                "on_bound": r.on_bound,
                "held_tuned": _ci(r.held_tuned),
                "held_default": _ci(r.held_default),
            }
        diff = [a - b for a, b in zip(held["acf"], held["cf"], strict=True)]
        cell["acf_minus_cf"] = _ci(diff)
        cell["best"] = min(TUNED, key=lambda n: cell[n]["held_tuned"]["mean"])
        out["presets"][preset] = cell
    return out


def markdown(doc: Mapping[str, Any], command: str) -> str:
    """``leaderboard.md``."""
    lines = [
        "# Tuned leaderboard: every filter at its best",
        "",
        f"Regenerate: `{command}`",
        "",
        "One set of gains per filter and IMU preset for all of "
        + ", ".join(f"`{e}`" for e in doc["experiments"])
        + f" (`testbench tune` over several experiments), objective `tilt` (tilt RMSE over the scored "
        f"window), {doc['budget']} evaluations per filter, tuned on replicas 0..{doc['seeds'] - 1}, scored "
        f"on the held-out replicas {doc['seeds']}..{doc['seeds'] + doc['holdout'] - 1} of every experiment "
        "(mean over experiments and replicas; the interval of the difference is over the paired "
        "(experiment, replica) values). Untuned: our defaults and the peers' published settings.",
        "",
        *readme_table(doc),
        "",
        "What the verdict rests on (the checks against a shortcut or a mismatched comparison): every "
        "filter is scored on the same held-out replicas (the same IMU draws), never seen by its "
        "optimiser; the score is the frame-free tilt (no Euler axis or gimbal-lock mismatch between "
        "filters); the IMU presets carry their coloured output chain, turn-on biases and "
        "misalignment, not white noise alone, and the motions pass through all three of the ACF's "
        "classes; the difference's interval is over the paired (experiment, replica) values, and a "
        "tie is called where it includes 0. Not ruled out: the ACF's own thresholds (h, beta) stay as "
        "the experiments set them, only kp and ki are searched, and an optimum on a range bound (listed "
        "below) "
        "may not be the filter's best.",
        "",
        "Searched keys and ranges:",
        "",
        *[f"- `{n}`: " + ", ".join(f"`{r}`" for r in rs) for n, rs in doc["ranges"].items()],
        "",
        "Tuned values:",
        "",
        *[
            f"- `{p}`: "
            + "; ".join(
                f"`{n}` " + ", ".join(f"{k} = {v:.4g}" for k, v in c[n]["tuned"].items())
                for n in doc["ranges"]
            )
            for p, c in doc["presets"].items()
        ],
        "",
    ]
    bound = [
        f"`{n}` under `{p}`: {', '.join(c[n]['on_bound'])}"
        for p, c in doc["presets"].items()
        for n in TUNED
        if c[n]["on_bound"]
    ]
    if bound:
        lines += ["**Optima on a bound of their range**: " + "; ".join(bound) + ".", ""]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m testbench.application.tuned_board", description=__doc__)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--duration", type=float, default=None, help="shorten every experiment (a quick look)")
    a = ap.parse_args(argv)
    from testbench.core.outputs import atomic_write

    doc = compute(duration_s=a.duration)
    a.out.mkdir(parents=True, exist_ok=True)
    command = (
        "make tuned"
        if a.duration is None
        else f"python -m testbench.application.tuned_board --duration {a.duration:g}"
    )
    atomic_write(a.out / "leaderboard.json", (json.dumps(doc, indent=1, allow_nan=False) + "\n").encode())
    atomic_write(a.out / "leaderboard.md", markdown(doc, command).encode())
    print(f"{a.out / 'leaderboard.md'}, {a.out / 'leaderboard.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
