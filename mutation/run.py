"""The standing mutation check (issue 28): cosmic-ray over the modules of ``mutation/modules.toml``.

Per module: ``cosmic-ray init`` (every mutant of the module), this script's filter (mutants inside
the configured functions and operators only, then at most ``max_mutants`` of them, every k-th in
source order), a baseline run of the module's tests on the unmutated source (it must pass, and
sets the per-mutant timeout), ``cosmic-ray exec`` (one mutant at a time, written into the source
file, the tests run with ``-x`` in a fresh process), then the report: the surviving mutants (file,
line, function, the changed line) and a score per module, ``killed / (killed + survived)`` with
the survivors judged equivalent left out. A timeout counts as killed (cosmic-ray's rule).

Usage: ``python mutation/run.py [--python PATH] [--module NAME ...] [--max-mutants N] [--list]``
(run with a Python that has cosmic-ray; ``--python``: the one with the project and its tests);
``make mutate`` runs it (``MUTATE_ARGS`` passes arguments). Sessions and ``report.md`` / ``report.json`` go to
``runs/mutation/``. The source file is restored after each mutant by cosmic-ray and, whatever
happens, by this script (its original bytes are kept); a module with uncommitted changes is run
as it is on disk.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shlex
import shutil
import subprocess
import sys
import time
import tomllib
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "mutation" / "modules.toml"
OUT = ROOT / "runs" / "mutation"
BIN = Path(sys.executable).parent  # cosmic-ray's own environment (make mutate: .venv-mutate)
#: The Python the tests run with (``--python``; make mutate: the project's .venv).
TEST_PYTHON = [sys.executable]


@dataclass(frozen=True)
class Module:
    """One module's entry of ``modules.toml``."""

    name: str
    path: str
    functions: tuple[str, ...]
    tests: tuple[str, ...]
    jit: bool
    numbers: bool
    max_mutants: int
    equivalent: tuple[dict[str, str], ...] = ()


@dataclass
class Outcome:
    """The results of one module's session."""

    module: Module
    generated: int = 0  # mutants in the configured functions and operators
    run: int = 0
    killed: int = 0
    timeouts: int = 0
    survived: list[dict[str, Any]] = field(default_factory=list)
    equivalent: list[dict[str, Any]] = field(default_factory=list)
    errors: int = 0  # cosmic-ray could not apply or run the mutant
    baseline_s: float = 0.0
    seconds: float = 0.0

    @property
    def score(self) -> float:
        n = self.killed + len(self.survived)
        return self.killed / n if n else math.nan


def load_modules(path: Path = CONFIG) -> tuple[list[re.Pattern[str]], re.Pattern[str], dict[str, Module]]:
    """The operator patterns, the number operator and the modules of the configuration."""
    with path.open("rb") as fh:
        cfg = tomllib.load(fh)
    operators = [re.compile(p) for p in cfg["operators"]]
    number = re.compile(cfg["number_operator"])
    modules = {}
    for name, m in cfg["module"].items():
        modules[name] = Module(
            name=name,
            path=m["path"],
            functions=tuple(m["functions"]),
            tests=tuple(m["tests"]),
            jit=bool(m["jit"]),
            numbers=bool(m["numbers"]),
            max_mutants=int(m["max_mutants"]),
            equivalent=tuple(m.get("equivalent", ())),
        )
    return operators, number, modules


def pytest_command(module: Module) -> list[str]:
    """The module's test command: quick tier, stop at the first failure, no cache writes."""
    return [
        TEST_PYTHON[0], "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "-o", "addopts=",
        "-m", "not slow", *module.tests,
    ]  # fmt: skip


def environment(module: Module, session: Path) -> dict[str, str]:
    """The environment of the module's test runs (see modules.toml on numba)."""
    env = dict(os.environ)
    env["MPLBACKEND"] = "Agg"
    env.pop("NUMBA_DISABLE_JIT", None)
    if module.jit:
        env["NUMBA_CACHE_DIR"] = str(session / "numba-cache")
    else:
        env["NUMBA_DISABLE_JIT"] = "1"
    return env


