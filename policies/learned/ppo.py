"""``ppo``: one PPO policy shared by all robots, acting on each robot's own observation.

Training (:mod:`iknap_policies.learned.train`) runs SB3 PPO on
:class:`~iknap_policies.learned.vec_env.AgentVecEnv`: every robot is a VecEnv slot, so the robots
share one set of parameters (parameter sharing) and each acts on its own flat observation
(observation + action mask, ``flat_observation=True``). The action is the env's
``MultiBinary((n-1)*m)`` (one Bernoulli per slot, SB3's MultiBinary distribution); the reward is the
team reward.

Evaluation: :class:`PPOSelector` (``iknap_policies.make("ppo", path=...)``) is an
:class:`~iknap_policies.base.AgentPolicySelector` over :class:`PPOAgentPolicy`, so the benchmark's
env path (``needs_observations``) runs it. ``deterministic=True`` by default (a slot is requested
iff its Bernoulli probability > 0.5); requests on masked slots are dropped before they reach the
env (they would be ignored and counted as masked anyway).

Checkpoints are SB3 zips (``model.zip``) with an ``iknap_meta`` attribute (method, n_robots,
n_humans, env config). :func:`load_checkpoint` checks the file, the method and the spaces and
raises ValueError naming the path and what is wrong; selectors check (n, m) against the env on
their first call.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3 import PPO

from iknap_env import Uplink
from iknap_env.observations import observation_size
from iknap_policies.base import AgentPolicySelector

__all__ = [
    "CHECKPOINT_FORMAT",
    "PPOAgentPolicy",
    "PPOSelector",
    "action_mask_of",
    "flat_observation_of",
    "load_checkpoint",
    "resolve_checkpoint",
]

#: Version of the ``iknap_meta`` record saved with every checkpoint.
CHECKPOINT_FORMAT = 1

#: Replaced on load so that schedules pickled by another Python/SB3 need not deserialize.
_CUSTOM_OBJECTS = {"learning_rate": 0.0, "lr_schedule": lambda _: 0.0, "clip_range": lambda _: 0.0}


def resolve_checkpoint(path: str | os.PathLike[str]) -> Path:
    """``DIR`` -> ``DIR/model.zip``; ``X`` -> ``X.zip`` when only that exists. ValueError if
    nothing is there."""
    p = Path(path)
    if p.is_dir():
        p = p / "model.zip"
    elif not p.exists() and p.suffix != ".zip" and p.with_name(p.name + ".zip").exists():
        p = p.with_name(p.name + ".zip")
    if not p.is_file():
        raise ValueError(f"checkpoint {str(path)!r} not found (expected an SB3 model.zip written "
                         f"by python -m iknap_policies.learned.train, or its output folder)")
    return p


def load_checkpoint(path: str | os.PathLike[str], method: str) -> tuple[PPO, dict[str, Any]]:
    """Load an SB3 PPO checkpoint of ``method`` (``ppo`` or ``ppo_knapsack``) on the CPU.

    Returns ``(model, meta)``; ``meta`` has ``method``, ``n_robots``, ``n_humans``, ``config``.
    Raises ValueError naming the path for a missing or unreadable file, a checkpoint of another
    method, or spaces that do not match the recorded (n, m).
    """
    p = resolve_checkpoint(path)
    try:
        model = PPO.load(p, device="cpu", custom_objects=_CUSTOM_OBJECTS)
    except Exception as exc:  # zipfile, pickle, json, torch errors: all mean "not a checkpoint"
        raise ValueError(f"checkpoint {str(p)!r} cannot be read as an SB3 PPO model: "
                         f"{type(exc).__name__}: {exc}") from exc
    meta = getattr(model, "iknap_meta", None)
    if not isinstance(meta, Mapping) or not {"method", "n_robots", "n_humans"} <= set(meta):
        raise ValueError(f"checkpoint {str(p)!r} has no iknap_meta record (method, n_robots, "
                         f"n_humans): was it written by python -m iknap_policies.learned.train?")
    meta = dict(meta)
    if meta["method"] != method:
        raise ValueError(f"checkpoint {str(p)!r} was trained with method {meta['method']!r}, "
                         f"not {method!r}; load it with "
                         f"iknap_policies.make({meta['method']!r}, ...)")
    n, m = int(meta["n_robots"]), int(meta["n_humans"])
    obs_dim = observation_size(n, m, flat=True)
    obs_shape = getattr(model.observation_space, "shape", None)
    act_shape = getattr(model.action_space, "shape", None)
    if obs_shape != (obs_dim,) or act_shape != ((n - 1) * m,):
        raise ValueError(f"checkpoint {str(p)!r} is inconsistent: recorded n_robots={n}, "
                         f"n_humans={m} need observation ({obs_dim},) and action "
                         f"({(n - 1) * m},), the model has {obs_shape} and {act_shape}")
    return model, meta


def flat_observation_of(observation: Any) -> np.ndarray:
    """The flat-mode vector (observation + action mask, float32) of a flat or Dict observation."""
    if isinstance(observation, Mapping):
        return np.concatenate([np.asarray(observation["observation"], np.float32).reshape(-1),
                               np.asarray(observation["action_mask"], np.float32).reshape(-1)])
    return np.asarray(observation, dtype=np.float32)


def action_mask_of(flat: np.ndarray, n_slots: int) -> np.ndarray:
    """bool [..., n_slots]: the action mask (the last ``n_slots`` entries of a flat vector)."""
    return flat[..., flat.shape[-1] - n_slots:] > 0.5


class PPOAgentPolicy:
    """One robot's view of a trained PPO model (SB3 ``predict`` style; Dict or flat input).

    ``predict`` returns the int8 MultiBinary action with masked slots cleared.
    """

    def __init__(self, model: PPO, n_slots: int, name: str = "ppo") -> None:
        self.model = model
        self.n_slots = int(n_slots)
        self.name = name
        self.expected_dim = int(model.observation_space.shape[0])

    def _flat(self, observation: Any, path: str) -> np.ndarray:
        flat = flat_observation_of(observation)
        if flat.shape[-1] != self.expected_dim:
            raise ValueError(f"observation of size {flat.shape[-1]} does not fit checkpoint "
                             f"{path!r} (trained on size {self.expected_dim}): different "
                             f"n_robots / n_humans?")
        return flat

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        flat = self._flat(observation, self.name)
        action, _ = self.model.predict(flat, deterministic=deterministic)
        action = (np.asarray(action) > 0.5) & action_mask_of(flat, self.n_slots)
        return action.astype(np.int8), state


class LearnedSelectorBase(AgentPolicySelector):
    """Shared part of the learned selectors: loading, and the (n, m) check on first use."""

    method = ""

    def __init__(self, path: str | os.PathLike[str], deterministic: bool = True) -> None:
        self.path = str(path)
        self.model, self.meta = load_checkpoint(path, self.method)
        self.n, self.m = int(self.meta["n_robots"]), int(self.meta["n_humans"])
        self.agent_policy = PPOAgentPolicy(self.model, (self.n - 1) * self.m,
                                           name=self.path)
        super().__init__(self.agent_policy, deterministic=deterministic,
                         name=f"{self.method} ({Path(self.path).name})")

    def _check_dims(self, uplink: Uplink) -> None:
        if (uplink.n, uplink.m) != (self.n, self.m):
            raise ValueError(f"checkpoint {self.path!r} was trained for n_robots={self.n}, "
                             f"n_humans={self.m}; this env has n_robots={uplink.n}, "
                             f"n_humans={uplink.m}")

    def observe(self, observations: Mapping[str, Any], episode_start: bool = False) -> None:
        if len(observations) != self.n:
            raise ValueError(f"checkpoint {self.path!r} was trained for n_robots={self.n}; "
                             f"got observations of {len(observations)} agents")
        super().observe(observations, episode_start)


class PPOSelector(LearnedSelectorBase):
    """``iknap_policies.make("ppo", path=...)``: the shared PPO policy, run per agent."""

    method = "ppo"

    def select(self, uplink: Uplink) -> np.ndarray:
        self._check_dims(uplink)
        return super().select(uplink)
