"""The grid A* kernel (``iknap_env.sim.layout._astar``) returns exactly the path of a
reference: the same A* on numba's ``heapq`` (a list of ``(f, cell)`` tuples, lazy deletion),
written here; likewise the line-of-sight smoothing (``_shortcut``, whose ``_line_free`` visits
its samples in another order) against a sequential check. Robot
replanning, the crowd's routes and the world's placement all go through them, so any
difference in tie-breaking would change episodes (the golden digests would catch that only
for the few maps they run; this compares the kernels directly)."""

from __future__ import annotations

import heapq

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from iknap_env.config import WorldConfig
from iknap_env.nav.planner import block_grid
from iknap_env.sim.layout import (
    _ASTAR_SCRATCH,
    _astar,
    _astar_in,
    _line_free,
    _path_cells,
    _shortcut,
    generate_layout,
    grid_astar,
)

ROBOT_INFLATE = 0.3 + 0.1


grids = st.integers(1, 24).flatmap(
    lambda ny: st.integers(1, 24).flatmap(
        lambda nx: st.tuples(st.floats(0.0, 0.6), st.integers(0, 2**32 - 1)).map(
            lambda a: np.random.default_rng(a[1]).random((ny, nx)) < a[0])))


@numba.njit
def reference_astar(occ: np.ndarray, sj: int, si: int, gj: int, gi: int) -> np.ndarray:
    """The reference A*: ``_astar``'s search on numba's ``heapq`` of (f, cell) tuples."""
    ny, nx = occ.shape
    n = ny * nx
    g = np.full(n, np.inf)
    parent = np.full(n, -1, dtype=np.int64)
    closed = np.zeros(n, dtype=np.bool_)
    start = sj * nx + si
    goal = gj * nx + gi
    g[start] = 0.0
    heap = [(0.0, start)]
    di = np.array([1, -1, 0, 0, 1, 1, -1, -1])
    dj = np.array([0, 0, 1, -1, 1, -1, 1, -1])
    while len(heap) > 0:
        _, cur = heapq.heappop(heap)
        if closed[cur]:
            continue
        closed[cur] = True
        if cur == goal:
            break
        cj, ci = cur // nx, cur % nx
        for k in range(8):
            ni, nj = ci + di[k], cj + dj[k]
            if ni < 0 or nj < 0 or ni >= nx or nj >= ny or occ[nj, ni]:
                continue
            if k >= 4 and (occ[cj, ni] or occ[nj, ci]):
                continue
            nxt = nj * nx + ni
            step = 1.0 if k < 4 else 1.4142135623730951
            ng = g[cur] + step
            if ng < g[nxt]:
                g[nxt] = ng
                parent[nxt] = cur
                ddx, ddy = abs(ni - gi), abs(nj - gj)
                h = max(ddx, ddy) + 0.41421356237 * min(ddx, ddy)
                heapq.heappush(heap, (ng + h, nxt))
    if not closed[goal]:
        return np.empty((0, 2), dtype=np.int64)
    return _path_cells(parent, goal, nx)  # the path read-out, shared (not what is compared)


@numba.njit
def reference_line_free(occ: np.ndarray, j0: int, i0: int, j1: int, i1: int) -> bool:
    """The reference line-of-sight check: ``_line_free``'s samples, visited in order."""
    n = int(max(abs(i1 - i0), abs(j1 - j0)) * 3) + 1
    for s in range(n + 1):
        t = s / n
        x = i0 + 0.5 + (i1 - i0) * t
        y = j0 + 0.5 + (j1 - j0) * t
        for ox in (-0.3, 0.3):
            for oy in (-0.3, 0.3):
                ii = int(x + ox)
                jj = int(y + oy)
                if occ[jj, ii]:
                    return False
    return True


