"""Learned communication policies: one network scores every candidate message.

Importing this package registers two names with :func:`iknap_policies.register`
(``iknap_policies.make`` imports it on first use of either):

* ``ppo`` -> :class:`~iknap_policies.learned.ppo.PPOSelector`: a send probability per candidate,
  the channel enforcing the budget;
* ``ppo_knapsack`` -> :class:`~iknap_policies.learned.ppo_knapsack.PPOKnapsackSelector`: a
  learned utility per candidate, selected by the exact multiple-choice knapsack.

Both score each candidate ``(a, b, h)`` from its own features
(:mod:`~iknap_policies.learned.features`) with one shared MLP, so one checkpoint runs at every
(n, m). Without ``path=`` they load the checkpoints shipped in the package
(``policies/learned/checkpoints/``); checkpoints are ``weights.npz`` + ``meta.json``, loaded
without unpickling (:mod:`~iknap_policies.learned.checkpoint`). Evaluating needs only numpy;
training (:mod:`~iknap_policies.learned.train`) needs the ``train`` extra (torch, SB3).
"""

from __future__ import annotations

import iknap_policies
from iknap_policies.learned.ppo import PPOSelector
from iknap_policies.learned.ppo_knapsack import PPOKnapsackSelector

__all__ = ["PPOKnapsackSelector", "PPOSelector"]

iknap_policies.register("ppo", PPOSelector, overwrite=True)
iknap_policies.register("ppo_knapsack", PPOKnapsackSelector, overwrite=True)
