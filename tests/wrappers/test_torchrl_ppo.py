"""The TorchRL MAPPO / IPPO example trainer: a handful of frames per algorithm, the written
policy, and its evaluation by the benchmark through ``--import``."""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torchrl")

from iknap_bench.run import main as bench  # noqa: E402
from iknap_policies.learned.torchrl_ppo import TorchRLPPOSelector, main, train  # noqa: E402

TINY = {"n_robots": 3, "n_humans": 2, "max_time_s": 3.0}
SETS = [a for k, v in TINY.items() for a in ("--set", f"{k}={v}")]


@pytest.mark.statistical
@pytest.mark.parametrize("algo", ["mappo", "ippo"])
def test_train_a_few_frames(algo: str, tmp_path: Path) -> None:
    out = train(algo, 60, tmp_path / algo, TINY, frames_per_batch=30, epochs=1, minibatch=30,
                progress=False)
    assert [r["frames"] for r in out["progress"]] == [30, 60]
    assert all(r["masked_requests"] == 0 for r in out["progress"])  # masks honoured
    assert (tmp_path / algo / "policy.pt").is_file()
    with (tmp_path / algo / "progress.csv").open() as f:
        assert len(list(csv.DictReader(f))) == 2


@pytest.mark.statistical
def test_cli_then_benchmark_evaluation(tmp_path: Path) -> None:
    ckpt = tmp_path / "mappo"
    assert main(["--algo", "mappo", "--frames", "40", "--frames-per-batch", "20", *SETS,
                 "--quiet", "--out", str(ckpt)]) == 0
    sel = TorchRLPPOSelector(ckpt)
    assert (sel.n, sel.m) == (3, 2)
    out = tmp_path / "eval"
    rc = bench(["--study", "robustness", "--preset", "quick", "--import",
                "iknap_policies.learned.torchrl_ppo", "--policies", f"torchrl_ppo:path={ckpt}",
                "none", "--seeds", "0:1", "--workers", "1", "--no-progress", *SETS,
                "--out", str(out)])
    assert rc == 0
    with (out / "episodes.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert {r["error"] for r in rows} == {""}
    mine = [r for r in rows if r["policy"].startswith("torchrl_ppo")]
    assert mine and all(np.isfinite(float(r["bandwidth_used"])) for r in mine)
    # trained for 3 + 2: a study point of other sizes is rejected before any episode
    with pytest.raises(SystemExit):
        bench(["--study", "capability", "--preset", "quick", "--import",
               "iknap_policies.learned.torchrl_ppo", "--policies", f"torchrl_ppo:path={ckpt}",
               "--seeds", "0:1", "--workers", "1", "--out", str(tmp_path / "cap")])
    assert not (tmp_path / "cap" / "episodes.csv").exists()


@pytest.mark.statistical
def test_checkpoints_are_written_periodically(tmp_path: Path, monkeypatch) -> None:
    """Every checkpoint_every frames the folder holds a loadable policy and the rows so far."""
    from iknap_policies.learned import torchrl_ppo

    seen: list[tuple[int, int]] = []
    save = torchrl_ppo._save

    def spy(out, torch, state, rows, record) -> None:
        save(out, torch, state, rows, record)
        sel = TorchRLPPOSelector(out)
        assert (sel.n, sel.m) == (3, 2)
        seen.append((record["frames"], len(rows)))

    monkeypatch.setattr(torchrl_ppo, "_save", spy)
    out = train("ippo", 100, tmp_path / "run", TINY, frames_per_batch=20, epochs=1,
                minibatch=20, progress=False, checkpoint_every=40)
    assert seen == [(40, 2), (80, 4), (100, 5)]  # two periodic checkpoints, then the last
    assert out["frames"] == 100 and out["interrupted"] is False
    record = json.loads((tmp_path / "run" / "config.json").read_text())
    assert (record["frames"], record["interrupted"]) == (100, False)
    assert not list((tmp_path / "run").glob("*.tmp"))


@pytest.mark.statistical
def test_ctrl_c_keeps_the_checkpoint_and_exits_130(tmp_path: Path) -> None:
    """SIGINT to a training process: exit status 130, a loadable policy of the frames done."""
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "iknap_policies.learned.torchrl_ppo", "--algo", "mappo",
           "--frames", "1000000", "--frames-per-batch", "20", "--checkpoint-every", "20",
           *SETS, "--quiet", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 240
        while not (out / "config.json").is_file():  # the first periodic checkpoint
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no checkpoint within 240 s"
            time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, stderr
    assert "interrupted" in stdout and "Traceback" not in stderr
    record = json.loads((out / "config.json").read_text())
    assert record["interrupted"] is True and 20 <= record["frames"] < 1_000_000
    with (out / "progress.csv").open() as f:
        assert len(list(csv.DictReader(f))) == record["frames"] // 20
    sel = TorchRLPPOSelector(out)
    assert (sel.n, sel.m) == (3, 2)


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="algo = 'sac'"):
        train("sac", 10)
    with pytest.raises(ValueError, match="frames = 0"):
        train("ippo", 0)
    with pytest.raises(ValueError, match="checkpoint_every = 0"):
        train("ippo", 10, checkpoint_every=0)
    with pytest.raises(ValueError, match="not found"):
        TorchRLPPOSelector("/nonexistent/run")
