"""The readings study (testbench/evaluation/readings_study.py) against plain, direct computation."""

from __future__ import annotations

import numpy as np
import pytest

from filters import AdaptiveComplementaryFilter, ComplementaryFilter, RandomWeightedRLSDenoiser, RLSDenoiser
from filters.conventions import euler_error, euler_to_quat, gravity_specific_force
from filters.ekf import GravityAidedEKF
from testbench.core.samples import Recording
from testbench.evaluation.readings_report import study_markdown
from testbench.evaluation.readings_study import VARIANTS, SeedData, Variant, evaluate_seed, run_study
from testbench.simulation.simulator import rng_for

pytestmark = pytest.mark.numeric

FS = 20.0
SIGMA_A = np.full(3, 0.0066)


def _recording(roll_amp_deg: float, rng: np.random.Generator, n: int = 1600) -> Recording:
    t = np.arange(n) / FS
    w = 0.25
    euler = np.zeros((n, 3))
    euler[:, 0] = np.deg2rad(roll_amp_deg) * np.sin(w * t)
    rate = np.zeros((n, 3))
    rate[:, 1] = np.deg2rad(roll_amp_deg) * w * np.cos(w * t)
    q = euler_to_quat(euler)
    f = gravity_specific_force(q)
    z2 = np.zeros((n, 2))
    return Recording(
        time_ns=np.round(t * 1e9).astype(np.int64), quaternion=q, body_rate=rate, specific_force=f,
        joint_angle=z2, joint_rate=z2, joint_reference=z2,
        gyro=rate + [0.001, -0.002, 0.0005] + rng.normal(0.0, 1e-3, (n, 3)),
        accel=f + [0.02, -0.01, 0.0] + rng.normal(0.0, 0.0066, (n, 3)),
    )  # fmt: skip


def _seed(k: int) -> SeedData:
    rng = np.random.default_rng(k)
    return SeedData(
        k, _recording(0.0, rng), _recording(20.0, rng), SIGMA_A, 2.2e-4, 5.0, {"static": k, "swing": 50 + k}
    )


def test_ratios_equal_a_direct_computation() -> None:
    sd = _seed(1)
    got = evaluate_seed(VARIANTS[0], sd)
    rec = sd.static
    mask = rec.time >= 5.0
    err = lambda x: np.sqrt(np.mean((x - rec.body_rate)[mask] ** 2, axis=0))  # noqa: E731
    rls = RLSDenoiser().run(rec.gyro)
    rwrls = RandomWeightedRLSDenoiser(seed=rng_for(1, "rwrls")).run(rec.gyro)
    assert got["rls<raw|static|truth|x"] == pytest.approx(err(rls)[0] / err(rec.gyro)[0], rel=1e-12)
    assert got["rwrls<rls|static|truth|z"] == pytest.approx(err(rwrls)[2] / err(rls)[2], rel=1e-12)
    cf = ComplementaryFilter().run(rec.gyro, rec.accel, 0.05).euler
    acf = AdaptiveComplementaryFilter(SIGMA_A).run(rwrls, rec.accel, 0.05).euler
    ref = GravityAidedEKF(2.2e-4, 0.0066).run(rec.gyro, rec.accel, 0.05).euler
    for r, name in ((ref, "onboard"), (rec.euler, "truth")):
        a = abs(np.mean(euler_error(acf, r)[mask, 0]))
        b = abs(np.mean(euler_error(cf, r)[mask, 0]))
        assert got[f"acf<cf|static|{name}|roll"] == pytest.approx(a / b, rel=1e-9)


def test_onboard_reference_removes_the_accelerometer_bias_tilt() -> None:
    sd = _seed(2)
    v = Variant("x", "test")
    got = evaluate_seed(v, sd)
    # both filters share the accel-bias tilt (~ -0.02/g rad roll); against the on-board reference it
    # cancels, so |mean error| shrinks for both and the ratio is no longer ~1
    assert got["acf<cf|static|truth|roll"] == pytest.approx(1.0, abs=0.05)
    assert got["acf<cf|static|onboard|roll"] != pytest.approx(1.0, abs=0.05)


def test_study_table_names_preset_reading_and_reference() -> None:
    res = run_study({"p": [_seed(3), _seed(4)]}, VARIANTS[:2])
    md = study_markdown(res, {"rls<raw|static|truth|x": 0.783}, seeds=2, command="testbench run x")
    assert "(paper 0.783)" in md
    assert "preset `p`, reading `default`, scored against the simulated truth" in md
    assert "scored against the emulated on-board AHRS" in md
    st = res.stats("p", "default", "rls<raw|static|truth|x")
    assert st.n == 2 and st.verdict == "holds"
    # gyro bias (x 1.0, y -2.0, z 0.5 sigma) is predictable error: the RLS keeps it on x and y, and
    # shrinks towards the true zero only where the bias is small against the noise (z)
    assert res.shrinkage("p", "default", "rls") == "shrinkage on z"


