"""Metrics, paper reference file, report and figures (issue 4).

Metrics are checked against hand computation on small synthetic arrays; ``score_run`` on a
synthetic :class:`RunResult` whose errors are known by construction; the report's claim sentences
against two synthetic score sets, one where the paper's orderings hold and one where they do not.
"""

from __future__ import annotations

import copy
import json
import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from filters.conventions import euler_to_quat
from testbench.core.results import EstimateTrack, RunResult
from testbench.core.samples import Recording
from testbench.evaluation.attitude_scores import heading_drift_rate
from testbench.evaluation.figures import write_figures
from testbench.evaluation.formatting import fmt
from testbench.evaluation.metrics import (
    DEFAULT_ROLES,
    attitude_stats,
    attitude_stats_of_error,
    gyro_rmse,
    score_run,
    scored_rows,
    time_to_stay_within,
)
from testbench.evaluation.paper import (
    FAILS,
    HOLDS,
    TIE,
    compare_lt,
    default_reference_path,
    load_reference,
)
from testbench.evaluation.report import render_report, write_report
from testbench.evaluation.report_claims import check_claims

DEG = math.pi / 180.0

# design.md section 4.9, copied by hand: the file must hold exactly these printed strings.
DESIGN_TABLES = {
    "table2": {
        "x": ["0.00106", "0.00083", "0.00057"],
        "y": ["0.00153", "0.00118", "0.00081"],
        "z": ["0.00132", "0.00103", "0.00070"],
    },
    "table3": {
        "roll": ["-0.17272", "0.003202"],
        "pitch": ["-0.20911", "-0.00209"],
        "heading": ["0.399699", "0.020041"],
    },
    "table4": {
        "x": ["0.15818", "0.15697", "0.15533"],
        "y": ["0.00208", "0.00181", "0.00168"],
        "z": ["0.00223", "0.00211", "0.00205"],
    },
    "table5": {
        "roll": ["-0.41461", "-0.12204"],
        "pitch": ["-0.35880", "-0.00096"],
        "heading": ["0.36638", "0.00365"],
    },
}


# --------------------------------------------------------------------------------------------------
# metrics: hand-computed values
# --------------------------------------------------------------------------------------------------


def test_gyro_rmse_hand_computed() -> None:
    gyro = np.array([[1.0, 2.0, -3.0], [3.0, 2.0, 1.0], [0.0, 5.0, 0.0]])
    truth = np.array([[0.0, 2.0, 0.0], [0.0, 2.0, 0.0], [0.0, 2.0, 0.0]])
    # x errors 1, 3, 0 -> sqrt(10/3); y errors 0, 0, 3 -> sqrt(3); z errors -3, 1, 0 -> sqrt(10/3)
    np.testing.assert_allclose(gyro_rmse(gyro, truth), [math.sqrt(10 / 3), math.sqrt(3), math.sqrt(10 / 3)])
    # against the truth, not the sample mean (eq. (22), erratum 4.7): a constant offset counts fully
    np.testing.assert_allclose(gyro_rmse(np.full((4, 3), 0.5), np.zeros((4, 3))), [0.5, 0.5, 0.5])
    np.testing.assert_allclose(
        gyro_rmse(gyro, truth, mask=[False, True, True]), [math.sqrt(4.5), math.sqrt(4.5), 0.5**0.5]
    )


def test_attitude_stats_hand_computed_and_warmup() -> None:
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    truth = np.zeros((5, 3))
    roll_err_deg = np.array([10.0, 1.0, -1.0, 3.0, 0.05])  # first sample inside the 0.5 s warm-up
    est = np.zeros((5, 3))
    est[:, 0] = roll_err_deg * DEG
    s = attitude_stats(t, est, truth, warmup_s=0.5)["roll"]
    e = roll_err_deg[1:]
    assert s.mean == pytest.approx(np.sum(e) / 4)  # 0.7625
    assert s.rmse == pytest.approx(math.sqrt(np.sum(e**2) / 4))
    assert s.max_abs == pytest.approx(3.0)
    assert s.std == pytest.approx(math.sqrt(np.sum((e - e.mean()) ** 2) / 4))
    assert s.settle_s == pytest.approx(4.0)  # within 0.1 deg from t = 4 s to the end
    assert attitude_stats(t, est, truth, warmup_s=0.5)["pitch"].settle_s == 0.0
    with pytest.raises(ValueError):
        attitude_stats(t, est, truth, warmup_s=10.0)


