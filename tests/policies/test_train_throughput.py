"""The training throughput parts: the subprocess VecEnv steps exactly what in-process shards
step, closes its workers, refuses bad splits; the throughput bench parses its arms and prints
its table."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from iknap_policies.learned.bench_train import main as bench_main  # noqa: E402
from iknap_policies.learned.bench_train import parse_arm  # noqa: E402
from iknap_policies.learned.vec_env import (  # noqa: E402
    CandidateVecEnv,
    SubprocCandidateVecEnv,
    make_vec_env,
)

TINY = {"n_robots": 3, "n_humans": 3, "max_time_s": 2.0, "bandwidth": 3.0}


def test_subprocess_shards_step_exactly_what_in_process_shards_step() -> None:
    """Worker w of a 2-worker VecEnv is the in-process VecEnv seeded [seed, w]: the same
    observations, rewards, dones and episode records, across episode ends."""
    sub = SubprocCandidateVecEnv(TINY, method="ppo", n_parallel=4, workers=2, seed=7)
    ref = [CandidateVecEnv(TINY, method="ppo", n_parallel=2, seed=[7, w]) for w in range(2)]
    try:
        obs = sub.reset()
        np.testing.assert_array_equal(obs, np.concatenate([r.reset() for r in ref]))
        rng = np.random.default_rng(0)
        ends = 0
        for _ in range(30):
            acts = rng.integers(0, 2, (sub.num_envs, sub.K)).astype(np.float32)
            o, rew, done, infos = sub.step(acts)
            parts = [r.step(a) for r, a in zip(ref, np.split(acts, 2), strict=True)]
            np.testing.assert_array_equal(o, np.concatenate([p[0] for p in parts]))
            np.testing.assert_array_equal(rew, np.concatenate([p[1] for p in parts]))
            np.testing.assert_array_equal(done, np.concatenate([p[2] for p in parts]))
            want = [i for p in parts for i in p[3]]
            for got, exp in zip(infos, want, strict=True):
                assert set(got) == set(exp)
                if "episode" in got:
                    ends += 1
                    np.testing.assert_equal(  # NaN (a timeout's makespan) equals NaN
                        {k: v for k, v in got["episode"].items() if k != "t"},
                        {k: v for k, v in exp["episode"].items() if k != "t"})
        assert ends >= 2  # episodes ended and restarted in the workers
        steps, seeds = sub.counters()
        assert steps == sum(r.env_steps for r in ref)
        assert sorted(seeds) == sorted(s for r in ref for s in r.episode_seeds)
        assert sub.get_attr("render_mode") == [None] * sub.num_envs
    finally:
        procs = list(sub._procs)
        sub.close()
        for r in ref:
            r.close()
    assert procs and not any(p.is_alive() for p in procs)


def test_bad_splits_are_refused_and_zero_workers_is_in_process() -> None:
    with pytest.raises(ValueError, match="n_parallel must be a multiple of workers = 2"):
        SubprocCandidateVecEnv(TINY, n_parallel=3, workers=2)
    with pytest.raises(ValueError, match="workers must be an integer >= 1"):
        SubprocCandidateVecEnv(TINY, n_parallel=2, workers=0)
    venv = make_vec_env(TINY, n_parallel=1, workers=0)
    assert isinstance(venv, CandidateVecEnv)
    venv.close()


def test_arms_are_parsed_or_refused_with_what_is_allowed(capsys) -> None:
    assert parse_arm("sub=4/2/1") == ("sub", (4, 2, 1, "torch", 4))
    assert parse_arm("f=4/2/1/numpy/2") == ("f", (4, 2, 1, "numpy", 2))
    for bad in ("sub", "sub=4/2", "=4/2/1", "sub=4/x/1", "sub=3/2/1", "sub=4/2/0",
                "sub=4/2/1/fast", "sub=4/2/1/numpy/0", "sub=4/2/1/numpy/2/9"):
        with pytest.raises(ValueError, match="is not allowed; allowed"):
            parse_arm(bad)
    assert bench_main(["--arm", "a=1/0/1", "--rounds", "0"]) == 2
    assert "--rounds = 0 is not allowed" in capsys.readouterr().err


@pytest.mark.statistical
def test_the_bench_prints_a_rate_and_ratio_per_arm(capsys) -> None:
    sets = [a for k, v in TINY.items() for a in ("--set", f"{k}={v}")]
    assert bench_main(["--timesteps", "384", "--rounds", "2", "--env-steps", "5",
                       "--arm", "inproc=2/0/1", "--arm", "sub=2/2/1", *sets]) == 0
    out = capsys.readouterr().out.splitlines()
    rows: dict[str, list[list[str]]] = {}
    for line in out:
        rows.setdefault(line.split()[0], []).append(line.split())
    (inproc, inproc_env), (sub, sub_env) = rows["inproc"], rows["sub"]
    assert inproc[1] == "2/0/1/torch/4" and inproc[3] == "1.00" and len(inproc) == 6  # two rounds
    assert sub[1] == "2/2/1/torch/4" and float(sub[2]) > 0 and float(sub[3]) > 0
    assert float(inproc_env[2]) > 0 and sub_env[3] == "agent-steps/s"  # the env side alone
