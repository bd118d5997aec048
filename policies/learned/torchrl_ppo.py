"""A small TorchRL MAPPO / IPPO trainer for iknap-env (CPU, minutes; an example, not a tuned
recipe). BenchMARL does not install beside torch 2.13 + torchrl 0.15 (see the README), so this
gives the same two algorithms with TorchRL's own parts:

* actor: one MLP shared by all robots (``MultiAgentMLP``, decentralised) mapping a robot's
  observation to two logits per slot; each slot is a ``MaskedCategorical`` over {0, 1}
  masked by the per-value ``action_mask`` [k, 2] (a masked slot can only be 0), and a robot's
  action is the product over its slots (``Independent``);
* critic: ``MultiAgentMLP`` over all robots' observations (MAPPO: ``centralised=True``) or
  each robot's own (IPPO);
* ``ClipPPOLoss`` + ``GAE`` on batches from ``env.rollout`` (auto-reset between episodes).

Run: ``python -m iknap_policies.learned.torchrl_ppo --algo mappo --frames 20000 --out runs/mappo``
(``--set KEY=VALUE`` for the env, as the benchmark). The output folder holds ``policy.pt``
(actor weights and the env config), ``progress.csv`` and ``config.json`` (frames done, whether
the run was interrupted). They are written every ``--checkpoint-every`` frames (each file
replaced atomically, so a crash leaves the previous checkpoint whole) and at the end. An
``--out`` that exists and is not empty is refused (exit status 2), like ``iknap-bench``'s;
Ctrl-C (SIGINT) lets the running batch finish (its rollout and update: seconds), writes the
checkpoint and exits with status 130; a second Ctrl-C stops at once, still writing the
checkpoint of the batches done. (The first is a flag checked between batches, not an
exception: a KeyboardInterrupt raised inside TorchRL's modules can come out as another
error.) Evaluate it with the benchmark:
``python -m iknap_bench.run --study robustness --preset quick --import
iknap_policies.learned.torchrl_ppo --policies torchrl_ppo:path=runs/mappo iknap none`` (this
module registers the ``torchrl_ppo`` selector when imported).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import signal
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

import iknap_policies
from iknap_env.config import parse_overrides
from iknap_policies.cli import add_quiet, add_set, add_version, prog

__all__ = ["train", "main", "TorchRLPPOSelector", "build_actor"]

POLICY_FILE = "policy.pt"


def _torch() -> Any:
    try:
        import torch
        import torchrl  # noqa: F401
    except ImportError as exc:
        from iknap_env.wrappers.torchrl import TORCHRL_EXTRA

        raise ImportError(f"the TorchRL trainer needs TorchRL: {TORCHRL_EXTRA}") from exc
    return torch


def build_actor(n: int, obs_dim: int, k: int, cells: int = 64) -> Any:
    """The stochastic actor: ``("robot", "observation")`` and ``("robot", "action_mask")`` ->
    ``("robot", "action")`` [n, k] in {0, 1} (masked slots always 0) and its log-probability."""
    torch = _torch()
    from tensordict.nn import TensorDictModule
    from torch import distributions as D
    from torchrl.modules import MaskedCategorical, MultiAgentMLP, ProbabilisticActor

    module: Any = torch.nn.Module  # torch is imported on call (an optional extra)

    class SlotLogits(module):
        def __init__(self) -> None:
            super().__init__()
            self.mlp = MultiAgentMLP(n_agent_inputs=obs_dim, n_agent_outputs=2 * k, n_agents=n,
                                     centralised=False, share_params=True, depth=2,
                                     num_cells=cells, activation_class=torch.nn.Tanh)

        def forward(self, obs: Any) -> Any:
            return self.mlp(obs).unflatten(-1, (k, 2))

    class Slots(D.Independent):
        """The k independent slot choices of one robot as one distribution."""

        @property
        def deterministic_sample(self) -> Any:  # the likelier allowed value per slot
            return self.base_dist.mode

    def slots(logits: Any, mask: Any) -> Any:
        return Slots(MaskedCategorical(logits=logits, mask=mask), 1)

    module = TensorDictModule(SlotLogits(), in_keys=[("robot", "observation")],
                              out_keys=[("robot", "logits")])
    return ProbabilisticActor(module, in_keys={"logits": ("robot", "logits"),
                                               "mask": ("robot", "action_mask")},
                              out_keys=[("robot", "action")], distribution_class=slots,
                              return_log_prob=True, log_prob_key=("robot", "action_log_prob"))


def check_out(out: str | Path) -> Path:
    """``out`` as a Path; ValueError if it exists and is not an empty folder (a run never
    overwrites another's checkpoint)."""
    path = Path(out)
    if path.exists() and (not path.is_dir() or any(path.iterdir())):
        raise ValueError(f"--out {str(path)!r} exists and is not empty; allowed: a new or empty "
                         f"folder (choose another --out, or remove that one)")
    return path


def _replace(path: Path, write: Any) -> None:
    """Write ``path`` through ``write(tmp_path)`` and an atomic rename."""
    tmp = path.with_name(path.name + ".tmp")
    write(tmp)
    os.replace(tmp, path)


def _save(out: Path, torch: Any, state: Mapping[str, Any], rows: Sequence[Mapping[str, Any]],
          record: Mapping[str, Any]) -> None:
    """The checkpoint files (module docstring), each replaced atomically."""
    out.mkdir(parents=True, exist_ok=True)
    _replace(out / POLICY_FILE, lambda p: torch.save(dict(state), p))
    keys = sorted({key for r in rows for key in r})

    def progress_csv(p: Path) -> None:
        with p.open("w", newline="") as f:
            w = csv.DictWriter(f, keys)
            w.writeheader()
            w.writerows(rows)

    _replace(out / "progress.csv", progress_csv)
    _replace(out / "config.json", lambda p: p.write_text(
        json.dumps(dict(record), indent=2, default=str) + "\n"))


def train(algo: str, frames: int, out: str | Path | None = None,
          config: Mapping[str, Any] | None = None, *, seed: int = 0,
          frames_per_batch: int = 400, epochs: int = 4, minibatch: int = 100,
          lr: float = 3e-4, progress: bool = True,
          checkpoint_every: int = 10_000) -> dict[str, Any]:
    """Train ``algo`` (``"mappo"`` or ``"ippo"``) for ``frames`` env steps; write
    ``policy.pt``, ``progress.csv`` and ``config.json`` to ``out`` (when given: a new or empty
    folder) every ``checkpoint_every`` frames and at the end. Ctrl-C (KeyboardInterrupt)
    ends the training early and keeps what it has (``"interrupted": True``). Returns
    ``{"actor", "progress", "config", "frames", "interrupted"}``. ValueError for a bad algo,
    sizes or ``out``."""
    if algo not in ("mappo", "ippo"):
        raise ValueError(f"algo = {algo!r} is not allowed; allowed: 'mappo' or 'ippo'")
    for name, v in (("frames", frames), ("frames_per_batch", frames_per_batch),
                    ("epochs", epochs), ("minibatch", minibatch),
                    ("checkpoint_every", checkpoint_every)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"{name} = {v!r} is not allowed; allowed: an integer >= 1")
    out_dir = check_out(out) if out is not None else None
    torch = _torch()
    from torchrl.modules import MultiAgentMLP
    from torchrl.objectives import ClipPPOLoss
    from torchrl.objectives.value import GAE

    from iknap_env.wrappers.torchrl import torchrl_env

    torch.manual_seed(seed)
    env = torchrl_env(dict(config or {}), seed=seed)
    base = env.unwrapped
    n, k = base.n, base.n_slots
    obs_dim = env.observation_spec["robot", "observation"].shape[-1]
    actor = build_actor(n, obs_dim, k)
    from tensordict.nn import TensorDictModule

    critic = TensorDictModule(
        MultiAgentMLP(n_agent_inputs=obs_dim, n_agent_outputs=1, n_agents=n,
                      centralised=algo == "mappo", share_params=True, depth=2, num_cells=64,
                      activation_class=torch.nn.Tanh),
        in_keys=[("robot", "observation")], out_keys=[("robot", "state_value")])
    loss = ClipPPOLoss(actor_network=actor, critic_network=critic, clip_epsilon=0.2,
                       entropy_coeff=0.01, normalize_advantage=False)
    loss.set_keys(reward=("robot", "reward"), action=("robot", "action"),
                  value=("robot", "state_value"), done=("robot", "done"),
                  terminated=("robot", "terminated"),
                  sample_log_prob=("robot", "action_log_prob"))
    gae = GAE(gamma=0.99, lmbda=0.95, value_network=critic, average_gae=True)
    gae.set_keys(reward=("robot", "reward"), value=("robot", "state_value"),
                 done=("robot", "done"), terminated=("robot", "terminated"))
    optim = torch.optim.Adam(loss.parameters(), lr)
    rows: list[dict[str, Any]] = []
    done_frames, t0 = 0, time.perf_counter()
    cfg = base.config.to_dict()
    next_checkpoint = checkpoint_every
    interrupted = False

    def checkpoint() -> None:
        if out_dir is None:
            return
        state = {"algo": algo, "actor": actor.state_dict(), "n_robots": n, "obs_dim": obs_dim,
                 "n_slots": k, "config": cfg}
        _save(out_dir, torch, state, rows, {"algo": algo, "frames": done_frames,
                                            "frames_wanted": frames, "seed": seed,
                                            "interrupted": interrupted, "env_config": cfg})

    carry = None  # the state after the previous batch: episodes run across batches
    asked = [False]  # a first Ctrl-C: stop after the running batch

    def ask_stop(signum: int, frame: Any) -> None:
        if asked[0]:
            raise KeyboardInterrupt
        asked[0] = True

    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, ask_stop) if main else None
    try:
        while done_frames < frames:
            if asked[0]:
                interrupted = True
                break
            with torch.no_grad():
                batch = env.rollout(min(frames_per_batch, frames - done_frames), actor,
                                    break_when_any_done=False, auto_reset=carry is None,
                                    tensordict=carry)
                carry = env.maybe_reset(env.step_mdp(batch[-1]))
                gae(batch)
            flat = batch.reshape(-1)
            for _ in range(epochs):
                for idx in torch.randperm(flat.batch_size[0]).split(minibatch):
                    parts = loss(flat[idx])
                    total = (parts["loss_objective"] + parts["loss_critic"]
                             + parts["loss_entropy"])
                    optim.zero_grad()
                    total.backward()
                    torch.nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
                    optim.step()
            done_frames += batch.batch_size[0]
            rows.append(_progress_row(batch, done_frames, time.perf_counter() - t0))
            if progress:
                print(f"[{algo}] {rows[-1]}", file=sys.stderr)
            if done_frames >= next_checkpoint and done_frames < frames:
                checkpoint()
                next_checkpoint = done_frames + checkpoint_every
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if main:
            signal.signal(signal.SIGINT, previous)
        env.close()
    interrupted = interrupted or (asked[0] and done_frames < frames)
    if interrupted and progress:
        print(f"[{algo}] interrupted after {done_frames} frames", file=sys.stderr)
    checkpoint()
    return {"actor": actor, "progress": rows, "config": cfg, "frames": done_frames,
            "interrupted": interrupted}


