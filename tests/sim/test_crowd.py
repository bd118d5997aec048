"""Tests of the human crowd model (iknap_env.sim.crowd)."""

from __future__ import annotations

import heapq
import math
import time

import numpy as np
import pytest

from iknap_env.config import EnvConfig
from iknap_env.sim.crowd import DWELL, WALK, Crowd, CrowdParams, limit_velocities

DT = 0.05
PARAMS = CrowdParams.from_config(EnvConfig())
R = PARAMS.radius

# 16 m x 12 m room: thin perimeter walls + 5 shelves; stations in free aisles.
W, H = 16.0, 12.0
WALLS = np.array(
    [
        [-0.2, -0.2, W + 0.2, 0.0],
        [-0.2, H, W + 0.2, H + 0.2],
        [-0.2, 0.0, 0.0, H],
        [W, 0.0, W + 0.2, H],
    ]
)
SHELVES = np.array(
    [
        [2.5, 2.0, 3.5, 7.0],
        [6.0, 5.0, 7.0, 10.0],
        [9.5, 2.0, 10.5, 7.0],
        [12.5, 5.0, 13.5, 10.0],
        [13.5, 1.5, 15.0, 2.5],
    ]
)
BOXES = np.vstack([WALLS, SHELVES])
STATIONS = np.array([[1.2, 1.2], [4.75, 4.5], [8.25, 3.0], [11.5, 8.5], [14.8, 11.0], [1.2, 10.8]])


# --------------------------------------------------------------------------------------
# Test-local router: A* on a 0.25 m occupancy grid inflated by the radius, then
# line-of-sight shortcutting.
# --------------------------------------------------------------------------------------


def _seg_hits_box(a: np.ndarray, b: np.ndarray, box: np.ndarray, inflate: float) -> bool:
    """Does segment a-b come within ``inflate`` of the box?  (slab test on the box grown by
    ``inflate``; conservative at the corners)."""
    lo = box[:2] - inflate
    hi = box[2:] + inflate
    d = b - a
    t0, t1 = 0.0, 1.0
    for k in range(2):
        if abs(d[k]) < 1e-12:
            if a[k] <= lo[k] or a[k] >= hi[k]:
                return False
        else:
            ta = (lo[k] - a[k]) / d[k]
            tb = (hi[k] - a[k]) / d[k]
            if ta > tb:
                ta, tb = tb, ta
            t0, t1 = max(t0, ta), min(t1, tb)
            if t0 >= t1:
                return False
    return True


