"""The SB3 actor-critic of the candidate-scoring policies (MAPPO-style centralized critic).

SB3's built-in policies map a fixed-size observation to a fixed-size action through one MLP;
ours must score each candidate with one network shared over the candidates (so that the weights
do not depend on n or m), ignore the slots that hold no candidate, and judge the team's state
with a critic that sees more than the actor. :class:`SlotActorCritic` is an
``ActorCriticPolicy`` subclass that does exactly that and leaves everything else -- rollouts,
GAE, the clipped PPO update, the optimizer -- to SB3's ``PPO``:

* actor: the scorer MLP (:func:`~iknap_policies.learned.checkpoint.torch_mlp`) on every slot's
  feature row (``[B, K, F] -> [B, K]``);
* ``ppo``: independent Bernoulli requests with logits = scores; ``ppo_knapsack``: Gaussian
  scores, mean = the scorer, one shared ``log_std`` (a parameter);
* log-probabilities and entropies are summed over the *valid* slots only (a slot without a
  candidate has no decision, so it adds nothing to the ratio or the gradient);
* critic: an MLP on ``env.state()`` (the true positions of everyone), the same value for every
  robot -- the team reward's value, as in MAPPO (Yu et al., "The surprising effectiveness of PPO
  in cooperative multi-agent games", NeurIPS 2022 Datasets and Benchmarks).

Observation layout: :class:`~iknap_policies.learned.vec_env.CandidateVecEnv`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
import torch.nn as nn
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.type_aliases import PyTorchObs

from iknap_policies.learned.checkpoint import torch_mlp

__all__ = ["SlotActorCritic"]


class SlotActorCritic(ActorCriticPolicy):
    """See the module docstring. Extra ``policy_kwargs``: ``method``, ``n_slots`` (K),
    ``n_features`` (F), ``hidden``, ``activation``, ``critic_hidden``, ``log_std_init``."""

    def __init__(self, observation_space: Any, action_space: Any, lr_schedule: Any, *,
                 method: str, n_slots: int, n_features: int, hidden: Sequence[int] = (64, 64),
                 activation: str = "tanh", critic_hidden: Sequence[int] = (128, 128),
                 log_std_init: float = -1.0, **kwargs: Any) -> None:
        self.method = method
        self.n_slots, self.n_features = int(n_slots), int(n_features)
        self.hidden, self.activation = tuple(int(h) for h in hidden), activation
        self.critic_hidden = tuple(int(h) for h in critic_hidden)
        self.log_std_init = float(log_std_init)
        kwargs.pop("net_arch", None)
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)

    def _build(self, lr_schedule: Any) -> None:
        self.scorer = torch_mlp(self.hidden, self.activation)
        shape = self.observation_space.shape
        assert shape is not None  # a Box
        state_dim = int(shape[0]) - self.n_slots * (self.n_features + 1)
        layers: list[nn.Module] = []
        width = state_dim
        for h in self.critic_hidden:
            layers += [nn.Linear(width, h), nn.Tanh()]
            width = h
        layers.append(nn.Linear(width, 1))
        self.critic = nn.Sequential(*layers)
        self.log_std = nn.Parameter(torch.tensor(self.log_std_init),
                                    requires_grad=self.method == "ppo_knapsack")
        self.optimizer = self.optimizer_class(  # type: ignore[call-arg]  # as SB3's own _build
            self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)

    # -- pieces
    def _split(self, obs: PyTorchObs) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        K, F = self.n_slots, self.n_features
        assert isinstance(obs, torch.Tensor)  # a Box observation, never a dict
        obs = obs.float()
        x = obs[:, :K * F].reshape(-1, K, F)
        valid = obs[:, K * F:K * F + K]
        return x, valid, obs[:, K * F + K:]

    def _scores(self, x: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """[B, K] scores; the MLP runs on the valid slots only (most slots hold no candidate),
        the others get 0."""
        flat = x.reshape(-1, self.n_features)
        idx = torch.nonzero(valid.reshape(-1) > 0.5, as_tuple=True)[0]
        scores = torch.zeros(flat.shape[0], dtype=flat.dtype, device=flat.device)
        scores = scores.index_put((idx,), self.scorer(flat[idx]).squeeze(-1))
        return scores.reshape(x.shape[0], self.n_slots)

    def _logp_entropy(self, scores: torch.Tensor, valid: torch.Tensor,
                      actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        dist: torch.distributions.Distribution
        if self.method == "ppo":
            dist = torch.distributions.Bernoulli(logits=scores)
        else:
            dist = torch.distributions.Normal(scores, self.log_std.exp().expand_as(scores))
        logp = (dist.log_prob(actions.float()) * valid).sum(-1)
        ent = (dist.entropy() * valid).sum(-1)
        return logp, ent

    def _act(self, scores: torch.Tensor, deterministic: bool) -> torch.Tensor:
        if self.method == "ppo":
            if deterministic:
                return (scores > 0).float()
            return torch.bernoulli(torch.sigmoid(scores))
        if deterministic:
            return scores
        return scores + self.log_std.exp() * torch.randn_like(scores)

    # -- SB3 API
    def forward(self, obs: PyTorchObs,
                deterministic: bool = False) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        x, valid, state = self._split(obs)
        scores = self._scores(x, valid)
        actions = self._act(scores, deterministic)
        logp, _ = self._logp_entropy(scores, valid, actions)
        return actions, self.critic(state), logp

    def evaluate_actions(self, obs: PyTorchObs, actions: torch.Tensor
                         ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        x, valid, state = self._split(obs)
        logp, ent = self._logp_entropy(self._scores(x, valid), valid, actions)
        return self.critic(state), logp, ent

    def predict_values(self, obs: PyTorchObs) -> torch.Tensor:
        return self.critic(self._split(obs)[2])

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> torch.Tensor:
        x, valid, _ = self._split(observation)
        return self._act(self._scores(x, valid), deterministic)

    def get_distribution(self, obs: PyTorchObs) -> Any:
        raise NotImplementedError("SlotActorCritic has no SB3 Distribution; use forward(), "
                                  "evaluate_actions() or predict()")
