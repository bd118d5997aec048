"""The PettingZoo ParallelEnv adapter around :class:`~iknap_env.simulation.Simulation`.

This module only orchestrates: spaces, action validation, reset/step, infos and the render hook.
Physics, perception, navigation and the channel live in the RL-free simulation core.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import gymnasium
import numpy as np
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from iknap_env.comm.channel import budget_ok
from iknap_env.comm.uplink import Uplink
from iknap_env.config import ENV_NAME, EnvConfig
from iknap_env.observations import (
    ObsScales,
    action_to_requests,
    agent_index,
    agent_name,
    build_state,
    observation_bounds,
    observation_layout,
    observations_and_masks,
    requests_and_counts,
    requests_to_actions,
    state_bounds,
)
from iknap_env.rewards import (
    component_names,
    credit_components,
    individual_components,
    reward_components,
    total_reward,
)
from iknap_env.sim.layout import PlacementError
from iknap_env.simulation import Simulation

__all__ = [
    "WarehouseEnv",
    "agent_name",
    "agent_index",
    "action_to_requests",
    "requests_to_actions",
    "coerce_config",
    "COMM_INFO_KEYS",
]

#: The system-wide keys of ``infos[agent]["comm"]`` (this cycle), before the per-agent ones.
COMM_INFO_KEYS: tuple[str, ...] = ("requested", "masked", "admitted", "dropped", "delivered",
                                   "bandwidth_used", "bandwidth_budget")


# ---------------------------------------------------------------------------- helpers
def coerce_config(config: EnvConfig | Mapping[str, Any] | None = None,
                  **overrides: Any) -> EnvConfig:
    """An EnvConfig from a config, a (nested or flat) dict or None, plus flat/dotted overrides."""
    if config is None:
        return EnvConfig.from_dict(None, **overrides)
    if isinstance(config, EnvConfig):
        return config.replace(**overrides) if overrides else config.validate()
    if isinstance(config, Mapping):
        return EnvConfig.from_dict(dict(config), **overrides)
    raise ValueError(f"config = {config!r} is not allowed; allowed: an EnvConfig, a dict or None")


class _NoSlots(gymnasium.spaces.MultiBinary):
    """A MultiBinary with zero slots (n = 1 robot or m = 0 humans): gymnasium refuses n = 0."""

    def __init__(self, seed: int | np.random.Generator | None = None):
        gymnasium.spaces.Space.__init__(self, (0,), np.int8, seed)
        self.n = 0


def _multibinary(k: int) -> gymnasium.spaces.MultiBinary:
    return gymnasium.spaces.MultiBinary(k) if k > 0 else _NoSlots()


def _plain(value: Any) -> Any:
    """numpy scalars as Python numbers (for infos and CSV rows)."""
    return value.item() if isinstance(value, np.generic) else value


# ---------------------------------------------------------------------------- env
class WarehouseEnv(ParallelEnv):
    """Bandwidth-constrained observation sharing in a multi-robot warehouse (iKnap).

    ## Description
    ``n`` robots drive to their goals through a warehouse of shelves and walls (pymunk physics,
    A* paths, a belief-based avoidance controller) among ``m`` human workers moved by a crowd
    model. Each robot sees the humans in its line of sight with distance-dependent noise and
    keeps a Gaussian belief per human. What the agents decide is **communication**: in every
    cycle each robot chooses which of its fresh observations to send to which teammate, under a
    per-cycle bandwidth budget B. Better-informed robots drive faster and collide less.
    One ``step()`` is one communication cycle of ``1 / comm_hz`` seconds.

    ## Agents
    ``robot_0 ... robot_{n-1}``; all present for the whole episode (a robot at its goal stays
    as a sender and a receiver). After the last step ``agents`` is ``[]``.

    ## Action Space
    ``MultiBinary((n-1)*m)`` per agent. Slot ``r*m + h`` = 1 asks to send this robot's fresh
    observation of human ``h`` to the ``r``-th other robot ``b`` (others in increasing order:
    ``b < a -> r = b``, ``b > a -> r = b - 1``). Bool, int or 0.0/1.0-float vectors and lists
    are accepted; anything else raises ``ValueError``. Requests on masked slots (no fresh
    observation) are ignored and counted (``infos[agent]["comm"]["masked"]``). If all requests
    together exceed B the infrastructure admits them in a seeded random order and drops the
    overflow. :func:`action_to_requests` / :func:`requests_to_actions` convert to and from the
    ``bool[n, n, m]`` selection of a centralized selector (which reads ``env.uplink()``).
    With n = 1 or m = 0 the space has zero slots.

    ## Observation Space
    ``Dict(observation=Box(D,) float32, action_mask=Box((n-1)*m,) int8)``;
    ``action_mask[r*m + h] = 1`` iff the robot holds a fresh observation of human h. With
    ``flat_observation=True``: one ``Box(D + (n-1)*m,) float32`` (the mask appended).
    ``D = 10 + 7(n-1) + 9m + (n-1)m``; fields, stored field-major so that each is one slice
    (:func:`iknap_env.observations.observation_layout` gives ``(name, start, stop)``):

    * ``self.{x, y, cos, sin, speed, goal_dx, goal_dy, progress, at_goal, time}`` — own pose
      (x/W, y/H), speed/v_max, goal offset / L (L = max(W, H)), path progress fraction, at-goal
      flag, time / max_time_s;
    * ``robots.{dx, dy, vx, vy, cos, sin, at_goal}`` × (n-1) — other robots (receiver order);
    * ``humans.{has, fresh, dx, dy, vx, vy, log_sp, log_sv, age}`` × m — own belief about each
      human: has-information flag, fresh own observation flag, mean offset / L, mean velocity /
      v_h, ln σ_pos / 5, ln σ_vel / 5, min(age, 10 s) / 10 s;
    * ``slot_cost`` × (n-1)m — message cost β of each slot / β_max.

    Built from the uplink only (no ground truth); clipped to documented bounds. ``state()``
    returns the centralized-critic state (``9n + 4m + 1`` float32, true human positions; layout
    :func:`iknap_env.observations.state_layout`).

    ## Rewards
    ``reward.mode = "individual"``: each robot gets its own time, collision, goal and comm
    terms (:func:`iknap_env.rewards.individual_components`); ``"credit"``: those, the
    collision term scaled by ``reward.credit_collision_scale``, plus a ``credit`` component
    for the belief error its delivered messages removed near their receivers' paths
    (:func:`iknap_env.rewards.credit_components`). By default (``"team"``) a team
    reward, the same for every agent: the sum of the weighted components in
    ``infos[agent]["reward_components"]`` (:mod:`iknap_env.rewards`): ``time`` (reward.time ·
    cycle_s · share of robots still driving), ``collision`` (reward.collision per collision:
    a contact while the robot moves), ``goal`` (reward.goal · share of robots that arrived this
    cycle; lifelong: per task completed), ``comm`` (reward.comm per bandwidth unit admitted
    by the channel this cycle).

    ## Starting State
    A random layout (shelf rows, cross-aisles, ``n_walls`` interior walls), robots with reachable
    goals at least ``min_goal_distance`` away, humans at random free positions; all drawn from
    the env's generator ``np_random`` (seeded by ``reset(seed=...)``).

    ## Episode End
    One-shot scenarios (``v0``, ``v1``, ``paper``): termination (all agents) when every robot
    is at its goal. Lifelong scenarios (``lifelong``): a robot that completes a task gets the
    next one, so the episode never terminates and always runs its full duration. Truncation
    (all agents) after
    ``max_cycles = ceil(max_time_s / cycle_s)`` cycles (``parallel_env(max_cycles=N)`` sets
    ``max_time_s = N * cycle_s``: PettingZoo's name for the same cap). At the last step
    ``infos[agent]["episode"]`` holds the episode metrics (makespan, collisions, messages, ...).

    ## Infos (every step)
    ``infos[agent]["comm"]``: ``requested, masked, admitted, dropped, delivered, bandwidth_used,
    bandwidth_budget`` (system-wide this cycle: ``bandwidth_used`` is this cycle's admitted cost,
    ``bandwidth_budget`` is B, the config's ``comm.bandwidth`` and the uplink's ``bandwidth``;
    the episode metric ``bandwidth_used`` is the sum over cycles) and ``own_requested,
    own_masked`` (this agent's);
    ``infos[agent]["reward_components"]``. Reset infos carry the same keys (zero counts, zero
    components, the budget), so wrappers that infer an info spec from the reset keep them.

    ## Arguments
    ``parallel_env(config=None, *, render_mode=None, **overrides)``: ``config`` an
    :class:`EnvConfig`, a dict or None; ``scenario="paper"`` (a name of
    ``iknap_env.scenarios.available()``) starts from that scenario's config, the other
    overrides change it; overrides are flat names (``n_robots, n_humans, n_walls,
    noise_alpha, latency_s, comm_hz, bandwidth, horizon_s, max_time_s`` or ``max_cycles``,
    ``flat_observation, debug``) or dotted ones (``"comm.beta_dist"``). ``debug=True`` checks
    invariants every cycle. ``render_mode`` is ``None``, ``"rgb_array"`` or ``"human"``.

    ## Version History
    * 0.3.0: scenarios (``scenario=``: v0, v1, paper, lifelong); task metrics (throughput,
      mean task time, collisions per hour) in the episode infos; registered as
      ``iknap_warehouse_v1``, after the default scenario v1.
    * v0: initial release.
    """

    metadata: dict[str, Any] = {
        "name": ENV_NAME,
        "render_modes": ["human", "rgb_array"],
        "render_fps": 5,
        "is_parallelizable": True,
    }

    def __init__(self, config: EnvConfig | Mapping[str, Any] | None = None,
                 render_mode: str | None = None, **overrides: Any):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode = {render_mode!r} is not allowed; allowed: None or "
                             f"one of {self.metadata['render_modes']}")
        if render_mode is not None:  # fail here, naming the extra, not at the first render()
            from iknap_env.render import require_pygame

            require_pygame()
        self.config: EnvConfig = coerce_config(config, **overrides)
        self.render_mode = render_mode
        cfg = self.config
        self.n, self.m = cfg.n_robots, cfg.n_humans
        self.n_slots = (self.n - 1) * self.m
        self.possible_agents = [agent_name(i) for i in range(self.n)]
        self.agents: list[str] = []
        self.sim = Simulation(cfg)
        self.np_random: np.random.Generator | None = None
        self.np_random_seed: int | None = None
        self._scales: ObsScales | None = None
        self._cycles = 0
        self._last_cycle: dict[str, Any] | None = None
        self._renderer: Any = None
        # spaces: one object per agent, built once
        low, high = observation_bounds(self.n, self.m, flat=cfg.flat_observation)
        flat_obs = gymnasium.spaces.Box(low, high, dtype=np.float32)
        if cfg.flat_observation:
            obs_space: gymnasium.Space = flat_obs
        else:
            olow, ohigh = observation_bounds(self.n, self.m)
            obs_space = gymnasium.spaces.Dict({
                "observation": gymnasium.spaces.Box(olow, ohigh, dtype=np.float32),
                "action_mask": gymnasium.spaces.Box(0, 1, (self.n_slots,), dtype=np.int8),
            })
        self.observation_spaces = {a: obs_space for a in self.possible_agents}
        self.action_spaces = {a: _multibinary(self.n_slots) for a in self.possible_agents}
        slow, shigh = state_bounds(self.n, self.m)
        self.state_space = gymnasium.spaces.Box(slow, shigh, dtype=np.float32)

    # -- spaces
    def observation_space(self, agent: str) -> gymnasium.Space:
        agent_index(agent, self.n)
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.Space:
        agent_index(agent, self.n)
        return self.action_spaces[agent]

    def observation_layout(self) -> list[tuple[str, int, int]]:
        """``(name, start, stop)`` of the observation vector (see the class docstring)."""
        return observation_layout(self.n, self.m, flat=self.config.flat_observation)

    # -- episode
    def reset(self, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[dict[str, Any], dict[str, dict]]:
        """Start an episode. ``seed`` reseeds the env's generator (only when given, or at the
        first reset); ``options`` is accepted for API compatibility and unused."""
        if seed is not None or self.np_random is None:
            self.np_random, self.np_random_seed = seeding.np_random(seed)
        try:
            self.sim.reset(self.np_random)
        except PlacementError as e:  # only this one is about the counts and the warehouse
            c = self.config
            raise PlacementError(
                f"cannot set up an episode with n_robots={c.n_robots}, n_humans={c.n_humans}, "
                f"n_walls={c.world.n_walls} in a {c.world.width} x {c.world.height} m warehouse: "
                f"{e}") from e
        layout = self.sim.layout
        assert layout is not None
        self._scales = ObsScales.from_config(self.config, layout.width, layout.height)
        self._cycles = 0
        self._last_cycle = None
        self.agents = self.possible_agents[:]
        observations = self._observe()  # debug: raises on a non-finite raw value
        if self.render_mode == "human":
            self.render()
        return observations, self._reset_infos()

    def _reset_infos(self) -> dict[str, dict[str, Any]]:
        """Reset infos with the same keys as a step's (zero counts, zero reward components):
        wrappers that infer an info spec from the reset (TorchRL) then keep every step info."""
        comm: dict[str, Any] = dict.fromkeys(COMM_INFO_KEYS, 0)
        comm.update(bandwidth_used=0.0, bandwidth_budget=float(self.sim.uplink.bandwidth))
        comm.update(own_requested=0, own_masked=0)
        zeros = dict.fromkeys(component_names(self.config), 0.0)
        return {agent: {"comm": dict(comm), "reward_components": dict(zeros)}
                for agent in self.agents}

    def step(self, actions: Mapping[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """One communication cycle: validate the actions, run the cycle, observe, reward."""
        if not self.agents:
            raise RuntimeError("step() called on a finished (or never reset) episode; "
                               "call reset() first")
        cfg = self.config
        # the requests and, per sender, what it requested and what was masked (no fresh
        # observation to send)
        requests, own_requested, own_masked = requests_and_counts(actions, self.n, self.m,
                                                                  self.sim.uplink.fresh)

        cycle = self.sim.cycle(requests)
        self._cycles += 1
        self._last_cycle = cycle

        terminated = self.sim.done
        truncated = not terminated and self._cycles >= cfg.max_cycles
        observations = self._observe()
        components = reward_components(cycle, cfg)
        reward = total_reward(components)
        comm = {key: _plain(cycle[key]) for key in COMM_INFO_KEYS}
        agents = self.agents
        infos: dict[str, dict[str, Any]] = {
            agent: {"comm": {**comm, "own_requested": req, "own_masked": masked},
                    "reward_components": components.copy()}
            for agent, req, masked in zip(agents, own_requested, own_masked, strict=True)}
        if cfg.reward.mode != "team":
            own = (individual_components(cycle, cfg) if cfg.reward.mode == "individual"
                   else credit_components(cycle, cfg))
            for agent, parts in zip(agents, own, strict=True):
                infos[agent]["reward_components"] = parts
            rewards = {agent: total_reward(parts) for agent, parts in zip(agents, own,
                                                                          strict=True)}
        else:
            rewards = dict.fromkeys(agents, reward)
        if cfg.debug:
            self._check_invariants(cycle, reward)
        if terminated or truncated:
            metrics = {k: _plain(v) for k, v in self.sim.metrics(truncated).items()}
            for agent in agents:
                infos[agent]["episode"] = dict(metrics)
        terminations = dict.fromkeys(agents, terminated)
        truncations = dict.fromkeys(agents, truncated)
        if terminated or truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def _observe(self) -> dict[str, Any]:
        assert self._scales is not None
        up = self.sim.uplink
        flat = self.config.flat_observation
        obs, mask = observations_and_masks(up, self._scales, strict=self.config.debug, flat=flat)
        if flat:
            return dict(zip(self.possible_agents, obs, strict=True))
        return {agent: {"observation": o, "action_mask": k}
                for agent, o, k in zip(self.possible_agents, obs, mask, strict=True)}

    # -- centralized access
    def state(self) -> np.ndarray:
        """Global state for a centralized critic (true positions; see ``state_layout``)."""
        if self._scales is None:
            raise RuntimeError("state() called before reset()")
        return build_state(self.sim, self._scales)

    def uplink(self) -> Uplink:
        """What the infrastructure knows this cycle (no ground truth): read by selectors."""
        return self.sim.uplink

    @property
    def cycles(self) -> int:
        """Communication cycles run in this episode."""
        return self._cycles

    @property
    def last_cycle(self) -> dict[str, Any] | None:
        """The stats dict of the latest ``Simulation.cycle`` (None right after reset)."""
        return self._last_cycle

    # -- debug invariants
    def _check_invariants(self, cycle: Mapping[str, Any], reward: float) -> None:
        used, budget = float(cycle["bandwidth_used"]), float(cycle["bandwidth_budget"])
        if not budget_ok(used, budget):
            raise RuntimeError(f"debug: bandwidth used {used} exceeds the budget {budget} in "
                               f"cycle {self._cycles} (t = {self.sim.t:.2f} s)")
        if self.sim.stats.budget_violations:
            raise RuntimeError(f"debug: {self.sim.stats.budget_violations} budget violations "
                               f"recorded by the simulation")
        if not math.isfinite(reward):
            raise RuntimeError(f"debug: reward {reward} is not finite in cycle {self._cycles}")
        up = self.sim.uplink
        for name in ("robot_pos", "robot_vel", "belief_mean", "belief_cov", "costs"):
            arr = getattr(up, name)
            if not np.all(np.isfinite(arr)):
                raise RuntimeError(f"debug: uplink.{name} holds NaN/inf in cycle {self._cycles}")

    # -- rendering
    def render(self) -> np.ndarray | None:
        """``rgb_array``: an H x W x 3 uint8 frame; ``human``: draw to a window (None)."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; pass "
                                  "render_mode='rgb_array' or 'human' to parallel_env()")
            return None
        if self.sim.layout is None:
            raise RuntimeError("render() called before reset()")
        if self._renderer is None:
            from iknap_env.render import Renderer

            self._renderer = Renderer(self.config)
        delivered = bool(self._last_cycle and self._last_cycle["delivered"])
        if self.render_mode == "rgb_array":
            return self._renderer.rgb_array(self.sim, delivered)
        self._renderer.show(self.sim, delivered, fps=self.config.comm.comm_hz)
        return None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
