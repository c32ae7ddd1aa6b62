"""Regression tests that catch a broken adaptation (issue 11, deliverable 5).

Each mutant breaks the adaptive complementary filter in one listed way; on the experiments that
drive it through its motion classes (``experiments/motion_steps.toml``: rate steps whose alpha
crosses beta and h; ``experiments/motion_aggressive.toml``: two axes near the servo limits with a
long lever arm, alpha > h on most samples) each must move the scores of ``metrics.json`` by more
than their seed spread, and the unmutated filter must not.

The mutants live here, not in production code. The ACF's per-sample step is a numba kernel
(:func:`filters._kernels._pi_step`), so a mutant is the kernel's own Python source with one
textual change (asserted to apply exactly once), executed in the kernel module's globals and run
sample by sample by a subclass of :class:`filters.AdaptiveComplementaryFilter` (the beta mutant
only changes the threshold the subclass hands to the kernel). The same harness without a change is
checked to reproduce the compiled filter bit for bit, so what a mutant changes is the mutation.

Mutants:

- ``no_class_logic``: the adaptive switch off (``kp = kp_max`` always, no rule 3 -- a plain CF);
- ``alpha_no_abs``: eq. (10) without the absolute value, ``alpha = |a|/g - 1`` (a sign error:
  decelerations below 1 g count as static);
- ``alpha_sign``: ``alpha = | |a|/g + 1 |`` (the sign of the 1 flipped: every sample is high);
- ``beta_unit``: eq. (11) with sigma left in m/s^2 instead of g (beta g or g^2 times too large);
- ``rule3_branch``: the rule-3 branch returns rule 1's gain in the low class (the accelerometer
  trusted under high acceleration).

Scores (each a number of ``metrics.json``): the ACF's roll and pitch RMSE over the scored window
and per motion class (truth classes, :mod:`testbench.evaluation.class_scores`), its own class
shares and its mean kp. Measured with these settings (3 seeds; 50 s, 20 s warm-up, except the
whole 560 s mission): |mutant mean - unmutated mean| / seed range of the unmutated filter, the
largest over all scores (and which), then the largest over the attitude RMSEs:

==============  ==============  ==============  ==============  ==============
mutant          motion_steps    aggressive      vibration       mission
==============  ==============  ==============  ==============  ==============
no_class_logic  187 kp / 16     1647 kp / 19    1435 kp / 20    191 st / 38
alpha_no_abs    81 kp / 7.1     582 kp / 9.9    712 kp / 60     106 st / 24
alpha_sign      525 hi / 24     399 kp / 35     2635 hi / 4.3   3148 rmse
beta_unit       33 kp / 2.2     73 kp / 2.4     119 kp / 0.43   121 st / 9.9
rule3_branch    75 hi / 12      1274 kp / 18    1365 hi / 22    45 rmse
==============  ==============  ==============  ==============  ==============

(kp: mean kp; hi / st: the ACF's high / static class share; rmse: an attitude RMSE.) Every mutant
but ``beta_unit`` is also caught by the attitude RMSE alone (tested). A wrong unit
of beta shows in the class shares and kp but hardly in the attitude: rule 2's taper is continuous
at beta, so a wrong ``beta'`` changes kp only where alpha lies between the two, and there by at
most about ``kp_max beta' / h``.
"""

from __future__ import annotations

import inspect
import textwrap
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

import filters._kernels as kernels
from filters import AdaptiveComplementaryFilter
from filters.gains import accel_beta
from testbench.application.config import load_config
from testbench.core.paths import experiments_dir
from testbench.core.results import RAW, EstimateTrack, RunResult
from testbench.evaluation.metrics import score_run
from testbench.simulation.simulator import measure, simulate_truth

pytestmark = pytest.mark.numeric

#: Experiment -> duration (s): 50 s = 30 s scored after the 20 s warm-up, every class still visited;
#: the mission reaches its high class only after 190 s, so it runs whole (slow).
DURATIONS: dict[str, float | None] = {
    "motion_steps": 50.0,
    "motion_aggressive": 50.0,
    "vibration": 50.0,
    "mission": None,
}
EXPERIMENTS = [
    pytest.param(name, marks=pytest.mark.slow) if DURATIONS[name] is None else name for name in DURATIONS
]
SEEDS = 3
#: A mutant must move some score by more than this many seed ranges of the unmutated filter.
MARGIN = 3.0


