"""Users' own estimators on the bench (issue 22): import paths, entry points, programs, the API.

What is checked against what:

- a plugin wrapping our compiled CF gives the CF's quaternions bit for bit (our conventions pass
  through unchanged), through the bank and through ``testbench run``;
- a plugin that works in FRD/NED with scalar-last nav-to-body quaternions, its frames written out
  with scipy's ``Rotation`` (independent of :mod:`filters.conventions`), comes back equal to the
  CF within rounding; the same filter declaring the wrong frame is far off the truth;
- every bad plugin is one line naming the estimator, exit 2, nothing written;
- ``testbench.score`` on ``testbench.simulate``'s recording equals the run's ``metrics.json``
  scores for a plugin, bit for bit (one machine);
- the scores' definitions against scipy (tilt, heading) and the gimbal-lock exclusion.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import testbench
from filters import ComplementaryFilter
from filters.conventions import (
    BODY_FRAMES,
    NAV_FRAMES,
    QUATERNION_MAPS,
    QUATERNION_ORDERS,
    quaternion_from_ours,
    quaternion_to_ours,
)
from testbench.application.config import config_from_table
from testbench.core.errors import TestbenchError as BenchError
from testbench.evaluation.attitude_scores import attitude_scores, heading_error, tilt_error
from testbench.evaluation.estimators import run_estimators
from testbench.evaluation.plugins import PluginError, entry_point_names
from testbench.simulation.simulator import rng_for

ROOT = Path(__file__).resolve().parent.parent
KP, KI = 1.66145, 0.690104

PLUGIN_SOURCE = '''
import numpy as np
from filters import ComplementaryFilter


class Wrapped:
    """Our CF behind the plugin contract."""

    def __init__(self, kp=1.66145, ki=0.690104, gravity=9.80665):
        self.cf = ComplementaryFilter(kp, ki, gravity=gravity)
        self.gravity = gravity

    def run(self, gyro, accel, dt):
        return self.cf.run(gyro, accel, dt)


def make(**kw):
    return Wrapped(**kw)


# --- bad plugins, one way each ------------------------------------------------------------------
not_callable = 42


class NoRun:
    pass


def raises(**kw):
    raise RuntimeError("bad hardware id")


class RunRaises:
    def run(self, gyro, accel, dt):
        raise ZeroDivisionError("my bug")


class WrongShape:
    def run(self, gyro, accel, dt):
        return np.ones((len(gyro), 3))


class IntDtype:
    def run(self, gyro, accel, dt):
        return np.tile([1, 0, 0, 0], (len(gyro), 1))


class NaNOut:
    def run(self, gyro, accel, dt):
        q = np.tile([1.0, 0, 0, 0], (len(gyro), 1))
        q[len(q) // 2] = np.nan
        return q


class NonUnit:
    def run(self, gyro, accel, dt):
        return np.tile([1.01, 0, 0, 0], (len(gyro), 1))


class Stateless:
    def run(self, gyro, accel, dt):
        return ComplementaryFilter().run(gyro, accel, dt).quaternion


class WritesInput:
    def run(self, gyro, accel, dt):
        gyro *= 2.0
        return np.tile([1.0, 0, 0, 0], (len(gyro), 1))


class BadConvention:
    body_frame = "nwu"

    def run(self, gyro, accel, dt):
        return np.tile([1.0, 0, 0, 0], (len(gyro), 1))
'''


@pytest.fixture(scope="module")
def plugin_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A user's module in a directory outside the checkout (and off ``sys.path``)."""
    d = tmp_path_factory.mktemp("user")
    (d / "userfilt.py").write_text(PLUGIN_SOURCE)
    return d


def _table(estimators: dict, duration: float = 30.0, gravity: float = 9.80665) -> dict:
    return {
        "experiment": {"name": "plug", "duration_s": duration, "seed": 11},
        "simulation": {"gravity_m_s2": gravity},
        "motion": {"main": {"profile": "swing", "amplitude_deg": 20.0, "peak_rate_deg_s": 5.0}},
        "denoisers": {},
        "estimators": estimators,
    }


def _config(plugin_dir: Path, estimators: dict, **kw):
    return config_from_table(_table(estimators, **kw), base_dir=plugin_dir)


def _run(config):
    rec = testbench.simulate(config).samples
    return run_estimators(config.estimation, rec, gravity=config.gravity, rng=rng_for(config.seed, "rwrls"))


# --------------------------------------------------------------------------------------------------
# the object contract