@pytest.mark.parametrize(
    ("study", "key"),
    [
        ("seeds = 0", "study.seeds"),
        ("seeds = 1.5", "study.seeds"),
        ('presets = ["nope"]', "study.presets[0]"),
        ('presets = ["ideal", "ideal"]', "study.presets"),
        ('swing = "static2"', "study.swing"),
        ("colour = 3", "study.colour"),
    ],
)
def test_bad_study_tables_name_their_key(tmp_path, study: str, key: str) -> None:
    from testbench.application.config import load_suite
    from testbench.core.errors import ConfigError
    from testbench.core.paths import experiments_dir

    for name in ("static.toml", "swing.toml"):
        (tmp_path / name).write_text((experiments_dir() / name).read_text())
    suite = tmp_path / "s.toml"
    suite.write_text(f'[run]\nexperiments = ["static.toml", "swing.toml"]\n[study]\n{study}\n')
    with pytest.raises(ConfigError) as info:
        load_suite(suite)
    assert info.value.key == key


def test_shipped_paper_suite_runs_the_study_on_both_presets() -> None:
    from testbench.application.config import load_suite
    from testbench.core.paths import experiments_dir

    s = load_suite(experiments_dir() / "paper.toml").study
    assert s is not None and s.seeds == 5
    assert s.presets == ("paper-3dm-e10a", "paper-3dm-e10a-white")


def test_replica_zero_of_the_study_is_the_run_itself(tmp_path) -> None:
    """Physics once + IMU per seed reproduces, bit for bit, the ratios the run scores on its own data."""
    import json

    from testbench.application.config import load_suite
    from testbench.application.runner import run_suite
    from testbench.core.paths import experiments_dir

    for name in ("static.toml", "swing.toml", "paper_reference.toml"):
        (tmp_path / name).write_text((experiments_dir() / name).read_text())
    suite_path = tmp_path / "s.toml"
    suite_path.write_text(
        '[run]\nexperiments = ["static.toml", "swing.toml"]\nreference = "paper_reference.toml"\n'
        '[study]\nseeds = 2\npresets = ["paper-3dm-e10a"]\n'
    )
    suite = load_suite(suite_path, duration_s=40.0)
    run_suite(suite, tmp_path / "out", figures=False)
    # a preset without noise (the on-board AHRS needs noise floors) runs too
    ideal = tmp_path / "ideal.toml"
    ideal.write_text(suite_path.read_text().replace('"paper-3dm-e10a"', '"ideal"'))
    run_suite(load_suite(ideal, duration_s=25.0), tmp_path / "ideal_out", figures=False)
    assert "`ideal`" in (tmp_path / "ideal_out" / "report.md").read_text()
    doc = json.loads((tmp_path / "out" / "metrics.json").read_text())
    study = doc["readings_study"]["paper-3dm-e10a"]["default"]
    for exp in ("static", "swing"):
        ratios = doc["experiments"][exp]["ratios"]["gyro_rmse"]
        for ax in "xyz":
            assert study[f"rls<raw|{exp}|truth|{ax}"]["values"][0] == ratios["rls/raw"][ax]
            assert study[f"rwrls<rls|{exp}|truth|{ax}"]["values"][0] == ratios["rwrls/rls"][ax]
            assert study[f"rls<raw|{exp}|truth|{ax}"]["values"][1] != ratios["rls/raw"][ax]  # seed + 1
    assert "## Readings study" in (tmp_path / "out" / "report.md").read_text()


def test_study_stats_are_computed_once_and_equal_the_plain_statistics() -> None:
    """``with_stats`` (run in ``run``'s study worker) fills the cache the report reads; the values
    are ``ratio_stats`` of each key's seeds, and ``as_dict`` is the same with or without it."""
    from testbench.evaluation.claim_stats import ratio_stats
    from testbench.evaluation.readings_study import StudyResult

    values = {"p": {"v": {"rls<raw|static|truth|x": [0.5, 0.6, 0.7], "diag|static|truth|x": [1.0, 2.0]}}}
    plain = StudyResult(values, ()).as_dict()
    warmed = StudyResult(values, ()).with_stats()
    assert len(warmed._stats) == 2
    assert warmed.as_dict() == plain
    assert warmed.stats("p", "v", "rls<raw|static|truth|x") == ratio_stats([0.5, 0.6, 0.7], log=True)
    assert warmed.stats("p", "v", "diag|static|truth|x") == ratio_stats([1.0, 2.0], log=False)
    assert warmed.stats("p", "v", "diag|static|truth|x") is warmed.stats("p", "v", "diag|static|truth|x")
