"""The integration table of docs/readings.md (measured by hand with the command it shows) is checked
against fresh runs: every number to half a unit of its last printed digit. Slow: four runs."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest

import testbench
from testbench.application.config import config_from_table, read_toml
from testbench.core.paths import experiments_dir

pytestmark = pytest.mark.slow
DOC = Path(__file__).resolve().parents[1] / "docs" / "readings.md"
RULES = ("end_rate", "trapezoid", "midpoint")
FILTERS = ("cf", "acf", "gyro_only")


def _table() -> dict[str, list[list[str]]]:
    text = DOC.read_text(encoding="utf-8")
    section = text[text.index("| run, class | `cf` end_rate") :]
    rows = {}
    for line in section.splitlines()[2:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        rows[cells[0]] = [c.split(" / ") for c in cells[1:]]
    return rows


def _config(experiment: str, preset: str):
    table = read_toml(experiments_dir() / f"{experiment}.toml")
    table["imu"]["preset"] = preset
    est = table["estimators"]
    for name in FILTERS:
        for rule in RULES[1:]:
            est[f"{name}_{rule}"] = {**copy.deepcopy(est[name]), "integration": rule}
    return config_from_table(table, base_dir=experiments_dir())


def _close(printed: str, value: float) -> bool:
    decimals = len(printed.split(".")[1]) if "." in printed else 0
    return abs(float(printed) - value) <= 0.5 * 10.0**-decimals + 1e-12


@pytest.mark.parametrize(
    ("experiment", "preset", "rows"),
    [
        (
            "motion_steps",
            "ideal",
            {"motion_steps, `ideal`, high": "high", "motion_steps, `ideal`, all scored": None},
        ),
        ("motion_steps", "paper-3dm-e10a", {"motion_steps, `paper-3dm-e10a`, high": "high"}),
        ("swing", "ideal", {"swing, `ideal`, all (low class)": None}),
        ("swing", "paper-3dm-e10a", {"swing, `paper-3dm-e10a`, all (low class)": None}),
    ],
)
def test_the_integration_table_is_that_of_fresh_runs(experiment, preset, rows) -> None:
    table = _table()
    out = testbench.run(_config(experiment, preset))
    att = out.metrics[experiment]["attitude"]
    for label, cls in rows.items():
        for cells, name in zip(table[label], FILTERS, strict=True):
            for printed, rule in zip(cells, RULES, strict=True):
                est = name if rule == "end_rate" else f"{name}_{rule}"
                key = "tilt_rmse_deg" + (f".{cls}" if cls else "")
                value = att[est]["scores"][key]
                assert _close(printed, value), (label, est, printed, value)
