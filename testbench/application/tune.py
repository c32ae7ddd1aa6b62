"""``testbench tune``: an estimator's options tuned on some seeds, judged on others.

::

    testbench tune EXPERIMENT [EXPERIMENT ...] --estimator NAME --param KEY=LOW:HIGH[:log] ...
                   [--seeds N] [--holdout M] [--objective tilt|classes|worst|mix:static=1,low=1,high=2]
                   [--budget EVALS] [--seed S] [--duration S] [--imu PRESET] --out DIR

What it does
------------
- **Data.** Each experiment's physics is simulated once (the public API's truth cache,
  :func:`testbench.simulate`); replica ``i`` draws its IMU data with seed ``experiment seed + i``
  (as ``testbench sweep``): replicas ``0 .. N-1`` tune, ``N .. N+M-1`` are held out and never seen
  by the optimiser.
- **Search space.** Each ``--param`` is a key of the estimator's ``[estimators.NAME]`` table (ours:
  ``kp``, ``ki``, ``h``, ...; a peer's ``params.<name>``, e.g. ``params.k_P`` of Mahony or
  ``params.gain`` of Madgwick and Fusion; a plugin's ``options.<name>``), searched between ``LOW``
  and ``HIGH``, on a log10 scale with ``:log``. Every candidate is applied as a config override, so the tuned
  estimator is exactly what a run with the snippet gives.
- **Objective** (lower is better), per (experiment, replica), averaged over them: ``tilt`` (default)
  the tilt RMSE over the scored window, all motion classes pooled; ``classes`` the mean of the
  per-class tilt RMSEs (each class with samples counted once); ``worst`` the largest per-class tilt
  RMSE; ``mix:static=W,low=W,high=W`` the weighted mean of the per-class tilt RMSEs. Tilt is the
  frame-free score of :mod:`testbench.evaluation.attitude_scores`; the classes are the experiment's
  truth classes (:mod:`testbench.evaluation.class_scores`).
- **Optimiser.** :func:`scipy.optimize.differential_evolution` (already a dependency): a global,
  derivative-free search that suits a handful of gains whose score surface is not smooth (the
  ACF's class switching, saturation), is deterministic for a given ``--seed`` and accepts the
  untuned value as a starting member (``x0``); ``polish`` is off (a gradient step on a
  piecewise-smooth score is not meaningful). ``--budget`` bounds the evaluations: a population of
  ``10 x`` the number of parameters, ``budget // population - 1`` generations (at least the
  initial population is evaluated), then the ``2 x`` parameters edge evaluations
  below. Optuna would add a dependency for no gain at this size.
- **Resumable.** Every evaluation is appended, checksummed, to ``DIR/tune.journal.jsonl`` with a
  fingerprint of the problem (experiments, estimator, parameters, seeds, objective, IMU, duration);
  a rerun of the same command reads it back and the deterministic optimiser asks the same
  candidates, so a stopped tune (Ctrl-C, a kill) resumes where it was and gives, bit for bit, what
  an uninterrupted one gives. The journal is removed when the outputs are written.
- **Outputs** (``DIR``): ``tuned.toml`` (the ``[estimators.NAME]`` keys to include in an
  experiment), ``tune.md`` (the held-out score of the tuned and the untuned estimator, each with its
  95 % Student-t interval over the held-out replicas and the paired difference; a warning when an
  optimum sits on a bound of its range: after the search each parameter is evaluated at both ends
  of its range, the others at the optimum, and an end that scores at least as well is flagged and,
  if better, taken), ``tune.json`` (every evaluation, the settings, the
  held-out values) and ``history.png`` (the optimisation history).

Limits (decided here, the issue is silent): the estimator must read the raw gyro (a denoiser-fed
chain is tuned through its ``gyro = "raw"`` twin); evaluations run in this process, or with
``--workers N`` in N local processes (an evaluation is milliseconds for the shipped filters at 20 Hz,
so workers pay only for slow plugins; the result does not depend on N); no Dask cluster.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

# Light imports only at module level (the CLI registers this command at start-up).

OUTPUTS = ("tuned.toml", "tune.md", "tune.json", "history.png")
JOURNAL = "tune.journal.jsonl"
OBJECTIVES = ("tilt", "classes", "worst", "mix:...")
CLASSES = ("static", "low", "high")
#: Population per parameter (scipy's ``popsize`` multiplier).
POPULATION_PER_PARAM = 10


@dataclass(frozen=True)
class Param:
    """One searched key: ``LOW <= value <= HIGH``, on a log10 scale when ``log``."""

    key: str
    low: float
    high: float
    log: bool = False

    def to_search(self, value: float) -> float:
        return math.log10(value) if self.log else value

    def from_search(self, x: float) -> float:
        return 10.0**x if self.log else x

    @property
    def bounds(self) -> tuple[float, float]:
        return self.to_search(self.low), self.to_search(self.high)


def parse_param(text: str) -> Param:
    """``KEY=LOW:HIGH[:log]`` (ConfigError naming ``--param`` otherwise)."""
    from testbench.core.errors import ConfigError

    key, sep, rng = text.partition("=")
    parts = rng.split(":")
    if not sep or not key.strip() or len(parts) not in (2, 3) or (len(parts) == 3 and parts[2] != "log"):
        raise ConfigError("--param", f"expected KEY=LOW:HIGH or KEY=LOW:HIGH:log, got {text!r}")
    try:
        low, high = float(parts[0]), float(parts[1])
    except ValueError:
        raise ConfigError("--param", f"{key}: LOW and HIGH must be numbers, got {rng!r}") from None
    log = len(parts) == 3
    if not (math.isfinite(low) and math.isfinite(high) and low < high):
        raise ConfigError("--param", f"{key}: expected finite LOW < HIGH, got {rng!r}")
    if log and low <= 0.0:
        raise ConfigError("--param", f"{key}: a log range needs LOW > 0, got {low:g}")
    return Param(key.strip(), low, high, log)


@dataclass(frozen=True)
class Objective:
    """How one scored run becomes a number (module docstring)."""

    kind: str
    weights: Mapping[str, float] = field(default_factory=dict)

    def __call__(self, scores: Any) -> float:
        if self.kind == "tilt":
            return float(scores.tilt_rmse_deg)
        per = {c: scores.class_tilt_rmse_deg.get(c) for c in CLASSES if scores.class_samples.get(c, 0)}
        if self.kind == "classes":
            return float(sum(per.values()) / len(per))
        if self.kind == "worst":
            return float(max(per.values()))
        w = {c: self.weights.get(c, 0.0) for c in per}
        total = sum(w.values())
        if total <= 0.0:
            from testbench.core.errors import ConfigError

            raise ConfigError("--objective", f"{self.text} weighs no class this experiment has samples of")
        return float(sum(w[c] * per[c] for c in per) / total)

    @property
    def text(self) -> str:
        if self.kind != "mix":
            return self.kind
        return "mix:" + ",".join(f"{c}={self.weights[c]:g}" for c in CLASSES if c in self.weights)


def parse_objective(text: str) -> Objective:
    """``tilt`` | ``classes`` | ``worst`` | ``mix:static=W,low=W,high=W``."""
    from testbench.core.errors import ConfigError

    if text in ("tilt", "classes", "worst"):
        return Objective(text)
    if text.startswith("mix:"):
        weights: dict[str, float] = {}
        for item in text[4:].split(","):
            name, sep, val = item.partition("=")
            try:
                w = float(val)
            except ValueError:
                w = float("nan")
            if not sep or name not in CLASSES or name in weights or not (math.isfinite(w) and w >= 0.0):
                raise ConfigError(
                    "--objective", f"expected mix:static=W,low=W,high=W with W >= 0, got {text!r}"
                )
            weights[name] = w
        if not any(weights.values()):
            raise ConfigError("--objective", f"every weight is 0 in {text!r}")
        return Objective("mix", weights)
    raise ConfigError(
        "--objective", f"expected tilt, classes, worst or mix:static=W,low=W,high=W, got {text!r}"
    )


@dataclass
class Experiment:
    """One experiment of the problem: its table, its config and the recordings of its replicas."""

    name: str
    table: dict[str, Any]
    base_dir: Path
    gravity: float
    tune: list[Any]
    hold: list[Any]


class Problem:
    """The tuning problem: experiments x replicas, one estimator, its searched keys."""

    def __init__(
        self,
        experiments: Sequence[str | Path],
        estimator: str,
        params: Sequence[Param],
        *,
        seeds: int,
        holdout: int,
        objective: Objective,
        duration_s: float | None = None,
        imu: str | None = None,
        peers: bool = False,
    ) -> None:
        from testbench.api import simulate
        from testbench.application.config import apply_overrides, config_from_table, read_toml, with_peers
        from testbench.core.errors import ConfigError
        from testbench.core.paths import resolve_experiment

        if seeds < 1:
            raise ConfigError("--seeds", f"expected at least 1, got {seeds}")
        if holdout < 1:
            raise ConfigError(
                "--holdout", f"expected at least 1 (the held-out score needs seeds), got {holdout}"
            )
        if not params:
            raise ConfigError("--param", "give at least one KEY=LOW:HIGH[:log]")
        keys = [p.key for p in params]
        if len(set(keys)) != len(keys):
            raise ConfigError("--param", f"a key is given twice: {keys}")
        self.estimator = estimator
        self.params = tuple(params)
        self.objective = objective
        self.seeds, self.holdout = seeds, holdout
        self.duration_s, self.imu = duration_s, imu
        self.experiments: list[Experiment] = []
        self.default: dict[str, float] = {}
        for given in experiments:
            path = resolve_experiment(given)
            table = read_toml(path)
            if duration_s is not None:
                table = apply_overrides(table, {"experiment.duration_s": float(duration_s)})
            if imu is not None:
                table = apply_overrides(table, {"imu.preset": imu})
            if peers:  # the peers beside (scored with :meth:`scores`'s ``estimator``)
                table = with_peers(table)
            config = config_from_table(table, base_dir=path.parent)
            specs = config.estimation.estimators
            if estimator not in specs:
                raise ConfigError(
                    "--estimator", f"{path.name} has no estimator {estimator!r} (it has: {', '.join(specs)})"
                )
            spec = specs[estimator]
            if getattr(spec, "gyro", "raw") != "raw":
                raise ConfigError(
                    "--estimator",
                    f'{estimator!r} reads the {spec.gyro!r} gyro stream; tune a gyro = "raw" estimator',
                )
            for p in self.params:
                value = _spec_value(spec, p.key)
                if value is None:
                    raise ConfigError(
                        "--param", f"{p.key!r} is not a numeric option of estimator {estimator!r}"
                    )
                self.default.setdefault(p.key, value)
                # each candidate is a config override: check the key is accepted before any work
                config_from_table(
                    apply_overrides(table, {f"estimators.{estimator}.{p.key}": p.low}), base_dir=path.parent
                )
            sims = [simulate(config, seed=config.seed + i) for i in range(seeds + holdout)]
            self.experiments.append(
                Experiment(config.name, table, path.parent, config.gravity, sims[:seeds], sims[seeds:])
            )

    def fingerprint(self) -> str:
        """SHA-256 of everything an evaluation's value depends on (the journal's key prefix)."""
        body = json.dumps(
            {
                "experiments": [[e.name, e.table] for e in self.experiments],
                "estimator": self.estimator,
                "params": [[p.key, p.low, p.high, p.log] for p in self.params],
                "seeds": [self.seeds, self.holdout],
                "objective": self.objective.text,
            },
            sort_keys=True,
            default=str,
        )
        return hashlib.sha256(body.encode("utf-8")).hexdigest()

    def values(self, x: Sequence[float]) -> dict[str, float]:
        """The option values of a point of the search space."""
        return {p.key: p.from_search(float(v)) for p, v in zip(self.params, x, strict=True)}

    def scores(
        self, values: Mapping[str, float], held_out: bool, estimator: str | None = None
    ) -> list[float]:
        """The objective of each (experiment, replica) with the options ``values`` of ``estimator``
        (default: the tuned one; another of the experiments' estimators for a comparison)."""
        from testbench.api import score
        from testbench.application.config import apply_overrides, config_from_table

        name = self.estimator if estimator is None else estimator
        out = []
        for e in self.experiments:
            over = {f"estimators.{name}.{k}": v for k, v in values.items()}
            config = config_from_table(apply_overrides(e.table, over), base_dir=e.base_dir)
            spec = config.estimation.estimators[name]
            for rec in e.hold if held_out else e.tune:
                filt = spec.build(e.gravity)
                res = filt.run(rec.gyro, rec.accel, rec.dt)
                close = getattr(filt, "close", None)
                if callable(close):
                    close()
                q = getattr(res, "quaternion", res)
                out.append(self.objective(score(q, rec)))
        return out


def _spec_value(spec: Any, key: str) -> float | None:
    """The configured value of ``key`` (``options.<k>`` of a plugin), None if not a number."""
    if key.startswith("options."):
        try:
            v = json.loads(spec.options).get(key[len("options.") :])
        except (AttributeError, ValueError):
            return None
    elif key.startswith("params."):  # a peer's setting: its table's value, else the library's default
        from testbench.evaluation.estimators import PEER_PARAMS

        name = key[len("params.") :]
        defaults = PEER_PARAMS.get(getattr(spec, "filter", ""), {})
        if name not in defaults:
            return None
        v = json.loads(spec.params).get(name, defaults[name])
    else:
        v = getattr(spec, key, None)
    if isinstance(v, bool) or not isinstance(v, int | float):
        return None
    return float(v)


def _journal_line(fingerprint: str, x: Sequence[float], value: float) -> str:
    body = {"problem": fingerprint, "x": [float(v).hex() for v in x], "value": float(value).hex()}
    digest = hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()
    return json.dumps({**body, "sha256": digest}) + "\n"


def read_journal(path: Path, fingerprint: str) -> dict[tuple[str, ...], float]:
    """Evaluations of this problem from an earlier, stopped tune (checksummed lines only)."""
    cache: dict[tuple[str, ...], float] = {}
    if not path.is_file():
        return cache
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        try:
            entry = json.loads(line)
            body = {k: entry[k] for k in ("problem", "x", "value")}
            ok = hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest() == entry["sha256"]
            if ok and body["problem"] == fingerprint:
                cache[tuple(body["x"])] = float.fromhex(body["value"])
        except (ValueError, KeyError, TypeError, AttributeError):
            continue
    return cache


@dataclass
class TuneResult:
    """The optimum, the history and the held-out comparison."""

    best: dict[str, float]
    default: dict[str, float]
    objective_tuned: float
    history: list[tuple[dict[str, float], float]]
    held_tuned: list[float]
    held_default: list[float]
    on_bound: list[str]
    reused: int


_WORKER_PROBLEM: Problem | None = None


def _worker_init(problem: Problem) -> None:
    global _WORKER_PROBLEM
    _WORKER_PROBLEM = problem


def _worker_objective(values: dict[str, float]) -> float:
    """The tuning objective of ``values`` in a worker process (its own copy of the problem)."""
    import numpy as np

    assert _WORKER_PROBLEM is not None
    return float(np.mean(_WORKER_PROBLEM.scores(values, held_out=False)))


def tune(
    problem: Problem,
    *,
    seed: int = 0,
    budget: int = 200,
    journal: Path | None = None,
    check: Callable[[], None] | None = None,
    workers: int = 1,
) -> TuneResult:
    """Run the optimiser (module docstring) and score the optimum and the default on the held-out seeds.

    ``workers > 1`` evaluates each generation's new candidates in that many processes (spawned, each
    with its own copy of the problem); the optimiser updates once per generation (scipy's
    ``updating="deferred"``) whatever the worker count, so the result does not depend on it.
    """
    import numpy as np
    from scipy.optimize import differential_evolution

    d = len(problem.params)
    pop = POPULATION_PER_PARAM * d
    maxiter = max(budget // pop - 1, 0)
    bounds = [p.bounds for p in problem.params]
    fp = problem.fingerprint()
    cache = read_journal(journal, fp) if journal is not None else {}
    from_journal = set(cache)
    reused = 0
    history: list[tuple[dict[str, float], float]] = []
    out = journal.open("a", encoding="utf-8") if journal is not None else None

    def f(x: np.ndarray) -> float:
        nonlocal reused
        if check is not None:
            check()
        key = tuple(float(v).hex() for v in x)
        if key in cache:
            value = cache[key]
            if key in from_journal:  # counted once: a repeated candidate of this run is not
                reused += 1
                from_journal.discard(key)
        else:
            value = float(np.mean(problem.scores(problem.values(x), held_out=False)))
            cache[key] = value
            if out is not None:
                out.write(_journal_line(fp, x, value))
                out.flush()
        history.append((problem.values(x), value))
        return value

    pool = None
    if workers > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        pool = ProcessPoolExecutor(
            max_workers=workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_worker_init,
            initargs=(problem,),
        )

    def population(func: Callable[[Any], float], xs: Any) -> list[float]:
        """scipy's ``workers`` map: the new candidates of a generation at once, then each in order."""
        xs = [np.asarray(x, dtype=np.float64) for x in xs]
        if pool is not None:
            new = {}
            for x in xs:
                key = tuple(float(v).hex() for v in x)
                if key not in cache and key not in new:
                    new[key] = x
            if check is not None:
                check()
            for (key, x), value in zip(
                new.items(),
                pool.map(_worker_objective, [problem.values(x) for x in new.values()]),
                strict=True,
            ):
                cache[key] = value
                if out is not None:
                    out.write(_journal_line(fp, x, value))
                    out.flush()
        return [f(x) for x in xs]

    x0 = [
        min(max(p.to_search(problem.default[p.key]), lo), hi)
        for p, (lo, hi) in zip(problem.params, bounds, strict=True)
    ]
    try:
        res = differential_evolution(
            f,
            bounds,
            seed=seed,
            popsize=POPULATION_PER_PARAM,
            maxiter=maxiter,
            polish=False,
            tol=0.0,
            atol=0.0,
            x0=np.asarray(x0),
            init="sobol" if pop >= 2 and (pop & (pop - 1)) == 0 else "latinhypercube",
            updating="deferred",
            workers=population,
        )
        # the edges: each parameter at its bounds, the others at the optimum; an edge that scores as
        # well as the optimum means the optimum sits on the range's bound (flagged, and taken if better)
        best_x, best_f = np.array(res.x, dtype=np.float64), float(res.fun)
        on_bound = []
        for i, p in enumerate(problem.params):
            for edge in bounds[i]:
                x = best_x.copy()
                x[i] = edge
                v = f(x)
                if v <= best_f:
                    if p.key not in on_bound:
                        on_bound.append(p.key)
                    if v < best_f:
                        best_x, best_f = x, v
    finally:
        if out is not None:
            out.close()
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    best = problem.values(best_x)
    return TuneResult(
        best=best,
        default=dict(problem.default),
        objective_tuned=best_f,
        history=history,
        held_tuned=problem.scores(best, held_out=True),
        held_default=problem.scores(problem.default, held_out=True),
        on_bound=on_bound,
        reused=reused,
    )


def add_tune_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``testbench tune`` (sets ``func=cmd_tune``)."""
    p = subparsers.add_parser(
        "tune",
        help="tune an estimator's options on some seeds, score them on held-out seeds",
        description=(
            "Search an estimator's options (differential evolution, deterministic for --seed) for the "
            "lowest tilt-based objective on the tuning replicas of one or more experiments, then score the "
            "optimum and the untuned estimator on held-out replicas; write tuned.toml, tune.md, tune.json, "
            "history.png."
        ),
    )
    p.add_argument(
        "experiments", nargs="+", metavar="EXPERIMENT", help="experiment TOML files or shipped names"
    )
    p.add_argument("--estimator", required=True, help="the [estimators.NAME] to tune")
    p.add_argument(
        "--param", action="append", default=[], metavar="KEY=LOW:HIGH[:log]", help="a searched key (repeat)"
    )
    p.add_argument("--seeds", type=int, default=5, metavar="N", help="tuning replicas (default 5)")
    p.add_argument("--holdout", type=int, default=5, metavar="M", help="held-out replicas (default 5)")
    p.add_argument(
        "--objective", default="tilt", help="tilt (default), classes, worst, mix:static=W,low=W,high=W"
    )
    p.add_argument(
        "--budget", type=int, default=200, metavar="EVALS", help="evaluations at most (default 200)"
    )
    p.add_argument("--seed", type=int, default=0, help="optimiser seed (default 0)")
    p.add_argument("--workers", type=int, default=1, metavar="N", help="evaluation processes (default 1)")
    p.add_argument(
        "--duration", type=float, default=None, metavar="S", help="override each experiment's duration"
    )
    p.add_argument("--imu", default=None, metavar="PRESET", help="override each experiment's IMU preset")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--force", action="store_true", help="replace existing outputs")
    p.set_defaults(func=cmd_tune)
    return p


def cmd_tune(args: argparse.Namespace) -> int:
    """``testbench tune``: see the module docstring."""
    import shlex
    import sys

    from testbench.application.tune_outputs import history_png, report, tuned_toml
    from testbench.core.errors import ConfigError
    from testbench.core.outputs import atomic_write, check_dir_output

    if args.budget < 1:
        raise ConfigError("--budget", f"expected at least 1 evaluation, got {args.budget}")
    if args.workers < 1:
        raise ConfigError("--workers", f"expected at least 1, got {args.workers}")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ConfigError("--duration", f"expected a positive duration, got {args.duration}")
    params = [parse_param(t) for t in args.param]
    objective = parse_objective(args.objective)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ConfigError("--out", f"{out} is not a directory")
    check_dir_output(out, OUTPUTS, args.force)
    problem = Problem(
        args.experiments,
        args.estimator,
        params,
        seeds=args.seeds,
        holdout=args.holdout,
        objective=objective,
        duration_s=args.duration,
        imu=args.imu,
    )
    out.mkdir(parents=True, exist_ok=True)
    journal = out / JOURNAL
    result = tune(problem, seed=args.seed, budget=args.budget, journal=journal, workers=args.workers)
    command = "testbench tune " + " ".join(shlex.quote(a) for a in _argv(args))
    text, doc = report(problem, result, command)
    atomic_write(out / "history.png", history_png(result, f"tune {problem.estimator}"))
    atomic_write(out / "tune.json", (json.dumps(doc, indent=1, allow_nan=False) + "\n").encode())
    atomic_write(out / "tuned.toml", tuned_toml(problem.estimator, result.best).encode())
    atomic_write(out / "tune.md", text.encode())
    journal.unlink(missing_ok=True)
    for key in result.on_bound:
        print(
            f"testbench: warning: the optimum of {key} sits on a bound of its range",
            file=sys.stderr,
        )
    print(f"{out / 'tuned.toml'}, {out / 'tune.md'}, {out / 'tune.json'}, {out / 'history.png'}")
    return 0


def _argv(args: argparse.Namespace) -> list[str]:
    a = [*map(str, args.experiments), "--estimator", args.estimator]
    for p in args.param:
        a += ["--param", p]
    a += ["--seeds", str(args.seeds), "--holdout", str(args.holdout), "--objective", args.objective]
    a += ["--budget", str(args.budget), "--seed", str(args.seed)]
    if args.duration is not None:
        a += ["--duration", f"{args.duration:g}"]
    if args.imu is not None:
        a += ["--imu", args.imu]
    return [*a, "--out", str(args.out)]


__all__ = [
    "Objective",
    "Param",
    "Problem",
    "TuneResult",
    "add_tune_parser",
    "cmd_tune",
    "parse_objective",
    "parse_param",
    "read_journal",
    "tune",
]
