"""Motion profiles: analytic shapes, derivative consistency, config parsing and feasibility checks."""

from __future__ import annotations

import numpy as np
import pytest

from testbench.core.errors import ConfigError, ProfileError
from testbench.simulation.motion import (
    ConstantRate,
    ConstantRateSwing,
    JointLimits,
    Sine,
    Static,
    Steps,
    Tabulated,
    check_feasible,
    profile_from_config,
    sine_swing,
)

pytestmark = pytest.mark.numeric

D = np.radians

PROFILES = [
    Static(D(3.0)),
    sine_swing(D(20.0), D(5.0)),
    Sine(D(7.0), 0.3, D(2.0), D(40.0)),
    ConstantRateSwing(D(20.0), D(5.0), D(10.0)),
    ConstantRate(D(30.0), D(-10.0)),
    Steps((1.0, 3.0), (D(10.0), D(-5.0)), D(1.0), 0.5),
    Tabulated((0.0, 1.0, 2.5, 4.0), (0.0, D(5.0), D(-3.0), D(2.0))),
]


@pytest.mark.parametrize("profile", PROFILES, ids=lambda p: type(p).__name__)
def test_rate_and_accel_are_the_derivatives_of_angle(profile):
    """Central differences of the angle give the reported rate and acceleration (no sign/scale slip)."""
    h = 1e-4
    t = np.linspace(0.013, 59.9, 4001)
    q, qd, qdd = profile.evaluate(t)
    qp, qdp, _ = profile.evaluate(t + h)
    qm, qdm, _ = profile.evaluate(t - h)
    # exclude the instants where acceleration jumps (ends of transitions / reversals)
    fd_rate = (qp - qm) / (2 * h)
    fd_acc = (qdp - qdm) / (2 * h)
    smooth = np.abs(fd_acc - qdd) < 1e-3 + 0.1 * np.abs(qdd).max()
    assert smooth.mean() > 0.98
    np.testing.assert_allclose(fd_rate, qd, atol=1e-6)
    np.testing.assert_allclose(fd_acc[smooth], qdd[smooth], atol=2e-4)


def test_paper_swing_reading_amplitude_and_peak_rate():
    """Sine swing: +-20 deg and 5 deg/s peak rate, period 2 pi A / r = 25.13 s."""
    p = sine_swing(D(20.0), D(5.0))
    t = np.arange(0, 60, 1e-3)
    q, qd, _ = p.evaluate(t)
    assert np.degrees(q.max()) == pytest.approx(20.0, abs=1e-6)
    assert np.degrees(q.min()) == pytest.approx(-20.0, abs=1e-6)
    assert np.degrees(np.abs(qd).max()) == pytest.approx(5.0, rel=1e-9)
    assert 1.0 / p.frequency_hz == pytest.approx(2 * np.pi * 20.0 / 5.0)


def test_constant_rate_swing_peaks_exactly_and_holds_rate_between_reversals():
    p = ConstantRateSwing(D(20.0), D(5.0), D(10.0))
    t = np.arange(0, 85.0, 1e-3)  # five whole periods of 2 * 8.5 s
    q, qd, qdd = p.evaluate(t)
    assert np.degrees(q.max()) == pytest.approx(20.0, abs=1e-6)
    assert np.degrees(q.min()) == pytest.approx(-20.0, abs=1e-6)
    assert np.degrees(np.abs(qd).max()) == pytest.approx(5.0, rel=1e-12)
    assert np.degrees(np.abs(qdd).max()) == pytest.approx(10.0, rel=1e-12)
    # constant-rate share of the time: segment 2*(A - r^2/2a)/r = 7.5 s of each 8.5 s half period
    assert np.mean(np.abs(qdd) == 0.0) == pytest.approx(7.5 / 8.5, abs=2e-3)
    assert q[0] == 0.0 and qd[0] == pytest.approx(D(5.0))
    assert np.max(np.abs(np.diff(q))) < D(5.0) * 1e-3 * 1.0001  # continuous angle


def test_steps_reach_targets_with_zero_rate_at_rest():
    p = Steps((1.0, 3.0), (D(10.0), D(-5.0)), 0.0, 0.5)
    q, qd, qdd = p.evaluate(np.array([0.0, 0.49, 1.0, 2.0, 2.5, 3.0, 10.0]))
    np.testing.assert_allclose(np.degrees(q), [0, 0, 10, 10, 10, -5, -5], atol=1e-12)
    np.testing.assert_allclose(qd[[0, 1, 3, 6]], 0.0, atol=1e-12)
    # peak rate of a minimum-jerk transition is 1.875 * step / T
    t = np.linspace(0.5, 1.0, 100001)
    assert np.abs(p.evaluate(t)[1]).max() == pytest.approx(1.875 * D(10.0) / 0.5, rel=1e-6)


