"""External programs as estimators (issue 22, deliverable 2): :mod:`testbench.evaluation.program_filter`.

Real C programs, compiled once per session with ``cc`` (skipped, with the reason, without one):

* ``tests/data/programs/cf.c``: a port of :class:`filters.ComplementaryFilter` (``_kernels._pi_step``
  operation for operation), over both protocols;
* ``tests/data/programs/misbehaving.c``: one way of breaking the protocol per mode.

Agreement of the C port with ours, and why the tolerance is what it is. The port does the same IEEE
operations in the same order (no fast-math, no FMA contraction). Two things can differ:

1. the step: the program gets ``t`` and computes ``t_k - t_{k-1}`` (exact by Sterbenz), which differs
   from the bench's ``dt_k`` by the rounding of ``t_k = t_{k-1} + dt_k``: at most ``u t_k``
   (``u = 2**-53``). Over that step both the gyro rotation (rate ``|w - b|``) and the correction (rate
   ``(kp + ki dt) |e|``, ``|e| <= 1``) act, so the step's rotation differs by at most
   ``u t_k (|w_k| + |b_k| + kp + ki dt)``;
2. ``sin``, ``cos``, ``atan2``: numba and C both call the platform's libm here (then the bits are the
   same), but a libm may differ by its 1-ulp accuracy: 4 calls in the two rotation increments of a
   step, each error amplified less than twice, so at most ``16 u`` per step.

These per-step perturbations are not amplified: the heading is integrated open loop (gain 1), and the
tilt error passes through ``F2(s) = s^2 / (s + w_n)^2`` (critically damped at the default gains,
``|F2| <= 1``). So the attitude difference is at most the sum over the steps; we allow twice that for
the linearisation. On a 20 s swing this is ~2e-12 rad, far below any porting mistake (a one-sample
lag, a sign, a wrong gain cost 1e-4 rad and more). With the step the program computes given to ours
as ``dt`` only term 2 is left.
"""

from __future__ import annotations

import gc
import os
import pickle
import select
import shutil
import signal
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from filters import KI_DEFAULT, KP_MAX, ComplementaryFilter, Flag
from filters.conventions import quat_conjugate, quat_multiply
from testbench.core.errors import TestbenchError as BadInput
from testbench.evaluation.program_filter import (
    MAX_LINE_BYTES,
    ProgramError,
    ProgramFilter,
    ProgramStderrWarning,
)

U = 2.0**-53
PROTOCOLS = ("text", "binary")


def _cf_command(programs: dict[str, Path], protocol: str, gravity: float = 9.80665) -> list[str]:
    return [str(programs["cf"]), f"--{protocol}", "--kp", repr(KP_MAX), "--ki", repr(KI_DEFAULT),
            "--gravity", repr(gravity)]  # fmt: skip


def _alive(pid: int) -> bool:
    """Whether ``pid`` is a live process (a zombie awaiting an init that does not reap is dead)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _gone_soon(pid: int, within_s: float = 10.0) -> bool:
    """``pid`` is dead, or dies within ``within_s`` (SIGKILL is delivered asynchronously)."""
    end = time.monotonic() + within_s
    while _alive(pid):
        if time.monotonic() > end:
            return False
        time.sleep(0.01)
    return True


def _angle(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Rotation angle (rad) between unit quaternions, row by row."""
    d = quat_multiply(quat_conjugate(p), q)
    return 2.0 * np.arctan2(np.linalg.norm(d[:, 1:], axis=1), np.abs(d[:, 0]))


def _times(dt: np.ndarray) -> np.ndarray:
    """``t`` as the protocol defines it: ``t_0 = 0``, ``t_k = t_{k-1} + dt_k`` sequentially."""
    t = np.zeros(len(dt))
    for k in range(1, len(dt)):
        t[k] = t[k - 1] + dt[k]
    return t


def _port_bound(t: np.ndarray, gyro: np.ndarray, bias: np.ndarray, dt: np.ndarray, step_exact: bool) -> float:
    """The allowed attitude difference of the C port (module docstring)."""
    n = len(t)
    libm = 16.0 * U * n
    step = 0.0
    if not step_exact:
        rate = np.linalg.norm(gyro, axis=1) + np.linalg.norm(bias, axis=1) + KP_MAX + KI_DEFAULT * dt
        step = float(np.sum(U * t * rate))
    return 2.0 * (libm + step)


