"""perf_map: a kernel compiled in this process is named in the map, at its own address."""

import numba
import numpy as np
import pytest

from iknap_bench import perf_map


@numba.njit  # not cached: compiled here, so its LLVM module can be listed
def _kernel_for_the_map(x: np.ndarray) -> float:
    return float(x.sum())


def test_the_map_names_a_kernel_compiled_here(tmp_path) -> None:
    _kernel_for_the_map(np.ones(3))
    found = perf_map.jit_functions(prefixes=(__name__,))
    names = [n for n in found.values() if "_kernel_for_the_map" in n]
    assert names, found
    out = perf_map.write_perf_map(tmp_path / "perf.map", prefixes=(__name__,))
    lines = [line.split() for line in out.read_text().splitlines()]
    assert all(len(line) == 3 for line in lines)
    addresses = [int(a, 16) for a, _, _ in lines]
    assert addresses == sorted(addresses)
    # the dispatcher's entry point is one of the mapped functions
    entry = _kernel_for_the_map.overloads[next(iter(_kernel_for_the_map.overloads))]
    own = entry.library.get_pointer_to_function(entry.fndesc.llvm_func_name)
    assert own in addresses


def test_nothing_to_map_is_an_error_that_says_why(tmp_path) -> None:
    with pytest.raises(RuntimeError, match="empty NUMBA_CACHE_DIR"):
        perf_map.write_perf_map(tmp_path / "perf.map", prefixes=("no_such_module_prefix",))
