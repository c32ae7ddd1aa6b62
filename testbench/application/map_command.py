"""``testbench map``: where adaptation pays -- ACF / CF over motion intensity x IMU grade, with seeds.

The base experiment (default ``experiments/motion_steps.toml``: rate steps and reversals on both
axes with a 0.2 m lever arm) is run at several **motion scales**: every ``rates_deg_s`` and
``accel_deg_s2`` of its ``rate_steps`` profiles is multiplied by the scale (holds and ramp times
unchanged), so tangential acceleration at the IMU grows as the scale and centripetal as its
square. Each scale's physics is simulated once
(:func:`~testbench.simulation.simulator.simulate_truth`); every **IMU preset** and seed then draws
its IMU data from it (:func:`~testbench.simulation.simulator.measure`, bit for bit what
``testbench run`` gives for that seed), and the experiment's own CF and ACF chains run on the raw
gyro. Replica i uses seed = the experiment's seed + i, as ``testbench sweep``.

Writes ``DIR/map.md`` (the tables per ACF, what they show, the command), ``DIR/map.json`` (every
seed's ratio and every cell's interval and verdict) and ``DIR/map.png``
(:mod:`testbench.evaluation.adaptation_map`).
"""

from __future__ import annotations

import argparse
import json
import shlex
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

# Only light imports at module level: the CLI registers this command at start-up, and commands such
# as `testbench info` must not pull in numpy-heavy stages (tests/test_mcap.py). The work imports
# what it needs when it runs.

DEFAULT_CONFIG = "motion_steps"
DEFAULT_SCALES = (0.1, 0.25, 0.5, 0.75, 1.0)
DEFAULT_SEEDS = 5
DEFAULT_DURATION_S = 60.0
OUTPUTS = ("map.md", "map.json", "map.png")


def scaled_table(table: dict[str, Any], scale: float) -> dict[str, Any]:
    """``table`` with every ``rate_steps`` axis's ``rates_deg_s`` and ``accel_deg_s2`` times ``scale``:
    the same timing, every angle, rate and angular acceleration scaled (tangential acceleration at
    the IMU grows as ``scale``, centripetal as ``scale^2``)."""
    from testbench.application.config import apply_overrides
    from testbench.core.errors import ConfigError

    motion = table.get("motion", {})
    overrides = {}
    for axis, prof in motion.items():
        if isinstance(prof, dict) and prof.get("profile") == "rate_steps":
            overrides[f"motion.{axis}.rates_deg_s"] = [float(r) * scale for r in prof.get("rates_deg_s", [])]
            if "accel_deg_s2" in prof:
                overrides[f"motion.{axis}.accel_deg_s2"] = float(prof["accel_deg_s2"]) * scale
    if not overrides:
        raise ConfigError("motion", "testbench map scales rate_steps profiles: the base experiment has none")
    return apply_overrides(table, overrides)


def _chains(config: Any, estimators: Sequence[str] | None = None) -> tuple[str, list[str]]:
    """The CF the map divides by, and the estimators set against it: ``estimators`` (``--estimators``:
    any of the config's, a user's own included) or, by default, the config's ACFs; all on the raw gyro."""
    from testbench.core.errors import ConfigError

    specs = config.estimation.estimators
    cfs = [n for n, s in specs.items() if s.filter == "cf" and s.gyro == "raw"]
    if not cfs:
        raise ConfigError("estimators", "testbench map needs a CF on the raw gyro")
    if estimators:
        unknown = [e for e in estimators if e not in specs]
        if unknown:
            raise ConfigError("--estimators", f"unknown estimator {unknown[0]!r} (known: {', '.join(specs)})")
        off_raw = [e for e in estimators if specs[e].gyro != "raw"]
        if off_raw:
            raise ConfigError(
                f"estimators.{off_raw[0]}.gyro", "testbench map runs estimators on the raw gyro"
            )
        chosen = list(dict.fromkeys(estimators))
    else:
        chosen = [n for n, s in specs.items() if s.filter == "acf" and s.gyro == "raw"]
        if not chosen:
            raise ConfigError("estimators", "testbench map needs an ACF on the raw gyro (or --estimators)")
    return ("cf" if "cf" in cfs else cfs[0]), chosen