def _synthetic(n: int = 3000, seed: int = 5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tumbling rates, noisy tilted gravity, a jittered dt, and hostile samples: an unusable first
    accelerometer sample (initialisation waits), a NaN and a free-fall sample, a NaN gyro sample and
    a 2 s gap (exact propagation and tilt re-alignment)."""
    rng = np.random.default_rng(seed)
    wave = np.sin(np.linspace(0, 40, n))[:, None] * np.array([0.4, -0.28, 0.12])
    gyro = wave + rng.normal(0, 0.02, (n, 3))
    accel = np.array([1.2, -0.8, 9.6]) + rng.normal(0, 0.4, (n, 3))
    dt = 0.01 + rng.uniform(0, 0.002, n)
    accel[0] = np.nan
    accel[100] = np.nan
    accel[200] = [0.1, 0.0, 0.2]
    gyro[300, 1] = np.nan
    dt[400] = 2.0
    return gyro, accel, dt


@pytest.fixture(scope="session")
def swing() -> tuple[np.ndarray, np.ndarray, float, float]:
    """A 20 s simulated swing of the bench: ``(gyro, accel, dt, gravity)``."""
    from testbench.application.config import config_from_table
    from testbench.simulation.simulator import simulate

    c = config_from_table(
        {"experiment": {"duration_s": 20.0, "seed": 2}, "motion": {"main": {"profile": "swing"}}}
    )
    rec = simulate(c)
    return rec.gyro, rec.accel, 1.0 / c.output_rate_hz, c.gravity


# --------------------------------------------------------------------------- the C port of our CF
@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_c_port_of_the_cf_agrees_with_ours_on_a_simulated_swing(programs, swing, protocol):
    gyro, accel, dt, gravity = swing
    with ProgramFilter("cf_c", _cf_command(programs, protocol, gravity), protocol=protocol) as prog:
        q = prog.run(gyro, accel, dt)
    assert q.shape == (len(gyro), 4) and q.dtype == np.float64
    ours = ComplementaryFilter(gravity=gravity).run(gyro, accel, dt)
    t = _times(np.full(len(gyro), dt))
    steps = np.full(len(gyro), dt)
    err = _angle(ours.quaternion, q)
    assert err.max() <= _port_bound(t, gyro, ours.bias, steps, step_exact=False), err.max()
    # given the step the program computes, only the libm term is left
    exact = ComplementaryFilter(gravity=gravity).run(gyro, accel, np.r_[dt, np.diff(t)]).quaternion
    assert _angle(exact, q).max() <= _port_bound(t, gyro, ours.bias, steps, step_exact=True)
    # it is a filter at work: the swing moves the attitude by degrees
    assert _angle(q[:1].repeat(len(q), 0), q).max() > np.radians(2.0)


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_c_port_agrees_on_hostile_synthetic_data_with_a_dt_array(programs, protocol):
    gyro, accel, dt = _synthetic()
    with ProgramFilter("cf_c", _cf_command(programs, protocol), protocol=protocol) as prog:
        q = prog.run(gyro, accel, dt)
    ours = ComplementaryFilter().run(gyro, accel, dt)
    # the hostile cases are there: initialisation waited, no correction, no prediction, a gap
    assert ours.flags[0] & Flag.UNINITIALISED and ours.flags[1] & Flag.REINITIALISED
    assert ours.flags[100] & Flag.ACCEL_INVALID and ours.flags[200] & Flag.ACCEL_INVALID
    assert (
        ours.flags[300] & Flag.GYRO_INVALID
        and ours.flags[400] & Flag.GAP
        and ours.flags[400] & Flag.REINITIALISED
    )
    np.testing.assert_array_equal(q[0], [1.0, 0.0, 0.0, 0.0])  # uninitialised: identity placeholder
    t = _times(dt)
    rates = np.nan_to_num(gyro)
    err = _angle(ours.quaternion, q)
    assert err.max() <= _port_bound(t, rates, ours.bias, dt, step_exact=False), err.max()
    exact = ComplementaryFilter().run(gyro, accel, np.r_[dt[0], np.diff(t)]).quaternion
    assert _angle(exact, q).max() <= _port_bound(t, rates, ours.bias, dt, step_exact=True)


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_chunked_runs_equal_one_batch_run_bit_for_bit(programs, protocol):
    gyro, accel, dt = _synthetic(1500, seed=9)
    with ProgramFilter("cf_c", _cf_command(programs, protocol), protocol=protocol) as prog:
        whole = prog.run(gyro, accel, dt)
    edges = [0, 1, 8, 72, 73, 700, 1500]
    with ProgramFilter("cf_c", _cf_command(programs, protocol), protocol=protocol) as prog:
        parts = [prog.run(gyro[a:b], accel[a:b], dt[a:b]) for a, b in zip(edges, edges[1:], strict=False)]
        assert prog.run(gyro[:0], accel[:0], dt[:0]).shape == (0, 4)  # an empty chunk is a no-op
    np.testing.assert_array_equal(np.concatenate(parts), whole)
    # ... and the last chunk may say so (input closed, exit checked at once)
    with ProgramFilter("cf_c", _cf_command(programs, protocol), protocol=protocol) as prog:
        head = prog.run(gyro[:900], accel[:900], dt[:900])
        tail = prog.run(gyro[900:], accel[900:], dt[900:], last=True)
        assert prog.returncode == 0
    np.testing.assert_array_equal(np.concatenate([head, tail]), whole)


def test_text_and_binary_carry_the_same_bits(programs):
    """repr in, %.17g out: the text protocol is exact, so both protocols give the same answers."""
    gyro, accel, dt = _synthetic(800, seed=3)
    answers = []
    for protocol in PROTOCOLS:
        with ProgramFilter("cf_c", _cf_command(programs, protocol), protocol=protocol) as prog:
            answers.append(prog.run(gyro, accel, dt))
    np.testing.assert_array_equal(answers[0], answers[1])


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_t_on_the_wire_is_the_running_sum_of_dt_across_chunks(programs, protocol):
    """The program logs each t exactly (C99 %a on stderr): t_0 = 0, t_k = t_{k-1} + dt_k."""
    rng = np.random.default_rng(1)
    n = 50
    dt = rng.uniform(0.001, 0.1, n)
    dt[0] = 123.0  # the step ending at the first sample is not used
    gyro = np.zeros((n, 3))
    accel = np.tile([0.0, 0.0, 9.8], (n, 1))
    cmd = [str(programs["misbehaving"]), "tlog", *(["--binary"] if protocol == "binary" else [])]
    prog = ProgramFilter("mine", cmd, protocol=protocol)
    prog.run(gyro[:20], accel[:20], dt[:20])
    prog.run(gyro[20:], accel[20:], dt[20:])
    with pytest.warns(ProgramStderrWarning):
        prog.close()
    sent = np.array([float.fromhex(x) for x in prog.stderr_text.split()])
    np.testing.assert_array_equal(sent, _times(dt))
    # a scalar dt is the same as the array of it
    prog = ProgramFilter("mine", cmd, protocol=protocol)
    prog.run(gyro, accel, 0.05)
    with pytest.warns(ProgramStderrWarning):
        prog.close()
    sent = np.array([float.fromhex(x) for x in prog.stderr_text.split()])
    np.testing.assert_array_equal(sent, _times(np.full(n, 0.05)))


def test_environment_names_the_protocol_and_the_estimator(programs, tmp_path):
    script = tmp_path / "env.sh"
    script.write_text('#!/bin/sh\necho "$TESTBENCH_PROTOCOL $TESTBENCH_ESTIMATOR $EXTRA" >&2\n'
                      'while read -r line; do echo 1,0,0,0; done\n')  # fmt: skip
    script.chmod(0o755)
    prog = ProgramFilter("mine", ["./env.sh"], cwd=str(tmp_path), env={"EXTRA": "x"})
    prog.run(np.zeros((3, 3)), np.tile([0.0, 0.0, 9.8], (3, 1)), 0.1)
    with pytest.warns(ProgramStderrWarning, match="wrote 12 bytes on stderr: 'text mine x'"):
        prog.close()


# --------------------------------------------------------------------------- failure modes
def _mis(programs, mode: str, protocol: str = "text", k: int = 3, **kwargs) -> ProgramFilter:
    cmd = [str(programs["misbehaving"]), mode, str(k), *(["--binary"] if protocol == "binary" else [])]
    return ProgramFilter("mine", cmd, protocol=protocol, **kwargs)


N = 10
GYRO = np.zeros((N, 3))
ACCEL = np.tile([0.0, 0.0, 9.8], (N, 1))


def _fails(prog: ProgramFilter, *, last: bool = True, chunks: int = 1) -> str:
    """Run ``chunks`` chunks of N samples (the last one ``last``); the ProgramError's message.

    Also checks that no process is left and that the error sticks."""
    with pytest.raises(ProgramError) as info:
        for i in range(chunks):
            prog.run(GYRO, ACCEL, 0.05, last=last and i == chunks - 1)
        prog.close()
    message = str(info.value)
    assert "\n" not in message and message.startswith("estimator 'mine': program ")
    assert prog.pid is not None and prog.returncode is not None and not _alive(prog.pid)
    with pytest.raises(ProgramError) as again:
        prog.run(GYRO, ACCEL, 0.05)
    assert str(again.value) == message
    return message


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_a_crash_is_named_with_its_signal(programs, protocol):
    p = _mis(programs, "crash", protocol)
    assert _fails(p) == (
        f"estimator 'mine': program {programs['misbehaving']} was killed by signal 11 (SIGSEGV)"
        " after answering 3 of 10 samples"
    )


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_a_non_zero_exit_carries_the_first_stderr_line(programs, protocol):
    p = _mis(programs, "exit3", protocol)
    assert _fails(p, last=False) == (
        f"estimator 'mine': program {programs['misbehaving']} exited with status 3 after answering 3 of"
        " 10 samples; stderr: misbehaving: giving up at sample 3"
    )


@pytest.mark.parametrize(("protocol", "unit"), [("text", "lines"), ("binary", "records")])
def test_too_few_answers(programs, protocol, unit):
    prefix = f"estimator 'mine': program {programs['misbehaving']}"
    # it keeps reading but stops answering, and exits at the end of its input
    assert _fails(_mis(programs, "few", protocol)) == (
        f"{prefix} exited after answering 3 of 10 samples (too few output {unit}: one per input sample)"
    )
    # it stops reading and exits, in the middle of a chunk
    assert _fails(_mis(programs, "early", protocol), last=False) == (
        f"{prefix} exited after answering 3 of 10 samples (too few output {unit}: one per input sample)"
    )
    # it answers the first chunk, then exits before the second one
    assert _fails(_mis(programs, "early", protocol, k=N), last=False, chunks=2) == (
        f"{prefix} exited after answering 10 of 20 samples (too few output {unit}: one per input sample)"
    )
    # its last answer is cut short
    cut = "4 bytes" if protocol == "text" else "16 bytes"
    assert _fails(_mis(programs, "partial", protocol)) == (
        f"{prefix} exited after answering 3 of 10 samples (too few output {unit}: one per input sample;"
        f" its output ends inside an answer ({cut}))"
    )


def test_too_few_answers_in_a_chunk_that_is_not_the_last_is_a_hang(programs):
    """The program cannot know the chunk ended: it waits for input, the bench for answers."""
    assert _fails(_mis(programs, "few", timeout_s=0.5), last=False) == (
        f"estimator 'mine': program {programs['misbehaving']} gave no answer within the time limit of"
        " 0.5 s after answering 3 of 10 samples (hung, or not flushing its output after each answer)"
    )


@pytest.mark.parametrize(("protocol", "unit"), [("text", "lines"), ("binary", "records")])
def test_too_many_answers(programs, protocol, unit):
    expected = (
        f"estimator 'mine': program {programs['misbehaving']} wrote more than 10 output {unit} for the 10"
        f" samples it was sent (too many {unit}: one per sample)"
    )
    assert _fails(_mis(programs, "many", protocol)) == expected
    # the extra answer to the last sample is found in the run or at close: both name 10 samples
    assert _fails(_mis(programs, "many", protocol, k=N - 1), last=False) == expected
    if protocol == "binary":  # endless output after the answers
        assert _fails(_mis(programs, "huge", protocol)) == expected


def test_extra_output_between_chunks_is_too_many(programs):
    """All earlier samples are answered when a chunk starts: output waiting then answers nothing."""
    p = _mis(programs, "many", k=N - 1)
    with pytest.raises(ProgramError) as info:
        p.run(GYRO, ACCEL, 0.05)  # the 10th sample is answered twice: 11 lines
        assert p._proc is not None and p._proc.stdout is not None
        select.select([p._proc.stdout.fileno()], [], [], 30.0)  # the 11th line has arrived
        p.run(GYRO, ACCEL, 0.05)
    assert str(info.value) == (
        f"estimator 'mine': program {programs['misbehaving']} wrote more than 10 output lines for the 10"
        " samples it was sent (too many lines: one per sample)"
    )
    assert not _alive(p.pid)


@pytest.mark.parametrize(("protocol", "unit"), [("text", "line"), ("binary", "record")])
def test_nan_and_non_unit_quaternions(programs, protocol, unit):
    prefix = f"estimator 'mine': program {programs['misbehaving']}"
    assert _fails(_mis(programs, "nan", protocol)) == (
        f"{prefix} output {unit} 4 (t = 0.15 s) is not a finite quaternion: nan,0,0,0"
    )
    assert _fails(_mis(programs, "nonunit", protocol)) == (
        f"{prefix} output {unit} 4 (t = 0.15 s) is not a unit quaternion: |q| = 1.5"
        " (tolerance |1 - |q|| <= 1e-06)"
    )
    # the tolerance is the user's to set
    p = _mis(programs, "nonunit", protocol, norm_tolerance=0.6)
    q = p.run(GYRO, ACCEL, 0.05, last=True)
    assert q[3, 0] == 1.5  # exactly as printed: not renormalised


def test_unparsable_and_overlong_lines(programs):
    prefix = f"estimator 'mine': program {programs['misbehaving']}"
    assert _fails(_mis(programs, "garbage")) == f"{prefix} output line 4 is not 'qw,qx,qy,qz': 'hello world'"
    assert _fails(_mis(programs, "badnum")) == f"{prefix} output line 4 is not 'qw,qx,qy,qz': '1,0,0,1e'"
    assert _fails(_mis(programs, "huge")) == f"{prefix} output line 4 is longer than {MAX_LINE_BYTES} bytes"


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_a_hang_is_killed_at_the_time_limit(programs, protocol):
    assert _fails(_mis(programs, "hang", protocol, timeout_s=0.5), last=False) == (
        f"estimator 'mine': program {programs['misbehaving']} gave no answer within the time limit of"
        " 0.5 s after answering 3 of 10 samples (hung, or not flushing its output after each answer)"
    )


def test_no_exit_after_the_end_of_input_is_killed_at_the_time_limit(programs):
    p = _mis(programs, "noexit", timeout_s=0.5)
    np.testing.assert_array_equal(p.run(GYRO, ACCEL, 0.05), np.tile([1.0, 0, 0, 0], (N, 1)))
    assert _fails(p, chunks=0) == (
        f"estimator 'mine': program {programs['misbehaving']} did not exit within the time limit of 0.5 s"
        " after the end of its input"
    )


def test_the_output_size_is_bounded(programs):
    p = _mis(programs, "ok", max_output_bytes=50)
    assert _fails(p) == (
        f"estimator 'mine': program {programs['misbehaving']} wrote more than 50 bytes on its output"
        " (max_output_bytes)"
    )


def test_stderr_is_collected_bounded_and_warned_about_once(programs, capfd):
    p = _mis(programs, "stderr", max_stderr_bytes=30)
    q = p.run(GYRO, ACCEL, 0.05)
    assert q.shape == (N, 4)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        p.close()
    assert [str(w.message) for w in caught] == [
        f"estimator 'mine': program {programs['misbehaving']} wrote 220 bytes on stderr:"
        " 'misbehaving: sample 0' (+1 more lines)"
    ]
    assert caught[0].category is ProgramStderrWarning
    assert p.stderr_text == "misbehaving: sample 0\nmisbehav"  # the first 30 bytes
    assert p.stderr_bytes == 220
    assert capfd.readouterr() == ("", "")  # never mixed into ours
    assert not _alive(p.pid)


def test_the_whole_process_group_dies(programs):
    """A helper process the program started (holding its stdout open) is killed with it."""
    message = _fails(_mis(programs, "fork"), last=False)
    head, child = message.rsplit("misbehaving: child ", 1)
    assert head == (
        f"estimator 'mine': program {programs['misbehaving']} exited with status 3 after answering 3 of"
        " 10 samples; stderr: "
    )
    assert _gone_soon(int(child))


def test_program_not_found_or_not_executable(programs, tmp_path):
    with pytest.raises(ProgramError) as info:
        ProgramFilter("mine", ["./no_such_program"], cwd=str(tmp_path))
    assert str(info.value) == "estimator 'mine': program ./no_such_program not found"
    with pytest.raises(ProgramError) as info:
        ProgramFilter("mine", ["no-such-program-on-path-xyz"])
    assert str(info.value) == (
        "estimator 'mine': program no-such-program-on-path-xyz not found (no such program on PATH)"
    )
    plain = tmp_path / "plain"
    plain.write_text("not a program")
    with pytest.raises(ProgramError) as info:
        ProgramFilter("mine", ["./plain"], cwd=str(tmp_path))
    assert str(info.value) == "estimator 'mine': program ./plain is not executable"
    plain.chmod(0o755)  # executable, but no format the kernel can run
    prog = ProgramFilter("mine", ["./plain"], cwd=str(tmp_path))
    with pytest.raises(ProgramError) as info:
        prog.run(GYRO, ACCEL, 0.05)
    assert str(info.value) == "estimator 'mine': program ./plain could not be started: Exec format error"
    with pytest.raises(ProgramError) as info:
        ProgramFilter("mine", [str(programs["cf"])], cwd=str(tmp_path / "nowhere"))
    assert str(info.value) == (
        f"estimator 'mine': program {programs['cf']}: working directory {tmp_path / 'nowhere'} does not exist"
    )
    # relative to cwd, as subprocess resolves it
    shutil.copy(programs["misbehaving"], tmp_path / "mis")
    with ProgramFilter("mine", ["./mis", "ok"], cwd=str(tmp_path)) as prog:
        assert prog.run(GYRO, ACCEL, 0.05).shape == (N, 4)


# --------------------------------------------------------------------------- lifetime
def test_the_child_dies_with_the_filter_object(programs):
    p = _mis(programs, "hang", k=10**6)
    p.run(GYRO, ACCEL, 0.05)  # running, waiting for input
    pid = p.pid
    assert pid is not None and _alive(pid)
    del p
    gc.collect()
    assert not _alive(pid)


def test_an_exception_inside_with_kills_the_child(programs):
    with pytest.raises(RuntimeError, match="user code"):
        with _mis(programs, "hang", k=10**6) as p:
            p.run(GYRO, ACCEL, 0.05)
            raise RuntimeError("user code")
    assert not _alive(p.pid)


def test_keyboard_interrupt_kills_the_child(programs):
    p = _mis(programs, "hang", timeout_s=30)
    timer = threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            p.run(GYRO, ACCEL, 0.05)
    finally:
        timer.cancel()
    assert not _alive(p.pid)
    with pytest.raises(ProgramError, match="was stopped by the bench"):
        p.run(GYRO, ACCEL, 0.05)


def test_close_is_idempotent_and_a_closed_run_refuses_more(programs):
    p = _mis(programs, "ok")
    p.close()  # never started: nothing to do
    p = _mis(programs, "ok")
    assert p.run(GYRO[:0], ACCEL[:0], 0.05, last=True).shape == (0, 4)  # no samples: nothing started
    assert p.pid is None
    p = _mis(programs, "ok")
    p.run(GYRO, ACCEL, 0.05)
    p.close()
    p.close()
    assert p.returncode == 0
    with pytest.raises(ProgramError, match="the run is closed"):
        p.run(GYRO, ACCEL, 0.05)


def test_bad_arguments_are_refused(programs):
    cmd = [str(programs["cf"])]
    with pytest.raises(ValueError, match="protocol"):
        ProgramFilter("m", cmd, protocol="json")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="command"):
        ProgramFilter("m", "./cf")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="timeout_s"):
        ProgramFilter("m", cmd, timeout_s=0)
    p = ProgramFilter("m", cmd)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        p.run(np.zeros((3, 2)), np.zeros((3, 2)), 0.1)
    with pytest.raises(ValueError, match=r"dt\[1\] = nan is not finite"):
        p.run(GYRO, ACCEL, np.r_[0.1, np.nan, np.full(N - 2, 0.1)])
    assert p.pid is None  # nothing was started


def test_program_error_is_a_testbench_error_and_pickles():
    e = ProgramError("estimator 'mine': program ./x exited with status 3 after answering 1 of 2 samples")
    assert isinstance(e, BadInput) and e.exit_code == 2
    back = pickle.loads(pickle.dumps(e))
    assert type(back) is ProgramError and str(back) == str(e)
