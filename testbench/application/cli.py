"""The ``testbench`` command line (design.md section 6b).

Exit codes: 0 ok, 2 bad input (config, arguments, unreadable or foreign files), 1 failure.
Every error is one line on stderr, ``testbench: error: <what>``; no traceback unless
``TESTBENCH_DEBUG=1`` is set.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import threading
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, NoReturn

from testbench.application.progress import progress_bar
from testbench.core.errors import TestbenchError
from testbench.core.interrupts import Interrupted
from testbench.core.warnings_capture import run_captured


def _require_directory(path: Path) -> None:
    """Refuse an output whose directory does not exist (a typo should not create a tree)."""
    if not path.parent.is_dir():
        problem = "is not a directory" if path.parent.exists() else "output directory does not exist"
        raise TestbenchError(f"{path.parent}: {problem}")


def cmd_simulate(args: argparse.Namespace) -> int:
    """``testbench simulate CONFIG --out FILE.mcap``: truth and IMU data of one experiment."""
    from testbench.application.config import load_config
    from testbench.application.runner import simulate_to_file
    from testbench.core.paths import resolve_experiment

    out = Path(args.out)
    config = load_config(
        resolve_experiment(args.config), duration_s=args.duration, seed=args.seed, imu_preset=args.imu
    )
    _require_directory(out)
    with _live_server(args) as live:
        n = simulate_to_file(
            config,
            out,
            force=args.force,
            progress=progress_bar(f"simulate {config.name}"),
            allow_large=args.allow_large,
            live=live,
        )
    print(
        f"{out}: {config.name}, {n} samples at {config.output_rate_hz:g} Hz "
        f"({config.duration_s:g} s), imu={config.imu.name}, seed={config.seed}"
    )
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    """``testbench run CONFIG --out DIR``: simulate, estimate, score; MCAP + report + figures."""
    from testbench.application.background import discard_prewarmed, prewarm

    prewarm()  # the writer and study processes start while this one imports and checks
    try:
        from testbench.application.config import load_suite
        from testbench.application.runner import run_suite
        from testbench.core.paths import resolve_experiment

        _foreign_hint(Path(args.config))
        suite = load_suite(
            resolve_experiment(args.config), duration_s=args.duration, seed=args.seed, imu_preset=args.imu
        )
        out = Path(args.out)
        with _live_server(args) as live:
            outputs, timings = run_suite(
                suite, out, force=args.force, progress=progress_bar, allow_large=args.allow_large, live=live
            )
    finally:
        discard_prewarmed()
    for o in outputs:
        print(f"{o.mcap_path}: {o.config.name}, {len(o.run.recording)} samples, seed={o.config.seed}")
    print(f"{out / 'report.md'}, {out / 'metrics.json'}, {out / 'figures'}/")
    from testbench.application.progress import process_seconds

    stages = ", ".join(f"{k} {v:.2f} s" for k, v in timings.seconds.items())
    print(f"wall time {process_seconds():.2f} s since the command started (imports and compilation included)")
    print(f"timed stages {timings.total:.2f} s: {stages}")
    return 0


def _foreign_hint(path: Path) -> None:
    """Refuse a user's own recording given where a testbench file or config belongs, naming the command."""
    from testbench.recording.ingest_ros import foreign_recording

    if foreign_recording(path):
        raise TestbenchError(
            f"{path} is a recording of your own IMU, not a testbench file: "
            f"use `testbench process {path} --out DIR`"
        )


def cmd_process(args: argparse.Namespace) -> int:
    """``testbench process INPUT --out DIR``: your own recording through an estimator chain."""
    from testbench.application.process import process_file
    from testbench.application.reader_options import reader_options

    out = Path(args.out)
    res = process_file(
        Path(args.input),
        out,
        reference=args.reference,
        **reader_options(args.topic, args.time, args.columns, args.units, args.rate),
        body_frame=args.body,
        reference_nav=args.reference_nav,
        fix_time=args.fix_time,
        experiment=args.experiment,
        imu=args.imu,
        estimators=[e.strip() for e in args.estimators.split(",") if e.strip()] if args.estimators else None,
        warmup_s=args.warmup,
        force=args.force,
        mag=args.mag,
    )
    for warning in res.warnings:
        print(f"testbench: warning: {warning}", file=sys.stderr)
    ing = res.ingest
    print(
        f"{res.mcap_path}: {ing.samples} samples at {ing.rate_hz:.6g} Hz ({ing.duration_s:.3f} s) from "
        f"{ing.format}{' ' + ing.topic if ing.topic else ''}, reference: {ing.reference}, "
        f"estimators: {', '.join(res.metrics['estimates'])}"
    )
    for note in ing.notes:
        print(f"note: {note}")
    print(f"{out / 'report.md'}, {out / 'metrics.json'}, {out / 'figures'}/")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    """``testbench report FILE.mcap --out DIR``: metrics, tables and figures from the file alone."""
    from testbench.application.runner import report_from_file

    _foreign_hint(Path(args.file))
    out = Path(args.out)
    report_from_file(Path(args.file), out, force=args.force, warn=lambda m: print(m, file=sys.stderr))
    print(f"{out / 'report.md'}, {out / 'metrics.json'}, {out / 'figures'}/")
    return 0


