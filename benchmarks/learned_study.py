"""Does reinforcement learning get past its teacher? Each training run against its own warm
start, and MAPPO from scratch against the hand-made selectors, on evaluation seeds, paired.

    python -m iknap_bench.learned_study --out docs/learned/reward_modes --seeds 40 \\
        --torchrl-seeds 200 --workers 1

Reads the training folders under ``OUT/runs`` (``--runs``):

* an SB3 run of ``python -m iknap_policies.learned.train`` (``weights.npz`` + ``warm_start/``
  + ``eval.csv`` + ``config.json``): its arm is ``METHOD reward.mode`` (the run's
  ``env_config``) and timesteps; its final checkpoint and its own warm start are both evaluated;
* a run of ``python -m iknap_policies.learned.torchrl_ppo`` (``policy.pt`` + ``progress.csv``
  + ``config.json``): its arm is ``ALGO reward.mode`` and frames; its actor is evaluated greedily.

Every run is evaluated at its own training config (the reward section aside: it changes no
episode metric), on evaluation seeds ``EVAL_SEED_BASE + i`` (``i < --seeds``; ``i <
--torchrl-seeds`` at the TorchRL runs' config), together with ``--baselines`` on the same
seeds. Checkpoints whose weights are byte-equal (a warm start does not depend on the reward
mode; its ``meta.json``'s ``training`` record is provenance) run once. Episodes go to
``OUT/episodes.jsonl`` (fsync'd, resumable: a rerun skips the logged ones and only writes the
report).

The report (``OUT/report.md``): per arm and training seed the paired difference *warm start −
final* (positive: fine-tuning made the policy faster / collide less) over the evaluation
seeds; per arm the mean over training seeds with two intervals: over the evaluation seeds of
the training-seed mean (the seeds' scenarios paired), and over the training seeds; "apart"
when the first excludes 0. The same for each TorchRL run against the baselines (*baseline −
run*). Learning curves (``OUT/curves.png``): the SB3 runs' ``eval.csv`` (the deterministic
policy on the curve seeds, ≥ EVAL_SEED_BASE + 900 000) and the TorchRL runs' ``progress.csv``
(the training episodes' return per step), mean ± 95% interval over training seeds.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import math
import shlex
import sys
import time
from collections.abc import Mapping, Sequence
from collections.abc import Set as AbstractSet
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from iknap_bench.report import Stats, describe, format_ci
from iknap_bench.runner import Experiment, Job, JsonlLog, Pool, by_arm, pending, run_jobs
from iknap_env.config import EVAL_SEED_BASE, EnvConfig
from iknap_env.metrics import label

__all__ = ["Run", "find_runs", "point_config", "main"]

METRICS = ("makespan", "mean_travel_time", "collisions", "hard_stops", "messages_delivered",
           "messages_dropped")
#: the paired metrics; the first is the primary one (the scenario panel's)
PAIRED = ("mean_travel_time", "makespan", "collisions")
DEFAULT_BASELINES = ("aoi", "random_pairwise", "none")
TORCHRL_IMPORT = "iknap_policies.learned.torchrl_ppo"


@dataclass
class Run:
    """One training folder: what to evaluate (``policies``: role -> policy string) and how."""

    folder: Path
    kind: str  # "sb3" or "torchrl"
    method: str
    mode: str
    seed: int
    point: str  # the evaluation config's name ("" = the default config)
    config: dict[str, Any]
    record: dict[str, Any]
    policies: dict[str, str] = field(default_factory=dict)
    budget: int = 0  # the timesteps (SB3) or frames (TorchRL) asked for

    @property
    def arm(self) -> str:
        """``METHOD MODE BUDGET``, e.g. ``ppo_knapsack credit 240k``."""
        b = self.budget
        size = f"{b / 1e6:g}M" if b >= 1_000_000 else f"{b / 1e3:g}k" if b >= 1000 else str(b)
        return f"{self.method} {self.mode} {size}"


def point_config(env_config: Mapping[str, Any]) -> tuple[str, dict[str, Any]]:
    """A saved ``env_config`` -> (name, dotted overrides of the default config), the reward
    section left out. The name lists the overrides (``""`` for the default config)."""
    flat = EnvConfig.from_saved(dict(env_config)).flat_dict()
    default = EnvConfig().flat_dict()
    diff = {k: v for k, v in flat.items()
            if not k.startswith("reward.") and v != default.get(k)}
    short = sorted((k.split(".")[-1], v) for k, v in diff.items())
    return " ".join(f"{k}={v}" for k, v in short), diff


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _checkpoint_digest(folder: Path) -> str:
    """What decides a checkpoint's selections: its weights and its ``meta.json`` less the
    ``training`` record (provenance: seeds, losses, timings)."""
    meta = json.loads((folder / "meta.json").read_text())
    meta.pop("training", None)
    return _digest(folder / "weights.npz") + json.dumps(meta, sort_keys=True)


def find_runs(runs: Path) -> list[Run]:
    """The finished training folders under ``runs``, by name (a folder without
    ``config.json`` is skipped, and so is a TorchRL run interrupted or still running: its
    periodic checkpoint has fewer frames than asked for)."""
    out = []
    for folder in sorted(p for p in runs.glob("*") if (p / "config.json").is_file()):
        record = json.loads((folder / "config.json").read_text())
        env_config = record.get("env_config")
        if not isinstance(env_config, dict):
            continue
        mode = str(env_config.get("reward", {}).get("mode", "team"))
        point, config = point_config(env_config)
        if (folder / "weights.npz").is_file() and (folder / "warm_start").is_dir():
            run = Run(folder, "sb3", str(record["method"]), mode, int(record["seed"]), point,
                      config, record, {"final": f"{record['method']}:{folder}",
                                       "warm start": f"{record['method']}:{folder}/warm_start"},
                      int(record.get("timesteps", 0)))
        elif ((folder / "policy.pt").is_file() and not record.get("interrupted", False)
              and record.get("frames", 0) >= record.get("frames_wanted", 0)):
            run = Run(folder, "torchrl", str(record["algo"]), mode, int(record["seed"]), point,
                      config, record, {"final": f"torchrl_ppo:path={folder}"},
                      int(record.get("frames_wanted", record.get("frames", 0))))
        else:
            continue
        out.append(run)
    return out


def _key(job: Job) -> str:
    return f"{job.policy}|{job.seed}|{job.point}"


def _labels(job: Job) -> dict[str, Any]:
    return {"policy": job.policy, "seed": job.seed, "point": job.point}


def _evaluate(policies: Sequence[str], point: str, config: Mapping[str, Any],
              seeds: Sequence[int], log_path: Path, workers: int
              ) -> dict[str, list[dict[str, Any]]]:
    jobs = Experiment(arms={p: (p, {}) for p in policies}, seeds=seeds,
                      points={point: dict(config)}, record=METRICS, key=_key,
                      labels=_labels).jobs()
    with JsonlLog(log_path) as log:
        run_jobs(pending(jobs, log), log,
                 Pool(workers=workers, imports=(TORCHRL_IMPORT,) if any(
                     p.startswith("torchrl_ppo") for p in policies) else ()))
    return by_arm(log, jobs)


def _canonical(runs: Sequence[Run], logged: AbstractSet[str] = frozenset()) -> dict[str, str]:
    """policy string -> the policy string that runs for it: of those with the same weights,
    the first already in the episode log (``logged``), else the first (so a run added later
    does not make logged episodes run again under its name)."""
    groups: dict[str, list[str]] = {}
    for run in runs:
        for role, policy in run.policies.items():
            if run.kind == "sb3":
                folder = run.folder / "warm_start" if role == "warm start" else run.folder
                digest = _checkpoint_digest(folder)
            else:
                digest = _digest(run.folder / "policy.pt")
            groups.setdefault(digest, []).append(policy)
    out: dict[str, str] = {}
    for same in groups.values():
        pick = next((p for p in same if p in logged), same[0])
        out.update(dict.fromkeys(same, pick))
    return out


def _logged_policies(path: Path) -> set[str]:
    if not path.is_file():
        return set()
    return {json.loads(line)["row"].get("policy", "") for line in
            path.read_text(encoding="utf-8").splitlines() if line.strip()}


def _diffs(a: Sequence[Mapping[str, Any]], b: Sequence[Mapping[str, Any]], key: str
           ) -> np.ndarray:
    """Per evaluation seed ``a - b`` (rows in the same seed order)."""
    return np.array([float(x[key]) - float(y[key]) for x, y in zip(a, b, strict=True)])


def _cell(s: Stats, digits: int = 2) -> str:
    apart = math.isfinite(s.ci95) and abs(s.mean) > s.ci95
    return format_ci(s.mean, s.ci95, digits) + (" (apart)" if apart else "")


def _pooled(per_run: Sequence[np.ndarray]) -> tuple[Stats, Stats]:
    """(over evaluation seeds of the training-seed mean, over training seeds of each run's
    mean); a seed where any run's value is not finite drops out of the first."""
    stack = np.array(per_run)
    over_eval = describe(stack.mean(axis=0).tolist())
    over_train = describe([float(np.nanmean(d)) for d in per_run])
    return over_eval, over_train


