"""Every file the tool writes goes through here: the --force rule, temp file + rename, the file mode.

Rules (one home for each):

- **Refuse to overwrite.** :func:`refuse_existing` raises :class:`OutputExistsError` (exit 2) naming
  the first planned output that already exists, unless ``force``; callers plan *all* their outputs
  first and check them together, so nothing is written when one of them is in the way.
- **Never a partial file.** :func:`atomic_file` / :func:`atomic_write` write a temporary file beside
  the target and ``os.replace`` it onto the target only when complete; on any failure (or a signal
  turned into an exception) the temporary file is removed and the target is untouched.
- **Ordinary permissions.** Temporary files are created with ``0o666`` filtered by the process umask,
  like any file ``open(path, "w")`` makes (``tempfile.mkstemp`` would give ``0o600``).
- **One output-target rule** (:func:`claim_output`, taken by the command line for every ``--out``
  before the command runs, and :func:`check_target` / :func:`check_tree` for every member):
  ``--out`` is never a symbolic link; no output is, contains or lies inside one of the command's
  inputs (:func:`note_input`: the command line's input arguments and every file read through
  :func:`read_bounded`), ``--force`` included; one ``--out`` is held by one command at a time (an
  ``flock`` on ``.<name>.testbench.lock`` beside the target, removed on exit; a lock file left by a
  killed process holds no lock and is reused).
"""

from __future__ import annotations

import errno
import fcntl
import os
import secrets
import shutil
import stat
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO

from testbench.core.errors import TestbenchError

#: Suffix of the temporary files written beside a target (``.<name>.<pid>.<hex>.partial``).
PARTIAL_SUFFIX = ".partial"


class OutputExistsError(TestbenchError, FileExistsError):
    """A planned output exists and overwriting was not asked for (``force=True`` / ``--force``)."""

    def __init__(self, path: Path, what: str = "") -> None:
        self.path = Path(path)
        self.what = what
        Exception.__init__(self, str(self))

    def __str__(self) -> str:
        hint = f"use --force to replace {self.what}" if self.what else "use --force to replace it"
        return f"{self.path}: already exists ({hint})"

    def __reduce__(self) -> tuple[type, tuple[Path, str]]:  # picklable across worker processes
        return (type(self), (self.path, self.what))


def refuse_existing(paths: Iterable[str | os.PathLike[str]], force: bool, what: str = "") -> None:
    """Raise :class:`OutputExistsError` for the first of ``paths`` that exists, unless ``force``.

    Parameters
    ----------
    paths : iterable of path
        Every output the command plans to write.
    force : bool
        ``--force``: replacing is allowed.
    what : str
        What is replaced, for the hint (``"the run"``, ``"the sweep"``); default "it".
    """
    paths = [Path(p) for p in paths]
    for path in paths:  # even with --force: never replace a link, a device, a directory or an input
        check_target(path)
    if force:
        return
    for path in paths:
        if path.exists() or path.is_symlink():
            raise OutputExistsError(path, what)


def check_target(path: str | os.PathLike[str], *, directory: bool = False) -> None:
    """Refuse an output target that exists and is not what we write (exit 2, one line).

    A file target must be absent or a regular file; a directory target (``directory=True``) absent
    or a real directory. Symbolic links (dangling ones too), devices, FIFOs and sockets are never
    replaced or written through.
    """
    p = Path(path)
    check_not_input(p)
    try:
        st = os.lstat(p)
    except FileNotFoundError:
        return
    except (OSError, ValueError) as exc:  # a name too long, a NUL, a file where a directory should be
        shown = repr(str(p)[:120])
        raise TestbenchError(
            f"{shown}: cannot be an output ({getattr(exc, 'strerror', None) or exc})"
        ) from None
    if stat.S_ISLNK(st.st_mode):
        raise TestbenchError(f"{p}: is a symbolic link; refusing to write through or replace it")
    if directory:
        if not stat.S_ISDIR(st.st_mode):
            raise TestbenchError(f"{p}: exists and is not a directory (an output directory is expected)")
        return
    if stat.S_ISDIR(st.st_mode):
        raise TestbenchError(f"{p}: is a directory, expected a file (or nothing) there")
    if not stat.S_ISREG(st.st_mode):
        raise TestbenchError(f"{p}: is not a regular file (a device, FIFO or socket); refusing to replace it")