def _tilt(spec: Any, gravity: float, rec: Any, warmup_s: float) -> float:
    """Tilt RMSE (deg, frame-free: :mod:`testbench.evaluation.attitude_scores`) of one configured
    chain on one recording's raw data, scored window."""
    from testbench.evaluation.attitude_scores import attitude_scores

    filt = spec.build(gravity)
    res = filt.run(rec.gyro, rec.accel, rec.dt)
    close = getattr(filt, "close", None)
    if callable(close):  # a user's program: its exit is checked
        close()
    return attitude_scores(rec.time, res.quaternion, rec.quaternion, warmup_s=warmup_s).tilt_rmse_deg


def _floor(cf_spec: Any, gravity: float, rec: Any, warmup_s: float, integration: str | None = None) -> float:
    """Tilt RMSE (deg) of the integration floor (``gyro_only``: the raw gyro integrated alone with the
    CF's start and integration rule, or ``integration``) on one recording, scored window."""
    import dataclasses

    from testbench.evaluation.estimators import GYRO_ONLY

    rule = cf_spec.integration if integration is None else integration
    return _tilt(dataclasses.replace(cf_spec, filter=GYRO_ONLY, integration=rule), gravity, rec, warmup_s)


def compute_map(
    config_path: str | Path,
    *,
    scales: Sequence[float] = DEFAULT_SCALES,
    presets: Sequence[str] | None = None,
    seeds: int = DEFAULT_SEEDS,
    duration_s: float | None = DEFAULT_DURATION_S,
    progress: Callable[[int, int], None] | None = None,
    estimators: Sequence[str] | None = None,
) -> list[dict[str, Any]]:
    """One record per (ACF, preset, scale, seed): see
    :func:`testbench.evaluation.adaptation_map.map_cells`; ``presets`` None: every IMU preset;
    ``estimators``: what is set against the CF (default: the config's ACFs). The motion classes of
    a cell (its high share) come from the config's first raw-gyro ACF's thresholds (none: beta 0 and
    the default h, as :mod:`testbench.evaluation.class_scores` does)."""
    import numpy as np

    from testbench.application.config import apply_overrides, config_from_table, read_toml
    from testbench.core.errors import ConfigError
    from testbench.core.paths import resolve_experiment
    from testbench.evaluation.class_scores import classify, truth_alpha
    from testbench.simulation.imu_presets import PRESETS
    from testbench.simulation.simulator import measure, simulate_truth

    presets = PRESETS if presets is None else tuple(presets)
    path = resolve_experiment(config_path)
    base = read_toml(path)
    if duration_s is not None:
        base = apply_overrides(base, {"experiment.duration_s": float(duration_s)})
    records: list[dict[str, Any]] = []
    total, done = len(scales) * len(presets) * seeds, 0
    for scale in scales:
        table = scaled_table(base, float(scale))
        trace = None
        for preset in presets:
            config = config_from_table(apply_overrides(table, {"imu.preset": preset}), base_dir=path.parent)
            if not config.duration_s > config.estimation.warmup_s:  # before any simulation
                raise ConfigError(
                    "--duration",
                    f"{config.duration_s:g} s leaves nothing to score after the warm-up of "
                    f"{config.estimation.warmup_s:g} s (scoring.warmup_s of {path.name})",
                )
            if trace is None:
                trace = simulate_truth(config)  # physics once per scale: it does not depend on the IMU
            cf_name, acf_names = _chains(config, estimators)
            specs = config.estimation.estimators
            beta, h = _class_thresholds(config)
            warmup = config.estimation.warmup_s
            for i in range(seeds):
                seed = config.seed + i
                rec = measure(trace, config.imu, config.physics_rate_hz, seed)
                scored = rec.time >= rec.time[0] + warmup
                alpha_t = truth_alpha(rec.specific_force, config.gravity)[scored]

                cf = _tilt(specs[cf_name], config.gravity, rec, warmup)
                floor = _floor(specs[cf_name], config.gravity, rec, warmup)
                floor_trapezoid = _floor(specs[cf_name], config.gravity, rec, warmup, "trapezoid")
                for acf in acf_names:
                    spec = specs[acf]
                    if spec.filter == "acf":  # its own thresholds
                        beta, h = _acf_thresholds(spec, config.gravity)
                    a = _tilt(spec, config.gravity, rec, warmup)
                    records.append(
                        {
                            "acf": acf,
                            "filter": spec.filter,
                            "cf": cf_name,
                            "preset": preset,
                            "scale": float(scale),
                            "seed": seed,
                            "ratio": a / cf,
                            "acf_tilt_rmse_deg": a,
                            "cf_tilt_rmse_deg": cf,
                            # the integration floor: the raw gyro alone under the CF's integration rule
                            "floor_tilt_rmse_deg": floor,
                            "floor_trapezoid_tilt_rmse_deg": floor_trapezoid,
                            # the gains, so the map can show the comparison is like with like
                            "acf_setup": _setup(spec),
                            "cf_setup": _setup(specs[cf_name]),
                            "alpha_true_max_g": float(np.max(alpha_t)),
                            "high_share": float(np.mean(classify(alpha_t, beta, h) == 2)),
                        }
                    )
                done += 1
                if progress is not None:
                    progress(done, total)
    return records


