"""Training throughput of the SB3 PPO trainer: agent-steps per second, paired arms in one run.

``python -m iknap_policies.learned.bench_train`` trains ``ppo_knapsack`` (no teacher phase, no
evaluation) for ``--timesteps`` agent transitions per arm and round, the arms interleaved
round by round (A B A B ...) so that a shared machine's load falls on all of them alike, and
prints for each arm the median rate over the rounds and its ratio to the first arm. An
agent-step is one robot's transition: one env step of n robots is n. It also times the env
side alone (the VecEnv stepped with random scores, no network): what the PPO update and the
policy's forward passes cost is the rest.

Arms are ``NAME=N_PARALLEL/WORKERS/THREADS[/TANH[/EPOCHS]]`` (``--arm``, repeatable; TANH
``torch`` or ``numpy``, default torch; EPOCHS PPO's ``n_epochs``, default the trainer's). The
default set: the trainer's defaults; ``iknap-train --fast`` (:data:`~iknap_policies.learned.
train.FAST`: four envs in this process, one torch thread, numpy's tanh, two PPO epochs); and
``--fast`` with one thing changed each -- the envs in two worker processes, four epochs,
torch's tanh, two torch threads -- so that each part's share is measured. Nothing is
written; numba compiles in a first, uncounted run.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from iknap_env import EnvConfig
from iknap_env.config import parse_overrides
from iknap_policies.cli import add_set, add_version, prog
from iknap_policies.learned.train import (
    FAST,
    FAST_N_EPOCHS,
    TANH_KERNELS,
    BCConfig,
    Compute,
    EvalConfig,
    PPOHyper,
    train,
)
from iknap_policies.learned.vec_env import make_vec_env

__all__ = ["DEFAULT_ARMS", "Arm", "parse_arm", "measure", "env_side_rate", "main"]


class Arm(NamedTuple):
    """One measured configuration: :class:`~iknap_policies.learned.train.Compute`'s fields and
    PPO's ``n_epochs``."""

    n_parallel: int
    workers: int
    threads: int
    tanh: str = "torch"
    n_epochs: int = PPOHyper.n_epochs

    def label(self) -> str:
        return "/".join(map(str, self))


_FAST = Arm(FAST.n_parallel, FAST.workers, FAST.threads or 1, FAST.tanh, FAST_N_EPOCHS)
DEFAULT_ARMS: dict[str, Arm] = {
    "default": Arm(Compute.n_parallel, Compute.workers, Compute.threads or 1, Compute.tanh),
    "fast": _FAST,
    "fast_workers2": _FAST._replace(workers=2),
    "fast_epochs4": _FAST._replace(n_epochs=PPOHyper.n_epochs),
    "fast_torch_tanh": _FAST._replace(tanh="torch"),
    "fast_threads2": _FAST._replace(threads=2),
}


def parse_arm(text: str) -> tuple[str, Arm]:
    """``NAME=N_PARALLEL/WORKERS/THREADS[/TANH[/EPOCHS]]`` -> (name, Arm)."""
    name, sep, spec = text.partition("=")
    parts = spec.split("/")
    ints = parts[:3] + parts[4:]
    if (not sep or not name or not 3 <= len(parts) <= 5 or not all(p.isdigit() for p in ints)
            or (len(parts) > 3 and parts[3] not in TANH_KERNELS)):
        raise ValueError(f"--arm {text!r} is not allowed; allowed: NAME=N_PARALLEL/WORKERS/"
                         f"THREADS[/TANH[/EPOCHS]] with integers and TANH one of "
                         f"{list(TANH_KERNELS)} (e.g. sub=4/2/1 or fast=4/2/1/numpy/4)")
    arm = Arm(int(parts[0]), int(parts[1]), int(parts[2]),
              parts[3] if len(parts) > 3 else "torch",
              int(parts[4]) if len(parts) > 4 else PPOHyper.n_epochs)
    if (arm.n_parallel < 1 or arm.threads < 1 or arm.n_epochs < 1
            or (arm.workers and arm.n_parallel % arm.workers)):
        raise ValueError(f"--arm {text!r} is not allowed; allowed: n_parallel >= 1, threads >= "
                         f"1, epochs >= 1, n_parallel a multiple of workers")
    return name, arm