def test_a_plugin_wrapping_our_cf_is_the_cf_bit_for_bit(plugin_dir: Path) -> None:
    config = _config(
        plugin_dir,
        {
            "cf": {"filter": "cf", "kp": KP, "ki": KI},
            "mine": {"filter": "userfilt:make", "options": {"kp": KP, "ki": KI}},
        },
    )
    spec = config.estimation.estimators["mine"]
    assert spec.source == str(plugin_dir / "userfilt.py")  # provenance: the file it came from
    res = _run(config)
    assert np.array_equal(res.estimates["mine"].quaternion, res.estimates["cf"].quaternion)
    assert res.estimates["mine"].filter == "userfilt:make"


def test_the_experiments_gravity_reaches_a_callable_that_takes_it(plugin_dir: Path) -> None:
    """A callable with a named ``gravity`` parameter gets the experiment's (``**kw`` does not)."""
    config = _config(plugin_dir, {"mine": {"filter": "userfilt:Wrapped"}}, gravity=9.78)
    assert config.estimation.estimators["mine"].build(config.gravity).obj.gravity == 9.78
    mine = {"filter": "userfilt:Wrapped", "options": {"gravity": 9.7}}
    config = _config(plugin_dir, {"mine": mine}, gravity=9.78)
    assert config.estimation.estimators["mine"].build(config.gravity).obj.gravity == 9.7  # options win
    config = _config(plugin_dir, {"mine": {"filter": "userfilt:make"}}, gravity=9.78)
    assert config.estimation.estimators["mine"].build(config.gravity).obj.gravity == 9.80665


def _scipy_frames(body: str, nav: str) -> tuple[np.ndarray, np.ndarray]:
    """Our axes in the foreign body/nav frames, written out by hand (not filters.conventions)."""
    bodies = {  # rows: the foreign axes in our body axes (x right, y forward, z up)
        "rfu": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
        "flu": [[0, 1, 0], [-1, 0, 0], [0, 0, 1]],  # x forward, y left, z up
        "frd": [[0, 1, 0], [1, 0, 0], [0, 0, -1]],  # x forward, y right, z down
    }
    navs = {"enu": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "ned": [[0, 1, 0], [1, 0, 0], [0, 0, -1]]}
    return np.array(bodies[body], float), np.array(navs[nav], float)


class ForeignCF:
    """Our CF as a filter written in foreign conventions: it takes foreign-frame data, returns
    foreign quaternions (the conversions by scipy's Rotation and hand-written matrices)."""

    def __init__(self, body: str, nav: str, order: str, maps: str) -> None:
        self.cf = ComplementaryFilter(KP, KI)
        self.b, self.n = _scipy_frames(body, nav)
        self.order, self.maps = order, maps

    def run(self, gyro, accel, dt):
        # foreign body -> ours: v_ours = B^T v_f
        q = self.cf.run(gyro @ self.b, accel @ self.b, dt).quaternion
        c = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()  # C_b^n, ours
        cf = self.n @ c @ self.b.T  # C_f^m
        r = Rotation.from_matrix(cf)
        if self.maps == "nav_to_body":
            r = r.inv()
        xyzw = r.as_quat()
        return xyzw if self.order == "xyzw" else xyzw[:, [3, 0, 1, 2]]


CASES = [
    ("frd", "ned", "xyzw", "nav_to_body"),
    ("flu", "enu", "xyzw", "body_to_nav"),
    ("frd", "enu", "wxyz", "nav_to_body"),
    ("rfu", "ned", "wxyz", "body_to_nav"),
]


@pytest.mark.parametrize(("body", "nav", "order", "maps"), CASES)
def test_foreign_conventions_come_back_as_ours(body: str, nav: str, order: str, maps: str) -> None:
    rec = testbench.simulate("swing", duration=30.0, seed=2)
    ours = ComplementaryFilter(KP, KI).run(rec.gyro, rec.accel, rec.dt).quaternion
    conv = {"body_frame": body, "nav_frame": nav, "quaternion_order": order, "quaternion_maps": maps}
    got = testbench.run_filter(ForeignCF(body, nav, order, maps), rec, **conv)
    same_sign = np.where(np.sum(got * ours, axis=1, keepdims=True) < 0, -got, got)
    assert np.max(np.abs(same_sign - ours)) < 1e-12  # two DCM round trips: a few ulps
    # one convention declared wrongly (the quaternion's direction), the same filter is far off
    flipped = "nav_to_body" if maps == "body_to_nav" else "body_to_nav"
    bad = testbench.run_filter(ForeignCF(body, nav, order, maps), rec, **dict(conv, quaternion_maps=flipped))
    assert testbench.score(bad, rec).tilt_rmse_deg > 5.0
    assert testbench.score(got, rec).tilt_rmse_deg < 1.0


