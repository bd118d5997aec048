"""iknap_bench.learned: the learned-selector report runs, is resumable, fails fast."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from iknap_bench.learned import main
from iknap_policies.learned.checkpoint import Scorer, save_checkpoint
from iknap_policies.learned.features import FEATURES, N_FEATURES


def _aoi_like(folder: Path) -> Path:
    w = np.zeros((N_FEATURES, 1))
    w[FEATURES.index("aoi_log_value"), 0] = 5.0
    return save_checkpoint(folder, Scorer([w], [np.zeros(1)]), "ppo_knapsack")


def test_report_tables_resume_and_curves(tmp_path: Path) -> None:
    ck = _aoi_like(tmp_path / "ck")
    runs = tmp_path / "runs" / "ppo_knapsack_s0"
    runs.mkdir(parents=True)
    (runs / "config.json").write_text(json.dumps({"method": "ppo_knapsack", "seed": 0,
                                                  "wall_s": 60, "ppo_agent_steps_per_s": 900}))
    with open(runs / "eval.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["timesteps", "makespan", "mean_travel_time", "collisions", "timeout"])
        w.writerow([0, 50.0, 30.0, 3.0, 0.0])
        w.writerow([1000, 48.0, 29.0, 2.0, 0.0])
    stopped = tmp_path / "runs" / "ppo_s1"  # a run stopped before the end: no config.json
    stopped.mkdir()
    (stopped / "eval.csv").write_text("timesteps,makespan,mean_travel_time,collisions,timeout\n"
                                      "0,51.0,31.0,3.0,0.0\n")
    out = tmp_path / "out"
    args = ["--seeds", "2", "--workers", "1", "--out", str(out), "--policies",
            f"ppo_knapsack:{ck}", "random_pairwise", "--sizes", "3x2", "--size-seeds", "2",
            "--size-policies", f"ppo_knapsack:{ck}", "random_pairwise", "--runs",
            str(tmp_path / "runs")]
    assert main(args) == 0
    report = (out / "report.md").read_text()
    assert f"| ppo_knapsack:{ck} | random_pairwise |" in report  # the paired line
    assert "| 3 + 2 |" in report and "## Learning curves" in report
    assert "| ppo_knapsack | 0 | 1,000 |" in report and "-2.00" in report  # end − start
    assert "| ppo | 1 (stopped) | 0 |" in report
    assert (out / "curves.png").stat().st_size > 0
    lines = (out / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 8  # 2 policies x 2 seeds, twice (default size and 3 + 2)
    assert main(args) == 0  # resumed: nothing runs again
    assert (out / "episodes.jsonl").read_text().splitlines() == lines


def test_bad_policy_fails_before_any_episode(tmp_path: Path) -> None:
    with pytest.raises(SystemExit) as e:
        main(["--seeds", "2", "--out", str(tmp_path), "--policies",
              f"ppo:{tmp_path / 'missing'}"])
    assert e.value.code == 2
    assert not (tmp_path / "episodes.jsonl").exists()
    with pytest.raises(SystemExit):
        main(["--seeds", "2", "--out", str(tmp_path), "--sizes", "1x3"])
