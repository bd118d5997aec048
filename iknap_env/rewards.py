"""Named reward components (highway-env style): a team reward, or one reward per robot.

``reward.mode = "team"`` (the default): every agent gets the team reward below.
``reward.mode = "individual"``: each robot ``i`` gets its own terms (:func:`individual_components`)
— ``time_i = reward.time · cycle_s · [i was driving at the start of the cycle]``,
``collision_i = reward.collision · i's new collisions``, ``goal_i = reward.goal · i's arrivals
this cycle`` (lifelong: its completed tasks) and ``comm_i = reward.comm · the cost of the
messages i sent that the channel admitted``. They add up to the team terms: summed over the
robots, time and goal are n × the team's (which averages them over the team), collision and
comm equal the team's.

``reward.mode = "credit"``: each robot's individual terms, its collision term multiplied by
``reward.credit_collision_scale``, plus ``credit_i`` — what the messages robot i sent did for
their receivers (:class:`MessageCredit`). A message a → b about worker h, delivered while b is
still driving and while h is within ``reward.credit_radius_m`` (R) of the next
``reward.credit_lookahead_m`` metres of b's planned path (its position included), earns
``reward.credit · (e_before − e_after)``: the drop of b's belief error about h at the delivery,
``e = min(‖μ_bh − x_h‖, R)`` (μ the belief mean propagated to the delivery time at its
velocity, x_h the worker's true position; a robot with no belief about h has e = R). When
several messages of one delivery reach the same (b, h) the pair's drop is split equally
between them, so the credit of all senders sums to ``reward.credit`` × the error drop of
every relevant (receiver, worker) pair. A message to a robot at its goal, about a worker far
from its path, or one that repeats what the receiver knows, earns (about) nothing; a message
that corrects a wrong belief near where the receiver is going earns the most. The credit is a
proxy for the time information buys: a robot stops at a blind corner when the believed chance
of a hidden worker exceeds ``nav.corner_risk``, and each worker believed far away (or unknown)
adds to it (``iknap_env.nav.avoidance``, rule 2), so correcting beliefs about workers near the
path is what clears corners. It reads ground truth, like the collision term: a training
signal, never an observation. The rescaled collision term keeps collisions (≈ 80% of the
team return's seed-to-seed variance at the defaults) from swamping the time and credit terms.

Each component is already weighted by its ``RewardConfig`` coefficient; the reward is their sum.
From one cycle's stats (:meth:`iknap_env.simulation.Simulation.cycle`):

* ``time``      = ``reward.time`` [1/s] · cycle_s [s] · active_robots / n — time cost of the robots
  that were still driving at the start of the cycle, averaged over the team;
* ``collision`` = ``reward.collision`` · new collisions this cycle (contacts while the robot
  moves, see ``Simulation``);
* ``goal``      = ``reward.goal`` · robots that reached their goal this cycle / n;
* ``comm``      = ``reward.comm`` [1/unit] · bandwidth used: the cost of the messages the
  channel *admitted* this cycle (delivered now or, with latency, later).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from iknap_env.config import EnvConfig

__all__ = ["REWARD_COMPONENTS", "CREDIT_COMPONENTS", "MessageCredit", "component_names",
           "credit_components", "reward_components", "individual_components", "total_reward"]

#: Each component declared once: name -> weighted value of one cycle (see the docstring).
_COMPONENTS: dict[str, Callable[[Mapping[str, Any], EnvConfig], float]] = {
    "time": lambda cyc, cfg: float(cfg.reward.time * cfg.cycle_s * cyc["active_robots"]
                                   / cfg.n_robots),
    "collision": lambda cyc, cfg: float(cfg.reward.collision * cyc["new_collisions"]) + 0.0,
    "goal": lambda cyc, cfg: float(cfg.reward.goal * cyc["new_arrivals"] / cfg.n_robots),
    "comm": lambda cyc, cfg: (float(cfg.reward.comm * cyc["bandwidth_used"]) if cfg.reward.comm
                              else 0.0),
}
#: The component names, in the order of ``infos[agent]["reward_components"]``.
REWARD_COMPONENTS: tuple[str, ...] = tuple(_COMPONENTS)


def reward_components(cycle: Mapping[str, Any], config: EnvConfig) -> dict[str, float]:
    """The weighted components of one cycle's team reward (see the module docstring)."""
    return {name: fn(cycle, config) for name, fn in _COMPONENTS.items()}


def individual_components(cycle: Mapping[str, Any], config: EnvConfig
                          ) -> list[dict[str, float]]:
    """Each robot's own weighted components of one cycle (``reward.mode = "individual"``; the
    cycle stats carry the per-robot arrays ``Simulation.cycle`` adds in that mode)."""
    r = config.reward
    cycle_s = config.cycle_s
    active = cycle["active_by_robot"]
    collisions = cycle["collisions_by_robot"]
    arrivals = cycle["arrivals_by_robot"]
    sent = cycle["sent_cost_by_robot"]
    return [{"time": float(r.time * cycle_s) if active[i] else 0.0,
             "collision": float(r.collision * collisions[i]) + 0.0,
             "goal": float(r.goal * arrivals[i]) + 0.0,
             "comm": float(r.comm * sent[i]) if r.comm else 0.0}
            for i in range(config.n_robots)]


#: The component names of ``reward.mode = "credit"`` (the individual ones, then ``credit``).
CREDIT_COMPONENTS: tuple[str, ...] = (*REWARD_COMPONENTS, "credit")


