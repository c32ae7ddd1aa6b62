"""Hostile corpus of the output-target rule (issue 25, class 1): one rule for every ``--out``.

The command list is derived from the CLI's own argparse subparsers, so a new command with an
``--out`` is covered by default (it fails here until it is given an argument list in
:data:`COMMAND_ARGS`). Every case asserts exit 2, one stderr line naming the problem, nothing
changed outside ``--out`` (the harness of :mod:`tests.test_hostile_cli`) and no lock file left.
"""

from __future__ import annotations

import argparse
import os
import signal
from collections.abc import Callable
from pathlib import Path

import pytest

from testbench.application.cli import INPUT_ARGUMENTS, build_parser, main
from testbench.core.outputs import LOCK_SUFFIX, claim_output
from tests.test_hostile_cli import TINY, World, run_case


@pytest.fixture
def world(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> World:
    w = World(tmp_path)
    monkeypatch.chdir(w.cwd)
    return w


def _csv(w: World) -> Path:
    p = w.cfg / "rec.csv"
    rows = [f"{i * 0.01:.2f},0.01,0.0,0.0,0.0,0.0,9.81" for i in range(300)]
    p.write_text("t,gx,gy,gz,ax,ay,az\n" + "\n".join(rows) + "\n")
    return p


#: Per command: the arguments before ``--out`` (built in the scratch world) -- every input a file.
COMMAND_ARGS: dict[str, Callable[[World], list[str | Path]]] = {
    "simulate": lambda w: [w.config()],
    "run": lambda w: [w.config()],
    "report": lambda w: [_csv(w)],  # refused before anything is read: any existing file serves
    "rerun": lambda w: [_csv(w)],
    "allan": lambda w: [_csv(w)],
    "process": lambda w: [_csv(w)],
    "kalibr": lambda w: ["paper-3dm-e10a"],
    "layout": lambda w: [_csv(w)],
    "sweep": lambda w: [w.config(), "--seeds", "1"],
    "map": lambda w: ["--config", w.config(), "--duration", "2"],
    "tune": lambda w: [w.config(), "--estimator", "cf", "--param", "kp=0.1:10:log", "--duration", "2"],
    "magcal": lambda w: [_csv(w)],
}


def _subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def _has_out(p: argparse.ArgumentParser) -> bool:
    return any("--out" in a.option_strings for a in p._actions)


def _inputs_of(p: argparse.ArgumentParser) -> bool:
    return any(a.dest in ("config", "file", "input") for a in p._actions)


WITH_OUT = sorted(n for n, p in _subcommands().items() if _has_out(p))
WITH_INPUT = [n for n in WITH_OUT if _inputs_of(_subcommands()[n])]


def test_every_command_with_an_out_is_in_the_corpus():
    assert WITH_OUT, "no subcommand has --out?"
    missing = set(WITH_OUT) - set(COMMAND_ARGS)
    assert not missing, f"add an argument list for {sorted(missing)} to COMMAND_ARGS"
    for name in WITH_INPUT:  # every input-naming argument is one the guard notes
        dests = {a.dest for a in _subcommands()[name]._actions if not a.option_strings}
        assert dests <= set(INPUT_ARGUMENTS), (name, dests)


def _no_locks(w: World) -> None:
    assert not [p for p in w.root.rglob("*") if p.name.endswith(LOCK_SUFFIX)]


@pytest.mark.parametrize("force", [False, True])
@pytest.mark.parametrize("kind", ["to a directory", "to a file", "dangling"])
@pytest.mark.parametrize("command", WITH_OUT)
def test_symlinked_out_refused(world, capsys, command, kind, force):
    link = world.root / "link"
    target = {"to a directory": world.sentinel, "to a file": world.sentinel / "report.md"}.get(
        kind, world.sentinel / "made-through-link"
    )
    link.symlink_to(target)
    argv = [command, *COMMAND_ARGS[command](world), "--out", link] + (["--force"] if force else [])
    run_case(world, capsys, argv, None, 2, "symbolic link")
    assert not (world.sentinel / "made-through-link").exists()
    _no_locks(world)


@pytest.mark.parametrize("link", ["symlink", "hard link", "same"])
@pytest.mark.parametrize("command", WITH_INPUT)
def test_out_equal_to_an_input_refused(world, capsys, command, link):
    args = COMMAND_ARGS[command](world)
    given = next(Path(a) for a in args if isinstance(a, Path))
    out = {"same": given, "symlink": world.cwd / "alias", "hard link": world.cwd / "hard"}[link]
    if link == "symlink":
        out.symlink_to(given)
    elif link == "hard link":
        os.link(given, out)
    argv = [command, *args, "--out", out, "--force"]
    run_case(world, capsys, argv, None, 2, "symbolic link" if link == "symlink" else "input")
    _no_locks(world)


@pytest.mark.parametrize("command", WITH_OUT)
def test_a_held_out_is_refused(world, capsys, command):
    out = world.root / "held"
    with claim_output(out):
        argv = [command, *COMMAND_ARGS[command](world), "--out", out]
        run_case(world, capsys, argv, out, 2, "another testbench command")
    _no_locks(world)
    assert not out.exists()


def test_stale_lock_file_is_taken_over(world, capsys):
    out = world.root / "o.mcap"
    (world.root / f".o.mcap{LOCK_SUFFIX}").write_text("999999999\n")  # a killed holder's file
    assert main(["simulate", str(world.config()), "--out", str(out), "--duration", "0.5"]) == 0
    assert out.is_file()
    _no_locks(world)


def test_process_output_would_replace_its_input(world, capsys):
    """``process in.mcap --out . --force``: the processed file is named like the input."""
    d = world.root / "d"
    d.mkdir()
    mcap = d / "tiny.mcap"
    assert main(["simulate", str(world.config()), "--out", str(mcap), "--duration", "0.5"]) == 0
    capsys.readouterr()
    before = mcap.read_bytes()
    run_case(world, capsys, ["process", mcap, "--out", d, "--force", "--warmup", "0.1"], None, 2, "input")
    assert mcap.read_bytes() == before


def test_run_replacing_a_figures_tree_holding_its_input(world, capsys):
    d = world.root / "d"
    (d / "figures").mkdir(parents=True)
    cfg = d / "figures" / "tiny.toml"
    cfg.write_text(TINY)
    run_case(world, capsys, ["run", cfg, "--out", d, "--force"], None, 2, "contains the input")


def test_out_inside_an_input_directory(world, capsys):
    bag = world.root / "bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    run_case(world, capsys, ["process", bag, "--out", bag / "out"], None, 2, "inside the input")


# --------------------------------------------------------------------------------------------------
# Signals at start-up and just after the work (issue 25, class 7): one line, exit 130 / 143


def _signal_in(monkeypatch, name: str, sig: int, after: bool = False) -> None:
    import testbench.application.cli as cli

    real = getattr(cli, name)

    def wrapped(*a, **k):
        if not after:
            os.kill(os.getpid(), sig)
        out = real(*a, **k)
        if after:
            os.kill(os.getpid(), sig)
        return out

    monkeypatch.setattr(cli, name, wrapped)


SIGNALS = [(signal.SIGINT, 130), (signal.SIGTERM, 143)]


@pytest.mark.parametrize("sig, code", SIGNALS, ids=["SIGINT", "SIGTERM"])
def test_signal_while_starting_up(world, capsys, monkeypatch, sig, code):
    """A signal while the parser's modules are imported (``build_parser``): one line, no traceback."""
    _signal_in(monkeypatch, "build_parser", sig)
    out = world.root / "o.mcap"
    err = run_case(world, capsys, ["simulate", world.config(), "--out", out], None, code, "interrupted by")
    assert signal.Signals(sig).name in err
    assert not out.exists()


@pytest.mark.parametrize("sig, code", SIGNALS, ids=["SIGINT", "SIGTERM"])
def test_signal_just_after_the_work(world, capsys, monkeypatch, sig, code):
    """A signal after the command's work: its outputs stand, the exit code and one line say it."""
    _signal_in(monkeypatch, "_dispatch", sig, after=True)
    out = world.root / "o.mcap"
    argv = ["simulate", world.config(), "--out", out, "--duration", "0.5"]
    run_case(world, capsys, argv, out, code, "interrupted by")
    assert out.is_file()
    _no_locks(world)


# --------------------------------------------------------------------------------------------------
# Messages (issue 25, class 9)


def test_live_host_that_cannot_be_bound_gets_no_remote_warning(world, capsys):
    """The "serves the run to other machines" warning is for a host the server did bind."""
    out = world.root / "o.mcap"
    argv = ["simulate", world.config(), "--out", out, "--live", "--live-host", "nosuchhost.invalid"]
    err = run_case(world, capsys, [*argv, "--live-port", "0"], None, 2, "--live")
    assert "other machines" not in err


def test_a_sweep_workers_warnings_are_one_line_each(tmp_path):
    """A worker's RuntimeWarning: one ``testbench: warning:`` line per message, not Python's two."""
    import subprocess
    import sys

    code = (
        "import warnings\n"
        "from testbench.application.sweep_executors import _one_line_warnings\n"
        "_one_line_warnings()\n"
        "for _ in range(3):\n"
        "    warnings.warn('overflow encountered\\n in multiply', RuntimeWarning)\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=tmp_path
    )
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 0 and len(lines) == 1, proc.stderr
    assert lines[0].startswith("testbench: warning: sweep worker ")
    assert lines[0].endswith("RuntimeWarning: overflow encountered in multiply")


@pytest.mark.parametrize("sig, code", SIGNALS, ids=["SIGINT", "SIGTERM"])
def test_signal_inside_an_extension_import(world, capsys, monkeypatch, sig, code):
    """A signal while a C extension initialises (mujoco) surfaces as ``ImportError: initialization
    failed`` chained from the signal's exception: still one line and 130 / 143, not a failure log."""
    from testbench.core.interrupts import Interrupted

    def report_from_file(*a, **k):
        try:
            raise Interrupted(sig) if sig == signal.SIGTERM else KeyboardInterrupt
        except BaseException as exc:
            raise ImportError("initialization failed") from exc

    monkeypatch.setattr("testbench.application.runner.report_from_file", report_from_file)
    src = world.cfg / "x.mcap"
    src.write_bytes(b"\x89MCAP0\r\ntestbench.run")  # taken for a testbench file: report runs
    run_case(world, capsys, ["report", src, "--out", world.root / "rp"], None, code, "interrupted by")


@pytest.mark.parametrize("sig, code", SIGNALS, ids=["SIGINT", "SIGTERM"])
def test_signal_while_the_command_line_is_imported(tmp_path, sig, code):
    """The console script's first line on: a signal while ``testbench.application.cli`` is being
    imported (sent from inside that import, so no timing) is one line and 130 / 143."""
    import subprocess
    import sys

    code_text = (
        "import builtins, os, sys\n"
        "real = builtins.__import__\n"
        "def hook(name, *a, **k):\n"
        "    if name == 'testbench.application' or name.startswith('testbench.application.'):\n"
        "        builtins.__import__ = real\n"
        f"        os.kill(os.getpid(), {int(sig)})\n"
        "    return real(name, *a, **k)\n"
        "builtins.__import__ = hook\n"
        "from testbench.__main__ import console_main\n"
        "sys.exit(console_main())\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code_text], capture_output=True, text=True, timeout=60, cwd=tmp_path
    )
    assert proc.returncode == code, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert lines == [f"testbench: interrupted by {signal.Signals(sig).name} while starting"], proc.stderr


def test_a_users_program_is_an_input(world, capsys):
    """``filter = "program"``: the program an estimator runs is an input like the config."""
    prog = world.cfg / "myfilter"
    prog.write_text("#!/bin/sh\nexit 0\n")
    prog.chmod(0o755)
    text = TINY.replace(
        "[scoring]", '[estimators.mine]\nfilter = "program"\ncommand = ["./myfilter"]\n\n[scoring]'
    )
    cfg = world.config(text)
    before = prog.read_bytes()
    run_case(world, capsys, ["simulate", cfg, "--out", prog, "--force"], None, 2, "input")
    assert prog.read_bytes() == before


def test_one_target_under_two_spellings_is_one_lock(world, capsys):
    """``held``, ``./x/../held/`` and a path through a linked parent are one target, one lock."""
    linked = world.root / "alias-of-root"
    linked.symlink_to(world.root)
    with claim_output(world.root / "held"):
        for spelling in ("../held/", str(linked / "held")):
            argv = ["run", world.config(), "--out", spelling]
            run_case(world, capsys, argv, None, 2, "another testbench command")
    _no_locks(world)


def test_a_failed_command_leaves_no_empty_directory_it_made(tmp_path):
    """claim_output removes the target and the missing parents it would create when the command fails
    and they are still empty; a directory that existed, one with content, or a success is kept."""
    made = tmp_path / "new" / "deeper" / "out"
    with pytest.raises(RuntimeError), claim_output(made):
        made.mkdir(parents=True)
        raise RuntimeError("half-way")
    assert not (tmp_path / "new").exists()
    kept = tmp_path / "kept"
    kept.mkdir()
    with pytest.raises(RuntimeError), claim_output(kept):
        raise RuntimeError("half-way")
    assert kept.is_dir()
    partial = tmp_path / "partial"
    with pytest.raises(KeyboardInterrupt), claim_output(partial):
        partial.mkdir()
        (partial / "complete.mcap").write_bytes(b"x")
        raise KeyboardInterrupt
    assert (partial / "complete.mcap").is_file()
    ok = tmp_path / "ok"
    with claim_output(ok):
        ok.mkdir()
    assert ok.is_dir()


def test_process_of_a_csv_changed_between_passes_leaves_nothing(tmp_path, monkeypatch, capsys):
    """A CSV rewritten while ``process`` streams it: exit 2, one line, and no output directory."""
    from testbench.recording import ingest_csv_stream

    csv = tmp_path / "c.csv"
    rows = ["time,gx,gy,gz,ax,ay,az"] + [f"{k / 100:.2f},0,0,0,0,0,9.81" for k in range(400)]
    csv.write_text("\n".join(rows) + "\n", encoding="utf-8")
    real = ingest_csv_stream.CsvStream.chunks

    def rewritten(self, size):
        with csv.open("a", encoding="utf-8") as fh:
            fh.write("4.00,0,0,0,0,0,9.81\n")
        return real(self, size)

    monkeypatch.setattr(ingest_csv_stream.CsvStream, "chunks", rewritten)
    out = tmp_path / "made" / "out"
    assert main(["process", str(csv), "--body", "flu", "--estimators", "cf", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "changed while it was read" in err[0]
    assert not (tmp_path / "made").exists()
