"""Warehouse layouts: generation, ASCII maps, occupancy grids, grid A* and geodesic distances.

Units are metres. The interior of a warehouse is ``[0, width] x [0, height]``; static obstacles
(shelves, interior walls and the perimeter wall) are axis-aligned boxes ``(xmin, ymin, xmax,
ymax)``. Two grids are derived from the boxes:

* a *fine* occupancy grid (``grid_resolution``, default 0.25 m) used for A* path planning after
  inflation by the robot radius, and
* a *coarse* free-space grid (0.5 m) on which shortest walking distances (geodesic distances)
  are computed lazily, one source row at a time; navigation uses them to bound where a worker
  who was last seen ``t`` seconds ago could be (distance <= walking speed * t).

A* and Dijkstra are small numba kernels: SciPy's graph routines would need a sparse graph per
layout and give no path smoothing, and no maintained package offers grid A* on numpy arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numba
import numpy as np

from iknap_env.config import WorldConfig

__all__ = ["Layout", "PlacementError", "generate_layout", "layout_from_ascii", "grid_astar",
           "dijkstra_row"]

_SQRT2 = math.sqrt(2.0)
COARSE = 0.5  # [m] cell of the geodesic-distance grid
#: [m] the steps of a geodesic row (``dijkstra_row``): to a side neighbour, to a diagonal one
_ROW_STEP, _ROW_DIAGONAL = 0.5, 0.7071067811865476


class PlacementError(ValueError):
    """The warehouse cannot hold what the config asks for (shelf rows, cross-aisles, walls,
    bodies at their separations): raised while laying out or placing an episode."""


# --------------------------------------------------------------------------- numba kernels
@numba.njit(cache=True)
def _rasterize(boxes: np.ndarray, nx: int, ny: int, res: float, inflate: float) -> np.ndarray:
    """Cells whose centre lies inside a box grown by ``inflate`` (Minkowski sum with a disc)."""
    occ = np.zeros((ny, nx), dtype=np.bool_)
    for k in range(boxes.shape[0]):
        x0, y0, x1, y1 = boxes[k, 0], boxes[k, 1], boxes[k, 2], boxes[k, 3]
        i0 = max(0, int((x0 - inflate) / res) - 1)
        i1 = min(nx - 1, int((x1 + inflate) / res) + 1)
        j0 = max(0, int((y0 - inflate) / res) - 1)
        j1 = min(ny - 1, int((y1 + inflate) / res) + 1)
        for j in range(j0, j1 + 1):
            cy = (j + 0.5) * res
            for i in range(i0, i1 + 1):
                cx = (i + 0.5) * res
                dx = max(x0 - cx, 0.0, cx - x1)
                dy = max(y0 - cy, 0.0, cy - y1)
                if dx * dx + dy * dy < inflate * inflate or (dx == 0.0 and dy == 0.0):
                    occ[j, i] = True
    return occ


@numba.njit(cache=True)
def _lex_sift_up(key: np.ndarray, val: np.ndarray, where: np.ndarray, i: int) -> None:
    """Sift heap entry ``i`` up; entries are ordered by (key, val) lexicographically."""
    k, v = key[i], val[i]
    while i > 0:
        parent = (i - 1) >> 1
        pk = key[parent]
        if pk < k or (pk == k and val[parent] < v):
            break
        key[i] = pk
        val[i] = val[parent]
        where[val[i]] = i
        i = parent
    key[i] = k
    val[i] = v
    where[v] = i


@numba.njit(cache=True)
def _lex_sift_down(key: np.ndarray, val: np.ndarray, where: np.ndarray, size: int) -> None:
    """Sift the root entry down; entries are ordered by (key, val) lexicographically; the
    lesser child is picked without a branch (``c += less``: ~15% faster A*, the pick is
    unpredictable)."""
    k, v = key[0], val[0]
    i = 0
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        if c + 1 < size:
            k0, k1 = key[c], key[c + 1]
            c += (k1 < k0) | ((k1 == k0) & (val[c + 1] < val[c]))
        ck = key[c]
        if ck > k or (ck == k and val[c] > v):
            break
        key[i] = ck
        val[i] = val[c]
        where[val[i]] = i
        i = c
    key[i] = k
    val[i] = v
    where[v] = i


@numba.njit(cache=True)
def _path_cells(parent: np.ndarray, goal: int, nx: int) -> np.ndarray:
    """The (row, col) cells [k, 2] from the search's start to ``goal``, following ``parent``
    links (-1 at the start)."""
    count = 0
    c = goal
    while c != -1:
        count += 1
        c = parent[c]
    out = np.empty((count, 2), dtype=np.int64)
    c = goal
    for k in range(count - 1, -1, -1):
        out[k, 0] = c // nx
        out[k, 1] = c % nx
        c = parent[c]
    return out


@numba.njit(cache=True)
def _astar_in(occ: np.ndarray, sj: int, si: int, gj: int, gi: int, g: np.ndarray,
              parent: np.ndarray, where: np.ndarray, key: np.ndarray, val: np.ndarray,
              touched: np.ndarray) -> np.ndarray:
    """:func:`_astar` in caller-owned scratch arrays of at least ``occ.size`` entries: ``g``
    all inf, ``parent`` and ``where`` all -1 on entry, and so again on return (only the cells
    the search reached are reset, listed in ``touched``; ``key``, ``val``, ``touched`` need no
    contents). Filling three grid-sized arrays per call cost ~5% of a typical search."""
    ny, nx = occ.shape
    start = sj * nx + si
    goal = gj * nx + gi
    g[start] = 0.0
    key[0], val[0], where[start] = 0.0, start, 0
    touched[0] = start
    n_touched = 1
    size = 1
    di = (1, -1, 0, 0, 1, 1, -1, -1)
    dj = (0, 0, 1, -1, 1, -1, 1, -1)
    while size > 0:
        cur = val[0]
        where[cur] = -2
        size -= 1
        if size > 0:
            key[0], val[0] = key[size], val[size]
            _lex_sift_down(key, val, where, size)
        if cur == goal:
            break
        cj, ci = cur // nx, cur % nx
        gc = g[cur]
        for k in range(8):
            ni, nj = ci + di[k], cj + dj[k]
            if ni < 0 or nj < 0 or ni >= nx or nj >= ny or occ[nj, ni]:
                continue
            if k >= 4 and (occ[cj, ni] or occ[nj, ci]):
                continue
            nxt = nj * nx + ni
            step = 1.0 if k < 4 else 1.4142135623730951
            ng = gc + step
            if ng < g[nxt]:
                g[nxt] = ng
                parent[nxt] = cur
                slot = where[nxt]
                if slot == -2:
                    continue
                if slot == -1:
                    slot = size
                    size += 1
                    touched[n_touched] = nxt
                    n_touched += 1
                ddx, ddy = abs(ni - gi), abs(nj - gj)
                h = max(ddx, ddy) + 0.41421356237 * min(ddx, ddy)
                key[slot] = ng + h
                val[slot] = nxt
                _lex_sift_up(key, val, where, slot)
    out = _path_cells(parent, goal, nx) if where[goal] == -2 else np.empty((0, 2), dtype=np.int64)
    for q in range(n_touched):
        c = touched[q]
        g[c] = np.inf
        parent[c] = -1
        where[c] = -1
    return out


@numba.njit(cache=True)
def _astar(occ: np.ndarray, sj: int, si: int, gj: int, gi: int) -> np.ndarray:
    """8-connected A* (octile heuristic, no corner cutting): cells [k, 2] (j, i), or empty.

    The open set is an indexed binary heap with decrease-key, ordered by (f, cell index)
    lexicographically (about twice as fast as numba's ``heapq`` on a list of ``(f, cell)``
    tuples with lazy deletion). It pops the least (f, cell) among open cells, as such a tuple
    heap does once it skips stale and closed entries, so both expand the cells in the same
    order and find the same path to the last bit; as in the tuple heap, ``g``/``parent`` of a
    closed cell are still lowered when a shorter way to it turns up (it is not reopened).
    ``grid_astar`` runs the same search in reused scratch arrays (:func:`_astar_in`)."""
    n = occ.size
    return _astar_in(occ, sj, si, gj, gi, np.full(n, np.inf), np.full(n, -1, dtype=np.int64),
                     np.full(n, -1, dtype=np.int64), np.empty(n), np.empty(n, dtype=np.int64),
                     np.empty(n, dtype=np.int64))  # fmt: skip


class AStarWork(NamedTuple):
    """The scratch arrays of :func:`_astar_in` ([cells]; see it for their meaning)."""

    g: np.ndarray
    parent: np.ndarray  # int64
    where: np.ndarray  # int64
    key: np.ndarray
    val: np.ndarray  # int64
    touched: np.ndarray  # int64


class _AStarScratch:
    """The scratch arrays of :func:`_astar_in`, grown to the largest grid seen. Kernels hold
    the GIL, so one set serves every caller in the process."""

    def __init__(self) -> None:
        self.n = -1
        self.fields: tuple[np.ndarray, ...] = ()  # an AStarWork's, as the kernel takes them

    def get(self, n: int) -> tuple[np.ndarray, ...]:
        if n > self.n:
            self.n = n
            self.fields = tuple(AStarWork(
                g=np.full(n, np.inf), parent=np.full(n, -1, dtype=np.int64),
                where=np.full(n, -1, dtype=np.int64), key=np.empty(n),
                val=np.empty(n, dtype=np.int64), touched=np.empty(n, dtype=np.int64)))
        return self.fields


_ASTAR_SCRATCH = _AStarScratch()


@numba.njit(cache=True)
def _line_free(occ: np.ndarray, j0: int, i0: int, j1: int, i1: int) -> bool:
    """Supercover-style check that the straight line between two cell centres stays free.

    The samples are visited with a stride of 16 first, then the ones in between: the answer
    (all samples free) does not depend on the order, and a blocked line (most of those
    ``_shortcut`` tries) is found after a few samples instead of after the free stretch
    from its start (~3x faster smoothing)."""
    n = int(max(abs(i1 - i0), abs(j1 - j0)) * 3) + 1
    for first in range(16):
        for s in range(first, n + 1, 16):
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


@numba.njit(cache=True)
def _shortcut(occ: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Greedy line-of-sight smoothing of a cell path; returns kept indices."""
    keep = [0]
    k = 0
    n = cells.shape[0]
    while k < n - 1:
        nxt = k + 1
        for m in range(n - 1, k + 1, -1):
            if _line_free(occ, cells[k, 0], cells[k, 1], cells[m, 0], cells[m, 1]):
                nxt = m
                break
        keep.append(nxt)
        k = nxt
    return np.array(keep)


