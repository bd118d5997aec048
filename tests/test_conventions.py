"""PettingZoo conventions and first-hour ergonomics: ``max_cycles``, ``raw_env``, lazy
submodules, reset infos shaped like step infos, and the wording of config errors."""

from __future__ import annotations

import subprocess
import sys

import pytest
from pettingzoo.test import max_cycles_test
from pettingzoo.utils.conversions import parallel_to_aec_wrapper

import iknap_env
from iknap_env.config import EnvConfig

SMALL = dict(n_robots=3, n_humans=4)


def test_pettingzoo_max_cycles_test_passes() -> None:
    max_cycles_test(iknap_env)


@pytest.mark.parametrize("cycles", [1, 3, 7, 200, 1234])
@pytest.mark.parametrize("comm_hz", [10.0, 3.0, 7.0])
def test_max_cycles_is_exact(cycles: int, comm_hz: float) -> None:
    config = EnvConfig().replace(max_cycles=cycles, comm_hz=comm_hz)
    assert config.max_cycles == cycles
    assert config.max_time_s == pytest.approx(cycles * config.cycle_s)


def test_max_cycles_truncates_after_exactly_n_steps() -> None:
    env = iknap_env.parallel_env(max_cycles=5, **SMALL)
    env.reset(seed=0)
    for step in range(1, 6):
        _, _, term, trunc, _ = env.step({})
        assert all(trunc.values()) == (step == 5) and not any(term.values())
    assert env.agents == []


@pytest.mark.parametrize(
    "changes, words",
    [
        (dict(max_cycles=0), ["'max_cycles' = 0", "an integer >= 1"]),
        (dict(max_cycles=2.5), ["'max_cycles' = 2.5", "an integer >= 1"]),
        (dict(max_cycles=4, max_time_s=3.0), ["max_cycles = 4", "max_time_s = 3.0", "one of"]),
    ],
)
def test_max_cycles_errors_name_the_value(changes: dict, words: list[str]) -> None:
    with pytest.raises(ValueError) as e:
        EnvConfig().replace(**changes)
    for w in words:
        assert w in str(e.value)


def test_raw_env_is_the_unwrapped_aec_form() -> None:
    raw = iknap_env.raw_env(**SMALL)
    assert isinstance(raw, parallel_to_aec_wrapper)
    raw.reset(seed=0)
    assert raw.agent_selection == "robot_0"
    wrapped = iknap_env.env(**SMALL)
    assert isinstance(wrapped.unwrapped, iknap_env.WarehouseEnv)


def test_render_and_wrappers_reachable_after_bare_import() -> None:
    code = ("import sys, iknap_env; assert 'iknap_env.render' not in sys.modules; "
            "f = iknap_env.render.save_episode_gif; w = iknap_env.wrappers.torchrl_env; "
            "assert 'torchrl' not in sys.modules; print('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"
    with pytest.raises(AttributeError, match="no attribute 'nosuch'"):
        iknap_env.nosuch  # noqa: B018


def test_reset_infos_carry_the_step_info_keys() -> None:
    env = iknap_env.parallel_env(**SMALL)
    _, reset_infos = env.reset(seed=1)
    _, _, _, _, step_infos = env.step({})
    for agent in env.possible_agents:
        r, s = reset_infos[agent], step_infos[agent]
        assert r.keys() == s.keys()
        for key in r:
            assert r[key].keys() == s[key].keys(), key
            assert all(isinstance(v, int | float) for v in r[key].values()), key
        assert r["comm"]["bandwidth_budget"] == s["comm"]["bandwidth_budget"]
        assert r["comm"]["requested"] == 0 and r["reward_components"]["time"] == 0.0


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"comm.nosuch": 1}, "unknown config key 'comm.nosuch'; allowed: ["),
        ({"noise_alpha": "high"},
         "config field 'noise_alpha' = 'high' has the wrong type (str); allowed: a finite number"),
        ({"noise_alpha": -1.0}, "config field 'noise_alpha' = -1.0 is out of range; allowed:"),
        ({"noise_model": "cubic"}, "is out of range; allowed: 'quadratic' or 'paper'"),
    ],
)
def test_config_error_wordings(changes: dict, message: str) -> None:
    with pytest.raises(ValueError) as e:
        EnvConfig().replace(**changes)
    assert message in str(e.value)


# ---------------------------------------------------------------------------- benchmark CLI
def test_help_lists_every_preset(capsys: pytest.CaptureFixture[str]) -> None:
    from iknap_bench.run import main
    from iknap_bench.studies import available_presets

    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    presets = out[out.index("presets ("):out.index("\nprotocol:")]
    assert len(available_presets()) >= 4
    for name in available_presets():
        assert f"\n  {name} " in presets, name


def test_a_learned_checkpoint_runs_at_every_point_and_a_broken_one_fails_first(
        tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    import json

    import numpy as np

    import iknap_policies
    from iknap_bench.run import main, policy_problem
    from iknap_env import EnvConfig
    from iknap_policies.learned.checkpoint import Scorer, save_checkpoint
    from iknap_policies.learned.features import N_FEATURES

    rng = np.random.default_rng(0)
    ckpt = save_checkpoint(tmp_path / "ppo", Scorer([rng.normal(size=(N_FEATURES, 1))],
                                                    [np.zeros(1)]), "ppo")
    selector = iknap_policies.make("ppo", path=str(ckpt))
    for n, m in ((2, 1), (12, 18), (30, 45)):  # size-agnostic: no point is refused
        assert policy_problem(selector, EnvConfig().replace(n_robots=n, n_humans=m)) is None
    meta = json.loads((ckpt / "meta.json").read_text())
    (ckpt / "meta.json").write_text(json.dumps({**meta, "hidden": [3]}))  # weights disagree
    out = tmp_path / "results"
    with pytest.raises(SystemExit) as e:
        main(["--study", "capability", "--preset", "quick", "--policies", f"ppo:{ckpt}",
              "iknap", "--seeds", "0:1", "--workers", "1", "--no-progress", "--out", str(out)])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert str(ckpt) in err and "layer 0" in err
    assert not (out / "episodes.csv").exists()  # rejected before the first episode


def test_a_selectors_own_check_config_is_asked(monkeypatch: pytest.MonkeyPatch) -> None:
    import iknap_policies
    from iknap_bench.run import check_policies
    from iknap_bench.studies import load_preset, plan_tasks

    class SmallOnly(iknap_policies.make("none").__class__):
        def check_config(self, config: EnvConfig) -> None:
            if config.n_robots > 8:
                raise ValueError(f"n_robots = {config.n_robots} is too many; allowed: <= 8")

    monkeypatch.setattr(iknap_policies, "_REGISTRY", dict(iknap_policies._REGISTRY))
    iknap_policies.register("small_only", SmallOnly)
    tasks = plan_tasks(load_preset("quick"), ["capability"], policies=["small_only"],
                       seeds=(0, 1))
    with pytest.raises(ValueError, match=r"policy 'small_only' cannot run at study "
                                         r"'capability' point .*too many"):
        check_policies(tasks)
    check_policies([t for t in tasks if make_n(t.config) <= 8])


def make_n(config: dict) -> int:
    from iknap_bench.episode import make_config

    return make_config(config).n_robots
