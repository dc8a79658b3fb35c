"""Numba just-in-time compilation with a cache that survives FMU extraction.

The hot numerical kernels (200 Hz estimator steps, plant integration) are compiled with
numba. Numba caches compiled code on disk, but its standard cache locators key the cache
directory by the *path* of the source file. An FMU is unzipped into a fresh temporary
folder every time a host loads it, so the path changes and every load would recompile.

This module registers one extra cache locator, tried first, that keys the cache directory
by the *content* of the source file's folder instead (numba already stamps each entry with
the sha256 of the source file). The same code therefore hits the same cache whether it is
imported from the checkout, from an installed wheel or from any extracted FMU.

Environment:
- ``LCT_NUMBA_CACHE_DIR``: where the cache lives (default ``~/.cache/cubesat-lct/numba``).
- ``LCT_DISABLE_JIT=1``: run the kernels as plain Python (slow; for debugging and coverage).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

__all__ = ["njit", "unowned", "JIT_ENABLED", "cache_dir"]

JIT_ENABLED = os.environ.get("LCT_DISABLE_JIT", "0") not in ("1", "true", "yes")


def cache_dir() -> Path:
    default = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "cubesat-lct" / "numba"
    return Path(os.environ.get("LCT_NUMBA_CACHE_DIR", default))


def _folder_digest(folder: str) -> str:
    """sha1 over the names and bytes of the .py files in ``folder`` (sorted)."""
    h = hashlib.sha1()
    for name in sorted(os.listdir(folder)):
        if name.endswith(".py"):
            h.update(name.encode())
            with open(os.path.join(folder, name), "rb") as f:
                h.update(f.read())
    return h.hexdigest()


_SHARED_DIR = os.path.dirname(os.path.abspath(__file__))

if JIT_ENABLED:
    import numba
    from numba.core import caching as _caching

    class _ContentKeyedCacheLocator(_caching.UserProvidedCacheLocator):
        """Cache directory named after the source folder's content, not its path.

        Hashing the whole folder (not only the one file), and with it the shared
        ``lct_common`` folder, also invalidates a kernel's cache when a kernel it calls from a
        sibling module or from ``lct_common`` changes, which numba's own cache misses.
        """

        _digests: dict[str, str] = {}

        def __init__(self, py_func, py_file):
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            folder = os.path.dirname(os.path.abspath(py_file))
            digest = self._digests.get(folder)
            if digest is None:
                # the shared kernels every package calls are part of every key
                digest = _folder_digest(folder)
                if folder != _SHARED_DIR:
                    digest = hashlib.sha1((digest + _folder_digest(_SHARED_DIR)).encode()).hexdigest()
                self._digests[folder] = digest
            self._cache_path = str(cache_dir() / f"{os.path.basename(folder)}_{digest}")

        @classmethod
        def from_function(cls, py_func, py_file):
            if not os.path.exists(py_file):
                return None
            self = cls(py_func, py_file)
            try:
                self.ensure_cache_path()
            except OSError:
                return None
            return self

    if _ContentKeyedCacheLocator not in _caching.CacheImpl._locator_classes:
        _caching.CacheImpl._locator_classes.insert(0, _ContentKeyedCacheLocator)

    def njit(*args, **kwargs):
        """``numba.njit`` with ``cache=True`` and ``fastmath=False`` by default."""
        kwargs.setdefault("cache", True)
        kwargs.setdefault("fastmath", False)
        kwargs.setdefault("nogil", True)
        return numba.njit(*args, **kwargs)

    from numba.core import cgutils as _cgutils
    from numba.core import types as _types
    from numba.extending import intrinsic as _intrinsic
    from numba.np.arrayobj import make_array as _make_array

    @_intrinsic
    def unowned(typingctx, arr):
        """The array ``arr`` itself, without its owner: the same data, shape and strides, no meminfo. Every
        view made of it, and every pass of it to a compiled function, then costs no reference count, an
        atomic update of the owner's count that numba makes at each view otherwise. For a kernel's work on
        a buffer its caller holds for the whole call (the result must not outlive ``arr``, be returned or be
        stored)."""
        if not isinstance(arr, _types.Array):
            return None

        def codegen(context, builder, signature, args):
            src = _make_array(arr)(context, builder, value=args[0])
            out = _make_array(arr)(context, builder)
            out.meminfo = _cgutils.get_null_value(out.meminfo.type)
            out.parent = _cgutils.get_null_value(out.parent.type)
            for field in ("nitems", "itemsize", "data", "shape", "strides"):
                setattr(out, field, getattr(src, field))
            return out._getvalue()

        return arr(arr), codegen

else:

    def unowned(arr):
        """Plain-Python stand-in (``LCT_DISABLE_JIT=1``): the array itself."""
        return arr

    def njit(*args, **kwargs):
        """Plain-Python stand-in for ``numba.njit`` (``LCT_DISABLE_JIT=1``)."""
        if len(args) == 1 and callable(args[0]) and not kwargs:
            return args[0]
        return lambda f: f
