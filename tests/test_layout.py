"""The Foxglove layout ``experiments/foxglove-layout.json`` against a file written by ``write_run_file``.

The layout names topics and message paths (Plot series, the 3D panel's topics and frames, Raw Messages);
these tests check that each one exists in an MCAP written with the default estimators and denoisers
(``testbench.evaluation.estimators.DEFAULT_ESTIMATORS`` / ``DEFAULT_DENOISERS``), that every field a path
names
exists in that channel's messages (and is a number for a Plot series), and that the layout is a
well-formed Foxglove layout: ``configById``, ``layout`` (a mosaic tree whose leaves are exactly the
panel ids), ``globalVariables``, ``userNodes``, ``playbackConfig``.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from testbench.core.results import EstimateTrack, RunResult
from testbench.core.samples import Recording
from testbench.evaluation.estimators import DEFAULT_DENOISERS, DEFAULT_ESTIMATORS
from testbench.recording import channels as chn
from testbench.recording import reader, summary, writer
from testbench.recording.scene import scene_update
from testbench.simulation.model import load_turntable

#: The ahrs peers as a run names them when configured (``[estimators.mahony] filter = "mahony"``);
#: the layout plots them too (a run without them leaves those series empty).
PEERS = {p: {"filter": p, "gyro": "raw"} for p in ("mahony", "madgwick", "ekf", "fusion")}
LAYOUT = Path(__file__).resolve().parents[1] / "experiments" / "foxglove-layout.json"
PANEL_TYPES = {"3D", "Plot", "RawMessages"}
N = 40

# a topic (optionally quoted) and then .field.field...; no filters, slices or variables
_PATH = re.compile(r'^(?P<topic>"[^"]+"|/[A-Za-z0-9_/\-]+)(?P<fields>(\.[A-Za-z_][A-Za-z0-9_]*)*)$')


def parse_path(path: str) -> tuple[str, list[str]]:
    """``/attitude/cf.roll_error_deg`` -> (``/attitude/cf``, ``["roll_error_deg"]``)."""
    m = _PATH.match(path)
    if m is None:
        raise ValueError(f"unsupported message path {path!r}")
    topic = m["topic"].strip('"')
    return topic, [f for f in m["fields"].split(".") if f]


def mosaic_leaves(node: Any) -> Iterator[str]:
    if isinstance(node, str):
        yield node
        return
    assert isinstance(node, dict) and node.get("direction") in ("row", "column"), node
    assert 0 < node.get("splitPercentage", 50) < 100
    yield from mosaic_leaves(node["first"])
    yield from mosaic_leaves(node["second"])


def layout_references(layout: dict[str, Any]) -> list[tuple[str, str, list[str] | None, bool]]:
    """Every (panel id, topic, field path or None, must be numeric) the layout refers to."""
    refs: list[tuple[str, str, list[str] | None, bool]] = []
    for panel, cfg in layout["configById"].items():
        kind = panel.split("!", 1)[0]
        if kind == "Plot":
            for series in cfg["paths"]:
                topic, fields = parse_path(series["value"])
                refs.append((panel, topic, fields, True))
        elif kind == "3D":
            refs.extend((panel, topic, None, False) for topic in cfg["topics"])
        elif kind == "RawMessages":
            topic, fields = parse_path(cfg["topicPath"])
            refs.append((panel, topic, fields or None, False))
    return refs


def field_problem(msg: dict[str, Any], fields: list[str], numeric: bool) -> str | None:
    """Why ``msg`` has no (numeric) value at ``fields``, or None."""
    value: Any = msg
    for depth, name in enumerate(fields):
        if not isinstance(value, dict) or name not in value:
            return f"has no field {'.'.join(fields[: depth + 1])}"
        value = value[name]
    if numeric and (isinstance(value, bool) or not isinstance(value, (int, float))):
        return f"field {'.'.join(fields)} is not a number"
    return None


def layout_problems(layout: dict[str, Any], mcap: Path) -> list[str]:
    """What in ``layout`` does not exist in the file ``mcap`` (empty: everything does)."""
    problems: list[str] = []
    info = summary.file_summary(mcap)
    topics = {c["topic"] for c in info["channels"]}
    refs = layout_references(layout)
    wanted = sorted({t for _, t, _, _ in refs if t in topics} | {chn.TOPIC_TF})
    data = reader.read_channels(mcap, wanted)
    for panel, topic, fields, numeric in refs:
        if topic not in topics:
            problems.append(f"{panel}: topic {topic} is not in the file")
            continue
        if fields is None:
            continue
        msgs = data[topic][1]
        if not msgs:
            problems.append(f"{panel}: topic {topic} has no messages")
        for k, msg in enumerate(msgs[:5]):
            problem = field_problem(msg, fields, numeric)
            if problem:
                problems.append(f"{panel}: {topic} message {k} {problem}")
                break
    transforms = [x for m in data[chn.TOPIC_TF][1] for x in m["transforms"]]
    frames = {x["child_frame_id"] for x in transforms} | {x["header"]["frame_id"] for x in transforms}
    for panel, cfg in layout["configById"].items():
        if panel.startswith("3D!"):
            if cfg.get("followTf") not in frames:
                problems.append(f"{panel}: followTf {cfg.get('followTf')!r} is not a /tf frame")
            for key in cfg.get("transforms", {}):
                if key.removeprefix("frame:") not in frames:
                    problems.append(f"{panel}: transform {key} is not a /tf frame")
    return problems


def default_run() -> RunResult:
    """A short synthetic run with the default estimator and denoiser names."""
    rng = np.random.default_rng(3)
    t = np.arange(N, dtype=np.int64) * 50_000_000
    ident = np.tile([1.0, 0.0, 0.0, 0.0], (N, 1))
    rec = Recording(
        time_ns=t,
        quaternion=ident,
        body_rate=np.zeros((N, 3)),
        specific_force=np.tile([0.0, 0.0, 9.80665], (N, 1)),
        joint_angle=np.zeros((N, 2)),
        joint_rate=np.zeros((N, 2)),
        joint_reference=np.zeros((N, 2)),
        gyro=1e-3 * rng.standard_normal((N, 3)),
        accel=np.tile([0.0, 0.0, 9.80665], (N, 1)),
        metadata={"seed": "3"},
        attachments={"turntable.xml": b"<mujoco/>"},
    )
    denoised = {name: rec.gyro * 0.5 for name in DEFAULT_DENOISERS}
    estimates = {
        name: EstimateTrack(
            name=name,
            filter=spec["filter"],
            gyro_source=spec["gyro"],
            quaternion=ident.copy(),
            bias=np.zeros((N, 3)),
            kp=np.full(N, 1.66145),
            alpha=np.zeros(N),
            motion_class=np.zeros(N, dtype=np.int8),
        )
        for name, spec in {**DEFAULT_ESTIMATORS, **PEERS}.items()
    }
    return RunResult(recording=rec, denoised=denoised, estimates=estimates, settings={"warmup_s": "20.0"})


@pytest.fixture(scope="module")
def layout() -> dict[str, Any]:
    return json.loads(LAYOUT.read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def mcap(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("layout") / "run.mcap"
    table = load_turntable()
    writer.write_run_file(path, default_run(), table.frames(), scene_update(table))
    return path


def test_layout_is_a_foxglove_layout(layout: dict[str, Any]) -> None:
    assert set(layout) >= {"configById", "layout", "globalVariables", "userNodes", "playbackConfig"}
    leaves = list(mosaic_leaves(layout["layout"]))
    assert len(leaves) == len(set(leaves))
    assert set(leaves) == set(layout["configById"])
    for panel in leaves:
        kind, _, ident = panel.partition("!")
        assert kind in PANEL_TYPES and ident, panel
    plots = [cfg for panel, cfg in layout["configById"].items() if panel.startswith("Plot!")]
    assert plots
    for cfg in plots:
        assert cfg["xAxisVal"] == "timestamp"
        for series in cfg["paths"]:
            assert series["enabled"] is True and series["timestampMethod"] == "receiveTime"


def test_layout_shows_what_the_brief_asks(layout: dict[str, Any]) -> None:
    refs = {(topic, ".".join(fields or [])) for _, topic, fields, _ in layout_references(layout)}
    for est in ("cf", "acf", "rwrls_acf"):
        for angle in ("roll", "pitch", "heading"):
            assert (f"/attitude/{est}", f"{angle}_error_deg") in refs
    assert ("/imu/raw", "angular_velocity.y") in refs
    for topic in ("/gyro/rls", "/gyro/rwrls"):
        assert (topic, "vector.y") in refs
    for peer in PEERS:
        assert (f"/attitude/{peer}", "roll_error_deg") in refs
    assert ("/filter/acf/state", "kp") in refs and ("/filter/acf/state", "motion_class") in refs
    (three_d,) = [cfg for panel, cfg in layout["configById"].items() if panel.startswith("3D!")]
    assert three_d["followTf"] == "world"
    assert three_d["topics"]["/scene"]["visible"] is True
    assert "axisSize" in three_d["scene"]["transforms"] and "axisScale" not in three_d["scene"]["transforms"]
    assert "linkedGlobalVariables" not in layout
    shown = {k.removeprefix("frame:") for k, v in three_d["transforms"].items() if v.get("visible")}
    assert shown >= {"world", "base", "outer", "platform", "imu"} | {f"imu_{e}" for e in DEFAULT_ESTIMATORS}


def test_every_topic_and_field_of_the_layout_is_in_the_file(layout: dict[str, Any], mcap: Path) -> None:
    assert layout_problems(layout, mcap) == []


def test_the_check_catches_a_missing_topic_field_and_frame(layout: dict[str, Any], mcap: Path) -> None:
    bad = copy.deepcopy(layout)
    plot = bad["configById"]["Plot!roll_error"]["paths"]
    plot.append({**plot[0], "value": "/attitude/kalman.roll_error_deg"})
    plot.append({**plot[0], "value": "/attitude/cf.roll_err_deg"})
    plot.append({**plot[0], "value": "/attitude/cf.quaternion"})  # an object, not a number
    bad["configById"]["3D!turntable"]["transforms"]["frame:imu_kalman"] = {"visible": True}
    bad["configById"]["3D!turntable"]["topics"]["/markers"] = {"visible": True}
    problems = "\n".join(layout_problems(bad, mcap))
    assert "topic /attitude/kalman is not in the file" in problems
    assert "/attitude/cf message 0 has no field roll_err_deg" in problems
    assert "/attitude/cf message 0 field quaternion is not a number" in problems
    assert "transform frame:imu_kalman is not a /tf frame" in problems
    assert "topic /markers is not in the file" in problems
    assert len(problems.splitlines()) == 5


def test_the_shipped_layout_is_the_generated_one(layout: dict[str, Any], mcap: Path) -> None:
    """``experiments/foxglove-layout.json`` is ``testbench layout --format lichtblick`` of a run with
    the default estimators and denoisers and the peers (Fusion included): regenerate it with
    ``layout_of(file_summary(run), "lichtblick")`` when the generator changes."""
    from testbench.recording.layout import layout_of

    assert layout == layout_of(summary.file_summary(mcap), "lichtblick")


def test_message_path_parser() -> None:
    assert parse_path("/filter/rwrls_acf/state.gyro_bias.x") == (
        "/filter/rwrls_acf/state",
        ["gyro_bias", "x"],
    )
    assert parse_path('"/odd topic".a') == ("/odd topic", ["a"])
    assert parse_path("/scene") == ("/scene", [])
    with pytest.raises(ValueError, match="unsupported"):
        parse_path("/attitude/cf.roll_error_deg{x==1}")


def test_layout_paths_are_contract_fields() -> None:
    """Every topic the layout names is a contract channel and every field path one of its fields."""
    layout = json.loads(LAYOUT.read_text(encoding="utf-8"))
    for panel, topic, fields, numeric in layout_references(layout):
        hit = chn.spec_of(topic)
        assert hit is not None, f"{panel}: {topic} is not a channel of testbench.recording.channels"
        if not fields:
            continue
        path = ".".join(fields)
        leaves = {leaf.path: leaf.type for leaf in hit[0].leaves()}
        objects = {p.rsplit(".", k)[0] for p in leaves for k in range(1, p.count(".") + 1)}
        assert path in leaves or (not numeric and path in objects), f"{panel}: {topic}.{path}"
        if numeric:
            assert leaves[path] not in ("string", "array"), f"{panel}: {topic}.{path} is not numeric"


#: Every kind of estimator a run may hold: ours, the peers (Fusion too), paper_cf and a user's plugin.
ALL_KINDS = {
    **PEERS,
    "fusion": {"filter": "fusion", "gyro": "raw"},
    "mine": {"filter": "my_pkg:make", "gyro": "raw"},
}


def _run_with_every_kind(truth: str) -> RunResult:
    from testbench.core.samples import TRUTH_SIMULATED

    run = default_run()
    track = run.estimates["cf"]
    for name, spec in ALL_KINDS.items():
        run.estimates[name] = dataclasses.replace(track, name=name, filter=spec["filter"])
    if truth != TRUTH_SIMULATED:
        metadata = {**run.recording.metadata, "source": chn.SOURCE_RECORDING}  # a processed recording
        rec = dataclasses.replace(run.recording, truth=truth, metadata=metadata)
        run = dataclasses.replace(run, recording=rec)
    return run


def _snake(key: str) -> str:
    return re.sub(r"([A-Z])", r"_\1", key).lower()


def _kw(d: dict[str, Any]) -> dict[str, Any]:
    return {_snake(k): tuple(v) if isinstance(v, list) else v for k, v in d.items()}


def sdk_layout(fl: Any, layout: dict[str, Any]) -> Any:
    """``layout`` (the current form) rebuilt with foxglove-sdk's ``foxglove.layouts`` classes: a key
    those classes do not have raises TypeError, so ``to_json()`` equal to ``layout`` means the layout
    has exactly the structure of the current format."""

    def plot(c: dict[str, Any]) -> Any:
        kw = _kw({k: v for k, v in c.items() if k != "paths"})
        return fl.PlotConfig(**kw, paths=[fl.PlotSeries(**_kw(p)) for p in c["paths"]])

    def three_d(c: dict[str, Any]) -> Any:
        kw = _kw(
            {
                k: v
                for k, v in c.items()
                if k not in ("cameraState", "scene", "transforms", "topics", "layers")
            }
        )
        scene = c["scene"]
        return fl.ThreeDeeConfig(
            **kw,
            camera_state=fl.ThreeDeeCameraState(**_kw(c["cameraState"])),
            scene=fl.BaseRendererSceneSettings(
                **_kw({k: v for k, v in scene.items() if k != "transforms"}),
                transforms=fl.BaseRendererTransforms(**_kw(scene["transforms"])),
            ),
            transforms={
                k: fl.BaseRendererLayerSettingsTransform(**_kw(v)) for k, v in c["transforms"].items()
            },
            topics={k: fl.BaseRendererSceneUpdateTopicSettings(**_kw(v)) for k, v in c["topics"].items()},
            layers={k: fl.BaseRendererGridLayerSettings(**_kw(v)) for k, v in c["layers"].items()},
        )

    panels = {
        "Plot": (fl.PlotPanel, plot),
        "ThreeDee": (fl.ThreeDeePanel, three_d),
        "RawMessages": (fl.RawMessagesPanel, lambda c: fl.RawMessagesConfig(**_kw(c))),
    }

    def node(n: dict[str, Any]) -> Any:
        if n["type"] == "split":
            assert set(n) == {"type", "direction", "items"}
            items = [fl.SplitItem(proportion=i["proportion"], content=node(i["content"])) for i in n["items"]]
            return fl.SplitContainer(direction=n["direction"], items=items)
        assert set(n) == {"type", "panelType", "config", "title", "version"} and n["version"] == 1
        cls, config = panels[n["panelType"]]
        return cls(config=config(n["config"]), title=n["title"])

    assert set(layout) == {"version", "variables", "userScripts", "content"} and layout["version"] == 1
    return fl.Layout(
        content=node(layout["content"]), variables=layout["variables"], user_scripts=layout["userScripts"]
    )


@pytest.mark.parametrize("truth", ["simulated", "reference"])
def test_a_runs_own_layout_plots_every_estimator_it_has(tmp_path: Path, truth: str) -> None:
    """``testbench layout``: a run with the peers, Fusion, paper_cf and a user's plugin (simulated, or
    a processed recording with ``/attitude/reference``) gets a layout whose plots name every
    ``/attitude/*`` topic of the file, every series a numeric field of the file; the current form
    has the structure of foxglove-sdk's layout classes, the lichtblick form holds the same panels."""
    from testbench.application.cli import main
    from testbench.recording.layout import plot_paths

    path = tmp_path / "run.mcap"
    table = load_turntable()
    scene = scene_update(table) if truth == "simulated" else None  # a recording has no turntable
    writer.write_run_file(path, _run_with_every_kind(truth), table.frames(), scene)
    topics = [c["topic"] for c in summary.file_summary(path)["channels"]]
    attitude = {t for t in topics if t.startswith("/attitude/")}
    expected = {"/attitude/" + n for n in [*DEFAULT_ESTIMATORS, *ALL_KINDS]}
    expected.add("/attitude/truth" if truth == "simulated" else "/attitude/reference")
    assert attitude == expected

    out, legacy = tmp_path / "layout.json", tmp_path / "lichtblick.json"
    assert main(["layout", str(path), "--out", str(out)]) == 0
    assert main(["layout", str(path), "--out", str(legacy), "--format", "lichtblick"]) == 0
    current, old = json.loads(out.read_text()), json.loads(legacy.read_text())
    plotted = {p.split(".", 1)[0] for p in plot_paths(current)}
    assert plotted >= attitude
    for name in [*DEFAULT_ESTIMATORS, *ALL_KINDS]:
        for angle in ("roll", "pitch", "heading"):
            assert f"/attitude/{name}.{angle}_error_deg" in plot_paths(current)
            assert f"/attitude/{name}.{angle}_deg" in plot_paths(current)
    assert sorted(plot_paths(old)) == sorted(plot_paths(current))
    assert layout_problems(old, path) == []  # every topic, field and frame exists in the file

    fl = pytest.importorskip("foxglove.layouts")
    assert json.loads(sdk_layout(fl, current).to_json()) == current
    assert main(["layout", str(path), "--out", str(out)]) == 2  # exists: --force replaces it
    assert main(["layout", str(path), "--out", str(path), "--force"]) == 2  # never the input
    assert path.stat().st_size > 0
