"""Summation kernels that give numpy's figures to the last bit, shared by the layers (imports
nothing from the package)."""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["pairwise_sum"]


@numba.njit(cache=True)
def pairwise_sum(a: np.ndarray) -> float:
    """``a.sum()`` of a contiguous float64 vector, to the last bit: numpy's pairwise summation
    (blocks of at most 128 summed in eight interleaved partial sums, larger ones split in
    halves rounded to a multiple of 8, left total + right total, added to 0.0). A kernel that
    needs numpy's figure then needs no second call; ``tests/test_summation.py``
    compares it with ``np.sum`` on random vectors. The split is walked with an explicit
    stack: numba's cache cannot reload a recursive function (the process crashes)."""
    lo_s = np.empty(64, dtype=np.int64)
    n_s = np.empty(64, dtype=np.int64)
    state = np.empty(64, dtype=np.int64)
    vals = np.empty(64)
    top, nv = 0, 0
    lo_s[0], n_s[0], state[0] = 0, a.size, 0
    while top >= 0:
        lo, n = lo_s[top], n_s[top]
        if n <= 128:
            vals[nv] = _block_sum(a, lo, n)
            nv += 1
            top -= 1
            continue
        half = n // 2
        half -= half % 8
        if state[top] == 0:  # the left half first
            state[top] = 1
            top += 1
            lo_s[top], n_s[top], state[top] = lo, half, 0
        elif state[top] == 1:  # then the right half
            state[top] = 2
            top += 1
            lo_s[top], n_s[top], state[top] = lo + half, n - half, 0
        else:  # both done: left + right
            nv -= 1
            vals[nv - 1] = vals[nv - 1] + vals[nv]
            top -= 1
    return 0.0 + vals[0]  # the reduction starts from add's identity: -0.0 sums to 0.0


@numba.njit(cache=True, inline="always")
def _block_sum(a: np.ndarray, lo: int, n: int) -> float:
    """numpy's sum of a block of n <= 128 values from ``a[lo]``."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = lo + 8
    end = lo + n - n % 8
    while i < end:
        r0 += a[i]
        r1 += a[i + 1]
        r2 += a[i + 2]
        r3 += a[i + 3]
        r4 += a[i + 4]
        r5 += a[i + 5]
        r6 += a[i + 6]
        r7 += a[i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < lo + n:
        res += a[i]
        i += 1
    return res
