"""Belief-based speed caps (iknap_env.nav.avoidance.speed_caps) in staged micro-scenarios.

Every scenario is a small ASCII map, one robot driving a straight path, and hand-built belief
arrays; the assertions are about behaviour (slows / does not react / stops short / corner
cause), not tuned numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from iknap_env.config import EnvConfig
from iknap_env.nav.avoidance import (
    CAUSE_CORNER,
    CAUSE_HUMAN,
    CAUSE_NONE,
    CAUSE_ROBOT,
    AvoidanceParams,
    BeliefView,
    MapView,
    PathView,
    speed_caps,
)
from iknap_env.nav.paths import Paths
from iknap_env.sim.layout import COARSE, Layout, layout_from_ascii

CFG = EnvConfig()
V_MAX = CFG.robots.v_max

OPEN = "\n".join(["." * 24] * 9)

# A corridor along the top (y 6..9) with a side aisle (x 8..10) going down, hidden from the
# corridor by shelves: the mouth at (9, 6) is a blind intersection for a robot coming from the
# left. A bottom corridor (y 0..2) links the aisle to the far right.
BLIND = """
........................
........................
........................
xxxxxxxx..xxxxxxxxxxxxxx
xxxxxxxx..xxxxxxxxxxxxxx
xxxxxxxx..xxxxxxxxxxxxxx
xxxxxxxx..xxxxxxxxxxxxxx
........................
........................
"""


def path_view(paths: Paths) -> PathView:
    return PathView(points=paths.points, arc=paths.arc, count=paths.count,
                    progress=paths.progress)


def map_view(lay: Layout) -> MapView:
    rows, slot, used = lay.geo_args()
    free_area, free_frac = lay.coarse_free_space()
    return MapView(boxes=lay.boxes, coarse_free=lay.coarse_free, cell=COARSE, geo_rows=rows,
                   geo_slot=slot, geo_used=used, free_area=free_area, free_frac=free_frac)


def params(**nav: float) -> AvoidanceParams:
    c = CFG.replace(**{(k if k == "horizon_s" else f"nav.{k}"): v for k, v in nav.items()}) \
        if nav else CFG
    return AvoidanceParams.from_config(c)


@dataclass
class Human:
    """What the robot believes about one worker (and whether it sees it now)."""

    xy: tuple[float, float]
    v: tuple[float, float] = (0.0, 0.0)
    sigma: float = 0.05
    has: bool = True
    age: float = 0.0
    visible: bool = True


@dataclass
class Scene:
    layout: Layout
    start: tuple[float, float]
    goal: tuple[float, float]
    humans: list[Human] = field(default_factory=list)
    speed: float = V_MAX
    p: tuple = field(default_factory=params)

    def caps(self, x_offset: float = 0.0) -> tuple[float, int]:
        """(cap, cause) of the robot, ``x_offset`` metres along its straight path."""
        start = np.array(self.start, dtype=float)
        goal = np.array(self.goal, dtype=float)
        u = (goal - start) / np.hypot(*(goal - start))
        here = start + x_offset * u
        paths = Paths([np.array([here, goal])])
        m = len(self.humans)
        mean = np.zeros((1, m, 4))
        sig = np.zeros((1, m))
        has = np.zeros((1, m), dtype=bool)
        age = np.full((1, m), np.inf)
        vis = np.zeros((1, m), dtype=bool)
        for j, h in enumerate(self.humans):
            mean[0, j] = (*h.xy, *h.v) if h.has else (0.0, 0.0, 0.0, 0.0)
            sig[0, j] = h.sigma if h.has else 50.0
            has[0, j], vis[0, j] = h.has, h.visible
            age[0, j] = h.age if h.has else np.inf
        lay = self.layout
        pose = np.array([[here[0], here[1], math.atan2(u[1], u[0])]])
        cap, cause, _ = speed_caps(
            self.p, pose, np.array([self.speed]), np.zeros((1, 2)), np.ones(1, dtype=bool),
            np.zeros(1, dtype=bool), np.zeros(1), path_view(paths),
            BeliefView(mean=mean, sig_p=sig, sig_v=sig * CFG.sensors.vel_sigma_ratio, has=has,
                       age=age, visible=vis),
            map_view(lay))
        return float(cap[0]), int(cause[0])


def open_scene(*humans: Human, speed: float = V_MAX) -> Scene:
    return Scene(layout_from_ascii(OPEN), (2.0, 4.5), (22.0, 4.5), list(humans), speed)


# --------------------------------------------------------------------------- tracked workers
def test_free_path_is_not_slowed() -> None:
    assert open_scene().caps() == (V_MAX, CAUSE_NONE)


def test_known_human_crossing_ahead_slows_the_robot() -> None:
    # the worker reaches the path (y = 4.5) 1.5 m ahead of the robot 1.5 s from now: a conflict
    # within braking distance (the caps act where braking must begin)
    cap, cause = open_scene(Human((3.5, 3.0), v=(0.0, 1.0))).caps()
    assert cap < V_MAX
    assert cause == CAUSE_HUMAN


def test_unknown_human_is_ignored_even_when_it_is_there() -> None:
    crossing = Human((3.5, 3.0), v=(0.0, 1.0), has=False, visible=False)
    assert open_scene(crossing).caps() == (V_MAX, CAUSE_NONE)
    standing = Human((3.5, 4.5), has=False, visible=False)
    assert open_scene(standing).caps() == (V_MAX, CAUSE_NONE)


def test_old_or_vague_beliefs_are_not_cv_predicted() -> None:
    p = CFG.nav
    old = Human((3.5, 3.0), v=(0.0, 1.0), age=p.track_timeout_s + 0.5)
    vague = Human((3.5, 3.0), v=(0.0, 1.0), sigma=p.conflict_sigma_cap + 0.5)
    assert open_scene(Human((3.5, 3.0), v=(0.0, 1.0))).caps()[1] == CAUSE_HUMAN  # control
    for h in (old, vague):
        assert open_scene(h).caps()[1] != CAUSE_HUMAN


def test_worker_walking_away_behind_the_robot_is_ignored() -> None:
    assert open_scene(Human((0.8, 4.5), v=(-1.0, 0.0))).caps() == (V_MAX, CAUSE_NONE)


SIGMAS = (0.05, 0.3 * CFG.nav.conflict_sigma_cap, 0.65 * CFG.nav.conflict_sigma_cap)


@pytest.mark.parametrize("worker", [
    Human((4.0, 3.0), v=(0.0, 1.0)),  # crossing the path ahead
    Human((4.0, 5.7)),  # standing 1.2 m beside the path, 2 m ahead
], ids=["crossing", "beside"])
def test_confident_belief_slows_less_than_a_vague_one(worker: Human) -> None:
    """The same worker believed with growing σ (all below the usability cap): the safety
    radius grows with k·σ, so the cap falls strictly."""
    caps = []
    for sigma in SIGMAS:
        cap, cause = open_scene(Human(worker.xy, worker.v, sigma=sigma)).caps()
        caps.append(cap)
    assert caps[0] > caps[1] > caps[2], caps
    assert cause == CAUSE_HUMAN


def test_prediction_sigma_cap_bounds_the_safety_radius() -> None:
    """The prediction σ(t) in the safety radius is capped at ``nav.prediction_sigma_cap``:
    under a cap as small as the confident σ, a vague belief slows exactly as a confident one."""
    crossing = Human((4.0, 3.0), v=(0.0, 1.0))  # crossing the path ahead
    confident, vague = (Human(crossing.xy, crossing.v, sigma=s) for s in (SIGMAS[0], SIGMAS[2]))
    assert open_scene(confident).caps()[0] > open_scene(vague).caps()[0]  # default cap, 1 m
    tight = params(prediction_sigma_cap=SIGMAS[0])
    caps = []
    for h in (confident, vague):
        scene = open_scene(h)
        scene.p = tight
        caps.append(scene.caps())
    assert caps[0] == caps[1] and caps[0][1] == CAUSE_HUMAN


def test_confidence_never_slows_more_over_a_grid_of_crossings() -> None:
    for x in np.arange(3.0, 7.5, 0.5):
        for y in (2.0, 2.5, 3.0, 3.5):
            caps = [open_scene(Human((x, y), v=(0.0, 1.0), sigma=s)).caps()[0] for s in SIGMAS]
            assert caps[0] >= caps[1] >= caps[2], (x, y, caps)


def drive(scene: Scene, seconds: float, dt: float = 0.05) -> tuple[float, float]:
    """Drive the robot along its straight path under its caps (braking firmly for a worker,
    as Simulation does); returns (distance driven, final speed)."""
    c = CFG.robots
    s, v = 0.0, scene.speed
    for _ in range(int(seconds / dt)):
        scene.speed = v
        cap, cause = scene.caps(s)
        decel = c.emergency_decel if cause == CAUSE_HUMAN else c.decel_max
        v = min(cap, v + c.accel_max * dt) if cap >= v else max(cap, v - decel * dt)
        v = max(v, 0.0)
        s += v * dt
    return s, v


def test_human_standing_on_the_path_makes_the_robot_stop_short() -> None:
    x_h = 10.0
    scene = open_scene(Human((x_h, 4.5)))
    driven, v_end = drive(scene, seconds=15.0)
    gap = x_h - (scene.start[0] + driven)
    assert v_end < 0.05, "the robot did not stop"
    assert gap > CFG.robots.radius + CFG.humans.radius, f"drove into the worker (gap {gap:.2f} m)"
    assert gap < (x_h - scene.start[0]) / 2, "stopped far too early"


def test_crossing_known_early_costs_less_than_a_stop() -> None:
    """A worker crossing well ahead is let pass with a slowdown, not a stop."""
    scene = open_scene(Human((9.0, 1.0), v=(0.0, 1.2)))
    driven, _ = drive(scene, seconds=10.0)
    assert driven > 10.0  # it went on past the crossing point (x = 9)


# --------------------------------------------------------------------------- blind spots
def blind_scene(humans: list[Human], start_x: float = 7.0) -> Scene:
    """Robot in the top corridor, 1-3 m before the blind mouth of the side aisle (x 8..10)."""
    return Scene(layout_from_ascii(BLIND), (start_x, 7.5), (22.0, 7.5), humans)


def test_blind_aisle_mouth_with_never_seen_workers_slows_for_the_corner() -> None:
    unseen = [Human((0.0, 0.0), has=False, visible=False) for _ in range(8)]
    cap, cause = blind_scene(unseen).caps()
    assert cause == CAUSE_CORNER
    assert cap < V_MAX


def test_blind_mouth_is_clear_when_all_workers_are_known_far_away() -> None:
    far = [Human((20.0 + 0.3 * k, 1.0), sigma=0.05, age=0.0, visible=False) for k in range(8)]
    assert blind_scene(far).caps() == (V_MAX, CAUSE_NONE)


def test_blind_mouth_with_a_worker_believed_just_behind_it_slows() -> None:
    near = [Human((9.0, 4.5), sigma=0.05, age=0.5, visible=False)]
    cap, cause = blind_scene(near).caps()
    assert cause == CAUSE_CORNER
    assert cap < V_MAX


def test_old_knowledge_of_a_far_worker_decays_to_caution() -> None:
    """The same far belief, but so old that the worker could have walked to the mouth."""
    old = [Human((20.0 + 0.3 * k, 1.0), sigma=0.05, age=30.0, visible=False) for k in range(8)]
    assert blind_scene(old).caps()[1] == CAUSE_CORNER


def test_no_corner_caution_without_a_hidden_approach() -> None:
    unseen = [Human((0.0, 0.0), has=False, visible=False) for _ in range(8)]
    assert open_scene(*unseen).caps() == (V_MAX, CAUSE_NONE)


def test_workers_in_view_do_not_count_as_hidden() -> None:
    seen = [Human((12.0 + 0.5 * k, 1.0), has=False, visible=True) for k in range(8)]
    assert blind_scene(seen).caps()[1] != CAUSE_CORNER


def test_corner_caution_is_bounded_by_the_braking_distance() -> None:
    """Far from the mouth the cap is still cruise speed: the rule is local."""
    unseen = [Human((0.0, 0.0), has=False, visible=False) for _ in range(8)]
    assert blind_scene(unseen, start_x=1.0).caps() == (V_MAX, CAUSE_NONE)


# --------------------------------------------------------------------------- robots
def robot_caps(pose: np.ndarray, goals: np.ndarray, vel: np.ndarray,
               ignore: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    lay = layout_from_ascii(OPEN)
    n = len(pose)
    paths = Paths([np.array([pose[i, :2], goals[i]]) for i in range(n)])
    z = np.zeros((n, 0))
    return speed_caps(
        params(), pose, np.full(n, V_MAX), vel, np.ones(n, dtype=bool),
        np.zeros(n, dtype=bool) if ignore is None else ignore, np.zeros(n), path_view(paths),
        BeliefView(mean=np.zeros((n, 0, 4)), sig_p=z, sig_v=z, has=z.astype(bool), age=z,
                   visible=z.astype(bool)),
        map_view(lay))


def test_lower_priority_robot_yields_to_a_crossing_higher_priority_robot() -> None:
    # robot 0 drives up through (8, 4.5); robot 1 drives right through the same point
    pose = np.array([[8.0, 3.5, math.pi / 2], [7.0, 4.5, 0.0]])
    goals = np.array([[8.0, 8.5], [22.0, 4.5]])
    vel = np.array([[0.0, V_MAX], [V_MAX, 0.0]])
    cap, cause, robot_cap = robot_caps(pose, goals, vel)
    assert cap[0] == V_MAX and cause[0] == CAUSE_NONE  # priority: robot 0 never yields to 1
    assert cap[1] < V_MAX and cause[1] == CAUSE_ROBOT
    assert robot_cap[1] < V_MAX
    # the watchdog's pass-through flag switches the yield off
    cap, cause, _ = robot_caps(pose, goals, vel, ignore=np.array([False, True]))
    assert cap[1] == V_MAX




def drive_crossing(know_within: float, dt: float = 0.05) -> tuple[float, float]:
    """A worker crossing the path where the robot would meet it 3 s from now, believed only
    once it is ``know_within`` metres from the robot; returns (time to 14 m, min speed)."""
    c = CFG.robots
    s, v, v_min, known = 0.0, V_MAX, V_MAX, False
    hx, vy = 6.5, 1.0
    for k in range(400):
        hy = 4.5 - 3.0 * vy + vy * k * dt
        known = known or math.hypot(hx - 2.0 - s, hy - 4.5) < know_within
        scene = open_scene(Human((hx, hy), v=(0.0, vy), has=known, visible=known), speed=v)
        cap, cause = scene.caps(s)
        decel = c.emergency_decel if cause == CAUSE_HUMAN else c.decel_max
        v = min(cap, v + c.accel_max * dt) if cap >= v else max(cap, v - decel * dt)
        v = max(v, 0.0)
        s += v * dt
        v_min = min(v_min, v)
        if s >= 14.0:
            return k * dt, v_min
    return math.inf, v_min


def test_crossing_passes_safely_whenever_it_is_known() -> None:
    for know in (100.0, 3.0):
        t, _ = drive_crossing(know)
        assert t < 15.0




# --------------------------------------------------------------------------- anticipation
def _crossing(sigma: float = 0.05) -> Human:
    # reaches the path (y = 4.5) at x = 6.5 after 3 s, when the robot driving on at cruise speed
    # is there too: a conflict ~4 m ahead, beyond stopping distance
    return Human((6.5, 1.5), v=(0.0, 1.0), sigma=sigma)


def test_conflict_beyond_stopping_distance_is_ignored_without_anticipation() -> None:
    assert open_scene(_crossing()).caps() == (V_MAX, CAUSE_NONE)


def test_anticipation_slows_early_and_bounded() -> None:
    c = 0.5
    scene = open_scene(_crossing())
    scene.p = params(anticipation=c)
    cap, cause = scene.caps()
    assert cause == CAUSE_HUMAN
    assert (1.0 - c) * V_MAX <= cap < V_MAX  # slows, never below the bound (no freeze)


def test_anticipation_is_more_cautious_for_vaguer_predictions() -> None:
    # a worker crossing 1-2 m ahead of where the robot will be: a sharp prediction lets the
    # robot pass behind it with a small slowdown, a vague one (σ grows over the horizon) asks
    # for the floor; a worker that passes in front in time needs none at all
    caps = {}
    for x in (8.5, 9.5):
        for sigma in (0.05, 0.4, 0.9):
            scene = open_scene(Human((x, 1.5), v=(0.0, 1.0), sigma=sigma))
            scene.p = params(anticipation=0.5)
            caps[x, sigma] = scene.caps()[0]
    floor = 0.5 * V_MAX
    assert floor < caps[8.5, 0.05] < V_MAX
    assert caps[8.5, 0.4] == caps[8.5, 0.9] == floor
    assert caps[9.5, 0.05] == V_MAX and caps[9.5, 0.9] == floor


def test_anticipation_needs_the_horizon_to_see_the_conflict() -> None:
    short = open_scene(_crossing())
    short.p = params(anticipation=0.5, horizon_s=2.0)  # the worker arrives after 3 s
    assert short.caps() == (V_MAX, CAUSE_NONE)
    long = open_scene(_crossing())
    long.p = params(anticipation=0.5, horizon_s=6.0)
    assert long.caps()[1] == CAUSE_HUMAN
