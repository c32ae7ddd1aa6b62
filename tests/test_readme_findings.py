"""The README's findings and docs/readings.md's numbers come from fresh runs' metrics.json: none goes stale.

``make readme`` rewrites the blocks (testbench/evaluation/findings.py); these tests regenerate them
from a fresh ``make reproduce``-equivalent run (quick tier) and a fresh ``make experiments`` run
(slow tier) and fail when the README's block differs. The blocks print 2-3 significant figures, so
a different x86-64 machine gives the same text unless a value sits on a rounding boundary.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from testbench.application.cli import main
from testbench.evaluation.findings import readme_block, render_block

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
READINGS = ROOT / "docs" / "readings.md"


def _fresh(tmp_path: Path, config: str) -> dict:
    out = tmp_path / "run"
    assert main(["run", str(ROOT / "experiments" / config), "--out", str(out)]) == 0
    return json.loads((out / "metrics.json").read_text(encoding="utf-8"))


def test_the_paper_findings_are_those_of_a_fresh_reproduction(tmp_path) -> None:
    doc = _fresh(tmp_path, "paper.toml")
    assert render_block("paper", doc) == readme_block(README.read_text(encoding="utf-8"), "paper"), (
        "README's findings differ from a fresh run: `make readme` regenerates them"
    )
    assert render_block("readings", doc) == readme_block(READINGS.read_text(encoding="utf-8"), "readings"), (
        "docs/readings.md's table differs from a fresh run: `make readme` regenerates it"
    )


@pytest.mark.slow
def test_the_motion_table_is_that_of_a_fresh_motion_class_run(tmp_path) -> None:
    doc = _fresh(tmp_path, "motion_classes.toml")
    assert render_block("motion", doc) == readme_block(README.read_text(encoding="utf-8"), "motion"), (
        "README's motion table differs from a fresh run: `make readme` regenerates it"
    )


def test_the_tuned_leaderboard_is_the_committed_one() -> None:
    """The README's tuned table is rendered from docs/tuned/leaderboard.json (make tuned writes both;
    recomputing it is minutes of optimisation whose path depends on the machine's last bits, so the
    committed result is checked for being the one shown, and tests/test_tune.py checks the tuner)."""
    doc = json.loads((ROOT / "docs" / "tuned" / "leaderboard.json").read_text(encoding="utf-8"))
    assert render_block("tuned", doc) == readme_block(README.read_text(encoding="utf-8"), "tuned")
    md = (ROOT / "docs" / "tuned" / "leaderboard.md").read_text(encoding="utf-8")
    assert all(line in md for line in render_block("tuned", doc).splitlines()[1:-1])


def test_a_changed_number_is_caught(tmp_path) -> None:
    """The comparison is not vacuous: a verdict or ratio moved in metrics.json changes the block."""
    doc = {
        "readings_study": {
            p: {
                "default": {
                    **{f"rls<raw|static|truth|{a}": {"mean": 0.5} for a in "xyz"},
                    **{f"rls.constant_rate|static|truth|{a}": {"mean": 0.77} for a in "xyz"},
                    **{f"rwrls<rls|static|truth|{a}": {"verdict": "fails"} for a in "xyz"},
                    "rwrls<rls|swing|truth|y": {"verdict": "holds"},
                    **{
                        f"acf_raw<cf|{e}|truth|{k}": {"verdict": "tie"}
                        for e in ("static", "swing")
                        for k in ("roll", "pitch")
                    },
                    **{f"acf.alpha_p99_g|{e}|none|-": {"mean": 0.004} for e in ("static", "swing")},
                    **{f"acf.kp_min_over_max|{e}|none|-": {"values": [0.98]} for e in ("static", "swing")},
                }
            }
            for p in ("paper-3dm-e10a", "paper-3dm-e10a-white")
        },
        "bandwidth_sensitivity": {
            b: {"zero_rate": {"mean": z}, "constant_rate": {"mean": c}}
            for b, z, c in (("3", 0.79, 0.96), ("5", 0.5, 0.77))
        },
    }
    a = render_block("paper", doc)
    doc["readings_study"]["paper-3dm-e10a"]["default"]["rwrls<rls|swing|truth|y"]["verdict"] = "fails"
    b = render_block("paper", doc)
    assert "holds on y (the RLS's longer lag" in a and "fails on y." in b
