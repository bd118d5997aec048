"""Where the numba kernels are cached: a directory keyed by the project's source code.

Every kernel is ``numba.njit(cache=True)``. numba invalidates a cached function when *its own*
source file changes, but a kernel that calls kernels of other files compiles them into its own
machine code, and that code is not invalidated when only the callee's file changes: after an
edit of ``nav/avoidance.py`` the cached ``nav/control.py`` tick kept running the old avoidance
rules (it hid a broken golden episode once). So the cache lives in
``<install root>/.numba_cache/<digest of every .py of iknap_env and iknap_policies>``: any edit
of any source selects a fresh directory and everything is compiled from the current code;
unchanged sources reuse the cache (``python -m iknap_bench.warmup`` fills it); the caches
of the three most recent earlier sources are kept, older ones removed. A ``NUMBA_CACHE_DIR``
set by the user wins. Hand-written because numba offers no dependency-aware
invalidation (numba issue 6845).
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
from pathlib import Path

__all__ = ["source_digest", "cache_dir", "configure", "prune"]

_HERE = Path(__file__).resolve().parent


def _source_roots() -> list[Path]:
    roots = [_HERE]
    spec = importlib.util.find_spec("iknap_policies")
    if spec is not None and spec.submodule_search_locations:
        roots += [Path(p).resolve() for p in spec.submodule_search_locations]
    return roots


def source_digest(roots: list[Path] | None = None) -> str:
    """sha256 (16 hex digits) over the relative path and bytes of every ``.py`` under
    ``roots`` (default: the iknap_env and iknap_policies packages)."""
    h = hashlib.sha256()
    for root in roots if roots is not None else _source_roots():
        for path in sorted(root.rglob("*.py")):
            if "__pycache__" in path.parts:
                continue
            h.update(f"{root.name}/{path.relative_to(root).as_posix()}\0".encode())
            h.update(path.read_bytes())
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    """The cache directory for the current sources (not created here)."""
    return _HERE.parent / ".numba_cache" / source_digest()


#: cache directories of earlier sources kept beside the current one (each is ~15 MB)
KEEP_OLD = 3


def prune(root: Path, current: Path, keep: int = KEEP_OLD) -> None:
    """Remove the cache directories under ``root`` other than ``current`` and the ``keep``
    most recently modified ones (best effort: a directory in use elsewhere may stay)."""
    import shutil

    try:
        old = sorted((p for p in root.iterdir() if p.is_dir() and p != current),
                     key=lambda p: p.stat().st_mtime, reverse=True)
    except OSError:
        return
    for path in old[keep:]:
        shutil.rmtree(path, ignore_errors=True)


def configure() -> None:
    """Point numba's cache at :func:`cache_dir` unless the user chose one. Runs when this
    module is imported (the first thing ``iknap_env`` imports), before any kernel is defined
    (numba reads the setting when a cached function is created; an unwritable directory
    falls back to numba's own locations)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    import numba

    if numba.config.CACHE_DIR:
        return
    current = cache_dir()
    numba.config.CACHE_DIR = str(current)
    if current.parent.is_dir():
        prune(current.parent, current)


configure()  # on import (first import of iknap_env), before any kernel is defined