def mutate(kernel: Any, old: str, new: str, **globals_: Any) -> Callable[..., Any]:
    """The Python function of numba ``kernel`` with ``old`` replaced by ``new`` (exactly once)."""
    src = textwrap.dedent(inspect.getsource(kernel.py_func))
    src = "\n".join(line for line in src.splitlines() if not line.startswith("@"))
    assert src.count(old) == 1, f"mutation site not unique in {kernel.py_func.__name__}: {old!r}"
    namespace = {**kernel.py_func.__globals__, **globals_}
    exec(compile(src.replace(old, new), f"<mutant of {kernel.py_func.__name__}>", "exec"), namespace)  # noqa: S102
    return namespace[kernel.py_func.__name__]


ALPHA = "alpha = abs(an / gravity - 1.0)"
STEPS: dict[str, Callable[..., Any]] = {
    "unmutated": kernels._pi_step.py_func,
    "no_class_logic": mutate(kernels._pi_step, "adaptive = cfg[CFG_ADAPTIVE] != 0.0", "adaptive = False"),
    "alpha_no_abs": mutate(kernels._pi_step, ALPHA, "alpha = an / gravity - 1.0"),
    "alpha_sign": mutate(kernels._pi_step, ALPHA, "alpha = abs(an / gravity + 1.0)"),
    "beta_unit": kernels._pi_step.py_func,
    "rule3_branch": mutate(
        kernels._pi_step,
        ALPHA,
        ALPHA,
        adaptive_gain=mutate(kernels.adaptive_gain, "return 0.0, MOTION_HIGH", "return kp_max, MOTION_LOW"),
    ),
}
MUTANTS = [m for m in STEPS if m != "unmutated"]
#: Mutants that must also move an attitude RMSE (overall or per class) by more than MARGIN ranges.
ATTITUDE_DETECTED = ("no_class_logic", "alpha_no_abs", "alpha_sign", "rule3_branch")


