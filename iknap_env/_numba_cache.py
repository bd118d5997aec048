"""Where the numba kernels are cached: a directory keyed by the project's source code.

Every kernel is ``numba.njit(cache=True)``. numba invalidates a cached function when *its own*
source file changes, but a kernel that calls kernels of other files compiles them into its own
machine code, and that code is not invalidated when only the callee's file changes: after an
edit of ``nav/avoidance.py`` a cached ``nav/control.py`` tick would keep running the previous
avoidance rules (and a golden episode that the edit breaks would still pass). So the cache lives in
``<install root>/.numba_cache/<digest of every .py of the source roots>``: the source roots are
iknap_env's own folder plus those a package above it registers (:func:`register_sources`,
called by ``iknap_policies`` on import, before its kernels are defined); the kernels defined
after a registration cache under the digest that covers it. Any edit of any source selects a
fresh directory for every kernel that may have compiled it in, and everything is compiled
from the current code; an edit above the env leaves the env's own kernels' cache in place.
Unchanged sources reuse the cache (``python -m iknap_bench.warmup`` fills it); the caches
of the three most recent earlier sources are kept, older ones removed. A ``NUMBA_CACHE_DIR``
set by the user wins. Hand-written because numba offers no dependency-aware
invalidation (numba issue 6845).

Faults are contained (:func:`install_guards`, on import):

* an unreadable entry (random bytes, a truncated ``.nbi`` / ``.nbc``, a data file whose
  checksum does not match) is removed and its kernel compiled again, with one
  :class:`NumbaCacheWarning` per process, instead of numba's ``UnpicklingError`` in every later
  process. The data files under the project's cache carry a sha256 of their payload, so a
  damaged one is detected before numba unpickles or links it;
* an unwritable cache directory (or a subdirectory of it) falls back to a per-user cache under
  :func:`fallback_root` (``<tempdir>/iknap-numba-<uid>/<digest>``, mode 0700), with one
  warning, instead of numba's fall-back to ``__pycache__`` beside the sources; no cache file is
  ever written in the source tree. Should the fall-back be unwritable too, the kernels compile
  in every process (still with nothing written in the tree).
"""

from __future__ import annotations

import contextlib
import glob
import hashlib
import os
import stat
import tempfile
import warnings
from pathlib import Path
from typing import Any

__all__ = ["source_digest", "source_roots", "register_sources", "cache_dir", "configure",
           "prune", "fallback_root", "install_guards", "NumbaCacheWarning"]


class NumbaCacheWarning(UserWarning):
    """The numba cache was damaged or unwritable; the kernels are compiled again."""

_HERE = Path(__file__).resolve().parent


#: source folders registered by the packages above the env (:func:`register_sources`)
_registered: list[Path] = []


def source_roots() -> list[Path]:
    """The folders whose sources key the cache: iknap_env's own, then the registered ones."""
    return [_HERE, *_registered]


def register_sources(root: Path) -> None:
    """Add ``root`` (a package folder whose numba kernels may compile in the env's) to the
    source roots, and point numba at the cache of the sources so covered, for the kernels
    defined from now on (call it before defining any). Idempotent."""
    root = Path(root).resolve()
    if root in source_roots():
        return
    _registered.append(root)
    global _roots
    _roots = None
    configure()


_digests: dict[tuple[Path, ...], str] = {}


def source_digest(roots: list[Path] | None = None) -> str:
    """sha256 (16 hex digits) over the relative path and bytes of every ``.py`` under
    ``roots`` (default: :func:`source_roots`, read once per process)."""
    if roots is None:
        key = tuple(source_roots())
        if key not in _digests:
            _digests[key] = source_digest(list(key))
        return _digests[key]
    h = hashlib.sha256()
    for root in roots:
        for path in sorted(root.rglob("*.py")):
            if "__pycache__" in path.parts:
                continue
            h.update(f"{root.name}/{path.relative_to(root).as_posix()}\0".encode())
            h.update(path.read_bytes())
    return h.hexdigest()[:16]


def cache_dir(roots: list[Path] | None = None) -> Path:
    """The cache directory for the sources under ``roots`` (default: :func:`source_roots`;
    not created here)."""
    return _HERE.parent / ".numba_cache" / source_digest(roots)


#: cache directories of earlier sources kept beside the current one (each is ~15 MB)
KEEP_OLD = 3


#: the cache directories this process has pointed numba at (never pruned by it)
_in_use: set[Path] = set()


