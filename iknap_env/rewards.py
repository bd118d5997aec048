"""Named reward components (highway-env style): a team reward, or one reward per robot.

``reward.mode = "team"`` (the default): every agent gets the team reward below.
``reward.mode = "individual"``: each robot ``i`` gets its own terms (:func:`individual_components`)
— ``time_i = reward.time · cycle_s · [i was driving at the start of the cycle]``,
``collision_i = reward.collision · i's new collisions``, ``goal_i = reward.goal · i's arrivals
this cycle`` (lifelong: its completed tasks) and ``comm_i = reward.comm · the cost of the
messages i sent that the channel admitted``. They add up to the team terms: summed over the
robots, time and goal are n × the team's (which averages them over the team), collision and
comm equal the team's.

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

from iknap_env.config import EnvConfig

__all__ = ["REWARD_COMPONENTS", "reward_components", "individual_components", "total_reward"]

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


def total_reward(components: Mapping[str, float]) -> float:
    """The reward: the sum of the (already weighted) components."""
    return float(sum(components.values()))
