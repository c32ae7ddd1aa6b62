"""Error statistics per motion class (testbench/evaluation/class_scores.py), their report table and
the figure aids of issue 11 (class shares and kp axis of the ACF diagnostics, coincident lines).

The run below is built by hand: its true specific force is g, 1.1 g and 1.5 g in three known
segments (classes static, low, high with beta from sigma = 0.0066 m/s^2 and h = 0.3 g), and each
estimator's roll/pitch error is a known constant per segment, so every per-class number is known
without the code under test.
"""

from __future__ import annotations

import json

import matplotlib.pyplot as plt
import numpy as np
import pytest

from filters.conventions import STANDARD_GRAVITY, euler_to_quat
from testbench.core.results import EstimateTrack, RunResult
from testbench.core.samples import Recording
from testbench.evaluation.class_scores import CLASS_NAMES, class_scores, classify, truth_classes
from testbench.evaluation.figures import acf_diagnostics_figure, coincident_pairs
from testbench.evaluation.metrics import DEFAULT_ROLES, score_run
from testbench.evaluation.report_tables import class_table

pytestmark = pytest.mark.numeric

G = STANDARD_GRAVITY
DEG = np.pi / 180.0
RATE = 20.0
SIGMA = 0.0066
#: samples per segment: warm-up (static), static, low, high
SEG = (40, 100, 60, 30)
N = sum(SEG)
WARMUP = SEG[0] / RATE


def _track(name: str, kind: str, truth: np.ndarray, err_deg: np.ndarray, kp: np.ndarray) -> EstimateTrack:
    return EstimateTrack(
        name=name,
        filter=kind,
        gyro_source="raw",
        quaternion=euler_to_quat(truth + err_deg * DEG),
        bias=np.zeros((N, 3)),
        kp=kp,
        alpha=np.full(N, 1e-3),
        motion_class=np.ones(N, dtype=np.int8) if kind == "acf" else np.full(N, -1, dtype=np.int8),
    )


def hand_run() -> RunResult:
    t_ns = (np.arange(N) * (1e9 / RATE)).astype(np.int64)
    norm = np.concatenate([np.full(SEG[0] + SEG[1], 1.0), np.full(SEG[2], 1.1), np.full(SEG[3], 1.5)]) * G
    truth = np.zeros((N, 3))
    truth[:, 0] = 3.0 * DEG
    rec = Recording(
        time_ns=t_ns,
        quaternion=euler_to_quat(truth),
        body_rate=np.zeros((N, 3)),
        specific_force=np.column_stack([np.zeros(N), np.zeros(N), norm]),
        joint_angle=np.zeros((N, 2)),
        joint_rate=np.zeros((N, 2)),
        joint_reference=np.zeros((N, 2)),
        gyro=np.zeros((N, 3)),
        accel=np.column_stack([np.zeros(N), np.zeros(N), norm]),
        metadata={
            "experiment": "hand",
            "seed": "1",
            "config_json": json.dumps({"simulation": {"gravity_m_s2": G}}),
        },
    )
    seg_err = lambda a, b, c: np.repeat([30.0, a, b, c], SEG)  # noqa: E731  (30 deg in the warm-up)
    cf_err = np.column_stack([seg_err(0.1, 0.2, 0.3), seg_err(-0.1, -0.2, -0.3), np.zeros(N)])
    acf_err = np.column_stack([seg_err(0.1, 0.1, 0.05), seg_err(0.0, 0.1, 0.05), np.zeros(N)])
    kp_max = 1.66145
    acf_kp = np.repeat([kp_max, kp_max, 0.6 * kp_max, 0.0], SEG)
    estimates = {
        "cf": _track("cf", "cf", truth, cf_err, np.full(N, kp_max)),
        "acf": _track("acf", "acf", truth, acf_err, acf_kp),
    }
    spec = {
        "acf": {
            "filter": "acf",
            "accel_noise_std": [SIGMA] * 3,
            "h": 0.3,
            "kp": kp_max,
            "beta_reading": "variance_g2",
        },
        "cf": {"filter": "cf", "kp": kp_max},
    }
    return RunResult(
        recording=rec,
        denoised={},
        estimates=estimates,
        settings={"warmup_s": repr(WARMUP), "estimators": json.dumps(spec)},
    )


def test_classify_is_rules_1_to_3_with_closed_upper_bounds() -> None:
    beta, h = 1e-3, 0.3
    alpha = np.array([0.0, beta, np.nextafter(beta, 1.0), 0.1, h, np.nextafter(h, 1.0), 2.0])
    np.testing.assert_array_equal(classify(alpha, beta, h), [0, 0, 1, 1, 1, 2, 2])