def cmd_rerun(args: argparse.Namespace) -> int:
    """``testbench rerun FILE.mcap --out NEW.mcap``: re-simulate from the embedded config and seed."""
    from testbench.application.runner import rerun_file

    out = Path(args.out)
    _require_directory(out)
    with _live_server(args) as live:
        rerun_file(
            Path(args.file),
            out,
            force=args.force,
            allow_large=args.allow_large,
            live=live,
            warn=lambda m: print(m, file=sys.stderr),
        )
    print(f"{out}: re-simulated from {args.file}")
    return 0


def cmd_allan(args: argparse.Namespace) -> int:
    """``testbench allan FILE --out DIR``: Allan deviation of a static recording, fitted N, B, K.

    Writes allan.png, allan.json, a Kalibr imu.yaml and an IMU preset imu.toml of the fit
    (:func:`testbench.application.allan_inputs.allan_report`).
    """
    from testbench.application.allan_inputs import allan_report
    from testbench.application.reader_options import reader_options

    out = Path(args.out)
    result = allan_report(
        Path(args.file),
        out,
        force=args.force,
        against=args.against,
        tau_min_s=args.tau_min,
        **reader_options(args.topic, args.time, args.columns, args.units, args.rate),
        fix_time=args.fix_time,
    )
    head = f"{result['source']}: {result['duration_s']:g} s at {result['rate_hz']:g} Hz"
    print(f"{head}, series: {result['series']}")
    for sensor, unit in (("gyro", "rad/s"), ("accel", "m/s^2")):
        for term, u in (("N", f"{unit}/sqrt(Hz)"), ("B", unit), ("K", f"{unit}/sqrt(s)")):
            vals = ", ".join(
                f"{result[sensor][a][term]:.3g} +- {result[sensor][a]['sigma'][term]:.2g}" for a in "xyz"
            )
            print(f"  {sensor} {term} (x, y, z) = {vals} {u}")
    for note in result["notes"]:
        print(f"note: {note}")
    comparison = result.get("comparison") or {}
    for failure in comparison.get("failures", []):
        print(f"mismatch: {failure}")
    verdict = comparison.get("ok")
    print(
        ", ".join(result["files"])
        + (
            ""
            if verdict is None
            else f"; fitted values {'match' if verdict else 'DO NOT match'} the configured model"
        )
    )
    return 0


def _add_allan_options(p: argparse.ArgumentParser) -> None:
    """Options of ``testbench allan``: the series, the fit range, and how a user's recording is read."""
    p.add_argument("--against", choices=("auto", "truth", "mean"), default="auto",
                   help="series analysed: raw minus the simulated truth, or raw minus its mean (a static "
                   "log of your own IMU); auto: truth when the file has one")  # fmt: skip
    p.add_argument("--tau-min", type=float, help="shortest averaging time fitted (s; default: all, or the "
                   "configured output chain's bound)")  # fmt: skip
    p.add_argument("--topic", help="sensor_msgs/msg/Imu topic of a ROS bag (default: the only one)")
    p.add_argument(
        "--time", choices=("header", "log"), default="header", help="ROS bags: header stamps or log times"
    )
    p.add_argument("--fix-time", action="store_true", help="sort unsorted samples, drop repeated stamps")
    p.add_argument(
        "--columns", action="append", help="CSV columns, ROLE=NAME|INDEX,... (roles time, gx..gz, ax..az)"
    )
    p.add_argument(
        "--units", action="append", help="CSV units, GROUP=UNIT,... (gyro=deg/s, accel=g, time=ms)"
    )
    p.add_argument("--rate", type=float, help="fixed sample rate (Hz) instead of the time stamps (CSV, bag)")


