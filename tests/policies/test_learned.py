"""Learned policies: tiny training runs, loading through iknap_policies.make, evaluation,
determinism."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

import iknap_env  # noqa: E402
import iknap_policies  # noqa: E402
from iknap_policies.learned.ppo_knapsack import select_by_scores  # noqa: E402
from iknap_policies.learned.train import PPOHyper, main, train  # noqa: E402
from iknap_policies.learned.vec_env import EVAL_SEED_BASE, AgentVecEnv  # noqa: E402

#: Tiny world; a small budget so that the knapsack actually has to choose.
TINY: dict[str, Any] = {"n_robots": 3, "n_humans": 2, "max_time_s": 15, "bandwidth": 4.0}
HYPER = PPOHyper(n_steps=32, batch_size=48, n_epochs=2)
TIMESTEPS = 1_500


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One tiny run per method: ppo through the CLI, ppo_knapsack through train()."""
    root = tmp_path_factory.mktemp("learned")
    sets = [arg for k, v in TINY.items() for arg in ("--set", f"{k}={v}")]
    rc = main(["--method", "ppo", "--timesteps", str(TIMESTEPS), *sets, "--seed", "3",
               "--n-steps", "32", "--batch-size", "48", "--n-epochs", "2",
               "--checkpoint-every", "500", "--quiet", "--out", str(root / "ppo")])
    assert rc == 0
    train("ppo_knapsack", TIMESTEPS, root / "ppo_knapsack", TINY, seed=3, hyper=HYPER,
          progress=False)
    return {"ppo": root / "ppo", "ppo_knapsack": root / "ppo_knapsack"}


def test_training_writes_its_outputs(trained: dict[str, Path]) -> None:
    for method, out in trained.items():
        for name in ("model.zip", "progress.csv", "learning_curve.png", "config.json"):
            assert (out / name).is_file(), f"{method}: {name} missing"
        record = json.loads((out / "config.json").read_text())
        assert record["method"] == method
        assert record["env_config"]["robots"]["n_robots"] == TINY["n_robots"]
        assert record["timesteps_done"] >= TIMESTEPS
        header = (out / "progress.csv").read_text().splitlines()[0].split(",")
        assert header[:4] == ["timesteps", "episodes", "ep_rew_mean", "makespan_mean"]
    assert list((trained["ppo"] / "checkpoints").glob("model_*.zip")), "no periodic checkpoint"


def _run_episode(selector: Any, config: dict[str, Any], seed: int) -> dict[str, Any]:
    """The benchmark's env path, with the checks of the issue on every cycle."""
    env = iknap_env.parallel_env(config)
    n, m = env.unwrapped.n, env.unwrapped.m
    obs, _ = env.reset(seed=seed)
    selector.reset(seed)
    selector.observe(obs, episode_start=True)
    metrics: dict[str, Any] | None = None
    while env.agents:
        selection = selector.select(env.unwrapped.uplink())
        assert selection.shape == (n, n, m) and selection.dtype == bool
        obs, _, _, _, infos = env.step(iknap_policies.to_actions(selection, env))
        selector.observe(obs)
        for info in infos.values():
            comm = info["comm"]
            assert comm["bandwidth_used"] <= comm["bandwidth_budget"] + 1e-9
            metrics = info.get("episode", metrics)
    env.close()
    assert metrics is not None
    return metrics


@pytest.mark.parametrize("method", ["ppo", "ppo_knapsack"])
def test_load_and_evaluate(trained: dict[str, Path], method: str) -> None:
    selector = iknap_policies.make(method, path=str(trained[method]))
    assert getattr(selector, "needs_observations", False)
    metrics = _run_episode(selector, TINY, EVAL_SEED_BASE)
    assert metrics["budget_violations"] == 0
    assert math.isfinite(metrics["belief_rmse"])
    # the checkpoint file itself loads too, and deterministic evaluation repeats exactly
    again = _run_episode(iknap_policies.make(method, path=str(trained[method] / "model.zip")),
                         TINY, EVAL_SEED_BASE)
    assert again.keys() == metrics.keys()
    for key, value in metrics.items():
        assert again[key] == value or (value != value and again[key] != again[key]), key


def test_knapsack_selector_fills_a_binding_budget(trained: dict[str, Path]) -> None:
    """With a tight budget the learned utility + knapsack sends messages and never overshoots."""
    metrics = _run_episode(iknap_policies.make("ppo_knapsack", path=str(trained["ppo_knapsack"])),
                           TINY, EVAL_SEED_BASE + 1)
    assert metrics["messages_delivered"] > 0
    assert metrics["messages_dropped"] == 0  # the knapsack respects B itself