def _acf_thresholds(spec: Any, gravity: float) -> tuple[float, float]:
    """``beta`` (eq. (11) under the spec's reading) and ``h`` (g) of an ACF spec."""
    import numpy as np

    from filters.gains import accel_beta

    beta = accel_beta(
        np.asarray(spec.accel_noise_std),
        gravity,
        reading=spec.beta_reading,
        k=spec.beta_k,
        accel_bias=np.asarray(spec.accel_bias),
    )
    return float(beta), float(spec.h)


def _class_thresholds(config: Any) -> tuple[float, float]:
    """The motion-class thresholds of a cell: the first raw-gyro ACF's, else beta 0 and the default h."""
    from filters.gains import H_DEFAULT

    for spec in config.estimation.estimators.values():
        if spec.filter == "acf" and spec.gyro == "raw":
            return _acf_thresholds(spec, config.gravity)
    return 0.0, float(H_DEFAULT)


def _setup(spec: Any) -> dict[str, Any]:
    """What a ratio must hold equal between the two filters: the gains and the initial attitude
    (a user's estimator: its callable or command and options)."""
    if not hasattr(spec, "kp"):
        return {
            "filter": spec.filter,
            "options": " ".join(spec.command) if spec.filter == "program" else spec.options,
            "initial": "its own",
        }
    return {"kp": float(spec.kp), "ki": float(spec.ki), "initial": str(spec.initial)}


def _comparison_note(records: Sequence[dict[str, Any]], cf: str) -> list[str]:
    """What keeps each ratio like with like, from the records themselves (gains, data, scoring)."""
    pairs = {(r["acf"], tuple(r["acf_setup"].values()), tuple(r["cf_setup"].values())) for r in records}
    same = all(a == c for _, a, c in pairs)

    def gains(a: tuple[Any, ...], kp: str) -> str:
        if isinstance(a[0], str):  # a user's estimator
            return f"filter {a[0]}, options {a[1]}, initial {a[2]}"
        return f"{kp} {a[0]:g}, ki {a[1]:g}, initial {a[2]}"

    listed = "; ".join(
        f"`{acf}` {gains(a, 'kp_max')} vs `{cf}` {gains(c, 'kp')}" for acf, a, c in sorted(pairs)
    )
    verdict = (
        " -- equal, so the ACF differs from the CF only by its adaptive gain."
        if same
        else " -- NOT equal: the ratio mixes a set-up difference with the adaptation."
    )
    return [
        *_floor_note(records, cf),
        "",
        "Why a ratio measures the adaptation and not the set-up: in each cell both filters run on the "
        "same IMU samples of the same seed (one draw of the preset's whole error model -- whatever "
        "biases, scale factors, misalignment and output chain it has; the `ideal` column has none, so "
        "there the lever-arm acceleration is the only error), scored on the same window against the same "
        f"truth; tilt only (heading is unobservable without a magnetometer). Set-up: {listed}{verdict}",
    ]