def test_every_convention_round_trips_exactly_and_matches_scipy() -> None:
    rng = np.random.default_rng(5)
    q = Rotation.random(50, random_state=rng).as_quat()[:, [3, 0, 1, 2]]
    for body in [*BODY_FRAMES, "ours"]:
        for nav in NAV_FRAMES:
            for order in QUATERNION_ORDERS:
                for maps in QUATERNION_MAPS:
                    kw = {"body": body, "nav": nav, "order": order, "maps": maps}
                    back = quaternion_to_ours(quaternion_from_ours(q, **kw), **kw)
                    c1 = Rotation.from_quat(back[:, [1, 2, 3, 0]]).as_matrix()
                    c0 = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()
                    assert np.max(np.abs(c1 - c0)) < 1e-14, kw
    # ROS: an orientation of imu_link (flu) in ENU, stored x, y, z, w -- against scipy
    b, _ = _scipy_frames("flu", "enu")
    ros = Rotation.from_matrix(Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix() @ b.T).as_quat()
    got = quaternion_to_ours(ros, body="flu", nav="enu", order="xyzw", maps="body_to_nav")
    sign = np.sign(np.sum(got * q, axis=1, keepdims=True))
    assert np.max(np.abs(got * sign - q)) < 1e-14


# --------------------------------------------------------------------------------------------------
# bad plugins: one line naming the estimator


BAD = [
    ("nosuchmodule:make", {}, "cannot load 'nosuchmodule:make': ModuleNotFoundError"),
    ("userfilt:nothing", {}, "has no attribute 'nothing'"),
    ("userfilt:not_callable", {}, "is a int, not a callable"),
    (
        "userfilt:Wrapped",
        {"gain": 1.0},
        "options do not fit Wrapped(): got an unexpected keyword argument 'gain'",
    ),
    (
        "userfilt:make",
        {"gain": 1.0},
        "constructing it raised TypeError: Wrapped.__init__() got an unexpected",
    ),
    ("userfilt:raises", {}, "constructing it raised RuntimeError: bad hardware id"),
    ("userfilt:NoRun", {}, "has no run(gyro, accel, dt) method"),
    ("userfilt:RunRaises", {}, "run() raised ZeroDivisionError: my bug"),
    ("userfilt:WrongShape", {}, "quaternion of shape (96, 3), expected (96, 4)"),
    ("userfilt:IntDtype", {}, "quaternion of dtype int64"),
    ("userfilt:NaNOut", {}, "non-finite quaternion at sample 48 of the chunk"),
    ("userfilt:NonUnit", {}, "quaternion of norm 1.01 at sample 0"),
    ("userfilt:Stateless", {}, "does not carry its state across calls"),
    ("userfilt:WritesInput", {}, "ValueError: output array is read-only"),
    ("userfilt:BadConvention", {}, "body_frame = 'nwu' is not one of"),
]


@pytest.mark.parametrize(("target", "options", "message"), BAD)
def test_a_bad_plugin_is_one_line_naming_it(
    plugin_dir: Path, target: str, options: dict, message: str
) -> None:
    est = {"mine": {"filter": target, "options": options}}
    with pytest.raises(PluginError) as info:
        _config(plugin_dir, est)
    assert str(info.value).startswith("estimator 'mine': ") and message in str(info.value)
    assert "\n" not in str(info.value) and info.value.exit_code == 2


@pytest.mark.parametrize(
    ("table", "key"),
    [
        ({"filter": "userfilt:make", "command": ["x"]}, "estimators.mine.command: unknown key"),
        ({"filter": "userfilt:make", "kp": 1.0}, "estimators.mine.kp: unknown key"),
        ({"filter": "userfilt:make", "options": 3}, "estimators.mine.options: expected a table"),
        ({"filter": "userfilt:make", "body_frame": "up"}, "estimators.mine.body_frame: expected one of"),
        ({"filter": "userfilt:make", "gyro": "rls"}, "estimators.mine.gyro: unknown gyro stream"),
        ({"filter": "program"}, "estimators.mine.command: required key is missing"),
        ({"filter": "program", "command": "./a"}, "estimators.mine.command: expected a list of strings"),
        ({"filter": "program", "command": ["./nope"]}, "estimators.mine.command: program './nope' not found"),
        ({"filter": "program", "command": ["true"], "protocol": "xml"}, "estimators.mine.protocol"),
        ({"filter": "program", "command": ["true"], "options": {}}, "estimators.mine.options: unknown key"),
        ({"filter": "nosuch"}, "estimators.mine.filter: unknown filter 'nosuch'"),
    ],
)
def test_bad_plugin_tables_name_the_key(plugin_dir: Path, table: dict, key: str) -> None:
    with pytest.raises(BenchError) as info:
        _config(plugin_dir, {"mine": table})
    assert str(info.value).startswith(key), str(info.value)


