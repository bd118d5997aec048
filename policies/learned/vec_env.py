"""A small SB3 ``VecEnv`` over iknap ParallelEnvs: every robot of every env is one slot.

Why our own adapter and not SuperSuit (``pettingzoo_env_to_vec_env_v1`` +
``concat_vec_envs_v1``)? Three reasons, all found by trying (DESIGN.md, "Ecosystem traps"):
SuperSuit's SB3 wrapper crashes on ``PPO(seed=...)`` unless subclassed, its multi-process
variant hangs the interpreter at exit without ``close()``, and its auto-reset draws no seeds of
ours, so the training scenarios would not come from the training seed range. The adapter below
is ~150 lines, single-process (the machine has 2 cores; the simulation is the bottleneck, not
Python overhead), and fully deterministic for a fixed seed.

Layout: ``num_envs = n_parallel * n_robots``; slot ``e * n + a`` is ``robot_a`` of env ``e``.
All agents are present for the whole episode (the env's contract), so slots never go idle.
At an episode's end every slot of that env reports ``done``, its ``infos`` hold
``terminal_observation`` and ``TimeLimit.truncated`` (so PPO bootstraps truncations), and the
env is reset at once with the next seed of the training sequence (:class:`TrainingSeeds`).
The first slot of each env also carries SB3's ``info["episode"] = {"r", "l", "t", ...}`` plus
the env's episode metrics (``makespan``, ``collisions``, ...), so ``ep_info_buffer`` holds one
entry per episode and the metrics can be logged.

What turns the policy's batched actions into the env's actions dict is an
:class:`ActionAdapter` (per method): :class:`BinaryActions` for ``ppo``; the knapsack adapter
of :mod:`iknap_policies.learned.ppo_knapsack` for ``ppo_knapsack``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import gymnasium
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvObs, VecEnvStepReturn

from iknap_env import EnvConfig, WarehouseEnv
from iknap_env import parallel_env as make_parallel_env

__all__ = [
    "EVAL_SEED_BASE",
    "ActionAdapter",
    "AgentVecEnv",
    "BinaryActions",
    "TrainingSeeds",
    "flat_config",
]

#: Training seeds are 0 ... EVAL_SEED_BASE - 1; evaluation uses EVAL_SEED_BASE and above.
EVAL_SEED_BASE = 1_000_000


def flat_config(config: EnvConfig | dict[str, Any] | None) -> EnvConfig:
    """The config with ``flat_observation=True`` (what SB3 needs), validated."""
    if isinstance(config, EnvConfig):
        return EnvConfig.from_dict({**config.to_dict(), "flat_observation": True})
    return EnvConfig.from_dict({**dict(config or {}), "flat_observation": True})


class TrainingSeeds:
    """A deterministic stream of episode seeds in ``[0, EVAL_SEED_BASE)`` drawn from ``seed``."""

    def __init__(self, seed: int | None) -> None:
        self.rng = np.random.default_rng(seed)

    def next(self) -> int:
        return int(self.rng.integers(0, EVAL_SEED_BASE))


class ActionAdapter(Protocol):
    """Turns one env's batched policy actions (``[n, action_dim]``) into its actions dict."""

    action_space: gymnasium.Space

    def __call__(self, actions: np.ndarray, env: WarehouseEnv) -> dict[str, np.ndarray]: ...


class BinaryActions:
    """``ppo``: the policy's MultiBinary action *is* the env action (slot layout unchanged)."""

    def __init__(self, n: int, m: int) -> None:
        self.action_space = gymnasium.spaces.MultiBinary((n - 1) * m)

    def __call__(self, actions: np.ndarray, env: WarehouseEnv) -> dict[str, np.ndarray]:
        binary = (np.asarray(actions) > 0.5).astype(np.int8)
        return {agent: binary[a] for a, agent in enumerate(env.possible_agents)}