#: The inputs of the command in progress: (resolved path, (st_dev, st_ino) or None, is a directory).
_INPUTS: list[tuple[Path, tuple[int, int] | None, bool]] = []


def note_input(path: str | os.PathLike[str]) -> None:
    """Record ``path`` as an input of the command in progress: no output may be, contain or replace it.

    A path that does not exist (a preset name, a topic) is ignored; a symbolic link counts as its target.
    """
    try:
        p = Path(path)
        st = os.stat(p)
        resolved = p.resolve()
    except (OSError, ValueError, RuntimeError):
        return
    entry = (resolved, (st.st_dev, st.st_ino), stat.S_ISDIR(st.st_mode))
    if entry not in _INPUTS:
        _INPUTS.append(entry)


@contextmanager
def inputs_scope() -> Iterator[None]:
    """The inputs noted inside the block are forgotten at its end (one command line, one set)."""
    saved = list(_INPUTS)
    try:
        yield
    finally:
        _INPUTS[:] = saved


def _identity(p: Path) -> tuple[Path, tuple[int, int] | None]:
    try:
        resolved = p.parent.resolve() / p.name
    except (OSError, ValueError, RuntimeError):
        resolved = Path(os.path.abspath(p))
    try:
        st = os.stat(p)
        return resolved, (st.st_dev, st.st_ino)
    except (OSError, ValueError):
        return resolved, None


def check_not_input(path: str | os.PathLike[str], *, tree: bool = False) -> None:
    """Refuse an output ``path`` that is one of the noted inputs or lies inside an input directory.

    ``tree``: ``path`` is a directory the command replaces or fills (``figures/``), so it must not
    contain an input either. Hard links count (same device and inode). Raises
    :class:`~testbench.core.errors.TestbenchError` (exit 2), ``--force`` or not.
    """
    if not _INPUTS:
        return
    p = Path(path)
    resolved, ident = _identity(p)
    for inp, inp_ident, is_dir in _INPUTS:
        same = resolved == inp or (ident is not None and ident == inp_ident)
        if same:
            raise TestbenchError(f"{p}: is one of this command's inputs; refusing to write over it")
        if is_dir and resolved.is_relative_to(inp):
            raise TestbenchError(f"{p}: lies inside the input {inp}; refusing to write into an input")
        if tree and inp.is_relative_to(resolved):
            raise TestbenchError(f"{p}: contains the input {inp}; refusing to replace it")


def check_tree(path: str | os.PathLike[str]) -> None:
    """A directory member the command replaces or fills (``figures/``): absent or a real directory,
    no symbolic link, holding no input (:func:`check_not_input` with ``tree=True``)."""
    check_not_input(path, tree=True)
    check_target(path, directory=True)


def check_dir_output(
    out_dir: str | os.PathLike[str],
    files: Iterable[str],
    force: bool,
    what: str = "",
    trees: Iterable[str] = (),
) -> None:
    """The checks of a directory output (``run``, ``report``, ``process``, ``allan``, ``sweep``, ``map``).

    ``out_dir`` absent or a real directory (not a link, not inside an input); each of ``trees`` (a
    member directory such as ``figures``) a real directory holding no input; each of ``files`` inside
    ``out_dir``, not an input, and refused if it exists unless ``force`` (:func:`refuse_existing`).
    """
    out = Path(out_dir)
    check_target(out, directory=True)
    for name in trees:
        check_tree(out / name)
    names = list(files)
    for name in names:
        check_inside(out, out / name)
    refuse_existing([out / n for n in names], force, what)


def check_file_output(path: str | os.PathLike[str], force: bool, what: str = "") -> None:
    """The checks of a file output (``simulate``, ``rerun``, ``kalibr``): absent or a regular file, not
    an input, refused if it exists unless ``force``; its directory exists and is a real directory."""
    out = Path(path)
    refuse_existing([out], force, what)
    check_target(out.parent, directory=True)
    if not out.parent.is_dir():
        raise TestbenchError(f"{out.parent}: output directory does not exist")


