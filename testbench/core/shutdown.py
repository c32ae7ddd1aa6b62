"""Skip the garbage collection Python runs while a process exits.

When the interpreter shuts down it collects every object the process left: numba's type registry,
matplotlib's artists and font caches, a run's arrays. That walk cost about 1 s of a paper run's
wall time in the main process, and as much again in each worker the run waits for (measured,
issue 13). Nothing relies on it here: every output is written and closed explicitly, and the
``atexit`` cleanups (temporary folders, worker pools) run before it either way.
"""

from __future__ import annotations

import atexit
import gc

_REGISTERED = [False]


def skip_final_collection() -> None:
    """Freeze every object out of the collector when this process exits (an ``atexit`` hook,
    registered once); the collector runs as usual until then."""
    if not _REGISTERED[0]:
        atexit.register(gc.freeze)
        _REGISTERED[0] = True


__all__ = ["skip_final_collection"]
