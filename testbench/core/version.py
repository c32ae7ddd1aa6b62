"""The testbench's version (one place; ``testbench.__version__`` re-exports it)."""

__version__ = "0.1.0"
