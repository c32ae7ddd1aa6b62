"""The wire of the external-program protocol: records in, answers out, the checks on them.

The pure half of :mod:`testbench.evaluation.program_filter` (whose module docstring is the protocol's
specification): the constants, the error and warning classes, the input records with their ``t``,
their encoding, the parsing of text answers and the validation of quaternions -- and
:func:`kill_group`, which the filter's garbage-collection finaliser calls (it must not hold the filter).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess

import numpy as np
from numpy.typing import ArrayLike

from testbench.core.errors import TestbenchError

__all__ = [
    "PROTOCOLS",
    "NORM_TOLERANCE",
    "MAX_LINE_BYTES",
    "IN_FIELDS",
    "OUT_FIELDS",
    "RECORD_OUT",
    "ProgramError",
    "ProgramStderrWarning",
    "kill_group",
    "printable",
    "signal_name",
    "startup_problem",
    "input_records",
    "encode",
    "parse_text",
    "invalid_answer",
]

#: The two wire formats.
PROTOCOLS = ("text", "binary")
#: Default bound on ``|1 - |q||`` of an answer.
NORM_TOLERANCE = 1e-6
#: Longest accepted text output line (bytes, without its newline).
MAX_LINE_BYTES = 4096
#: Fields per input and per output sample.
IN_FIELDS, OUT_FIELDS = 7, 4
#: Bytes of one binary answer.
RECORD_OUT = 8 * OUT_FIELDS
_STDERR_QUOTE = 200  # characters of stderr quoted in a message


class ProgramError(TestbenchError):
    """An external program broke the protocol; ``str()`` is the one-line message (exit code 2)."""

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message

    def __reduce__(self) -> tuple[type, tuple[str]]:  # picklable across worker processes
        return (type(self), (self.message,))


class ProgramStderrWarning(UserWarning):
    """A program that succeeded wrote on stderr (the message is one line quoting its first line)."""


def kill_group(proc: subprocess.Popen[bytes], pidfd: list[int]) -> None:
    """SIGKILL ``proc``'s process group (while ``proc`` is unreaped, its pid cannot be reused), reap it,
    close its pipes and the pidfd. Safe to call twice; also the garbage-collection finaliser."""
    if proc.returncode is None:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        proc.wait()
    for pipe in (proc.stdin, proc.stdout, proc.stderr):
        if pipe is not None:
            try:
                pipe.close()
            except OSError:
                pass
    while pidfd:
        os.close(pidfd.pop())


def printable(line: str) -> str:
    """``line`` stripped, control characters replaced, at most :data:`_STDERR_QUOTE` characters."""
    s = "".join(c if c.isprintable() else "?" for c in line.strip())
    return s if len(s) <= _STDERR_QUOTE else s[: _STDERR_QUOTE - 3] + "..."


def signal_name(number: int) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:
        return "unknown"


def startup_problem(exe: str, cwd: str | None) -> str | None:
    """Why ``exe`` cannot be started from ``cwd`` (a message tail: ``" not found"``, ...), or None.

    A name with a slash is a path relative to ``cwd`` (as ``subprocess`` resolves it), any other
    name is looked up on ``PATH``."""
    if cwd is not None and not os.path.isdir(cwd):
        return f": working directory {cwd} does not exist"
    if os.sep in exe:
        path = exe if os.path.isabs(exe) else os.path.join(cwd or os.getcwd(), exe)
        if not os.path.isfile(path):
            return " not found"
        if not os.access(path, os.X_OK):
            return " is not executable"
    elif shutil.which(exe) is None:
        return " not found (no such program on PATH)"
    return None


def input_records(
    gyro: ArrayLike, accel: ArrayLike, dt: float | ArrayLike, t_last: float | None
) -> np.ndarray:
    """The (N, 7) little-endian float64 records ``t, gyro, accel`` of one chunk.

    ``t_last`` is the time of the previous chunk's last sample, None for the first chunk (then
    ``t_0 = 0`` and ``dt_0`` is not used). ``t_k = t_{k-1} + dt_k`` sequentially
    (``np.add.accumulate`` is a left-to-right loop), so chunked calls send the bits one call sends.

    Raises
    ------
    ValueError
        ``gyro``/``accel`` not both (N, 3), ``dt`` neither a scalar nor (N,), or not finite.
    """
    g = np.asarray(gyro, dtype=np.float64)
    a = np.asarray(accel, dtype=np.float64)
    if g.ndim != 2 or g.shape[1] != 3 or a.shape != g.shape:
        raise ValueError(f"gyro and accel must both be (N, 3), got {g.shape} and {a.shape}")
    n = g.shape[0]
    d = np.asarray(dt, dtype=np.float64)
    if d.ndim == 0:
        d = np.full(n, float(d))
    elif d.shape != (n,):
        raise ValueError(f"dt must be a scalar or an ({n},) array, got shape {d.shape}")
    bad = np.flatnonzero(~np.isfinite(d))
    if bad.size:
        raise ValueError(f"dt[{bad[0]}] = {float(d[bad[0]])!r} is not finite")
    rec = np.empty((n, IN_FIELDS), dtype="<f8")
    if n:
        steps = d.copy()
        if t_last is None:
            steps[0] = 0.0
        rec[:, 0] = np.add.accumulate(np.concatenate(([t_last or 0.0], steps)))[1:]
        rec[:, 1:4] = g
        rec[:, 4:7] = a
    return rec


def encode(rec: np.ndarray, protocol: str) -> bytes | memoryview:
    """The bytes of :func:`input_records`' records on the wire (text: ``repr`` of each number)."""
    if protocol == "binary":
        return memoryview(np.ascontiguousarray(rec, dtype="<f8")).cast("B")
    rows = rec.tolist()
    text = "".join(
        [f"{t!r},{gx!r},{gy!r},{gz!r},{ax!r},{ay!r},{az!r}\n" for t, gx, gy, gz, ax, ay, az in rows]
    )
    return text.encode("ascii")


