"""Train a learned communication policy.

Usage::

    python -m iknap_policies.learned.train --method ppo --timesteps 200000 --out runs/ppo
    python -m iknap_policies.learned.train --method ppo_knapsack --timesteps 5000 \\
        --set n_robots=3 --set n_humans=2 --set max_time_s=15 --seed 1 --out runs/tiny

``--set key=value`` takes the env's flat or dotted config names (``n_robots``,
``comm.beta_dist``...; values are Python literals). Timesteps count agent transitions: one
``env.step`` of n robots is n timesteps (each robot is one VecEnv slot, :mod:`.vec_env`).

Writes into ``--out``:

* ``model.zip`` — the final SB3 checkpoint (load with ``iknap_policies.make(METHOD, path=OUT)``);
* ``checkpoints/model_<timesteps>.zip`` — every ``--checkpoint-every`` timesteps;
* ``progress.csv`` — one row per PPO rollout: ``timesteps, episodes, ep_rew_mean,
  makespan_mean, timeout_rate, collisions_mean, wall_s`` (means over the last
  ``--window`` finished episodes; ``makespan_mean`` over those that did not time out, empty
  if none), flushed row by row;
* ``learning_curve.png`` — episode reward and makespan against timesteps (matplotlib Agg);
* ``config.json`` — method, seed, timesteps, env config, PPO hyperparameters, versions.

Progress: SB3's progress bar when ``tqdm`` and ``rich`` are installed, else one log line per
rollout. Determinism: the same arguments give bit-identical parameters — ``PPO(seed=S)``
seeds SB3 (which, being SB3, also seeds torch's global generator), the training episodes use
seeds drawn from ``numpy.random.default_rng(S)`` in ``[0, 1_000_000)`` (evaluation seeds start
at 1,000,000), and torch runs on ``--threads`` (default 1) CPU threads.
"""

from __future__ import annotations

import argparse
import ast
import csv
import importlib.util
import json
import math
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import stable_baselines3
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback

from iknap_env import EnvConfig
from iknap_policies.learned.ppo import CHECKPOINT_FORMAT
from iknap_policies.learned.ppo_knapsack import KnapsackActions
from iknap_policies.learned.vec_env import AgentVecEnv, BinaryActions, flat_config

__all__ = ["METHODS", "PPOHyper", "main", "parse_set", "train"]

METHODS = ("ppo", "ppo_knapsack")
CSV_FIELDS = ("timesteps", "episodes", "ep_rew_mean", "makespan_mean", "timeout_rate",
              "collisions_mean", "wall_s")


@dataclass(frozen=True)
class PPOHyper:
    """PPO settings (SB3 names). ``n_steps`` is per VecEnv slot (robot): a rollout holds
    ``n_steps * n_parallel * n_robots`` timesteps."""

    n_steps: int = 256
    batch_size: int = 256
    n_epochs: int = 10
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    net_arch: tuple[int, ...] = field(default=(64, 64))


def parse_set(items: Sequence[str]) -> dict[str, Any]:
    """``["n_robots=3", "comm.beta_dist=0.1"]`` -> ``{"n_robots": 3, "comm.beta_dist": 0.1}``."""
    out: dict[str, Any] = {}
    for item in items:
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise ValueError(f"--set expects key=value, got {item!r}")
        try:
            out[key.strip()] = ast.literal_eval(value.strip())
        except (ValueError, SyntaxError):
            out[key.strip()] = value.strip()
    return out


def _mean(values: list[float]) -> float:
    finite = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.mean(finite)) if finite else math.nan