def _paired_lines(groups: Mapping[str, Sequence[tuple[int, Mapping[str, np.ndarray]]]],
                  head: str) -> list[str]:
    """One row per (arm, training seed) and one pooled row per arm; ``groups``: arm ->
    [(training seed, {metric: per-eval-seed differences})]."""
    lines = [f"| {head} | training seed | " + " | ".join(label(k) for k in PAIRED) + " |",
             "|---|---|" + "---|" * len(PAIRED)]
    for arm, items in groups.items():
        for seed, d in items:
            lines.append(f"| {arm} | {seed} | "
                         + " | ".join(_cell(describe(d[k].tolist())) for k in PAIRED) + " |")
        if len(items) > 1:
            cells = []
            for k in PAIRED:
                over_eval, over_train = _pooled([d[k] for _s, d in items])
                cells.append(f"{_cell(over_eval)}; over training seeds "
                             f"{format_ci(over_train.mean, over_train.ci95, 2)}")
            lines.append(f"| **{arm}** | mean of {len(items)} | " + " | ".join(cells) + " |")
    return lines


# ------------------------------------------------------------------------------ curves
def _csv_curve(path: Path, x: str, y: str) -> tuple[np.ndarray, np.ndarray] | None:
    """Columns ``x`` and ``y`` of a run's CSV log as float arrays; None without rows."""
    if not path.is_file():
        return None
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return None
    return (np.array([int(r[x]) for r in rows], dtype=float),
            np.array([float(r[y]) for r in rows]))