def parse_text(data: bytes) -> np.ndarray | int:
    """The (n, 4) numbers of ``data`` (n complete lines), as Python's ``float`` reads them, or the
    0-based index of the first line that is not four such numbers."""
    lines = data.split(b"\n")[:-1]
    if all(line.count(b",") == OUT_FIELDS - 1 for line in lines):
        try:  # all at once; a bad number sends us to the line-by-line search for it
            flat = data.replace(b"\n", b",").split(b",")[:-1]
            return np.array(list(map(float, flat)), dtype=np.float64).reshape(-1, OUT_FIELDS)
        except ValueError:
            pass
    for i, line in enumerate(lines):
        parts = line.split(b",")
        try:
            if len(parts) != OUT_FIELDS:
                raise ValueError
            [float(p) for p in parts]
        except ValueError:
            return i
    raise AssertionError("unreachable: some line failed to parse")  # pragma: no cover


def invalid_answer(q: np.ndarray, t: np.ndarray, tolerance: float) -> tuple[int, str] | None:
    """``(row, problem)`` of the first answer that is not finite or not unit
    (``|1 - |q|| > tolerance``), None if all are good; ``t`` gives each row's time in the text."""
    norm = np.sqrt(np.einsum("ij,ij->i", q, q))  # NaN or inf for a row that is not finite
    bad = ~(np.abs(1.0 - norm) <= tolerance)
    if not bad.any():
        return None
    i = int(np.flatnonzero(bad)[0])
    if not np.isfinite(q[i]).all():
        return i, f"(t = {t[i]:g} s) is not a finite quaternion: " + ",".join(f"{v:g}" for v in q[i])
    return i, (
        f"(t = {t[i]:g} s) is not a unit quaternion: |q| = {float(norm[i])!r}"
        f" (tolerance |1 - |q|| <= {tolerance:g})"
    )
