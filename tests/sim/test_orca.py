"""Tests of the numba ORCA port (iknap_env.sim.orca)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from iknap_env.sim.orca import (
    boxes_to_obstacles,
    orca_lines,
    orca_velocities,
    solve_orca_lp,
)

R = 0.25
VMAX = 2.0
DT = 0.05


def _pref_towards(pos: np.ndarray, goals: np.ndarray, speed: float) -> np.ndarray:
    d = goals - pos
    n = np.linalg.norm(d, axis=1, keepdims=True)
    return d / np.maximum(n, 1e-9) * np.minimum(n / DT, speed)


def test_lone_agent_gets_preferred_velocity() -> None:
    pos = np.array([[0.3, -1.0]])
    v = orca_velocities(pos, np.zeros((1, 2)), np.array([[1.2, -0.4]]), R, VMAX)
    np.testing.assert_allclose(v, [[1.2, -0.4]], atol=1e-12)
    # clipped to max speed, same direction
    v = orca_velocities(pos, np.zeros((1, 2)), np.array([[3.0, 4.0]]), R, VMAX)
    np.testing.assert_allclose(v, [[1.2, 1.6]], atol=1e-12)
    # far neighbour (beyond neighbor_dist) and far obstacle do not matter
    ob = boxes_to_obstacles(np.array([[10.0, 10.0, 11.0, 11.0]]))
    pos2 = np.array([[0.0, 0.0], [8.0, 0.0]])
    v = orca_velocities(pos2, np.zeros((2, 2)), np.array([[1.0, 0.5], [-1.0, 0.0]]), R, VMAX, ob)
    np.testing.assert_allclose(v, [[1.0, 0.5], [-1.0, 0.0]], atol=1e-12)


@pytest.mark.parametrize("offset", [0.0, 0.05])
def test_head_on_swap(offset: float) -> None:
    pos = np.array([[-3.0, offset], [3.0, 0.0]])
    goals = np.array([[3.0, 0.0], [-3.0, offset]])
    vel = np.zeros((2, 2))
    dmin = np.inf
    for _ in range(400):
        vel = orca_velocities(pos, vel, _pref_towards(pos, goals, 1.5), R, VMAX, dt=DT)
        pos = pos + vel * DT
        dmin = min(dmin, float(np.linalg.norm(pos[0] - pos[1])))
    assert dmin >= 2 * R - 0.02
    np.testing.assert_allclose(pos, goals, atol=0.05)


def test_four_agents_cross() -> None:
    # Staggered start distances: a (near-)symmetric 4-way crossing is a known ORCA deadlock
    # (all half-planes only ask for slowing down), which the crowd model handles by re-routing.
    pos = np.array([[-3.0, 0.0], [3.4, 0.0], [0.0, -3.8], [0.0, 4.2]])
    goals = -pos
    vel = np.zeros((4, 2))
    dmin = np.inf
    for _ in range(600):
        vel = orca_velocities(pos, vel, _pref_towards(pos, goals, 1.5), R, VMAX, dt=DT)
        pos = pos + vel * DT
        d = np.linalg.norm(pos[:, None] - pos[None], axis=2) + np.eye(4) * 1e9
        dmin = min(dmin, float(d.min()))
    assert dmin >= 2 * R - 0.02
    np.testing.assert_allclose(pos, goals, atol=0.05)


def _inside(p: np.ndarray, box: np.ndarray, inflate: float) -> bool:
    """Point closer than ``inflate`` to the box (or inside it)."""
    gx = max(box[0] - p[0], 0.0, p[0] - box[2])
    gy = max(box[1] - p[1], 0.0, p[1] - box[3])
    return bool(np.hypot(gx, gy) < inflate)


def test_agent_aimed_at_box_stops() -> None:
    box = np.array([1.0, -1.0, 2.0, 1.0])
    ob = boxes_to_obstacles(box[None])
    pos = np.array([[-1.0, 0.1]])
    vel = np.zeros((1, 2))
    for _ in range(200):
        vel = orca_velocities(pos, vel, np.array([[1.5, 0.0]]), R, VMAX, ob, dt=DT)
        pos = pos + vel * DT
        assert not _inside(pos[0], box, R - 1e-6)
    assert pos[0, 0] == pytest.approx(1.0 - R, abs=0.02)
    assert np.linalg.norm(vel) < 0.05


def test_agent_slides_along_box() -> None:
    box = np.array([1.0, -1.0, 2.0, 1.0])
    ob = boxes_to_obstacles(box[None])
    pos = np.array([[-1.0, 0.3]])
    vel = np.zeros((1, 2))
    pref = np.array([[1.5, 0.6]])  # into the box and up along its face
    for _ in range(200):
        vel = orca_velocities(pos, vel, pref, R, VMAX, ob, dt=DT)
        pos = pos + vel * DT
        assert not _inside(pos[0], box, R - 1e-6)
    # slid past the top corner and carried on
    assert pos[0, 1] > 1.0 + R
    assert pos[0, 0] > 2.0


def test_passive_agent_full_responsibility() -> None:
    # agent 0 active, agent 1 passive (does not react), head-on with a slight offset
    pos = np.array([[-3.0, 0.02], [3.0, 0.0]])
    vel = np.array([[0.0, 0.0], [-1.0, 0.0]])
    dmin = np.inf
    for _ in range(200):
        pref = np.array([[1.5, 0.0]])
        v0 = orca_velocities(pos, vel, np.vstack([pref, [[0.0, 0.0]]]), [R, 0.3], VMAX,
                             n_active=1, dt=DT)  # fmt: skip
        assert v0.shape == (1, 2)
        vel = np.vstack([v0, [[-1.0, 0.0]]])
        pos = pos + vel * DT
        dmin = min(dmin, float(np.linalg.norm(pos[0] - pos[1])))
    assert dmin >= R + 0.3 - 0.02
    assert pos[0, 0] > 2.0  # got past


def test_reciprocal_is_half_of_passive() -> None:
    pos = np.array([[0.0, 0.0], [1.5, 0.05]])
    vel = np.array([[1.0, 0.0], [-1.0, 0.0]])
    p_rec, d_rec, _ = orca_lines(0, pos, vel, R, VMAX)
    p_pas, d_pas, _ = orca_lines(0, pos, vel, R, VMAX, n_active=1)
    np.testing.assert_allclose(d_rec, d_pas)
    np.testing.assert_allclose(p_pas - vel[0], 2.0 * (p_rec - vel[0]), atol=1e-12)


# --------------------------------------------------------------------------------------
# Property test: LP output satisfies all half-planes when feasible; |v| <= max speed always.
# --------------------------------------------------------------------------------------

BOXES = np.array([[-1.0, -1.0, 0.0, 0.0], [1.0, 0.5, 1.3, 2.5]])
OBST = boxes_to_obstacles(BOXES)

coord = st.floats(-3.0, 3.0, allow_nan=False)
vcomp = st.floats(-2.0, 2.0, allow_nan=False)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(
    n=st.integers(1, 7),
    data=st.data(),
    use_obstacles=st.booleans(),
)
def test_property_lp_constraints(n: int, data: st.DataObject, use_obstacles: bool) -> None:
    pos = np.array(data.draw(st.lists(st.tuples(coord, coord), min_size=n, max_size=n)))
    vel = np.array(data.draw(st.lists(st.tuples(vcomp, vcomp), min_size=n, max_size=n)))
    pref = np.array(data.draw(st.lists(st.tuples(vcomp, vcomp), min_size=n, max_size=n)))
    vel = vel / np.maximum(1.0, np.linalg.norm(vel, axis=1, keepdims=True) / VMAX)
    if n > 1:
        d = np.linalg.norm(pos[:, None] - pos[None], axis=2) + np.eye(n) * 1e9
        assume(d.min() > 2 * R + 1e-3)
    ob = OBST if use_obstacles else None
    if use_obstacles:
        for p in pos:
            assume(not any(_inside(p, b, R + 1e-3) for b in BOXES))
    out = orca_velocities(pos, vel, pref, R, VMAX, ob, dt=DT)
    assert np.all(np.isfinite(out))
    assert np.all(np.linalg.norm(out, axis=1) <= VMAX + 1e-9)
    for i in range(n):
        lp, ld, n_obst = orca_lines(i, pos, vel, R, VMAX, ob, dt=DT)
        v, feasible = solve_orca_lp(lp, ld, n_obst, VMAX, pref[i])
        np.testing.assert_allclose(out[i], v, atol=1e-12)
        viol = ld[:, 0] * (lp[:, 1] - v[1]) - ld[:, 1] * (lp[:, 0] - v[0])
        if feasible:
            assert np.all(viol <= 1e-7), viol
        else:
            # infeasible: obstacle lines are still honoured when they alone are feasible
            _, obst_feasible = solve_orca_lp(lp[:n_obst], ld[:n_obst], n_obst, VMAX, pref[i])
            if obst_feasible and n_obst > 0:
                assert np.all(viol[:n_obst] <= 1e-6)


def test_infeasible_lp_keeps_speed_bound() -> None:
    # agent 0 boxed in by six agents rushing at it: LP2 infeasible -> LP3
    ang = np.linspace(0, 2 * np.pi, 7)[:-1]
    ring = np.c_[np.cos(ang), np.sin(ang)] * 0.55
    pos = np.vstack([[[0.0, 0.0]], ring])
    vel = np.vstack([[[0.0, 0.0]], -ring / 0.55 * 2.0])
    lp, ld, n_obst = orca_lines(0, pos, vel, R, VMAX, n_active=1, dt=DT)
    v, feasible = solve_orca_lp(lp, ld, n_obst, VMAX, np.array([1.0, 0.0]))
    assert not feasible
    assert np.linalg.norm(v) <= VMAX + 1e-9
    out = orca_velocities(pos, vel, np.zeros((7, 2)), R, VMAX, n_active=1, dt=DT)
    assert np.linalg.norm(out[0]) <= VMAX + 1e-9


def test_lp_violation_detected_when_constraint_ignored() -> None:
    """Sanity check that the half-plane test above can fail: pref itself violates a line."""
    pos = np.array([[0.0, 0.0], [1.0, 0.0]])
    vel = np.array([[1.0, 0.0], [-1.0, 0.0]])
    lp, ld, _ = orca_lines(0, pos, vel, R, VMAX)
    pref = np.array([1.0, 0.0])
    viol = ld[:, 0] * (lp[:, 1] - pref[1]) - ld[:, 1] * (lp[:, 0] - pref[0])
    assert viol.max() > 0.0
    v, ok = solve_orca_lp(lp, ld, 0, VMAX, pref)
    assert ok and not np.allclose(v, pref)


# --------------------------------------------------------------------------------------
# Optional cross-check against an RVO2 binding.
# --------------------------------------------------------------------------------------


def test_cross_check_pyrvo() -> None:
    pyrvo = pytest.importorskip("pyrvo")
    sim_cls = getattr(pyrvo, "PyRVOSimulator", None) or getattr(pyrvo, "RVOSimulator", None)
    if sim_cls is None:
        pytest.skip("unknown pyrvo API")
    sim = sim_cls(DT, 5.0, 10, 2.0, 0.5, R, VMAX)
    starts = [(-2.0, 0.05), (2.0, 0.0), (0.0, -2.0)]
    prefs = [(1.5, 0.0), (-1.5, 0.0), (0.0, 1.5)]
    ids = [sim.addAgent(s) for s in starts]
    for a, p in zip(ids, prefs, strict=True):
        sim.setAgentPrefVelocity(a, p)
    sim.doStep()
    ref = np.array([sim.getAgentVelocity(a) for a in ids])
    ours = orca_velocities(np.array(starts), np.zeros((3, 2)), np.array(prefs), R, VMAX, dt=DT)
    np.testing.assert_allclose(ours, ref, atol=1e-3)