def select(work: Iterable[Any], module: Module, operators: list[re.Pattern[str]], number: re.Pattern[str]):
    """(kept job ids, skipped job ids, how many matched before the budget) of a fresh session."""
    ops = [*operators, number] if module.numbers else operators
    matched, skipped = [], []
    for item in work:
        (m,) = item.mutations
        ok = m.definition_name in module.functions and any(p.fullmatch(m.operator_name) for p in ops)
        (matched if ok else skipped).append((tuple(m.start_pos), m.operator_name, m.occurrence, item.job_id))
    matched.sort()
    step = max(1, math.ceil(len(matched) / module.max_mutants)) if module.max_mutants > 0 else 1
    kept = [j for i, (*_, j) in enumerate(matched) if i % step == 0]
    skipped += [x for i, x in enumerate(matched) if i % step != 0]
    return kept, [s[-1] for s in skipped], len(matched)


def changed_line(diff: str) -> tuple[int | None, str, str]:
    """(line number, old text, new text) of a one-line mutant's unified diff."""
    line, old, new = None, "", ""
    for text in diff.splitlines():
        hunk = re.match(r"@@ -(\d+)", text)
        if hunk:
            start, offset = int(hunk.group(1)), 0
        elif text.startswith("-") and not text.startswith("---"):
            old = text[1:].strip()
            line = start + offset
        elif text.startswith("+") and not text.startswith("+++"):
            new = text[1:].strip()
        elif text.startswith(" "):
            offset += 1
    return line, old, new


def equivalence(module: Module, function: str, was: str, now: str, after: str) -> str | None:
    """The reason a survivor is judged equivalent, if ``modules.toml`` lists it: its function, the
    changed line before and after (stripped) and, where the line is not unique, the line after it."""
    for e in module.equivalent:
        if (e["function"], e["was"], e["now"]) == (function, was, now) and e.get("next", after) == after:
            return e["reason"]
    return None


def run_module(module: Module, operators, number) -> Outcome:
    """One module's cosmic-ray session and its results."""
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import WorkerOutcome, WorkResult

    session = OUT / module.name
    shutil.rmtree(session, ignore_errors=True)
    session.mkdir(parents=True)
    env = environment(module, session)
    outcome = Outcome(module)
    source = ROOT / module.path
    original = source.read_bytes()
    source_lines = original.decode().splitlines()
    try:
        t0 = time.perf_counter()
        base = subprocess.run(pytest_command(module), cwd=ROOT, env=env, capture_output=True, text=True)
        outcome.baseline_s = time.perf_counter() - t0
        if base.returncode != 0:
            sys.stdout.write(base.stdout[-3000:])
            raise SystemExit(f"mutation: {module.name}: the tests fail on the unmutated source")
        timeout = 3.0 * outcome.baseline_s + 30.0
        config = session / "cosmic-ray.toml"
        config.write_text(
            "[cosmic-ray]\n"
            f"module-path = {json.dumps(module.path)}\n"
            f"timeout = {timeout:.1f}\n"
            "excluded-modules = []\n"
            f"test-command = {json.dumps(shlex.join(pytest_command(module)))}\n"
            '[cosmic-ray.distributor]\nname = "local"\n'
        )
        db_path = session / "session.sqlite"
        cr = str(BIN / "cosmic-ray")
        subprocess.run([cr, "init", str(config), str(db_path)], cwd=ROOT, env=env, check=True)
        with use_db(str(db_path), WorkDB.Mode.open) as db:
            kept, skipped, outcome.generated = select(db.pending_work_items, module, operators, number)
            if skipped:
                db.set_multiple_results(
                    skipped, WorkResult(worker_outcome=WorkerOutcome.SKIPPED, output="filtered")
                )
        print(f"mutation: {module.name}: {len(kept)} of {outcome.generated} mutants, "
              f"baseline {outcome.baseline_s:.1f} s", flush=True)  # fmt: skip
        t0 = time.perf_counter()
        subprocess.run([cr, "exec", str(config), str(db_path)], cwd=ROOT, env=env, check=True)
        outcome.seconds = time.perf_counter() - t0
        with use_db(str(db_path), WorkDB.Mode.open) as db:
            for item, result in db.completed_work_items:
                if result.worker_outcome == WorkerOutcome.SKIPPED:
                    continue
                outcome.run += 1
                if result.worker_outcome != WorkerOutcome.NORMAL:
                    outcome.errors += 1
                    continue
                (m,) = item.mutations
                line, old, new = changed_line(result.diff or "")
                entry = {"line": line, "function": m.definition_name, "operator": m.operator_name,
                         "was": old, "now": new}  # fmt: skip
                if result.is_killed:
                    outcome.killed += 1
                    outcome.timeouts += result.output == "timeout"
                    continue
                after = source_lines[line].strip() if line is not None and line < len(source_lines) else ""
                reason = equivalence(module, m.definition_name, old, new, after)
                if reason is None:
                    outcome.survived.append(entry)
                else:
                    outcome.equivalent.append({**entry, "reason": reason})
    finally:
        if source.read_bytes() != original:
            source.write_bytes(original)
    outcome.survived.sort(key=lambda e: (e["line"] or 0, e["operator"]))
    return outcome


