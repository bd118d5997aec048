"""Name numba's JIT code for ``perf``: write ``/tmp/perf-<pid>.map`` for this process.

``perf record`` samples numba kernels as bare addresses: the code lives in memory that no file
backs. perf reads symbol names for such code from ``/tmp/perf-<pid>.map`` (one line per
function: start, size, name, in hex). This module writes that map from the compiled libraries
of every numba dispatcher in the loaded modules (by default the project's), so a profile names
each kernel and each function numba compiled into it (``library:function``; a function inlined
by LLVM is part of its caller). numba's own profiling hook (``NUMBA_ENABLE_PROFILING``) needs an
LLVM built with perf support, which llvmlite's wheels are not.

Only kernels compiled in this process can be mapped: a kernel loaded from numba's on-disk cache
keeps no LLVM module to list. Run with an empty cache directory::

    NUMBA_CACHE_DIR=$(mktemp -d) python my_script.py   # calls write_perf_map() once warm
    perf record -F 2000 -p <pid> -- sleep 8            # while the script runs its loop
    perf report --no-children --sort sym

This is how numba's reference counting of array arguments (``NRT_incref``) shows up in the
hot loops (docs/performance.md, "What makes it fast").
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from numba.core.registry import CPUDispatcher

__all__ = ["write_perf_map", "jit_functions"]


PREFIXES = ("iknap_env", "iknap_policies", "iknap_bench", "__main__")


def jit_functions(prefixes: tuple[str, ...] = PREFIXES) -> dict[int, str]:
    """``{address: "library:function"}`` of every function in the compiled libraries of the
    numba dispatchers found in the loaded modules whose names start with ``prefixes``."""
    libraries = {}
    for module in list(sys.modules.values()):
        if module is None or not getattr(module, "__name__", "").startswith(prefixes):
            continue
        for value in list(vars(module).values()):
            if isinstance(value, CPUDispatcher):
                for result in value.overloads.values():
                    library = result.library  # type: ignore[attr-defined]  # set by numba
                    libraries[id(library)] = library
    found: dict[int, str] = {}
    for library in libraries.values():
        try:
            functions = list(library._final_module.functions)
        except (AttributeError, RuntimeError):  # loaded from the cache: nothing to list
            continue
        for function in functions:
            if function.is_declaration:
                continue
            address = library.get_pointer_to_function(function.name)
            if address:
                found[address] = f"{library.name}:{function.name}"
    return found


def write_perf_map(path: str | Path | None = None, max_size: int = 1 << 16,
                   prefixes: tuple[str, ...] = PREFIXES) -> Path:
    """Write the perf map of :func:`jit_functions` (default ``/tmp/perf-<pid>.map``); each
    function's size is taken as the distance to the next one, at most ``max_size`` bytes.
    Returns the path. Raises RuntimeError when no compiled kernel can be listed (all of them
    loaded from the cache: run with an empty ``NUMBA_CACHE_DIR``)."""
    found = jit_functions(prefixes)
    if not found:
        raise RuntimeError("no numba function compiled in this process can be listed (kernels "
                           "loaded from the on-disk cache keep no LLVM module); run with an "
                           "empty NUMBA_CACHE_DIR")
    out = Path(path) if path is not None else Path(f"/tmp/perf-{os.getpid()}.map")
    starts = sorted(found)
    ends = starts[1:] + [starts[-1] + max_size]
    out.write_text("".join(f"{a:x} {min(b - a, max_size):x} {found[a]}\n"
                           for a, b in zip(starts, ends, strict=True)))
    return out
