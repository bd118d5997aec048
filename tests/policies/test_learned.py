"""Training the learned selectors (needs torch + SB3): tiny runs, outputs, warm start,
determinism, the VecEnv's observation layout and seeds."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

import iknap_policies  # noqa: E402
from iknap_env import EnvConfig  # noqa: E402
from iknap_env.config import EVAL_SEED_BASE  # noqa: E402
from iknap_policies.learned.features import FEATURES, candidate_features  # noqa: E402
from iknap_policies.learned.train import (  # noqa: E402
    CURVE_SEED_BASE,
    BCConfig,
    EvalConfig,
    PPOHyper,
    collect_teacher,
    main,
    train,
)
from iknap_policies.learned.vec_env import CandidateVecEnv, TrainingSeeds  # noqa: E402

#: Tiny world; a small budget so that the knapsack actually has to choose.
TINY: dict[str, Any] = {"n_robots": 3, "n_humans": 3, "max_time_s": 12, "bandwidth": 3.0}
HYPER = PPOHyper(n_steps=16, batch_size=48, n_epochs=2, hidden=(16,), critic_hidden=(16,))
BC = BCConfig(episodes=2, stride=1, epochs=5)
TIMESTEPS = 600


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One tiny run per method: ppo through the CLI, ppo_knapsack through train()."""
    root = tmp_path_factory.mktemp("learned")
    sets = [arg for k, v in TINY.items() for arg in ("--set", f"{k}={v}")]
    rc = main(["--method", "ppo", "--timesteps", str(TIMESTEPS), *sets, "--seed", "3",
               "--n-steps", "16", "--batch-size", "48", "--n-epochs", "2", "--bc-episodes",
               "2", "--bc-epochs", "5", "--eval-every", "300", "--eval-seeds", "2", "--quiet",
               "--out", str(root / "ppo")])
    assert rc == 0
    train("ppo_knapsack", TIMESTEPS, root / "ppo_knapsack", TINY, seed=3, hyper=HYPER, bc=BC,
          evaluation=EvalConfig(every=300, seeds=2), progress=False)
    return {"ppo": root / "ppo", "ppo_knapsack": root / "ppo_knapsack"}


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.statistical
def test_training_writes_a_loadable_checkpoint_and_curves(trained: dict[str, Path]) -> None:
    for method, out in trained.items():
        for name in ("weights.npz", "meta.json", "progress.csv", "eval.csv",
                     "eval_episodes.csv", "config.json"):
            assert (out / name).is_file(), f"{method}: {name} missing"
        record = json.loads((out / "config.json").read_text())
        assert record["method"] == method and record["timesteps_done"] >= TIMESTEPS
        assert record["ppo_agent_steps_per_s"] > 0
        evals = _rows(out / "eval.csv")
        # at the start of PPO and every 300 timesteps
        assert [int(r["timesteps"]) for r in evals][0] == 0 and len(evals) >= 2
        episodes = _rows(out / "eval_episodes.csv")
        assert {int(r["seed"]) for r in episodes} == {CURVE_SEED_BASE, CURVE_SEED_BASE + 1}
        assert all(int(r["seed"]) >= EVAL_SEED_BASE for r in episodes)
        assert int(_rows(out / "progress.csv")[-1]["timesteps"]) >= TIMESTEPS
        assert (out / "warm_start" / "weights.npz").is_file()
        iknap_policies.make(method, path=str(out / "warm_start"))  # loads
        assert json.loads((out / "warm_start" / "meta.json").read_text())["training"][
            "timesteps_done"] == 0
        selector = iknap_policies.make(method, path=str(out))
        assert selector.scorer.hidden == ((16,) if method == "ppo_knapsack" else (64, 64))


@pytest.mark.statistical
def test_same_seed_gives_identical_parameters(tmp_path: Path,
                                              trained: dict[str, Path]) -> None:
    train("ppo_knapsack", TIMESTEPS, tmp_path / "again", TINY, seed=3, hyper=HYPER, bc=BC,
          evaluation=EvalConfig(every=0, seeds=0), progress=False)
    with np.load(trained["ppo_knapsack"] / "weights.npz") as a, \
            np.load(tmp_path / "again" / "weights.npz") as b:
        assert a.files == b.files
        for k in a.files:
            np.testing.assert_array_equal(a[k], b[k])
    train("ppo_knapsack", TIMESTEPS, tmp_path / "other", TINY, seed=4, hyper=HYPER, bc=BC,
          evaluation=EvalConfig(every=0, seeds=0), progress=False)
    with np.load(tmp_path / "again" / "weights.npz") as a, \
            np.load(tmp_path / "other" / "weights.npz") as b:
        assert any(not np.array_equal(a[k], b[k]) for k in a.files)