def test_select_by_scores_respects_budget_and_masks() -> None:
    env = iknap_env.parallel_env({**TINY, "bandwidth": 3.0})
    env.reset(seed=3)  # a scenario with sightings in the first 30 cycles
    rng = np.random.default_rng(0)
    n, m = 3, 2
    seen = 0
    for _ in range(30):
        up = env.unwrapped.uplink()
        sel = select_by_scores(rng.uniform(-1, 1, (n, (n - 1) * m)), up)
        assert not sel[np.arange(n), np.arange(n)].any()
        assert not (sel & ~up.fresh[:, None, :]).any()
        assert float((sel * up.costs[:, :, None]).sum()) <= up.budget + 1e-9
        seen += int(sel.sum())
        env.step(iknap_policies.to_actions(sel, env))
    assert seen > 0
    up = env.unwrapped.uplink()
    unlimited = select_by_scores(np.zeros((n, (n - 1) * m)),
                                 dataclasses.replace(up, budget=math.inf))
    assert unlimited.sum() == up.fresh.sum() * (n - 1)


def _state(model: Any) -> dict[str, Any]:
    return {k: v.detach().clone() for k, v in model.policy.state_dict().items()}


@pytest.mark.parametrize("method", ["ppo", "ppo_knapsack"])
def test_same_seed_identical_parameters(tmp_path: Path, method: str) -> None:
    hyper = PPOHyper(n_steps=16, batch_size=48, n_epochs=2)
    cfg = {**TINY, "n_robots": 3}
    a = _state(train(method, 300, tmp_path / "a", cfg, seed=7, hyper=hyper, progress=False))
    b = _state(train(method, 300, tmp_path / "b", cfg, seed=7, hyper=hyper, progress=False))
    c = _state(train(method, 300, tmp_path / "c", cfg, seed=8, hyper=hyper, progress=False))
    assert a.keys() == b.keys()
    for k in a:
        assert a[k].dtype == b[k].dtype and bool((a[k] == b[k]).all()), k
    assert any(not bool((a[k] == c[k]).all()) for k in a), "a different seed changed nothing"


def test_vec_env_seeds_and_auto_reset() -> None:
    venv = AgentVecEnv({**TINY, "max_time_s": 1.0}, seed=11)
    venv.seed(11)
    obs = venv.reset()
    assert obs.shape == (3, venv.observation_space.shape[0])
    done_seen = False
    for _ in range(8):  # 1 s at 5 Hz: truncates after 5 cycles
        venv.step_async(np.zeros((3, venv.action_space.shape[0]), dtype=np.int8))
        obs, rew, dones, infos = venv.step_wait()
        assert np.all(rew == rew[0])
        if dones.any():
            done_seen = True
            assert dones.all()
            assert "episode" in infos[0] and "r" in infos[0]["episode"]
            assert all("terminal_observation" in i and i["TimeLimit.truncated"] for i in infos)
    venv.close()
    assert done_seen
    assert len(venv.episode_seeds) >= 2
    assert all(0 <= s < EVAL_SEED_BASE for s in venv.episode_seeds)
    again = AgentVecEnv({**TINY, "max_time_s": 1.0}, seed=11)
    again.reset()
    assert again.episode_seeds[0] == venv.episode_seeds[0]


def test_bad_checkpoints_raise_value_error(trained: dict[str, Path], tmp_path: Path) -> None:
    missing = tmp_path / "nope" / "model.zip"
    with pytest.raises(ValueError, match="nope"):
        iknap_policies.make("ppo", path=str(missing))
    junk = tmp_path / "junk.zip"
    junk.write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="junk.zip"):
        iknap_policies.make("ppo_knapsack", path=str(junk))
    with pytest.raises(ValueError, match="method 'ppo'"):
        iknap_policies.make("ppo_knapsack", path=str(trained["ppo"]))
    # a checkpoint for (3, 2) on a (2, 2) env: named path, trained and actual sizes
    selector = iknap_policies.make("ppo", path=str(trained["ppo"]))
    with pytest.raises(ValueError, match="n_robots=3"):
        _run_episode(selector, {**TINY, "n_robots": 2}, EVAL_SEED_BASE)
    with pytest.raises(ValueError, match="unknown argument"):
        iknap_policies.make("ppo", checkpoint=str(trained["ppo"]))
