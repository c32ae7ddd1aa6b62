"""A Foxglove layout for one run: the shipped layout with an error series for every estimator in it.

The shipped layout (``experiments/foxglove-layout.json``) plots our estimators and the peers by
name. A run with other estimators (a user's own, ``testbench/evaluation/plugins.py``) gets its own
layout from ``testbench layout RUN.mcap --out layout.json``: the same panels, and in the roll,
pitch and heading error plots (:data:`PER_ESTIMATOR_PANELS`) one series per ``/attitude/<name>``
channel of the file, in the file's order, colours from :data:`PALETTE` (the shipped ones first).
"""

from __future__ import annotations

import copy
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from testbench.core.paths import experiments_dir
from testbench.recording.channels import ATTITUDE_ESTIMATE

#: Panels that plot one field of every estimator's ``/attitude/<name>`` channel.
PER_ESTIMATOR_PANELS = {
    "Plot!roll_error": "roll_error_deg",
    "Plot!pitch_error": "pitch_error_deg",
    "Plot!heading_error": "heading_error_deg",
}
#: Series colours (Open Color 7 shades), cycled.
PALETTE = ("#e8590c", "#1c7ed6", "#2f9e44", "#ae3ec9", "#f08c00", "#0ca678", "#e03131", "#4263eb",
           "#868e96", "#d6336c", "#74b816", "#1098ad")  # fmt: skip


def shipped_layout() -> dict[str, Any]:
    """The shipped Foxglove layout (``experiments/foxglove-layout.json``)."""
    return json.loads((experiments_dir() / "foxglove-layout.json").read_text(encoding="utf-8"))


def estimators_in(summary: dict[str, Any]) -> list[str]:
    """The estimator names of a file (its ``AttitudeEstimate`` channels), from :func:`file_summary`."""
    prefix = "/attitude/"
    return [
        c["topic"][len(prefix) :]
        for c in summary["channels"]
        if c["schema"] == ATTITUDE_ESTIMATE and c["topic"].startswith(prefix)
    ]


def layout_for(estimators: Sequence[str], base: dict[str, Any] | None = None) -> dict[str, Any]:
    """``base`` (default the shipped layout) with the error plots' series set to ``estimators``."""
    out = copy.deepcopy(shipped_layout() if base is None else base)
    for panel, field in PER_ESTIMATOR_PANELS.items():
        cfg = out["configById"].get(panel)
        if cfg is None:
            continue
        template = (
            dict(cfg["paths"][0]) if cfg.get("paths") else {"enabled": True, "timestampMethod": "receiveTime"}
        )
        cfg["paths"] = [
            {
                **template,
                "value": f"/attitude/{name}.{field}",
                "label": name,
                "color": PALETTE[i % len(PALETTE)],
            }
            for i, name in enumerate(estimators)
        ]
    return out


def write_layout(mcap: Path, out: Path) -> list[str]:
    """Write the layout of run file ``mcap`` to ``out`` (atomically); return its estimators."""
    from testbench.core.outputs import atomic_write
    from testbench.recording.summary import file_summary

    names = estimators_in(file_summary(mcap))
    atomic_write(out, (json.dumps(layout_for(names), indent=2) + "\n").encode("utf-8"))
    return names