class GridRouter:
    """8-connected A* over a ``res`` grid; cells within ``inflate`` of a box are blocked."""

    def __init__(self, boxes: np.ndarray, res: float = 0.25, inflate: float = R + 0.15) -> None:
        self.boxes = boxes
        self.res = res
        self.inflate = inflate
        self.nx = int(math.ceil(W / res))
        self.ny = int(math.ceil(H / res))
        xs = (np.arange(self.nx) + 0.5) * res
        ys = (np.arange(self.ny) + 0.5) * res
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        free = np.ones((self.nx, self.ny), dtype=bool)
        for b in boxes:
            dx = np.maximum.reduce([b[0] - gx, np.zeros_like(gx), gx - b[2]])
            dy = np.maximum.reduce([b[1] - gy, np.zeros_like(gy), gy - b[3]])
            free &= np.hypot(dx, dy) >= inflate
        self.free = free
        self.calls = 0

    def _cell(self, p: np.ndarray) -> tuple[int, int]:
        i = min(max(int(p[0] / self.res), 0), self.nx - 1)
        j = min(max(int(p[1] / self.res), 0), self.ny - 1)
        if self.free[i, j]:
            return i, j
        fi, fj = np.nonzero(self.free)
        k = int(np.argmin((fi - i) ** 2 + (fj - j) ** 2))
        return int(fi[k]), int(fj[k])

    def _center(self, c: tuple[int, int]) -> np.ndarray:
        return (np.array(c, dtype=float) + 0.5) * self.res

    def visible(self, a: np.ndarray, b: np.ndarray) -> bool:
        return not any(_seg_hits_box(a, b, box, R + 0.05) for box in self.boxes)

    def __call__(self, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
        self.calls += 1
        s, g = self._cell(start), self._cell(goal)
        openq: list[tuple[float, tuple[int, int]]] = [(0.0, s)]
        cost = {s: 0.0}
        parent: dict[tuple[int, int], tuple[int, int]] = {}
        while openq:
            _, c = heapq.heappop(openq)
            if c == g:
                break
            for di in (-1, 0, 1):
                for dj in (-1, 0, 1):
                    if di == 0 and dj == 0:
                        continue
                    n = (c[0] + di, c[1] + dj)
                    if not (0 <= n[0] < self.nx and 0 <= n[1] < self.ny) or not self.free[n]:
                        continue
                    corner_free = self.free[c[0] + di, c[1]] and self.free[c[0], c[1] + dj]
                    if di and dj and not corner_free:
                        continue
                    nc = cost[c] + math.hypot(di, dj)
                    if nc < cost.get(n, math.inf):
                        cost[n] = nc
                        parent[n] = c
                        h = math.hypot(n[0] - g[0], n[1] - g[1])
                        heapq.heappush(openq, (nc + h, n))
        path = [g]
        while path[-1] != s:
            path.append(parent[path[-1]])
        pts = [np.asarray(start, dtype=float)]
        pts += [self._center(c) for c in reversed(path)]
        pts.append(np.asarray(goal, dtype=float))
        # line-of-sight shortcutting
        out = [pts[0]]
        k = 0
        while k < len(pts) - 1:
            nxt = k + 1
            for j in range(len(pts) - 1, k, -1):
                if self.visible(pts[k], pts[j]):
                    nxt = j
                    break
            out.append(pts[nxt])
            k = nxt
        return np.array(out[1:])


def _start_positions(n: int) -> np.ndarray:
    router = GridRouter(BOXES, inflate=R + 0.4)
    cand = [
        np.array([x, y])
        for x in np.arange(1.0, W - 0.5, 1.5)
        for y in np.arange(1.0, H - 0.5, 1.5)
        if router.free[int(x / 0.25), int(y / 0.25)]
        and np.min(np.linalg.norm(STATIONS - [x, y], axis=1)) > 1.0
    ]
    idx = np.linspace(0, len(cand) - 1, n).astype(int)
    return np.array([cand[i] for i in idx])


def _box_gap(p: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Distance [m] from points [m, 2] to each box -> [m, K] (0 inside)."""
    dx = np.maximum.reduce(
        [boxes[None, :, 0] - p[:, None, 0], np.zeros((len(p), len(boxes))),
         p[:, None, 0] - boxes[None, :, 2]]
    )  # fmt: skip
    dy = np.maximum.reduce(
        [boxes[None, :, 1] - p[:, None, 1], np.zeros((len(p), len(boxes))),
         p[:, None, 1] - boxes[None, :, 3]]
    )  # fmt: skip
    return np.hypot(dx, dy)


def simulate(seed: int, n: int = 10, duration: float = 120.0) -> dict[str, np.ndarray]:
    router = GridRouter(BOXES)
    crowd = Crowd(PARAMS, BOXES, STATIONS, router)
    rng = np.random.default_rng(seed)
    pos = _start_positions(n)
    vel = np.zeros_like(pos)
    crowd.reset(pos, rng)
    first_goals = crowd.goal_indices
    steps = int(round(duration / DT))
    traj = np.zeros((steps + 1, n, 2))
    vels = np.zeros((steps, n, 2))
    states = np.zeros((steps, n), dtype=np.int8)
    traj[0] = pos
    for k in range(steps):
        v = crowd.step(pos, vel, k * DT, DT, rng)
        states[k] = crowd.state
        vels[k] = v
        pos = pos + v * DT
        vel = v
        traj[k + 1] = pos
    return {
        "traj": traj,
        "vels": vels,
        "states": states,
        "goals_reached": crowd.goals_reached.copy(),
        "first_goals": first_goals,
        "router_calls": np.array(router.calls),
    }


@pytest.fixture(scope="module")
def run_a() -> dict[str, np.ndarray]:
    return simulate(seed=7)


def test_no_overlap_between_humans(run_a: dict[str, np.ndarray]) -> None:
    traj = run_a["traj"]
    n = traj.shape[1]
    d = np.linalg.norm(traj[:, :, None, :] - traj[:, None, :, :], axis=3) + np.eye(n) * 1e9
    assert d.min() >= 2 * R - 0.05


def test_never_inside_boxes(run_a: dict[str, np.ndarray]) -> None:
    traj = run_a["traj"].reshape(-1, 2)
    assert _box_gap(traj, BOXES).min() >= R - 0.05


def test_every_human_reaches_stations(run_a: dict[str, np.ndarray]) -> None:
    assert np.all(run_a["goals_reached"] >= 2), run_a["goals_reached"]


def test_kinematic_limits(run_a: dict[str, np.ndarray]) -> None:
    v = run_a["vels"]
    speed = np.linalg.norm(v, axis=2)
    assert speed.max() <= PARAMS.max_speed + 1e-9
    dv = np.linalg.norm(np.diff(v, axis=0), axis=2)
    assert dv.max() <= PARAMS.max_accel * DT + 1e-9
    prev, cur = v[:-1], v[1:]
    moving = (np.linalg.norm(prev, axis=2) > 0.1) & (np.linalg.norm(cur, axis=2) > 1e-6)
    ang = np.arctan2(
        prev[..., 0] * cur[..., 1] - prev[..., 1] * cur[..., 0],
        (prev * cur).sum(axis=2),
    )
    assert np.abs(ang[moving]).max() <= PARAMS.max_omega * DT + 1e-9


def test_dwell_is_nearly_still(run_a: dict[str, np.ndarray]) -> None:
    states, v = run_a["states"], run_a["vels"]
    assert (states == DWELL).any() and (states == WALK).any()
    speed = np.linalg.norm(v, axis=2)
    # a dwelling human may be nudged by passers-by, but mostly stands still
    assert np.median(speed[states == DWELL]) < 0.05
    assert np.median(speed[states == WALK]) > 0.8


def test_first_goal_is_not_nearest_station(run_a: dict[str, np.ndarray]) -> None:
    start = run_a["traj"][0]
    nearest = np.argmin(np.linalg.norm(start[:, None] - STATIONS[None], axis=2), axis=1)
    assert np.all(run_a["first_goals"] != nearest)


def test_deterministic(run_a: dict[str, np.ndarray]) -> None:
    again = simulate(seed=7, duration=30.0)
    steps = again["traj"].shape[0]
    np.testing.assert_array_equal(again["traj"], run_a["traj"][:steps])
    other = simulate(seed=8, duration=30.0)
    assert not np.array_equal(other["traj"], again["traj"])


def test_dwell_duration_and_new_station() -> None:
    """One human, two stations: walks, dwells 2..8 s, then walks to the other station."""
    stations = np.array([[2.0, 6.0], [8.0, 6.0]])
    router = GridRouter(WALLS)
    crowd = Crowd(PARAMS, WALLS, stations, router)
    rng = np.random.default_rng(3)
    pos = np.array([[2.2, 6.0]])
    vel = np.zeros((1, 2))
    crowd.reset(pos, rng)
    np.testing.assert_allclose(crowd.goals, [[8.0, 6.0]])
    states = []
    goals = []
    for k in range(int(40 / DT)):
        v = crowd.step(pos, vel, k * DT, DT, rng)
        states.append(int(crowd.state[0]))
        goals.append(crowd.goals[0].copy())
        pos = pos + v * DT
        vel = v
    states_a = np.array(states)
    # dwell runs
    edges = np.flatnonzero(np.diff(states_a) != 0) + 1
    runs = np.split(states_a, edges)
    dwell_lengths = [len(r) * DT for r in runs if r[0] == DWELL]
    assert len(dwell_lengths) >= 2
    for d in dwell_lengths[:-1]:  # the last run may be cut off
        assert PARAMS.dwell_min_s - DT <= d <= PARAMS.dwell_max_s + DT
    # goals alternate between the two stations
    g = np.array(goals)
    assert np.any(np.all(g == stations[0], axis=1)) and np.any(np.all(g == stations[1], axis=1))
    assert crowd.goals_reached[0] >= 2


def test_yields_to_others() -> None:
    """A human facing a non-reacting robot takes full responsibility and avoids it."""
    dmin, final_x = _head_on(None)
    assert dmin >= R + 0.3 - 0.05
    assert final_x > 9.0  # got past the robot


def _head_on(others_seen: np.ndarray | None, with_robot: bool = True) -> tuple[float, float]:
    """(closest approach, final x) of a human walking head-on at a robot (test_yields_to_others)."""
    stations = np.array([[2.0, 6.0], [12.0, 6.05]])
    crowd = Crowd(PARAMS, WALLS, stations, GridRouter(WALLS))
    rng = np.random.default_rng(0)
    pos = np.array([[2.0, 6.0]])
    vel = np.zeros((1, 2))
    crowd.reset(pos, rng)
    robot = np.array([[12.0, 6.0]])
    robot_v = np.array([[-1.0, 0.0]])
    dmin = np.inf
    for k in range(int(10 / DT)):
        if with_robot:
            v = crowd.step(pos, vel, k * DT, DT, rng, robot, robot_v, 0.3, others_seen)
        else:
            v = crowd.step(pos, vel, k * DT, DT, rng)
        pos = pos + v * DT
        vel = v
        robot = robot + robot_v * DT
        dmin = min(dmin, float(np.linalg.norm(pos[0] - robot[0])))
    return dmin, float(pos[0, 0])


def test_others_seen_mask_selects_whom_humans_avoid() -> None:
    """``others_seen`` (humans.avoid_robots = "seen"): a robot the human sees is avoided exactly
    as without a mask; a robot it does not see is ignored exactly as if it were absent."""
    unmasked = _head_on(None)
    assert _head_on(np.ones((1, 1), dtype=bool)) == unmasked
    assert unmasked[0] >= R + 0.3 - 0.05
    ignored = _head_on(np.zeros((1, 1), dtype=bool))
    assert ignored == _head_on(None, with_robot=False)
    assert ignored[0] < R + 0.3  # walks straight into it (the robot must avoid)


def test_limit_velocities_unit() -> None:
    cur = np.array([[1.0, 0.0], [0.05, 0.0], [1.0, 0.0]])
    des = np.array([[0.0, 1.0], [0.0, 0.1], [3.0, 0.0]])
    out = limit_velocities(des, cur, 2.0, 0.25, 0.3, 0.1)
    # turn limited to 0.3 rad, accel to 0.25
    assert abs(math.atan2(out[0, 1], out[0, 0])) <= 0.3 + 1e-12
    assert np.linalg.norm(out[0] - cur[0]) <= 0.25 + 1e-12
    # slow: no turn limit, only accel
    np.testing.assert_allclose(out[1], des[1])
    # speed/accel clip
    np.testing.assert_allclose(out[2], [1.25, 0.0])


def test_step_timing() -> None:
    """m = 50 humans, ~60 boxes: step() well under a millisecond (reported, loosely bounded)."""
    rng = np.random.default_rng(0)
    boxes = [WALLS]
    for i in range(7):
        for j in range(8):
            x0, y0 = 1.0 + i * 2.0, 0.6 + j * 1.4
            boxes.append(np.array([[x0, y0, x0 + 1.0, y0 + 0.5]]))
    boxes_a = np.vstack(boxes)
    xs = np.linspace(0.5, 15.5, 10)
    ys = 1.55 + 1.4 * np.arange(5)  # aisles between shelf rows
    pos = np.array([[x, y] for x in xs for y in ys])
    stations = pos[::5].copy()

    def straight(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.array([b])

    crowd = Crowd(PARAMS, boxes_a, stations, straight)
    crowd.reset(pos, rng)
    vel = np.zeros_like(pos)
    for k in range(20):  # warm-up (JIT)
        vel = crowd.step(pos, vel, k * DT, DT, rng)
        pos = pos + vel * DT
    n = 200
    t0 = time.perf_counter()
    for k in range(n):
        vel = crowd.step(pos, vel, (20 + k) * DT, DT, rng)
        pos = pos + vel * DT
    per_step = (time.perf_counter() - t0) / n
    print(f"Crowd.step, m=50, {len(boxes_a)} boxes: {per_step * 1e3:.3f} ms")
    assert per_step < 5e-3  # generous bound (shared CI machines); typical ~0.1-0.2 ms


def _speed_on_the_way(slow_radius: float, distance: float) -> float:
    """Speed of a lone worker walking to a station along a free straight line, when it is
    ``distance`` metres short of it (``humans.slow_radius`` set, no velocity noise)."""
    cfg = EnvConfig().replace(**{"humans.slow_radius": slow_radius, "humans.pref_noise": 0.0})
    stations = np.array([[2.0, 6.0], [10.0, 6.0]])
    crowd = Crowd(CrowdParams.from_config(cfg), WALLS, stations, lambda a, b: np.empty((0, 2)))
    rng = np.random.default_rng(0)
    pos, vel = np.array([[2.2, 6.0]]), np.zeros((1, 2))
    crowd.reset(pos, rng)
    for k in range(int(20 / DT)):
        vel = crowd.step(pos, vel, k * DT, DT, rng)
        pos = pos + vel * DT
        if 10.0 - pos[0, 0] <= distance:
            return float(np.hypot(*vel[0]))
    raise AssertionError("the worker never came that close to its station")


def test_slow_radius_sets_where_a_worker_slows_for_its_station() -> None:
    """Beyond ``slow_radius`` a worker walks at its preferred speed; within it the preferred
    speed ramps down in proportion to the distance left."""
    pref = PARAMS.pref_speed
    assert _speed_on_the_way(1.0, 3.0) == pytest.approx(pref, abs=1e-6)
    assert _speed_on_the_way(4.0, 3.0) == pytest.approx(pref * 3.0 / 4.0, abs=0.05)
