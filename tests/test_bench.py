"""``testbench bench`` (testbench/application/bench.py): structure of the result and of its rendering.

The figures themselves depend on the machine: no test asserts on a timing, only that every
documented field is there, positive where it is a measurement, JSON-serialisable and rendered.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import pytest

from testbench.application import bench


@pytest.fixture(scope="module")
def result() -> dict[str, Any]:
    return bench.run_bench(quick=True, include_24h=False)


def _positive(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) and x > 0


def test_sections(result: dict[str, Any]) -> None:
    assert set(result) >= {
        "started_utc",
        "quick",
        "sizes",
        "machine",
        "simulation",
        "estimators",
        "mcap",
        "paper_run",
        "memory",
        "elapsed_s",
    }
    assert result["quick"] is True
    assert _positive(result["elapsed_s"])


def test_machine(result: dict[str, Any]) -> None:
    m = result["machine"]
    assert m["cpu"] and _positive(m["cores"]) and _positive(m["cores_usable"])
    assert m["ram_gib"] is None or _positive(m["ram_gib"])
    assert "openblas_coretype" in m and "load_average" in m and "load_average_end" in m
    for dist in ("python", "numpy", "mujoco", "numba", "mcap"):
        assert m["versions"][dist]


def test_simulation(result: dict[str, Any]) -> None:
    s = result["simulation"]
    assert s["steps"] == bench.QUICK.sim_steps and s["physics_rate_hz"] == 1000.0
    for key in ("runner", "bare_rollout", "mj_step_loop", "imu_model"):
        assert all(_positive(s[key][k]) for k in ("seconds", "steps_per_s", "us_per_step")), key
    assert _positive(s["runner_vs_bare"])
    st = s["stream"]
    assert st["output_samples"] == round(bench.QUICK.stream_duration_s * st["output_rate_hz"])
    assert st["physics_steps"] > st["output_samples"]
    assert all(_positive(st[k]) for k in ("seconds", "steps_per_s", "samples_per_s", "us_per_step"))


def test_estimators(result: dict[str, Any]) -> None:
    rows = {r["name"]: r for r in result["estimators"]}
    for est in ("cf", "acf", "rls", "rwrls"):
        batch, update = rows[f"{est} run"], rows[f"{est} update"]
        assert batch["kind"] == "batch" and update["kind"] == "update"
        assert _positive(batch["samples_per_s"]) and _positive(update["samples_per_s"])
        assert batch["target"] == bench.TARGETS[est] and update["target"] == bench.TARGETS["update"]
        assert isinstance(batch["meets_target"], bool)
    pytest.importorskip("ahrs")
    ref = [r for r in result["estimators"] if r["kind"] == "reference"]
    assert len(ref) == 1 and "Mahony" in ref[0]["name"] and _positive(ref[0]["samples_per_s"])
    assert all(_positive(rows[f"{e} run"]["ahrs_ratio"]) for e in ("cf", "acf", "rls", "rwrls"))


def test_mcap(result: dict[str, Any]) -> None:
    mc = result["mcap"]
    assert mc["experiment"] == "static"
    assert mc["samples"] == round(bench.QUICK.paper_duration_s * 20.0)
    # Per sample at least: one /tf, /imu/raw, /imu/truth, /attitude/truth, /joints, and per estimator
    # /attitude/<e> and /filter/<e>/state.
    assert mc["messages"] > 9 * mc["samples"] and mc["channels"] >= 9
    for key in ("file_bytes", "bare_file_bytes", "payload_bytes", "ours_vs_bare", "bytes_per_sample"):
        assert _positive(mc[key]), key
    assert mc["bytes_per_sample"] == mc["file_bytes"] / mc["samples"]
    for side in ("ours", "bare"):
        assert _positive(mc[side]["seconds"]) and _positive(mc[side]["messages_per_s"])
    assert _positive(mc["ours"]["samples_per_s"]) and _positive(mc["read_run"]["samples_per_s"])


def test_paper_run(result: dict[str, Any]) -> None:
    p = result["paper_run"]
    assert set(p["stages"]) == {"simulation", "filters", "metrics", "mcap", "study", "figures", "report"}
    assert all(v >= 0 for v in p["stages"].values())
    assert _positive(p["total_s"]) and _positive(p["wall_s"])
    assert set(p["experiments"]) == {"static", "swing"}
    assert all(e["samples"] == round(bench.QUICK.paper_duration_s * 20.0) for e in p["experiments"].values())


def test_memory(result: dict[str, Any]) -> None:
    mem = result["memory"]
    assert _positive(mem["baseline"]["peak_rss_mib"]) and _positive(mem["baseline"]["wall_s"])
    runs = mem["runs"]
    assert [r["duration_s"] for r in runs] == list(bench.QUICK.memory_durations_s)  # no 24 h runs
    for r in runs:
        assert r["output_rate_hz"] == 20.0 and r["samples"] == round(20.0 * r["duration_s"])
        for key in ("file_bytes", "wall_s", "peak_rss_mib", "us_per_step", "physics_steps"):
            assert _positive(r[key]), key
        # The simulate child imports at least what the import-only child does.
        assert r["peak_rss_mib"] > 0.5 * mem["baseline"]["peak_rss_mib"]
    assert isinstance(mem["bounded"], bool)
    assert isinstance(mem["growth_mib"], float) and isinstance(mem["growth_from_shortest_mib"], float)


def test_json_round_trip(result: dict[str, Any]) -> None:
    text = json.dumps(result, allow_nan=False)
    assert json.loads(text) == result


def test_format_renders_every_section(result: dict[str, Any]) -> None:
    text = bench.format_bench(result)
    for heading in ("[machine]", "[simulation]", "[estimators]", "[mcap]", "[paper run]", "[memory]"):
        assert heading in text
    for label in (
        "bare mujoco.rollout",
        "PhysicsRunner.advance",
        "stream_simulation",
        "rwrls update",
        "bare mcap Writer",
        "write_run_file",
        "figures",
        "imports only",
        "peak RSS",
    ):
        assert label in text, label
    assert result["machine"]["cpu"] in text


def test_measure_child_is_not_charged_with_the_parent() -> None:
    ballast = bytearray(256 * 2**20)  # the parent is big; an empty child must not report that
    ballast[::4096] = b"x" * len(ballast[::4096])
    m = bench.measure_child([sys.executable, "-c", "pass"])
    assert 0 < m["peak_rss_mib"] < 128 and _positive(m["wall_s"])
    del ballast
    with pytest.raises(RuntimeError, match="failed"):
        bench.measure_child([sys.executable, "-c", "raise SystemExit(3)"])


def test_config_at_rate(tmp_path: Path) -> None:
    from testbench.application.config import load_config

    target = bench.config_at_rate(bench._static_config_path(), 100.0, tmp_path / "static.toml")
    config = load_config(target)
    assert config.output_rate_hz == 100.0 and config.name == "static"
    assert config.decimation == 10


def test_cli_options() -> None:
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    bench.add_bench_parser(sub)
    args = parser.parse_args(["bench", "--json", "--quick", "--no-24h"])
    assert args.json and args.quick and args.no_24h and args.func is bench.cmd_bench
    args = parser.parse_args(["bench"])
    assert not (args.json or args.quick or args.no_24h)


def test_cmd_bench_json(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], result: dict[str, Any]
) -> None:
    seen = {}

    def fake(quick: bool, include_24h: bool, progress: Any) -> dict[str, Any]:
        seen.update(quick=quick, include_24h=include_24h)
        return result

    monkeypatch.setattr(bench, "run_bench", fake)
    assert bench.cmd_bench(argparse.Namespace(json=True, quick=True, no_24h=True, process_rows=None)) == 0
    assert json.loads(capsys.readouterr().out) == result
    assert seen == {"quick": True, "include_24h": False}
    assert bench.cmd_bench(argparse.Namespace(json=False, quick=True, no_24h=False, process_rows=None)) == 0
    assert "[memory]" in capsys.readouterr().out and seen["include_24h"] is True


def test_sweep_and_reproduce_sections(result: dict[str, Any]) -> None:
    sweep, rep = result["sweep"], result["reproduce"]
    assert sweep["rows_identical"] is True  # the new path's rows are the old path's, bit for bit
    for path in ("old", "new", "large"):
        assert _positive(sweep[path]["wall_s"]) and _positive(sweep[path]["runs_per_s"])
        assert sweep[path]["runs"] == sweep[path]["seeds"] * sweep["experiments"]
    assert _positive(sweep["floor"]["physics_s"]) and _positive(sweep["floor"]["per_run_s"])
    assert rep["mcap_identical"] is True
    for command in (rep["command"], sweep["mid"]["command"]):  # the whole command, one run with its probe
        assert len(command["walls_s"]) == len(command["probes_s"]) == bench.QUICK.command_repeats
        assert all(_positive(x) for x in command["walls_s"] + command["probes_s"])
    for path in ("old", "new"):
        assert _positive(rep[path]["wall_s"]) and set(rep[path]["stages"]) >= {"simulation", "mcap"}
    # every timed path: its repeats, a probe after each, and the best repeat as its figure
    repeats = {"large": bench.QUICK.large_repeats}
    timed = [(rep, "old"), (rep, "new"), (sweep, "old"), (sweep, "new"), (sweep, "mid"), (sweep, "large")]
    for section, path in timed:
        rec = section[path]
        n = repeats.get(path, bench.QUICK.timing_repeats)
        assert len(rec["walls_s"]) == len(rec["probes_s"]) == n, path
        assert rec["wall_s"] == min(rec["walls_s"]) and all(_positive(p) for p in rec["probes_s"])
    text = bench.format_bench(result)
    assert "[sweep]" in text and "[reproduce]" in text and "floor" in text
    assert "fresh interpreter (make reproduce)" in text and "whole `testbench sweep` command" in text


def test_interleaved_order_best_and_probe(monkeypatch: pytest.MonkeyPatch) -> None:
    """Repeats alternate between the paths; each path's figure is its shortest repeat and the result
    returned is that repeat's; a probe follows every call."""
    from testbench.application import bench_timing

    calls: list[str] = []
    probes = iter(range(1, 100))
    monkeypatch.setattr(bench_timing, "machine_probe", lambda: float(next(probes)))
    clock = iter([0.0, 3.0, 10.0, 11.0, 20.0, 21.0, 30.0, 35.0])  # walls: a 3, b 1, a 1, b 5
    monkeypatch.setattr(bench_timing, "_clock", lambda: next(clock))

    def fn(name: str) -> Any:
        def call() -> str:
            calls.append(name)
            return f"{name}{len(calls)}"

        return call

    got = bench_timing.interleaved({"a": fn("a"), "b": fn("b")}, 2)
    assert calls == ["a", "b", "a", "b"]
    assert got["a"]["walls_s"] == [3.0, 1.0] and got["b"]["walls_s"] == [1.0, 5.0]
    assert got["a"]["probes_s"] == [1.0, 3.0] and got["b"]["probes_s"] == [2.0, 4.0]
    assert (got["a"]["best_s"], got["a"]["best_probe_s"], got["a"]["result"]) == (1.0, 3.0, "a3")
    assert (got["b"]["best_s"], got["b"]["best_probe_s"], got["b"]["result"]) == (1.0, 2.0, "b2")


def test_machine_probe_is_a_positive_time() -> None:
    from testbench.application import bench_timing

    assert _positive(bench_timing.machine_probe())