def test_a_bad_plugin_exits_2_with_nothing_written(plugin_dir: Path, tmp_path: Path) -> None:
    cfg = tmp_path / "exp.toml"
    cfg.write_text(
        textwrap.dedent(
            """
            [experiment]
            name = "bad"
            duration_s = 10.0
            [estimators.mine]
            filter = "userfilt:RunRaises"
            """
        )
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    sweep = ["sweep", str(cfg), "--seeds", "2", "--workers", "1", "--out", str(tmp_path / "sw")]
    for args in (["run", str(cfg), "--out", str(tmp_path / "out")], sweep):
        # the module sits beside the config, not on the path: found there
        (tmp_path / "userfilt.py").write_text(PLUGIN_SOURCE)
        r = subprocess.run(
            [sys.executable, "-m", "testbench", *args],
            capture_output=True,
            text=True,
            cwd=ROOT,
            env=env,
            timeout=300,
        )
        assert r.returncode == 2, r.stderr
        lines = [x for x in r.stderr.strip().splitlines() if x.startswith("testbench:")]
        assert lines == ["testbench: error: estimator 'mine': run() raised ZeroDivisionError: my bug"], (
            r.stderr
        )
    assert not (tmp_path / "out").exists() and not (tmp_path / "sw").exists()


# --------------------------------------------------------------------------------------------------
# entry points and programs


def test_an_installed_entry_point_is_found_by_name(plugin_dir: Path, tmp_path: Path, monkeypatch) -> None:
    dist = tmp_path / "site" / "userfilt_dist-0.1.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: userfilt-dist\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[testbench.estimators]\nwrapped_cf = userfilt:make\n")
    monkeypatch.syspath_prepend(str(tmp_path / "site"))
    monkeypatch.syspath_prepend(str(plugin_dir))
    assert "wrapped_cf" in entry_point_names()
    config = config_from_table(
        _table({"cf": {"filter": "cf", "kp": KP, "ki": KI}, "ep": {"filter": "wrapped_cf"}}), base_dir=None
    )
    res = _run(config)
    assert np.array_equal(res.estimates["ep"].quaternion, res.estimates["cf"].quaternion)
    # ours win over an entry point of the same name
    (dist / "entry_points.txt").write_text("[testbench.estimators]\ncf = userfilt:raises\n")
    config = config_from_table(_table({"cf": {"filter": "cf"}}), base_dir=None)
    assert config.estimation.estimators["cf"].filter == "cf"


@pytest.mark.parametrize("protocol", ["text", "binary"])
def test_a_compiled_program_equals_our_cf_in_a_run(
    programs: dict[str, Path], tmp_path: Path, protocol: str
) -> None:
    exe = tmp_path / "build" / "cf"
    exe.parent.mkdir()
    exe.write_bytes(programs["cf"].read_bytes())
    exe.chmod(0o755)
    est = {
        "cf": {"filter": "cf", "kp": KP, "ki": KI},
        "fw": {
            "filter": "program",
            "command": ["./build/cf", f"--{protocol}", "--kp", repr(KP), "--ki", repr(KI)],
            "protocol": protocol,
        },
    }
    config = config_from_table(_table(est), base_dir=tmp_path)  # the command relative to the experiment
    out = testbench.run(config)
    res = out.results["plug"]
    # the C port of the CF: the same operations; the time the program differences is within half an
    # ulp of dt per step (docs/program_protocol.md), so the attitudes agree to far below 1e-9 rad
    assert np.max(np.abs(res.estimates["fw"].quaternion - res.estimates["cf"].quaternion)) < 1e-9
    a, b = out.scores("plug", "fw"), out.scores("plug", "cf")
    assert abs(a["tilt_rmse_deg"] - b["tilt_rmse_deg"]) < 1e-9


def test_a_failing_program_is_one_line_naming_it(programs: dict[str, Path], tmp_path: Path) -> None:
    est = {"fw": {"filter": "program", "command": [str(programs["misbehaving"]), "exit3"]}}
    config = config_from_table(_table(est, duration=10.0), base_dir=tmp_path)
    with pytest.raises(BenchError) as info:
        testbench.run(config)
    assert str(info.value).startswith("estimator 'fw': ") and "\n" not in str(info.value)