def component_names(config: EnvConfig) -> tuple[str, ...]:
    """The keys of ``infos[agent]["reward_components"]`` under ``config.reward.mode``."""
    return CREDIT_COMPONENTS if config.reward.mode == "credit" else REWARD_COMPONENTS


def credit_components(cycle: Mapping[str, Any], config: EnvConfig) -> list[dict[str, float]]:
    """Each robot's weighted components of one cycle in ``reward.mode = "credit"``: its
    individual terms with the collision term scaled by ``reward.credit_collision_scale``, and
    ``credit`` = ``reward.credit`` × the error drop its delivered messages caused (the cycle
    stats carry ``credit_by_robot``, [m], from :class:`MessageCredit`)."""
    r = config.reward
    credit = cycle["credit_by_robot"]
    out = individual_components(cycle, config)
    for i, parts in enumerate(out):
        parts["collision"] = parts["collision"] * r.credit_collision_scale + 0.0
        parts["credit"] = float(r.credit * credit[i]) + 0.0
    return out


def _belief_errors(mean: np.ndarray, has: np.ndarray, receivers: np.ndarray,
                   subjects: np.ndarray, truth: np.ndarray, lag: float, cap: float
                   ) -> np.ndarray:
    """``min(‖μ + v·lag − x‖, cap)`` of the beliefs (receivers[c], subjects[c]); ``cap`` where
    the receiver has no belief."""
    b = mean[receivers, subjects]
    dx = b[:, 0] + b[:, 2] * lag - truth[subjects, 0]
    dy = b[:, 1] + b[:, 3] * lag - truth[subjects, 1]
    err = np.minimum(np.hypot(dx, dy), cap)
    return np.where(has[receivers, subjects], err, cap)


class MessageCredit:
    """The per-delivery record of ``reward.mode = "credit"`` (module docstring): the simulation
    calls :meth:`before` and :meth:`after` around every delivery, and :meth:`take` once per
    cycle; ``by_sender`` [n] accumulates each sender's error drop [m] of the running cycle.
    Reads the simulation's arrays and never changes them (no random draws)."""

    def __init__(self, config: EnvConfig) -> None:
        r = config.reward
        self.radius = float(r.credit_radius_m)
        self.lookahead = float(r.credit_lookahead_m)
        self.step = 0.25  # [m] spacing of the path samples that "near the path" checks
        self.by_sender = np.zeros(config.n_robots)
        self._before: np.ndarray | None = None

    def take(self) -> np.ndarray:
        """This cycle's error drop per sender [m] (a copy); starts the next cycle at zero."""
        out = self.by_sender.copy()
        self.by_sender[:] = 0.0
        return out

    def before(self, receivers: np.ndarray, subjects: np.ndarray, mean: np.ndarray,
               has: np.ndarray, truth: np.ndarray, lag: float) -> None:
        """Record the receivers' belief errors before a delivery is fused."""
        self._before = _belief_errors(mean, has, receivers, subjects, truth, lag, self.radius)

    def after(self, senders: np.ndarray, receivers: np.ndarray, subjects: np.ndarray,
              mean: np.ndarray, has: np.ndarray, truth: np.ndarray, lag: float,
              robot_pos: np.ndarray, at_goal: np.ndarray,
              path: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]) -> None:
        """Credit the senders of the delivery just fused (``path`` = the planned paths'
        points, arc, count and progress)."""
        before, self._before = self._before, None
        if before is None:
            raise RuntimeError("MessageCredit.after() called without before()")
        if senders.size == 0:
            return
        after = _belief_errors(mean, has, receivers, subjects, truth, lag, self.radius)
        relevant = ~at_goal[receivers] & self._near_path(receivers, subjects, truth, robot_pos,
                                                         path)
        drop = np.where(relevant, before - after, 0.0)
        # every message to one (receiver, worker) pair sees the same errors (before the whole
        # delivery, after it): the pair's drop, split equally between its messages
        pair = receivers * truth.shape[0] + subjects
        _, inverse, count = np.unique(pair, return_inverse=True, return_counts=True)
        np.add.at(self.by_sender, senders, drop / count[inverse])

    def _near_path(self, receivers: np.ndarray, subjects: np.ndarray, truth: np.ndarray,
                   robot_pos: np.ndarray, path: tuple[np.ndarray, np.ndarray, np.ndarray,
                                                      np.ndarray]) -> np.ndarray:
        """bool [k]: worker ``subjects[c]`` is within ``radius`` of robot ``receivers[c]`` or of
        the next ``lookahead`` metres of its path (sampled every ``step``)."""
        points, arc, count, progress = path
        out = np.zeros(receivers.size, dtype=bool)
        r2 = self.radius * self.radius
        for b in np.unique(receivers).tolist():
            k = int(count[b])
            s = progress[b] + np.arange(0.0, self.lookahead + 1e-9, self.step)
            xs = np.append(np.interp(s, arc[b, :k], points[b, :k, 0]), robot_pos[b, 0])
            ys = np.append(np.interp(s, arc[b, :k], points[b, :k, 1]), robot_pos[b, 1])
            sel = receivers == b
            h = truth[subjects[sel]]
            d2 = (h[:, 0, None] - xs[None, :]) ** 2 + (h[:, 1, None] - ys[None, :]) ** 2
            out[sel] = d2.min(axis=1) <= r2
        return out


def total_reward(components: Mapping[str, float]) -> float:
    """The reward: the sum of the (already weighted) components."""
    return float(sum(components.values()))
