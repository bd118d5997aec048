"""Train a learned communication policy: behaviour cloning of AoI, then PPO (SB3).

Usage::

    python -m iknap_policies.learned.train --method ppo_knapsack --timesteps 600000 --seed 0 \\
        --out runs/ppo_knapsack_s0
    python -m iknap_policies.learned.train --method ppo --timesteps 3000 --bc-episodes 1 \\
        --set n_robots=3 --set n_humans=2 --set max_time_s=15 --out runs/tiny

``--fast`` trains faster: other compute settings and two PPO epochs per rollout instead of four
(:data:`FAST`; ``python -m iknap_policies.learned.bench_train`` measures it). (``iknap-train``
is the same CLI.) ``--set key=value`` takes the env's flat or dotted config
names. Timesteps count agent transitions: one env step of n robots is n timesteps.

Three phases, all on training seeds (``< EVAL_SEED_BASE``):

1. **Teacher data.** ``--bc-episodes`` episodes of :class:`iknap_policies.AoI` (the best
   hand-made selector of world v1); every ``--bc-stride``-th cycle's candidates are kept with
   their features, AoI's value and AoI's choice, and every cycle's state with its discounted
   return.
2. **Warm start.** The scorer is fitted to the teacher: ``ppo_knapsack`` regresses its score onto
   ``log(AoI value + 1e-3)`` (then ``exp(score)`` under the exact knapsack selects what AoI
   selects, up to ties); ``ppo`` is trained with cross-entropy to request what AoI sent. The
   centralized critic is fitted to the teacher's returns, so PPO's first advantages are not
   noise.
3. **PPO** (SB3) with :class:`~iknap_policies.learned.sb3_policy.SlotActorCritic`: shared
   candidate scorer, MAPPO-style critic on ``env.state()``, the env's reward: the team reward
   by default, each robot's own with ``--set reward.mode=credit`` (or ``individual``).

Evaluation during training: at the start of PPO and every ``--eval-every`` timesteps the
deterministic policy runs ``--eval-seeds`` episodes on *evaluation* seeds
``CURVE_SEED_BASE + i`` (disjoint from the seeds of the final tables, which start at
EVAL_SEED_BASE); nothing is selected on them -- the final parameters are shipped whatever the
curve says.

Writes into ``--out``: ``weights.npz`` + ``meta.json`` (the checkpoint; load with
``iknap_policies.make(METHOD, path=OUT)``); ``warm_start/`` (the checkpoint after phase 2,
before PPO: what reinforcement learning added is the difference); ``progress.csv`` (one row
per PPO rollout: timesteps, episodes, training reward / makespan / collisions over the last
``--window`` episodes, wall time, agent-steps per second); ``eval.csv`` (one row per
evaluation: timesteps and, per metric, the mean over the evaluation seeds);
``eval_episodes.csv`` (every evaluation episode); ``config.json`` (everything needed to rerun).
The same arguments give the same parameters (one torch thread; SB3 seeded with ``--seed``).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import shlex
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import stable_baselines3
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback

import iknap_policies
from iknap_env import EnvConfig
from iknap_env import parallel_env as make_parallel_env
from iknap_env.config import EVAL_SEED_BASE
from iknap_env.config import parse_overrides as parse_set
from iknap_policies.base import to_actions
from iknap_policies.cli import add_quiet, add_set, add_version, prog
from iknap_policies.learned.checkpoint import METHODS, save_checkpoint, scorer_from_torch
from iknap_policies.learned.features import N_FEATURES, VALUE_FLOOR, candidate_features
from iknap_policies.learned.ppo import PPOSelector
from iknap_policies.learned.ppo_knapsack import PPOKnapsackSelector
from iknap_policies.learned.sb3_policy import SlotActorCritic
from iknap_policies.learned.vec_env import TrainingSeeds, make_vec_env

__all__ = ["CURVE_SEED_BASE", "FAST", "FAST_N_EPOCHS", "TANH_KERNELS", "BCConfig", "Compute",
           "EvalConfig", "NumpyTanh", "PPOHyper", "collect_teacher", "main", "parse_set", "train",
           "use_numpy_tanh"]

#: evaluation seeds of the learning curves: CURVE_SEED_BASE + i (final tables use
#: EVAL_SEED_BASE + i, i < 100 000)
CURVE_SEED_BASE = EVAL_SEED_BASE + 900_000
EVAL_METRICS = ("makespan", "mean_travel_time", "collisions", "timeout")
PROGRESS_FIELDS = ("timesteps", "episodes", "ep_rew_mean", "makespan_mean", "collisions_mean",
                   "wall_s", "agent_steps_per_s")


@dataclass(frozen=True)
class PPOHyper:
    """PPO settings (SB3 names; ``n_steps`` per robot slot) and the network sizes."""

    n_steps: int = 64
    batch_size: int = 512
    n_epochs: int = 4
    learning_rate: float = 1e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.1
    ent_coef: float = 0.0
    target_kl: float | None = 0.03
    hidden: tuple[int, ...] = field(default=(64, 64))
    critic_hidden: tuple[int, ...] = field(default=(128, 128))
    activation: str = "tanh"
    log_std_init: float = -1.0


@dataclass(frozen=True)
class BCConfig:
    """Teacher data and warm start (module docstring, phases 1-2)."""

    episodes: int = 12
    stride: int = 2
    epochs: int = 40
    lr: float = 3e-3
    batch_size: int = 4096


#: how the networks' tanh is computed (:class:`Compute`)
TANH_KERNELS = ("torch", "numpy")


@dataclass(frozen=True)
class Compute:
    """Where training runs: ``n_parallel`` envs stepped side by side, in this process
    (``workers = 0``) or split over ``workers`` subprocesses (``n_parallel`` a multiple of it;
    :class:`~iknap_policies.learned.vec_env.SubprocCandidateVecEnv`), ``threads`` torch CPU
    threads (None: torch's default), and the ``tanh`` kernel of the actor's and the critic's
    hidden layers: ``"torch"`` (``torch.tanh``) or ``"numpy"`` (``np.tanh`` forward, torch's
    own ``1 - y²`` backward; :class:`NumpyTanh`). The two agree to 1 ulp of float32 (a third
    of the values differ by that ulp), so a run is deterministic for either, but the same
    seed gives other parameters under the other kernel."""

    n_parallel: int = 2
    workers: int = 0
    threads: int | None = 1
    tanh: str = "torch"


#: ``--fast``, with :data:`FAST_N_EPOCHS`: settings that the throughput bench
#: (:mod:`~iknap_policies.learned.bench_train`) measured above 5,000 agent-steps/s on 2 idle
#: cores: four envs in this process (two worker processes were slower), one torch thread (two
#: were faster on the idle machine and several times slower beside other work), numpy's tanh
FAST = Compute(n_parallel=4, workers=0, threads=1, tanh="numpy")
#: ``--fast``'s PPO epochs per rollout (the default is :attr:`PPOHyper.n_epochs`): each
#: rollout is used twice instead of four times, which halves the update
FAST_N_EPOCHS = 2


class _NumpyTanhFn(torch.autograd.Function):
    @staticmethod
    def forward(ctx: Any, x: torch.Tensor) -> torch.Tensor:
        y = torch.from_numpy(np.tanh(x.detach().numpy()))
        ctx.save_for_backward(y)
        return y

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> torch.Tensor:
        (y,) = ctx.saved_tensors
        return torch.ops.aten.tanh_backward(grad, y)


class NumpyTanh(torch.nn.Module):
    """``nn.Tanh`` with numpy's vectorised tanh in the forward pass (CPU tensors only; the
    gradient is torch's ``tanh_backward``). torch 2.13's CPU tanh took about ten times
    numpy's on the development machine ([8704, 64] float32: 1.1 ms against 0.09 ms)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return _NumpyTanhFn.apply(x)


def use_numpy_tanh(module: torch.nn.Module) -> int:
    """Replace every ``nn.Tanh`` inside ``module`` by :class:`NumpyTanh` (parameter-free: the
    weights and the optimizer are untouched); returns how many were replaced."""
    count = 0
    for name, child in module.named_children():
        if isinstance(child, torch.nn.Tanh):
            setattr(module, name, NumpyTanh())
            count += 1
        else:
            count += use_numpy_tanh(child)
    return count


@dataclass(frozen=True)
class EvalConfig:
    """The learning curve and the training log: evaluate every ``every`` timesteps (0: only at
    the start of PPO) on ``seeds`` evaluation episodes; training means over the last
    ``window`` episodes."""

    every: int = 150_000
    seeds: int = 10
    window: int = 20


# ------------------------------------------------------------------------------ teacher
def collect_teacher(cfg: EnvConfig, episodes: int, stride: int, gamma: float,
                    seeds: TrainingSeeds) -> dict[str, np.ndarray]:
    """Run AoI on ``episodes`` training episodes (module docstring, phase 1).

    Returns ``x`` [R, F] (candidate features), ``value`` [R] (AoI's value), ``chosen`` [R]
    (AoI sent it), ``state`` [T, S] and ``ret`` [T] (discounted team return from that cycle).
    """
    teacher = iknap_policies.make("aoi")
    env = make_parallel_env(cfg)
    xs, values, chosen, states, rets = [], [], [], [], []
    for _ in range(episodes):
        env.reset(seed=seeds.next())
        rewards: list[float] = []
        cycle = 0
        while env.agents:
            up = env.unwrapped.uplink()
            sel = teacher.select(up)
            if cycle % stride == 0:
                f = candidate_features(up)
                if len(f):
                    xs.append(f.x)
                    values.append(f.value)
                    chosen.append(sel[f.a, f.b, f.h])
            states.append(env.unwrapped.state())
            _, rew, _, _, _ = env.step(to_actions(sel, env))
            rewards.append(float(next(iter(rew.values()))) if rew else 0.0)
            cycle += 1
        ret = np.zeros(len(rewards))
        acc = 0.0
        for t in range(len(rewards) - 1, -1, -1):
            acc = rewards[t] + gamma * acc
            ret[t] = acc
        rets.append(ret)
    env.close()

    def cat(parts: list[np.ndarray], shape: tuple[int, ...]) -> np.ndarray:
        return np.concatenate(parts) if parts else np.zeros(shape)

    return {"x": cat(xs, (0, N_FEATURES)).astype(np.float32), "value": cat(values, (0,)),
            "chosen": cat(chosen, (0,)).astype(bool),
            "state": np.asarray(states, dtype=np.float32), "ret": cat(rets, (0,))}


def warm_start(policy: SlotActorCritic, data: Mapping[str, np.ndarray], method: str,
               bc: BCConfig, seed: int) -> dict[str, float]:
    """Fit the scorer to the teacher and the critic to its returns (phase 2); final losses."""
    gen = torch.Generator().manual_seed(seed)
    x = torch.as_tensor(data["x"])
    if method == "ppo_knapsack":
        target = torch.as_tensor(np.log(data["value"] + VALUE_FLOOR), dtype=torch.float32)
        loss_fn: Any = torch.nn.MSELoss()
    else:
        target = torch.as_tensor(data["chosen"], dtype=torch.float32)
        loss_fn = torch.nn.BCEWithLogitsLoss()
    state = torch.as_tensor(data["state"])
    ret = torch.as_tensor(data["ret"], dtype=torch.float32)

    def fit(module: Any, inputs: torch.Tensor, y: torch.Tensor, loss: Any) -> float:
        opt = torch.optim.Adam(module.parameters(), lr=bc.lr)
        last = math.nan
        for _ in range(bc.epochs):
            perm = torch.randperm(inputs.shape[0], generator=gen)
            total, count = 0.0, 0
            for start in range(0, inputs.shape[0], bc.batch_size):
                idx = perm[start:start + bc.batch_size]
                opt.zero_grad()
                out = module(inputs[idx]).squeeze(-1)
                value = loss(out, y[idx])
                value.backward()
                opt.step()
                total += float(value.detach()) * idx.numel()
                count += idx.numel()
            last = total / max(count, 1)
        return last

    losses = {"scorer_loss": fit(policy.scorer, x, target, loss_fn) if len(x) else math.nan,
              "critic_loss": fit(policy.critic, state, ret, torch.nn.MSELoss())
              if len(state) else math.nan}
    if method == "ppo" and len(x):
        with torch.no_grad():
            pred = policy.scorer(x).squeeze(-1) > 0
        losses["agreement"] = float((pred == torch.as_tensor(data["chosen"])).float().mean())
    return losses


# ------------------------------------------------------------------------------ evaluation
def _selector(policy: SlotActorCritic, method: str) -> Any:
    scorer = scorer_from_torch(policy.scorer, policy.activation, float(policy.log_std.detach()))
    cls = PPOSelector if method == "ppo" else PPOKnapsackSelector
    return cls.from_scorer(scorer)


def evaluate(policy: SlotActorCritic, method: str, cfg: EnvConfig,
             seeds: Sequence[int]) -> list[dict[str, Any]]:
    """The deterministic policy on ``seeds``: one metrics dict per episode."""
    from iknap_policies.episode import run_selector  # the benchmark's episode loop

    selector = _selector(policy, method)
    rows = []
    for s in seeds:
        metrics, _ = run_selector(cfg, selector, int(s))
        rows.append({"seed": int(s), **{k: metrics[k] for k in EVAL_METRICS}})
    return rows


class _Recorder(BaseCallback):
    """progress.csv per rollout, eval.csv / eval_episodes.csv every ``eval_every`` timesteps."""

    def __init__(self, out: Path, method: str, cfg: EnvConfig, eval_every: int,
                 eval_seeds: Sequence[int], window: int, log: bool, t0: float) -> None:
        super().__init__(verbose=0)
        self.out, self.method, self.cfg = out, method, cfg
        self.eval_every, self.eval_seeds = eval_every, list(eval_seeds)
        self.window, self.log, self.t0 = window, log, t0
        self.episodes: list[dict[str, Any]] = []
        self.eval_rows: list[dict[str, Any]] = []
        self._next_eval = 0
        self._sim_wall = 0.0
        self._files: dict[str, Any] = {}
        self._writers: dict[str, csv.DictWriter] = {}

    def _writer(self, name: str, fields: Sequence[str]) -> csv.DictWriter:
        if name not in self._writers:
            self._files[name] = open(self.out / name, "w", newline="")  # noqa: SIM115
            self._writers[name] = csv.DictWriter(self._files[name], fieldnames=list(fields))
            self._writers[name].writeheader()
        return self._writers[name]

    def run_eval(self) -> None:
        if not self.eval_seeds:
            return
        t = time.perf_counter()
        policy = self.model.policy
        assert isinstance(policy, SlotActorCritic)
        rows = evaluate(policy, self.method, self.cfg, self.eval_seeds)
        self._sim_wall += time.perf_counter() - t
        ts = int(self.model.num_timesteps)
        ep = self._writer("eval_episodes.csv", ("timesteps", "seed", *EVAL_METRICS))
        for r in rows:
            ep.writerow({"timesteps": ts, **r})
        summary: dict[str, Any] = {"timesteps": ts}
        for k in EVAL_METRICS:
            vals = [float(r[k]) for r in rows if math.isfinite(float(r[k]))]
            summary[k] = round(float(np.mean(vals)), 4) if vals else ""
        self._writer("eval.csv", list(summary)).writerow(summary)
        self.eval_rows.append(summary)
        for f in self._files.values():
            f.flush()
        if self.log:
            print(f"[train] eval t={ts:>9d} on {len(rows)} evaluation seeds: makespan="
                  f"{summary['makespan']} travel={summary['mean_travel_time']} "
                  f"collisions={summary['collisions']}", flush=True)

    def _on_training_start(self) -> None:
        self.run_eval()
        self._next_eval = int(self.model.num_timesteps) + self.eval_every

    def _on_step(self) -> bool:
        for info in self.locals.get("infos", ()):
            ep = info.get("episode")
            if ep is not None:
                self.episodes.append(ep)
        return True

    def _on_rollout_end(self) -> None:
        last = self.episodes[-self.window:]

        def mean(key: str) -> float:
            vals = [float(e[key]) for e in last if key in e and math.isfinite(float(e[key]))]
            return round(float(np.mean(vals)), 4) if vals else math.nan

        wall = time.perf_counter() - self.t0
        train_wall = max(wall - self._sim_wall, 1e-9)
        row = {"timesteps": int(self.model.num_timesteps), "episodes": len(self.episodes),
               "ep_rew_mean": mean("r"), "makespan_mean": mean("makespan"),
               "collisions_mean": mean("collisions"), "wall_s": round(wall, 2),
               "agent_steps_per_s": round(self.model.num_timesteps / train_wall, 1)}
        self._writer("progress.csv", PROGRESS_FIELDS).writerow(
            {k: ("" if isinstance(v, float) and math.isnan(v) else v) for k, v in row.items()})
        self._files["progress.csv"].flush()
        if self.log:
            print(f"[train] t={row['timesteps']:>9d} episodes={row['episodes']:>5d} "
                  f"reward={row['ep_rew_mean']:8.3f} makespan={row['makespan_mean']:6.2f} "
                  f"collisions={row['collisions_mean']:.2f} wall={row['wall_s']:.0f}s "
                  f"agent-steps/s={row['agent_steps_per_s']:.0f}", flush=True)
        if self.eval_every > 0 and self.model.num_timesteps >= self._next_eval:
            self.run_eval()
            self._next_eval += self.eval_every

    def close(self) -> None:
        for f in self._files.values():
            f.close()
        self._files.clear()


# ------------------------------------------------------------------------------ train
def train(method: str, timesteps: int, out: str | Path,
          config: EnvConfig | Mapping[str, Any] | None = None, *, seed: int = 0,
          hyper: PPOHyper | None = None, bc: BCConfig | None = None,
          compute: Compute | None = None, evaluation: EvalConfig | None = None,
          progress: bool = True, command: str | None = None) -> dict[str, Any]:
    """Train ``method`` (module docstring); write the files into ``out``; return the record
    saved as ``config.json`` (``command``: the command line to record). ValueError for bad
    arguments."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {list(METHODS)}, got {method!r}")
    ev = evaluation or EvalConfig()
    eval_every, eval_seeds, window = ev.every, ev.seeds, ev.window
    run = compute or Compute()
    n_parallel, threads = run.n_parallel, run.threads
    for key, val, lo in (("timesteps", timesteps, 0), ("seed", seed, 0),
                         ("eval_every", eval_every, 0), ("eval_seeds", eval_seeds, 0),
                         ("n_parallel", n_parallel, 1), ("window", window, 1),
                         ("workers", run.workers, 0)):
        if isinstance(val, bool) or not isinstance(val, int) or val < lo:
            raise ValueError(f"{key} must be an integer >= {lo}, got {val!r}")
    if run.tanh not in TANH_KERNELS:
        raise ValueError(f"tanh must be one of {list(TANH_KERNELS)}, got {run.tanh!r}")
    hyper = hyper or PPOHyper()
    bc = bc or BCConfig()
    cfg = config if isinstance(config, EnvConfig) else EnvConfig.from_dict(dict(config or {}))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if threads is not None:
        torch.set_num_threads(threads)
    t0 = time.perf_counter()
    venv = make_vec_env(cfg, method=method, n_parallel=n_parallel, workers=run.workers,
                        seed=seed)
    rollout = hyper.n_steps * venv.num_envs
    if rollout % hyper.batch_size:
        raise ValueError(f"batch_size={hyper.batch_size} must divide the rollout size n_steps * "
                         f"n_parallel * n_robots = {rollout}")
    recorder = None
    try:
        model = PPO(
            SlotActorCritic, venv, seed=seed, device="cpu", verbose=0,
            n_steps=hyper.n_steps, batch_size=hyper.batch_size, n_epochs=hyper.n_epochs,
            learning_rate=hyper.learning_rate, gamma=hyper.gamma, gae_lambda=hyper.gae_lambda,
            clip_range=hyper.clip_range, ent_coef=hyper.ent_coef, target_kl=hyper.target_kl,
            policy_kwargs={"method": method, "n_slots": venv.K, "n_features": venv.F,
                           "hidden": hyper.hidden, "activation": hyper.activation,
                           "critic_hidden": hyper.critic_hidden,
                           "log_std_init": hyper.log_std_init},
        )
        if run.tanh == "numpy":
            use_numpy_tanh(model.policy)
        t_teacher = time.perf_counter()
        data = collect_teacher(cfg, bc.episodes, bc.stride, hyper.gamma,
                               TrainingSeeds(np.random.SeedSequence([seed, 1]).entropy))
        t_fit = time.perf_counter()
        assert isinstance(model.policy, SlotActorCritic)
        losses = warm_start(model.policy, data, method, bc, seed) if bc.episodes else {}
        save_checkpoint(out / "warm_start", scorer_from_torch(
            model.policy.scorer, hyper.activation, float(model.policy.log_std.detach())),
            method, training={"method": method, "seed": seed, "timesteps_done": 0,
                              "bc": asdict(bc), "warm_start": losses})
        t_ppo = time.perf_counter()
        if progress:
            print(f"[train] teacher: {bc.episodes} AoI episodes, {len(data['x'])} candidate "
                  f"rows in {t_fit - t_teacher:.0f} s; warm start {t_ppo - t_fit:.0f} s "
                  f"{ {k: round(v, 4) for k, v in losses.items()} }", flush=True)
        recorder = _Recorder(out, method, cfg, eval_every,
                             [CURVE_SEED_BASE + i for i in range(eval_seeds)], window,
                             progress, t_ppo)
        if timesteps > 0:
            model.learn(total_timesteps=timesteps, callback=recorder)
        else:
            recorder.model = model
            recorder.run_eval()
        scorer = scorer_from_torch(model.policy.scorer, hyper.activation,
                                   float(model.policy.log_std.detach()))
    finally:
        venv.close()
        if recorder is not None:
            recorder.close()
    wall = time.perf_counter() - t0
    ppo_wall = time.perf_counter() - t_ppo - (recorder._sim_wall if recorder else 0.0)
    record = {
        "method": method, "seed": seed, "timesteps": timesteps,
        "timesteps_done": int(model.num_timesteps), "wall_s": round(wall, 2),
        "ppo_agent_steps_per_s": round(model.num_timesteps / max(ppo_wall, 1e-9), 1),
        "episodes": len(recorder.episodes) if recorder else 0, "n_parallel": n_parallel,
        "compute": asdict(run),
        "teacher_s": round(t_fit - t_teacher, 2), "warm_start_s": round(t_ppo - t_fit, 2),
        "warm_start": losses, "ppo": asdict(hyper), "bc": asdict(bc), "evaluation": asdict(ev),
        "eval": recorder.eval_rows if recorder else [], "env_config": cfg.to_dict(),
        "versions": {"stable_baselines3": stable_baselines3.__version__,
                     "torch": torch.__version__, "numpy": np.__version__},
        "command": command or "",
    }
    save_checkpoint(out, scorer, method, training={
        k: record[k] for k in ("method", "seed", "timesteps_done", "wall_s",
                               "ppo_agent_steps_per_s", "bc", "ppo", "versions", "command")})
    (out / "config.json").write_text(json.dumps(record, indent=2, default=str) + "\n")
    if progress:
        print(f"[train] done in {wall:.0f} s ({record['ppo_agent_steps_per_s']:.0f} agent-steps/s "
              f"in PPO); checkpoint {out}", flush=True)
    return record


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog("iknap_policies.learned.train"),
                                description="Train a learned communication policy "
                                            "(AoI warm start, then SB3 PPO).")
    add_version(p)
    p.add_argument("--method", required=True, choices=METHODS)
    p.add_argument("--timesteps", required=True, type=int,
                   help="PPO agent transitions (n per env step); 0 = warm start only")
    add_set(p, "the training env (e.g. --set n_robots=3)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="output folder (the checkpoint)")
    p.add_argument("--fast", action="store_true",
                   help=f"the preset measured above 5,000 agent-steps/s on 2 idle cores: "
                        f"--n-parallel "
                        f"{FAST.n_parallel} --workers {FAST.workers} --threads {FAST.threads} "
                        f"--tanh {FAST.tanh} --n-epochs {FAST_N_EPOCHS} (each flag, given, "
                        f"overrides it)")
    p.add_argument("--n-parallel", type=int, default=None,
                   help=f"envs stepped side by side (default {Compute.n_parallel})")
    p.add_argument("--bc-episodes", type=int, default=BCConfig.episodes,
                   help="AoI teacher episodes for the warm start (0 = none)")
    p.add_argument("--bc-stride", type=int, default=BCConfig.stride)
    p.add_argument("--bc-epochs", type=int, default=BCConfig.epochs)
    p.add_argument("--n-steps", type=int, default=PPOHyper.n_steps, help="per robot slot")
    p.add_argument("--batch-size", type=int, default=PPOHyper.batch_size)
    p.add_argument("--n-epochs", type=int, default=None,
                   help=f"PPO epochs per rollout (default {PPOHyper.n_epochs}; --fast: "
                        f"{FAST_N_EPOCHS})")
    p.add_argument("--lr", type=float, default=PPOHyper.learning_rate)
    p.add_argument("--ent-coef", type=float, default=PPOHyper.ent_coef)
    p.add_argument("--log-std-init", type=float, default=PPOHyper.log_std_init)
    p.add_argument("--eval-every", type=int, default=EvalConfig.every,
                   help="timesteps; 0 = only at 0")
    p.add_argument("--eval-seeds", type=int, default=EvalConfig.seeds,
                   help="evaluation episodes per learning-curve point")
    p.add_argument("--workers", type=int, default=None,
                   help=f"subprocesses that step the envs (0: in this process; default "
                        f"{Compute.workers})")
    p.add_argument("--threads", type=int, default=None,
                   help=f"torch CPU threads (default {Compute.threads})")
    p.add_argument("--tanh", choices=TANH_KERNELS, default=None,
                   help=f"the networks' tanh kernel (default {Compute.tanh}; numpy: faster, "
                        f"equal to 1 ulp)")
    add_quiet(p)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        epochs = args.n_epochs if args.n_epochs is not None else (
            FAST_N_EPOCHS if args.fast else PPOHyper.n_epochs)
        hyper = PPOHyper(n_steps=args.n_steps, batch_size=args.batch_size,
                         n_epochs=epochs, learning_rate=args.lr,
                         ent_coef=args.ent_coef, log_std_init=args.log_std_init)
        bc = BCConfig(episodes=args.bc_episodes, stride=args.bc_stride, epochs=args.bc_epochs)
        given = {k: v for k, v in (("n_parallel", args.n_parallel), ("workers", args.workers),
                                   ("threads", args.threads), ("tanh", args.tanh))
                 if v is not None}
        compute = replace(FAST if args.fast else Compute(), **given)
        train(args.method, args.timesteps, args.out, parse_set(args.sets), seed=args.seed,
              hyper=hyper, bc=bc, compute=compute,
              evaluation=EvalConfig(every=args.eval_every, seeds=args.eval_seeds),
              progress=not args.quiet,
              command=f"{parser.prog} " + shlex.join(
                  list(argv) if argv is not None else sys.argv[1:]))
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
