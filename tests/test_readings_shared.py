"""The shared-work readings study (readings_shared.py) against the study's definition (run_study).

Both code paths stay: :func:`run_study` runs every filter from scratch for every variant and seed,
:func:`run_study_shared` computes what variants share once. Their results must be equal bit for bit
(the same keys in the same order, the same floats, NaN where the definition has NaN).
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

import filters
from filters.conventions import euler_to_quat, gravity_specific_force
from testbench.core.samples import Recording
from testbench.evaluation import readings_shared
from testbench.evaluation.readings_shared import options_key, run_study_shared
from testbench.evaluation.readings_study import IMU_ACCEL_BIAS, VARIANTS, SeedData, Variant, run_study

pytestmark = pytest.mark.numeric

FS = 20.0


def _recording(rng: np.random.Generator, amp_deg: float, n: int = 900) -> Recording:
    t = np.arange(n) / FS
    w = 0.4
    euler = np.zeros((n, 3))
    euler[:, 1] = np.deg2rad(amp_deg) * np.sin(w * t)
    rate = np.zeros((n, 3))
    rate[:, 1] = np.deg2rad(amp_deg) * w * np.cos(w * t)
    q = euler_to_quat(euler)
    f = gravity_specific_force(q)
    z2 = np.zeros((n, 2))
    return Recording(
        time_ns=np.round(t * 1e9).astype(np.int64), quaternion=q, body_rate=rate, specific_force=f,
        joint_angle=z2, joint_rate=z2, joint_reference=z2,
        gyro=rate + rng.normal(0.0, 2e-3, 3) + rng.normal(0.0, 1e-3, (n, 3)),
        accel=f + rng.normal(0.0, 0.02, 3) + rng.normal(0.0, 0.0066, (n, 3)),
    )  # fmt: skip


def _data(presets: int = 2, seeds: int = 2) -> dict[str, list[SeedData]]:
    out = {}
    for p in range(presets):
        sigma = np.array([0.0066, 0.007, 0.0062]) * (1 + p)
        out[f"p{p}"] = [
            SeedData(
                k, _recording(np.random.default_rng(100 * p + k), 0.0),
                _recording(np.random.default_rng(100 * p + k + 50), 25.0), sigma, 2.2e-4, 4.0,
                {"static": 10 * p + k, "swing": 10 * p + k + 7}, np.array([0.02, 0.03, 0.01]),
            )
            for k in range(seeds)
        ]  # fmt: skip
    return out


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


def _assert_identical(a, b) -> None:
    assert a.variants == b.variants
    assert list(a.values) == list(b.values)
    for preset in a.values:
        assert list(a.values[preset]) == list(b.values[preset])
        for variant, keys in a.values[preset].items():
            other = b.values[preset][variant]
            assert list(keys) == list(other), (preset, variant)
            for key, vals in keys.items():
                assert [_bits(x) for x in vals] == [_bits(x) for x in other[key]], (preset, variant, key)


def test_shared_study_equals_the_definition_bit_for_bit() -> None:
    data = _data()
    _assert_identical(run_study(data), run_study_shared(data))


def test_extra_variants_equal_too() -> None:
    """Options the shipped variants do not use: an explicit kp_max, an RLS option read by the RW-RLS
    too, a from-start ACF reading, and a variant name given twice (the last one wins in both)."""
    extra = (
        VARIANTS[0],
        Variant("acf.kp", "x", acf={"kp_max": 0.5, "accel_bias": IMU_ACCEL_BIAS}),
        Variant("rls.lambda", "x", rls={"forgetting": 0.99}, rwrls={"error_weights": "uniform"}),
        Variant("t0", "x", acf={"rule2": "printed"}, from_start=True),
        Variant("acf.kp", "again", acf={"kp_max": 0.25}),
    )
    data = _data(presets=1)
    _assert_identical(run_study(data, extra), run_study_shared(data, extra))


def test_progress_counts_every_preset_seed_and_variant() -> None:
    data = _data(presets=1, seeds=2)
    calls: list[tuple[int, int]] = []
    run_study_shared(data, VARIANTS[:3], progress=lambda d, t: calls.append((d, t)))
    assert calls == [(k, 6) for k in range(1, 7)]


def test_each_distinct_filter_runs_once_per_seed(monkeypatch) -> None:
    """16 variants read 3 RLS, 6 RW-RLS, 6 CF, 10 + 15 ACF and 4 gyro-only settings (design of the
    sharing; the integration and bias-bound readings add 3 CF, 3 + 3 ACF and 2 floor settings)."""
    counts = {"rls": 0, "cf": 0, "acf": 0, "floor": 0}
    real = {
        "rls": filters.RLSDenoiser.run,
        "cf": filters.ComplementaryFilter.run,
        "acf": filters.AdaptiveComplementaryFilter.run,
        "floor": filters.GyroIntegrator.run,
    }

    def counting(kind):
        def run(self, *args, **kwargs):
            counts[kind] += 1
            return real[kind](self, *args, **kwargs)

        return run

    monkeypatch.setattr(filters.RLSDenoiser, "run", counting("rls"))  # RW-RLS subclasses it
    monkeypatch.setattr(filters.ComplementaryFilter, "run", counting("cf"))
    monkeypatch.setattr(filters.AdaptiveComplementaryFilter, "run", counting("acf"))
    monkeypatch.setattr(filters.GyroIntegrator, "run", counting("floor"))
    data = _data(presets=1, seeds=1)
    run_study_shared(data)
    # per experiment 3 RLS + 6 RW-RLS, plus their 9 constant-rate runs on the static recording
    assert counts["rls"] == 2 * 9 + 9
    assert counts["cf"] == 2 * 6
    assert counts["acf"] == 2 * (10 + 15)
    assert counts["floor"] == 2 * 4  # default, identity start, trapezoid, midpoint
    assert counts == {"rls": 27, "cf": 12, "acf": 50, "floor": 8}


def test_the_truth_frequency_is_shared_across_seeds(monkeypatch) -> None:
    calls = []
    real = readings_shared.dominant_frequency
    monkeypatch.setattr(readings_shared, "dominant_frequency", lambda t, y: calls.append(1) or real(t, y))
    run_study_shared(_data(presets=2, seeds=2))
    # the same truth for every seed and preset: once scored after the warm-up, once from t = 0
    assert len(calls) == 2


@pytest.mark.parametrize(
    ("a", "b", "equal"),
    [
        ({"x": 1.0}, {"x": 1.0}, True),
        ({"x": 1.0, "y": "a"}, {"y": "a", "x": 1.0}, True),
        ({"x": 1.0}, {"x": 1}, False),
        ({"x": np.array([1.0, 2.0])}, {"x": np.array([1.0, 2.0])}, True),
        ({"x": np.array([1.0, 2.0])}, {"x": np.array([1.0, 2.5])}, False),
        ({"x": (1.0, 0.0)}, {"x": [1.0, 0.0]}, False),
        ({}, {"x": None}, False),
    ],
)
def test_options_key_tells_settings_apart(a, b, equal: bool) -> None:
    assert (options_key(a) == options_key(b)) is equal
    assert math.isfinite(hash(options_key(a)))


def test_shipped_study_on_short_simulated_runs_equals_the_definition() -> None:
    """The shipped suite's study data (physics once, both presets, two replicas), cut to 30 s."""
    from testbench.application.config import StudySettings, load_suite
    from testbench.application.study import build_study_data
    from testbench.core.paths import experiments_dir
    from testbench.simulation.simulator import load_model_for

    suite = load_suite(experiments_dir() / "paper.toml", duration_s=30.0)
    assert suite.study is not None
    settings = StudySettings(2, suite.study.presets, suite.study.static, suite.study.swing)
    data = build_study_data(settings, {c.name: (c, load_model_for(c)) for c in suite.experiments})
    _assert_identical(run_study(data), run_study_shared(data))


@pytest.mark.slow
def test_shipped_study_at_full_length_equals_the_definition() -> None:
    """``make reproduce``'s study as shipped (5 seeds x 2 presets, full duration): both paths agree."""
    from testbench.application.config import load_suite
    from testbench.application.study import build_study_data
    from testbench.core.paths import experiments_dir
    from testbench.simulation.simulator import load_model_for

    suite = load_suite(experiments_dir() / "paper.toml")
    assert suite.study is not None
    data = build_study_data(suite.study, {c.name: (c, load_model_for(c)) for c in suite.experiments})
    _assert_identical(run_study(data), run_study_shared(data))
