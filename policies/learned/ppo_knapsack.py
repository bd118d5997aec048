"""``ppo_knapsack``: a learned utility per candidate, solved by iKnap's exact knapsack.

The paper leaves learning the utility function θ to future work; this is one way. A PPO policy
shared by all robots maps robot a's flat observation to one score per action slot
``r*m + h`` (a continuous ``Box(-1, 1, ((n-1)*m,))`` action, SB3's diagonal Gaussian; SB3 clips
the sample to the box before it reaches the env). The score is squashed to a positive utility

    θ = exp(UTILITY_GAIN · clip(score, -1, 1))       (UTILITY_GAIN = 3: θ ∈ [0.05, 20])

and :func:`select_by_scores` runs ``iknap_policies.knapsack.solve(θ, β_ab, B)`` over every candidate
the masks allow (a holds a fresh observation of h, b ≠ a; costs ``uplink.costs[a, b]``,
budget ``uplink.budget``). θ is positive, so — as in iKnap — the budget is always filled as far
as the costs permit, never exceeded; the policy learns only *which* messages are worth it. With
``B = inf`` every candidate is sent (nothing to learn there).

Training steps the env with that selection (:class:`KnapsackActions`, an
:class:`~iknap_policies.learned.vec_env.ActionAdapter`); PPO's log-probabilities are those of the
Gaussian scores, and the knapsack is part of the environment from PPO's point of view.
Evaluation: :class:`PPOKnapsackSelector` (``iknap_policies.make("ppo_knapsack", path=...)``)
computes every agent's deterministic scores (the Gaussian mean) from the observations given to
``observe`` and solves the same knapsack on the uplink.
"""

from __future__ import annotations

import math
import time

import gymnasium
import numpy as np

from iknap_env import Uplink, WarehouseEnv
from iknap_policies import knapsack
from iknap_policies.base import to_actions
from iknap_policies.learned.ppo import LearnedSelectorBase, flat_observation_of

__all__ = [
    "UTILITY_GAIN",
    "KnapsackActions",
    "PPOKnapsackSelector",
    "scores_to_utility",
    "select_by_scores",
    "slot_receivers",
]

#: θ = exp(UTILITY_GAIN · score): the largest utility ratio the policy can express is e^(2·gain).
UTILITY_GAIN = 3.0


def slot_receivers(n: int) -> np.ndarray:
    """int [n, n-1]: receiver b of slot block r of sender a (``b = r`` if ``r < a`` else
    ``r + 1``), the env's slot order."""
    r = np.arange(n - 1)[None, :]
    a = np.arange(n)[:, None]
    return np.where(r < a, r, r + 1).astype(np.int64)


def scores_to_utility(scores: np.ndarray) -> np.ndarray:
    """Positive utilities from raw scores (clipped to [-1, 1])."""
    return np.exp(UTILITY_GAIN * np.clip(np.asarray(scores, dtype=np.float64), -1.0, 1.0))


def select_by_scores(scores: np.ndarray, uplink: Uplink) -> np.ndarray:
    """bool [n, n, m]: the knapsack-optimal selection for all agents' slot scores.

    ``scores`` is ``[n, (n-1)*m]`` (row a = robot a's slots ``r*m + h``). Candidates are the
    slots whose sender holds a fresh observation of h; their costs ``uplink.costs[a, b]``, the
    budget ``uplink.budget`` (all candidates when it is infinite).
    """
    n, m = uplink.n, uplink.m
    scores = np.asarray(scores, dtype=np.float64).reshape(n, n - 1, m)
    recv = slot_receivers(n)  # [n, n-1]: receiver b of (a, r)
    allowed = np.broadcast_to(np.asarray(uplink.fresh, dtype=bool)[:, None, :], (n, n - 1, m))
    a_idx, r_idx, h_idx = np.nonzero(allowed)
    selection = np.zeros((n, n, m), dtype=bool)
    if a_idx.size == 0:
        return selection
    b_idx = recv[a_idx, r_idx]
    if math.isinf(uplink.budget):
        selection[a_idx, b_idx, h_idx] = True
        return selection
    values = scores_to_utility(scores[a_idx, r_idx, h_idx])
    costs = np.asarray(uplink.costs, dtype=np.float64)[a_idx, b_idx]
    chosen = np.asarray(knapsack.solve(values, costs, float(uplink.budget)), dtype=bool)
    selection[a_idx[chosen], b_idx[chosen], h_idx[chosen]] = True
    return selection


class KnapsackActions:
    """Training adapter: all agents' scores -> knapsack selection -> the env's actions dict."""

    def __init__(self, n: int, m: int) -> None:
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, ((n - 1) * m,), dtype=np.float32)

    def __call__(self, actions: np.ndarray, env: WarehouseEnv) -> dict[str, np.ndarray]:
        selection = select_by_scores(actions, env.unwrapped.uplink())
        return to_actions(selection, env)


class PPOKnapsackSelector(LearnedSelectorBase):
    """``iknap_policies.make("ppo_knapsack", path=...)``: learned scores + exact knapsack."""

    method = "ppo_knapsack"

    def scores(self) -> np.ndarray:
        """float [n, (n-1)*m]: every agent's scores for the last observed observations."""
        if self._obs is None:
            raise ValueError("PPOKnapsackSelector.select needs observe(observations) first")
        agents = [f"robot_{a}" for a in range(self.n)]
        flat = np.stack([self.agent_policy._flat(flat_observation_of(self._obs[a]), self.path)
                         for a in agents])
        scores, _ = self.model.predict(flat, deterministic=self.deterministic)
        return np.asarray(scores, dtype=np.float64).reshape(self.n, -1)

    def select(self, uplink: Uplink) -> np.ndarray:
        self._check_dims(uplink)
        t0 = time.perf_counter()
        selection = select_by_scores(self.scores(), uplink)
        self.last_ms = (time.perf_counter() - t0) * 1e3
        return selection