def cmd_kalibr(args: argparse.Namespace) -> int:
    """``testbench kalibr PRESET --out imu.yaml``: export an IMU preset as a Kalibr imu.yaml."""
    from testbench.core.outputs import check_file_output
    from testbench.simulation.imu_presets import get_preset
    from testbench.simulation.kalibr import export_kalibr

    out = Path(args.out)
    _require_directory(out)
    check_file_output(out, args.force)
    export_kalibr(get_preset(args.preset), out, reduce=args.reduce)
    print(f"{out}: Kalibr imu.yaml of preset {args.preset} (per-axis values reduced by {args.reduce})")
    return 0


def cmd_layout(args: argparse.Namespace) -> int:
    """``testbench layout RUN.mcap --out layout.json``: a Foxglove layout plotting every estimator."""
    from testbench.core.errors import ConfigError
    from testbench.core.outputs import check_file_output
    from testbench.recording.layout import write_layout

    src, out = Path(args.file), Path(args.out)
    if out.exists() and src.exists() and out.resolve() == src.resolve():
        raise ConfigError("--out", f"{out} is the input file")
    _require_directory(out)
    check_file_output(out, args.force)
    names = write_layout(src, out, args.format)
    shown = ", ".join(names) if names else "no estimator"
    print(f"{out}: Foxglove layout ({args.format} form), plots of {shown}")
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    """``testbench info FILE.mcap``: channels, counts, duration, metadata, and what was checked.

    Every CRC the file carries is checked (data section, summary, and every chunk, decompressed one
    at a time); a file written by testbench is also checked against the channel contract (channels,
    schemas, estimator pairs, equal counts per sample, fields of each channel's first message), so a
    damaged or foreign-schema file is refused with exit 2. The ``checked:`` line says exactly what was
    checked; decoding every message is ``testbench report``'s job (:mod:`testbench.recording.summary`).
    """
    if args.presets:
        from testbench.simulation.imu_config import describe_si
        from testbench.simulation.imu_presets import PRESETS, get_preset

        for (
            name
        ) in PRESETS:  # every term in SI (the unit a config may also give it in: experiments/README.md)
            print(f"{name}:")
            for line in describe_si(get_preset(name)):
                print(f"  {line}")
        return 0
    if args.file is None:
        raise TestbenchError("info: give an MCAP file (or --presets)")
    from testbench.recording.summary import file_summary

    path = Path(args.file)
    summary = file_summary(path)
    print(f"file: {path} ({summary['size_bytes']} bytes)")
    print(f"checked: {summary['checked']}")
    complete = {True: "yes", False: "NO (interrupted or failed run)", None: "unknown"}[summary["complete"]]
    print(f"complete: {complete}")
    print(f"messages: {summary['message_count']}")
    print(f"truth: {summary['truth']}")
    if summary["start_ns"] is not None:
        print(f"time: {summary['start_ns'] * 1e-9:.3f} .. {summary['end_ns'] * 1e-9:.3f} s")
    print("channels:")
    for ch in summary["channels"]:
        print(f"  {ch['topic']:<24} {ch['schema']:<26} {ch['count']:>8} messages")
    for name, record in summary["metadata"].items():
        print(f"metadata {name}:")
        for k, v in record.items():
            text = v if len(v) <= 160 else v[:157] + "..."
            print(f"  {k}: {text}")
    for att in summary["attachments"]:
        print(f"attachment: {att['name']} ({att['media_type']}, {att['size_bytes']} bytes)")
    return 0


def _add_live_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("live view (Foxglove WebSocket: Foxglove, Lichtblick)")
    g.add_argument("--live", action="store_true", help="serve the channels live as they are produced")
    g.add_argument(
        "--live-pace",
        choices=("realtime", "fast"),
        default="realtime",
        help="realtime: at simulated-time pace (default); fast: as soon as produced",
    )
    g.add_argument("--live-host", default="127.0.0.1", help="address to bind (default 127.0.0.1: local only)")
    g.add_argument("--live-port", type=int, default=8765, help="TCP port (default 8765; 0: any free port)")


