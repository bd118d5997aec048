"""BenchMARL on the iKnap env: a task, and MAPPO / IPPO with a per-slot masked actor.

Needs the ``benchmarl`` extra in a venv of its own (``pip install "torch==2.13.0"``, then
``pip install -e ".[benchmarl]"``): benchmarl 1.5.2 needs torchrl >= 0.10, < 0.12 and the
``torchrl`` extra pins 0.15. Nothing imports this module unless you do; importing it imports
BenchMARL. The recipe is in docs/benchmarl.md.

What BenchMARL needs that its stock parts do not give:

* :class:`IknapTaskClass` (also :attr:`IknapTask.WAREHOUSE`): the task. Its env is
  :func:`iknap_env.wrappers.torchrl_env` with ``return_state=True`` (MAPPO's centralised critic
  reads ``"state"``), one group ``"robot"``, discrete actions only;
* the actor: each robot chooses send / don't send on each of its k slots, so the action is
  ``("robot", "action")`` [n, k] with the per-value mask ``("robot", "action_mask")`` [n, k, 2].
  BenchMARL's models refuse a [n, k, 2] logits spec ("the second to last spec dimension should
  be the number of agents"), so :class:`SlotMappo` / :class:`SlotIppo` build the model for
  [n, 2k] logits and reshape them to [n, k, 2];
* the distribution: :class:`SlotCategorical`, one masked categorical per slot whose
  log-probability and entropy are summed over the k slots (a robot's action is one joint choice;
  else the PPO loss meets [B, n, k] log-probabilities against [B, n, 1] advantages). A masked slot
  has probability 0 of being sent;
* :meth:`IknapTaskClass.log_info`: BenchMARL logs ``collection/robot/info/<key>`` as a mean over
  every frame of a batch, which dilutes the episode metrics (zero until an episode's last
  step); this reports each metric once per episode that ended in the batch, under the same keys.

Use :func:`mappo_config` / :func:`ippo_config` (BenchMARL's own defaults from its yaml, with your
overrides) and :meth:`IknapTask.get_task` in a BenchMARL ``Experiment``.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from typing import Any

try:
    import torch
    from benchmarl.algorithms import Ippo, IppoConfig, Mappo, MappoConfig
    from benchmarl.algorithms.common import AlgorithmConfig
    from benchmarl.environments.common import Task, TaskClass
    from benchmarl.models.common import ModelConfig
    from tensordict import TensorDictBase
    from tensordict.nn import TensorDictModule, TensorDictSequential
    from torch import distributions as D
    from torchrl.data import Composite, Unbounded
    from torchrl.envs import EnvBase
    from torchrl.modules import MaskedCategorical, ProbabilisticActor
except ImportError as e:
    raise ImportError(
        f"iknap_policies.learned.benchmarl needs BenchMARL 1.5.2 ({e}): pip install "
        f'"torch==2.13.0", then pip install -e ".[benchmarl]", in a venv without the torchrl '
        f"extra (bash scripts/test_benchmarl.sh makes one: .venv-benchmarl)") from e

from iknap_env.config import ENV_NAME
from iknap_env.env import coerce_config
from iknap_env.wrappers.torchrl import torchrl_env

__all__ = ["GROUP", "IknapTask", "IknapTaskClass", "SlotCategorical", "SlotIppo",
           "SlotIppoConfig", "SlotMappo", "SlotMappoConfig", "ippo_config", "mappo_config"]

#: the TorchRL adapter's one agent group
GROUP = "robot"


# ---------------------------------------------------------------------------- the task
class IknapTaskClass(TaskClass):
    """The iKnap warehouse as a BenchMARL task. ``config``: the env config as a flat or nested
    dict (``{"n_robots": 4, "n_humans": 6, "max_cycles": 50}``; ``{}`` = the default scenario),
    checked when the task is made."""

    def __init__(self, name: str, config: dict[str, Any] | None):
        super().__init__(name, dict(config or {}))
        self.env_config = coerce_config(self.config)  # ValueError naming a bad key or value

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None,
                    device: Any) -> Callable[[], EnvBase]:
        if continuous_actions:
            raise ValueError("continuous_actions = True is not allowed; the iKnap env's actions "
                             "are discrete (send / don't send per slot): allowed: False")
        config = copy.deepcopy(self.config)
        # not vectorised: BenchMARL wraps it in a SerialEnv of num_envs copies
        return lambda: torchrl_env(config, seed=seed, return_state=True, device=device)

    def supports_continuous_actions(self) -> bool:
        return False

    def supports_discrete_actions(self) -> bool:
        return True

    def has_render(self, env: EnvBase) -> bool:
        return False  # no video: BenchMARL's video path needs torchvision

    def max_steps(self, env: EnvBase) -> int:
        return self.env_config.max_cycles

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return env.group_map

    def _only(self, env: EnvBase, keep: str) -> Composite:
        """The observation spec with only ``keep`` left in the group (and no ``"state"``)."""
        spec = env.observation_spec.clone()
        for group in self.group_map(env):
            for key in list(spec[group].keys()):
                if key != keep:
                    del spec[group][key]
        if "state" in spec.keys():
            del spec["state"]
        return spec

    def observation_spec(self, env: EnvBase) -> Composite:
        return self._only(env, "observation")

    def info_spec(self, env: EnvBase) -> Composite | None:
        return self._only(env, "info")

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        return self._only(env, "action_mask")

    def state_spec(self, env: EnvBase) -> Composite | None:
        return Composite({"state": env.observation_spec["state"].clone()})

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec

    @staticmethod
    def env_name() -> str:
        return "iknap"

    @staticmethod
    def log_info(batch: TensorDictBase) -> dict[str, float]:
        """Each ``episode_<metric>`` once per episode that ended in ``batch`` (its value at the
        episode's last step, where the env writes it; NaN values — the makespan of an episode that
        timed out, which ``episode_timeout`` counts — left out of the mean), under BenchMARL's key
        ``collection/robot/info/episode_<metric>`` so that it replaces the diluted per-frame
        mean; ``episodes_ended`` the count. Nothing when no episode ended."""
        ended = batch.get(("next", "done")).squeeze(-1)
        n_ended = int(ended.sum())
        if n_ended == 0:
            return {}
        info = batch.get(("next", GROUP, "info"))
        prefix = f"collection/{GROUP}/info"
        out: dict[str, float] = {f"{prefix}/episodes_ended": float(n_ended)}
        for key in info.keys():
            if not key.startswith("episode_"):
                continue
            # [episodes, n, ...]: the same team metric on every robot; one value per episode
            values = info.get(key)[ended].to(torch.float64).reshape(n_ended, -1).mean(-1)
            finite = values[torch.isfinite(values)]
            out[f"{prefix}/{key}"] = float(finite.mean()) if finite.numel() else math.nan
        return out


class IknapTask(Task):
    """BenchMARL's enum of this env's tasks: ``IknapTask.WAREHOUSE.get_task({"n_robots": 4})``
    (no yaml: ``get_task()`` with no config is the default scenario)."""

    WAREHOUSE = None

    @staticmethod
    def associated_class() -> type[TaskClass]:
        return IknapTaskClass

    def get_task(self, config: dict[str, Any] | None = None) -> TaskClass:
        return IknapTaskClass(name=f"{ENV_NAME}_{self.name.lower()}", config=config or {})

    def get_from_yaml(self, path: str | None = None) -> TaskClass:
        if path is None:
            return self.get_task()
        return super().get_from_yaml(path)


# ---------------------------------------------------------------------------- the actor
class SlotCategorical(D.Independent):
    """The k send / don't-send choices of one robot as one distribution: a
    :class:`~torchrl.modules.MaskedCategorical` per slot over {0, 1} (``mask`` [..., k, 2]: the
    per-value mask, a masked value has probability 0), its log-probability and entropy summed
    over the slots."""

    def __init__(self, logits: torch.Tensor, mask: torch.Tensor):
        super().__init__(MaskedCategorical(logits=logits, mask=mask), 1)

    @property
    def deterministic_sample(self) -> torch.Tensor:  # the likelier allowed value per slot
        return self.base_dist.mode


class _SlotActor:
    """The per-slot actor of :class:`SlotMappo` and :class:`SlotIppo` (mixed in before the
    BenchMARL algorithm): the model computes [n, 2k] logits, reshaped to [n, k, 2], and the
    action is drawn from :class:`SlotCategorical`. Continuous actions are refused."""

    # set by the BenchMARL algorithm this is mixed into
    action_spec: Any
    group_map: Any
    observation_spec: Any
    device: Any
    experiment_config: Any

    def _get_policy_for_loss(self, group: str, model_config: ModelConfig,
                             continuous: bool) -> TensorDictModule:
        if continuous:
            raise ValueError(f"{type(self).__name__}: continuous actions are not allowed; the "
                             f"per-slot actor is for discrete send / don't-send choices")
        spec = self.action_spec[group, "action"]
        n_agents = len(self.group_map[group])
        k, n_values = spec.shape[-1], spec.space.n
        output_spec = Composite(
            {group: Composite({"slot_logits": Unbounded(shape=(n_agents, k * n_values))},
                              shape=(n_agents,))})
        model = model_config.get_model(
            input_spec=Composite({group: self.observation_spec[group].clone().to(self.device)}),
            output_spec=output_spec, agent_group=group, input_has_agent_dim=True,
            n_agents=n_agents, centralised=False,
            share_params=self.experiment_config.share_policy_params, device=self.device,
            action_spec=self.action_spec)
        reshape = TensorDictModule(lambda flat: flat.unflatten(-1, (k, n_values)),
                                   in_keys=[(group, "slot_logits")],
                                   out_keys=[(group, "logits")])
        return ProbabilisticActor(
            module=TensorDictSequential(model, reshape), spec=spec,
            in_keys={"logits": (group, "logits"), "mask": (group, "action_mask")},
            out_keys=[(group, "action")], distribution_class=SlotCategorical,
            return_log_prob=True, log_prob_key=(group, "log_prob"))


class SlotMappo(_SlotActor, Mappo):
    """BenchMARL's MAPPO (centralised critic on ``"state"``) with the per-slot actor."""


