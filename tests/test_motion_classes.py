"""The motion-class experiments (issue 11): each spends >= 5 % of its scored samples in every ACF class it
targets, stays within what the table can do, and an over-limit variant is refused.

The class statistic is recomputed here from the recorded accelerometer, ``alpha = | |a|/g - 1 |``
(eq. (10)), and the classes from the estimator's own beta and h, so the share test does not rest on the
filter's bookkeeping alone. Quick variants keep the shares of the full runs (cycles are repeated, or the
experiment is short anyway); the full-length runs are in the slow tier.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from filters.gains import accel_beta
from testbench.application.cli import main
from testbench.application.config import load_config, load_suite
from testbench.application.pipeline import Timings
from testbench.application.runner import compute_run
from testbench.core.errors import ProfileError
from testbench.core.paths import experiments_dir
from testbench.evaluation.metrics import MOTION_CLASS_NAMES, score_run
from testbench.simulation.motion_profiles import rate_steps
from testbench.simulation.simulator import simulate_truth

pytestmark = pytest.mark.numeric

MIN_SHARE = 0.05

#: experiment -> (classes it targets, duration of the quick variant in s or None for the full run)
TARGETS = {
    "motion_steps": (("static", "low", "high"), 20.0 + 2 * 17.222),
    "motion_aggressive": (("low", "high"), 60.0),
    "vibration": (("static", "low", "high"), None),
    "mission": (("static", "low", "high"), None),
}
QUICK = ("motion_steps", "motion_aggressive")


def _shares(name: str, duration: float | None) -> tuple[dict[str, float], dict[str, object]]:
    cfg = load_config(experiments_dir() / f"{name}.toml", duration_s=duration)
    run, _ = compute_run(cfg, Timings())
    rec = run.recording
    track = run.estimates["acf"]
    scored = rec.time >= rec.time[0] + cfg.estimation.warmup_s
    # eq. (10) from the recorded accelerometer, independently of the filter
    alpha = np.abs(np.linalg.norm(rec.accel, axis=1) / cfg.gravity - 1.0)
    np.testing.assert_allclose(np.asarray(track.alpha), alpha, rtol=1e-9, atol=1e-12)
    spec = cfg.estimation.estimators["acf"]
    beta = accel_beta(
        spec.accel_noise_std,
        cfg.gravity,
        reading=spec.beta_reading,
        k=spec.beta_k,
        accel_bias=spec.accel_bias,
    )
    h = spec.h
    a = alpha[scored]
    mine = {"static": np.mean(a <= beta), "low": np.mean((a > beta) & (a <= h)), "high": np.mean(a > h)}
    theirs = score_run(run)["attitude"]["acf"]["motion_class_fraction"]
    for k in MOTION_CLASS_NAMES:
        assert theirs[k] == pytest.approx(mine[k], abs=1e-12), (name, k, theirs, mine)
    # the table followed its reference: it did what was asked, within what it can do
    lag = np.max(np.abs(rec.joint_angle - rec.joint_reference))
    return mine, {"lag_rad": lag, "beta": beta}


def _check(name: str, duration: float | None) -> None:
    targets, _ = TARGETS[name]
    shares, info = _shares(name, duration)
    for c in targets:
        assert shares[c] >= MIN_SHARE, f"{name}: {c} class share {shares[c]:.3f} < {MIN_SHARE} ({shares})"
    assert info["lag_rad"] < np.radians(0.5), (name, np.degrees(info["lag_rad"]))


@pytest.mark.parametrize("name", QUICK)
def test_quick_variant_keeps_its_class_shares(name: str) -> None:
    _check(name, TARGETS[name][1])


@pytest.mark.slow
@pytest.mark.parametrize("name", list(TARGETS))
def test_full_experiment_class_shares(name: str) -> None:
    _check(name, None)


def test_suite_runs_the_whole_set() -> None:
    suite = load_suite(experiments_dir() / "motion_classes.toml")
    assert [e.name for e in suite.experiments] == list(TARGETS)
    for e in suite.experiments:
        assert "acf" in e.estimation.estimators and "cf" in e.estimation.estimators
        assert e.description and "issue 11" in e.description


# ------------------------------------------------------------------------------------ feasibility


def _over_limit(tmp_path: Path, replace: tuple[str, str]) -> Path:
    text = (experiments_dir() / "motion_aggressive.toml").read_text()
    assert replace[0] in text
    path = tmp_path / "over.toml"
    path.write_text(text.replace(*replace))
    return path


@pytest.mark.parametrize(
    ("replace", "what"),
    [
        (("rates_deg_s = [290.0, -290.0]", "rates_deg_s = [310.0, -310.0]"), "servo rate"),
        (("accel_deg_s2 = 950.0", "accel_deg_s2 = 1050.0"), "servo acceleration"),
    ],
)
def test_over_limit_variant_is_refused(tmp_path: Path, replace: tuple[str, str], what: str) -> None:
    cfg = load_config(_over_limit(tmp_path, replace), duration_s=5.0)
    with pytest.raises(ProfileError) as err:
        simulate_truth(cfg)
    assert err.value.key == "motion.main" and what in str(err.value)


def test_over_limit_pitch_range_is_refused(tmp_path: Path) -> None:
    path = _over_limit(tmp_path, ("amplitude_deg = 75.0", "amplitude_deg = 95.0"))
    cfg = load_config(path, duration_s=5.0)
    with pytest.raises(ProfileError) as err:
        simulate_truth(cfg)
    assert err.value.key == "motion.pitch"


def test_cli_refuses_over_limit_with_exit_2_and_no_output(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _over_limit(tmp_path, ("rates_deg_s = [290.0, -290.0]", "rates_deg_s = [310.0, -310.0]"))
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out)]) == 2
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "motion.main" in lines[0] and "servo rate" in lines[0], lines
    assert not out.exists() or not any(out.iterdir())


# ----------------------------------------------------------------------------- rate_steps profile


def test_rate_steps_is_exactly_integrated_and_limited() -> None:
    deg = np.pi / 180
    p = rate_steps((120 * deg, -120 * deg, 0.0, 200 * deg, -200 * deg), (0.4, 0.4, 1.0, 0.1, 0.1), 900 * deg)
    t = np.arange(0.0, 6.0, 1e-4)
    angle, rate, accel = p.evaluate(t)
    assert np.max(np.abs(rate)) == pytest.approx(200 * deg, rel=1e-12)
    assert np.max(np.abs(accel)) == pytest.approx(900 * deg, rel=1e-12)
    assert set(np.round(np.unique(np.abs(accel)) / deg, 6)) <= {0.0, 900.0}
    # angle is the integral of rate, rate the integral of accel (trapezoid on a fine grid)
    np.testing.assert_allclose(np.diff(angle), 0.5 * (rate[1:] + rate[:-1]) * 1e-4, atol=1e-7)
    np.testing.assert_allclose(np.diff(rate), 0.5 * (accel[1:] + accel[:-1]) * 1e-4, atol=1e-1 * deg)
    # [+r, -r, 0] with equal holds returns to the start angle; peak excursion r h + r^2/a
    assert angle[-1] == pytest.approx(0.0, abs=1e-12)
    a = 900 * deg
    peaks = [r * hold + r * r / a for r, hold in ((120 * deg, 0.4), (200 * deg, 0.1))]
    assert np.max(angle) == pytest.approx(max(peaks), rel=1e-6)
    assert np.max(angle[t < 1.6]) == pytest.approx(peaks[0], rel=1e-6)
    assert rate[-1] == 0.0 and accel[-1] == 0.0