@contextlib.contextmanager
def _live_server(args: argparse.Namespace) -> Iterator[Any]:
    """The live server ``--live`` asks for (None without it), stopped on the way out."""
    if not getattr(args, "live", False):
        yield None
        return
    from testbench.recording.live import LiveServer, is_loopback

    if not 0 <= args.live_port <= 65535:
        raise TestbenchError(f"--live-port {args.live_port}: not a TCP port (0-65535)")
    try:
        server = LiveServer(args.live_host, args.live_port, args.live_pace)
    except ImportError:
        raise TestbenchError(
            "--live needs the websockets package: pip install 'mems-turntable-testbench[live]'"
        ) from None
    except RuntimeError as exc:
        raise TestbenchError(f"--live: cannot serve on {args.live_host}:{args.live_port} ({exc})") from None
    if not is_loopback(args.live_host):  # only for a host the server did bind
        print(
            f"testbench: warning: --live-host {args.live_host} serves the run to other machines "
            "(no authentication)",
            file=sys.stderr,
        )
    print(f"live: {server.url} (Foxglove: Open connection -> Foxglove WebSocket), pace {args.live_pace}")
    try:
        yield server
    finally:
        server.stop()


def _add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", help="experiment TOML (a path, or the name of a shipped experiment)")
    p.add_argument("--out", required=True, help="output MCAP file (simulate) or directory (run)")
    p.add_argument("--duration", type=float, help="override experiment.duration_s (s)")
    p.add_argument("--seed", type=int, help="override experiment.seed")
    p.add_argument("--imu", help="override imu.preset (see `testbench info --presets`) or a Kalibr imu.yaml")
    p.add_argument("--force", action="store_true", help="replace an existing output")
    p.add_argument(
        "--allow-large",
        action="store_true",
        help="accept a run above the resource limits (docs/reliability.md) on purpose",
    )


def _add_process_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "process",
        help="your own IMU recording (ROS 2 bag, ROS 1 bag, CSV) through an estimator chain: MCAP, report",
    )
    p.add_argument(
        "input", help="ROS 2 MCAP or sqlite3 bag (.db3 or its directory), ROS 1 .bag, CSV, testbench MCAP"
    )
    p.add_argument(
        "--out", required=True, help="output directory (INPUT.mcap, report.md, metrics.json, figures/)"
    )
    p.add_argument("--topic", help="sensor_msgs/msg/Imu topic (default: the only one)")
    p.add_argument("--time", choices=("header", "log"), default="header", help="header stamps or log times")
    p.add_argument("--reference", help="reference attitude: imu (the Imu orientation), a pose topic, or none")
    p.add_argument(
        "--mag",
        help="sensor_msgs/msg/MagneticField topic, or none (a bag's, a CSV's mx..mz; default: the only one)",
    )
    p.add_argument(
        "--body", choices=("flu", "rfu", "frd"), help="input body axes (default: flu for ROS, rfu else)"
    )
    p.add_argument(
        "--reference-nav", choices=("enu", "ned"), default="enu", help="nav frame of the reference"
    )
    p.add_argument("--fix-time", action="store_true", help="sort unsorted samples, drop repeated stamps")
    p.add_argument(
        "--columns", action="append", help="CSV: ROLE=NAME|INDEX,... (time, gx..gz, ax..az, qw..qz, mx..mz)"
    )
    p.add_argument(
        "--units",
        action="append",
        help="CSV: gyro=rad/s|deg/s, accel=m/s^2|g, time=s|ms|us|ns, mag=uT|gauss|nT|T|mG (required)",
    )
    p.add_argument("--rate", type=float, help="fixed sample rate (Hz) instead of the time stamps (CSV, bag)")
    p.add_argument("--experiment", help="take [denoisers]/[estimators]/[scoring] from this experiment")
    p.add_argument("--estimators", help="only these estimators (comma-separated names)")
    p.add_argument("--imu", help="IMU preset or Kalibr imu.yaml of your sensor (the filters' noise settings)")
    p.add_argument("--warmup", type=float, help="override scoring.warmup_s (s)")
    p.add_argument("--force", action="store_true", help="replace existing outputs")
    p.set_defaults(func=cmd_process)


