"""External programs as estimators (software in the loop): the protocol and its runner.

A user's attitude filter can be any executable -- their firmware's C code compiled for the host, a
Rust or Julia binary, a script -- run by :class:`ProgramFilter`. This docstring is the contract
(``docs/program_protocol.md`` says the same for users).

Protocol
--------
The bench starts ``command`` (an argument list, no shell) once, on the first chunk of samples, and
keeps it running for the whole recording; the samples of every later chunk go to the same process,
so the program's state carries over exactly as in one batch run. Per input sample the program
answers with exactly one quaternion, in order. There is no header and no handshake: the first
byte on stdin is the first sample. The environment carries ``TESTBENCH_PROTOCOL`` (``text`` or
``binary``) and ``TESTBENCH_ESTIMATOR`` (the estimator's name), on top of the bench's own.

Input, per sample ``k``: ``t, gx, gy, gz, ax, ay, az``

* ``t`` (s): the time of sample ``k`` from the first sample, ``t_0 = 0``. The bench's ``dt_k`` is
  the step *ending* at sample ``k``, so ``t_k = t_{k-1} + dt_k``, the running float64 sum
  (carried across chunks; ``dt_0`` is not used, as the shipped filters ignore it too). ``dt`` is not
  sent: the program's step is ``t_k - t_{k-1}``, which float64 computes exactly (Sterbenz) and
  which is within half an ulp of ``t_k`` of the bench's ``dt_k`` (1e-14 s at ``t`` = 100 s).
* ``gx, gy, gz`` (rad/s): body rate; ``ax, ay, az`` (m/s^2): specific force (``+g`` on body z when
  level), in the bench's body frame; NaN/Inf samples are passed through as they are.

Output, per sample: ``qw, qx, qy, qz``, the program's attitude quaternion after that sample, in
*its own* convention (order, frame, direction): the estimator's declared conventions map it to the
bench's afterwards. It must be finite and unit: ``|1 - |q|| <= 1e-6`` (``norm_tolerance``; print
doubles with ``%.17g``, floats with ``%.9g``). The bench does not renormalise.

``text`` (the default): one ASCII line ``t,gx,gy,gz,ax,ay,az\\n`` in per sample, every number the
shortest decimal that reads back to the same float64 (Python's ``repr``: ``0.05``, ``-1e-05``,
``nan``, ``inf``; C's ``strtod`` reads them all). One line ``qw,qx,qy,qz`` out per sample: four
numbers Python's ``float`` reads (spaces around them and a ``\\r`` before the ``\\n`` allowed), at
most 4096 bytes.

``binary``: per sample one record of 7 little-endian IEEE-754 float64 in (56 bytes, the fields
above) and one of 4 out (32 bytes), no framing.

Answering: the bench sends a chunk and waits for its answers before it sends the next one, so a
program must **write (flush) the answers to every sample it has read before it blocks reading
more**. In C: ``setvbuf(stdout, NULL, _IOLBF, 0)`` for text; for binary, ``read(0, ...)`` what is
there, answer the complete records with one ``write(1, ...)``. A program that keeps its answers in a
stdio buffer is reported as not answering (a hang). Writes on stderr are free (logging): collected
up to ``max_stderr_bytes`` and never mixed into the bench's output.

End: after the last sample the bench closes stdin (:meth:`ProgramFilter.close`, or
``run(..., last=True)``); the program must then exit with status 0 within the remaining time limit,
having written nothing more.

Failures
--------
Each is a :class:`ProgramError` whose message is one line naming the estimator and the program,
what went wrong and where (answers received of samples sent, the line or record, its ``t``), plus
the first line of the program's stderr when it wrote any; the process (and its process group) is
killed first. The cases: program not found / not executable / not startable; killed by a signal
(a crash); a non-zero exit status; exiting or closing its output with too few answers; too many
answers; an unparsable line; a line longer than 4096 bytes; a record cut short; a NaN/Inf or
non-unit quaternion; no answer within the time limit (a hang, or answers held in a buffer); no
exit after the end of input; more than ``max_output_bytes`` on stdout. A program that succeeds but
wrote on stderr is not an error: :meth:`ProgramFilter.close` warns once
(:class:`ProgramStderrWarning`, one line with the first stderr line), and
:attr:`ProgramFilter.stderr_text` holds what was collected.

Time limit (``timeout_s``, default 60 s): the wall-clock time the bench spends *waiting for the
program* -- inside :meth:`~ProgramFilter.run` and :meth:`~ProgramFilter.close`, summed over the
whole recording. Time between chunks (the bench's own work, a ``--live`` stream's pacing) is not
counted, so the limit is on the program's own work and a hang is found at the latest ``timeout_s``
after it starts.

Lifetime: the program runs in its own session (process group), so a terminal's Ctrl-C reaches
only the bench, which then kills it; the group is killed with SIGKILL on any failure, on
:meth:`ProgramFilter.kill`, on ``KeyboardInterrupt`` inside a call, when the filter is garbage
collected and at interpreter exit (``weakref.finalize``); after a clean exit the group is killed
too, so a helper process the program left behind does not survive the bench either. (A bench
killed with SIGKILL itself cannot clean up: the program then sees end of input and a broken pipe.)

Running a program runs the user's code with the user's rights, like running their tests.

The wire-level pieces (records and their ``t``, encoding, parsing, the quaternion checks, the error
classes) are in :mod:`testbench.evaluation.program_wire`; this module runs the process.
"""

