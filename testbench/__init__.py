"""MuJoCo-simulated two-axis turntable testbench for MEMS attitude estimation.

The simulation side: turntable model, motion profiles, IMU error model, runner, MCAP I/O and the
``testbench`` command line. The estimators live in the separate :mod:`filters` package.
"""

__version__ = "0.1.0"
