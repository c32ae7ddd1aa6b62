"""The outputs of ``testbench tune`` (:mod:`testbench.application.tune`): the snippet, the report and
the history figure."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from testbench.application.tune import Problem, TuneResult


def tuned_toml(estimator: str, best: Mapping[str, float]) -> str:
    """The ``[estimators.NAME]`` keys of the optimum (``options.k`` / ``params.k`` as inline tables)."""
    tables = ("options", "params")
    plain = {k: v for k, v in best.items() if k.split(".", 1)[0] not in tables}
    lines = [f"[estimators.{estimator}]"]
    lines += [f"{k} = {v!r}" for k, v in plain.items()]
    for t in tables:
        sub = {k[len(t) + 1 :]: v for k, v in best.items() if k.startswith(t + ".")}
        if sub:
            lines.append(f"{t} = {{ " + ", ".join(f"{k} = {v!r}" for k, v in sub.items()) + " }")
    return "\n".join(lines) + "\n"


def report(problem: Problem, result: TuneResult, command: str) -> tuple[str, dict[str, Any]]:
    """``tune.md`` and ``tune.json``."""
    from testbench.evaluation.formatting import fmt, markdown_table
    from testbench.evaluation.statistics import summarize

    st, sd = summarize(result.held_tuned), summarize(result.held_default)
    diff = summarize([a - b for a, b in zip(result.held_tuned, result.held_default, strict=True)])
    if diff.n > 1 and diff.ci_high < 0:
        verdict = "better than the untuned default (95 % interval of the paired difference below 0)"
    elif diff.n > 1 and diff.ci_low > 0:
        verdict = "worse than the untuned default on the held-out seeds (interval above 0): over-fitted?"
    else:
        verdict = "not distinguishable from the untuned default on the held-out seeds"
    ci = lambda s: f"[{fmt(s.ci_low, 4)}, {fmt(s.ci_high, 4)}]" if s.n > 1 else "n/a"  # noqa: E731
    lines = [
        f"# Tuning `{problem.estimator}`",
        "",
        f"Command: `{command}`",
        "",
        f"Experiments: {', '.join(f'`{e.name}`' for e in problem.experiments)}; tuned on replicas "
        f"0..{problem.seeds - 1}, held out {problem.seeds}..{problem.seeds + problem.holdout - 1} (seed = "
        f"experiment seed + replica). Objective `{problem.objective.text}` (tilt RMSE, deg; lower is "
        f"better), {len(result.history)} evaluations ({result.reused} read back from a journal).",
        "",
        *markdown_table(
            ["option", "untuned", "tuned", "range"],
            [
                [
                    f"`{p.key}`",
                    fmt(result.default[p.key], 4),
                    fmt(result.best[p.key], 4),
                    f"{p.low:g} .. {p.high:g}" + (" (log)" if p.log else ""),
                ]
                for p in problem.params
            ],
        ),
        "",
        *markdown_table(
            ["held-out objective (deg)", "mean", "95 % interval", "n"],
            [
                ["tuned", fmt(st.mean, 4), ci(st), str(st.n)],
                ["untuned", fmt(sd.mean, 4), ci(sd), str(sd.n)],
                ["tuned - untuned (paired)", fmt(diff.mean, 4), ci(diff), str(diff.n)],
            ],
        ),
        "",
        f"The tuned `{problem.estimator}` is {verdict}. On the tuning replicas the optimum scores "
        f"{fmt(result.objective_tuned, 4)}.",
    ]
    for key in result.on_bound:
        lines += [
            "",
            f"**Warning:** the optimum of `{key}` sits on a bound of its range: widen `--param {key}=...`.",
        ]
    lines += ["", "Include `tuned.toml` in an experiment (its keys replace the estimator's).", ""]
    doc = {
        "estimator": problem.estimator,
        "experiments": [e.name for e in problem.experiments],
        "objective": problem.objective.text,
        "params": [{"key": p.key, "low": p.low, "high": p.high, "log": p.log} for p in problem.params],
        "seeds": problem.seeds,
        "holdout": problem.holdout,
        "default": result.default,
        "tuned": result.best,
        "objective_tuned": result.objective_tuned,
        "held_out": {"tuned": result.held_tuned, "default": result.held_default},
        "on_bound": result.on_bound,
        "history": [{"values": v, "objective": o} for v, o in result.history],
    }
    return "\n".join(lines), doc


def history_png(result: TuneResult, title: str) -> bytes:
    """The objective of every evaluation and the best so far."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    y = np.array([o for _, o in result.history])
    fig, ax = plt.subplots(figsize=(7, 3.5), dpi=110)
    ax.plot(np.arange(1, y.size + 1), y, ".", ms=3, color="0.6", label="evaluation")
    ax.plot(np.arange(1, y.size + 1), np.minimum.accumulate(y), "-", color="C0", label="best so far")
    ax.set_xlabel("evaluation")
    ax.set_ylabel("objective (tilt RMSE, deg)")
    if y.size and np.all(y > 0):
        ax.set_yscale("log")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    plt.close(fig)
    return buf.getvalue()


__all__ = ["history_png", "report", "tuned_toml"]