@numba.njit(cache=True)
def _plan_in(occ: np.ndarray, sj: int, si: int, gj: int, gi: int, res: float, sx: float,
             sy: float, gx: float, gy: float, work_fields: tuple) -> np.ndarray:
    """``grid_astar`` past its checks, in one kernel call: :func:`_astar_in`, :func:`_shortcut`
    and the kept cells' centres [m] with the ends replaced by ``(sx, sy)`` and ``(gx, gy)``;
    empty [0, 2] if unreachable. (The numpy version of the last step cost ~5% of a search.)
    ``work_fields`` is ``tuple()`` of an :class:`AStarWork` (numba's dispatcher types a plain
    tuple in C, a NamedTuple by its field names), rebuilt here by class."""
    w = AStarWork(*work_fields)
    cells = _astar_in(occ, sj, si, gj, gi, w.g, w.parent, w.where, w.key, w.val, w.touched)
    if cells.shape[0] == 0:
        return np.empty((0, 2))
    keep = _shortcut(occ, cells)
    pts = np.empty((keep.shape[0], 2))
    for q in range(keep.shape[0]):
        pts[q, 0] = (float(cells[keep[q], 1]) + 0.5) * res
        pts[q, 1] = (float(cells[keep[q], 0]) + 0.5) * res
    pts[0, 0], pts[0, 1] = sx, sy
    pts[-1, 0], pts[-1, 1] = gx, gy
    return pts


