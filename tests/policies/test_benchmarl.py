"""BenchMARL on the env (iknap_policies.learned.benchmarl; the benchmarl extra, its own venv:
scripts/test_benchmarl.sh): MAPPO and IPPO train end to end for a few hundred frames and never
send a masked slot, the per-slot distribution sums over slots, log_info reports each episode once,
and nothing imports BenchMARL unless the module is imported."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("benchmarl")

import torch  # noqa: E402
from benchmarl.experiment import Experiment, ExperimentConfig  # noqa: E402
from benchmarl.experiment.callback import Callback  # noqa: E402
from benchmarl.models import MlpConfig  # noqa: E402
from tensordict import TensorDict  # noqa: E402

from iknap_policies.learned.benchmarl import (  # noqa: E402
    IknapTask,
    SlotCategorical,
    SlotIppo,
    SlotMappo,
    ippo_config,
    mappo_config,
)

TINY = {"n_robots": 3, "n_humans": 2, "max_cycles": 20}


class MaskCheck(Callback):
    """Records, for every collected batch, the requests on masked slots (by the action and by
    the env's own counter), the requests on allowed ones and the frames."""

    def __init__(self) -> None:
        super().__init__()
        self.masked = self.env_masked = self.sent = self.frames = 0

    def on_batch_collected(self, batch) -> None:
        action, mask = batch["robot", "action"].bool(), batch["robot", "action_mask"]
        assert mask[..., 0].all()  # "send nothing" always allowed
        self.masked += int((action & ~mask[..., 1]).sum())
        self.env_masked += int(batch["next", "robot", "info", "comm_own_masked"].sum())
        self.sent += int(action.sum())
        self.frames += batch.numel()


def _config(tmp_path: Path) -> ExperimentConfig:
    config = ExperimentConfig.get_from_yaml()
    config.max_n_frames = 400
    config.on_policy_collected_frames_per_batch = 200
    config.on_policy_n_envs_per_worker = 2
    config.on_policy_n_minibatch_iters = 2
    config.on_policy_minibatch_size = 100
    config.evaluation_interval = 200
    config.evaluation_episodes = 1
    config.render = False
    config.loggers = ["csv"]
    config.create_json = False
    config.save_folder = str(tmp_path)
    return config


@pytest.mark.statistical
@pytest.mark.parametrize("algo", ["mappo", "ippo"])
def test_trains_end_to_end_and_never_sends_a_masked_slot(algo: str, tmp_path: Path) -> None:
    check = MaskCheck()
    model = MlpConfig.get_from_yaml()
    model.num_cells = [32, 32]
    algorithm = mappo_config() if algo == "mappo" else ippo_config()
    experiment = Experiment(task=IknapTask.WAREHOUSE.get_task(TINY), algorithm_config=algorithm,
                            model_config=model, critic_model_config=model, seed=0,
                            config=_config(tmp_path), callbacks=[check])
    assert isinstance(experiment.algorithm, SlotMappo if algo == "mappo" else SlotIppo)
    before = [p.detach().clone() for p in experiment.policy.parameters()]
    experiment.run()
    assert check.frames == experiment.total_frames == 400
    assert check.masked == check.env_masked == 0  # masks honoured, as the env counted too
    assert check.sent > 0  # it does send on allowed slots
    after = list(experiment.policy.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(before, after, strict=True))  # trained
    # the episode metrics are logged once per ended episode, not diluted over frames
    scalars = Path(experiment.folder_name) / Path(experiment.folder_name).name / "scalars"
    rows = (scalars / "collection_robot_info_episodes_ended.csv").read_text().split()
    assert [float(r.split(",")[1]) for r in rows] == [10.0, 10.0]  # 2 envs x 100 / 20 cycles
    sim_time = (scalars / "collection_robot_info_episode_sim_time.csv").read_text().split()
    assert all(math.isclose(float(r.split(",")[1]), 4.0, rel_tol=1e-6) for r in sim_time)


def test_slot_categorical_sums_over_slots_and_never_samples_a_masked_value() -> None:
    torch.manual_seed(0)
    logits = torch.randn(200, 3, 4, 2)  # [batch, n, k, 2]
    mask = torch.ones(200, 3, 4, 2, dtype=torch.bool)
    mask[..., 1, 1] = False  # slot 1 may not be sent
    dist = SlotCategorical(logits=logits, mask=mask)
    sample = dist.sample()
    assert sample.shape == (200, 3, 4) and not sample[..., 1].any() and sample.any()
    per_slot = dist.base_dist.log_prob(sample)
    assert dist.log_prob(sample).shape == (200, 3)
    assert torch.allclose(dist.log_prob(sample), per_slot.sum(-1))
    assert torch.allclose(dist.entropy(), dist.base_dist.entropy().sum(-1))
    assert (dist.base_dist.entropy()[..., 1] == 0).all()  # a forced slot carries no entropy
    assert not dist.deterministic_sample[..., 1].any()


def test_log_info_reports_each_ended_episode_once() -> None:
    task = IknapTask.WAREHOUSE.get_task(TINY)
    done = torch.zeros(2, 6, 1, dtype=torch.bool)
    done[0, 2] = done[0, 5] = done[1, 4] = True  # three episodes end
    span = torch.zeros(2, 6, 3, 1)
    span[0, 2], span[0, 5], span[1, 4] = 10.0, float("nan"), 20.0  # the second timed out
    coll = torch.zeros(2, 6, 3, 1)
    coll[0, 2], coll[0, 5], coll[1, 4] = 1.0, 2.0, 6.0
    info = TensorDict({"episode_makespan": span, "episode_collisions": coll,
                       "comm_delivered": torch.ones(2, 6, 3, 1)}, batch_size=(2, 6, 3))
    batch = TensorDict({"next": {"done": done, "robot": {"info": info}}}, batch_size=(2, 6))
    out = task.log_info(batch)
    prefix = "collection/robot/info/"
    assert out == {prefix + "episodes_ended": 3.0, prefix + "episode_makespan": 15.0,
                   prefix + "episode_collisions": 3.0}  # per-cycle counters left to BenchMARL
    assert task.log_info(batch.apply(lambda x: x * 0 if x.dtype == torch.bool else x)) == {}


def test_task_config_is_checked_and_actions_are_discrete() -> None:
    with pytest.raises(ValueError, match="unknown config key 'n_robot'"):
        IknapTask.WAREHOUSE.get_task({"n_robot": 3})
    task = IknapTask.WAREHOUSE.get_task(TINY)
    assert task.max_steps(None) == 20
    assert task.supports_discrete_actions() and not task.supports_continuous_actions()
    with pytest.raises(ValueError, match="continuous_actions = True"):
        task.get_env_fun(1, True, 0, "cpu")
    assert IknapTask.WAREHOUSE.get_from_yaml().env_config.n_robots == 12  # the default scenario


def test_nothing_imports_benchmarl_unless_the_module_is_imported() -> None:
    code = ("import sys, iknap_env, iknap_env.wrappers, iknap_policies, iknap_policies.learned, "
            "iknap_bench, iknap_bench.run; assert 'benchmarl' not in sys.modules, 'imported'")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