def test_truth_classes_of_the_hand_run() -> None:
    run = hand_run()
    cls, beta, h = truth_classes(run, "acf")
    assert beta == pytest.approx(3 * (SIGMA / G) ** 2, rel=1e-12) and h == 0.3
    np.testing.assert_array_equal(cls, np.repeat([0, 0, 1, 2], SEG))


def test_truth_classes_come_from_the_true_specific_force_not_the_accelerometer() -> None:
    """The hand run's accelerometer made realistic -- white noise of the run's sigma plus a
    0.05 m/s^2 bias -- while its true specific force stays exact: the classes must still be the
    segments', i.e. eq. (10) on the truth computed here with numpy (the noisy accelerometer alone
    would put about every static sample above beta, in class low)."""
    import dataclasses

    run = hand_run()
    f = run.recording.specific_force
    accel = f + 0.05 + np.random.default_rng(4).normal(0.0, SIGMA, f.shape)
    noisy = dataclasses.replace(run, recording=dataclasses.replace(run.recording, accel=accel))
    cls, beta, h = truth_classes(noisy, "acf")
    want = classify(np.abs(np.linalg.norm(f, axis=1) / G - 1.0), beta, h)
    np.testing.assert_array_equal(want, np.repeat([0, 0, 1, 2], SEG))
    np.testing.assert_array_equal(cls, want)
    measured = classify(np.abs(np.linalg.norm(accel, axis=1) / G - 1.0), beta, h)
    assert np.mean(measured[: SEG[0] + SEG[1]] == 1) > 0.9  # the premise: the accelerometer would move them
    mc = class_scores(noisy, noisy.recording.time >= noisy.recording.time[0] + WARMUP, "acf")
    assert mc["n_samples"] == dict(zip(CLASS_NAMES, SEG[1:], strict=True))


def test_class_scores_per_class_by_hand() -> None:
    run = hand_run()
    scored = run.recording.time >= run.recording.time[0] + WARMUP
    mc = class_scores(run, scored, "acf")
    assert mc["n_samples"] == dict(zip(CLASS_NAMES, SEG[1:], strict=True))
    assert sum(mc["fraction"].values()) == pytest.approx(1.0)
    cf, acf = mc["estimators"]["cf"], mc["estimators"]["acf"]
    for label, r, p in zip(CLASS_NAMES, (0.1, 0.2, 0.3), (-0.1, -0.2, -0.3), strict=True):
        assert cf[label]["n"] == mc["n_samples"][label]
        assert cf[label]["roll"]["rmse"] == pytest.approx(r, abs=1e-9)
        assert cf[label]["pitch"]["mean"] == pytest.approx(p, abs=1e-9)
        assert cf[label]["pitch"]["max_abs"] == pytest.approx(abs(p), abs=1e-9)
    assert acf["high"]["roll"]["rmse"] == pytest.approx(0.05, abs=1e-9)
    assert "heading" not in cf["low"]
    # the same classes for every estimator, and the warm-up (30 deg errors) is not in any class
    assert all(e[c]["n"] == mc["n_samples"][c] for e in mc["estimators"].values() for c in CLASS_NAMES)
    assert max(e[c]["roll"]["max_abs"] for e in mc["estimators"].values() for c in CLASS_NAMES) < 1.0


def test_score_run_carries_classes_and_an_empty_class_is_none() -> None:
    run = hand_run()
    roles = {**DEFAULT_ROLES, "acf": "acf"}
    scores = score_run(run, roles=roles)
    json.dumps(scores, allow_nan=False)
    assert scores["motion_classes"]["reference_acf"] == "acf"
    # only the first 100 scored samples (static): the other classes are empty
    short = RunResult(
        recording=run.recording.slice(0, SEG[0] + SEG[1]),
        denoised={},
        estimates={k: _head(v, SEG[0] + SEG[1]) for k, v in run.estimates.items()},
        settings=run.settings,
    )
    mc = score_run(short, roles=roles)["motion_classes"]
    assert mc["n_samples"] == {"static": SEG[1], "low": 0, "high": 0}
    assert mc["estimators"]["cf"]["high"]["roll"] == {"rmse": None, "mean": None, "max_abs": None}
    lines = class_table(score_run(short, roles=roles))
    cf_row = next(line for line in lines if line.startswith("| `cf`"))
    assert any("high 0 (0.0 %)" in line for line in lines) and cf_row.endswith("| n/a | n/a |")
    assert "testbench map" in lines[-1]


def _head(tr: EstimateTrack, n: int) -> EstimateTrack:
    return EstimateTrack(
        tr.name, tr.filter, tr.gyro_source, tr.quaternion[:n], tr.bias[:n], tr.kp[:n], tr.alpha[:n],
        tr.motion_class[:n],
    )  # fmt: skip


