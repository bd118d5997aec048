"""Layouts (iknap_env.sim.layout): generation, ASCII maps, grid A*, geodesic distances."""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from iknap_env.config import WorldConfig
from iknap_env.sim.layout import (
    COARSE,
    dijkstra_row,
    generate_layout,
    grid_astar,
    layout_from_ascii,
)
from tests.conftest import make_sim

HUMAN_INFLATE = 0.25 + 0.05  # what Simulation and the crowd plan humans with
ROBOT_INFLATE = 0.3 + 0.1


# --------------------------------------------------------------------------- helpers
def flood_fill(free: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """4-connected reachability from ``start`` (j, i). 8-connected moves without corner cutting
    reach exactly the same cells."""
    seen = np.zeros_like(free, dtype=bool)
    if not free[start]:
        return seen
    seen[start] = True
    todo = deque([start])
    ny, nx = free.shape
    while todo:
        j, i = todo.popleft()
        for dj, di in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            a, b = j + dj, i + di
            if 0 <= a < ny and 0 <= b < nx and free[a, b] and not seen[a, b]:
                seen[a, b] = True
                todo.append((a, b))
    return seen


def octile_dijkstra(free: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """Reference shortest path lengths [cells] on the 8-connected grid, no corner cutting."""
    import heapq

    ny, nx = free.shape
    dist = np.full(free.shape, np.inf)
    dist[start] = 0.0
    heap = [(0.0, start)]
    while heap:
        d, (j, i) = heapq.heappop(heap)
        if d > dist[j, i]:
            continue
        for dj in (-1, 0, 1):
            for di in (-1, 0, 1):
                a, b = j + dj, i + di
                if (dj, di) == (0, 0) or not (0 <= a < ny and 0 <= b < nx) or not free[a, b]:
                    continue
                if dj and di and not (free[j, b] and free[a, i]):
                    continue
                nd = d + (math.sqrt(2.0) if dj and di else 1.0)
                if nd < dist[a, b]:
                    dist[a, b] = nd
                    heapq.heappush(heap, (nd, (a, b)))
    return dist


def blocked_samples(path: np.ndarray, occ: np.ndarray, res: float, per_cell: int = 20) -> list:
    """Points sampled densely along every segment of ``path`` that fall in occupied cells."""
    bad = []
    ny, nx = occ.shape
    for a, b in zip(path[:-1], path[1:], strict=True):
        n = max(2, int(np.hypot(*(b - a)) / res * per_cell))
        for t in np.linspace(0.0, 1.0, n):
            p = a + t * (b - a)
            j, i = min(int(p[1] / res), ny - 1), min(int(p[0] / res), nx - 1)
            if occ[j, i]:
                bad.append(tuple(p))
    return bad


def path_length(path: np.ndarray) -> float:
    return float(np.hypot(*np.diff(path, axis=0).T).sum())


# --------------------------------------------------------------------------- generation
@pytest.mark.parametrize("n_walls", [0, 4, 14])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_generated_stations_are_mutually_reachable(seed: int, n_walls: int) -> None:
    layout = generate_layout(WorldConfig(n_walls=n_walls), np.random.default_rng(seed))
    assert int(np.count_nonzero(layout.kinds == 1)) == n_walls
    occ = layout.occupancy(HUMAN_INFLATE)
    st0 = layout.cell_of(layout.stations[0])
    reach = flood_fill(~occ, st0)
    for k, s in enumerate(layout.stations):
        assert reach[layout.cell_of(s)], f"station {k} at {s} unreachable from station 0"
    # and A* agrees, pairwise for a few pairs (A* is symmetric in reachability)
    for a, b in [(0, -1), (1, len(layout.stations) // 2), (-2, 2)]:
        assert layout.plan(layout.stations[a], layout.stations[b], HUMAN_INFLATE) is not None


def test_too_many_walls_is_rejected() -> None:
    with pytest.raises(ValueError, match="n_walls"):
        generate_layout(WorldConfig(n_walls=50), np.random.default_rng(0))


@pytest.mark.parametrize("seed", [0, 3])
def test_simulation_places_reachable_starts_goals_and_humans(seed: int) -> None:
    sim = make_sim(seed, n_robots=4, n_humans=4, n_walls=6)
    layout = sim.layout
    for i in range(sim.n):
        start = sim.world.robot_pos[i]
        assert layout.plan(start, sim.goal[i], ROBOT_INFLATE) is not None, f"robot {i}"
        assert np.hypot(*(sim.goal[i] - start)) >= sim.cfg.robots.min_goal_distance
    for h, p in enumerate(sim.world.human_pos):
        assert layout.plan(layout.stations[0], p, HUMAN_INFLATE) is not None, f"human {h}"


# --------------------------------------------------------------------------- ASCII maps
def test_ascii_boxes_kinds_perimeter_and_stations() -> None:
    layout = layout_from_ascii(
        """
        xxx..##
        .S...x.
        ...S...
        """,
        cell=2.0,
    )
    assert (layout.width, layout.height) == (14.0, 6.0)
    inner = layout.boxes[layout.kinds != 2]
    kinds = layout.kinds[layout.kinds != 2]
    # the first line is the top row; a run of equal characters is one box
    expected = {((0.0, 4.0, 6.0, 6.0), 0), ((10.0, 4.0, 14.0, 6.0), 1), ((10.0, 2.0, 12.0, 4.0), 0)}
    assert {(tuple(b), int(k)) for b, k in zip(inner, kinds, strict=True)} == expected
    # the perimeter encloses the map
    perim = layout.boxes[layout.kinds == 2]
    assert len(perim) == 4
    assert perim[:, 0].min() < 0 and perim[:, 1].min() < 0
    assert perim[:, 2].max() > 14.0 and perim[:, 3].max() > 6.0
    assert sorted(map(tuple, layout.stations)) == [(3.0, 3.0), (7.0, 1.0)]


def test_ascii_without_stations_gets_default_free_stations() -> None:
    layout = layout_from_ascii("......\n..xx..\n......")
    assert len(layout.stations) >= 2
    for s in layout.stations:
        assert layout.is_free(s, 0.0)


def test_ascii_row_runs_split_by_other_characters() -> None:
    layout = layout_from_ascii("x#x.xx")
    inner = layout.boxes[layout.kinds != 2]
    assert sorted(map(tuple, inner)) == [(0, 0, 1, 1), (1, 0, 2, 1), (2, 0, 3, 1), (4, 0, 6, 1)]


@pytest.mark.parametrize(
    "text, match",
    [
        ("...\n....\n...", "different lengths"),
        ("..a\n...", r"characters \['a'\]"),
        ("", "empty"),
        ("\n   \n", "empty"),
    ],
)
def test_bad_ascii_names_the_problem(text: str, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        layout_from_ascii(text)


def test_bad_ascii_through_config() -> None:
    from iknap_env.config import EnvConfig

    cfg = EnvConfig().replace(ascii_map="..?\n...")
    with pytest.raises(ValueError, match="row 0"):
        generate_layout(cfg.world, np.random.default_rng(0))


# --------------------------------------------------------------------------- A*
def test_plan_avoids_inflated_obstacles_in_generated_layout() -> None:
    layout = generate_layout(WorldConfig(n_walls=6), np.random.default_rng(5))
    occ = layout.occupancy(ROBOT_INFLATE)
    rng = np.random.default_rng(1)
    pts = layout.sample_free(20, rng, ROBOT_INFLATE)
    planned = 0
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        path = layout.plan(a, b, ROBOT_INFLATE)
        assert path is not None
        planned += 1
        np.testing.assert_array_equal(path[0], a)
        np.testing.assert_array_equal(path[-1], b)
        assert blocked_samples(path, occ, layout.resolution) == []
    assert planned == 19


def test_plan_into_an_obstacle_is_none() -> None:
    layout = layout_from_ascii("......\n..xx..\n......")
    assert layout.plan(np.array([0.5, 1.5]), np.array([2.5, 1.5]), 0.2) is None


grids = st.integers(3, 9).flatmap(
    lambda ny: st.integers(3, 9).flatmap(
        lambda nx: st.lists(st.lists(st.booleans(), min_size=nx, max_size=nx),
                            min_size=ny, max_size=ny)))


@settings(max_examples=150, deadline=None)
@given(rows=grids, data=st.data())
def test_astar_matches_flood_fill_and_is_short(rows: list, data: st.DataObject) -> None:
    occ = np.array(rows, dtype=bool)
    ny, nx = occ.shape
    res = 0.5
    sj, si = data.draw(st.integers(0, ny - 1)), data.draw(st.integers(0, nx - 1))
    gj, gi = data.draw(st.integers(0, ny - 1)), data.draw(st.integers(0, nx - 1))
    occ[sj, si] = occ[gj, gi] = False
    start = np.array([(si + 0.5) * res, (sj + 0.5) * res])
    goal = np.array([(gi + 0.5) * res, (gj + 0.5) * res])
    path = grid_astar(occ, res, start, goal)
    connected = bool(flood_fill(~occ, (sj, si))[gj, gi])
    assert (path is not None) == connected
    if path is None:
        return
    assert blocked_samples(path, occ, res) == []
    optimal = octile_dijkstra(~occ, (sj, si))[gj, gi] * res
    euclid = float(np.hypot(*(goal - start)))
    assert euclid - 1e-9 <= path_length(path) <= optimal + 1e-9


# --------------------------------------------------------------------------- geodesic
def test_geodesic_equals_euclidean_in_open_space() -> None:
    layout = layout_from_ascii("\n".join(["." * 12] * 8))
    c = lambda i, j: np.array([(i + 0.5) * COARSE, (j + 0.5) * COARSE])  # noqa: E731
    assert layout.geodesic(c(2, 3), c(18, 3)) == pytest.approx(16 * COARSE)
    assert layout.geodesic(c(4, 2), c(4, 13)) == pytest.approx(11 * COARSE)
    assert layout.geodesic(c(2, 2), c(12, 12)) == pytest.approx(10 * COARSE * math.sqrt(2))
    assert layout.geodesic(c(5, 5), c(5, 5)) == 0.0


def test_geodesic_is_at_least_euclidean_and_walks_around_walls() -> None:
    layout = layout_from_ascii(
        """
        ..........
        ..........
        ####x####.
        ..........
        ..........
        """
    )
    a, b = np.array([1.25, 1.25]), np.array([1.25, 3.75])
    d = layout.geodesic(a, b)
    # the only gap is at the right end: about 2 * 8.5 m of detour
    assert d > 15.0
    rng = np.random.default_rng(0)
    pts = layout.sample_free(30, rng, 0.3)
    for p, q in zip(pts[:-1], pts[1:], strict=True):
        g = layout.geodesic(p, q)
        assert math.isfinite(g)
        # both ends snap to coarse cell centres: allow that quantisation
        assert g >= np.hypot(*(p - q)) - COARSE * math.sqrt(2) - 1e-9


def test_geodesic_unreachable_is_inf() -> None:
    layout = layout_from_ascii("....\n####\n....")
    assert layout.geodesic(np.array([1.25, 0.25]), np.array([1.25, 2.75])) == math.inf


def heapq_dijkstra_row(free: np.ndarray, src: int) -> np.ndarray:
    """The same relaxation as ``dijkstra_row`` with Python's heapq (lazy deletion)."""
    import heapq

    ny, nx = free.shape
    out = np.full(nx * ny, np.inf)
    out[src] = 0.0
    heap = [(0.0, src)]
    steps = [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)]
    while heap:
        d, cur = heapq.heappop(heap)
        if d > out[cur]:
            continue
        cj, ci = divmod(cur, nx)
        for k, (di, dj) in enumerate(steps):
            ni, nj = ci + di, cj + dj
            if not (0 <= ni < nx and 0 <= nj < ny) or not free[nj, ni]:
                continue
            if k >= 4 and not (free[cj, ni] and free[nj, ci]):
                continue
            nxt = nj * nx + ni
            nd = d + (0.5 if k < 4 else 0.7071067811865476)
            if nd < out[nxt]:
                out[nxt] = nd
                heapq.heappush(heap, (nd, nxt))
    return out


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(0.0, 0.45), st.integers(3, 25), st.integers(3, 25))
def test_dijkstra_row_equals_a_heapq_dijkstra_bit_for_bit(seed: int, density: float, nx: int,
                                                         ny: int) -> None:
    rng = np.random.default_rng(seed)
    free = rng.random((ny, nx)) >= density
    cells = np.flatnonzero(free)
    if cells.size == 0:
        return
    src = int(rng.choice(cells))
    row = np.empty(nx * ny)
    dijkstra_row(free, src, row)
    np.testing.assert_array_equal(row, heapq_dijkstra_row(free, src))
    # and the lengths are those of the octile reference (0.5 m cells)
    ref = octile_dijkstra(free, divmod(src, nx)).ravel() * 0.5
    np.testing.assert_allclose(row, ref, rtol=1e-12)


@pytest.mark.parametrize("seed", [0, 1])
def test_dijkstra_row_on_warehouse_maps_equals_a_heapq_dijkstra(seed: int) -> None:
    """The bucket queue on the default warehouse's coarse grid (60 x 40 cells, long
    distances: many buckets), from sources all over the map."""
    from iknap_env.config import EnvConfig
    from iknap_env.sim.layout import generate_layout

    free = generate_layout(EnvConfig().world, np.random.default_rng(seed)).coarse_free
    row = np.empty(free.size)
    for src in np.flatnonzero(free)[::97]:
        dijkstra_row(free, int(src), row)
        assert row.tobytes() == heapq_dijkstra_row(free, int(src)).tobytes()


def test_geo_rows_store_grows_and_keeps_rows() -> None:
    layout = layout_from_ascii("\n".join(["." * 12] * 8))
    geo = layout.geo
    cap = geo.rows.shape[0]
    cells = np.arange(min(cap + 5, geo.n_cells))
    rows = layout.geodesic_rows(cells)
    assert len(geo) == cells.size and geo.rows.shape[0] >= cells.size
    for c in (0, 7, cells[-1]):
        row = np.empty(geo.n_cells)
        dijkstra_row(layout.coarse_free, int(c), row)
        np.testing.assert_array_equal(rows[c], row.astype(np.float32))
