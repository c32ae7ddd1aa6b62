"""Pipeline (denoiser -> attitude filter) and the package's public surface."""

from __future__ import annotations

import ast
import pathlib

import numpy as np
import pytest

import filters

pytestmark = pytest.mark.numeric

try:
    from test_filters_synthetic import REALISTIC, rmse_deg, swing
except ImportError:  # pragma: no cover
    from tests.test_filters_synthetic import REALISTIC, rmse_deg, swing


def _make() -> filters.Pipeline:
    return filters.Pipeline(
        filters.AdaptiveComplementaryFilter(REALISTIC["accel_noise"]),
        filters.RandomWeightedRLSDenoiser(seed=3),
    )


def test_pipeline_is_denoiser_then_filter() -> None:
    d = swing(duration=60.0, seed=1, **REALISTIC)
    res = _make().run(d.gyro, d.accel, d.dt)
    g = filters.RandomWeightedRLSDenoiser(seed=3).run(d.gyro)
    att = filters.AdaptiveComplementaryFilter(REALISTIC["accel_noise"]).run(g, d.accel, d.dt)
    np.testing.assert_array_equal(res.gyro, g)
    np.testing.assert_array_equal(res.attitude.quaternion, att.quaternion)
    p = _make()
    q = np.array([p.update(a, b, d.dt) for a, b in zip(d.gyro, d.accel, strict=True)])
    np.testing.assert_array_equal(q, res.attitude.quaternion)
    r = rmse_deg(res.attitude.euler[d.t > 10], d.euler_true[d.t > 10])
    assert r[0] < 0.05 and r[1] < 0.05
    p.reset()
    np.testing.assert_array_equal(p.run(d.gyro, d.accel, d.dt).attitude.quaternion, res.attitude.quaternion)


def test_pipeline_without_denoiser() -> None:
    d = swing(duration=10.0, seed=1, **REALISTIC)
    res = filters.Pipeline(filters.ComplementaryFilter()).run(d.gyro, d.accel, d.dt)
    np.testing.assert_array_equal(res.gyro, d.gyro)
    np.testing.assert_array_equal(
        res.attitude.quaternion, filters.ComplementaryFilter().run(d.gyro, d.accel, d.dt).quaternion
    )


def test_pipeline_validation() -> None:
    with pytest.raises(TypeError):
        filters.Pipeline(filters.RLSDenoiser())  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        filters.Pipeline(filters.ComplementaryFilter(), denoiser=object())  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        filters.Pipeline(filters.ComplementaryFilter(), filters.RLSDenoiser(n_axes=2))


def test_result_is_frozen_with_euler() -> None:
    d = swing(duration=5.0)
    r = filters.ComplementaryFilter().run(d.gyro, d.accel, d.dt)
    with pytest.raises(AttributeError):
        r.quaternion = None  # type: ignore[misc]
    assert r.euler.shape == (d.t.size, 3)
    np.testing.assert_array_equal(r.roll, r.euler[:, 0])
    assert r.bias.shape == (d.t.size, 3) and r.error.shape == (d.t.size, 3)


def test_filters_never_imports_mujoco_or_testbench() -> None:
    root = pathlib.Path(filters.__file__).parent
    for path in root.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for n in names:
                assert n.split(".")[0] not in {"mujoco", "testbench", "ahrs"}, (path.name, n)


def test_public_api() -> None:
    names = [
        "ComplementaryFilter", "AdaptiveComplementaryFilter", "RLSDenoiser", "RandomWeightedRLSDenoiser",
        "Pipeline", "AttitudeResult", "pi_loop", "adaptive_gain", "exp_step", "integrate_gyro",
    ]  # fmt: skip
    for name in names:
        assert name in filters.__all__ and hasattr(filters, name)