#: Name of the lock file beside an output target (``.<name>.testbench.lock``).
LOCK_SUFFIX = ".testbench.lock"


def _lock_file(target: Path) -> Path | None:
    """Where the lock of ``target`` lives: beside the topmost path component the command would
    create; None when a component on the way is not a directory (the command's checks refuse it)."""
    p = Path(os.path.abspath(target))
    child, parent = p, p.parent
    while not os.path.lexists(parent) and parent != parent.parent:
        child, parent = parent, parent.parent
    if not parent.is_dir():
        return None
    return parent.resolve() / f".{child.name}{LOCK_SUFFIX}"


def _try_lock(lock: Path, target: Path) -> int:
    """Open ``lock`` and take its ``flock`` (non-blocking); the descriptor, holding the lock."""
    flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
    while True:
        fd = os.open(lock, flags, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            try:
                holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
            except OSError:
                holder = ""
            os.close(fd)
            who = f" (pid {holder})" if holder.isdigit() else ""
            raise TestbenchError(
                f"{target}: another testbench command{who} is writing this output; "
                "wait for it to finish or choose another --out"
            ) from None
        except BaseException:
            os.close(fd)
            raise
        try:  # the holder before us may have removed the file after we opened it: lock the new one
            now = os.stat(lock, follow_symlinks=False)
        except FileNotFoundError:
            os.close(fd)
            continue
        mine = os.fstat(fd)
        if (now.st_dev, now.st_ino) != (mine.st_dev, mine.st_ino):
            os.close(fd)
            continue
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        return fd


@contextmanager
def claim_output(target: str | os.PathLike[str]) -> Iterator[None]:
    """Hold the output target ``target`` (an ``--out``) for the duration of the block.

    Refuses (exit 2, one line), ``--force`` or not: a symbolic link (dangling ones too), a target that
    is or lies inside one of the noted inputs (:func:`note_input`), and a target another command
    holds. The lock is an ``flock`` on ``.<name>.testbench.lock`` in the target's directory (the
    topmost directory the command would create, if the parent is missing), so two commands on one
    ``--out`` cannot both succeed; the kernel drops it when the process ends, however it ends, so a
    lock file left by a killed process is simply taken over. The file is removed on the way out. A
    directory where no lock file can be created (read-only, a name too long) goes without one.

    When the block raises, the directories the command made for the target (it and its missing
    parents, as they were absent before) are removed if they are still empty: a command refused or
    failed half-way (a CSV that changed while it was read) leaves nothing behind.
    """
    p = Path(target)
    try:
        st = os.lstat(p)
    except OSError:  # absent, or a path the command's own checks name (a file as a directory)
        st = None
    except ValueError as exc:  # a NUL in the name
        raise TestbenchError(f"{str(p)[:120]!r}: cannot be an output ({exc})") from None
    if st is not None and stat.S_ISLNK(st.st_mode):
        raise TestbenchError(f"{p}: is a symbolic link; refusing to write through or replace it")
    if st is not None and not (stat.S_ISREG(st.st_mode) or stat.S_ISDIR(st.st_mode)):
        raise TestbenchError(f"{p}: is not a regular file (a device, FIFO or socket); refusing to replace it")
    check_not_input(p)
    lock = _lock_file(p)
    try:
        fd: int | None = None if lock is None else _try_lock(lock, p)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise TestbenchError(f"{lock}: is a symbolic link; refusing to use it as a lock") from None
        # no lock file can be made there (read-only, a name too long, a file as a directory): the
        # command's own checks and writes then fail with their own message, or succeed alone
        fd = None
    missing = []  # the target and its missing parents, deepest first: the command would create them
    q = p
    while not os.path.lexists(q) and q != q.parent:
        missing.append(q)
        q = q.parent
    try:
        yield
    except BaseException:
        for d in missing:  # a failed command leaves no empty directory it made (no partial output)
            try:
                os.rmdir(d)
            except OSError:
                break  # not empty (an interrupted run keeps what is complete), or not a directory
        raise
    finally:
        if fd is not None and lock is not None:
            try:
                os.unlink(lock)  # while still holding it: a waiter re-checks the inode (_try_lock)
            except OSError:
                pass
            os.close(fd)


def check_inside(root: str | os.PathLike[str], path: str | os.PathLike[str]) -> Path:
    """Return ``path`` if it lands inside the output directory ``root`` (after resolving links), else raise.

    The one check that every output name taken from a config or a file passes: it cannot climb out
    of ``--out`` (``..``, an absolute path, a symbolic link on the way).
    """
    base = Path(root).resolve()
    target = Path(path)
    resolved = target.parent.resolve() / target.name
    if target.name in ("", ".", "..") or not resolved.is_relative_to(base):
        raise TestbenchError(f"{target}: lands outside the output directory {root}; refusing to write it")
    return target


#: Largest text input read whole (config TOML, CSV profile, imu.yaml): 16 MiB.
MAX_TEXT_BYTES = 16 << 20


def read_bounded(path: str | os.PathLike[str], limit: int = MAX_TEXT_BYTES, what: str = "file") -> bytes:
    """Read a regular file of at most ``limit`` bytes (an endless device or a huge file is refused).

    Raises
    ------
    TestbenchError
        Naming the path: missing, unreadable, not a regular file, or larger than ``limit``. The
        message never quotes the file's content.
    """
    p = Path(path)
    note_input(p)
    try:
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except FileNotFoundError:
        raise TestbenchError(f"cannot read {what} {str(p)!r}: no such file") from None
    except OSError as exc:
        raise TestbenchError(f"cannot read {what} {str(p)!r}: {exc.strerror or exc}") from None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):
        os.close(fd)
        raise TestbenchError(f"cannot read {what} {str(p)!r}: not a regular file")
    with os.fdopen(fd, "rb") as fh:
        if st.st_size > limit:
            raise TestbenchError(f"cannot read {what} {str(p)!r}: larger than {limit >> 20} MiB")
        try:
            data = fh.read(limit + 1)
        except OSError as exc:
            raise TestbenchError(f"cannot read {what} {str(p)!r}: {exc.strerror or exc}") from None
    if len(data) > limit:
        raise TestbenchError(f"cannot read {what} {str(p)!r}: larger than {limit >> 20} MiB")
    return data


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return True
    return True


