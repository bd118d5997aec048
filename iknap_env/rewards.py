"""Named reward components (highway-env style): a team reward, the same for every agent.

Each component is already weighted by its ``RewardConfig`` coefficient; the reward is their sum.
From one cycle's stats (:meth:`iknap_env.simulation.Simulation.cycle`):

* ``time``      = ``reward.time`` [1/s] · cycle_s [s] · active_robots / n — time cost of the robots
  that were still driving at the start of the cycle, averaged over the team;
* ``collision`` = ``reward.collision`` · new at-fault collisions this cycle;
* ``goal``      = ``reward.goal`` · robots that reached their goal this cycle / n;
* ``comm``      = ``reward.comm`` [1/unit] · bandwidth used (cost of the admitted messages).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from iknap_env.config import EnvConfig

__all__ = ["REWARD_COMPONENTS", "reward_components", "total_reward"]

REWARD_COMPONENTS: tuple[str, ...] = ("time", "collision", "goal", "comm")


def reward_components(cycle: Mapping[str, Any], config: EnvConfig) -> dict[str, float]:
    """The weighted components of one cycle's team reward (see the module docstring)."""
    r = config.reward
    n = config.n_robots
    return {
        "time": float(r.time * config.cycle_s * cycle["active_robots"] / n),
        "collision": float(r.collision * cycle["new_collisions"]) + 0.0,
        "goal": float(r.goal * cycle["new_arrivals"] / n),
        "comm": float(r.comm * cycle["bandwidth_used"]) if r.comm else 0.0,
    }


def total_reward(components: Mapping[str, float]) -> float:
    """The reward: the sum of the (already weighted) components."""
    return float(sum(components.values()))