def prune(root: Path, current: Path, keep: int = KEEP_OLD) -> None:
    """Remove the cache directories under ``root`` other than ``current``, those this process
    uses and the ``keep`` most recently modified ones (best effort: a directory in use
    elsewhere may stay)."""
    import shutil

    try:
        old = sorted((p for p in root.iterdir()
                      if p.is_dir() and p != current and p not in _in_use),
                     key=lambda p: p.stat().st_mtime, reverse=True)
    except OSError:
        return
    for path in old[keep:]:
        shutil.rmtree(path, ignore_errors=True)


def _writable(path: Path) -> bool:
    """``path`` exists (created if needed) and a file can be created in it."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
    except OSError:
        return False
    return True


def _private_dir(path: Path) -> bool:
    """``path`` is a directory of this user that nobody else can write (created 0700)."""
    try:
        path.mkdir(mode=0o700, parents=True, exist_ok=True)
        st = os.lstat(path)
    except OSError:
        return False
    return (stat.S_ISDIR(st.st_mode) and st.st_uid == os.getuid()
            and not st.st_mode & (stat.S_IWGRP | stat.S_IWOTH))


_fallback_top: Path | None = None
_fallback_shared = False


def fallback_root() -> Path:
    """The per-user cache used when the configured one is unwritable:
    ``<tempfile.gettempdir()>/iknap-numba-<uid>/<digest>`` (outside the source tree). Its top
    folder must belong to this user and be writable by nobody else (a cache is unpickled
    when loaded); if not, a fresh private ``mkdtemp`` folder is used for this process."""
    global _fallback_top, _fallback_shared
    if _fallback_top is None:
        top = Path(tempfile.gettempdir()) / f"iknap-numba-{os.getuid()}"
        _fallback_shared = _private_dir(top)
        _fallback_top = top if _fallback_shared else Path(
            tempfile.mkdtemp(prefix=f"iknap-numba-{os.getuid()}-"))
    current = _fallback_top / source_digest()
    if _fallback_shared and current not in _in_use:
        _in_use.add(current)
        prune(_fallback_top, current)
    return current


_warned: set[str] = set()


def _warn_once(kind: str, message: str) -> None:
    if kind not in _warned:
        _warned.add(kind)
        warnings.warn(message, NumbaCacheWarning, stacklevel=3)


def _numba_config() -> Any:
    """``numba.config`` (its settings are set at run time, unknown to a type checker)."""
    import numba

    return numba.config


#: the cache directory chosen by the user (``NUMBA_CACHE_DIR``), read at the first configure
_chosen: str | None = None
_configured = False


def configure() -> None:
    """Point numba's cache at :func:`cache_dir` unless the user chose one (``NUMBA_CACHE_DIR``),
    and at :func:`fallback_root` if that directory is unwritable; install the guards. Runs
    when this module is imported (the first thing ``iknap_env`` imports), before any kernel
    is defined (numba reads the setting when a cached function is created), and again on
    each :func:`register_sources`."""
    global _chosen, _configured
    install_guards()
    if not _configured:
        _configured = True
        _chosen = os.environ.get("NUMBA_CACHE_DIR") or _numba_config().CACHE_DIR or None
    current = Path(_chosen) if _chosen else cache_dir()
    if not _writable(current):
        fallback = fallback_root()
        _warn_once("unwritable", f"the numba cache {str(current)!r} is not writable; using "
                                 f"{str(fallback)!r} instead (kernels compile once there)")
        current = fallback
    _numba_config().CACHE_DIR = str(current)
    _in_use.add(current)
    if not _chosen and current.parent.is_dir():
        prune(current.parent, current)


# ---------------------------------------------------------------------------- the guards
#: header of a data file of the project's kernels: magic + sha256 of the payload
_MAGIC = b"IKNC1\0"
_HEADER = len(_MAGIC) + 32


def _in_project(py_file: str) -> bool:
    """``py_file`` is a source under :func:`source_roots` (their cached kernels carry the
    checksum header; other packages' caches keep numba's own format, readable without
    these guards)."""
    global _roots
    if _roots is None:
        _roots = tuple(str(root) + os.sep for root in source_roots())
    return os.path.realpath(py_file).startswith(_roots)


_roots: tuple[str, ...] | None = None


def _discard(cache: Any) -> None:
    """Remove the index and every data file of ``cache`` (a ``numba.core.caching.Cache``)."""
    cache_file = cache._cache_file
    base = glob.escape(os.path.join(cache._cache_path, cache._impl.filename_base))
    for path in [cache_file._index_path, *glob.glob(base + ".*.nbc")]:
        with contextlib.suppress(OSError):
            os.unlink(path)


_installed = False


def install_guards() -> None:
    """Wrap numba's cache (``numba.core.caching``) so that its faults are contained (see the
    module docstring). Idempotent; applies to every numba cache of the process, the
    checksum header only to the project's."""
    global _installed
    if _installed:
        return
    _installed = True
    from numba.core import caching

    init = caching.Cache.__init__
    load, save = caching.Cache.load_overload, caching.Cache.save_overload
    load_data, save_data = (caching.IndexDataCacheFile._load_data,
                            caching.IndexDataCacheFile._save_data)

    def cache_init(self: Any, py_func: Any) -> None:
        init(self, py_func)
        import inspect

        self._cache_file._iknap_checksum = _in_project(inspect.getfile(py_func))

    def load_overload(self: Any, sig: Any, target_context: Any) -> Any:
        try:
            return load(self, sig, target_context)
        except Exception as exc:
            _discard(self)
            _warn_once("corrupt", f"the numba cache of {self._py_func.__qualname__} in "
                                  f"{self._cache_path!r} is unreadable ({type(exc).__name__}: "
                                  f"{exc}); removed, the kernel is compiled again")
            return None

    def save_overload(self: Any, sig: Any, data: Any) -> None:
        try:
            save(self, sig, data)
        except Exception as exc:
            _discard(self)
            _warn_once("save", f"the numba cache of {self._py_func.__qualname__} in "
                               f"{self._cache_path!r} cannot be written ({type(exc).__name__}: "
                               f"{exc}); the kernel is compiled again in the next process")

    def _load_data(self: Any, name: str) -> Any:
        if not getattr(self, "_iknap_checksum", False):
            return load_data(self, name)
        import pickle

        with open(self._data_path(name), "rb") as f:
            raw = f.read()
        payload = raw[_HEADER:]
        if raw[:len(_MAGIC)] != _MAGIC or raw[len(_MAGIC):_HEADER] != hashlib.sha256(
                payload).digest():
            raise ValueError(f"{self._data_path(name)!r} fails its checksum")
        return pickle.loads(payload)

    def _save_data(self: Any, name: str, data: Any) -> None:
        if not getattr(self, "_iknap_checksum", False):
            return save_data(self, name, data)
        payload = self._dump(data)
        with self._open_for_write(self._data_path(name)) as f:
            f.write(_MAGIC + hashlib.sha256(payload).digest() + payload)
        return None

    class Locator(caching.UserProvidedCacheLocator):
        """numba's locator for ``NUMBA_CACHE_DIR``, but a directory that cannot be written
        moves to :func:`fallback_root` instead of the ``__pycache__`` beside the source."""

        @classmethod
        def from_function(cls, py_func: Any, py_file: str) -> Any:
            found = super().from_function(py_func, py_file)
            if found is not None or not _numba_config().CACHE_DIR or not os.path.exists(py_file):
                return found
            self = cls(py_func, py_file)
            configured = self._cache_path
            self._cache_path = os.path.join(str(fallback_root()),
                                            self.get_suitable_cache_subpath(py_file))
            try:
                self.ensure_cache_path()
            except OSError:  # no writable cache at all: load what is there, write nothing
                self._cache_path = configured
                _warn_once("unwritable", f"neither the numba cache {configured!r} nor "
                                         f"{str(fallback_root())!r} is writable; kernels "
                                         "compile in every process")
                return self
            _warn_once("unwritable", f"the numba cache {configured!r} is not writable; "
                                     f"using {self._cache_path!r} instead")
            return self

    setattr(caching.Cache, "__init__", cache_init)  # noqa: B010 - the guards wrap numba's
    setattr(caching.Cache, "load_overload", load_overload)  # noqa: B010
    setattr(caching.Cache, "save_overload", save_overload)  # noqa: B010
    setattr(caching.IndexDataCacheFile, "_load_data", _load_data)  # noqa: B010
    setattr(caching.IndexDataCacheFile, "_save_data", _save_data)  # noqa: B010
    caching.CacheImpl._locator_classes = [
        Locator if c is caching.UserProvidedCacheLocator else c
        for c in caching.CacheImpl._locator_classes]


configure()  # on import (first import of iknap_env), before any kernel is defined
