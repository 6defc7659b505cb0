"""Keep numba's on-disk cache of a module in step with every source compiled into it.

numba stamps a cached function with the modification time and size of the file that defines
it, and nothing else. Functions it inlines from other modules (``register_jitable`` helpers,
plain functions called from ``njit`` code, and the module-level constants they read) are
compiled into that cache but not watched: after an edit to them numba would load the old
machine code. :func:`drop_stale_cache` closes that gap. Called at the end of a module, it
hashes the sources of every valveid module whose functions the module's compiled functions
reach (found by walking the global names their code uses), and where the hash differs from the
one stored beside the cache it deletes the module's cache files, so numba compiles afresh.

The hash is stored in the directory numba itself uses for the module (beside the source, in
``NUMBA_CACHE_DIR``, or numba's per-user fallback), so the guard follows the cache wherever it
is.
"""

from __future__ import annotations

import hashlib
import inspect
import logging
import types
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from numba.core.registry import CPUDispatcher

__all__ = ["drop_stale_cache", "inlined_sources", "sources_digest"]

logger = logging.getLogger(__name__)

_PACKAGE_DIR = Path(__file__).resolve().parents[1]


def _code_names(code: types.CodeType) -> set[str]:
    """Global and attribute names a code object uses, nested functions included."""
    names = set(code.co_names)
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            names |= _code_names(const)
    return names


def _python_function(value: Any) -> types.FunctionType | None:
    """The Python function behind a compiled dispatcher or a plain function, else None."""
    if isinstance(value, CPUDispatcher):
        return value.py_func
    if isinstance(value, types.FunctionType):
        return value
    return None


def _in_package(func: types.FunctionType) -> Path | None:
    """The source file of ``func`` if it is part of valveid, else None."""
    try:
        path = Path(inspect.getsourcefile(func) or "").resolve()
    except TypeError:
        return None
    return path if path.is_file() and _PACKAGE_DIR in path.parents else None


def inlined_sources(dispatchers: Iterable[CPUDispatcher]) -> list[Path]:
    """Source files of valveid compiled into ``dispatchers``: their own modules and those of
    every function they call, directly or through others.

    Parameters
    ----------
    dispatchers : iterable of numba dispatchers
        The ``@njit`` functions of one module.

    Returns
    -------
    list of pathlib.Path
        Sorted, without repeats.
    """
    seen: set[types.FunctionType] = set()
    todo = [d.py_func for d in dispatchers]
    files: set[Path] = set()
    while todo:
        func = todo.pop()
        if func in seen:
            continue
        seen.add(func)
        path = _in_package(func)
        if path is None:
            continue
        files.add(path)
        names = _code_names(func.__code__)
        for name in names:
            value = func.__globals__.get(name)
            if isinstance(value, types.ModuleType):  # ``model.rhs``: the attributes used
                found = (_python_function(getattr(value, attr, None)) for attr in names)
                todo += [f for f in found if f is not None]
            elif (target := _python_function(value)) is not None:
                todo.append(target)
    return sorted(files)


def sources_digest(paths: Iterable[Path]) -> str:
    """SHA-256 over the names and contents of ``paths``."""
    digest = hashlib.sha256()
    for path in paths:
        digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


def drop_stale_cache(namespace: Mapping[str, Any]) -> bool:
    """Delete a module's numba cache files if any source compiled into them has changed.

    Parameters
    ----------
    namespace : mapping
        The module's ``globals()``; its cached ``@njit`` functions are found there. Call this
        at the end of the module, before any of them runs.

    Returns
    -------
    bool
        True if the cache was stale (or had no stamp) and its files were deleted.
    """
    module = str(namespace["__name__"]).rsplit(".", 1)[-1]
    cached = [
        v
        for v in namespace.values()
        if isinstance(v, CPUDispatcher)
        and v.__module__ == namespace["__name__"]
        and v.stats.cache_path is not None
    ]
    if not cached:
        return False
    cache_dir = Path(cached[0].stats.cache_path)
    stamp = cache_dir / f"{module}.sources.sha256"
    try:
        digest = sources_digest(inlined_sources(cached))
        if stamp.is_file() and stamp.read_text() == digest:
            return False
        cache_dir.mkdir(parents=True, exist_ok=True)
        for stale in (*cache_dir.glob(f"{module}.*.nbi"), *cache_dir.glob(f"{module}.*.nbc")):
            stale.unlink()
        stamp.write_text(digest)
    except OSError as exc:
        # numba caches only where it can write; where the stamp cannot be written it cannot
        # have written (nor can it load) a cache either
        logger.debug("numba cache guard for %s skipped: %s", module, exc)
        return False
    logger.debug("numba cache of %s renewed (sources %s)", module, digest[:12])
    return True