def clean_stale_partials(directory: str | os.PathLike[str]) -> list[Path]:
    """Delete temporary files and staging directories left by a killed run in ``directory``.

    Only names this module makes (``.<name>.<pid>.<hex>.partial``, ``.staging.<pid>.<hex>.partial``)
    whose process is gone are removed; a live writer's files are left alone. Returns what was removed.
    """
    d = Path(directory)
    removed: list[Path] = []
    try:
        entries = list(os.scandir(d))
    except OSError:
        return removed
    for entry in entries:
        name = entry.name
        if not (name.startswith(".") and name.endswith(PARTIAL_SUFFIX)):
            continue
        parts = name[: -len(PARTIAL_SUFFIX)].split(".")
        if len(parts) < 4 or not parts[-2].isdigit() or len(parts[-1]) != 8:
            continue
        if _pid_alive(int(parts[-2])):
            continue
        p = Path(entry.path)
        try:
            if entry.is_dir(follow_symlinks=False):
                shutil.rmtree(p)
            else:
                p.unlink()
            removed.append(p)
        except OSError:
            pass
    return removed


def create_temp_beside(path: str | os.PathLike[str]) -> tuple[Path, BinaryIO]:
    """Create a new, empty temporary file beside ``path`` (mode from the umask), opened for writing.

    Returns
    -------
    (Path, file)
        The temporary path and its binary file object (1 MiB buffer); the caller closes it and either
        renames it onto the target (:func:`commit_temp`) or deletes it.
    """
    target = Path(path)
    check_target(target)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.{secrets.token_hex(4)}{PARTIAL_SUFFIX}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    return tmp, os.fdopen(fd, "wb", buffering=1 << 20)


