"""The filters benchmark runs and reports every estimator (structure only: tests never depend on timing)."""

from __future__ import annotations

import importlib.util
import pathlib

import pytest

BENCH = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "bench_filters.py"


@pytest.fixture(scope="module")
def bench():  # noqa: ANN201
    spec = importlib.util.spec_from_file_location("bench_filters", BENCH)
    mod = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(mod)
    return mod


def test_run_benchmarks_rows(bench) -> None:  # noqa: ANN001
    rows = bench.run_benchmarks(2000, repeats=1, update_calls=200, ahrs_samples=300)
    names = [r["name"] for r in rows]
    for est in ("cf", "acf", "rls", "rwrls"):
        assert f"{est} run" in names and f"{est} update" in names
    for r in rows:
        assert {"name", "samples_per_s", "target", "ahrs_ratio", "meets_target"} <= set(r)
        assert r["samples_per_s"] > 0
    assert "estimator" in bench.format_table(rows)