@numba.njit(cache=True)
def dijkstra_row(free: np.ndarray, src: int, out: np.ndarray) -> None:
    """Walking distance [m] from coarse cell ``src`` to every coarse cell (inf if unreachable):
    8-connected, 0.5 m and 0.5·√2 m steps, no corner cutting.

    Dijkstra with a bucket queue (Dial's algorithm) instead of a binary heap, about twice as
    fast: buckets are 0.5 m wide, the shortest step, so a cell popped from the current bucket
    is final (any path through a cell not yet settled is at least one step, 0.5 m, longer)
    and the cells of one bucket may be settled in any order; a step reaches at most two
    buckets ahead, so four buckets suffice (a ring of arrays the cells are appended to:
    39 us a row of the default map, 51 with linked lists). The distances are the minimum over
    paths of the left-to-right floating-point sums of their steps, whatever the order in
    which cells are settled (the sum is monotone), so they equal the heap version's to the
    last bit (``tests/sim/test_layout.py`` compares with a heapq Dijkstra on random grids and
    warehouse maps)."""
    ny, nx = free.shape
    n_cells = nx * ny
    w = nx + 2  # a border of blocked cells: neighbours need no bounds checks
    fp = np.zeros((ny + 2) * w, dtype=np.bool_)
    for j in range(ny):
        for i in range(nx):
            fp[(j + 1) * w + i + 1] = free[j, i]
    dist = np.full((ny + 2) * w, np.inf)
    s = (src // nx + 1) * w + src % nx + 1
    dist[s] = 0.0
    cap = 8 * n_cells + 1  # a cell enters a bucket at most once per improving neighbour
    ring = np.empty((4, cap), dtype=np.int32)  # the four buckets' cells, appended in order
    size = np.zeros(4, dtype=np.int64)
    settled = np.zeros((ny + 2) * w, dtype=np.bool_)
    ring[0, 0] = s
    size[0] = 1
    pending = 1
    step = (1, -1, w, -w, w + 1, -w + 1, w - 1, -w - 1)
    # the two orthogonal neighbours a diagonal step must not cut through (steps 4-7)
    side_x = (0, 0, 0, 0, 1, 1, -1, -1)
    side_y = (0, 0, 0, 0, w, -w, w, -w)
    bucket = 0
    while pending > 0:
        b = bucket & 3
        # a step of >= 0.5 m from this bucket lands in a later one: nothing is appended to
        # this bucket while it is read
        for e in range(size[b]):
            pending -= 1
            cur = ring[b, e]
            if settled[cur]:  # an earlier, longer entry of a cell settled since
                continue
            settled[cur] = True
            d = dist[cur]
            for k in range(8):
                nb = cur + step[k]
                if not fp[nb]:
                    continue
                if k >= 4 and (not fp[cur + side_x[k]] or not fp[cur + side_y[k]]):
                    continue
                nd = d + (_ROW_STEP if k < 4 else _ROW_DIAGONAL)
                if nd < dist[nb]:
                    dist[nb] = nd
                    q = int(nd * 2.0) & 3  # its bucket: floor(nd / 0.5), in the ring
                    ring[q, size[q]] = nb
                    size[q] += 1
                    pending += 1
        size[b] = 0
        bucket += 1
    for j in range(ny):
        for i in range(nx):
            out[j * nx + i] = dist[(j + 1) * w + i + 1]


@numba.njit(cache=True)
def row_lower_bound(c0: int, c1: int, nx: int) -> float:
    """A lower bound [m] of every value a geodesic row of coarse cell ``c0`` can hold at cell
    ``c1`` (:func:`dijkstra_row`; ``nx`` cells a row): the free-plane distance of its steps,
    min(|di|, |dj|) diagonal steps and the rest side steps, which no path on the grid
    undercuts, shrunk by the rounding of the row's sums and of its float32 store (relative
    2^-24 < 1e-6) and by 1e-6 m."""
    di = abs(c0 % nx - c1 % nx)
    dj = abs(c0 // nx - c1 // nx)
    lo, hi = min(di, dj), max(di, dj)
    return (lo * _ROW_DIAGONAL + (hi - lo) * _ROW_STEP) * (1.0 - 1e-6) - 1e-6


class GeoRows:
    """Geodesic-distance rows computed so far, stored compactly: ``rows[slot[c]]`` is the
    float32 distance row [n_cells] of coarse cell ``c`` when ``slot[c] >= 0``; ``used[0]`` rows
    are filled. Kernels that fill rows (``nav.avoidance.speed_caps``) only add while
    ``used[0] < len(rows)`` and otherwise compute the row without keeping it; ``kernel_args``
    (what callers hand to such kernels) first doubles the store once it is half full.

    An episode needs ~100 of the ~2,400 rows of the default map: a dense n_cells² matrix
    (23 MB) cost more in first-touch page faults (transparent huge pages) than the rows did
    to compute."""

    def __init__(self, n_cells: int, capacity: int = 128):
        self.n_cells = n_cells
        self.rows = np.empty((min(capacity, n_cells), n_cells), dtype=np.float32)
        self.slot = np.full(n_cells, -1, dtype=np.int64)
        self.used = np.zeros(1, dtype=np.int64)

    def reserve(self, extra: int) -> None:
        """Make room for ``extra`` more rows (capacity doubles)."""
        need = min(int(self.used[0]) + extra, self.n_cells)
        if need > self.rows.shape[0]:
            cap = min(max(need, 2 * self.rows.shape[0]), self.n_cells)
            rows = np.empty((cap, self.n_cells), dtype=np.float32)
            rows[: self.used[0]] = self.rows[: self.used[0]]
            self.rows = rows

    def kernel_args(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rows, slot, used) for a kernel that may add rows, with room for as many rows again
        as are stored (the capacity doubles once it is half full)."""
        if 2 * int(self.used[0]) > self.rows.shape[0]:
            self.reserve(self.rows.shape[0])
        return self.rows, self.slot, self.used

    def __len__(self) -> int:
        return int(self.used[0])


# --------------------------------------------------------------------------- layout
@dataclass
class Layout:
    """A static warehouse map: boxes plus derived grids. Build with ``generate_layout`` or
    ``layout_from_ascii``."""

    width: float
    height: float
    boxes: np.ndarray  # float64 [K, 4] static obstacles, perimeter wall included
    kinds: np.ndarray  # int8 [K]: 0 shelf, 1 interior wall, 2 perimeter wall
    stations: np.ndarray  # float64 [S, 2] human work stations (picking points)
    resolution: float = 0.25
    _occ_cache: dict[float, np.ndarray] = field(default_factory=dict, repr=False)
    _geo: GeoRows | None = field(default=None, repr=False)
    _free_space: tuple[float, float] | None = field(default=None, repr=False)

    # -- grids
    @property
    def shape(self) -> tuple[int, int]:
        return (math.ceil(self.height / self.resolution), math.ceil(self.width / self.resolution))

    def occupancy(self, inflate: float = 0.0) -> np.ndarray:
        """Fine occupancy grid bool [ny, nx], boxes grown by ``inflate`` metres (cached)."""
        key = round(inflate, 6)
        if key not in self._occ_cache:
            ny, nx = self.shape
            occ = _rasterize(self.boxes, nx, ny, self.resolution, float(inflate))
            occ[0, :] = occ[-1, :] = True
            occ[:, 0] = occ[:, -1] = True
            self._occ_cache[key] = occ
        return self._occ_cache[key]

    def cell_of(self, xy: np.ndarray) -> tuple[int, int]:
        ny, nx = self.shape
        i = min(max(int(xy[0] / self.resolution), 0), nx - 1)
        j = min(max(int(xy[1] / self.resolution), 0), ny - 1)
        return j, i

    def cell_center(self, j: int, i: int) -> np.ndarray:
        return np.array([(i + 0.5) * self.resolution, (j + 0.5) * self.resolution])

    def is_free(self, xy: np.ndarray, inflate: float) -> bool:
        j, i = self.cell_of(xy)
        return not bool(self.occupancy(inflate)[j, i])

    # -- planning
    def plan(self, start: np.ndarray, goal: np.ndarray, inflate: float) -> np.ndarray | None:
        """Grid A* on the occupancy grid inflated by ``inflate``; smoothed waypoints [W, 2]
        from ``start`` to ``goal`` (both included), or None when unreachable."""
        return grid_astar(self.occupancy(inflate), self.resolution, start, goal)

    # -- geodesic distances (coarse grid, lazy rows)
    @property
    def coarse_free(self) -> np.ndarray:
        if self._geo is None:
            self._init_geo()
        return self._coarse_free

    @property
    def geo(self) -> GeoRows:
        """The lazily filled geodesic-distance rows of this layout (shared with navigation)."""
        if self._geo is None:
            self._init_geo()
        assert self._geo is not None
        return self._geo

    def coarse_free_space(self) -> tuple[float, float]:
        """(free area [m²] of the coarse grid, at least 1; its fraction of the grid's cells):
        what the blind-spot rule spreads an unlocated worker over (``MapView.free_area`` and
        ``free_frac``), computed once per layout."""
        if self._free_space is None:
            free = self.coarse_free
            n_free = int(np.count_nonzero(free))
            self._free_space = (max(n_free * COARSE * COARSE, 1.0), n_free / free.size)
        return self._free_space

    def geo_args(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rows, slot, used) of ``geo``: the arguments the numba kernels take
        (``GeoRows.kernel_args``)."""
        return self.geo.kernel_args()

    def _init_geo(self) -> None:
        nx, ny = math.ceil(self.width / COARSE), math.ceil(self.height / COARSE)
        self._coarse_free = ~_rasterize(self.boxes, nx, ny, COARSE, 0.0)
        self._coarse_shape = (ny, nx)
        self._geo = GeoRows(nx * ny)

    def coarse_index(self, xy: np.ndarray) -> np.ndarray:
        """Coarse cell index of points [..., 2] (clamped to the map; shelves are allowed —
        callers snap to free cells when needed)."""
        if self._geo is None:
            self._init_geo()
        ny, nx = self._coarse_shape
        xy = np.asarray(xy, dtype=np.float64)
        i = np.clip((xy[..., 0] / COARSE).astype(np.int64), 0, nx - 1)
        j = np.clip((xy[..., 1] / COARSE).astype(np.int64), 0, ny - 1)
        return j * nx + i

    def geodesic_rows(self, sources: np.ndarray) -> np.ndarray:
        """Distance matrix rows [k, n_coarse] for coarse source indices (computed on demand)."""
        geo = self.geo
        sources = np.asarray(sources, dtype=np.int64)
        geo.reserve(int(np.unique(sources).size))
        row = np.empty(geo.n_cells, dtype=np.float64)
        for s in np.unique(sources):
            if geo.slot[s] < 0:
                dijkstra_row(self._coarse_free, int(s), row)
                k = int(geo.used[0])
                geo.rows[k] = row
                geo.slot[s] = k
                geo.used[0] = k + 1
        return geo.rows[geo.slot[sources]]

    def geodesic(self, a: np.ndarray, b: np.ndarray) -> float:
        """Walking distance [m] between two points on the coarse grid (inf if disconnected)."""
        ia, ib = self.coarse_index(a), self.coarse_index(b)
        return float(self.geodesic_rows(np.array([ia]))[0, ib])

    # -- sampling
    def sample_free(self, k: int, rng: np.random.Generator, inflate: float,
                    min_sep: float = 0.0, avoid: np.ndarray | None = None,
                    tries: int = 2000) -> np.ndarray:
        """``k`` random points in free space (grid cells free after inflation), at least
        ``min_sep`` apart from each other and from ``avoid`` points."""
        occ = self.occupancy(inflate)
        free_j, free_i = np.nonzero(~occ)
        if free_j.size == 0:
            raise PlacementError("layout has no free cell for the requested clearance")
        pts: list[np.ndarray] = []
        others = [] if avoid is None else list(np.asarray(avoid).reshape(-1, 2))
        for _ in range(tries):
            if len(pts) == k:
                break
            c = int(rng.integers(free_j.size))
            p = self.cell_center(int(free_j[c]), int(free_i[c]))
            if all(np.hypot(*(p - q)) >= min_sep for q in pts + others):
                pts.append(p)
        if len(pts) < k:
            raise PlacementError(
                f"the layout holds only {len(pts)} of the {k} requested bodies with {min_sep} m "
                f"separation; allowed: fewer robots/humans or a larger warehouse")
        return np.array(pts, dtype=np.float64).reshape(k, 2)


def grid_astar(occ: np.ndarray, res: float, start: np.ndarray,
               goal: np.ndarray) -> np.ndarray | None:
    """A* from ``start`` to ``goal`` [m] on an occupancy grid, smoothed by line-of-sight
    shortcuts; waypoints [W, 2] with both ends included, or None if unreachable."""
    ny, nx = occ.shape
    sj, si = min(max(int(start[1] / res), 0), ny - 1), min(max(int(start[0] / res), 0), nx - 1)
    gj, gi = min(max(int(goal[1] / res), 0), ny - 1), min(max(int(goal[0] / res), 0), nx - 1)
    if occ[sj, si] or occ[gj, gi]:
        return None
    pts = _plan_in(occ, sj, si, gj, gi, float(res), float(start[0]), float(start[1]),
                   float(goal[0]), float(goal[1]), _ASTAR_SCRATCH.get(occ.size))  # fmt: skip
    return pts if pts.shape[0] else None


def _perimeter(width: float, height: float,
               t: float = 0.3) -> list[tuple[float, float, float, float]]:
    return [(-t, -t, width + t, 0.0), (-t, height, width + t, height + t),
            (-t, 0.0, 0.0, height), (width, 0.0, width + t, height)]


def generate_layout(cfg: WorldConfig, rng: np.random.Generator) -> Layout:
    """Shelf rows along y with aisles between them, ``n_cross_aisles`` cross-aisles, a free
    perimeter corridor and ``n_walls`` interior walls.

    Walls continue a shelf row across a cross-aisle (chosen at random among rows ×
    cross-aisles). They add occlusion (nothing sees along the cross-aisle past them) and can
    only lengthen routes, never shorten them.
    """
    if cfg.ascii_map is not None:
        return layout_from_ascii(cfg.ascii_map, cfg.ascii_cell, resolution=cfg.grid_resolution)
    W, H, m = cfg.width, cfg.height, cfg.margin
    period = cfg.shelf_depth + cfg.aisle_width
    n_rows = int((W - 2 * m + cfg.aisle_width) // period)
    if n_rows < 2:
        raise PlacementError(f"world.width = {W} holds fewer than 2 shelf rows; allowed: a width "
                             f"of at least {2 * m + 2 * cfg.shelf_depth + cfg.aisle_width} m")
    x_start = (W - (n_rows * period - cfg.aisle_width)) / 2.0
    y0, y1 = m, H - m
    span = y1 - y0 - cfg.n_cross_aisles * cfg.cross_aisle_width
    seg = span / (cfg.n_cross_aisles + 1)
    if seg < 1.0:
        raise PlacementError(f"world.height = {H} is too small for {cfg.n_cross_aisles} "
                             "cross-aisles")
    boxes: list[tuple[float, float, float, float]] = []
    kinds: list[int] = []
    for r in range(n_rows):
        xa = x_start + r * period
        for s in range(cfg.n_cross_aisles + 1):
            ya = y0 + s * (seg + cfg.cross_aisle_width)
            boxes.append((xa, ya, xa + cfg.shelf_depth, ya + seg))
            kinds.append(0)
    # interior walls continue a shelf row across a cross-aisle (a fire wall between two
    # blocks): the cross-aisle is interrupted there, nothing sees along it past the wall, and
    # routes can only get longer — occlusion that never shortens a route
    sites = [(r, s) for r in range(n_rows) for s in range(cfg.n_cross_aisles)]
    if cfg.n_walls > len(sites):
        raise PlacementError(f"n_walls = {cfg.n_walls} exceeds the {len(sites)} wall sites of "
                             f"this layout (shelf rows x cross-aisles); allowed: 0..{len(sites)}")
    chosen = rng.permutation(len(sites))[: cfg.n_walls]
    for c in sorted(chosen.tolist()):
        r, s_ = sites[c]
        xa = x_start + r * period
        xc = xa + cfg.shelf_depth / 2
        ya = y0 + s_ * (seg + cfg.cross_aisle_width) + seg
        boxes.append((xc - cfg.wall_thickness / 2, ya, xc + cfg.wall_thickness / 2,
                      ya + cfg.cross_aisle_width))
        kinds.append(1)
    for b in _perimeter(W, H):
        boxes.append(b)
        kinds.append(2)
    # stations: picking points in the middle of each aisle segment; a worker picking there
    # (with a cart) blocks the aisle for robots while it dwells
    stations = []
    for r in range(n_rows - 1):
        xc = x_start + r * period + cfg.shelf_depth + cfg.aisle_width / 2
        for s in range(cfg.n_cross_aisles + 1):
            ya = y0 + s * (seg + cfg.cross_aisle_width)
            stations.append((xc, ya + seg / 2))
    st = np.array(stations, dtype=np.float64)
    layout = Layout(W, H, np.array(boxes, dtype=np.float64), np.array(kinds, dtype=np.int8), st,
                    resolution=cfg.grid_resolution)
    return layout


def layout_from_ascii(text: str, cell: float = 1.0, resolution: float = 0.25) -> Layout:
    """Parse an ASCII map: ``x`` shelf, ``#`` wall, ``.`` floor, ``S`` station (floor).

    Rows are read top to bottom (the first line is the largest y). Runs of equal obstacle
    characters in a row are merged into one box. A perimeter wall is always added.
    """
    if not isinstance(text, str):
        raise ValueError(f"ascii_map must be a string, got {type(text).__name__}")
    lines = [ln.strip() for ln in text.strip("\n").splitlines() if ln.strip()]
    if not lines:
        raise ValueError("ascii_map is empty; allowed: rows of 'x', '#', '.', 'S'")
    widths = {len(ln) for ln in lines}
    if len(widths) != 1:
        raise ValueError(f"ascii_map rows have different lengths {sorted(widths)}; all rows must "
                         "be equally long")
    allowed = set("x#.S")
    for r, ln in enumerate(lines):
        bad = set(ln) - allowed
        if bad:
            raise ValueError(f"ascii_map row {r} has characters {sorted(bad)}; allowed: "
                             "'x' shelf, '#' wall, '.' floor, 'S' station")
    nrows, ncols = len(lines), len(lines[0])
    W, H = ncols * cell, nrows * cell
    boxes, kinds, stations = [], [], []
    for r, ln in enumerate(lines):
        y1 = (nrows - r) * cell
        y0 = y1 - cell
        c = 0
        while c < ncols:
            ch = ln[c]
            if ch in "x#":
                c1 = c
                while c1 + 1 < ncols and ln[c1 + 1] == ch:
                    c1 += 1
                boxes.append((c * cell, y0, (c1 + 1) * cell, y1))
                kinds.append(0 if ch == "x" else 1)
                c = c1 + 1
                continue
            if ch == "S":
                stations.append(((c + 0.5) * cell, y0 + cell / 2))
            c += 1
    for b in _perimeter(W, H):
        boxes.append(b)
        kinds.append(2)
    layout = Layout(W, H, np.array(boxes, dtype=np.float64).reshape(-1, 4),
                    np.array(kinds, dtype=np.int8), np.zeros((0, 2)), resolution=resolution)
    if len(stations) < 2:
        # default stations: free cells spread over the map
        free = ~layout.occupancy(0.5)
        js, is_ = np.nonzero(free)
        idx = np.linspace(0, js.size - 1, num=min(12, js.size)).astype(int)
        stations = [tuple(layout.cell_center(int(js[k]), int(is_[k]))) for k in idx]
    layout.stations = np.array(stations, dtype=np.float64)
    return layout
