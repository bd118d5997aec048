"""The TorchRL adapter: specs check, masks honoured, comm counters and episode metrics in the
TensorDict, the same episode as the PettingZoo env, and clear errors."""

from __future__ import annotations

import sys

import numpy as np
import pytest

import iknap_env
from iknap_env.wrappers import TorchRLView, flat_info_keys, torchrl_env

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")
from torchrl.envs.utils import check_env_specs  # noqa: E402

SMALL = dict(n_robots=3, n_humans=4, max_cycles=25)


@pytest.mark.parametrize("flat", [False, True])
def test_check_env_specs(flat: bool) -> None:
    env = torchrl_env(flat_observation=flat, seed=0, **SMALL)
    check_env_specs(env)
    spec = env.observation_spec["robot"]
    k = (3 - 1) * 4
    assert spec["action_mask"].shape == (3, k, 2)
    assert env.full_action_spec["robot", "action"].shape == (3, k)
    assert set(spec["info"].keys()) == set(flat_info_keys(env.unwrapped))
    env.close()


def test_the_credit_reward_mode_has_its_component_in_the_specs_and_the_rollout() -> None:
    env = torchrl_env(seed=2, **SMALL, **{"reward.mode": "credit"})
    check_env_specs(env)
    keys = set(env.observation_spec["robot"]["info"].keys())
    assert "reward_credit" in keys and keys == set(flat_info_keys(env.unwrapped))
    td = env.rollout(25, break_when_any_done=True)
    credit = td["next", "robot", "info", "reward_credit"]
    assert credit.shape == (25, 3) and (credit >= 0).all()
    env.close()
    team = torchrl_env(seed=2, **SMALL)
    assert "reward_credit" not in set(team.observation_spec["robot"]["info"].keys())
    team.close()


def test_rollout_honours_masks_and_carries_infos() -> None:
    env = torchrl_env(seed=1, **SMALL)
    torch.manual_seed(0)
    td = env.rollout(100, break_when_any_done=True)
    assert td.batch_size == (25,)  # truncated after max_cycles, not before
    action, mask = td["robot", "action"], td["robot", "action_mask"]
    assert mask[..., 0].all()  # "send nothing" is always allowed
    assert not ((action == 1) & ~mask[..., 1]).any()  # no request on a masked slot
    assert (action == 1).any() and (action == 0).any()  # random choices, not all-or-nothing
    info = td["next", "robot", "info"]
    assert info["comm_own_masked"].sum() == 0
    assert info["comm_requested"].sum() > 0 and info["comm_delivered"].sum() > 0
    assert (info["comm_bandwidth_budget"] == iknap_env.EnvConfig().comm.bandwidth).all()
    # the episode metrics arrive at the last step only, the same for every agent
    assert (info["episode_sim_time"][:-1] == 0).all()
    assert info["episode_sim_time"][-1].tolist() == pytest.approx([5.0] * 3)
    assert (info["episode_timeout"][-1] == 1).all()
    assert td["next", "done"][-1].item() and not td["next", "done"][:-1].any()
    # reset infos are zeros with the same keys (the info spec was built from them)
    assert (td["robot", "info", "comm_requested"][0] == 0).all()
    env.close()


def test_same_episode_as_the_pettingzoo_env() -> None:
    env = torchrl_env(seed=5, **SMALL)
    td = env.rollout(100, break_when_any_done=True)
    ref = iknap_env.parallel_env(**SMALL)
    obs, _ = ref.reset(seed=5)
    for t in range(td.batch_size[0]):
        assert np.allclose(td["robot", "observation"][t].numpy(),
                           np.stack([obs[a]["observation"] for a in ref.possible_agents]))
        actions = {a: td["robot", "action"][t, i].numpy() for i, a in
                   enumerate(ref.possible_agents)}
        obs, rewards, _, _, infos = ref.step(actions)
        assert td["next", "robot", "reward"][t, 0, 0].item() == pytest.approx(rewards["robot_0"])
        got = td["next", "robot", "info"]
        assert got["comm_delivered"][t, 0].item() == infos["robot_0"]["comm"]["delivered"]
    episode = infos["robot_0"]["episode"]
    last = td["next", "robot", "info"][-1]
    for key in ("collisions", "messages_delivered", "robots_arrived", "sim_time"):
        assert last[f"episode_{key}"][0].item() == pytest.approx(float(episode[key]))


def test_view_needs_action_slots_and_a_warehouse_env() -> None:
    with pytest.raises(ValueError, match="no action slots"):
        TorchRLView(iknap_env.parallel_env(n_robots=3, n_humans=0))
    with pytest.raises(ValueError, match="allowed: an iknap_env WarehouseEnv"):
        TorchRLView(iknap_env.env(n_robots=3, n_humans=2))


def test_missing_torchrl_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "torchrl.envs.libs.pettingzoo", None)
    with pytest.raises(ImportError, match=r"\.\[torchrl\]"):
        torchrl_env(**SMALL)
