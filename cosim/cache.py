"""Where the project keeps what it can make again: one root for every cache.

The root is ``$AUV_COSIM_CACHE``, default ``$XDG_CACHE_HOME/auv-cosim``
(``~/.cache/auv-cosim``); each cache is a folder under it: ``fmus`` (the FMUs built on
demand), ``ssp`` (extracted ``.ssp`` archives), ``native`` (compiled C libraries: the
master's loop, the native plant).
"""

from pathlib import Path

from cosim.build.compiler import cache_root

__all__ = ["cache_dir", "cache_root"]


def cache_dir(name: str) -> Path:
    """The folder of the cache ``name`` (``"fmus"``, ``"ssp"``, ``"native"``) under :func:`cache_root`."""
    return cache_root() / name