class _OneLineParser(argparse.ArgumentParser):
    """Argument errors as one line on stderr (``testbench: error: ...``), exit code 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"testbench: error: {self.prog}: {message} (see --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = _OneLineParser(
        prog="testbench",
        description="MuJoCo two-axis turntable testbench for MEMS attitude estimation (Chen et al. 2019).",
    )
    from testbench import __version__

    parser.add_argument("--version", action="version", version=f"testbench {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_OneLineParser)
    p = sub.add_parser("simulate", help="simulate one experiment: truth + IMU data to one MCAP file")
    _add_run_options(p)
    _add_live_options(p)
    p.set_defaults(func=cmd_simulate)
    p = sub.add_parser(
        "run", help="run experiments end to end: MCAP per experiment, report.md, metrics, figures"
    )
    _add_run_options(p)
    _add_live_options(p)
    p.set_defaults(func=cmd_run)
    for name, what, file_help, out_help, force_help, func in (
        ("report", "recompute metrics, tables and figures from one run's MCAP file",
         "MCAP file written by testbench run", "output directory", "replace an existing report", cmd_report),
        ("rerun", "re-simulate a run from the config and seed its MCAP file carries",
         "MCAP file written by testbench run", "new MCAP file", "replace an existing output", cmd_rerun),
        ("allan", "Allan deviation of a static recording: fitted N, B, K, a Kalibr imu.yaml, an IMU preset",
         "static recording: testbench MCAP, ROS 2 bag (MCAP, db3), ROS 1 bag or CSV",
         "output directory (allan.png, allan.json, imu.yaml, imu.toml)", "replace an existing analysis",
         cmd_allan),
    ):  # fmt: skip
        p = sub.add_parser(name, help=what)
        p.add_argument("file", help=file_help)
        p.add_argument("--out", required=True, help=out_help)
        p.add_argument("--force", action="store_true", help=force_help)
        if name == "rerun":
            p.add_argument(
                "--allow-large", action="store_true", help="accept a run above the resource limits on purpose"
            )
            _add_live_options(p)
        p.set_defaults(func=func)
        if name == "allan":
            _add_allan_options(p)
    _add_process_parser(sub)
    p = sub.add_parser("kalibr", help="export an IMU preset as a Kalibr imu.yaml (import: --imu FILE.yaml)")
    p.add_argument("preset", help="IMU preset name (testbench info --presets)")
    p.add_argument("--out", required=True, help="output imu.yaml")
    p.add_argument("--reduce", choices=("max", "rms"), default="max", help="how per-axis values become one")
    p.add_argument("--force", action="store_true", help="replace an existing output")
    p.set_defaults(func=cmd_kalibr)
    from testbench.application.bench import add_bench_parser
    from testbench.application.magcal_command import add_magcal_parser
    from testbench.application.map_command import add_map_parser
    from testbench.application.sweep import add_sweep_parser
    from testbench.application.tune import add_tune_parser

    add_sweep_parser(sub)
    add_bench_parser(sub)
    add_map_parser(sub)
    add_tune_parser(sub)
    add_magcal_parser(sub)
    p = sub.add_parser(
        "layout", help="a Foxglove layout that plots every estimator of a run (yours included)"
    )
    p.add_argument("file", help="MCAP file written by testbench run, rerun or process")
    p.add_argument("--out", required=True, help="output layout JSON")
    p.add_argument(
        "--format",
        choices=("foxglove", "lichtblick"),
        default="foxglove",
        help="foxglove: the current Foxglove layout format (default); lichtblick: the configById form",
    )
    p.add_argument("--force", action="store_true", help="replace an existing output")
    p.set_defaults(func=cmd_layout)
    p = sub.add_parser("info", help="channels, counts, duration and metadata of an MCAP file")
    p.add_argument("file", nargs="?", help="MCAP file written by testbench")
    p.add_argument("--presets", action="store_true", help="list the IMU presets instead")
    p.set_defaults(func=cmd_info)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``testbench`` console script."""
    from testbench.core.interrupts import raise_on_sigterm

    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.getsignal(signal.SIGTERM)
        raise_on_sigterm()  # from the start (the parser's imports included): exit 143 with cleanup
    try:
        try:
            args = build_parser().parse_args(argv)
        except SystemExit as exc:  # --help (0) or a one-line argument error (2)
            return int(exc.code or 0)
        return _dispatch(args)
    except Interrupted as exc:  # a signal while starting up, or just after the work was done
        _say(f"testbench: {exc}")
        return exc.exit_code
    except KeyboardInterrupt:
        _say("testbench: interrupted by SIGINT")
        return 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def console_main() -> int:
    """The ``testbench`` console script (and ``python -m testbench``): :func:`main` in a process
    that skips the interpreter's final garbage collection
    (:func:`~testbench.core.shutdown.skip_final_collection`: about 1 s of a paper run) and ignores
    SIGINT / SIGTERM once :func:`main` has returned its exit code.
    :func:`main` itself leaves the collector alone, for callers that go on in the same process."""
    from testbench.core.shutdown import skip_final_collection

    skip_final_collection()
    code = main()
    # the work is done and its exit code decided: a signal in the last moments of the interpreter
    # (its shutdown) would only kill it without a word, so the few milliseconds left ignore them
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    return code


