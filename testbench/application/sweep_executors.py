"""Where a sweep's runs execute: spawned local worker processes or a Dask cluster, rows in task order.

Runs execute on a :mod:`concurrent.futures` executor: a ``ProcessPoolExecutor`` with the ``spawn``
start method (fresh interpreters: MuJoCo and numba's threads never cross a ``fork``) by default, or
the executor of a ``dask.distributed`` client (``--scheduler ADDRESS``; the optional ``sweep``
extra). Local workers run with single-threaded BLAS/OpenMP (:data:`WORKER_ENV`), as a Dask nanny
starts its workers by default (``distributed.nanny.pre-spawn-environ``), so a threaded reduction can
never make the two engines disagree in the last bit.

This module imports only the standard library at load time: a worker process imports it (to
unpickle its initializer, :func:`init_worker`) before it sets its thread environment, which must
happen before numpy loads.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, Future, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from testbench.core.errors import TestbenchError

T = TypeVar("T")
R = TypeVar("R")

#: Thread environment of local worker processes (the default of a Dask nanny).
WORKER_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}

#: How long to keep trying to reach a Dask scheduler (s).
CONNECT_TIMEOUT_S = 20.0


def init_worker() -> None:
    """Initializer of local worker processes: the thread environment of a Dask nanny.

    Runs before the first task (so before numpy loads in the worker). Workers ignore SIGINT and
    SIGTERM: on a signal the parent cancels the pending runs, lets the running ones finish (or, on
    a second signal, terminates the workers) and exits; a worker whose parent died exits too.
    """
    import signal

    from testbench.core.shutdown import skip_final_collection

    skip_final_collection()  # the parent waits for a worker's exit: skip its final collection
    os.environ.update(WORKER_ENV)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    _one_line_warnings()
    _watch_parent(os.getppid())


def _one_line_warnings() -> None:
    """A worker's Python warnings as one ``testbench: warning:`` line each, once per message per
    worker (the parent's summary line cannot see them; Python's own format is two lines with the
    source line of the warning)."""
    import sys
    import warnings

    seen: set[str] = set()

    def show(message: Warning | str, category: type[Warning], *args: object, **kwargs: object) -> None:
        text = " ".join(f"{category.__name__}: {message}".split())
        if text in seen:
            return
        seen.add(text)
        try:
            print(f"testbench: warning: sweep worker {os.getpid()}: {text}", file=sys.stderr, flush=True)
        except (OSError, ValueError):
            pass

    warnings.showwarning = show


def _watch_parent(parent: int, period_s: float = 0.5) -> None:
    """Exit this worker when its parent is gone (killed with SIGKILL, say): no orphaned workers."""
    import threading
    import time

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(period_s)
        os._exit(1)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def worker_info() -> dict[str, Any]:
    """Diagnostics of the process it runs in (thread environment, whether numpy is loaded)."""
    return {
        "pid": os.getpid(),
        "env": {k: os.environ.get(k) for k in WORKER_ENV},
        "numpy": "numpy" in sys.modules,
    }


def local_executor(workers: int) -> Executor:
    """A ``ProcessPoolExecutor`` of ``workers`` spawned processes with single-threaded BLAS."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(
        max_workers=workers, mp_context=multiprocessing.get_context("spawn"), initializer=init_worker
    )


def _warm_worker() -> None:
    """Import what a sweep run needs (a prewarmed worker's first task)."""
    import testbench.application.pipeline  # noqa: F401
    import testbench.application.sweep_physics  # noqa: F401
    import testbench.evaluation.metrics  # noqa: F401
    import testbench.evaluation.peers  # noqa: F401
    import testbench.simulation.simulator  # noqa: F401


def prewarmed_pool(workers: int, warm: Callable[[], None] = _warm_worker) -> Executor:
    """A :func:`local_executor` of ``workers`` processes, as many as there are cores starting now
    with one ``warm()`` task each (default: import what a sweep run needs); the rest start on demand."""
    pool = local_executor(workers)
    for _ in range(min(workers, os.cpu_count() or 1)):
        pool.submit(warm)
    return pool