def _progress_row(batch: Any, done_frames: int, wall_s: float) -> dict[str, Any]:
    """One ``progress.csv`` row from a collected batch."""
    info = batch["next", "robot", "info"]
    ended = batch["next", "done"].squeeze(-1)
    row = {"frames": done_frames, "wall_s": round(wall_s, 2),
           "reward_per_step": float(batch["next", "robot", "reward"].mean()),
           "episodes_ended": int(ended.sum()),
           "sent_per_step": float(batch["robot", "action"].float().sum(-1).mean()),
           "masked_requests": float(info["comm_own_masked"].sum())}
    if ended.any():
        spans = info["episode_makespan"][ended][:, 0].numpy()
        finished = spans[np.isfinite(spans)]  # NaN: the episode timed out
        row["makespan"] = float(finished.mean()) if finished.size else float("nan")
        row["timeouts"] = int(spans.size - finished.size)
        row["collisions"] = float(info["episode_collisions"][ended][:, 0].mean())
    return row


class TorchRLPPOSelector:
    """A trained actor as a benchmark selector: ``iknap_policies.make("torchrl_ppo", path=DIR)``.
    Each robot acts on its own observation (greedy: the likelier value per slot, masked slots
    0); ``check_config`` rejects a study point with another number of robots or humans."""

    name = "torchrl_ppo"
    needs_observations = True  # the benchmark then runs the env and calls observe()

    def __init__(self, path: str | Path) -> None:
        torch = _torch()
        p = Path(path)
        file = p / POLICY_FILE if p.is_dir() else p
        if not file.is_file():
            raise ValueError(f"TorchRL policy {str(path)!r} not found (expected {POLICY_FILE} "
                             f"written by python -m iknap_policies.learned.torchrl_ppo, or its "
                             f"output folder)")
        data = torch.load(file, map_location="cpu", weights_only=False)
        self.path = str(file)
        self.n, self.k, self.obs_dim = data["n_robots"], data["n_slots"], data["obs_dim"]
        self.m = self.k // max(1, self.n - 1)
        self.actor = build_actor(self.n, self.obs_dim, self.k)
        self.actor.load_state_dict(data["actor"])
        self._obs: Any = None

    def check_config(self, config: Any) -> None:
        if (config.n_robots, config.n_humans) != (self.n, self.m):
            raise ValueError(f"TorchRL policy {self.path!r} was trained for n_robots={self.n}, "
                             f"n_humans={self.m}; this point has n_robots={config.n_robots}, "
                             f"n_humans={config.n_humans}")

    def reset(self, seed: int | None = None) -> None:
        self._obs = None

    def observe(self, observations: Mapping[str, Any], episode_start: bool = False) -> None:
        self._obs = observations

    def select(self, uplink: Any) -> np.ndarray:
        torch = _torch()
        from iknap_env.observations import receivers_of

        if self._obs is None:
            raise RuntimeError("observe() must be called before select()")
        agents = sorted(self._obs, key=lambda a: int(a.rsplit("_", 1)[1]))
        obs = np.stack([np.asarray(self._obs[a]["observation"]) for a in agents])
        mask = np.stack([np.asarray(self._obs[a]["action_mask"]) for a in agents]).astype(bool)
        with torch.no_grad():
            logits = self.actor.module[0](torch.as_tensor(obs, dtype=torch.float32))
        send = (logits[..., 1] > logits[..., 0]).numpy() & mask
        n, m = uplink.n, uplink.m
        out = np.zeros((n, n, m), dtype=bool)
        recv = receivers_of(n)
        for a in range(n):
            out[a, recv[a], :] = send[a].reshape(n - 1, m)
        return out