def test_class_table_rows() -> None:
    scores = score_run(hand_run(), roles={**DEFAULT_ROLES, "acf": "acf"})
    lines = class_table(scores)
    text = "\n".join(lines)
    assert "static 100 (52.6 %), low 60 (31.6 %), high 30 (15.8 %)" in text
    tilt_row, euler_row = [line for line in lines if line.startswith("| `cf`")]
    # roll and pitch errors of 0.1 / 0.2 / 0.3 deg per class: the tilt is their hypotenuse
    assert tilt_row.split(" | ")[2:] == ["0.14142", "0.28284", "0.42426 |"]
    assert euler_row.split(" | ")[2:] == ["0.10000", "0.10000", "0.20000", "0.20000", "0.30000", "0.30000 |"]
    assert "static roll RMSE (deg, 100 samples)" in text  # the Euler samples counted per class
    assert "`acf` 0.0 % / 100.0 % / 0.0 %" in text  # the ACF's own (noisy) detector beside the truth's


def test_coincident_pairs_measures_against_the_line_width() -> None:
    fig, ax = plt.subplots(figsize=(6, 3), dpi=100)
    x = np.linspace(0.0, 1.0, 200)
    a, b, c = np.sin(6 * x), np.sin(6 * x) + 1e-4, np.sin(6 * x) + 0.2
    for y in (a, b, c):
        ax.plot(x, y, lw=0.8)
    pairs = coincident_pairs(fig, ax, {"A": a, "B": b, "C": c}, 0.8)
    plt.close(fig)
    assert [(p[0], p[1]) for p in pairs] == [("A", "B")]
    _, _, diff, width = pairs[0]
    assert diff == pytest.approx(1e-4, rel=1e-6)
    # 0.8 pt at 100 dpi = 1.11 px; the axes span ~2.4 in data over about 200 px
    assert 0.005 < width < 0.03


def test_diagnostics_figure_shows_kp_from_zero_and_class_shares() -> None:
    run = hand_run()
    fig = acf_diagnostics_figure(run, "hand", {**DEFAULT_ROLES, "acf": "acf"}, warmup_s=WARMUP)
    assert fig is not None
    ax_alpha, ax_class, ax_kp = fig.axes[:3]
    lo, hi = ax_kp.get_ylim()
    assert lo <= 0.0 and hi >= 1.66145
    labels = [t.get_text() for t in ax_class.get_legend().get_texts()]
    assert labels[0] == "truth class: static 52.6 %, low 31.6 %, high 15.8 %"
    assert labels[1] == "acf class: static 0.0 %, low 100.0 %, high 0.0 %"
    kp_label = ax_kp.get_legend().get_texts()[0].get_text()
    assert kp_label.endswith("min 0, mean 0.7158 kp_max")  # (100 + 60 * 0.6 + 30 * 0) / 190
    a_lo, a_hi = ax_alpha.get_ylim()
    assert a_lo < 3 * (SIGMA / G) ** 2 and a_hi > 0.3  # beta and h both in view
    plt.close(fig)


def test_without_an_acf_the_classes_use_beta_0_and_the_default_h() -> None:
    """No ACF in the run: beta = 0 and h = 0.3 g (filters.gains.H_DEFAULT) -- rest (alpha exactly 0)
    is static, 1.1 g low, 1.5 g high."""
    from filters.gains import H_DEFAULT

    run = hand_run()
    only_cf = RunResult(recording=run.recording, denoised={}, estimates={"cf": run.estimates["cf"]},
                        settings=run.settings)  # fmt: skip
    cls, beta, h = truth_classes(only_cf)
    assert (beta, h) == (0.0, H_DEFAULT) and H_DEFAULT == 0.3
    np.testing.assert_array_equal(cls, np.repeat([0, 0, 1, 2], SEG))


def test_an_empty_scored_window_has_zero_fractions() -> None:
    mc = class_scores(hand_run(), np.zeros(N, dtype=bool), "acf")
    assert mc["n_samples"] == {"static": 0, "low": 0, "high": 0}
    assert mc["fraction"] == {"static": 0.0, "low": 0.0, "high": 0.0}


def test_k_sigma_norm_thresholds_default_to_k_3() -> None:
    """beta_reading = "k_sigma_norm" without a beta_k key: beta = 3 sigma / g (equal sigmas)."""
    from testbench.evaluation.class_scores import acf_thresholds

    run = hand_run()
    spec = json.loads(run.settings["estimators"])
    spec["acf"]["beta_reading"] = "k_sigma_norm"
    settings = {**run.settings, "estimators": json.dumps(spec)}
    beta, h = acf_thresholds(RunResult(run.recording, {}, run.estimates, settings), "acf")
    assert beta == pytest.approx(3.0 * SIGMA / G, rel=1e-12) and h == 0.3