class _Recorder(BaseCallback):
    """Writes progress.csv, prints log lines and saves periodic checkpoints."""

    def __init__(self, out: Path, window: int, checkpoint_every: int, log: bool) -> None:
        super().__init__(verbose=0)
        self.out = out
        self.window = window
        self.checkpoint_every = checkpoint_every
        self.log = log
        self.episodes: list[dict[str, Any]] = []
        self.rows: list[dict[str, Any]] = []
        self._last_ckpt = 0
        self._t0 = time.perf_counter()
        self._file: Any = None
        self._writer: csv.DictWriter | None = None

    def _on_training_start(self) -> None:
        self._file = open(self.out / "progress.csv", "w", newline="")  # noqa: SIM115
        self._writer = csv.DictWriter(self._file, fieldnames=CSV_FIELDS)
        self._writer.writeheader()
        self._t0 = time.perf_counter()

    def _on_step(self) -> bool:
        for info in self.locals.get("infos", ()):
            ep = info.get("episode")
            if ep is not None:
                self.episodes.append(ep)
        return True

    def _on_rollout_end(self) -> None:
        last = self.episodes[-self.window:]
        row = {
            "timesteps": int(self.num_timesteps),
            "episodes": len(self.episodes),
            "ep_rew_mean": _mean([e["r"] for e in last]),
            "makespan_mean": _mean([e.get("makespan", math.nan) for e in last]),
            "timeout_rate": _mean([float(bool(e.get("timeout", False))) for e in last]),
            "collisions_mean": _mean([e.get("collisions", math.nan) for e in last]),
            "wall_s": round(time.perf_counter() - self._t0, 3),
        }
        self.rows.append(row)
        assert self._writer is not None and self._file is not None
        self._writer.writerow({k: ("" if isinstance(v, float) and math.isnan(v) else v)
                               for k, v in row.items()})
        self._file.flush()
        if self.log:
            print(f"[train] t={row['timesteps']:>9d} episodes={row['episodes']:>5d} "
                  f"reward={row['ep_rew_mean']:9.3f} makespan={row['makespan_mean']:7.2f} "
                  f"timeouts={row['timeout_rate']:.2f} collisions={row['collisions_mean']:.2f} "
                  f"wall={row['wall_s']:.0f}s", flush=True)
        if self.checkpoint_every > 0 and \
                self.num_timesteps - self._last_ckpt >= self.checkpoint_every:
            self._last_ckpt = self.num_timesteps
            ckpt = self.out / "checkpoints"
            ckpt.mkdir(exist_ok=True)
            self.model.save(ckpt / f"model_{self.num_timesteps}.zip")

    def _on_training_end(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


def _plot(rows: list[dict[str, Any]], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = [r["timesteps"] for r in rows]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    ax1.plot(t, [r["ep_rew_mean"] for r in rows], marker=".")
    ax1.set_ylabel("episode reward (mean)")
    ax1.set_title(title)
    ax2.plot(t, [r["makespan_mean"] for r in rows], marker=".", color="tab:orange")
    ax2.set_ylabel("makespan [s] (mean, no timeouts)")
    ax2.set_xlabel("timesteps (agent transitions)")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _progress_bar_available() -> bool:
    return all(importlib.util.find_spec(p) is not None for p in ("tqdm", "rich"))


def train(
    method: str,
    timesteps: int,
    out: str | Path,
    config: EnvConfig | Mapping[str, Any] | None = None,
    *,
    seed: int = 0,
    hyper: PPOHyper | None = None,
    n_parallel: int = 1,
    checkpoint_every: int = 0,
    window: int = 10,
    threads: int | None = 1,
    progress: bool = True,
) -> PPO:
    """Train ``method`` for ``timesteps`` agent transitions; write the files of the module
    docstring into ``out``; return the model. ``checkpoint_every = 0`` saves only model.zip.
    ``threads`` sets torch's CPU threads (None: leave it). ValueError for bad arguments."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {list(METHODS)}, got {method!r}")
    if isinstance(timesteps, bool) or not isinstance(timesteps, int) or timesteps < 1:
        raise ValueError(f"timesteps must be an integer >= 1, got {timesteps!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    hyper = hyper or PPOHyper()
    cfg = flat_config(config if isinstance(config, EnvConfig) else dict(config or {}))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if threads is not None:
        torch.set_num_threads(threads)
    adapter = BinaryActions if method == "ppo" else KnapsackActions
    venv = AgentVecEnv(cfg, n_parallel=n_parallel, adapter=adapter, seed=seed)
    rollout = hyper.n_steps * venv.num_envs
    if rollout % hyper.batch_size:
        raise ValueError(f"batch_size={hyper.batch_size} must divide the rollout size n_steps * "
                         f"n_parallel * n_robots = {rollout}")
    use_bar = progress and _progress_bar_available()
    recorder = _Recorder(out, window, checkpoint_every, log=progress and not use_bar)
    t0 = time.perf_counter()
    try:
        model = PPO(
            "MlpPolicy", venv, seed=seed, device="cpu", verbose=0,
            n_steps=hyper.n_steps, batch_size=hyper.batch_size, n_epochs=hyper.n_epochs,
            learning_rate=hyper.learning_rate, gamma=hyper.gamma, gae_lambda=hyper.gae_lambda,
            clip_range=hyper.clip_range, ent_coef=hyper.ent_coef,
            policy_kwargs={"net_arch": list(hyper.net_arch)},
        )
        model.iknap_meta = {  # saved with every checkpoint (SB3 saves instance attributes)
            "format": CHECKPOINT_FORMAT, "method": method, "n_robots": cfg.n_robots,
            "n_humans": cfg.n_humans, "config": cfg.to_dict(), "seed": seed,
        }
        model.learn(total_timesteps=timesteps, callback=recorder, progress_bar=use_bar)
        model.save(out / "model.zip")
    finally:
        venv.close()
    wall = time.perf_counter() - t0
    record = {
        "method": method, "seed": seed, "timesteps": timesteps,
        "timesteps_done": int(model.num_timesteps), "wall_s": round(wall, 2),
        "episodes": len(recorder.episodes), "n_parallel": n_parallel,
        "ppo": asdict(hyper), "env_config": cfg.to_dict(),
        "versions": {"stable_baselines3": stable_baselines3.__version__,
                     "torch": torch.__version__, "numpy": np.__version__},
    }
    (out / "config.json").write_text(json.dumps(record, indent=2, default=str) + "\n")
    if recorder.rows:
        _plot(recorder.rows, out / "learning_curve.png", f"{method} (seed {seed})")
    return model


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m iknap_policies.learned.train",
                                description="Train a learned communication policy (SB3 PPO).")
    p.add_argument("--method", required=True, choices=METHODS)
    p.add_argument("--timesteps", required=True, type=int,
                   help="agent transitions (n per env step)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="env config override (repeatable), e.g. --set n_robots=3")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--n-parallel", type=int, default=1, help="envs stepped side by side")
    p.add_argument("--n-steps", type=int, default=PPOHyper.n_steps, help="per robot slot")
    p.add_argument("--batch-size", type=int, default=PPOHyper.batch_size)
    p.add_argument("--n-epochs", type=int, default=PPOHyper.n_epochs)
    p.add_argument("--lr", type=float, default=PPOHyper.learning_rate)
    p.add_argument("--ent-coef", type=float, default=PPOHyper.ent_coef)
    p.add_argument("--checkpoint-every", type=int, default=50_000, help="timesteps; 0 = off")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        hyper = PPOHyper(n_steps=args.n_steps, batch_size=args.batch_size,
                         n_epochs=args.n_epochs, learning_rate=args.lr, ent_coef=args.ent_coef)
        train(args.method, args.timesteps, args.out, parse_set(args.set), seed=args.seed,
              hyper=hyper, n_parallel=args.n_parallel, checkpoint_every=args.checkpoint_every,
              threads=args.threads, progress=not args.quiet)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"[train] wrote {Path(args.out) / 'model.zip'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