# --------------------------------------------------------------------------------------------------
# the public API


def test_simulate_is_the_runs_data_and_score_is_the_runs_scores(plugin_dir: Path) -> None:
    est = {"mine": {"filter": "userfilt:make"}, "acf": {"filter": "acf"}}
    config = _config(plugin_dir, est)
    out = testbench.run(config)  # in memory, the pipeline's chunks
    run = out.results["plug"]
    rec = testbench.simulate(config)
    assert np.array_equal(rec.gyro, run.recording.gyro) and np.array_equal(rec.accel, run.recording.accel)
    assert np.array_equal(rec.truth.quaternion, run.recording.quaternion)
    sys.path.insert(0, str(plugin_dir))
    try:
        import userfilt  # noqa: PLC0415

        q = userfilt.make().run(rec.gyro, rec.accel, rec.dt).quaternion
    finally:
        sys.path.remove(str(plugin_dir))
    mine = testbench.score(q, rec).json_dict()
    assert mine == out.scores("plug", "mine")  # bit for bit, one machine
    assert testbench.score(run.estimates["acf"].quaternion, rec).json_dict() == out.scores("plug", "acf")
    # the physics is shared between seeds: a second seed draws new IMU errors on the same truth
    other = testbench.simulate(config, seed=12)
    assert np.array_equal(other.truth.quaternion, rec.truth.quaternion)
    assert not np.array_equal(other.gyro, rec.gyro)


def test_score_refuses_what_it_cannot_score() -> None:
    rec = testbench.simulate("static", duration=25.0, seed=1)
    with pytest.raises(ValueError, match="float array"):
        testbench.score(np.zeros((3, 4)), rec)
    with pytest.raises(ValueError, match="non-finite"):
        testbench.score(np.full((len(rec), 4), np.nan), rec)
    with pytest.raises(TypeError, match="testbench.Recording"):
        testbench.score(np.zeros((len(rec), 4)), rec.samples)


def test_tilt_and_heading_errors_against_scipy() -> None:
    rng = np.random.default_rng(9)
    true = Rotation.random(200, random_state=rng)
    err_tilt = np.radians(rng.uniform(0, 30, 200))
    err_head = np.radians(rng.uniform(-170, 170, 200))
    axis = rng.normal(size=(200, 3))
    axis[:, 2] = 0.0  # a horizontal axis in the nav frame: a pure tilt
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    # estimate = E * true with E = Rz(heading) * R(horizontal axis, tilt) in the nav frame
    e = Rotation.from_euler("z", err_head[:, None]) * Rotation.from_rotvec(axis * err_tilt[:, None])
    est = e * true
    to_ours = lambda r: r.as_quat()[:, [3, 0, 1, 2]]  # noqa: E731
    tilt = tilt_error(to_ours(est), to_ours(true))
    # independent: angle between the body-frame up directions
    up_e = est.inv().apply([0, 0, 1])
    up_t = true.inv().apply([0, 0, 1])
    ref = np.arccos(np.clip(np.sum(up_e * up_t, axis=1), -1, 1))
    assert np.max(np.abs(tilt - ref)) < 1e-7  # arccos near 0 loses digits; atan2 does not
    assert np.max(np.abs(tilt - err_tilt)) < 1e-12  # a nav-frame tilt about a horizontal axis
    pure = Rotation.from_euler("z", err_head[:, None]) * true
    assert np.max(np.abs(heading_error(to_ours(pure), to_ours(true)) - err_head)) < 1e-12


def test_roll_and_pitch_are_scored_only_away_from_gimbal_lock() -> None:
    t = np.arange(100) * 0.05
    pitch = np.where(t < 2.5, 0.2, np.radians(80.0))
    true = Rotation.from_euler("ZXY", np.stack([0 * t, pitch, 0.3 + 0 * t], axis=1))
    est = Rotation.from_euler("z", 0.01) * true
    to_ours = lambda r: r.as_quat()[:, [3, 0, 1, 2]]  # noqa: E731
    s = attitude_scores(t, to_ours(est), to_ours(true), warmup_s=0.0)
    assert s.roll_pitch_samples == 50  # only the samples at 0.2 rad pitch
    assert s.tilt_max_deg < 1e-9  # a heading error is no tilt
    assert abs(s.heading_rmse_deg - np.degrees(0.01)) < 1e-9