def _floor_note(records: Sequence[dict[str, Any]], cf: str) -> list[str]:
    """The integration floor per preset and scale: what the gyro alone gives, integrated like `cf`
    and with the trapezoid rule, beside `cf`'s own tilt RMSE."""
    import numpy as np

    cells: dict[tuple[str, float], list[tuple[float, float, float]]] = {}
    for r in records:
        if "floor_tilt_rmse_deg" in r:
            row = (r["floor_tilt_rmse_deg"], r["floor_trapezoid_tilt_rmse_deg"], r["cf_tilt_rmse_deg"])
            cells.setdefault((r["preset"], r["scale"]), []).append(row)
    if not cells:
        return []
    parts = [
        f"`{p}` x {s:g}: {np.mean([x[0] for x in v]):.3g} / {np.mean([x[1] for x in v]):.3g} "
        f"({np.mean([x[2] for x in v]):.3g})"
        for (p, s), v in sorted(cells.items())
    ]
    return [
        f"Integration floor: tilt RMSE (deg, seed mean) of the raw gyro integrated alone -- no "
        f"accelerometer correction, the same start as `{cf}` (`gyro_only`) -- with `{cf}`'s integration "
        f"rule / with the trapezoid rule, and `{cf}`'s own in brackets: {'; '.join(parts)}. With the "
        "`ideal` IMU the floor is the integration rule's own error (a perfect gyro); an ACF/CF "
        "difference smaller than it can be integration error as much as adaptation (docs/readings.md, "
        "the `integration` reading)."
    ]


def render_map(records: Sequence[dict[str, Any]], command: str, base_name: str) -> tuple[str, dict[str, Any]]:
    """``map.md`` text and the ``map.json`` document."""
    from testbench.evaluation.adaptation_map import findings, map_cells, map_table

    cells = map_cells(records)
    acfs = list(dict.fromkeys(c["acf"] for c in cells))
    cf = records[0]["cf"] if records else "cf"
    lines = [
        "# Where adaptation pays: ACF / CF over motion intensity x IMU grade",
        "",
        f"Regenerate: `{command}`",
        "",
        f"Base experiment `{base_name}`, its rate steps (rates and ramps) scaled by the motion scale (1 = as "
        "shipped); "
        f"each cell: the ACF's tilt RMSE (roll and pitch, scored window) over the CF `{cf}`'s on the same "
        "data, mean over seeds with its 95 % Student-t interval (on log ratio) and where it lies against "
        "1 (tie band +-0.5 %). Below 1: the adaptation pays. The motion intensity is the truth's: the "
        "largest alpha_true = | |f_true|/g - 1 | of the scored window and the share of scored samples in "
        "the high class (alpha_true > h, the ACF's thresholds).",
        "",
        *_comparison_note(records, cf),
        "",
        "![map](map.png)",
    ]
    for acf in acfs:
        lines += ["", f"## `{acf}` / `{cf}`", ""]
        lines += map_table(cells, acf)
        lines += ["", "What it shows:", ""]
        kinds = {r.get("filter", "acf") for r in records if r["acf"] == acf}
        subject = "The ACF" if kinds == {"acf"} else f"`{acf}`"
        lines += [f"- {s}" for s in findings(cells, acf, subject)]
    doc = {"command": command, "base_experiment": base_name, "cells": cells, "records": list(records)}
    return "\n".join(lines) + "\n", doc