@numba.njit
def reference_shortcut(occ: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """``_shortcut`` on the reference line check, verbatim."""
    keep = [0]
    k = 0
    n = cells.shape[0]
    while k < n - 1:
        nxt = k + 1
        for m in range(n - 1, k + 1, -1):
            if reference_line_free(occ, cells[k, 0], cells[k, 1], cells[m, 0], cells[m, 1]):
                nxt = m
                break
        keep.append(nxt)
        k = nxt
    return np.array(keep)


def reference_grid_astar(occ: np.ndarray, res: float, start: np.ndarray,
                         goal: np.ndarray) -> np.ndarray | None:
    """``grid_astar`` before its post-processing moved into a kernel, on the references."""
    ny, nx = occ.shape
    sj, si = min(max(int(start[1] / res), 0), ny - 1), min(max(int(start[0] / res), 0), nx - 1)
    gj, gi = min(max(int(goal[1] / res), 0), ny - 1), min(max(int(goal[0] / res), 0), nx - 1)
    if occ[sj, si] or occ[gj, gi]:
        return None
    cells = reference_astar(occ, sj, si, gj, gi)
    if cells.shape[0] == 0:
        return None
    keep = reference_shortcut(occ, cells)
    pts = (cells[keep][:, ::-1].astype(np.float64) + 0.5) * res
    pts[0] = start
    pts[-1] = goal
    return pts


def assert_same(occ: np.ndarray, sj: int, si: int, gj: int, gi: int) -> None:
    """Both entry points (fresh arrays; the shared scratch ``grid_astar`` uses, which must be
    back to its initial contents afterwards) equal the reference."""
    want = reference_astar(occ, sj, si, gj, gi)
    scratch = _ASTAR_SCRATCH.get(occ.size)
    for got in (_astar(occ, sj, si, gj, gi), _astar_in(occ, sj, si, gj, gi, *scratch)):
        assert got.dtype == want.dtype and got.shape == want.shape
        assert np.array_equal(got, want), (sj, si, gj, gi)
    g, parent, where = scratch[:3]
    assert np.all(g == np.inf) and np.all(parent == -1) and np.all(where == -1)
    if want.shape[0]:
        assert np.array_equal(_shortcut(occ, want), reference_shortcut(occ, want))


@settings(max_examples=300, deadline=None)
@given(occ=grids, data=st.data())
def test_line_free_equals_reference(occ: np.ndarray, data: st.DataObject) -> None:
    """Any two cells (free or not) of a random grid: the same answer in any sample order."""
    ny, nx = occ.shape
    j0, i0 = data.draw(st.integers(0, ny - 1)), data.draw(st.integers(0, nx - 1))
    j1, i1 = data.draw(st.integers(0, ny - 1)), data.draw(st.integers(0, nx - 1))
    assert _line_free(occ, j0, i0, j1, i1) == reference_line_free(occ, j0, i0, j1, i1)


@settings(max_examples=400, deadline=None)
@given(occ=grids, data=st.data())
def test_astar_equals_reference_on_random_grids(occ: np.ndarray, data: st.DataObject) -> None:
    """Any start and goal, free or occupied (the kernel itself does not refuse occupied ends;
    ``grid_astar`` does), on grids from empty (the most ties between equal f) to cluttered."""
    ny, nx = occ.shape
    sj, si = data.draw(st.integers(0, ny - 1)), data.draw(st.integers(0, nx - 1))
    gj, gi = data.draw(st.integers(0, ny - 1)), data.draw(st.integers(0, nx - 1))
    assert_same(occ, sj, si, gj, gi)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_astar_equals_reference_on_warehouse_maps(seed: int) -> None:
    """Generated warehouses with discs of blockers as robot replanning adds them
    (``plan_around``): many random free start/goal cells, and ``grid_astar`` (waypoints [m])
    between random points against the reference pipeline, twice each."""
    rng = np.random.default_rng(seed)
    layout = generate_layout(WorldConfig(n_walls=4 * seed), rng)
    base = layout.occupancy(ROBOT_INFLATE)
    for trial in range(12):
        xy = rng.uniform([0.0, 0.0], [layout.width, layout.height], size=(trial, 2))
        occ = block_grid(base, layout.resolution, xy, 0.7) if trial else base
        fj, fi = np.nonzero(~occ)
        for a, b in rng.integers(0, fj.size, size=(25, 2)):
            assert_same(occ, int(fj[a]), int(fi[a]), int(fj[b]), int(fi[b]))
        for _ in range(20):  # any points in the map, free or not
            start, goal = rng.uniform([0.0, 0.0], [layout.width, layout.height], size=(2, 2))
            want = reference_grid_astar(occ, layout.resolution, start, goal)
            for _again in range(2):  # the kernel keeps no state between calls
                got = grid_astar(occ, layout.resolution, start, goal)
                assert (got is None) == (want is None)
                if want is not None:
                    assert got is not None and got.dtype == want.dtype
                    assert np.array_equal(got, want)
