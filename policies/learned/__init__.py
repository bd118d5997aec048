"""Learned communication policies (need the ``train`` extras: torch, stable-baselines3).

Importing this package registers two names with :func:`iknap_policies.register`
(``iknap_policies.make`` imports it on first use of either):

* ``ppo`` -> :class:`~iknap_policies.learned.ppo.PPOSelector` (``path=``, ``deterministic=True``):
  one PPO policy shared by all robots, a MultiBinary action per robot;
* ``ppo_knapsack`` -> :class:`~iknap_policies.learned.ppo_knapsack.PPOKnapsackSelector`: a learned
  utility per candidate message, selected by iKnap's exact knapsack within the budget.

Both load a checkpoint written by ``python -m iknap_policies.learned.train`` (``DIR/model.zip`` or
``DIR``) and need the env's observations (``needs_observations = True``), which the benchmark's
env path supplies. A missing, unreadable or mismatched checkpoint raises ValueError.
"""

from __future__ import annotations

import iknap_policies
from iknap_policies.learned.ppo import PPOSelector
from iknap_policies.learned.ppo_knapsack import PPOKnapsackSelector

__all__ = ["PPOKnapsackSelector", "PPOSelector"]

iknap_policies.register("ppo", PPOSelector, overwrite=True)
iknap_policies.register("ppo_knapsack", PPOKnapsackSelector, overwrite=True)
