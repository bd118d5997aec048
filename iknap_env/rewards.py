"""Named reward components (highway-env style): a team reward, the same for every agent.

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

__all__ = ["REWARD_COMPONENTS", "reward_components", "total_reward"]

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


def total_reward(components: Mapping[str, float]) -> float:
    """The reward: the sum of the (already weighted) components."""
    return float(sum(components.values()))