class SteppedACF(AdaptiveComplementaryFilter):
    """The ACF run sample by sample through a given (possibly mutated) Python step function."""

    def __init__(self, step: Callable[..., Any], *args: Any, beta_in_si: bool = False, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._step_fn = step
        if beta_in_si:  # the mutant: sigma not converted to g in eq. (11)
            reading, k, bias = kwargs["beta_reading"], kwargs["beta_k"], kwargs["accel_bias"]
            self._cfg[kernels.CFG_BETA] = accel_beta(self._sigma, 1.0, reading=reading, k=k, accel_bias=bias)

    def run_track(self, gyro: np.ndarray, accel: np.ndarray, dt: float) -> EstimateTrack:
        n = len(gyro)
        q, kp, alpha = np.empty((n, 4)), np.empty(n), np.empty(n)
        cls = np.empty(n, dtype=np.int8)
        state, cfg = self._state, self._cfg
        for k in range(n):
            kp[k], alpha[k], cls[k], _ = self._step_fn(state, *gyro[k], *accel[k], dt, cfg)
            q[k] = state[kernels.ST_Q : kernels.ST_Q + 4]
        return EstimateTrack("acf", "acf", RAW, q, np.zeros((n, 3)), kp, alpha, cls)


def score_vector(scores: dict[str, Any]) -> dict[str, float]:
    """The ACF's scores of ``metrics.json`` that a broken adaptation may move."""
    att, mc = scores["attitude"]["acf"], scores["motion_classes"]["estimators"]["acf"]
    out = {f"{a} rmse": att[a]["rmse"] for a in ("roll", "pitch")}
    for c in ("static", "low", "high"):
        for a in ("roll", "pitch"):
            v = mc[c][a]["rmse"]
            if v is not None:
                out[f"{c} {a} rmse"] = v
        out[f"share {c}"] = att["motion_class_fraction"][c]
    out["kp mean"] = att["kp_mean"]
    return out


def compiled_and_stepped(name: str) -> dict[str, list[dict[str, float]]]:
    """Per seed, the score vector of the compiled ACF and of every stepped variant."""
    config = load_config(experiments_dir() / f"{name}.toml", duration_s=DURATIONS[name])
    trace = simulate_truth(config)
    spec = config.estimation.estimators["acf"]
    settings = config.estimation.as_settings()
    kwargs = {
        "kp_max": spec.kp, "ki": spec.ki, "h": spec.h, "gravity": config.gravity,
        "beta_reading": spec.beta_reading, "beta_k": spec.beta_k, "accel_bias": spec.accel_bias,
        "rule2": spec.rule2,
    }  # fmt: skip
    out: dict[str, list[dict[str, float]]] = {m: [] for m in ("compiled", *STEPS)}
    for s in range(SEEDS):
        rec = measure(trace, config.imu, config.physics_rate_hz, config.seed + s)

        def scores(track: EstimateTrack, rec: Any = rec) -> dict[str, float]:
            run = RunResult(recording=rec, denoised={}, estimates={"acf": track}, settings=settings)
            return score_vector(score_run(run, roles={"acf": "acf", "acf_raw": "acf"}))

        res = spec.build(config.gravity).run(rec.gyro, rec.accel, rec.dt)
        compiled = EstimateTrack(
            "acf", "acf", RAW, res.quaternion, res.bias, res.kp, res.alpha, res.motion_class
        )
        out["compiled"].append(scores(compiled))
        for m, step in STEPS.items():
            acf = SteppedACF(step, spec.accel_noise_std, beta_in_si=m == "beta_unit", **kwargs)
            track = acf.run_track(rec.gyro, rec.accel, rec.dt)
            if m == "unmutated":  # the harness adds nothing: bit for bit the compiled filter
                np.testing.assert_array_equal(track.quaternion, res.quaternion)
                np.testing.assert_array_equal(track.motion_class, res.motion_class)
            out[m].append(scores(track))
    return out


@pytest.fixture(scope="module", params=EXPERIMENTS)
def experiment_scores(request: pytest.FixtureRequest) -> tuple[str, dict[str, list[dict[str, float]]]]:
    return request.param, compiled_and_stepped(request.param)


def _shift(base: list[dict[str, float]], other: list[dict[str, float]]) -> dict[str, float]:
    """|mean(other) - mean(base)| / seed range of base, per score present in both."""
    out = {}
    for key in base[0]:
        if not all(key in d for d in base + other):
            continue
        b = np.array([d[key] for d in base])
        o = np.array([d[key] for d in other])
        spread = float(b.max() - b.min())
        diff = abs(float(o.mean() - b.mean()))
        out[key] = diff / spread if spread > 0 else (np.inf if diff > 0 else 0.0)
    return out


def test_the_experiments_visit_every_class(experiment_scores: tuple[str, Any]) -> None:
    """Without real class transitions no mutant could be detected: each class is visited, and the
    seeds really differ (a seed spread of zero would make the comparison meaningless)."""
    name, scores = experiment_scores
    base = scores["compiled"]
    shares = {c: np.mean([d[f"share {c}"] for d in base]) for c in ("low", "high")}
    assert shares["low"] > 0.05 and shares["high"] > 0.05, (name, shares)
    assert len({d["roll rmse"] for d in base}) == SEEDS


def test_unmutated_filter_is_not_detected(experiment_scores: tuple[str, Any]) -> None:
    _, scores = experiment_scores
    assert scores["unmutated"] == scores["compiled"]  # bit for bit, so every shift is 0
    assert max(_shift(scores["compiled"], scores["unmutated"]).values()) == 0.0


@pytest.mark.parametrize("mutant", MUTANTS)
def test_mutant_is_detected(experiment_scores: tuple[str, Any], mutant: str) -> None:
    """The mutant moves some score of metrics.json by more than MARGIN seed ranges."""
    name, scores = experiment_scores
    shift = _shift(scores["compiled"], scores[mutant])
    worst = max(shift, key=shift.get)
    assert shift[worst] > MARGIN, (name, mutant, shift)
    if mutant in ATTITUDE_DETECTED:
        assert max(v for k, v in shift.items() if "rmse" in k) > MARGIN, (name, mutant, shift)