def commit_temp(tmp: Path, fh: BinaryIO, path: str | os.PathLike[str]) -> Path:
    """Flush, fsync and close ``fh``, then rename ``tmp`` onto ``path`` (atomic on one file system)."""
    fh.flush()
    os.fsync(fh.fileno())
    fh.close()
    check_target(path)
    os.replace(tmp, path)
    return Path(path)


def discard_temp(tmp: Path | None, fh: BinaryIO | None) -> None:
    """Close ``fh`` (ignoring errors) and delete ``tmp`` if it exists."""
    if fh is not None:
        try:
            fh.close()
        except OSError:
            pass
    if tmp is not None:
        tmp.unlink(missing_ok=True)


@contextmanager
def atomic_file(path: str | os.PathLike[str]) -> Iterator[BinaryIO]:
    """Context manager: a binary file that appears at ``path`` only if the block completes.

    Examples
    --------
    >>> with atomic_file(out / "metrics.json") as fh:  # doctest: +SKIP
    ...     fh.write(data)
    """
    tmp, fh = create_temp_beside(path)
    try:
        yield fh
        commit_temp(tmp, fh, path)
    except OSError as exc:
        discard_temp(tmp, fh)
        raise with_path(exc, path) from None
    except BaseException:
        discard_temp(tmp, fh)
        raise


def with_path(exc: OSError, path: str | os.PathLike[str]) -> OSError:
    """``exc`` naming ``path`` if it names no file (a failed ``write``: disk full), for the message."""
    if exc.filename is not None or exc.errno is None:
        return exc
    return type(exc)(exc.errno, exc.strerror or str(exc), str(path))


def atomic_write(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename (readers never see a partial file)."""
    with atomic_file(path) as fh:
        fh.write(data)


class StagedSet:
    """A set of outputs (run files, report, metrics, figures) built apart and swapped in together.

    Every member is written inside a hidden staging directory ``<out>/.staging.<pid>.<hex>.partial``
    (so nothing lands outside ``--out``); :meth:`commit` then moves the members of the old set that
    exist out of the way, moves the new ones in, and deletes the old ones -- a handful of renames
    with signals held back, so a reader never finds the new MCAP beside the old report. A set that
    is never committed (:meth:`discard`, or a killed process: :func:`clean_stale_partials`) leaves
    the old set untouched.

    Parameters
    ----------
    out_dir : path
        The output directory (must exist).
    names : iterable of str
        Every member the set consists of (files and directories directly in ``out_dir``); a member
        the new set does not produce is still removed from the old one on commit.
    """

    def __init__(self, out_dir: str | os.PathLike[str], names: Iterable[str]) -> None:
        self.out_dir = Path(out_dir)
        self.names = list(dict.fromkeys(names))
        for name in self.names:
            check_inside(self.out_dir, self.out_dir / name)
            check_not_input(self.out_dir / name, tree=True)
        self.dir = self.out_dir / f".staging.{os.getpid()}.{secrets.token_hex(4)}{PARTIAL_SUFFIX}"
        self.dir.mkdir()

    def path(self, name: str) -> Path:
        """Where member ``name`` is built."""
        return check_inside(self.dir, self.dir / name)

    def commit(self) -> None:
        """Replace the old set by the new one (renames on one file system, signals held back)."""
        from testbench.core.interrupts import signals_blocked

        trash = self.out_dir / f".replaced.{os.getpid()}.{secrets.token_hex(4)}{PARTIAL_SUFFIX}"
        with signals_blocked():
            trash.mkdir()
            for name in self.names:
                old = self.out_dir / name
                if old.exists() or old.is_symlink():
                    check_target(old, directory=old.is_dir() and not old.is_symlink())
                    check_not_input(old, tree=True)
                    os.replace(old, trash / name)
            for name in self.names:
                new = self.dir / name
                if new.exists():
                    os.replace(new, self.out_dir / name)
            shutil.rmtree(self.dir, ignore_errors=True)
        shutil.rmtree(trash, ignore_errors=True)

    def discard(self) -> None:
        """Drop the new set (the old one stays)."""
        shutil.rmtree(self.dir, ignore_errors=True)
