"""``python -m testbench``: the command line."""

from testbench.application.cli import console_main

if __name__ == "__main__":
    raise SystemExit(console_main())
