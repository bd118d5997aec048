"""Keys the numba cache of this package's kernels by its sources and the env's (they compile
the env's kernels in): imported first by the package, before any kernel is defined."""

from __future__ import annotations

from pathlib import Path

import iknap_env

iknap_env.register_kernel_sources(Path(__file__).resolve().parent)
