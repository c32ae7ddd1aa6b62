"""The independent MCAP check shared by the tests: Node, @mcap/core and the official Foxglove schemas.

Missing Node or ``tests/js/node_modules`` skips the check locally and fails it under ``CI=true``.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest

JS_DIR = Path(__file__).resolve().parent / "js"


def skip_or_fail(reason: str) -> None:
    """Skip with ``reason``; under ``CI=true`` fail instead (CI must run every check)."""
    if os.environ.get("CI", "").lower() in ("true", "1", "yes"):
        pytest.fail(f"CI requires this check: {reason}")
    pytest.skip(reason)


def node_or_skip() -> str:
    node = shutil.which("node")
    reason = None
    if node is None:
        reason = "node is not installed"
    elif not (JS_DIR / "node_modules" / "@mcap" / "core").is_dir():
        reason = f"{JS_DIR}/node_modules is missing: run `npm ci --prefix tests/js`"
    if reason is not None:
        skip_or_fail(reason)
    assert node is not None
    return node


def run_verifier(path: Path) -> tuple[int, dict[str, Any]]:
    node = node_or_skip()
    proc = subprocess.run(
        [node, str(JS_DIR / "verify_mcap.mjs"), str(path)], capture_output=True, text=True, timeout=60
    )
    try:
        report = json.loads(proc.stdout)
    except json.JSONDecodeError:
        pytest.fail(
            f"verifier printed no JSON (rc {proc.returncode}): {proc.stdout[-500:]} {proc.stderr[-1500:]}"
        )
    return proc.returncode, report
