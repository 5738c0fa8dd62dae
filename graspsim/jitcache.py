"""Where numba keeps graspsim's compiled loops: a user cache directory, never the installed package.

numba's own cache sits beside the source (``__pycache__``) and checks only the timestamp of the
file that defines a function, not the laws and plants compiled into it. Here the cache of every
graspsim function lives in ``<cache root>/numba/<digest>``, where the digest is the one of the
result stores (:mod:`graspsim.sourcedigest`: every source file that computes a run, the
controllers' subpackages included) salted by the numba version. A changed source is a new
directory, so nothing is ever deleted or overwritten in place: two processes starting at once at
most compile the same loop twice, and numba writes each cache file under a temporary name and
renames it into place.

The cache root is ``$GRASPSIM_CACHE_DIR``, else ``$XDG_CACHE_HOME/graspsim``, else
``~/.cache/graspsim``. If it cannot be written, numba compiles in memory (no cache).
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

import numba
from numba.core import caching

# numba 0.60 names these with a leading underscore; later releases without
CacheImpl = getattr(caching, "CacheImpl", None) or caching._CacheImpl
UserProvidedCacheLocator = getattr(caching, "UserProvidedCacheLocator", None) or caching._UserProvidedCacheLocator


def cache_root() -> Path:
    """The user cache directory of graspsim (see the module docstring)."""
    env = os.environ.get("GRASPSIM_CACHE_DIR")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "graspsim"


@lru_cache(maxsize=1)
def source_digest() -> str:
    """The digest of the source a compiled loop may contain (:func:`graspsim.sourcedigest.digest`,
    the same file set as the result stores'), salted by the numba version (16 hex digits)."""
    from graspsim.sourcedigest import digest

    return digest(f"numba {numba.__version__}")[:16]


def numba_cache_dir() -> Path:
    """The directory of this source version's compiled loops."""
    return cache_root() / "numba" / source_digest()


class _GraspsimCacheLocator(UserProvidedCacheLocator):
    """numba cache locator for functions defined in graspsim's own files."""

    def __init__(self, py_func, py_file):
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        self._cache_path = str(numba_cache_dir() / self.get_suitable_cache_subpath(py_file))

    @classmethod
    def from_function(cls, py_func, py_file):
        from graspsim.sourcedigest import in_digest

        if not in_digest(py_file):
            return None
        self = cls(py_func, py_file)
        try:
            self.ensure_cache_path()
        except OSError:
            return None  # not writable: numba compiles in memory
        return self


def install() -> None:
    """Put graspsim's locator first in numba's list (idempotent); call before ``njit(cache=True)``."""
    if _GraspsimCacheLocator not in CacheImpl._locator_classes:
        CacheImpl._locator_classes.insert(0, _GraspsimCacheLocator)