def test_csv_profile(tmp_path):
    f = tmp_path / "p.csv"
    f.write_text("time_s,main_deg,pitch_deg\n0,0,0\n1,5,1\n2,-3,2\n3,0,0\n")
    p = profile_from_config({"profile": "csv", "file": "p.csv"}, "motion.main", tmp_path)
    q, qd, _ = p.evaluate(np.array([0.0, 1.0, 2.0, 3.0, 5.0]))
    np.testing.assert_allclose(np.degrees(q), [0, 5, -3, 0, 0], atol=1e-12)
    assert qd[-1] == 0.0
    p2 = profile_from_config({"profile": "csv", "file": str(f), "column": "pitch_deg"}, "motion.pitch")
    np.testing.assert_allclose(np.degrees(p2.evaluate(np.array([1.0]))[0]), [1.0])


@pytest.mark.parametrize(
    "content, fragment",
    [
        ("time_s,main_deg\n0,0\n1,nan\n2,0\n", "NaN"),
        ("time_s,main_deg\n0,0\n2,1\n1,0\n", "increase"),
        ("time_s,other\n0,0\n1,1\n2,0\n", "must have columns"),
        ("time_s,main_deg\n0,0\n1,abc\n2,0\n", "not a number"),
        ("time_s,main_deg\n0,0\n", "at least two rows"),
        ("time_s,main_deg\n0,0\n1\n2,0\n", "expected 2 fields"),
    ],
)
def test_csv_profile_errors(tmp_path, content, fragment):
    (tmp_path / "p.csv").write_text(content)
    with pytest.raises(ConfigError, match=fragment) as info:
        profile_from_config({"profile": "csv", "file": "p.csv"}, "motion.main", tmp_path)
    assert info.value.key.startswith("motion.main")


def test_csv_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="cannot read CSV") as info:
        profile_from_config({"profile": "csv", "file": "nope.csv"}, "motion.main", tmp_path)
    assert info.value.key == "motion.main.file"


@pytest.mark.parametrize(
    "table, key",
    [
        ({"profile": "swing", "amplitude": 20}, "motion.main.amplitude"),
        ({"profile": "wobble"}, "motion.main.profile"),
        ({"profile": "swing", "amplitude_deg": "20"}, "motion.main.amplitude_deg"),
        ({"profile": "swing", "amplitude_deg": -1}, "motion.main.amplitude_deg"),
        ({"profile": "swing", "peak_rate_deg_s": float("nan")}, "motion.main.peak_rate_deg_s"),
        ({"profile": "swing", "shape": "square"}, "motion.main.shape"),
        (
            {"profile": "swing", "shape": "constant-rate", "reversal_accel_deg_s2": 0.1},
            "motion.main.reversal_accel_deg_s2",
        ),
        ({"profile": "swing", "reversal_accel_deg_s2": 5}, "motion.main.reversal_accel_deg_s2"),
        ({"profile": "sine", "amplitude_deg": 5}, "motion.main.frequency_hz"),
        ({"profile": "step", "times_s": [1, 2], "angles_deg": [1]}, "motion.main.angles_deg"),
        ({"profile": "step", "times_s": [1, 1.1], "angles_deg": [1, 2]}, "motion.main.times_s"),
        ({"profile": "step", "times_s": [], "angles_deg": []}, "motion.main.times_s"),
        ({"profile": "rate"}, "motion.main.rate_deg_s"),
        ({"profile": "static", "angle_deg": True}, "motion.main.angle_deg"),
    ],
)
def test_profile_config_errors_name_the_key(table, key):
    with pytest.raises(ConfigError) as info:
        profile_from_config(table, "motion.main")
    assert info.value.key == key
    assert str(info.value).startswith(key + ":")


LIMITS = JointLimits("main", (D(-30.0), D(30.0)), D(50.0), D(100.0))


@pytest.mark.parametrize(
    "profile, fragment",
    [
        (sine_swing(D(200.0), D(5.0)), "joint range"),
        (Sine(D(10.0), 2.0), "peak rate"),
        (Sine(D(0.5), 3.0), "peak acceleration"),
    ],
)
def test_infeasible_profiles_are_refused(profile, fragment):
    t = np.arange(0.0, 60.0, 1e-3)
    with pytest.raises(ProfileError, match=fragment) as info:
        check_feasible(LIMITS, *profile.evaluate(t), "motion.main")
    assert info.value.key == "motion.main"


def test_feasible_paper_swing_passes():
    t = np.arange(0.0, 60.0, 1e-3)
    check_feasible(LIMITS, *sine_swing(D(20.0), D(5.0)).evaluate(t), "motion.main")