class AgentVecEnv(VecEnv):
    """``n_parallel`` ParallelEnvs of ``config`` as one SB3 VecEnv of ``n_parallel * n`` slots.

    ``adapter`` maps ``config`` dimensions to an :class:`ActionAdapter` (default
    :class:`BinaryActions`). ``seed`` starts the :class:`TrainingSeeds` stream; SB3's
    ``VecEnv.seed(s)`` (called by ``PPO(seed=s)``) restarts it from ``s`` at the next
    ``reset()``.
    """

    def __init__(
        self,
        config: EnvConfig | dict[str, Any] | None = None,
        *,
        n_parallel: int = 1,
        adapter: Callable[[int, int], ActionAdapter] | None = None,
        seed: int | None = 0,
    ) -> None:
        if not isinstance(n_parallel, int) or n_parallel < 1:
            raise ValueError(f"n_parallel must be an integer >= 1, got {n_parallel!r}")
        self.config = flat_config(config)
        self.n, self.m = self.config.n_robots, self.config.n_humans
        if self.n < 2 or self.m < 1:
            raise ValueError(f"learning needs n_robots >= 2 and n_humans >= 1 (some action "
                             f"slot), got n_robots={self.n}, n_humans={self.m}")
        self.envs: list[WarehouseEnv] = [make_parallel_env(self.config)
                                         for _ in range(n_parallel)]
        self.adapter: ActionAdapter = (adapter or BinaryActions)(self.n, self.m)
        self.seeds = TrainingSeeds(seed)
        first = self.envs[0]
        super().__init__(n_parallel * self.n, first.observation_space(first.possible_agents[0]),
                         self.adapter.action_space)
        self._actions: np.ndarray | None = None
        self._returns = np.zeros(n_parallel)
        self._lengths = np.zeros(n_parallel, dtype=np.int64)
        self._t0 = time.perf_counter()
        self.episode_seeds: list[int] = []  # every seed used, in order (for the record)

    # -- helpers
    def _reset_env(self, e: int) -> np.ndarray:
        env = self.envs[e]
        seed = self.seeds.next()
        self.episode_seeds.append(seed)
        obs, _ = env.reset(seed=seed)
        self._returns[e] = 0.0
        self._lengths[e] = 0
        return np.stack([obs[a] for a in env.possible_agents])

    # -- VecEnv API
    def reset(self) -> VecEnvObs:
        if self._seeds[0] is not None:  # VecEnv.seed(s) was called: restart the stream
            self.seeds = TrainingSeeds(self._seeds[0])
        self._reset_seeds()
        self._reset_options()
        return np.concatenate([self._reset_env(e) for e in range(len(self.envs))])

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        n = self.n
        acts = self._actions.reshape(len(self.envs), n, -1)
        obs_out, rew_out, done_out, info_out = [], [], [], []
        for e, env in enumerate(self.envs):
            obs, rew, term, trunc, infos = env.step(self.adapter(acts[e], env))
            agents = env.possible_agents
            stacked = np.stack([obs[a] for a in agents])
            reward = float(rew[agents[0]])  # team reward: the same for every agent
            self._returns[e] += reward
            self._lengths[e] += 1
            done = bool(term[agents[0]] or trunc[agents[0]])
            slot_infos: list[dict[str, Any]] = [dict(infos[a]) for a in agents]
            if done:
                metrics = dict(infos[agents[0]].get("episode", {}))
                truncated = bool(trunc[agents[0]]) and not bool(term[agents[0]])
                for i, info in enumerate(slot_infos):
                    info.pop("episode", None)
                    info["iknap_episode"] = metrics
                    info["terminal_observation"] = stacked[i]
                    info["TimeLimit.truncated"] = truncated
                slot_infos[0]["episode"] = {
                    "r": float(self._returns[e]), "l": int(self._lengths[e]),
                    "t": round(time.perf_counter() - self._t0, 6), **metrics}
                stacked = self._reset_env(e)
            obs_out.append(stacked)
            rew_out.append(np.full(n, reward, dtype=np.float32))
            done_out.append(np.full(n, done))
            info_out.extend(slot_infos)
        self._actions = None
        return np.concatenate(obs_out), np.concatenate(rew_out), np.concatenate(done_out), \
            info_out

    def close(self) -> None:
        for env in self.envs:
            env.close()

    def _slot_envs(self, indices: Any) -> list[WarehouseEnv]:
        return [self.envs[i // self.n] for i in self._get_indices(indices)]

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(env, attr_name) for env in self._slot_envs(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        for env in self._slot_envs(indices):
            setattr(env, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None,
                   **method_kwargs: Any) -> list[Any]:
        return [getattr(env, method_name)(*method_args, **method_kwargs)
                for env in self._slot_envs(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]
