"""``ppo_knapsack``: a learned utility per candidate, selected by the exact knapsack.

The paper leaves learning the utility θ to future work; this is that. The shared candidate
network (:mod:`iknap_policies.learned.checkpoint`) maps each candidate's features
(:mod:`iknap_policies.learned.features`) to a score ``s``; the utility is ``θ = exp(s)`` (``s``
clipped to ±30) and the selection is the exact multiple-choice knapsack over the groups
(receiver, worker) with the real costs β_ab and the budget B
(:func:`iknap_policies.knapsack.solve_mc`): at most one message per receiver and worker per
cycle, never over budget, every θ > 0 so the budget is filled as far as the costs allow. With B = ∞
the best-scored sender of every group is sent.

Training (:mod:`iknap_policies.learned.train`) starts from the AoI selector -- the score is
regressed onto AoI's log value, with which this knapsack selects what :class:`iknap_policies.AoI`
selects up to ties -- and PPO then perturbs the scores with Gaussian noise (``log_std`` in the
checkpoint; ``deterministic=False`` samples it at evaluation too) and learns from the team reward.

One checkpoint runs at every (n, m). ``iknap_policies.make("ppo_knapsack")`` loads the one
shipped in the package; ``path=`` another folder written by the training CLI.
"""

from __future__ import annotations

import math

import numpy as np

from iknap_policies import knapsack
from iknap_policies.learned.features import CandidateFeatures
from iknap_policies.learned.ppo import LearnedSelector

__all__ = ["SCORE_CLIP", "PPOKnapsackSelector", "knapsack_selection"]

#: scores are clipped to ±SCORE_CLIP before exp (θ stays finite and positive)
SCORE_CLIP = 30.0


def knapsack_selection(scores: np.ndarray, f: CandidateFeatures) -> np.ndarray:
    """bool [N]: the exact MCKP optimum of θ = exp(scores) over the groups (b, h) within B."""
    theta = np.exp(np.clip(np.asarray(scores, dtype=np.float64), -SCORE_CLIP, SCORE_CLIP))
    if not math.isfinite(f.bandwidth):  # every θ > 0: the best-scored sender of every group
        return knapsack.best_per_group(theta, f.group)
    return np.asarray(knapsack.solve_mc(theta, f.cost, f.group, f.bandwidth), dtype=bool)


class PPOKnapsackSelector(LearnedSelector):
    """``iknap_policies.make("ppo_knapsack", path=None, deterministic=True)``: learned θ + MCKP."""

    method = "ppo_knapsack"
    name = "PPO-knapsack"

    def choose(self, scores: np.ndarray, f: CandidateFeatures) -> np.ndarray:
        if not self.deterministic:
            scores = scores + math.exp(self.scorer.log_std) * self.rng.standard_normal(
                scores.size)
        return knapsack_selection(scores, f)
