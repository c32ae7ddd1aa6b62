"""My filter against the testbench's simulated truth (its pytest plugin's fixtures).

``testbench.run_filter`` runs the filter exactly as ``testbench run`` does (in the frames and
quaternion order the class declares, chunk by chunk); ``testbench.score`` scores it. The limits:

- with an ideal IMU (no sensor errors) a working filter is limited only by the motion: on the
  static table it is exact, in the swing the accelerometer sees the table's own acceleration, which
  costs this filter 0.18 deg RMS of tilt (kp = 1): limits 0.25 / 0.35 deg;
- with the paper's sensor the accelerometer's turn-on bias fakes a tilt of up to about 0.5 deg
  (seeds 1-3): limit 0.8 deg; heading follows the gyro, whose bias drifts it by well under
  0.1 deg/s. Heading itself is not scored: without a magnetometer the filter's initial heading is
  its own choice (0 with x forward pointing east, here 90 deg from ours), only its drift is.
"""

import pytest
import testbench

from my_filter import MahonyFilter


def test_static_is_exact_with_an_ideal_imu(testbench_recording, assert_scores):
    rec = testbench_recording("static", seed=1, duration=60, imu="ideal")
    s = testbench.score(testbench.run_filter(MahonyFilter(), rec), rec)
    assert_scores(
        s, {"tilt_max_deg": 0.01, "heading_drift_deg_per_s": (-0.001, 0.001)}, estimator="my_mahony", seed=1
    )


def test_swing_with_an_ideal_imu(testbench_recording, assert_scores):
    rec = testbench_recording("swing", seed=1, duration=60, imu="ideal")
    s = testbench.score(testbench.run_filter(MahonyFilter(), rec), rec)
    assert_scores(
        s,
        {"tilt_rmse_deg": 0.25, "tilt_max_deg": 0.35, "heading_drift_deg_per_s": (-0.001, 0.001)},
        estimator="my_mahony",
        seed=1,
    )


@pytest.mark.parametrize("experiment", ["static", "swing"])
def test_the_papers_sensor(testbench_recording, assert_scores, experiment):
    scores = {}
    for seed in (1, 2):
        rec = testbench_recording(experiment, seed=seed, duration=60)
        scores[seed] = testbench.score(testbench.run_filter(MahonyFilter(), rec), rec)
    assert_scores(
        scores,
        {
            "tilt_rmse_deg": 0.8,
            "roll_rmse_deg": 0.8,
            "pitch_rmse_deg": 0.8,
            "heading_drift_deg_per_s": (-0.1, 0.1),
        },
        estimator="my_mahony",
    )
