"""The pymunk world (iknap_env.sim.world): solid shelves, ghost robot-human and robot-robot
contacts, contact events once per episode of contact."""

from __future__ import annotations

import numpy as np
import pytest

from iknap_env.sim.layout import layout_from_ascii
from iknap_env.sim.world import World
from tests.conftest import box_distance

R_ROBOT, R_HUMAN, DT = 0.3, 0.25, 0.01
#: pymunk lets shapes overlap by up to its collision slop (0.1 m) while resolving a contact
SLOP = 0.1

SHELF_ROOM = """
............
.xxx....xxx.
.xxx....xxx.
............
.....xx.....
.....xx.....
............
"""

OPEN_ROOM = "\n".join(["." * 14] * 5)


def make_world(text: str, robots: list, humans: list) -> World:
    layout = layout_from_ascii(text)
    world = World(layout, len(robots), len(humans), R_ROBOT, R_HUMAN, DT)
    world.place(np.array(robots, dtype=float).reshape(-1, 2),
                np.array(humans, dtype=float).reshape(-1, 2))
    return world


def drive(world: World, robot_vel, human_vel, steps: int) -> list[tuple[int, int]]:
    """Hold constant velocity commands for ``steps`` physics steps; returns the contacts."""
    events: list[tuple[int, int]] = []
    rv = np.array(robot_vel, dtype=float).reshape(-1, 2)
    hv = np.array(human_vel, dtype=float).reshape(-1, 2)
    for _ in range(steps):
        world.set_velocities(rv, hv)
        world.step(1)
        events += world.pop_contacts()
    return events


def test_place_and_read_back_positions() -> None:
    world = make_world(OPEN_ROOM, [(1.0, 1.0), (3.0, 2.0)], [(5.0, 4.0)])
    np.testing.assert_allclose(world.pos, [[1, 1], [3, 2], [5, 4]])
    np.testing.assert_allclose(world.robot_pos, [[1, 1], [3, 2]])
    np.testing.assert_allclose(world.human_pos, [[5, 4]])
    drive(world, [(1.0, 0.0), (0.0, -0.5)], [(-1.0, 0.0)], 100)
    np.testing.assert_allclose(world.pos, [[2, 1], [3, 1.5], [4, 4]], atol=1e-6)
    np.testing.assert_allclose(world.vel, [[1, 0], [0, -0.5], [-1, 0]], atol=1e-9)


def random_push(seed: int, v_robot: float, v_human: float, steps: int = 1500) -> float:
    """Random velocity commands (new every 0.25 s) pushing 4 robots and 6 humans into shelves
    and walls; asserts the centres stay out of the boxes grown by radius - tolerance and
    returns the deepest penetration seen."""
    rng = np.random.default_rng(seed)
    layout = layout_from_ascii(SHELF_ROOM)
    n, m = 4, 6
    radius = np.array([R_ROBOT] * n + [R_HUMAN] * m)
    vmax = np.array([v_robot] * n + [v_human] * m)
    pts = layout.sample_free(n + m, rng, R_ROBOT + 0.05, min_sep=0.7)
    world = World(layout, n, m, R_ROBOT, R_HUMAN, DT)
    world.place(pts[:n], pts[n:])
    worst = -np.inf
    for k in range(steps):
        if k % 25 == 0:
            heading = rng.uniform(-np.pi, np.pi, n + m)
            speed = vmax * rng.uniform(0.5, 1.0, n + m)
            vel = np.column_stack([np.cos(heading), np.sin(heading)]) * speed[:, None]
        world.set_velocities(vel[:n], vel[n:])
        world.step(1)
        world.pop_contacts()
        assert np.all(np.isfinite(world.pos))
        depth = radius - box_distance(world.pos, layout.boxes).min(axis=1)
        worst = max(worst, float(depth.max()))
        assert np.all(depth < SLOP + 0.1), (
            f"step {k}: body {int(depth.argmax())} at {world.pos[depth.argmax()]} is "
            f"{depth.max():.3f} m into a shelf (radius {radius[depth.argmax()]})")
    assert worst > -0.05, "the bodies never touched a shelf: the test did not push them"
    return worst


@pytest.mark.parametrize("seed", [0, 1])
def test_slow_bodies_stay_out_of_shelves(seed: int) -> None:
    random_push(seed, v_robot=0.5, v_human=0.5)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_no_body_ends_inside_a_shelf_at_full_speed(seed: int) -> None:
    random_push(seed, v_robot=1.5, v_human=2.0)


def test_human_cannot_leave_the_warehouse_through_the_perimeter() -> None:
    world = make_world(OPEN_ROOM, [], [(3.0, 2.5)])
    drive(world, np.zeros((0, 2)), [(0.0, 2.0)], 600)  # max human speed, into the top wall
    assert 0.0 < world.human_pos[0, 1] < 5.0
    assert world.human_pos[0, 1] < 5.0 - R_HUMAN + SLOP + 0.02


