"""An SB3 ``VecEnv`` over iknap ParallelEnvs for the candidate-scoring policies.

Every robot of every env is one VecEnv slot (``num_envs = n_parallel * n_robots``; slot
``e * n + a`` is ``robot_a`` of env ``e``), so PPO shares one set of parameters over the robots.
Robot a's observation is the feature matrix of its own action slots plus the global state:

    [ x[K, F] (row r*m + h: candidate a -> b about h, zeros if not sendable) | valid[K] | state ]

with ``K = (n-1)*m`` (the env's slot layout), ``x`` from
:func:`~iknap_policies.learned.features.candidate_features` and ``state = env.state()`` (what the
centralized critic reads; the actor reads only its candidates' rows). The action is one number
per slot: a Bernoulli request (``ppo``: ``MultiBinary(K)``) or a score (``ppo_knapsack``:
``Box(-30, 30, (K,))``, all robots' scores going to one exact knapsack).

Why our own adapter and not SuperSuit: its SB3 wrapper crashes on ``PPO(seed=...)``, its
multi-process variant hangs at exit without ``close()``, and its auto-reset draws no seeds of
ours (docs/design.md, "Ecosystem traps"); and the observation here is not the env's own. Episodes
end for all slots at once; each slot's reward is its robot's own (``reward.mode``
"individual" or "credit"; the team reward, the same for all, by default); their ``infos``
carry ``terminal_observation``, ``TimeLimit.truncated`` and, on the first slot, SB3's
``episode`` record plus the env's episode metrics. Each env is reset with the next seed of
:class:`TrainingSeeds` (training seeds only).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvObs, VecEnvStepReturn

from iknap_env import EnvConfig, WarehouseEnv
from iknap_env import parallel_env as make_parallel_env
from iknap_env.config import EVAL_SEED_BASE
from iknap_env.observations import state_size
from iknap_policies.learned.features import (
    N_FEATURES,
    CandidateFeatures,
    candidate_features,
    slot_index,
)
from iknap_policies.learned.ppo_knapsack import SCORE_CLIP, knapsack_selection

__all__ = ["CandidateVecEnv", "TrainingSeeds", "obs_layout"]

METHODS = ("ppo", "ppo_knapsack")


class TrainingSeeds:
    """A deterministic stream of episode seeds in ``[0, EVAL_SEED_BASE)`` drawn from ``seed``."""

    def __init__(self, seed: int | Sequence[int] | None) -> None:
        self.rng = np.random.default_rng(seed)

    def next(self) -> int:
        return int(self.rng.integers(0, EVAL_SEED_BASE))


def obs_layout(n: int, m: int) -> tuple[int, int, int]:
    """``(K, F, S)``: slots per robot, features per slot, state size."""
    return (n - 1) * m, N_FEATURES, state_size(n, m)


class CandidateVecEnv(VecEnv):
    """``n_parallel`` envs of ``config`` as one VecEnv of ``n_parallel * n`` robot slots
    (module docstring). ``method`` picks the action space; ``seed`` starts the training-seed
    stream (``VecEnv.seed(s)``, called by ``PPO(seed=s)``, restarts it at the next reset)."""

    def __init__(self, config: EnvConfig | dict[str, Any] | None = None, *,
                 method: str = "ppo_knapsack", n_parallel: int = 1,
                 seed: int | None = 0) -> None:
        if method not in METHODS:
            raise ValueError(f"method must be one of {list(METHODS)}, got {method!r}")
        if not isinstance(n_parallel, int) or n_parallel < 1:
            raise ValueError(f"n_parallel must be an integer >= 1, got {n_parallel!r}")
        cfg = config if isinstance(config, EnvConfig) else EnvConfig.from_dict(dict(config or {}))
        self.config = cfg
        self.n, self.m = cfg.n_robots, cfg.n_humans
        if self.n < 2 or self.m < 1:
            raise ValueError(f"learning needs n_robots >= 2 and n_humans >= 1 (some action "
                             f"slot), got n_robots={self.n}, n_humans={self.m}")
        self.method = method
        self._team = cfg.reward.mode == "team"
        self.K, self.F, self.S = obs_layout(self.n, self.m)
        self.envs: list[WarehouseEnv] = [make_parallel_env(cfg) for _ in range(n_parallel)]
        self.seeds = TrainingSeeds(seed)
        dim = self.K * self.F + self.K + self.S
        obs_space = gymnasium.spaces.Box(-np.inf, np.inf, (dim,), dtype=np.float32)
        if method == "ppo":
            act_space: gymnasium.Space = gymnasium.spaces.MultiBinary(self.K)
        else:
            act_space = gymnasium.spaces.Box(-SCORE_CLIP, SCORE_CLIP, (self.K,), dtype=np.float32)
        super().__init__(n_parallel * self.n, obs_space, act_space)
        self._feats: list[CandidateFeatures | None] = [None] * n_parallel
        self._slots: list[np.ndarray] = [np.zeros(0, np.int64)] * n_parallel
        self._actions: np.ndarray | None = None
        self._returns = np.zeros(n_parallel)
        self._lengths = np.zeros(n_parallel, dtype=np.int64)
        self._t0 = time.perf_counter()
        self.episode_seeds: list[int] = []
        self.env_steps = 0

    # -- observations
    def _observe(self, e: int) -> np.ndarray:
        env = self.envs[e]
        f = candidate_features(env.unwrapped.uplink())
        slots = slot_index(f.a, f.b, f.h, self.m)
        self._feats[e], self._slots[e] = f, slots
        n, K, F = self.n, self.K, self.F
        obs = np.zeros((n, K * F + K + self.S), dtype=np.float32)
        x = obs[:, :K * F].reshape(n, K, F)
        x[f.a, slots] = f.x
        obs[f.a, K * F + slots] = 1.0
        obs[:, K * F + K:] = env.unwrapped.state()[None, :]
        return obs

    def _reset_env(self, e: int) -> np.ndarray:
        seed = self.seeds.next()
        self.episode_seeds.append(seed)
        self.envs[e].reset(seed=seed)
        self._returns[e] = 0.0
        self._lengths[e] = 0
        return self._observe(e)

    def selection_actions(self, e: int, actions: np.ndarray) -> dict[str, np.ndarray]:
        """Env ``e``'s actions dict from its robots' slot actions ``[n, K]``."""
        f, slots = self._feats[e], self._slots[e]
        out = np.zeros((self.n, self.K), dtype=np.int8)
        if f is not None and len(f):
            values = np.asarray(actions, dtype=np.float64)[f.a, slots]
            if self.method == "ppo":
                chosen = values > 0.5
            else:
                chosen = knapsack_selection(values, f)
            out[f.a[chosen], slots[chosen]] = 1
        return {agent: out[a] for a, agent in enumerate(self.envs[e].possible_agents)}

    # -- VecEnv API
    def reset(self) -> VecEnvObs:
        if self._seeds[0] is not None:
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
            _, rew, term, trunc, infos = env.step(self.selection_actions(e, acts[e]))
            self.env_steps += 1
            agents = env.possible_agents
            # each robot's own reward (reward.mode "individual" or "credit"; "team": the same
            # for every robot); the episode record's return is the team's, or the robots' mean
            reward = np.array([rew[a] for a in agents], dtype=np.float32)
            self._returns[e] += (float(rew[agents[0]]) if self._team
                                 else float(np.mean([rew[a] for a in agents])))
            self._lengths[e] += 1
            done = bool(term[agents[0]] or trunc[agents[0]])
            slot_infos: list[dict[str, Any]] = [{} for _ in agents]
            if done:
                metrics = dict(infos[agents[0]].get("episode", {}))
                truncated = bool(trunc[agents[0]]) and not bool(term[agents[0]])
                final = self._observe(e)
                for i, info in enumerate(slot_infos):
                    info["terminal_observation"] = final[i]
                    info["TimeLimit.truncated"] = truncated
                slot_infos[0]["episode"] = {
                    "r": float(self._returns[e]), "l": int(self._lengths[e]),
                    "t": round(time.perf_counter() - self._t0, 6), **metrics}
                stacked = self._reset_env(e)
            else:
                stacked = self._observe(e)
            obs_out.append(stacked)
            rew_out.append(reward)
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