from __future__ import annotations

import fcntl
import math
import os
import select
import selectors
import signal
import subprocess
import time
import warnings
import weakref
from collections.abc import Mapping, Sequence
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from testbench.evaluation.program_wire import (
    IN_FIELDS,
    MAX_LINE_BYTES,
    NORM_TOLERANCE,
    OUT_FIELDS,
    PROTOCOLS,
    RECORD_OUT,
    ProgramError,
    ProgramStderrWarning,
    encode,
    input_records,
    invalid_answer,
    kill_group,
    parse_text,
    printable,
    signal_name,
    startup_problem,
)

__all__ = [
    "PROTOCOLS",
    "NORM_TOLERANCE",
    "MAX_LINE_BYTES",
    "ProgramError",
    "ProgramStderrWarning",
    "ProgramFilter",
]

_READ_BLOCK = 1 << 20
_WRITE_BLOCK = 1 << 20
_PIPE_SIZE = 1 << 20  # asked for with F_SETPIPE_SZ (Linux' unprivileged maximum by default)
_POLL_S = 0.05  # exit polling period when pidfd_open is not available


class ProgramFilter:
    """An external program as an attitude estimator, over the protocol of this module's docstring.

    Parameters
    ----------
    name : str
        The estimator's name (in every message).
    command : sequence of str
        Program and arguments, e.g. ``["./build/my_ahrs", "--gain", "0.1"]``; no shell. A first item
        with a slash is a path (relative to ``cwd``), otherwise it is looked up on ``PATH``.
    protocol : {"text", "binary"}, default "text"
    timeout_s : float, default 60
        Time limit (s) on the wall-clock time spent waiting for the program, summed over the run.
    cwd : str, optional
        Working directory of the program (default: the bench's).
    env : mapping, optional
        Extra environment variables for the program.
    max_stderr_bytes : int, default 65536
        Bytes of stderr kept (the rest is read and dropped, so the program never blocks on it).
    max_output_bytes : int, default 2**30
        Bound on all the program's stdout over the run (1 GiB: ~10 M text or 33 M binary answers).
    norm_tolerance : float, default 1e-6
        An answer with ``|1 - |q|| > norm_tolerance`` is an error.

    Raises
    ------
    ProgramError
        The program or the working directory does not exist, or the program is not executable.
    ValueError, TypeError
        Malformed arguments (a programming error, not the program's).

    Notes
    -----
    :meth:`run` feeds chunks, state carried; :meth:`close` (or ``with``) ends the run and checks the
    exit. Chunked runs give the same bits as one batch run (the same ``t`` bits are sent).
    """

    def __init__(
        self,
        name: str,
        command: Sequence[str],
        *,
        protocol: Literal["text", "binary"] = "text",
        timeout_s: float = 60.0,
        cwd: str | os.PathLike[str] | None = None,
        env: Mapping[str, str] | None = None,
        max_stderr_bytes: int = 1 << 16,
        max_output_bytes: int = 1 << 30,
        norm_tolerance: float = NORM_TOLERANCE,
    ) -> None:
        if isinstance(command, (str, bytes)) or not command or not all(isinstance(c, str) for c in command):
            raise TypeError(f"command must be a non-empty list of strings, got {command!r}")
        if protocol not in PROTOCOLS:
            raise ValueError(f"protocol must be one of {PROTOCOLS}, got {protocol!r}")
        if not (isinstance(timeout_s, (int, float)) and 0 < timeout_s < math.inf):
            raise ValueError(f"timeout_s must be a positive number of seconds, got {timeout_s!r}")
        for key, value in (("max_stderr_bytes", max_stderr_bytes), ("max_output_bytes", max_output_bytes)):
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise ValueError(f"{key} must be a non-negative integer, got {value!r}")
        if not (isinstance(norm_tolerance, (int, float)) and 0 <= norm_tolerance < math.inf):
            raise ValueError(f"norm_tolerance must be a non-negative number, got {norm_tolerance!r}")
        self.name = name
        self.command = [str(c) for c in command]
        self.protocol = protocol
        self.timeout_s = float(timeout_s)
        self.cwd = None if cwd is None else os.fspath(cwd)
        self.norm_tolerance = float(norm_tolerance)
        self._env = dict(env or {})
        self._max_stderr = max_stderr_bytes
        self._max_output = max_output_bytes
        self._prefix = f"estimator {name!r}: program {self.command[0]}"
        self._stopped = f"{self._prefix} was stopped by the bench"
        problem = startup_problem(self.command[0], self.cwd)
        if problem is not None:
            raise ProgramError(f"{self._prefix}{problem}")
        self._proc: subprocess.Popen[bytes] | None = None
        self._pidfd: list[int] = []  # [fd] when pidfd_open works (a list, shared with the finaliser)
        self._sel: selectors.BaseSelector | None = None
        self._finalizer: weakref.finalize | None = None
        self._sent = 0  # samples given to the program
        self._answered = 0  # answers received and accepted
        self._t = 0.0  # time of the last sample sent
        self._spent = 0.0  # seconds spent waiting for the program
        self._output_total = 0  # stdout bytes over the run
        self._stdin_open = False
        self._stdout_open = False
        self._exited = False
        self._stderr = bytearray()
        self._stderr_total = 0
        self._failed: str | None = None
        self._closed = False
        self._buf = bytearray()  # stdout bytes of the current exchange
        self._end: int | None = None  # end of the expected answers in _buf, once all are there
        self._lines = 0  # newlines counted in _buf before _end is known (text)

    # ------------------------------------------------------------------ public state
    @property
    def pid(self) -> int | None:
        """Process id of the program (None before the first :meth:`run`)."""
        return None if self._proc is None else self._proc.pid

    @property
    def returncode(self) -> int | None:
        """Exit status once reaped (negative: killed by that signal), else None."""
        return None if self._proc is None else self._proc.returncode

    @property
    def stderr_text(self) -> str:
        """What the program wrote on stderr (the first ``max_stderr_bytes``, decoded as UTF-8)."""
        return self._stderr.decode("utf-8", errors="replace")

    @property
    def stderr_bytes(self) -> int:
        """How many bytes the program wrote on stderr in all (kept or dropped)."""
        return self._stderr_total

    @property
    def samples_sent(self) -> int:
        """Samples given to the program so far (all chunks)."""
        return self._sent

    # ------------------------------------------------------------------ context manager
    def __enter__(self) -> ProgramFilter:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is None:
            self.close()
        else:
            self.kill()

    # ------------------------------------------------------------------ start
    def _start(self) -> None:
        env = dict(os.environ)
        env.update(self._env)
        env["TESTBENCH_PROTOCOL"] = self.protocol
        env["TESTBENCH_ESTIMATOR"] = self.name
        try:
            proc = subprocess.Popen(
                self.command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                cwd=self.cwd, env=env, bufsize=0, close_fds=True, start_new_session=True,
            )  # fmt: skip
        except FileNotFoundError:
            self._fail_early("not found")
        except PermissionError:
            self._fail_early("is not executable")
        except OSError as exc:
            self._fail_early(f"could not be started: {exc.strerror or exc}")
        self._proc = proc
        self._finalizer = weakref.finalize(self, kill_group, proc, self._pidfd)
        try:
            self._pidfd.append(os.pidfd_open(proc.pid))
        except (AttributeError, OSError):
            pass  # no pidfd: the exit is polled
        assert proc.stdin is not None and proc.stdout is not None and proc.stderr is not None
        for pipe in (proc.stdin, proc.stdout, proc.stderr):
            os.set_blocking(pipe.fileno(), False)
        for pipe in (proc.stdin, proc.stdout):
            try:
                fcntl.fcntl(pipe.fileno(), fcntl.F_SETPIPE_SZ, _PIPE_SIZE)
            except (AttributeError, OSError):
                pass  # the default 64 kB pipe works too, only with more system calls
        sel = selectors.DefaultSelector()
        sel.register(proc.stdout.fileno(), selectors.EVENT_READ, "out")
        sel.register(proc.stderr.fileno(), selectors.EVENT_READ, "err")
        if self._pidfd:
            sel.register(self._pidfd[0], selectors.EVENT_READ, "exit")
        self._sel = sel
        self._stdin_open = self._stdout_open = True

    def _fail_early(self, problem: str) -> None:
        self._abort(f"{self._prefix} {problem}")
        raise ProgramError(f"{self._prefix} {problem}")

    # ------------------------------------------------------------------ the run
    def run(
        self, gyro: ArrayLike, accel: ArrayLike, dt: float | ArrayLike, *, last: bool = False
    ) -> np.ndarray:
        """Feed one chunk of samples; returns the program's (N, 4) answers exactly as it wrote them.

        Parameters
        ----------
        gyro, accel : array_like (N, 3)
            Body rate (rad/s) and specific force (m/s^2).
        dt : float or array_like (N,)
            Step ending at each sample (s), finite; becomes ``t`` (module docstring).
        last : bool, default False
            This is the last chunk: the program's input is closed after it and its exit checked, as
            :meth:`close` does (answers missing at the end are then reported as too few, not as a
            time-out).

        Raises
        ------
        ProgramError
            The program broke the protocol (the process is killed; later calls raise it again).
        """
        self._check_usable()
        rec = input_records(gyro, accel, dt, self._t if self._sent else None)
        n = rec.shape[0]
        if n == 0 and (not last or self._proc is None):
            if last:
                self._closed = True  # a run of no samples: nothing to start
            return np.empty((0, OUT_FIELDS))
        try:
            if self._proc is None:
                self._start()
            out = self._exchange(encode(rec, self.protocol), rec, last)
        except ProgramError:
            raise
        except BaseException:  # KeyboardInterrupt, MemoryError, a bug: the child must not survive
            self._abort(self._stopped)
            raise
        if last:
            self._finish()
        return out

    def close(self) -> None:
        """End the run: close the program's input, expect nothing more on its output and a clean exit
        (status 0) within the time limit. Warns (:class:`ProgramStderrWarning`) if it wrote on stderr.

        Raises
        ------
        ProgramError
            Extra output, a non-zero status or a signal, no exit in time (the process is killed).
        """
        if self._closed:
            if self._failed is not None:
                raise ProgramError(self._failed)
            return
        if self._proc is None:
            self._closed = True
            return
        try:
            self._exchange(b"", np.empty((0, IN_FIELDS)), True)
        except ProgramError:
            raise
        except BaseException:
            self._abort(self._stopped)
            raise
        self._finish()

    def kill(self) -> None:
        """Kill the program (and its process group) now, without checks; idempotent."""
        if self._proc is not None:
            kill_group(self._proc, self._pidfd)
        if self._sel is not None:
            self._sel.close()
            self._sel = None
        self._stdin_open = self._stdout_open = False
        self._closed = True

    def _reap(self) -> None:
        """SIGKILL the group (what is left of it, if the program has exited) and reap the program;
        the pipes stay open for reading what is left in them."""
        proc = self._proc
        if proc is not None and proc.returncode is None:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            proc.wait()

    def _check_usable(self) -> None:
        if self._failed is not None:
            raise ProgramError(self._failed)
        if self._closed:
            raise ProgramError(f"{self._prefix}: the run is closed")

    def _finish(self) -> None:
        """After a clean exit: kill what is left of the group, reap, warn about stderr."""
        self.kill()
        if self._stderr_total:
            first, more = self._stderr_summary()
            warnings.warn(
                ProgramStderrWarning(
                    f"{self._prefix} wrote {self._stderr_total} bytes on stderr: {first!r}"
                    + (f" (+{more} more lines)" if more else "")
                ),
                stacklevel=3,
            )

    # ------------------------------------------------------------------ failures
    def _stderr_summary(self) -> tuple[str, int]:
        lines = [ln for ln in self.stderr_text.splitlines() if ln.strip()]
        if not lines:
            return "", 0
        return printable(lines[0]), len(lines) - 1

    def _abort(self, message: str) -> None:
        if self._failed is None:
            self._failed = message
        self.kill()

    def _fail(self, problem: str) -> None:
        """Kill the program, then raise the one-line error ``<prefix> <problem>[; stderr: ...]``.

        The group is killed and reaped first; what the program wrote on stderr before it died is still
        in the pipe and is read before the pipes are closed."""
        self._reap()
        self._drain_stderr()
        self.kill()
        first, more = self._stderr_summary()
        message = f"{self._prefix} {problem}"
        if first:
            message += f"; stderr: {first}" + (f" (+{more} more lines)" if more else "")
        self._failed = message
        raise ProgramError(message)

    def _progress(self) -> str:
        return f"after answering {self._answered} of {self._sent} samples"

    def _exit_problem(self) -> str:
        """Why an exited program failed, from its status (it is reaped here)."""
        assert self._proc is not None
        self._reap()
        rc = self._proc.returncode
        if rc is not None and rc < 0:
            return f"was killed by signal {-rc} ({signal_name(-rc)}) {self._progress()}"
        if rc:
            return f"exited with status {rc} {self._progress()}"
        unit = "lines" if self.protocol == "text" else "records"
        cut = ""
        if self._end is None:
            tail = (
                len(self._buf) % RECORD_OUT
                if self.protocol == "binary"
                else len(self._buf) - (self._buf.rfind(b"\n") + 1)
            )
            if tail:
                cut = f"; its output ends inside an answer ({tail} bytes)"
        return f"exited {self._progress()} (too few output {unit}: one per input sample{cut})"

    # ------------------------------------------------------------------ I/O
    def _exchange(self, payload: bytes | memoryview, rec: np.ndarray, last: bool) -> np.ndarray:
        """Write ``payload``; collect the answers to its ``len(rec)`` samples; with ``last`` also close
        the input and wait for the exit. Returns the validated answers."""
        n = rec.shape[0]
        assert self._proc is not None
        base = self._answered
        if not self._exited:
            self._expect_silence()  # everything sent so far is answered: nothing may be pending
        self._sent += n
        if n:
            self._t = float(rec[-1, 0])
        self._buf = bytearray()
        self._lines = 0
        self._end = 0 if n == 0 else None
        if self._exited:  # it left after answering the previous chunk
            if n:
                self._fail(self._exit_problem())
            return self._answers(rec, base, last)
        sel = self._sel
        assert sel is not None and self._proc.stdin is not None
        view = memoryview(payload)
        pos = 0
        stdin_fd = self._proc.stdin.fileno() if self._stdin_open else -1
        if self._stdin_open and len(view):
            sel.register(stdin_fd, selectors.EVENT_WRITE, "in")
        elif last:
            self._close_stdin()
        started = time.monotonic()
        deadline = started + (self.timeout_s - self._spent)
        try:
            while True:
                if self._end is not None and not last and (pos >= len(view) or not self._stdin_open):
                    break
                if self._exited or self._poll_exit():
                    self._drain()
                    break
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    self._answered = base + self._answers_in_buffer(n)
                    if self._end is not None:
                        limit = f"within the time limit of {self.timeout_s:g} s"
                        self._fail(f"did not exit {limit} after the end of its input")
                    self._fail(
                        f"gave no answer within the time limit of {self.timeout_s:g} s {self._progress()}"
                        " (hung, or not flushing its output after each answer)"
                    )
                for key, _ in sel.select(remaining if self._pidfd else min(remaining, _POLL_S)):
                    if key.data == "in":
                        try:
                            pos += os.write(stdin_fd, view[pos : pos + _WRITE_BLOCK])
                        except BlockingIOError:
                            pass
                        except BrokenPipeError:  # it stopped reading: its exit tells why
                            pos = len(view)
                            self._close_stdin()
                        else:
                            if pos >= len(view):
                                sel.unregister(stdin_fd)
                                if last:
                                    self._close_stdin()
                    elif key.data == "out":
                        self._read_stdout(base)
                    elif key.data == "err":
                        self._read_stderr()
                    else:
                        self._exited = True
        finally:
            self._spent += time.monotonic() - started
            if self._sel is not None and stdin_fd in self._sel.get_map():
                self._sel.unregister(stdin_fd)
        return self._answers(rec, base, last)

    def _expect_silence(self) -> None:
        """Before a chunk: any output waiting now answers no sample (all earlier ones are answered)."""
        self._buf = bytearray()
        self._end = 0
        if self._stdout_open:
            self._read_stdout(self._answered)

    def _answers_in_buffer(self, n: int) -> int:
        """Complete answers of the current exchange (of ``n`` expected) received so far."""
        if self._end is not None:
            return n
        if self.protocol == "binary":
            return len(self._buf) // RECORD_OUT
        return self._lines

    def _answers(self, rec: np.ndarray, base: int, last: bool) -> np.ndarray:
        """Check the counts and the exit, parse and validate the answers of this exchange."""
        n = rec.shape[0]
        self._answered = base + self._answers_in_buffer(n)
        if self._exited or last:
            self._reap()  # the status is known now (and nothing of its group is left)
            assert self._proc is not None
            if self._proc.returncode or self._end is None:
                self._fail(self._exit_problem())
            if self.protocol == "binary" and len(self._buf) > (self._end or 0):
                self._too_many()
        assert self._end is not None
        if self.protocol == "text":
            q = self._parse(bytes(self._buf[: self._end]), base)
        else:  # one copy out of the read buffer, native float64
            wire = np.frombuffer(self._buf, "<f8", count=self._end // 8)
            q = wire.reshape(-1, OUT_FIELDS).astype(np.float64)
        self._validate(q, rec, base)
        return q

    def _parse(self, data: bytes, base: int) -> np.ndarray:
        parsed = parse_text(data)
        if isinstance(parsed, int):
            line = data.split(b"\n")[parsed].decode("utf-8", errors="replace")
            self._fail(f"output line {base + parsed + 1} is not 'qw,qx,qy,qz': {printable(line)!r}")
        return parsed

    def _validate(self, q: np.ndarray, rec: np.ndarray, base: int) -> None:
        bad = invalid_answer(q, rec[:, 0], self.norm_tolerance)
        if bad is not None:
            unit = "line" if self.protocol == "text" else "record"
            self._fail(f"output {unit} {base + bad[0] + 1} {bad[1]}")

    def _close_stdin(self) -> None:
        proc = self._proc
        if self._stdin_open and proc is not None and proc.stdin is not None:
            self._stdin_open = False
            fd = proc.stdin.fileno()
            if self._sel is not None and fd in self._sel.get_map():
                self._sel.unregister(fd)
            try:
                proc.stdin.close()
            except BrokenPipeError:
                pass

    def _poll_exit(self) -> bool:
        """Whether the program has exited (not reaped: ``WNOWAIT`` keeps its pid and group)."""
        if self._exited:
            return True
        assert self._proc is not None
        if self._proc.returncode is not None:
            self._exited = True
        elif self._pidfd:
            self._exited = bool(select.select([self._pidfd[0]], [], [], 0)[0])
        else:
            info = os.waitid(os.P_PID, self._proc.pid, os.WEXITED | os.WNOHANG | os.WNOWAIT)
            self._exited = info is not None and info.si_pid == self._proc.pid
        return self._exited

    def _drain(self) -> None:
        """Read what the exited program left in its pipes (non-blocking)."""
        while self._stdout_open and self._read_stdout(self._answered):
            pass
        self._drain_stderr()

    def _read_stdout(self, base: int) -> bool:
        """One read of stdout into the exchange's buffer; False when nothing was there or at EOF."""
        assert self._proc is not None and self._proc.stdout is not None and self._sel is not None
        fd = self._proc.stdout.fileno()
        try:
            data = os.read(fd, _READ_BLOCK)
        except BlockingIOError:
            return False
        if not data:
            self._stdout_open = False
            self._sel.unregister(fd)
            return False
        self._output_total += len(data)
        if self._output_total > self._max_output:
            self._fail(f"wrote more than {self._max_output} bytes on its output (max_output_bytes)")
        n = self._sent - base
        if self._end is not None:
            self._too_many()
        start = len(self._buf)
        self._buf += data
        if self.protocol == "binary":
            if len(self._buf) >= n * RECORD_OUT:
                self._end = n * RECORD_OUT
                if len(self._buf) > self._end:
                    self._too_many()
            return True
        count = data.count(b"\n")
        if self._lines + count >= n:
            p = -1
            for _ in range(n - self._lines):
                p = data.index(b"\n", p + 1)
            self._end = start + p + 1
            self._lines = n
            if len(self._buf) > self._end:
                self._too_many()
        else:
            self._lines += count
            tail = len(self._buf) - (self._buf.rfind(b"\n") + 1)
            if tail > MAX_LINE_BYTES:
                self._fail(f"output line {base + self._lines + 1} is longer than {MAX_LINE_BYTES} bytes")
        return True

    def _too_many(self) -> None:
        self._answered = self._sent
        unit = "lines" if self.protocol == "text" else "records"
        self._fail(
            f"wrote more than {self._sent} output {unit} for the {self._sent} samples it was sent"
            f" (too many {unit}: one per sample)"
        )

    def _drain_stderr(self) -> None:
        while self._sel is not None and self._read_stderr():
            pass

    def _read_stderr(self) -> bool:
        assert self._proc is not None and self._proc.stderr is not None and self._sel is not None
        fd = self._proc.stderr.fileno()
        if fd not in self._sel.get_map():
            return False
        try:
            data = os.read(fd, _READ_BLOCK)
        except BlockingIOError:
            return False
        if not data:
            self._sel.unregister(fd)
            return False
        self._stderr_total += len(data)
        room = self._max_stderr - len(self._stderr)
        if room > 0:
            self._stderr += data[:room]
        return True