def _register() -> None:
    """Make ``iknap_policies.make("torchrl_ppo", path=...)`` available (for ``--import``)."""
    if "torchrl_ppo" not in iknap_policies.available():
        iknap_policies.register("torchrl_ppo", TorchRLPPOSelector)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=prog("iknap_policies.learned.torchrl_ppo"),
                                 description=__doc__.split("\n\n")[0])
    add_version(ap)
    ap.add_argument("--algo", choices=["mappo", "ippo"], default="mappo")
    ap.add_argument("--frames", type=int, default=20_000, help="env steps to train")
    ap.add_argument("--frames-per-batch", type=int, default=400)
    ap.add_argument("--seed", type=int, default=0)
    add_set(ap, "the training env, as in iknap_bench.run")
    ap.add_argument("--checkpoint-every", type=int, default=10_000,
                    help="frames between checkpoints (policy.pt, progress.csv, config.json)")
    ap.add_argument("--out", type=Path, required=True,
                    help="output folder: new or empty (an existing run is never overwritten)")
    add_quiet(ap)
    args = ap.parse_args(argv)
    try:
        config = parse_overrides(args.sets)
        check_out(args.out)
        result = train(args.algo, args.frames, args.out, config, seed=args.seed,
                       frames_per_batch=args.frames_per_batch, progress=not args.quiet,
                       checkpoint_every=args.checkpoint_every)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if result.get("interrupted"):
        print(f"[{args.algo}] interrupted: wrote {args.out / POLICY_FILE} after "
              f"{result['frames']} frames")
        return 130
    print(f"[{args.algo}] wrote {args.out / POLICY_FILE}")
    return 0


_register()

if __name__ == "__main__":
    sys.exit(main())