def test_robot_drives_through_a_standing_human_with_one_contact() -> None:
    world = make_world(OPEN_ROOM, [(1.0, 2.5)], [(5.0, 2.5)])
    events = drive(world, [(1.0, 0.0)], [(0.0, 0.0)], 800)
    assert events == [(0, 0)]
    assert world.robot_pos[0, 0] == pytest.approx(9.0, abs=1e-6)  # not held back
    np.testing.assert_allclose(world.human_pos[0], [5.0, 2.5], atol=1e-6)  # not pushed
    # driving back through is a second, separate contact episode
    events = drive(world, [(-1.0, 0.0)], [(0.0, 0.0)], 800)
    assert events == [(0, 0)]


def test_contacts_name_robot_and_human_indices() -> None:
    world = make_world(OPEN_ROOM, [(1.0, 1.0), (1.0, 4.0)], [(6.0, 4.0), (6.0, 1.0)])
    events = drive(world, [(1.0, 0.0), (0.0, 0.0)], [(0.0, 0.0), (0.0, 0.0)], 800)
    assert events == [(0, 1)]
    # a human walking into a standing robot is reported the same way
    events = drive(world, [(0.0, 0.0), (0.0, 0.0)], [(-1.0, 0.0), (0.0, 0.0)], 800)
    assert events == [(1, 0)]


def test_robots_pass_through_each_other() -> None:
    world = make_world(OPEN_ROOM, [(2.0, 2.5), (12.0, 2.5)], [])
    events = drive(world, [(1.0, 0.0), (-1.0, 0.0)], np.zeros((0, 2)), 800)
    assert events == []
    np.testing.assert_allclose(world.robot_pos, [[10.0, 2.5], [4.0, 2.5]], atol=1e-6)


def test_humans_commanded_into_each_other_every_step_overlap() -> None:
    # A known limit of velocity-driven bodies, kept as a tripwire: a velocity re-imposed every
    # 0.01 s step overrides pymunk's contact correction, so two humans driven at each other
    # overlap (guard_velocities protects the static boxes only). In the simulation the crowd
    # model keeps workers apart (ORCA; tests/sim/test_crowd.py) and velocities are held for
    # 0.1 s chunks; the simulation invariants check that workers never overlap there. If this
    # starts failing, pymunk resolves such contacts now and the note in World can go.
    world = make_world(OPEN_ROOM, [], [(4.0, 2.5), (6.0, 2.5)])
    drive(world, np.zeros((0, 2)), [(1.0, 0.0), (-1.0, 0.0)], 120)
    assert np.hypot(*(world.human_pos[0] - world.human_pos[1])) < 2 * R_HUMAN - SLOP


@pytest.mark.parametrize("speed", [0.5, 1.5])
def test_robot_is_stopped_by_a_shelf(speed: float) -> None:
    world = make_world(SHELF_ROOM, [(3.5, 2.0)], [])  # left of the lower shelf x 5..7, y 1..3
    drive(world, [(speed, 0.0)], np.zeros((0, 2)), 400)
    assert 4.0 < world.robot_pos[0, 0] < 5.0 - R_ROBOT + SLOP + 0.1


def test_direct_chipmunk_steps_equal_pymunk_space_step() -> None:
    """World.step calls cpSpaceStep itself (skipping pymunk's per-call bookkeeping): a world
    stepped that way and one stepped through ``pymunk.Space.step`` stay equal bit for bit,
    through shelf contacts, human-human contacts and ghosted robot-human contacts."""
    robots, humans = [(1.0, 2.5), (13.0, 2.4)], [(5.0, 2.5), (5.6, 2.6), (9.0, 2.5)]
    fast, slow = make_world(OPEN_ROOM, robots, humans), make_world(OPEN_ROOM, robots, humans)

    def slow_step(substeps: int) -> None:
        for _ in range(substeps):
            slow.space.step(slow.dt)
        slow.read()

    rng = np.random.default_rng(3)
    events_fast, events_slow = [], []
    for _ in range(60):
        rv = np.array([[1.2, 0.0], [-1.2, 0.0]]) + rng.normal(0, 0.2, (2, 2))
        hv = rng.normal(0, 0.6, (3, 2))
        for w, step, ev in ((fast, fast.step, events_fast), (slow, slow_step, events_slow)):
            w.set_velocities(rv, hv)
            step(10)
            ev += w.pop_contacts()
    assert events_fast == events_slow and events_fast  # contacts happened, the same ones
    assert fast.pos.tobytes() == slow.pos.tobytes()
    assert fast.vel.tobytes() == slow.vel.tobytes()
