"""The one provenance function: which software produced a file, a report or a benchmark."""

from __future__ import annotations

import platform
from importlib import metadata as importlib_metadata

#: Distributions recorded by default (what shapes a simulation, its scores and its files).
DEFAULT_DISTRIBUTIONS = ("mujoco", "numpy", "scipy", "numba", "mcap", "zstandard")


def distribution_version(dist: str) -> str:
    """Installed version of distribution ``dist`` (PyPI name), or ``"not installed"``."""
    try:
        return importlib_metadata.version(dist)
    except importlib_metadata.PackageNotFoundError:
        return "not installed"


def package_versions(dists: tuple[str, ...] = DEFAULT_DISTRIBUTIONS) -> dict[str, str]:
    """``{"testbench": ..., "python": ..., <dist>: ...}`` for the distributions ``dists``.

    The testbench version is the package's own ``__version__`` (right for a checkout too); every other
    version comes from the installed distribution's metadata.
    """
    from testbench.core.version import __version__

    versions = {"testbench": __version__, "python": platform.python_version()}
    versions.update({d: distribution_version(d) for d in dists})
    return versions
