"""iknap_bench.learned_study: each run against its own warm start and the baselines, paired,
resumable; equal weights run once; unfinished runs are left out."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from iknap_bench.learned_study import _paired_lines, find_runs, main, point_config
from iknap_bench.report import describe, format_ci
from iknap_env.config import EnvConfig
from iknap_policies.learned.checkpoint import Scorer, save_checkpoint
from iknap_policies.learned.features import FEATURES, N_FEATURES

SMALL = {"n_robots": 3, "n_humans": 2, "max_time_s": 90.0}


def _scorer(weight: float) -> Scorer:
    w = np.zeros((N_FEATURES, 1))
    w[FEATURES.index("aoi_log_value"), 0] = weight
    return Scorer([w], [np.zeros(1)])


def _sb3_run(runs: Path, mode: str, seed: int, final: float, travel: list[float],
             name: str = "") -> Path:
    folder = runs / (name or f"ppo_knapsack_{mode}_s{seed}")
    # the warm starts: equal weights in every run, another training record
    save_checkpoint(folder / "warm_start", _scorer(5.0), "ppo_knapsack",
                    training={"seed": seed, "mode": mode})
    save_checkpoint(folder, _scorer(final), "ppo_knapsack")
    env_config = EnvConfig.from_dict({**SMALL, "reward.mode": mode}).to_dict()
    (folder / "config.json").write_text(json.dumps({"method": "ppo_knapsack", "seed": seed,
                                                    "timesteps": 2000,
                                                    "env_config": env_config}))
    with open(folder / "eval.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["timesteps", "makespan", "mean_travel_time", "collisions", "timeout"])
        for i, t in enumerate(travel):
            w.writerow([1000 * i, 20.0, t, 0.0, 0.0])
    return folder


def test_point_config_leaves_out_the_reward() -> None:
    saved = EnvConfig.from_dict({**SMALL, "reward.mode": "credit"}).to_dict()
    name, config = point_config(saved)
    assert config == {"robots.n_robots": 3, "humans.n_humans": 2, "max_time_s": 90.0}
    assert name == "max_time_s=90.0 n_humans=2 n_robots=3"
    assert point_config(EnvConfig().to_dict()) == ("", {})


def test_pooled_row_over_evaluation_and_training_seeds() -> None:
    d0 = {k: np.array([1.0, 2.0, 3.0]) for k in ("mean_travel_time", "makespan", "collisions")}
    d1 = {k: np.array([3.0, 4.0, 5.0]) for k in ("mean_travel_time", "makespan", "collisions")}
    lines = _paired_lines({"a": [(0, d0), (1, d1)]}, "arm")
    assert lines[2] == "| a | 0 | 2.00 ± 2.48 | 2.00 ± 2.48 | 2.00 ± 2.48 |"  # t(2) = 4.303
    # pooled: the per-seed means [2, 3, 4] (interval over 3 evaluation seeds), then the
    # run means 2 and 4 over 2 training seeds (t(1) = 12.706)
    assert lines[4].startswith("| **a** | mean of 2 | 3.00 ± 2.48 (apart); over training "
                               "seeds 3.00 ± 12.71 |")


def test_report_pairs_each_run_with_its_warm_start(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    _sb3_run(runs, "team", 0, 1.0, [10.0, 9.0])
    _sb3_run(runs, "team", 1, 2.0, [10.0, 8.0])
    _sb3_run(runs, "credit", 0, 5.0, [10.0, 10.0])  # final == warm start: d = 0 exactly
    stopped = runs / "ppo_knapsack_team_s2"  # unfinished: no config.json
    save_checkpoint(stopped, _scorer(3.0), "ppo_knapsack")
    found = find_runs(runs)
    assert [r.folder.name for r in found] == ["ppo_knapsack_credit_s0", "ppo_knapsack_team_s0",
                                              "ppo_knapsack_team_s1"]
    assert {r.arm for r in found} == {"ppo_knapsack team 2k", "ppo_knapsack credit 2k"}
    out = tmp_path / "out"
    args = ["--out", str(out), "--runs", str(runs), "--seeds", "2", "--baselines", "none"]
    assert main(args) == 0
    report = (out / "report.md").read_text()
    lines = (out / "episodes.jsonl").read_text().splitlines()
    # 3 warm starts with equal weights run once, the credit final equals them too:
    # that policy, 2 other finals and the baseline, on 2 seeds
    assert len(lines) == 4 * 2
    assert "### Fine-tuning against its own warm start" in report
    assert "| ppo_knapsack credit 2k | 0 | 0.00 ± 0.00 | 0.00 ± 0.00 | 0.00 ± 0.00 |" in report
    rows = {(r["policy"], r["seed"]): r for r in (json.loads(x)["row"] for x in lines)}
    team0 = f"ppo_knapsack:{runs / 'ppo_knapsack_team_s0'}"
    warm = f"ppo_knapsack:{runs / 'ppo_knapsack_credit_s0'}"  # the first of the equal weights
    d = [rows[warm, s]["mean_travel_time"] - rows[team0, s]["mean_travel_time"]
         for s in (1_000_000, 1_000_001)]
    assert f"| ppo_knapsack team 2k | 0 | {format_ci(describe(d).mean, describe(d).ci95, 2)}" \
        in report  # warm start − final, as logged
    assert "| **ppo_knapsack team 2k** | mean of 2 |" in report and "### Against none" in report
    # the curves: first and last point of each arm over its training seeds
    assert "| ppo_knapsack team 2k | 0, 1 | mean travel time (s), curve seeds | 1,000 timesteps " \
           "| 10.00 ± 0.00 | 8.50 ± 6.35 | -1.50 ± 6.35 |" in report
    assert (out / "curves.png").stat().st_size > 0
    assert main(args) == 0  # resumed: nothing runs again
    assert (out / "episodes.jsonl").read_text().splitlines() == lines
    # a run added later, first by name, with the same warm start: only its final runs
    _sb3_run(runs, "team", 0, 7.0, [10.0, 9.0], name="a_team_s0")
    assert main(args) == 0
    added = (out / "episodes.jsonl").read_text().splitlines()[len(lines):]
    assert {json.loads(x)["row"]["policy"] for x in added} == {
        f"ppo_knapsack:{runs / 'a_team_s0'}"}


def test_torchrl_run_against_the_baselines(tmp_path: Path) -> None:
    pytest.importorskip("torchrl")
    from iknap_policies.learned.torchrl_ppo import train

    runs = tmp_path / "runs"
    for seed in (0, 1):
        train("mappo", 40, runs / f"mappo_s{seed}", SMALL, seed=seed, frames_per_batch=20,
              epochs=1, minibatch=20, progress=False)
    running = runs / "mappo_s2"  # a periodic checkpoint of a run still going: left out
    train("mappo", 20, running, SMALL, frames_per_batch=20, epochs=1, minibatch=20,
          progress=False)
    record = json.loads((running / "config.json").read_text())
    (running / "config.json").write_text(json.dumps({**record, "frames_wanted": 40}))
    assert [r.folder.name for r in find_runs(runs)] == ["mappo_s0", "mappo_s1"]
    out = tmp_path / "out"
    assert main(["--out", str(out), "--runs", str(runs), "--seeds", "2", "--baselines",
                 "none", "random_pairwise"]) == 0
    report = (out / "report.md").read_text()
    assert "## Config: max_time_s=90.0 n_humans=2 n_robots=3" in report
    assert "### Against random_pairwise" in report and "| **mappo team 40** | mean of 2 |" in report
    assert "Fine-tuning" not in report  # a run from scratch has no warm start
    assert "training reward per robot-step" in report


def test_bad_arguments_fail_before_any_episode(tmp_path: Path) -> None:
    with pytest.raises(SystemExit):
        main(["--out", str(tmp_path), "--runs", str(tmp_path / "missing")])
    (tmp_path / "runs").mkdir()
    with pytest.raises(SystemExit):
        main(["--out", str(tmp_path), "--runs", str(tmp_path / "runs")])  # no finished run
    _sb3_run(tmp_path / "runs", "team", 0, 1.0, [10.0])
    with pytest.raises(SystemExit):
        main(["--out", str(tmp_path), "--runs", str(tmp_path / "runs"), "--baselines", "nope"])
    with pytest.raises(SystemExit):
        main(["--out", str(tmp_path), "--runs", str(tmp_path / "runs"), "--seeds", "1"])
    assert not (tmp_path / "episodes.jsonl").exists()
