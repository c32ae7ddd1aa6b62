"""The journal of an unfinished sweep (``sweep.journal.jsonl``): one checksummed line per finished run.

A sweep appends every finished run to its journal as it arrives and a resumed sweep skips the runs
the journal holds (:func:`testbench.application.sweep.run_sweep`). The journal is state the tool
reads back, so it is not trusted blindly: every line carries the SHA-256 of its key and row, and a
line that fails it is dropped and its run recomputed (:func:`read_journal`).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from testbench.application.sweep_table import Cell


def _digest(key: str, row: dict[str, Cell]) -> str:
    """SHA-256 of a journal entry's canonical JSON (key and row)."""
    body = json.dumps({"key": key, "row": row}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(body.encode("utf-8")).hexdigest()


def journal_line(key: str, row: dict[str, Cell]) -> str:
    """One journal line: the run's key, its row and the row's checksum (:func:`read_journal`)."""
    return json.dumps({"key": key, "row": row, "sha256": _digest(key, row)}) + "\n"


def read_journal(path: Path, warn: Callable[[str], None] | None = None) -> dict[str, dict[str, Cell]]:
    """Rows of an unfinished sweep (``sweep.journal.jsonl``) by :func:`task_key`, each checked.

    Every line carries the SHA-256 of its key and row (:func:`journal_line`). A line that is not
    such an entry or whose checksum does not match -- a line torn by a kill or a full disk, a row
    edited by hand, random bytes, a journal of an older format -- is not trusted: its run is
    recomputed (the sweep is deterministic, so recomputing is always right), and ``warn`` is told
    how many lines were dropped. Nothing from a rejected line reaches ``sweep.csv``.
    """
    done: dict[str, dict[str, Cell]] = {}
    if not path.is_file():
        return done
    rejected = 0
    for raw in path.read_bytes().split(b"\n"):
        if not raw.strip():
            continue
        try:
            entry = json.loads(raw.decode("utf-8"))
            key, row = entry["key"], entry["row"]
            ok = isinstance(key, str) and isinstance(row, dict) and entry["sha256"] == _digest(key, row)
        except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, RecursionError):
            ok = False
        if ok:
            done[key] = row
        else:
            rejected += 1
    if rejected and warn is not None:
        warn(
            f"warning: {path}: {rejected} line(s) failed their checksum (torn by an interrupted write, "
            "edited or damaged); those runs are recomputed"
        )
    return done


__all__ = ["journal_line", "read_journal"]
