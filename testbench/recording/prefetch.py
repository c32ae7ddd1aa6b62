"""An iterator advanced ahead of its caller on a worker thread (issue 24, item 4: a CSV's blocks).

``testbench process`` reads a long CSV twice (pass 1 checks it, pass 2 estimates from it), a block
of rows at a time; a clean block's bytes are converted by a compiled kernel that releases the GIL
(:func:`testbench.recording.csv_fast.parse_rows`, ``nogil=True``). :func:`prefetched` runs the
block generator on a thread of its own, so the next block is converted on the second core while
the main thread works on the one before -- the checks in pass 1; estimation, scores and the MCAP
in pass 2 -- instead of after it. The decisions:

- **The same sequence.** Items come out in the generator's order, exactly as it makes them; an
  exception it raises (a bad cell's :class:`~testbench.recording.ingest.IngestError`, say) is
  raised in the caller at the place of the item it stopped at -- after every item before it,
  never earlier -- with its own traceback. So what the caller sees, outputs and refusals alike,
  does not depend on the thread (tests compare the two).
- **At most** :data:`DEPTH` **items ahead**: the worker makes the next item only when fewer than
  ``depth`` are made and not yet taken, so the items alive are the caller's and at most ``depth``
  more (a block holds its own rows' bytes and numbers, not the file's read buffer).
- **Nothing runs before it is asked for**: the worker starts at the caller's first ``next``.
- **Stops with its caller.** When the wrapper is closed -- exhausted, an error, the caller dropping
  it, or the file it reads closing (:meth:`~testbench.recording.csv_fast.ByteLines.read_by`) -- the
  worker is told to stop, finishes the item it is making (a block: milliseconds) and is joined
  before the wrapper returns, so the file is never closed under it and no thread outlives the
  read. The worker never blocks for good: it waits for room in steps of :data:`POLL_S` and gives
  up when told to stop.
- Signals are the main thread's (the worker is a daemon thread that only converts); the caller
  waits for an item in steps of :data:`POLL_S`, so a signal handler runs within that. A signal
  that interrupts the join itself leaves the worker to end on its own: it is told to stop and ends
  after the item it is making (if the file closes under it, its read fails and nobody hears it).
  Collected on the worker thread (a reference cycle), the wrapper does not join its own thread.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")

#: Items made ahead of the caller's at most.
DEPTH = 1
#: Seconds between two looks at the stop flag while the worker waits for room, and between two of
#: the caller's wakeups while it waits for an item.
POLL_S = 0.05

_END = object()


class _Failed:
    """What the generator raised, carried to the caller."""

    def __init__(self, exc: BaseException) -> None:
        self.exc = exc


def prefetched(items: Iterable[T], depth: int = DEPTH, name: str = "prefetch") -> Iterator[T]:
    """``iter(items)``, advanced on a worker thread at most ``depth`` items ahead of the caller
    (module docstring). A generator: close it (or exhaust it) to stop and join the worker."""
    if depth < 1:
        raise ValueError(f"prefetched: depth must be at least 1, not {depth}")
    source = iter(items)
    out: queue.Queue[object] = queue.Queue()  # bounded by ``room``: never more than depth + 1
    room = threading.Semaphore(depth)  # items the worker may make before the caller takes one
    stop = threading.Event()

    def wait_for_room() -> bool:
        while not stop.is_set():
            if room.acquire(timeout=POLL_S):
                return not stop.is_set()
        return False

    def work() -> None:
        try:
            while wait_for_room():
                try:
                    item = next(source)
                except StopIteration:
                    out.put(_END)
                    return
                out.put(item)
        except BaseException as exc:  # noqa: BLE001 -- carried to the caller and raised there
            out.put(_Failed(exc))

    worker = threading.Thread(target=work, name=name, daemon=True)
    worker.start()
    try:
        while True:
            try:
                got = out.get(timeout=POLL_S)
            except queue.Empty:
                continue
            if got is _END:
                return
            if isinstance(got, _Failed):
                raise got.exc
            room.release()  # taken: the worker may make the next one
            yield got  # type: ignore[misc]
    finally:
        stop.set()
        if threading.current_thread() is not worker:  # (collected on the worker: it is ending)
            worker.join()
        close = getattr(source, "close", None)
        if close is not None and not worker.is_alive():
            close()  # (the worker has stopped: the generator is not running)
