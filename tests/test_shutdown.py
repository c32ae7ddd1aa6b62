"""skip_final_collection: the interpreter's exit collection is skipped, the atexit cleanups still run."""

from __future__ import annotations

import subprocess
import sys

import pytest

SCRIPT = """
import atexit, sys
from testbench.core import shutdown

class Cycle:
    def __del__(self):
        sys.stdout.write("collected\\n")

if {skip}:
    shutdown.skip_final_collection()
    shutdown.skip_final_collection()  # registered once
atexit.register(lambda: sys.stdout.write("atexit ran\\n"))
a = Cycle(); a.self = a  # reachable only through its own cycle once deleted: only the collector frees it
del a
import gc; gc.disable()  # no collection before the exit
"""


@pytest.mark.parametrize("skip", [False, True])
def test_the_exit_collection_is_skipped_and_atexit_still_runs(skip: bool) -> None:
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT.format(skip=skip)], capture_output=True, text=True, check=True
    ).stdout
    assert "atexit ran" in out
    assert ("collected" in out) is not skip  # Python's own exit collection frees the cycle unless skipped


def test_the_console_script_and_pool_workers_skip_it() -> None:
    code = (
        "import atexit, gc; from testbench.core import shutdown; "
        "from testbench.application import cli, sweep_executors; "
        "cli.main = lambda: 0; assert cli.console_main() == 0; assert shutdown._REGISTERED[0]; "
        "shutdown._REGISTERED[0] = False; sweep_executors._watch_parent = lambda pid: None; "
        "sweep_executors.init_worker(); assert shutdown._REGISTERED[0]"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
