"""``sweep.md``: per experiment and grid point, the statistics of every metric over the seeds and each
claim of the paper with the share of seeds in which it holds; a function of ``sweep.csv`` alone."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from testbench.application.sweep_table import (
    GRID_PREFIX,
    Cell,
    Row,
    claim_shares,
    group_rows,
    metric_columns,
)
from testbench.core.results import RAW
from testbench.evaluation.formatting import fmt, fmt_share, markdown_table
from testbench.evaluation.metrics import DEFAULT_ROLES, GYRO_AXES
from testbench.evaluation.paper import ANGLES, ROLE_LABELS, TIE_REL, Term, row_values
from testbench.evaluation.statistics import CONFIDENCE, Summary, summarize


def _fmt(x: float) -> str:
    """5 significant figures: positional (as in ``report.md``) from 1e-5 to 1e6, else exponent."""
    if not math.isfinite(x):
        return "n/a"
    if x == 0.0 or 1e-5 <= abs(x) < 1e6:
        return fmt(x)
    return f"{x:.4e}"


def _ci(s: Summary) -> str:
    return f"[{_fmt(s.ci_low)}, {_fmt(s.ci_high)}]"


def _mean_table(
    group: Sequence[Row], first: str, keys: Sequence[str], quantity: str, roles: Sequence[str]
) -> list[str]:
    """Mean and confidence interval of ``quantity`` over the group's seeds: a row per key, a column
    per role (the roles' default streams, :data:`~testbench.evaluation.metrics.DEFAULT_ROLES`)."""
    rows = []
    for key in keys:
        cells = [key]
        for role in roles:
            s = summarize(row_values(r)(Term(quantity, role, key)) for r in group)
            cells.append(f"{_fmt(s.mean)} {_ci(s)}" if s.n else "n/a")
        rows.append(cells)
    return markdown_table([first, *(ROLE_LABELS[r] for r in roles)], rows)


#: The frame-free scores in ``sweep.md`` (column under ``attitude.<estimator>.``, label).
FRAME_FREE = (
    ("scores.tilt_rmse_deg", "tilt RMSE (deg)"),
    ("scores.tilt_max_deg", "tilt max (deg)"),
    ("heading_drift_deg_per_s", "heading drift (deg/s)"),
)


def _frame_free_table(group: Sequence[Row], roles: Sequence[str]) -> list[str]:
    """Mean and confidence interval of the frame-free scores (tilt, heading drift) of each role's
    estimator over the group's seeds (:mod:`testbench.evaluation.attitude_scores`)."""

    def number(v: Cell) -> float | None:
        return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else None

    rows = []
    for col, label in FRAME_FREE:
        cells = [label]
        for role in roles:
            s = summarize(number(r.get(f"attitude.{DEFAULT_ROLES[role]}.{col}")) for r in group)
            cells.append(f"{_fmt(s.mean)} {_ci(s)}" if s.n else "n/a")
        rows.append(cells)
    return markdown_table(["score", *(ROLE_LABELS[r] for r in roles)], rows)


def group_title(name: str, grid: Mapping[str, Cell]) -> str:
    """``swing (estimators.cf.kp = 1)``: an experiment and its grid values."""
    label = ", ".join(f"{k[len(GRID_PREFIX) :]} = {v}" for k, v in grid.items())
    return f"{name} ({label})" if label else name


def render_markdown(rows: Sequence[Mapping[str, Cell]], *, title: str = "sweep", source: str = "") -> str:
    """``sweep.md`` from the rows of ``sweep.csv`` (as
    :func:`~testbench.application.sweep_table.read_csv_text` returns them)."""
    groups = group_rows(rows)
    experiments = list(dict.fromkeys(str(r["experiment"]) for r in rows))
    grid_cols = [c for c in (rows[0] if rows else {}) if c.startswith(GRID_PREFIX)]
    replicas = max((len(g) for _, g in groups), default=0)
    conf = f"{100 * CONFIDENCE:g} %"
    lines = [f"# Monte Carlo sweep: {title}", ""]
    if source:
        lines.append(f"- Config: `{source}`")
    lines += [
        f"- Experiments: {', '.join(experiments)}; {len(groups)} experiment/grid-point groups, "
        f"{replicas} replicas each, {len(rows)} runs.",
        "- Seeds: replica i of an experiment runs with seed = base + i, base = the experiment's "
        "configured seed (or --seed); every row of `sweep.csv` is re-created by "
        "`testbench run CONFIG --seed <seed>` with the row's grid values.",
    ]
    for name in experiments:
        s = sorted({int(r["seed"]) for r in rows if r["experiment"] == name})  # type: ignore[arg-type]
        lines.append(f"  - {name}: seeds {s[0]} .. {s[-1]}")
    if grid_cols:
        lines.append(
            "- Grid: "
            + "; ".join(
                f"`{c[len(GRID_PREFIX) :]}` = {', '.join(dict.fromkeys(str(r[c]) for r in rows))}"
                for c in grid_cols
            )
        )
    lines += [
        f"- Statistics over the replicas of a group: mean, sample standard deviation (n - 1) and the "
        f"{conf} confidence interval of the mean (Student t, n - 1 degrees of freedom).",
        f"- Claims are checked on every run as in `report.md`: `a < b` holds when a is smaller by more "
        f'than {100 * TIE_REL:g} % (within that it is a tie, not a hold). "Share" is the share of '
        f"seeds where the claim holds, with its {conf} Wilson interval; a claim is marked as holding "
        'when it holds in more than half of the seeds. "a - b" is the mean paired difference over '
        'the seeds with its confidence interval; "in most seeds" is the verdict (holds, fails, '
        "tie) of more than half of the seeds, else mixed. Heading is listed but not judged: without a "
        "magnetometer it is unobservable and its error is gyro drift.",
        f"- Roles: RLS = `{DEFAULT_ROLES['rls']}`, RW-RLS = `{DEFAULT_ROLES['rwrls']}`, raw = `{RAW}`, "
        f"CF = `{DEFAULT_ROLES['cf']}`, ACF = `{DEFAULT_ROLES['acf']}` (the paper's RW-RLS -> ACF).",
        "",
        "## Summary: claims in most seeds",
        "",
    ]
    shares = {key: claim_shares(g) for key, g in groups}
    for (name, gp), g in groups:
        grid = {c: g[0].get(c) for c in grid_cols}
        judged = [s for s in shares[name, gp] if s.judged]
        held = [s.brief() for s in judged if s.most]
        not_held = [s.brief() for s in judged if not s.most]
        lines.append(f"- **{group_title(name, grid)}**")
        lines.append(f"  - holds in most seeds: {'; '.join(held) if held else 'none'}")
        lines.append(f"  - does not hold in most seeds: {'; '.join(not_held) if not_held else 'none'}")
    lines.append("")
    for (name, gp), g in groups:
        grid = {c: g[0].get(c) for c in grid_cols}
        lines += [f"## {group_title(name, grid)}", "", f"{len(g)} runs.", "", "### Claims of the paper", ""]
        table = []
        for s in shares[name, gp]:
            mark = {"holds": "**holds**", "fails": "fails", "tie": "tie (no gain)"}.get(s.outcome, s.outcome)
            mark += "" if s.judged else " (not judged)"
            table.append(
                [
                    s.claim.full_statement,
                    s.key,
                    str(s.holds),
                    str(s.fails),
                    str(s.ties),
                    f"{fmt_share(s.share)} [{fmt_share(s.share_low)}, {fmt_share(s.share_high)}]",
                    f"{_fmt(s.diff.mean)} {_ci(s.diff)}",
                    mark,
                ]
            )
        lines += markdown_table(
            [
                "claim",
                "on",
                "holds",
                "fails",
                "ties",
                f"share ({conf} CI)",
                f"a - b ({conf} CI)",
                "in most seeds",
            ],
            table,
        )
        lines += ["", f"### Gyro RMSE (rad/s): mean and {conf} CI", ""]
        lines += _mean_table(g, "axis", GYRO_AXES, "gyro_rmse", (RAW, "rls", "rwrls"))
        lines += ["", f"### Frame-free scores (tilt, heading drift): mean and {conf} CI", ""]
        lines += _frame_free_table(g, ("cf", "acf"))
        lines += ["", f"### Mean attitude error (deg, estimate - truth): mean and {conf} CI", ""]
        lines += _mean_table(g, "angle", ANGLES, "attitude_mean_error", ("cf", "acf"))
        lines += ["", "### Every metric", ""]
        all_rows = []
        for col in metric_columns(g):
            s = summarize(r.get(col) for r in g)  # type: ignore[misc]
            all_rows.append([f"`{col}`", str(s.n), _fmt(s.mean), _fmt(s.std), _ci(s)])
        lines += markdown_table(["metric", "n", "mean", "std", f"{conf} CI"], all_rows)
        lines.append("")
    return "\n".join(lines)