class SlotIppo(_SlotActor, Ippo):
    """BenchMARL's IPPO (a critic per robot on its own observation) with the per-slot actor."""


class _SlotConfig:
    """An algorithm config whose algorithm is a ``Slot*`` class (``_algorithm``) and whose yaml
    defaults are its parent's (``_yaml``; BenchMARL would look for ``slotmappo.yaml``)."""

    _algorithm: type
    _yaml: str

    @classmethod
    def associated_class(cls) -> type:
        return cls._algorithm

    @classmethod
    def get_from_yaml(cls, path: str | None = None) -> Any:
        if path is None:
            return cls(**AlgorithmConfig._load_from_yaml(cls._yaml))
        return super().get_from_yaml(path)  # type: ignore[misc]  # the BenchMARL config's


class SlotMappoConfig(_SlotConfig, MappoConfig):
    """:class:`~benchmarl.algorithms.MappoConfig` for :class:`SlotMappo` (its yaml defaults are
    MAPPO's)."""

    _algorithm, _yaml = SlotMappo, "mappo"


class SlotIppoConfig(_SlotConfig, IppoConfig):
    """:class:`~benchmarl.algorithms.IppoConfig` for :class:`SlotIppo` (its yaml defaults are
    IPPO's)."""

    _algorithm, _yaml = SlotIppo, "ippo"


def mappo_config(**overrides: Any) -> SlotMappoConfig:
    """BenchMARL's MAPPO defaults (its yaml) with ``overrides``, for the per-slot actor."""
    return _replace(SlotMappoConfig.get_from_yaml(), overrides)


def ippo_config(**overrides: Any) -> SlotIppoConfig:
    """BenchMARL's IPPO defaults (its yaml) with ``overrides``, for the per-slot actor."""
    return _replace(SlotIppoConfig.get_from_yaml(), overrides)


def _replace(config: AlgorithmConfig, overrides: dict[str, Any]) -> Any:
    for key, value in overrides.items():
        if not hasattr(config, key):
            raise ValueError(f"{type(config).__name__} has no field {key!r}; allowed: "
                             f"{sorted(vars(config))}")
        setattr(config, key, value)
    return config
