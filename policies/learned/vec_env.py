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

import multiprocessing as mp
import signal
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

__all__ = ["CandidateVecEnv", "SubprocCandidateVecEnv", "TrainingSeeds", "make_vec_env",
           "obs_layout"]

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
                 seed: int | Sequence[int] | None = 0) -> None:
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
        self.dim = dim = self.K * self.F + self.K + self.S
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
    def _observe(self, e: int, out: np.ndarray | None = None) -> np.ndarray:
        """Env ``e``'s robots' observations ``[n, dim]``, written into ``out`` (a fresh array
        if None)."""
        env = self.envs[e]
        f = candidate_features(env.unwrapped.uplink())
        slots = slot_index(f.a, f.b, f.h, self.m)
        self._feats[e], self._slots[e] = f, slots
        n, K, F = self.n, self.K, self.F
        if out is None:
            out = np.zeros((n, K * F + K + self.S), dtype=np.float32)
        else:
            out[:, :K * F + K] = 0.0
        x = out[:, :K * F].reshape(n, K, F)
        x[f.a, slots] = f.x
        out[f.a, K * F + slots] = 1.0
        out[:, K * F + K:] = env.unwrapped.state()[None, :]
        return out

    def _reset_env(self, e: int, out: np.ndarray | None = None) -> np.ndarray:
        seed = self.seeds.next()
        self.episode_seeds.append(seed)
        self.envs[e].reset(seed=seed)
        self._returns[e] = 0.0
        self._lengths[e] = 0
        return self._observe(e, out)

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
    def _new_obs(self) -> np.ndarray:
        return np.empty((self.num_envs, self.dim), dtype=np.float32)

    def reset(self) -> VecEnvObs:
        return self.reset_into(self._new_obs())

    def reset_into(self, obs: np.ndarray) -> np.ndarray:
        """:meth:`reset`, the observations written into ``obs`` ``[num_envs, dim]``."""
        if self._seeds[0] is not None:
            self.seeds = TrainingSeeds(self._seeds[0])
        self._reset_seeds()
        self._reset_options()
        n = self.n
        for e in range(len(self.envs)):
            self._reset_env(e, obs[e * n:(e + 1) * n])
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        obs = self._new_obs()
        rew, done, infos = self.step_into(self._actions, obs)
        return obs, rew, done, infos

    def step_into(self, actions: np.ndarray, obs: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """Step with ``actions`` ``[num_envs, K]``; the next observations are written into
        ``obs`` ``[num_envs, dim]``; returns (rewards, dones, infos)."""
        n = self.n
        acts = np.asarray(actions).reshape(len(self.envs), n, -1)
        rew_out = np.empty(self.num_envs, dtype=np.float32)
        done_out = np.empty(self.num_envs, dtype=bool)
        info_out: list[dict[str, Any]] = []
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
            rows = obs[e * n:(e + 1) * n]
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
                self._reset_env(e, rows)
            else:
                self._observe(e, rows)
            rew_out[e * n:(e + 1) * n] = reward
            done_out[e * n:(e + 1) * n] = done
            info_out.extend(slot_infos)
        self._actions = None
        return rew_out, done_out, info_out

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



# ------------------------------------------------------------------------------ subprocesses
def _worker(conn: Any, config: EnvConfig, method: str, n_parallel: int, seed: list[int],
            shared: Any, lo: int) -> None:
    """One shard: a :class:`CandidateVecEnv` stepped on the parent's commands. Its
    observations go into rows ``lo :`` of the parent's shared array ``shared``; the pipe
    carries the actions, rewards, dones and infos only."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides when to stop
    # load (or compile) the kernels on a throw-away env before the parent's clock runs; it
    # draws nothing from this worker's seed stream
    warm = CandidateVecEnv(config, method=method, n_parallel=1, seed=0)
    warm.reset()
    warm.step(np.zeros((warm.num_envs, warm.K), dtype=np.float32))
    warm.close()
    venv = CandidateVecEnv(config, method=method, n_parallel=n_parallel, seed=seed)
    obs = np.frombuffer(shared, dtype=np.float32).reshape(-1, venv.dim)[lo:lo + venv.num_envs]
    conn.send("ready")
    try:
        while True:
            cmd, arg = conn.recv()
            if cmd == "step":
                conn.send(venv.step_into(arg, obs))
            elif cmd == "reset":
                venv.seeds = TrainingSeeds(arg)
                venv.reset_into(obs)
                conn.send(None)
            elif cmd == "get_attr":
                conn.send(venv.get_attr(arg))
            elif cmd == "counters":
                conn.send((venv.env_steps, list(venv.episode_seeds)))
            elif cmd == "close":
                break
    except (EOFError, BrokenPipeError):  # the parent is gone
        pass
    finally:
        venv.close()
        conn.close()


class SubprocCandidateVecEnv(VecEnv):
    """:class:`CandidateVecEnv` split over ``workers`` processes: each steps
    ``n_parallel / workers`` envs (and scores their candidates) while the others do, so the
    env side of training uses every core. The slot layout is the in-process one (env ``e`` of
    worker ``w`` is env ``w * share + e``); each worker draws its episode seeds from its own
    training-seed stream ``[seed, w]``, so a run is deterministic for a given ``workers`` but
    does not replay the in-process run's episodes. The workers write their observations into
    one shared-memory array (the pipes carry actions, rewards, dones and infos); each step
    returns a copy of it. The constructor returns once every worker has loaded its kernels
    (one throw-away step each). Always ``close()`` it (workers are daemons: they also end with
    the parent)."""

    def __init__(self, config: EnvConfig | dict[str, Any] | None = None, *,
                 method: str = "ppo_knapsack", n_parallel: int = 2, workers: int = 2,
                 seed: int | None = 0) -> None:
        if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
            raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
        if not isinstance(n_parallel, int) or n_parallel < workers or n_parallel % workers:
            raise ValueError(f"n_parallel must be a multiple of workers = {workers}, got "
                             f"{n_parallel!r}")
        cfg = config if isinstance(config, EnvConfig) else EnvConfig.from_dict(dict(config or {}))
        probe = CandidateVecEnv(cfg, method=method, n_parallel=1, seed=seed)  # checks, spaces
        self.config, self.method, self.n, self.m = cfg, method, probe.n, probe.m
        self.K, self.F, self.S = probe.K, probe.F, probe.S
        obs_space, act_space = probe.observation_space, probe.action_space
        probe.close()
        self._seed = 0 if seed is None else int(seed)
        self._share = n_parallel // workers
        ctx = mp.get_context("spawn")  # no fork of a process that holds torch's threads
        dim = probe.dim
        self._shared = ctx.RawArray("f", n_parallel * self.n * dim)  # float32 observations
        self._obs = np.frombuffer(self._shared, dtype=np.float32).reshape(-1, dim)
        self._conns: list[Any] = []
        self._procs: list[Any] = []
        for w in range(workers):
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_worker, args=(child, cfg, method, self._share,
                                                     [self._seed, w], self._shared,
                                                     w * self._share * self.n), daemon=True)
            proc.start()
            child.close()
            self._conns.append(parent)
            self._procs.append(proc)
        for conn in self._conns:  # every worker has its kernels loaded
            if conn.recv() != "ready":
                raise RuntimeError("a SubprocCandidateVecEnv worker did not start")
        self._actions: np.ndarray | None = None
        super().__init__(n_parallel * self.n, obs_space, act_space)

    @property
    def num_workers(self) -> int:
        return len(self._conns)

    def reset(self) -> VecEnvObs:
        if self._seeds[0] is not None:
            self._seed = int(self._seeds[0])
        self._reset_seeds()
        self._reset_options()
        for w, conn in enumerate(self._conns):
            conn.send(("reset", [self._seed, w]))
        for conn in self._conns:
            conn.recv()
        return self._obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        per = self._share * self.n
        for w, conn in enumerate(self._conns):
            conn.send(("step", self._actions[w * per:(w + 1) * per]))
        parts = [conn.recv() for conn in self._conns]
        self._actions = None
        infos: list[dict[str, Any]] = []
        for p in parts:
            infos.extend(p[2])
        return (self._obs.copy(), np.concatenate([p[0] for p in parts]),
                np.concatenate([p[1] for p in parts]), infos)

    def counters(self) -> tuple[int, list[int]]:
        """(env steps, episode seeds) summed over the workers."""
        steps, seeds = 0, []
        for conn in self._conns:
            conn.send(("counters", None))
        for conn in self._conns:
            s, e = conn.recv()
            steps += s
            seeds += e
        return steps, seeds

    def close(self) -> None:
        for conn in self._conns:
            try:
                conn.send(("close", None))
            except (BrokenPipeError, OSError):
                pass
        for proc in self._procs:
            proc.join(timeout=10)
            if proc.is_alive():
                proc.terminate()
                proc.join()
        for conn in self._conns:
            conn.close()
        self._conns, self._procs = [], []

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        for conn in self._conns:
            conn.send(("get_attr", attr_name))
        values: list[Any] = []
        for conn in self._conns:
            values += conn.recv()
        return [values[i] for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        raise NotImplementedError("SubprocCandidateVecEnv does not set env attributes")

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None,
                   **method_kwargs: Any) -> list[Any]:
        raise NotImplementedError("SubprocCandidateVecEnv does not call env methods")

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]


def make_vec_env(config: EnvConfig | dict[str, Any] | None = None, *,
                 method: str = "ppo_knapsack", n_parallel: int = 2, workers: int = 0,
                 seed: int | None = 0) -> CandidateVecEnv | SubprocCandidateVecEnv:
    """``workers = 0``: :class:`CandidateVecEnv` (in this process); else
    :class:`SubprocCandidateVecEnv` over that many processes."""
    if workers == 0:
        return CandidateVecEnv(config, method=method, n_parallel=n_parallel, seed=seed)
    return SubprocCandidateVecEnv(config, method=method, n_parallel=n_parallel,
                                  workers=workers, seed=seed)
