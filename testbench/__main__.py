"""``python -m testbench`` and the ``testbench`` console script: signals handled from the first line.

:func:`console_main` turns SIGINT / SIGTERM into one line and exit 130 / 143 while the command
line's modules are still being imported (the window before :func:`testbench.application.cli.main`
installs its own handling); a signal the parent made this process ignore (``nohup``, a background
job's SIGINT) stays ignored. Only the interpreter's own start-up, before this module runs, is left
to the default action.
"""

from __future__ import annotations

import signal
import sys
from types import FrameType


class _StartupSignal(BaseException):
    """A signal while the command line is imported (``args[0]``: the signal number)."""


def _on_signal(signum: int, frame: FrameType | None) -> None:
    raise _StartupSignal(signum)


def console_main() -> int:
    """The ``testbench`` console script (:func:`testbench.application.cli.console_main`)."""
    previous = {}
    try:
        for sig in (signal.SIGINT, signal.SIGTERM):
            if signal.getsignal(sig) is not signal.SIG_IGN:
                previous[sig] = signal.signal(sig, _on_signal)
        from testbench.application import cli

        for sig, handler in previous.items():
            signal.signal(sig, handler)
    except (_StartupSignal, KeyboardInterrupt) as exc:
        signum = int(exc.args[0]) if isinstance(exc, _StartupSignal) else int(signal.SIGINT)
        try:
            name = signal.Signals(signum).name
            print(f"testbench: interrupted by {name} while starting", file=sys.stderr, flush=True)
        except (OSError, ValueError):
            pass
        return 128 + signum
    return cli.console_main()


if __name__ == "__main__":
    raise SystemExit(console_main())
