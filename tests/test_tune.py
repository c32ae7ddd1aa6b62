"""``testbench tune``: it finds what a fine grid finds, on held-out seeds, deterministically, resumably."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from testbench.application.cli import main
from testbench.application.tune import Objective, Param, Problem, parse_objective, parse_param, tune
from testbench.core.errors import ConfigError
from testbench.core.paths import experiments_dir

DURATION = 40.0


@pytest.fixture(scope="module")
def bad_cf(tmp_path_factory) -> Path:
    """motion_steps with a deliberately bad CF gain (kp = 0.02 rad/s: the accelerometer barely corrects)."""
    text = (experiments_dir() / "motion_steps.toml").read_text()
    text = text.replace(
        '[estimators.cf]\nfilter = "cf"\ngyro = "raw"',
        '[estimators.cf]\nfilter = "cf"\ngyro = "raw"\nkp = 0.02',
    )
    assert "kp = 0.02" in text
    path = tmp_path_factory.mktemp("tune") / "bad_cf.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def problem(bad_cf) -> Problem:
    return Problem(
        [bad_cf], "cf", [Param("kp", 0.01, 30.0, log=True)], seeds=2, holdout=3, objective=Objective("tilt"),
        duration_s=DURATION,
    )  # fmt: skip


def test_tune_recovers_a_fine_grid_searchs_best_on_held_out_seeds(problem) -> None:
    """From kp = 0.02, a 40-evaluation tune reaches a held-out tilt RMSE within 5 % of the best of a
    61-point log grid (chosen on the same tuning seeds, judged on the same held-out ones)."""
    result = tune(problem, seed=0, budget=40)
    assert len(result.history) <= 40 + 2  # the budget, then both ends of the range
    grid = np.logspace(-2, np.log10(30.0), 61)
    tuning = [np.mean(problem.scores({"kp": kp}, held_out=False)) for kp in grid]
    kp_grid = float(grid[int(np.argmin(tuning))])
    held_grid = float(np.mean(problem.scores({"kp": kp_grid}, held_out=True)))
    held_tuned = float(np.mean(result.held_tuned))
    assert held_tuned <= 1.05 * held_grid, (result.best, kp_grid, held_tuned, held_grid)
    assert held_tuned < 0.8 * float(np.mean(result.held_default))  # the bad gain was bad
    assert result.default == {"kp": 0.02} and not result.on_bound


def test_a_seed_identical_rerun_gives_identical_gains_and_a_journal_resumes(problem, tmp_path) -> None:
    a = tune(problem, seed=3, budget=30)
    b = tune(problem, seed=3, budget=30)
    assert a.best == b.best and a.held_tuned == b.held_tuned  # bit for bit
    journal = tmp_path / "tune.journal.jsonl"
    first = tune(problem, seed=3, budget=30, journal=journal)
    assert first.best == a.best and first.reused == 0
    lines = journal.read_text().splitlines()
    journal.write_text("\n".join(lines[:-3] + ["{torn"]) + "\n")  # a stop mid-write: the last lines lost
    again = tune(problem, seed=3, budget=30, journal=journal)
    assert again.best == a.best and again.reused == len(lines) - 3
    # processes do not change the result (the generation is evaluated at once, updated once)
    assert tune(problem, seed=3, budget=30, workers=2).best == a.best


def test_an_optimum_on_a_bound_is_flagged(bad_cf) -> None:
    p = Problem(
        [bad_cf], "cf", [Param("kp", 0.005, 0.05, log=True)], seeds=1, holdout=2, objective=Objective("tilt"),
        duration_s=DURATION,
    )  # fmt: skip
    assert tune(p, seed=0, budget=20).on_bound == ["kp"]  # the best gain is far above 0.05


def test_objectives_from_per_class_scores() -> None:
    class S:
        tilt_rmse_deg = 2.0
        class_samples = {"static": 10, "low": 5, "high": 0}
        class_tilt_rmse_deg = {"static": 1.0, "low": 3.0, "high": float("nan")}

    assert parse_objective("tilt")(S()) == 2.0
    assert parse_objective("classes")(S()) == 2.0  # the empty high class is not counted
    assert parse_objective("worst")(S()) == 3.0
    assert parse_objective("mix:static=1,low=3")(S()) == pytest.approx(2.5)


@pytest.mark.parametrize(
    "text", ["kp", "kp=1", "kp=2:1", "kp=0:1:log", "kp=a:b", "kp=1:2:lin", "=1:2", "kp=nan:1"]
)
def test_bad_params_are_refused(text) -> None:
    with pytest.raises(ConfigError):
        parse_param(text)


@pytest.mark.parametrize("text", ["best", "mix:", "mix:high=-1", "mix:fast=1", "mix:low=0"])
def test_bad_objectives_are_refused(text) -> None:
    with pytest.raises(ConfigError):
        parse_objective(text)


@pytest.mark.parametrize(
    ("args", "names"),
    [
        (["--estimator", "nope", "--param", "kp=0.1:10:log"], "no estimator 'nope'"),
        (["--estimator", "cf", "--param", "color=0.1:10"], "'color' is not a numeric option"),
        (["--estimator", "cf", "--param", "kp=0.1:10:log", "--holdout", "0"], "--holdout"),
        (["--estimator", "cf", "--param", "kp=0.1:10:log", "--budget", "0"], "--budget"),
    ],
)
def test_cli_bad_input_exits_2_and_writes_nothing(bad_cf, tmp_path, capsys, args, names) -> None:
    out = tmp_path / "out"
    code = main(["tune", str(bad_cf), *args, "--duration", "30", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and names in err[0], err
    assert not out.exists()


def test_cli_writes_the_snippet_the_report_and_the_history(bad_cf, tmp_path) -> None:
    out = tmp_path / "out"
    argv = ["tune", str(bad_cf), "--estimator", "cf", "--param", "kp=0.01:30:log", "--seeds", "1"]
    argv += ["--holdout", "2", "--budget", "20", "--duration", "30", "--out", str(out)]
    assert main(argv) == 0
    assert sorted(p.name for p in out.iterdir()) == ["history.png", "tune.json", "tune.md", "tuned.toml"]
    doc = json.loads((out / "tune.json").read_text())
    snippet = (out / "tuned.toml").read_text()
    assert snippet == f"[estimators.cf]\nkp = {doc['tuned']['kp']!r}\n"
    assert "95 % interval" in (out / "tune.md").read_text()
    assert (out / "history.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the snippet in an experiment gives the tuned gain's held-out numbers (the bench runs what was tuned)
    import tomllib

    assert tomllib.loads(snippet)["estimators"]["cf"]["kp"] == doc["tuned"]["kp"]
    assert main(argv) == 2  # outputs exist: --force needed


def test_peer_params_are_config_keys_and_searchable(bad_cf) -> None:
    """A peer's constructor settings are its ``params`` table (validated); tune reads the library
    default of a key the table does not set and searches it as ``params.<key>``."""
    from testbench.application.config import apply_overrides, config_from_table, read_toml, with_peers
    from testbench.application.tune import _spec_value
    from testbench.application.tune_outputs import tuned_toml

    table = with_peers(read_toml(bad_cf))
    spec = config_from_table(table, base_dir=bad_cf.parent).estimation.estimators["mahony"]
    assert _spec_value(spec, "params.k_P") == 1.0 and _spec_value(spec, "params.gain") is None
    spec = config_from_table(
        apply_overrides(table, {"estimators.mahony.params.k_P": 2.5}), base_dir=bad_cf.parent
    ).estimation.estimators["mahony"]
    assert _spec_value(spec, "params.k_P") == 2.5 and spec.build(9.8).params == {"k_P": 2.5}
    for bad, key in (
        ({"estimators.mahony.params.k_X": 1.0}, "estimators.mahony.params.k_X"),
        ({"estimators.mahony.params.k_P": -1.0}, "estimators.mahony.params.k_P"),
        ({"estimators.cf.params.k_P": 1.0}, "estimators.cf.params"),
    ):
        with pytest.raises(ConfigError) as err:
            config_from_table(apply_overrides(table, bad), base_dir=bad_cf.parent)
        assert err.value.key == key
    assert tuned_toml("mahony", {"params.k_P": 0.5, "params.k_I": 0.01}) == (
        "[estimators.mahony]\nparams = { k_P = 0.5, k_I = 0.01 }\n"
    )
    p = Problem(
        [bad_cf], "madgwick", [Param("params.gain", 0.001, 1.0, log=True)], seeds=1, holdout=1,
        objective=Objective("tilt"), duration_s=30.0, peers=True,
    )  # fmt: skip
    assert p.default == {"params.gain": 0.033}
    a, b = p.scores({"params.gain": 0.001}, held_out=False), p.scores({"params.gain": 0.3}, held_out=False)
    assert a != b  # the setting reaches the filter


def test_peer_param_defaults_are_the_libraries_own() -> None:
    import inspect

    import ahrs.filters as af

    from testbench.evaluation.estimators import PEER_PARAMS
    from testbench.evaluation.peers import FUSION_SETTINGS

    sig = inspect.signature(af.Mahony.__init__).parameters
    assert PEER_PARAMS["mahony"] == {"k_P": sig["k_P"].default, "k_I": sig["k_I"].default}
    assert PEER_PARAMS["madgwick"] == {"gain": af.Madgwick().gain}
    assert PEER_PARAMS["ekf"] == dict(
        zip(("var_gyr", "var_acc"), map(float, af.EKF().noises[:2]), strict=True)
    )
    assert PEER_PARAMS["fusion"] == {k: FUSION_SETTINGS[k] for k in PEER_PARAMS["fusion"]}