def test_scored_rows_slice_gives_the_mask_forms_bits() -> None:
    """A suffix mask becomes a slice (views, not copies); the statistics equal the mask form's bit
    for bit, on lengths around NumPy's pairwise-sum blocks; a non-suffix mask is kept as it is."""
    rng = np.random.default_rng(5)
    for n in (9, 130, 8191, 8600, 20001):
        t = np.arange(n) * 0.05
        err = rng.normal(size=(n, 3)) * np.exp(3.0 * rng.normal(size=(n, 3)))
        scored = t >= t[0] + 0.05 * (n // 7)
        rows = scored_rows(scored)
        assert isinstance(rows, slice) and rows.start == n // 7
        for k in range(3):
            v, c = err[rows, k], err[scored, k]
            assert not v.flags.c_contiguous
            for f in (np.mean, np.std, lambda a: np.max(np.abs(a)), lambda a: np.mean(a * a)):
                assert f(v) == f(c)
        s = attitude_stats_of_error(t, err, 0.05 * (n // 7))
        ref = err[scored, 0]
        assert s["roll"].mean == float(np.mean(ref)) and s["roll"].std == float(np.std(ref))
    holes = np.array([False, True, False, True])
    assert scored_rows(holes) is holes
    assert scored_rows(np.array([True, True])) == slice(0, None)


def test_heading_wrap() -> None:
    """179 deg estimated against -179 deg true is an error of -2 deg, not 358."""
    t = np.arange(3.0)
    est = np.zeros((3, 3))
    truth = np.zeros((3, 3))
    est[:, 2] = 179.0 * DEG
    truth[:, 2] = -179.0 * DEG
    s = attitude_stats(t, est, truth, 0.0)["heading"]
    assert s.mean == pytest.approx(-2.0)
    assert s.max_abs == pytest.approx(2.0)
    est[:, 2], truth[:, 2] = -179.0 * DEG, 179.0 * DEG
    assert attitude_stats(t, est, truth, 0.0)["heading"].mean == pytest.approx(2.0)


def test_time_to_stay_within_and_drift() -> None:
    t = np.arange(6.0)
    assert time_to_stay_within(t, [0.5, 0.2, 0.05, 0.3, 0.0, 0.01], 0.1) == 4.0
    assert math.isnan(time_to_stay_within(t, [0, 0, 0, 0, 0, 1.0], 0.1))
    assert heading_drift_rate(t, 0.25 * t + 3.0) == pytest.approx(0.25)


# --------------------------------------------------------------------------------------------------
# score_run on a synthetic run with known errors
# --------------------------------------------------------------------------------------------------

N, RATE, WARMUP = 400, 20.0, 2.0


def _alternating(amplitudes: list[float]) -> np.ndarray:
    """(N, 3) errors of +-a per axis: RMSE a, mean 0."""
    sign = np.where(np.arange(N) % 2 == 0, 1.0, -1.0)
    return sign[:, None] * np.asarray(amplitudes)[None, :]


def _track(name: str, filt: str, gyro: str, truth_euler: np.ndarray, err_deg: np.ndarray) -> EstimateTrack:
    return EstimateTrack(
        name=name,
        filter=filt,
        gyro_source=gyro,
        quaternion=euler_to_quat(truth_euler + err_deg * DEG),
        bias=np.zeros((N, 3)),
        kp=np.full(N, 1.66),
        alpha=np.full(N, 1e-3),
        motion_class=np.full(N, 1 if filt == "acf" else -1, dtype=np.int8),
    )


def synthetic_run(experiment: str = "static") -> RunResult:
    t_ns = (np.arange(N) * (1e9 / RATE)).astype(np.int64)
    t = t_ns * 1e-9
    truth_euler = np.zeros((N, 3))
    truth_euler[:, 0] = 5.0 * DEG * np.sin(0.3 * t)
    truth_euler[:, 2] = 179.5 * DEG  # near the wrap, to exercise it
    body_rate = np.zeros((N, 3))
    body_rate[:, 1] = 0.1 * np.sin(0.3 * t)
    rec = Recording(
        time_ns=t_ns,
        quaternion=euler_to_quat(truth_euler),
        body_rate=body_rate,
        specific_force=np.tile([0.0, 0.0, 9.80665], (N, 1)),
        joint_angle=np.zeros((N, 2)),
        joint_rate=np.zeros((N, 2)),
        joint_reference=np.zeros((N, 2)),
        gyro=body_rate + _alternating([0.002, 0.004, 0.003]),
        accel=np.tile([0.0, 0.0, 9.80665], (N, 1)),
        metadata={
            "experiment": experiment,
            "description": "synthetic",
            "seed": "7",
            "imu_preset": "synthetic",
            "duration_s": repr(N / RATE),
            "output_rate_hz": repr(RATE),
        },
    )
    denoised = {
        "rls": body_rate + _alternating([0.001, 0.002, 0.0015]),
        "rwrls": body_rate + _alternating([0.0005, 0.001, 0.00075]),
    }
    cf_err = np.tile([0.2, -0.1, 1.0], (N, 1))
    acf_err = np.tile([0.02, -0.01, 1.0], (N, 1))
    cf_err[: int(WARMUP * RATE)] = 30.0  # huge errors only inside the warm-up
    acf_err[: int(WARMUP * RATE)] = 30.0
    acf_err[:, 2] = 0.5 + 0.1 * t  # heading drift 0.1 deg/s
    estimates = {
        "cf": _track("cf", "cf", "raw", truth_euler, cf_err),
        "acf": _track("acf", "acf", "raw", truth_euler, cf_err),
        "rwrls_acf": _track("rwrls_acf", "acf", "rwrls", truth_euler, acf_err),
    }
    return RunResult(
        recording=rec, denoised=denoised, estimates=estimates, settings={"warmup_s": repr(WARMUP)}
    )


def test_score_run_known_errors() -> None:
    s = score_run(synthetic_run(), WARMUP)
    json.dumps(s, allow_nan=False)  # JSON-ready
    assert s["warmup_s"] == WARMUP and s["scored"]["start_s"] == pytest.approx(WARMUP)
    assert s["scored"]["n_samples"] == N - int(WARMUP * RATE)
    assert s["run"]["seed"] == 7 and s["run"]["imu_preset"] == "synthetic"
    assert s["roles"]["acf"] == "rwrls_acf" and s["roles"]["cf"] == "cf"
    for stream, amp in {"raw": [0.002, 0.004, 0.003], "rls": [0.001, 0.002, 0.0015]}.items():
        assert [s["gyro_rmse"][stream][a] for a in "xyz"] == pytest.approx(amp)
    assert s["ratios"]["gyro_rmse"]["rls/raw"] == pytest.approx({"x": 0.5, "y": 0.5, "z": 0.5})
    assert s["ratios"]["gyro_rmse"]["rwrls/raw"] == pytest.approx({"x": 0.25, "y": 0.25, "z": 0.25})
    cf, acf = s["attitude"]["cf"], s["attitude"]["rwrls_acf"]
    assert cf["roll"]["mean"] == pytest.approx(0.2) and cf["pitch"]["mean"] == pytest.approx(-0.1)
    assert cf["roll"]["max_abs"] == pytest.approx(0.2)  # the 30 deg warm-up errors are not scored
    assert cf["roll"]["std"] == pytest.approx(0.0, abs=1e-9)
    assert cf["heading"]["mean"] == pytest.approx(1.0)  # wrapped through +-180
    assert cf["roll"]["settle_s"] is None  # never within 0.1 deg: None, not NaN
    assert acf["roll"]["settle_s"] == pytest.approx(WARMUP)  # settle counts from t = 0
    assert acf["heading_drift_deg_per_s"] == pytest.approx(0.1)
    att = s["ratios"]["attitude"]
    assert att["acf/cf"]["abs_mean"]["roll"] == pytest.approx(0.1)
    assert att["acf/cf"]["abs_mean"]["pitch"] == pytest.approx(0.1)
    assert att["acf/cf"]["rmse"]["roll"] == pytest.approx(0.1)
    assert att["acf_raw/cf"]["abs_mean"]["roll"] == pytest.approx(1.0)
    assert acf["motion_class_fraction"] == {"static": 0.0, "low": 1.0, "high": 0.0}
    assert cf["motion_class_fraction"] is None


def test_score_run_roles_and_missing_streams() -> None:
    run = synthetic_run()
    s = score_run(run, WARMUP, roles={"acf": "acf"})
    assert s["ratios"]["attitude"]["acf/cf"]["abs_mean"]["roll"] == pytest.approx(1.0)
    del run.denoised["rwrls"]
    s = score_run(run)  # warm-up from the run's settings
    assert s["warmup_s"] == WARMUP
    assert s["ratios"]["gyro_rmse"]["rwrls/raw"] == {"x": None, "y": None, "z": None}
    assert DEFAULT_ROLES["acf"] == "rwrls_acf"


# --------------------------------------------------------------------------------------------------
# reference file
# --------------------------------------------------------------------------------------------------


def test_reference_file_holds_the_design_values() -> None:
    path = default_reference_path()
    assert path.name == "paper_reference.toml"
    raw = tomllib.loads(path.read_text(encoding="utf-8"))
    for key, rows in DESIGN_TABLES.items():
        assert raw[key]["rows"] == rows, key
    ref = load_reference(path)
    assert [t.key for t in ref.for_experiment("static")] == ["table2", "table3"]
    assert [t.key for t in ref.for_experiment("swing")] == ["table4", "table5"]
    assert ref.tables["table2"].columns == ("raw", "rls", "rwrls")
    assert ref.tables["table3"].columns == ("cf", "acf")
    assert ref.tables["table2"].unit == "rad/s" and ref.tables["table3"].unit == "deg"
    assert ref.tables["table5"].reduction_percent_printed == {
        "roll": "70.5",
        "pitch": "99.5",
        "heading": "98.9",
    }
    assert ref.tables["table5"].value("pitch", "cf") == -0.3588


def test_reference_rejects_malformed(tmp_path: Path) -> None:
    bad = tmp_path / "ref.toml"
    bad.write_text(
        '[t]\nexperiment="static"\nquantity="gyro_rmse"\ntitle="T"\nunit="rad/s"\n'
        'columns=["raw","rls"]\n[t.rows]\nx=["0.1"]\n'
    )
    with pytest.raises(ValueError, match="1 values for 2 columns"):
        load_reference(bad)
    bad.write_text(
        '[t]\nexperiment="static"\nquantity="gyro_rmse"\ntitle="T"\nunit="rad/s"\n'
        'columns=["raw"]\n[t.rows]\nx=[0.1]\n'
    )
    with pytest.raises(ValueError, match="strings as printed"):
        load_reference(bad)


# --------------------------------------------------------------------------------------------------
# report: tables, printed paper values, claim sentences driven by the numbers
# --------------------------------------------------------------------------------------------------


def _scores(experiment: str, gyro: dict[str, list[float]], cf: list[float], acf: list[float]) -> dict:
    """A minimal score dict as score_run makes it (only what the report reads)."""

    def stats(mean: float) -> dict:
        return {
            "mean": mean,
            "rmse": abs(mean) + 0.01,
            "max_abs": abs(mean) + 0.1,
            "std": 0.01,
            "settle_s": 5.0,
        }

    def est(name: str, filt: str, src: str, means: list[float]) -> dict:
        return {
            "filter": filt,
            "gyro_source": src,
            "heading_drift_deg_per_s": 0.001,
            "kp_mean": 1.66,
            "motion_class_fraction": {"static": 0.5, "low": 0.5, "high": 0.0} if filt == "acf" else None,
            **{a: stats(m) for a, m in zip(("roll", "pitch", "heading"), means, strict=True)},
        }

    g = {k: dict(zip("xyz", v, strict=True)) for k, v in gyro.items()}
    attitude = {
        "cf": est("cf", "cf", "raw", cf),
        "acf": est("acf", "acf", "raw", cf),
        "rwrls_acf": est("x", "acf", "rwrls", acf),
    }
    ratios_g = {
        f"{n}/{d}": {a: g[n][a] / g[d][a] for a in "xyz"}
        for n, d in (("rls", "raw"), ("rwrls", "raw"), ("rwrls", "rls"))
    }
    ratios_a = {
        k: {
            "abs_mean": {
                a: abs(attitude[num][a]["mean"]) / abs(attitude["cf"][a]["mean"])
                for a in ("roll", "pitch", "heading")
            },
            "rmse": {
                a: attitude[num][a]["rmse"] / attitude["cf"][a]["rmse"] for a in ("roll", "pitch", "heading")
            },
        }
        for k, num in (("acf/cf", "rwrls_acf"), ("acf_raw/cf", "acf"))
    }
    return {
        "run": {
            "experiment": experiment,
            "description": "synthetic",
            "seed": 11,
            "imu_preset": "test-imu",
            "duration_s": 430.0,
            "output_rate_hz": 20.0,
            "n_samples": 8600,
        },
        "warmup_s": 20.0,
        "scored": {"start_s": 20.0, "end_s": 429.95, "n_samples": 8200},
        "settle_threshold_deg": 0.1,
        "roles": {"raw": "raw", **DEFAULT_ROLES},
        "gyro_rmse": g,
        "attitude": attitude,
        "ratios": {"gyro_rmse": ratios_g, "attitude": ratios_a},
    }


GOOD = {"raw": [0.0010, 0.0015, 0.0013], "rls": [0.0008, 0.0012, 0.0010], "rwrls": [0.0006, 0.0008, 0.0007]}
BAD = {"raw": [0.0010, 0.0015, 0.0013], "rls": [0.0001, 0.0020, 0.0001], "rwrls": [0.0009, 0.0013, 0.0012]}


def _experiments(gyro: dict, cf: list[float], acf: list[float]) -> dict:
    return {"static": _scores("static", gyro, cf, acf), "swing": _scores("swing", gyro, cf, acf)}


def test_report_tables_and_printed_values(tmp_path: Path) -> None:
    ref = load_reference()
    exps = _experiments(GOOD, [-0.2, -0.2, 0.4], [0.004, -0.002, 0.02])
    report, metrics = write_report(
        tmp_path,
        {n: (None, s) for n, s in exps.items()},
        config_text={"static": '[experiment]\nname = "static"\n'},
        timings={"simulate_s": 1.25},
    )
    text = report.read_text(encoding="utf-8")
    for t in ref.tables.values():
        assert f"### {t.title}" in text
    for rows in DESIGN_TABLES.values():
        for vals in rows.values():
            for v in vals:
                assert f"| {v} |" in text, v  # printed exactly, trailing zeros kept
    assert "| -0.35880 |" in text and "| 0.00070 |" in text
    assert "first 20 s excluded" in text  # warm-up window printed
    assert "| seed | 11 |" in text and "`test-imu`" in text and "430 s" in text
    assert 'name = "static"' in text and "simulate_s" in text
    assert "unobservable" in text and "magnetometer" in text
    assert "RW-RLS/raw" in text and "ACF/CF abs(mean)" in text
    assert "(text: 70.5 %)" in text  # the paper's printed reduction percentages
    doc = json.loads(metrics.read_text(encoding="utf-8"))
    assert doc["experiments"]["static"]["paper_tables"] == ["table2", "table3"]
    assert doc["reference"]["tables"]["table5"]["printed"]["pitch"] == ["-0.35880", "-0.00096"]
    assert doc["timings_s"] == {"simulate_s": 1.25}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json", "report.md"]  # no temp files left


def test_claim_sentences_flip_with_the_numbers() -> None:
    ref = load_reference()
    good = render_report(_experiments(GOOD, [-0.2, -0.2, 0.4], [0.004, -0.002, 0.02]), ref)
    bad = render_report(_experiments(BAD, [-0.2, -0.2, 0.4], [-0.3, 0.25, 0.02]), ref)
    # every claim sentence names the preset, reading and reference it holds under
    qualifier = re.compile(r" \(preset `[^`]*`, reading `default`, scored against the simulated truth\)")
    assert len(qualifier.findall(good)) >= 8
    good, bad = qualifier.sub("", good), qualifier.sub("", bad)
    assert "RLS < raw: holds on x, y, z" in good
    assert "RW-RLS < RLS < raw: holds on x, y, z" in good
    assert "RW-RLS < RLS: holds on x, y, z" in good
    assert "|ACF mean error| < |CF mean error|: holds on roll, pitch" in good
    assert "does not hold" not in good.split("## Experiment")[0].replace("not judged", "")
    assert "RLS < raw: holds on x, z; does not hold on y" in bad
    assert "RW-RLS < RLS: holds on y; does not hold on x, z" in bad
    assert "RW-RLS < RLS < raw: does not hold on x, y, z" in bad
    assert "|ACF mean error| < |CF mean error|: does not hold on roll, pitch" in bad
    assert "differs from the paper on" in bad


def test_claim_records_and_ties() -> None:
    ref = load_reference()
    tables = ref.for_experiment("static")
    same = _scores("static", GOOD, [-0.2, -0.2, 0.4], [-0.2, -0.2, 0.4])
    claims = {c["id"]: c for c in check_claims(same, tables)}
    c = claims["table3:|acf|<|cf|"]
    assert c["ours"]["roll"] == TIE and c["ties_on"] == ["roll", "pitch"] and c["matches_paper"] is False
    assert c["judged_on"] == ["roll", "pitch"] and c["not_judged"] == ["heading"]
    assert claims["table2:rls<raw"]["matches_paper"] is True
    assert claims["table2:rls<raw"]["paper"] == {"x": HOLDS, "y": HOLDS, "z": HOLDS}
    assert compare_lt(1.0, 2.0) == HOLDS and compare_lt(2.0, 1.0) == FAILS
    assert compare_lt(1.0, 1.004) == TIE and compare_lt(None, 1.0) is None
    # the paper's smallest improvement (Table 4 x, RLS/raw 0.992) is not a tie
    swing = {c["id"]: c for c in check_claims(same, ref.for_experiment("swing"))}
    assert swing["table4:rls<raw"]["paper"]["x"] == HOLDS


def test_report_without_reference_tables() -> None:
    ref = load_reference()
    s = copy.deepcopy(_scores("custom", GOOD, [-0.2, -0.2, 0.4], [0.004, -0.002, 0.02]))
    text = render_report({"custom": s}, ref)
    assert "## Experiment `custom`" in text and "No reference table" in text


def test_fmt_significant_figures() -> None:
    assert fmt(0.00012055) == "0.00012055"
    assert fmt(0.0001097) == "0.00010970"  # trailing zeros kept: 5 significant figures
    assert fmt(1.0) == "1.0000" and fmt(0.99997, 4) == "1.000"
    assert fmt(-0.41461) == "-0.41461"
    assert fmt(1.23456789) == "1.2346"
    assert fmt(None) == "n/a" and fmt(float("nan")) == "n/a"


# --------------------------------------------------------------------------------------------------
# figures
# --------------------------------------------------------------------------------------------------


def test_figures_are_png(tmp_path: Path) -> None:
    runs = {"static": synthetic_run("static"), "swing": (synthetic_run("swing"), None)}
    paths = write_figures(tmp_path / "figures", runs)
    names = [p.name for p in paths]
    assert names == [
        "fig05_static_gyro.png",
        "fig06_static_attitude.png",
        "fig07_static_attitude_error.png",
        "diag_static_acf.png",
        "fig08_swing_gyro.png",
        "fig09_swing_attitude.png",
        "fig10_swing_attitude_error.png",
        "diag_swing_acf.png",
    ]
    for p in paths:
        data = p.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n", p.name
        assert len(data) > 20_000, p.name
    assert sorted(p.name for p in (tmp_path / "figures").iterdir()) == sorted(names)  # no temp files


# --------------------------------------------------------------------------------------------------
# paper.py: claims as data, one evaluation for report and sweep
# --------------------------------------------------------------------------------------------------


def test_evaluate_claims_verdicts_values_and_ratios() -> None:
    from testbench.evaluation.paper import (
        LIKE_PAPER,
        claims_by_id,
        evaluate_claims,
        score_values,
        table_values,
    )

    s = _scores("static", GOOD, [-0.2, -0.2, 0.4], [0.004, -0.002, 0.02])
    rls, order, acf, like = claims_by_id("rls_lt_raw", "ordering", "acf_lt_cf", "acf_like_paper")
    assert (rls.subject, rls.baseline, rls.quantity, rls.keys) == ("rls", "raw", "gyro_rmse", ("x", "y", "z"))
    ref = load_reference()
    res = evaluate_claims([rls, order], score_values(s), paper=table_values(ref.tables["table2"]))
    x = res[0].ours["x"]
    assert x.verdict == HOLDS and x.values == (0.0008, 0.0010) and x.ratio == pytest.approx(0.8)
    assert res[0].paper["x"].ratio == pytest.approx(0.00083 / 0.00106)
    assert res[1].ours["y"].values == (0.0008, 0.0012, 0.0015) and res[1].verdicts()["y"] == HOLDS
    # magnitudes for mean errors; heading listed but not judged
    a = evaluate_claims([acf, like], score_values(s), paper=table_values(ref.tables["table3"]))
    assert a[0].ours["pitch"].values == (0.002, 0.2) and a[0].ours["pitch"].difference == pytest.approx(
        -0.198
    )
    assert acf.not_judged == ("heading",) and like.direction == LIKE_PAPER
    p_ratio = 0.00209 / 0.20911  # the paper's ACF/CF |mean| on pitch: a 99 % reduction
    assert a[1].paper["pitch"].ratio == pytest.approx(p_ratio) and a[1].paper["pitch"].verdict == HOLDS
    assert a[1].ours["pitch"].verdict == HOLDS  # ours reduces by 99 % too
    # without the paper's numbers a like-the-paper claim cannot be judged; untabulated ones have no paper side
    assert evaluate_claims([like], score_values(s))[0].verdicts()["roll"] is None
    (rmse,) = claims_by_id("acf_rmse_lt_cf")
    assert evaluate_claims([rmse], score_values(s), paper=table_values(ref.tables["table3"]))[0].paper is None


def test_report_and_sweep_judge_a_run_alike() -> None:
    """The sweep's per-run verdicts (flat CSV columns) equal the report's (nested scores)."""
    from testbench.application.sweep_table import SWEEP_CLAIMS, claim_column, claim_verdicts, flatten_scores

    ref = load_reference()
    for gyro, cf, acf in (
        (GOOD, [-0.2, -0.2, 0.4], [0.004, -0.002, 0.02]),
        (BAD, [-0.2, -0.2, 0.4], [-0.3, 0.25, 0.02]),
    ):
        s = _scores("static", gyro, cf, acf)
        row = claim_verdicts(flatten_scores(s))
        records = {r["id"].split(":", 1)[1]: r for r in check_claims(s, ref.for_experiment("static"))}
        for c in SWEEP_CLAIMS:
            for k in c.keys:
                assert row[claim_column(c, k)] == records[c.tag]["ours"][k], (c.id, k)


def test_claim_variants_name_their_reading_and_reference() -> None:
    from testbench.evaluation.paper import CLAIMS, Claim, Term, claims_by_id, score_path

    (rls,) = claims_by_id("rls_lt_raw")
    v = rls.variant(reading="apost", reference="ahrs")
    assert (v.id, v.tag, v.reading, v.reference) == (
        "rls_lt_raw@apost~ahrs",
        "rls<raw@apost~ahrs",
        "apost",
        "ahrs",
    )
    assert (
        v.roles == rls.roles
        and v.applies_to("swing")
        and not v.variant(experiment="static").applies_to("swing")
    )
    assert len({c.id for c in CLAIMS}) == len(CLAIMS)
    assert score_path(Term("attitude_rmse", "acf", "roll"), DEFAULT_ROLES) == (
        "attitude",
        "rwrls_acf",
        "roll",
        "rmse",
    )
    with pytest.raises(ValueError, match="score_path"):
        score_path(Term("gyro_rmse", "rls", "x", reading="apost"), DEFAULT_ROLES)
    with pytest.raises(ValueError):
        Claim("bad", "bad", "bad", "no_such_quantity", ("rls", "raw"), ("x",))
    with pytest.raises(KeyError, match="nope"):
        claims_by_id("nope")


def test_the_leaderboard_marks_ties_within_the_tie_band() -> None:
    """One seed's ranks closer than TIE_REL (0.5 %) are ties, said so in the row, not a ranking."""
    from testbench.evaluation.report_tables import leaderboard, vs_best

    def entry(tilt: float) -> dict:
        stats = {"rmse": 0.1, "mean": 0.0, "max_abs": 0.2}
        return {"filter": "cf", "gyro_source": "raw", "scores": {"tilt_rmse_deg": tilt, "tilt_max_deg": 1.0},
                "heading_drift_deg_per_s": 0.0, "roll": stats, "pitch": stats}  # fmt: skip

    scores = {"attitude": {"a": entry(0.2880), "b": entry(0.2874), "c": entry(0.3100)}}
    rows = [line for line in leaderboard(scores, None) if line.startswith("| ") and "`" in line]
    assert [r.split(" | ")[1] for r in rows] == ["`b`", "`a`", "`c`"]
    assert rows[0].split(" | ")[5] == "best"
    assert rows[1].split(" | ")[5] == "+0.21 % (tie)"
    assert rows[2].split(" | ")[5] == "+7.9 %"
    assert vs_best(1.005, 1.0).endswith("(tie)") and not vs_best(1.0051, 1.0).endswith("(tie)")