def add_map_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``testbench map`` (sets ``func=cmd_map``)."""
    p = subparsers.add_parser(
        "map",
        help="where adaptation pays: ACF/CF tilt RMSE over motion intensity x IMU preset, with seeds",
        description=(
            "Run the base experiment's CF and ACF chains at several motion scales (its rate_steps "
            "rates and ramps multiplied) for every IMU preset and seed; write map.md, map.json and map.png "
            "with the ACF/CF tilt-RMSE ratio, its 95 % interval over seeds and whether it is below, "
            "at or above 1."
        ),
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (map.md, map.json, map.png)")
    p.add_argument("--config", default=DEFAULT_CONFIG, help=f"base experiment (default {DEFAULT_CONFIG})")
    p.add_argument("--seeds", type=int, default=DEFAULT_SEEDS, metavar="N", help="seeds per cell (default 5)")
    p.add_argument(
        "--duration",
        type=float,
        default=DEFAULT_DURATION_S,
        metavar="S",
        help="duration per run (default 60 s)",
    )
    p.add_argument(
        "--scales",
        default=",".join(f"{s:g}" for s in DEFAULT_SCALES),
        metavar="S1,S2",
        help="motion scales (default 0.1,0.25,0.5,0.75,1)",
    )
    p.add_argument("--presets", default="", metavar="P1,P2", help="IMU presets (default: every preset)")
    p.add_argument(
        "--estimators",
        default="",
        metavar="E1,E2",
        help="the config's estimators to set against its CF, your own included (default: its ACFs)",
    )
    p.add_argument("--force", action="store_true", help="replace existing outputs")
    p.set_defaults(func=cmd_map)
    return p


def cmd_map(args: argparse.Namespace) -> int:
    """``testbench map --out DIR``: the map of where adaptation pays."""
    from testbench.core.errors import ConfigError
    from testbench.core.outputs import atomic_write, check_dir_output
    from testbench.evaluation.adaptation_map import map_figure_png
    from testbench.simulation.imu_presets import PRESETS

    try:
        scales = [float(s) for s in args.scales.split(",") if s.strip()]
    except ValueError:
        raise ConfigError("--scales", f"expected numbers separated by commas, got {args.scales!r}") from None
    if not scales or any(not s > 0 for s in scales):
        raise ConfigError("--scales", f"expected positive numbers, got {args.scales!r}")
    presets = [p.strip() for p in args.presets.split(",") if p.strip()] if args.presets else list(PRESETS)
    unknown = [p for p in presets if p not in PRESETS]
    if not presets or unknown:
        raise ConfigError("--presets", f"unknown preset(s) {unknown} (known: {', '.join(PRESETS)})")
    if args.seeds < 1:
        raise ConfigError("--seeds", f"expected at least 1, got {args.seeds}")
    if args.duration is not None and not args.duration > 0:
        raise ConfigError("--duration", f"expected a positive duration, got {args.duration}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ConfigError("--out", f"{out} is not a directory")
    check_dir_output(out, OUTPUTS, args.force)
    estimators = [e.strip() for e in args.estimators.split(",") if e.strip()] or None
    records = compute_map(
        args.config,
        scales=scales,
        presets=presets,
        seeds=args.seeds,
        duration_s=args.duration,
        estimators=estimators,
    )
    command = "testbench map " + " ".join(
        shlex.quote(a)
        for a in (
            "--config", str(args.config), "--seeds", str(args.seeds), "--duration", f"{args.duration:g}",
            "--scales", ",".join(f"{s:g}" for s in scales), "--presets", ",".join(presets), "--out", str(out),
            *(("--estimators", ",".join(estimators)) if estimators else ()),
        )
    )  # fmt: skip
    text, doc = render_map(records, command, Path(str(args.config)).stem)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(
        out / "map.png", map_figure_png(doc["cells"], f"Where adaptation pays ({doc['base_experiment']})")
    )
    atomic_write(out / "map.json", (json.dumps(doc, indent=1, allow_nan=False) + "\n").encode())
    atomic_write(out / "map.md", text.encode())
    print(f"{out / 'map.md'}, {out / 'map.json'}, {out / 'map.png'}")
    return 0