#: Arguments that name a command's inputs (when they name an existing path): no output may be,
#: contain or replace one of them (:func:`testbench.core.outputs.note_input`).
INPUT_ARGUMENTS = ("config", "file", "input", "imu", "experiment", "reference")


@contextlib.contextmanager
def _outputs_guarded(args: argparse.Namespace) -> Iterator[None]:
    """The one output-target rule for every command with an ``--out`` (docs/reliability.md).

    Inputs noted, then ``--out`` claimed (:func:`testbench.core.outputs.claim_output`: no symbolic
    link, not an input, one command per target) before the command runs; every member a command
    writes is checked against the same inputs on its way (:func:`~testbench.core.outputs.check_target`).
    """
    from testbench.core.outputs import claim_output, inputs_scope, note_input

    with inputs_scope():
        for dest in INPUT_ARGUMENTS:
            value = getattr(args, dest, None)
            if not isinstance(value, str) or not value:
                continue
            # a positional input may be a directory (a ROS 2 bag); an option names a file or a word
            # (--imu PRESET, --reference imu): a directory of that name is not what it means
            if dest in ("file", "input") or os.path.isfile(value):
                note_input(value)
        out = getattr(args, "out", None)
        if not isinstance(out, str):
            yield
            return
        with claim_output(Path(out)):
            yield


def _dispatch(args: argparse.Namespace) -> int:
    """Run the command; every exception becomes one stderr line and an exit code."""
    try:
        with _outputs_guarded(args):
            return int(run_captured(args.func, args))  # warnings: one summary line on success
    except Interrupted as exc:
        _say(f"testbench: {exc}")
        return exc.exit_code
    except TestbenchError as exc:
        _say(f"testbench: error: {exc}")
        return exc.exit_code
    except KeyboardInterrupt:
        _say("testbench: interrupted by SIGINT")
        return 130
    except BrokenPipeError:  # `testbench info f.mcap | head`: the reader left; not an error
        _silence_stdout()
        return 0
    except RecursionError:
        _say("testbench: error: input nested too deeply")
        return 2
    except OSError as exc:  # the file system refused (disk full, read-only, permissions): name the path
        if os.environ.get("TESTBENCH_DEBUG"):
            raise
        where = exc.filename if exc.filename is not None else "output"
        _say(f"testbench: error: {where}: {exc.strerror or exc}")
        return 2
    except Exception as exc:  # a bug: one line with the log of the traceback, exit 1
        cause = _interruption_in(exc)
        if cause is not None:  # a signal inside an extension's import became its ImportError
            _say(
                f"testbench: {cause}"
                if isinstance(cause, Interrupted)
                else "testbench: interrupted by SIGINT"
            )
            return cause.exit_code if isinstance(cause, Interrupted) else 130
        if os.environ.get("TESTBENCH_DEBUG"):
            raise
        log = _failure_log()
        _say(f"testbench: failure: {type(exc).__name__}: {exc} (internal error; traceback in {log})")
        return 1


def _interruption_in(exc: BaseException) -> BaseException | None:
    """The :class:`Interrupted` or KeyboardInterrupt ``exc`` was raised from, if any (a signal during
    a C extension's initialisation surfaces as ``ImportError: initialization failed``)."""
    seen: set[int] = set()
    cur: BaseException | None = exc
    while cur is not None and id(cur) not in seen:
        seen.add(id(cur))
        if isinstance(cur, Interrupted | KeyboardInterrupt):
            return cur
        cur = cur.__cause__ or cur.__context__
    return None


def _say(line: str) -> None:
    """Print one line to stderr: control characters (a newline in a path) are escaped."""
    text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in line)
    try:
        print(text, file=sys.stderr, flush=True)
    except (BrokenPipeError, OSError):
        pass


def _silence_stdout() -> None:
    """After a broken pipe: point stdout at /dev/null so the interpreter's final flush stays quiet."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def _failure_log() -> str:
    """Write the current traceback to a log file in the temp directory; return its path."""
    import tempfile
    import traceback

    try:
        fd, path = tempfile.mkstemp(prefix="testbench-failure-", suffix=".log")
        with os.fdopen(fd, "w") as fh:
            fh.write(traceback.format_exc())
        return path
    except OSError:
        return "(no log: the temp directory is not writable)"


if __name__ == "__main__":
    sys.exit(main())
