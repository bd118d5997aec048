"""reward.mode = "credit": each sender is credited with the belief error its delivered messages
removed near their receivers' paths; the collision term is rescaled; the team mode is untouched.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import iknap_env
from iknap_env.rewards import CREDIT_COMPONENTS, REWARD_COMPONENTS, MessageCredit

R, LOOK = 5.0, 8.0  # the defaults of reward.credit_radius_m and reward.credit_lookahead_m


# ------------------------------------------------------------------ the ledger on staged arrays
def _ledger(n: int = 3) -> MessageCredit:
    cfg = iknap_env.EnvConfig.from_dict({"n_robots": n, "n_humans": 4,
                                         "reward.mode": "credit"})
    return MessageCredit(cfg)


def _straight_paths(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every robot drives from (0, 0) to (20, 0) and has not started."""
    points = np.zeros((n, 2, 2))
    points[:, 1] = (20.0, 0.0)
    arc = np.tile([0.0, 20.0], (n, 1))
    return points, arc, np.full(n, 2), np.zeros(n)


def _deliver(ledger: MessageCredit, senders, receivers, subjects, before_mean, before_has,
             after_mean, truth, *, lag: float = 0.0, at_goal=None) -> np.ndarray:
    n = ledger.by_sender.size
    s, r, h = (np.asarray(x, dtype=np.int64) for x in (senders, receivers, subjects))
    ledger.before(r, h, before_mean, before_has, truth, lag)
    after_has = before_has.copy()
    after_has[r, h] = True
    ledger.after(s, r, h, after_mean, after_has, truth, lag, np.zeros((n, 2)),
                 np.zeros(n, bool) if at_goal is None else np.asarray(at_goal),
                 _straight_paths(n))
    return ledger.take()