def measure(config: EnvConfig, arm: Arm, timesteps: int, seed: int, root: Path) -> float:
    """PPO agent-steps/s of one training run of ``timesteps`` (train()'s own figure: wall time
    of PPO, the workers' start-up and evaluation excluded)."""
    # the trainer's PPO settings; the minibatch shrinks only where 512 does not divide the
    # rollout (small worlds)
    batch = math.gcd(PPOHyper.batch_size, PPOHyper.n_steps * arm.n_parallel * config.n_robots)
    rec = train("ppo_knapsack", timesteps, root / f"run{time.perf_counter_ns()}", config,
                seed=seed, hyper=PPOHyper(batch_size=batch, n_epochs=arm.n_epochs),
                bc=BCConfig(episodes=0),
                compute=Compute(n_parallel=arm.n_parallel, workers=arm.workers,
                                threads=arm.threads, tanh=arm.tanh),
                evaluation=EvalConfig(every=0, seeds=0), progress=False)
    return float(rec["ppo_agent_steps_per_s"])


def env_side_rate(config: EnvConfig, n_parallel: int, workers: int, steps: int,
                  seed: int) -> float:
    """Agent-steps/s of the VecEnv alone (random scores), for ``steps`` VecEnv steps."""
    venv = make_vec_env(config, method="ppo_knapsack", n_parallel=n_parallel, workers=workers,
                        seed=seed)
    try:
        venv.reset()
        rng = np.random.default_rng(seed)
        acts = rng.normal(size=(steps, venv.num_envs, venv.K)).astype(np.float32)
        venv.step(acts[0])  # not counted: the first step of a fresh process
        t = time.perf_counter()
        for a in acts[1:]:
            venv.step(a)
        return (steps - 1) * venv.num_envs / (time.perf_counter() - t)
    finally:
        venv.close()


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=prog("iknap_policies.learned.bench_train"),
                                 description=__doc__.split("\n\n")[0])
    add_version(ap)
    ap.add_argument("--timesteps", type=int, default=24_576,
                    help="agent transitions per arm and round (a multiple of the rollout)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--arm", action="append", default=None,
                    help="NAME=N_PARALLEL/WORKERS/THREADS[/TANH[/EPOCHS]] (repeatable; the "
                         "first is the reference); default: " + ", ".join(
                             f"{k}={v.label()}" for k, v in DEFAULT_ARMS.items()))
    ap.add_argument("--env-steps", type=int, default=200,
                    help="VecEnv steps of the env-side timing (0: skip it)")
    ap.add_argument("--seed", type=int, default=0)
    add_set(ap, "the training env (default: the installed scenario)")
    args = ap.parse_args(argv)
    try:
        arms = dict(parse_arm(a) for a in args.arm) if args.arm else dict(DEFAULT_ARMS)
        for key, v, lo in (("timesteps", args.timesteps, 1), ("rounds", args.rounds, 1),
                           ("env-steps", args.env_steps, 0)):
            if v < lo:
                raise ValueError(f"--{key} = {v} is not allowed; allowed: an integer >= {lo}")
        config = EnvConfig.from_dict(parse_overrides(args.sets))
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    n = config.n_robots
    print(f"# PPO training throughput, ppo_knapsack, {n} robots + {config.n_humans} workers, "
          f"{args.timesteps} agent-steps per arm and round, {args.rounds} rounds")
    rates: dict[str, list[float]] = {name: [] for name in arms}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        try:
            for arm in arms.values():  # compile and start-up, not counted
                measure(config, arm, arm.n_parallel * n * PPOHyper.n_steps, args.seed, root)
            for r in range(args.rounds):
                order = list(arms) if r % 2 == 0 else list(arms)[::-1]
                for name in order:
                    rates[name].append(measure(config, arms[name], args.timesteps, args.seed,
                                               root))
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    ref = statistics.median(rates[next(iter(arms))])
    print(f"{'arm':16s} {'n_par/work/thr/tanh/ep':>22s} {'agent-steps/s':>14s} {'ratio':>6s}  "
          f"rounds")
    for name, arm in arms.items():
        med = statistics.median(rates[name])
        print(f"{name:16s} {arm.label():>22s} {med:14.0f} {med / ref:6.2f}  "
              + " ".join(f"{x:.0f}" for x in rates[name]))
    if args.env_steps:
        print("# env side alone (VecEnv steps with random scores, no network)")
        done: set[tuple[int, int]] = set()
        for name, arm in arms.items():
            split = (arm.n_parallel, arm.workers)
            if split in done:
                continue
            done.add(split)
            env_rate = env_side_rate(config, *split, args.env_steps, args.seed)
            print(f"{name:16s} {f'{split[0]}/{split[1]}':>22s} {env_rate:14.0f} agent-steps/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