def _sb3_curve(run: Run) -> tuple[np.ndarray, np.ndarray] | None:
    return _csv_curve(run.folder / "eval.csv", "timesteps", "mean_travel_time")


def _torchrl_curve(run: Run) -> tuple[np.ndarray, np.ndarray] | None:
    return _csv_curve(run.folder / "progress.csv", "frames", "reward_per_step")


def curves(runs: Sequence[Run]) -> dict[str, dict[str, Any]]:
    """arm -> {"kind", "x" [T], "ys" [runs, T], "seeds"}: the runs' curves cut to the points
    every run of the arm reached (TorchRL: a moving mean over 5 batches first)."""
    out: dict[str, dict[str, Any]] = {}
    for run in runs:
        got = _sb3_curve(run) if run.kind == "sb3" else _torchrl_curve(run)
        if got is None:
            continue
        x, y = got
        if run.kind == "torchrl" and len(y) >= 5:
            y = np.convolve(y, np.ones(5) / 5, mode="valid")
            x = x[4:]
        entry = out.setdefault(run.arm, {"kind": run.kind, "x": x, "ys": [], "seeds": []})
        entry["ys"].append(y)
        entry["seeds"].append(run.seed)
        if len(x) < len(entry["x"]):
            entry["x"] = x
    for entry in out.values():
        T = len(entry["x"])
        entry["ys"] = np.array([y[:T] for y in entry["ys"]])
    return out