def _beliefs(n: int = 3, m: int = 4) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Workers at (3, 1) (by the path), (3, 10) (far from it), (12, 0) (4 m past the
    look-ahead's end: within R), (15, 0) (7 m past it); no robot knows any of them."""
    truth = np.array([[3.0, 1.0], [3.0, 10.0], [12.0, 0.0], [15.0, 0.0]])
    return np.zeros((n, m, 4)), np.zeros((n, m), bool), truth


def test_a_message_about_an_unknown_worker_by_the_path_earns_the_error_it_removed() -> None:
    mean, has, truth = _beliefs()
    after = mean.copy()
    after[1, 0, :2] = (3.5, 1.0)  # 0.5 m off after the fusion; unknown before: R
    got = _deliver(_ledger(), [0], [1], [0], mean, has, after, truth)
    assert got.tolist() == [R - 0.5, 0.0, 0.0]


def test_a_correction_counts_the_drop_of_the_capped_error_with_the_mean_propagated() -> None:
    mean, has, truth = _beliefs()
    has[1, 0] = True
    mean[1, 0] = (0.0, 1.0, 2.0, 0.0)  # at (0, 1) moving at 2 m/s: at (1, 1) after 0.5 s
    after = mean.copy()
    after[1, 0] = (2.5, 1.0, 0.0, 0.0)  # 0.5 m off
    got = _deliver(_ledger(), [2], [1], [0], mean, has, after, truth, lag=0.5)
    assert got[2] == pytest.approx(2.0 - 0.5)
    # far off before: the error counts as R at most
    mean[1, 0] = (30.0, 1.0, 0.0, 0.0)
    got = _deliver(_ledger(), [2], [1], [0], mean, has, after, truth, lag=0.5)
    assert got[2] == pytest.approx(R - 0.5)


def test_messages_nobody_needs_earn_nothing() -> None:
    mean, has, truth = _beliefs()
    after = mean.copy()
    after[1, :, :2] = truth  # perfect beliefs after the delivery
    # worker 1 is 10 m from the path, worker 3 7 m past its look-ahead: no credit
    got = _deliver(_ledger(), [0, 2], [1, 1], [1, 3], mean, has, after, truth)
    assert got.tolist() == [0.0, 0.0, 0.0]
    # worker 2 is 4 m past the look-ahead's end: within R of the path ahead
    got = _deliver(_ledger(), [0], [1], [2], mean, has, after, truth)
    assert got.tolist() == [R, 0.0, 0.0]
    # the receiver is at its goal: nothing it learns changes its motion
    got = _deliver(_ledger(), [0], [1], [0], mean, has, after, truth,
                   at_goal=[False, True, False])
    assert got.tolist() == [0.0, 0.0, 0.0]
    # a receiver whose belief was already right gains nothing from a repeat
    has[1, 0] = True
    mean[1, 0, :2] = truth[0]
    got = _deliver(_ledger(), [0], [1], [0], mean, has, after, truth)
    assert got.tolist() == [0.0, 0.0, 0.0]


def test_two_messages_to_one_pair_share_its_drop_and_the_credit_sums_to_the_drops() -> None:
    mean, has, truth = _beliefs(n=4)
    after = mean.copy()
    after[1, 0, :2] = (3.0, 2.0)  # 1 m off
    after[3, 2, :2] = (12.0, 3.0)  # 3 m off
    got = _deliver(_ledger(4), [0, 2, 2], [1, 1, 3], [0, 0, 2], mean, has, after, truth)
    assert got[0] == pytest.approx((R - 1.0) / 2)
    assert got[2] == pytest.approx((R - 1.0) / 2 + (R - 3.0))
    assert got.sum() == pytest.approx((R - 1.0) + (R - 3.0))
    assert got[1] == got[3] == 0.0


def test_the_ledger_starts_each_cycle_at_zero_and_refuses_after_without_before() -> None:
    ledger = _ledger()
    mean, has, truth = _beliefs()
    after = mean.copy()
    after[1, 0, :2] = truth[0]
    assert _deliver(ledger, [0], [1], [0], mean, has, after, truth)[0] == R
    assert ledger.take().tolist() == [0.0, 0.0, 0.0]
    with pytest.raises(RuntimeError, match="before"):
        ledger.after(np.zeros(1, np.int64), np.ones(1, np.int64), np.zeros(1, np.int64), after,
                     has, truth, 0.0, np.zeros((3, 2)), np.zeros(3, bool), _straight_paths(3))


# ------------------------------------------------------------------ in the env
def _run(mode: str, seed: int = 5, record: list | None = None, **over):
    """A random-request episode (4 + 6, v1) in ``mode``; with ``record``, every delivery's
    beliefs before and after, truth, lag, positions and paths are appended to it."""
    env = iknap_env.parallel_env(n_robots=4, n_humans=6, max_time_s=40.0,
                                 **{"reward.mode": mode}, **over)
    env.reset(seed=seed)
    sim = env.unwrapped.sim
    if record is not None:
        original = sim._deliver

        def deliver() -> int:
            b = sim.beliefs
            state = (b.mean.copy(), b.has.copy(), sim.t - sim.belief_time,
                     sim.world.human_pos.copy(), sim.world.robot_pos.copy(),
                     sim.at_goal.copy(), sim.paths.points.copy(), sim.paths.arc.copy(),
                     sim.paths.count.copy(), sim.paths.progress.copy())
            k = original()
            if k:
                record[-1].append((state, sim.last_delivered, b.mean.copy(), b.has.copy()))
            return k

        sim._deliver = deliver
    rng = np.random.default_rng(seed)
    steps = []
    while env.agents:
        if record is not None:
            record.append([])
        acts = {a: rng.integers(0, 2, env.action_space(a).shape).astype(np.int8)
                for a in env.agents}
        _, rewards, _, _, infos = env.step(acts)
        steps.append((rewards, infos, env.unwrapped.last_cycle))
    return env, steps


def _near(path_xy: tuple[np.ndarray, np.ndarray], x: float, y: float) -> bool:
    xs, ys = path_xy
    return any(math.hypot(x - px, y - py) <= R for px, py in zip(xs, ys, strict=True))


def _brute_force(deliveries: list, n: int) -> np.ndarray:
    """Each sender's error drop [m] of one cycle, message by message in plain loops."""
    out = np.zeros(n)
    for state, (senders, receivers, subjects), mean_after, has_after in deliveries:
        mean, has, lag, truth, pos, at_goal, points, arc, count, progress = state

        def err(mu: np.ndarray, known: bool, x: np.ndarray, lag: float = lag) -> float:
            if not known:
                return R
            return min(math.hypot(mu[0] + mu[2] * lag - x[0], mu[1] + mu[3] * lag - x[1]), R)

        pairs = list(zip(receivers.tolist(), subjects.tolist(), strict=True))
        for a, b, h in zip(senders.tolist(), receivers.tolist(), subjects.tolist(),
                           strict=True):
            if at_goal[b]:
                continue
            k = int(count[b])
            s = [progress[b] + 0.25 * i for i in range(int(LOOK / 0.25) + 1)]
            xs = [*np.interp(s, arc[b, :k], points[b, :k, 0]), pos[b, 0]]
            ys = [*np.interp(s, arc[b, :k], points[b, :k, 1]), pos[b, 1]]
            if not _near((np.array(xs), np.array(ys)), truth[h, 0], truth[h, 1]):
                continue
            drop = (err(mean[b, h], bool(has[b, h]), truth[h])
                    - err(mean_after[b, h], bool(has_after[b, h]), truth[h]))
            out[a] += drop / pairs.count((b, h))
    return out


def test_every_cycle_the_credit_is_the_brute_force_error_drop_and_rewards_add_up() -> None:
    record: list = []
    env, steps = _run("credit", record=record)
    cfg = env.config
    total = 0.0
    for (rewards, infos, _), deliveries in zip(steps, record, strict=True):
        want = _brute_force(deliveries, cfg.n_robots)
        for i, a in enumerate(env.possible_agents):
            parts = infos[a]["reward_components"]
            assert tuple(parts) == CREDIT_COMPONENTS
            assert parts["credit"] == pytest.approx(cfg.reward.credit * want[i], abs=1e-12)
            assert rewards[a] == pytest.approx(sum(parts.values()))
        total += want.sum()
    assert total > 1.0  # the episode delivered messages that helped


def test_credit_mode_changes_rewards_only_and_scales_the_collision_term() -> None:
    env_c, credit = _run("credit", seed=2)
    env_i, individual = _run("individual", seed=2)
    env_t, team = _run("team", seed=2)
    assert len(credit) == len(individual) == len(team)
    scale = env_c.config.reward.credit_collision_scale
    collisions = 0
    for (_, i_c, c_c), (_, i_i, c_i), (r_t, i_t, c_t) in zip(credit, individual, team,
                                                               strict=True):
        for key in ("new_collisions", "delivered", "admitted", "new_arrivals"):
            assert c_c[key] == c_i[key] == c_t[key]  # rewards never steer the simulation
        for a in env_c.possible_agents:
            own, ind = i_c[a]["reward_components"], i_i[a]["reward_components"]
            assert own["collision"] == ind["collision"] * scale
            assert {k: own[k] for k in REWARD_COMPONENTS if k != "collision"} == \
                {k: ind[k] for k in REWARD_COMPONENTS if k != "collision"}
            assert tuple(i_t[a]["reward_components"]) == REWARD_COMPONENTS
        assert len(set(r_t.values())) == 1
        collisions += c_c["new_collisions"]
    assert env_c.unwrapped.sim.metrics(False)["collisions"] == collisions


def test_reset_infos_carry_the_credit_component_in_credit_mode_only() -> None:
    for mode, names in (("credit", CREDIT_COMPONENTS), ("team", REWARD_COMPONENTS),
                        ("individual", REWARD_COMPONENTS)):
        env = iknap_env.parallel_env(n_robots=3, n_humans=2, **{"reward.mode": mode})
        _, infos = env.reset(seed=0)
        assert all(tuple(i["reward_components"]) == names for i in infos.values())


def test_a_robot_at_its_goal_is_never_credited_for_as_a_receiver() -> None:
    """Messages only to robots at their goals earn nothing, however much they inform."""
    env = iknap_env.parallel_env(n_robots=4, n_humans=6, max_time_s=60.0,
                                 **{"reward.mode": "credit"})
    obs, _ = env.reset(seed=1)
    sim = env.unwrapped.sim
    n, m = sim.n, sim.m
    checked = 0
    while env.agents:
        done = np.flatnonzero(sim.at_goal)
        acts = {}
        for a, agent in enumerate(env.agents):
            slots = np.zeros((n - 1, m), dtype=np.int8)
            receivers = [b for b in range(n) if b != a]
            for r, b in enumerate(receivers):
                if b in done:
                    slots[r] = obs[agent]["action_mask"].reshape(n - 1, m)[r]
            acts[agent] = slots.ravel()
        obs, _, _, _, infos = env.step(acts)
        if done.size:
            checked += env.unwrapped.last_cycle["delivered"]
            assert all(i["reward_components"]["credit"] == 0.0 for i in infos.values())
    assert checked > 0


@pytest.mark.parametrize(("key", "value", "allowed"), [
    ("reward.mode", "credits", "'team' or 'individual' or 'credit'"),
    ("reward.credit_radius_m", 0.0, "(0, 1000] m"),
    ("reward.credit_collision_scale", -1.0, "[0, 1000]"),
])
def test_bad_credit_settings_are_refused_naming_field_value_and_allowed(key, value,
                                                                        allowed) -> None:
    with pytest.raises(ValueError) as err:
        iknap_env.parallel_env(**{key: value})
    msg = str(err.value)
    assert f"'{key}' = {value!r}" in msg and allowed in msg
