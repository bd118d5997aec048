"""TorchRL adapter: ``torchrl_env(**config)`` is a TorchRL ``EnvBase`` over the iKnap env.

TorchRL's ``PettingZooWrapper`` needs three things the PettingZoo env does not give as is
(docs/design.md, "Ecosystem traps"), so :class:`TorchRLView` presents the env in its terms:

* **per-value action masks.** For a binary action TorchRL builds the mask per value, shape
  ``[k, 2]`` (``[i, 0]``: may send nothing on slot i — always; ``[i, 1]``: may send — iff the
  env's ``action_mask[i]`` is 1). The view declares each slot ``MultiDiscrete(2)``, so the action
  is a masked ``Categorical`` and ``rand_action`` / masked policies honour it;
* **flat numeric infos with the same keys at reset and at every step** (TorchRL infers the info
  spec from the reset infos and drops keys it has not seen): ``comm_<key>`` (the per-cycle comm
  counters), ``reward_<component>``, and ``episode_<metric>`` (the episode metrics: zero until
  the last step, then ``makespan``, ``collisions``, ...);
* ``done_on_any=False``: the episode ends when the env ends it, for all agents at once.

The observation is the env's 1-D observation vector (``flat_observation=True`` keeps the mask
appended to it). TorchRL is imported only when :func:`torchrl_env` is called.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import Any

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv

from iknap_env.config import EnvConfig
from iknap_env.env import COMM_INFO_KEYS, WarehouseEnv
from iknap_env.rewards import component_names

__all__ = ["TorchRLView", "torchrl_env", "flat_info_keys", "TORCHRL_EXTRA"]

#: How to install what this module needs.
TORCHRL_EXTRA = 'pip install -e ".[torchrl]"  (or: pip install "torchrl==0.15.*")'


def flat_info_keys(env: WarehouseEnv) -> list[str]:
    """The flat info keys of :class:`TorchRLView` for ``env``, in order: ``comm_*``,
    ``reward_*``, ``episode_*``."""
    comm = [f"comm_{k}" for k in (*COMM_INFO_KEYS, "own_requested", "own_masked")]
    reward = [f"reward_{k}" for k in component_names(env.config)]  # + credit in that mode
    episode = [f"episode_{k}" for k in _episode_metric_names(env)]
    return comm + reward + episode


def _episode_metric_names(env: WarehouseEnv) -> list[str]:
    """Names of ``infos[agent]["episode"]`` (read from the simulation's metrics, so that a new
    metric appears here without a change; a never-reset ``env`` is left untouched: a copy is
    reset instead)."""
    if env.sim.layout is not None:
        return list(env.sim.metrics(False))
    probe = WarehouseEnv(env.config)
    probe.reset(seed=0)
    names = list(probe.sim.metrics(False))
    probe.close()
    return names


def _number(value: Any) -> float:
    """An info value as a float (bools as 0/1)."""
    return float(value)


class TorchRLView(ParallelEnv):
    """The iKnap ParallelEnv as TorchRL's ``PettingZooWrapper`` reads it (module docstring):
    a 1-D observation Box, ``MultiDiscrete([2] * k)`` actions, the per-value mask ``[k, 2]``
    and flat numeric infos in ``infos[agent]``."""

    def __init__(self, env: WarehouseEnv):
        if not isinstance(env, WarehouseEnv):
            raise ValueError(f"env = {env!r} is not allowed; allowed: an iknap_env WarehouseEnv "
                             f"(iknap_env.parallel_env(...))")
        if env.n_slots == 0:
            raise ValueError(f"n_robots = {env.n}, n_humans = {env.m} give the agents no action "
                             f"slots ((n_robots - 1) * n_humans = 0); allowed for TorchRL: "
                             f"n_robots >= 2 and n_humans >= 1")
        self.env = env
        self.metadata = env.metadata
        self.render_mode = env.render_mode
        self.possible_agents = list(env.possible_agents)
        k = env.n_slots
        first: Any = env.observation_space(self.possible_agents[0])
        obs_space = first if env.config.flat_observation else first["observation"]
        self.observation_spaces = {a: obs_space for a in self.possible_agents}
        action_space = gymnasium.spaces.MultiDiscrete(np.full(k, 2, dtype=np.int64))
        self.action_spaces = {a: action_space for a in self.possible_agents}
        self.state_space = env.state_space
        self._info_keys: list[str] | None = None  # known after the first reset
        self._unstepped_seed: int | None = None  # seed of a reset not yet followed by a step
        self._episode_keys: list[str] = []

    # -- PettingZoo API
    @property
    def agents(self) -> list[str]:
        return self.env.agents

    @agents.setter
    def agents(self, value: list[str]) -> None:  # ParallelEnv.__init__ compatibility
        pass

    @property
    def unwrapped(self) -> WarehouseEnv:
        return self.env

    def observation_space(self, agent: str) -> gymnasium.Space:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.Space:
        return self.action_spaces[agent]

    def reset(self, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        if seed is None:  # TorchRL resets once when it builds the env, then at rollout()
            seed = self._unstepped_seed
        self._unstepped_seed = seed
        obs, infos = self.env.reset(seed=seed, options=options)
        if self._info_keys is None:
            self._info_keys = flat_info_keys(self.env)
            self._episode_keys = [k for k in self._info_keys if k.startswith("episode_")]
        return self._convert(obs, infos)

    def step(self, actions: Mapping[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        self._unstepped_seed = None
        obs, rewards, terms, truncs, infos = self.env.step(actions)
        observations, flat = self._convert(obs, infos)
        return observations, rewards, terms, truncs, flat

    def state(self) -> np.ndarray:
        return self.env.state()

    def render(self) -> np.ndarray | None:
        return self.env.render()

    def close(self) -> None:
        self.env.close()

    # -- conversion
    def _convert(self, obs: Mapping[str, Any],
                 infos: Mapping[str, Mapping[str, Any]]) -> tuple[dict, dict]:
        k = self.env.n_slots
        flat_obs = self.env.config.flat_observation
        observations: dict[str, np.ndarray] = {}
        out: dict[str, dict[str, Any]] = {}
        for agent, o in obs.items():
            if flat_obs:
                vec, mask = o, o[-k:] > 0.5
            else:
                vec, mask = o["observation"], o["action_mask"].astype(bool)
            observations[agent] = vec
            per_value = np.empty((k, 2), dtype=bool)
            per_value[:, 0] = True  # sending nothing on a slot is always allowed
            per_value[:, 1] = mask
            info = infos.get(agent, {})
            flat: dict[str, Any] = {"action_mask": per_value}
            flat.update({f"comm_{key}": _number(v) for key, v in info["comm"].items()})
            flat.update({f"reward_{key}": _number(v)
                         for key, v in info["reward_components"].items()})
            episode = info.get("episode")
            for key in self._episode_keys:
                flat[key] = _number(episode[key[len("episode_"):]]) if episode else 0.0
            missing = set(self._info_keys or ()) - set(flat)
            if missing:  # a new info key in the env: keep TorchRL's spec in step
                raise RuntimeError(f"TorchRLView: info keys {sorted(missing)} missing for "
                                   f"{agent}; the env's infos changed shape")
            out[agent] = flat
        return observations, out


def torchrl_env(config: EnvConfig | Mapping[str, Any] | None = None, *,
                seed: int | None = None, return_state: bool = False,
                device: str = "cpu", **overrides: Any) -> Any:
    """A TorchRL ``PettingZooWrapper`` over ``parallel_env(config, **overrides)`` (see the
    module docstring): group ``"robot"`` with keys ``("robot", "observation")`` [n, D],
    ``("robot", "action")`` [n, k] (0/1 per slot, a masked Categorical), ``("robot",
    "action_mask")`` [n, k, 2], ``("robot", "reward")`` [n, 1], ``("robot", "info", name)``
    for every name of :func:`flat_info_keys`, and ``"state"`` (the centralized-critic state)
    with ``return_state=True``. ``seed`` seeds the first episode (an unseeded reset right
    after a seeded one, with no step between, repeats it: TorchRL resets once while building
    the env); later resets continue the env's generator. ImportError naming the extra when
    TorchRL is missing."""
    try:
        from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    except ImportError as e:
        raise ImportError(f"iknap_env.wrappers.torchrl_env needs TorchRL: {TORCHRL_EXTRA}") from e
    view = TorchRLView(WarehouseEnv(config, **overrides))
    with warnings.catch_warnings():  # "tested using version == 1.24.3": we test 1.27 here
        warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested",
                                category=UserWarning)
        return PettingZooWrapper(env=view, use_mask=False, done_on_any=False,
                                 categorical_actions=True, return_state=return_state,
                                 seed=seed, device=device)