@pytest.mark.statistical
def test_warm_start_imitates_the_teacher(tmp_path: Path) -> None:
    """After the warm start alone (0 PPO steps) ppo requests what AoI sends on most
    candidates, and ppo_knapsack's score tracks AoI's log value."""
    cfg = {"n_robots": 4, "n_humans": 5, "max_time_s": 15, "bandwidth": 3.0}
    bc = BCConfig(episodes=3, stride=1, epochs=30, batch_size=512)
    rec = train("ppo", 0, tmp_path / "ppo", cfg, seed=0, bc=bc, evaluation=EvalConfig(seeds=0),
                progress=False)
    data = collect_teacher(EnvConfig.from_dict(cfg), 3, 1, 0.99, TrainingSeeds(99))
    sent = float(data["chosen"].mean())  # "never send" agrees on 1 - sent of the candidates
    assert 0.05 < sent < 0.5
    assert rec["warm_start"]["agreement"] > 1.0 - 0.5 * sent
    assert data["x"].shape[1] == len(FEATURES) and data["state"].shape[0] == data["ret"].shape[0]
    train("ppo_knapsack", 0, tmp_path / "pk", cfg, seed=0, bc=bc, evaluation=EvalConfig(seeds=0),
          progress=False)
    scorer = iknap_policies.make("ppo_knapsack", path=str(tmp_path / "pk")).scorer
    target = np.log(data["value"] + 1e-3)
    err = scorer(data["x"]) - target
    assert np.sqrt(np.mean(err ** 2)) < 0.25 * np.std(target)


def test_vec_env_observation_layout_and_seeds() -> None:
    venv = CandidateVecEnv({**TINY, "max_time_s": 2.0}, method="ppo_knapsack", seed=11)
    obs = venv.reset()
    n, K, F = venv.n, venv.K, venv.F
    assert obs.shape == (n, K * F + K + venv.S)
    f = candidate_features(venv.envs[0].unwrapped.uplink())
    valid = obs[:, K * F:K * F + K]
    assert valid.sum() == len(f)
    x = obs[:, :K * F].reshape(n, K, F)
    for i in range(len(f)):
        r = f.b[i] if f.b[i] < f.a[i] else f.b[i] - 1
        np.testing.assert_array_equal(x[f.a[i], r * venv.m + f.h[i]], f.x[i])
    np.testing.assert_array_equal(obs[0, K * F + K:], venv.envs[0].unwrapped.state())
    done_seen = False
    for _ in range(40):
        obs, rew, done, infos = venv.step(np.zeros((n, K), np.float32))
        assert np.all(rew == rew[0])
        if done.any():
            done_seen = True
            assert done.all() and "episode" in infos[0] and "terminal_observation" in infos[1]
    venv.close()
    assert done_seen and len(venv.episode_seeds) >= 2
    assert all(0 <= s < EVAL_SEED_BASE for s in venv.episode_seeds)
    again = CandidateVecEnv({**TINY, "max_time_s": 2.0}, method="ppo", seed=11)
    again.reset()
    assert again.episode_seeds[0] == venv.episode_seeds[0]


def test_vec_env_gives_each_robot_slot_its_own_reward_outside_the_team_mode() -> None:
    from iknap_env.rewards import credit_components, total_reward

    venv = CandidateVecEnv({"n_robots": 4, "n_humans": 6, "max_time_s": 12.0,
                            "reward.mode": "credit"}, method="ppo", seed=5)
    venv.reset()
    env = venv.envs[0].unwrapped
    differ = 0
    for _ in range(40):
        _, rew, done, _ = venv.step(np.ones((venv.n, venv.K), np.float32))  # send all valid
        if done.any():
            continue
        want = [total_reward(p) for p in credit_components(env.last_cycle, env.config)]
        np.testing.assert_array_equal(rew, np.asarray(want, dtype=np.float32))
        differ += len(set(rew.tolist())) > 1
    venv.close()
    assert differ > 0  # the robots' rewards were not all the same


def test_bad_training_arguments(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="method"):
        train("sac", 10, tmp_path, TINY)
    with pytest.raises(ValueError, match="timesteps"):
        train("ppo", -1, tmp_path, TINY)
    with pytest.raises(ValueError, match="batch_size"):
        train("ppo", 10, tmp_path, TINY, hyper=PPOHyper(n_steps=16, batch_size=50), bc=BC)
    with pytest.raises(ValueError, match="n_robots >= 2"):
        CandidateVecEnv({"n_robots": 1, "n_humans": 2})
    assert main(["--method", "ppo", "--timesteps", "5", "--set", "n_robots=oops",
                 "--out", str(tmp_path / "x"), "--quiet"]) == 2