def _band(ys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    mean = ys.mean(axis=0)
    half = np.array([describe(ys[:, j].tolist()).ci95 for j in range(ys.shape[1])])
    return mean, np.nan_to_num(half)


def _plot(found: Mapping[str, Mapping[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kinds = [k for k in ("sb3", "torchrl") if any(e["kind"] == k for e in found.values())]
    fig, axes = plt.subplots(1, len(kinds), figsize=(5.5 * len(kinds), 4), squeeze=False)
    for ax, kind in zip(axes[0], kinds, strict=True):
        for arm, e in found.items():
            if e["kind"] != kind:
                continue
            mean, half = _band(e["ys"])
            scale = 1e3 if kind == "sb3" else 1.0
            line, = ax.plot(e["x"] / scale, mean, marker="." if kind == "sb3" else None,
                            lw=2, label=f"{arm} ({len(e['ys'])} training seeds)")
            ax.fill_between(e["x"] / scale, mean - half, mean + half, alpha=0.2,
                            color=line.get_color())
        if kind == "sb3":
            ax.set_xlabel("PPO timesteps (thousands of agent transitions)")
            ax.set_ylabel("mean travel time (s) on the curve seeds (lower is better)")
            ax.set_title("fine-tuning from the AoI warm start", fontsize=10)
        else:
            ax.set_xlabel("frames (env steps)")
            ax.set_ylabel("training reward per robot-step (mean of 5 batches)")
            ax.set_title("TorchRL MAPPO from scratch", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Learning curves (band: 95% interval over training seeds)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _curve_lines(found: Mapping[str, Mapping[str, Any]]) -> list[str]:
    lines = ["| arm | training seeds | curve | up to | first | last | last − first |",
             "|---|---|---|---|---|---|---|"]
    for arm, e in found.items():
        ys = e["ys"]
        what = ("mean travel time (s), curve seeds" if e["kind"] == "sb3"
                else "training reward per robot-step")
        first, last = ys[:, 0].tolist(), ys[:, -1].tolist()
        cells = [format_ci(s.mean, s.ci95, 3 if e["kind"] == "torchrl" else 2) for s in (
            describe(first), describe(last), describe([b - a for a, b in zip(first, last,
                                                                             strict=True)]))]
        unit = "timesteps" if e["kind"] == "sb3" else "frames"
        lines.append(f"| {arm} | {', '.join(map(str, e['seeds']))} | {what} | "
                     f"{int(e['x'][-1]):,} {unit} | " + " | ".join(cells) + " |")
    return lines


# ------------------------------------------------------------------------------ main
def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m iknap_bench.learned_study",
                                 description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("docs/learned/reward_modes"))
    ap.add_argument("--runs", type=Path, default=None,
                    help="folder of training runs (default OUT/runs)")
    ap.add_argument("--seeds", type=int, default=40,
                    help="evaluation seeds of the SB3 runs (default 40)")
    ap.add_argument("--torchrl-seeds", type=int, default=None,
                    help="evaluation seeds of the TorchRL runs (default: --seeds)")
    ap.add_argument("--baselines", nargs="+", default=list(DEFAULT_BASELINES))
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args(argv)
    if args.workers < 1:
        ap.error(f"--workers {args.workers} is invalid; allowed: an integer >= 1")
    torchrl_seeds = args.seeds if args.torchrl_seeds is None else args.torchrl_seeds
    if args.seeds < 2 or torchrl_seeds < 2:
        ap.error(f"--seeds and --torchrl-seeds must be >= 2, got {args.seeds}, "
                 f"{torchrl_seeds}")
    runs_dir = args.runs or args.out / "runs"
    if not runs_dir.is_dir():
        ap.error(f"--runs {str(runs_dir)!r} is not a folder")
    runs = find_runs(runs_dir)
    if not runs:
        ap.error(f"no finished training run under {str(runs_dir)!r}")
    from iknap_bench.episode import make_selector

    if any(r.kind == "torchrl" for r in runs):
        __import__(TORCHRL_IMPORT)
    for b in args.baselines:
        try:
            make_selector(b)
        except ValueError as exc:
            ap.error(f"baseline {b!r}: {exc}")
    canonical = _canonical(runs, _logged_policies(args.out / "episodes.jsonl"))
    t0 = time.perf_counter()
    cmd = "python -m iknap_bench.learned_study " + shlex.join(
        list(argv) if argv is not None else sys.argv[1:])
    md = ["# Learning past the teacher", "",
          f"Command: `{cmd}`. Every policy at a config on the same evaluation seeds "
          f"(from {EVAL_SEED_BASE}); mean ± 95% t-interval; “apart” when the interval "
          "excludes 0. Nothing was selected on these seeds: every finished run is here.", ""]
    points: dict[str, list[Run]] = {}
    for run in runs:
        points.setdefault(run.point, []).append(run)
    for point, prun in points.items():
        n_seeds = torchrl_seeds if all(r.kind == "torchrl" for r in prun) else args.seeds
        seeds = [EVAL_SEED_BASE + i for i in range(n_seeds)]
        policies = list(dict.fromkeys(
            [canonical[p] for r in prun for p in r.policies.values()] + args.baselines))
        rows = _evaluate(policies, point, prun[0].config, seeds, args.out / "episodes.jsonl",
                         args.workers)
        md += [f"## Config: {point or 'default (world v1)'}", "",
               f"Evaluation seeds {seeds[0]} … {seeds[-1]} ({len(seeds)}).", "",
               "| policy | runs | " + " | ".join(label(k) for k in METRICS) + " | timeouts |",
               "|---|---|" + "---|" * (len(METRICS) + 1)]
        names: dict[str, list[str]] = {}
        for r in prun:
            for role, p in r.policies.items():
                names.setdefault(canonical[p], []).append(f"{r.folder.name} ({role})")
        for p in policies:
            cells = [format_ci(describe(float(x[k]) for x in rows[p]).mean,
                               describe(float(x[k]) for x in rows[p]).ci95,
                               0 if k.startswith("messages") else 2) for k in METRICS]
            md.append(f"| {p} | {', '.join(names.get(p, ['baseline']))} | "
                      + " | ".join(cells)
                      + f" | {sum(bool(x['timeout']) for x in rows[p])} |")
        sb3: dict[str, list[tuple[int, dict[str, np.ndarray]]]] = {}
        vs: dict[str, dict[str, list[tuple[int, dict[str, np.ndarray]]]]] = {}
        for r in prun:
            final = rows[canonical[r.policies["final"]]]
            if r.kind == "sb3":
                warm = rows[canonical[r.policies["warm start"]]]
                sb3.setdefault(r.arm, []).append(
                    (r.seed, {k: _diffs(warm, final, k) for k in PAIRED}))
            for b in args.baselines:
                vs.setdefault(b, {}).setdefault(r.arm, []).append(
                    (r.seed, {k: _diffs(rows[b], final, k) for k in PAIRED}))
        if sb3:
            md += ["", "### Fine-tuning against its own warm start", "",
                   "*warm start − final*, paired by evaluation seed (positive: fine-tuning "
                   "made the policy faster / collide less). Pooled row: the training-seed "
                   "mean, interval over the evaluation seeds; then the interval over the "
                   "training seeds.", "", *_paired_lines(sb3, "arm")]
        for b, groups in vs.items():
            md += ["", f"### Against {b} ({point or 'default config'})", "",
                   f"*{b} − run*, paired by evaluation seed (positive: the run is faster / "
                   "collides less).", "", *_paired_lines(groups, "arm")]
        md.append("")
    found = curves(runs)
    if found:
        _plot(found, args.out / "curves.png")
        md += ["## Learning curves", "",
               "SB3 runs: the deterministic policy on the curve seeds (≥ "
               f"{EVAL_SEED_BASE + 900_000:,}, disjoint from the tables' seeds) at the start "
               "of PPO (the warm start) and at every evaluation of the run. TorchRL runs: the "
               "training episodes' reward per robot-step, a moving mean over 5 batches. "
               "Intervals over training seeds.", "", *_curve_lines(found), "",
               "## Plot", "", "![learning curves](curves.png)", ""]
    md.append(f"Wall time of this run: {(time.perf_counter() - t0) / 60:.1f} min for the "
              "episodes not already in `episodes.jsonl` (the log makes reruns resumable).")
    (args.out / "report.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