def report(outcomes: list[Outcome]) -> str:
    """The Markdown report: score table, then every survivor."""
    lines = [
        "# Mutation check", "",
        "| module | file | mutants run (of) | killed | timeouts | survived | equivalent | errors | score "
        "| time |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]  # fmt: skip
    for o in outcomes:
        m = o.module
        lines.append(
            f"| {m.name} | `{m.path}` | {o.run} ({o.generated}) | {o.killed} | {o.timeouts} | "
            f"{len(o.survived)} | {len(o.equivalent)} | {o.errors} | {o.score:.1%} | {o.seconds:.0f} s |"
        )
    for o in outcomes:
        if o.survived or o.equivalent:
            lines += ["", f"## {o.module.name}: survivors", ""]
            for e in o.survived:
                lines.append(f"- `{o.module.path}:{e['line']}` ({e['function']}, {e['operator']}): "
                             f"`{e['was']}` -> `{e['now']}`")  # fmt: skip
            for e in o.equivalent:
                lines.append(f"- equivalent `{o.module.path}:{e['line']}` ({e['function']}): "
                             f"`{e['was']}` -> `{e['now']}` -- {e['reason']}")  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--module", action="append", help="only this module of modules.toml (repeatable)")
    parser.add_argument(
        "--max-mutants",
        type=int,
        help="this budget per module instead of the configured one (0: every mutant)",
    )
    parser.add_argument("--list", action="store_true", help="list the modules and exit")
    parser.add_argument("--python", help="the Python that runs the tests (default: this one)")
    args = parser.parse_args(argv)
    operators, number, modules = load_modules()
    if args.python:
        TEST_PYTHON[0] = str(Path(args.python).absolute())
    if args.list:
        for m in modules.values():
            print(f"{m.name}: {m.path} ({', '.join(m.functions)}); tests {' '.join(m.tests)}")
        return 0
    names = args.module or list(modules)
    unknown = [n for n in names if n not in modules]
    if unknown:
        print(f"mutation: unknown module {unknown[0]!r} (one of {', '.join(modules)})", file=sys.stderr)
        return 2
    if args.max_mutants is not None:
        modules = {n: replace(m, max_mutants=args.max_mutants) for n, m in modules.items()}
    outcomes = [run_module(modules[n], operators, number) for n in names]
    text = report(outcomes)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "report.md").write_text(text)
    (OUT / "report.json").write_text(json.dumps([
        {"module": o.module.name, "path": o.module.path, "generated": o.generated, "run": o.run,
         "killed": o.killed, "timeouts": o.timeouts, "survived": o.survived, "equivalent": o.equivalent,
         "errors": o.errors, "score": None if math.isnan(o.score) else o.score, "seconds": o.seconds}
        for o in outcomes
    ], indent=2))  # fmt: skip
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