def dask_client(address: str) -> Any:
    """A ``distributed.Client`` of the scheduler at ``address`` (clear errors when absent or unreachable)."""
    try:
        from distributed import Client
    except ImportError:
        raise TestbenchError(
            "--scheduler needs dask.distributed: pip install 'mems-turntable-testbench[sweep]'"
        ) from None
    try:
        return Client(address, timeout=f"{CONNECT_TIMEOUT_S:g}s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise TestbenchError(f"cannot connect to the Dask scheduler {address!r}: {exc}") from None


def execute(
    executor: Executor,
    fn: Callable[[T], R],
    tasks: Sequence[T],
    progress: Callable[[int, int], None] | None = None,
) -> list[R]:
    """Run ``fn`` on every task on ``executor``; results in task order (never completion order).

    The first failing task cancels the pending ones and its exception propagates.
    """
    futures: dict[Future[R], int] = {executor.submit(fn, t): k for k, t in enumerate(tasks)}
    results: list[R | None] = [None] * len(tasks)
    done = 0
    if progress:
        progress(0, len(tasks))
    try:
        for fut in as_completed(futures):
            results[futures[fut]] = fut.result()
            done += 1
            if progress:
                progress(done, len(tasks))
    except BaseException:
        for fut in futures:
            fut.cancel()
        raise
    return [r for r in results if r is not None]


def run_all(
    fn: Callable[[T], R],
    tasks: Sequence[T],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    executor: Executor | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[R]:
    """Run ``fn`` on every task on the chosen engine; results in task order.

    Parameters
    ----------
    fn : callable
        A module-level function (pickled by reference to the workers).
    tasks : sequence
        Picklable arguments of ``fn``, one per run.
    workers : int, optional
        Local worker processes (default: the machine's CPU count; never more than the tasks).
        Ignored with ``scheduler`` or ``executor``.
    scheduler : str, optional
        Address of a Dask distributed scheduler (``tcp://host:8786``): run on its cluster.
    executor : concurrent.futures.Executor, optional
        Run on this executor instead (left open). Its workers must set :data:`WORKER_ENV` before
        numpy loads.
    progress : callable, optional
        ``progress(done, total)`` after each finished run.
    """
    if executor is not None:
        return execute(executor, fn, tasks, progress)
    if scheduler is None:
        w = (os.cpu_count() or 1) if workers is None else workers
        if isinstance(w, bool) or not isinstance(w, int) or w < 1:
            raise TestbenchError(f"--workers must be an integer >= 1, got {workers!r}")
        with local_executor(min(w, len(tasks))) as ex:
            return execute(ex, fn, tasks, progress)
    client = dask_client(scheduler)
    try:
        ex = client.get_executor(pure=False)
        try:
            return execute(ex, fn, tasks, progress)
        finally:
            ex.shutdown(wait=False)
    finally:
        client.close()


# --------------------------------------------------------------------------------------------------
# Physics once per group, runs in batches from the shared truth


@dataclass
class Group:
    """One physics configuration of a sweep: the job simulating its truth and its runs in batches."""

    key: str
    job: Any
    batches: list[list[Any]]


class StopSignals:
    """SIGINT / SIGTERM while a sweep runs: the first asks to stop (``signum``), a second to stop now."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self.now = False

    def __enter__(self) -> StopSignals:
        import signal

        def handler(signum: int, frame: Any) -> None:
            if self.signum is not None:
                self.now = True
            self.signum = signum

        self._previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
        return self

    def __exit__(self, *exc: object) -> None:
        import signal

        for s, h in self._previous.items():
            signal.signal(s, h)


def _quiet_cancelled_futures() -> None:
    """Drop the ``InvalidStateError`` a killed pool's manager thread raises (CPython 3.11).

    Once it sees its workers gone it fails every pending future, and one already cancelled (the
    first signal cancels the pending batches) makes ``set_exception`` raise in that thread: a
    traceback on stderr after the one-line message, about futures nobody waits for any more.
    """
    import threading
    from concurrent.futures import InvalidStateError

    previous = threading.excepthook
    if getattr(previous, "_testbench_quiet", False):
        return

    def hook(args: threading.ExceptHookArgs) -> None:
        if not isinstance(args.exc_value, InvalidStateError):
            previous(args)

    hook._testbench_quiet = True  # type: ignore[attr-defined]
    threading.excepthook = hook


def kill_workers(executor: Executor) -> None:
    """End a process pool's workers now (a second signal; ``ProcessPoolExecutor`` has no API).

    SIGKILL, not SIGTERM: the workers ignore SIGTERM (:func:`init_worker`), and they hold nothing
    that needs a clean exit (every file is the parent's). Uses the pool's private ``_processes`` and
    ``_call_queue`` (CPython 3.11); the sweep-interrupt tests exercise it.
    """
    _quiet_cancelled_futures()
    processes = getattr(executor, "_processes", None) or {}
    for p in list(processes.values()):
        p.kill()
    # a task larger than the pipe's buffer may be half-written with nobody left to read it: do not
    # let the interpreter's exit wait for the queue's feeder thread (it would wait forever)
    call_queue = getattr(executor, "_call_queue", None)
    if call_queue is not None:
        call_queue.cancel_join_thread()
    executor.shutdown(wait=False)
    # and the interpreter's exit must not wake a manager thread whose pipe the broken pool closes
    from concurrent.futures import process as futures_process

    thread = getattr(executor, "_executor_manager_thread", None)
    if thread is not None:
        getattr(futures_process, "_threads_wakeups", {}).pop(thread, None)


def run_groups(
    physics_fn: Callable[..., Any],
    rows_fn: Callable[..., list[Any]],
    groups: Sequence[Group],
    on_rows: Callable[[list[Any], list[Any]], None],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    executor: Executor | None = None,
    stop: StopSignals | None = None,
) -> None:
    """Simulate each group's truth once on a worker, then its batches from it; ``on_rows`` per batch.

    ``physics_fn(job, store_dir)`` returns the truth (Dask: ``store_dir`` None, the truth stays on
    the cluster) or the path of the file it wrote into ``store_dir`` (local workers);
    ``rows_fn(key, truth, batch)`` returns the batch's rows. At most ``workers + 1`` groups are
    open at a time (their truths held); a group's truth is released when its last batch is done.

    On the first signal (``stop``) the pending batches are cancelled, the running ones finish and
    are passed to ``on_rows``, then :class:`~testbench.core.interrupts.Interrupted` is raised; on a
    second signal the workers are terminated at once. A failing batch (or ``on_rows``) cancels the
    pending ones and its exception propagates after the running ones ended.
    """
    if not groups:
        return
    if executor is not None:
        _drive(physics_fn, rows_fn, groups, on_rows, executor, None, stop, executor_workers(executor))
        return
    if scheduler is None:
        w = (os.cpu_count() or 1) if workers is None else workers
        if isinstance(w, bool) or not isinstance(w, int) or w < 1:
            raise TestbenchError(f"--workers must be an integer >= 1, got {workers!r}")
        n = min(w, sum(len(g.batches) for g in groups))
        ex = local_executor(n)
        try:
            _drive(physics_fn, rows_fn, groups, on_rows, ex, None, stop, n)
        except BaseException:
            if stop is not None and stop.now:
                kill_workers(ex)
            else:
                ex.shutdown(wait=True, cancel_futures=True)
            raise
        ex.shutdown(wait=True)
        return
    client = dask_client(scheduler)
    try:
        ex = client.get_executor(pure=False)
        try:
            n = max(1, len(client.scheduler_info().get("workers", {})))
            _drive(physics_fn, rows_fn, groups, on_rows, ex, client, stop, n)
        finally:
            ex.shutdown(wait=False)
    finally:
        client.close()


def executor_workers(executor: Executor) -> int:
    """Worker count of a given executor (``max_workers`` of a pool; 2 when unknown)."""
    return int(getattr(executor, "_max_workers", 2) or 2)


def _drive(
    physics_fn: Callable[..., Any],
    rows_fn: Callable[..., list[Any]],
    groups: Sequence[Group],
    on_rows: Callable[[list[Any], list[Any]], None],
    ex: Executor,
    client: Any,
    stop: StopSignals | None,
    n_workers: int,
) -> None:
    """The scheduling loop of :func:`run_groups` (local pool when ``client`` is None, else Dask)."""
    import shutil
    import tempfile
    from concurrent.futures import FIRST_COMPLETED, wait

    from testbench.core.interrupts import Interrupted

    store = None if client is not None else tempfile.mkdtemp(prefix="testbench-sweep-truth-")
    queue = list(groups)
    open_left: dict[str, int] = {}  # group key -> batches not done
    truths: dict[str, Any] = {}
    pending: dict[Future[Any], tuple[str, Group, list[Any] | None]] = {}

    def open_groups() -> None:
        while queue and len(open_left) < n_workers + 1 and not (stop is not None and stop.signum is not None):
            g = queue.pop(0)
            open_left[g.key] = len(g.batches)
            if client is not None:  # the truth stays on the cluster; batches depend on it
                truths[g.key] = client.submit(physics_fn, g.job, None, pure=False)
                submit_batches(g, truths[g.key])
            else:
                pending[ex.submit(physics_fn, g.job, store)] = ("physics", g, None)

    def submit_batches(g: Group, truth: Any) -> None:
        for b in g.batches:
            pending[ex.submit(rows_fn, g.key, truth, b)] = ("rows", g, b)

    def close(g: Group) -> None:
        open_left[g.key] -= 1
        if open_left[g.key] == 0:
            del open_left[g.key]
            truth = truths.pop(g.key, None)
            if isinstance(truth, str):
                Path(truth).unlink(missing_ok=True)

    error: BaseException | None = None
    try:
        open_groups()
        while pending:
            if stop is not None and stop.now:
                raise Interrupted(stop.signum or 2, "stopped at once by a second signal")
            if (stop is not None and stop.signum is not None) or error is not None:
                for f in pending:
                    f.cancel()
            done, _ = wait(list(pending), timeout=0.2, return_when=FIRST_COMPLETED)
            for f in done:
                kind, g, batch = pending.pop(f)
                if f.cancelled():
                    continue
                try:
                    result = f.result()
                    if kind == "physics":
                        truths[g.key] = result
                        if stop is None or stop.signum is None:
                            submit_batches(g, result)
                    else:
                        on_rows(batch or [], result)
                        close(g)
                except BaseException as exc:
                    if error is None:
                        error = exc
            if error is None:
                open_groups()
        if error is not None:
            raise error
        if stop is not None and stop.signum is not None:
            raise Interrupted(stop.signum)
    finally:
        for f in pending:
            f.cancel()
        if client is not None:
            client.cancel(list(truths.values()))
        if store is not None:
            shutil.rmtree(store, ignore_errors=True)
