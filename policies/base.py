"""The selector protocol, action-layout helpers and the per-agent policy adapter.

Two kinds of communication policy run in the benchmark:

* a **selector** (centralized, paper Sec. IV) reads the infrastructure's snapshot
  (``env.unwrapped.uplink()``) and returns ``selection``: ``bool[n, n, m]``,
  ``selection[a, b, h]`` = send robot a's fresh observation of human h to robot b;
* an **agent policy** (decentralized, SB3 ``predict`` style) maps *one* agent's observation
  to its action. :class:`AgentPolicySelector` wraps one so it runs like a selector.

Action layout (fixed by the env): agent ``robot_a`` acts with ``MultiBinary((n - 1) * m)``;
slot ``r * m + h`` requests sending its observation of human h to receiver b, where
``r = b`` for ``b < a`` and ``r = b - 1`` for ``b > a`` (the other robots in increasing order).
:func:`to_actions` and :func:`from_actions` convert between the two forms.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any, Protocol, runtime_checkable

import numpy as np

from iknap_env import Uplink, action_to_requests, agent_name, requests_to_actions

__all__ = [
    "AgentPolicy",
    "AgentPolicySelector",
    "MaskedRandomAgentPolicy",
    "Selector",
    "agent_name",
    "from_actions",
    "to_actions",
]


@runtime_checkable
class Selector(Protocol):
    """A centralized communication selector.

    ``reset(seed)`` starts an episode (reseeds its RNG when ``seed`` is not None; with None the
    stream continues, as Gymnasium's ``reset``). ``select(uplink)`` returns ``bool[n, n, m]``.
    Implementations expose ``name`` (a label for tables) and ``last_ms`` (wall time of the last
    ``select`` call, utilities included).
    """

    name: str
    last_ms: float

    def reset(self, seed: int | None = None) -> None: ...

    def select(self, uplink: Uplink) -> np.ndarray: ...


@runtime_checkable
class AgentPolicy(Protocol):
    """A per-agent policy in SB3 ``PolicyPredictor`` style (one observation in, one action out)."""

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]: ...


# ---------------------------------------------------------------------------
# action layout
# ---------------------------------------------------------------------------

def _possible_agents(env: Any) -> list[str]:
    base = getattr(env, "unwrapped", env)
    agents = getattr(base, "possible_agents", None)
    if agents is None:
        agents = getattr(env, "possible_agents", None)
    if agents is None:
        raise ValueError(f"{type(env).__name__} has no possible_agents (is it an iknap_env env?)")
    return list(agents)


def to_actions(selection: np.ndarray, env: Any) -> dict[str, np.ndarray]:
    """Turn ``selection`` (``bool[n, n, m]``) into the env's actions dict.

    ``env`` is the ParallelEnv or any wrapper around it (``env.unwrapped.possible_agents``
    gives the order ``robot_0 ... robot_{n-1}``). The diagonal ``selection[a, a]`` is
    ignored. Each action is an ``int8`` vector of length ``(n - 1) * m`` in the slot layout of
    the module docstring: ``iknap_env.requests_to_actions``, the one implementation.
    """
    agents = _possible_agents(env)
    sel = np.asarray(selection, dtype=bool)
    n = len(agents)
    if sel.ndim != 3 or sel.shape[0] != n or sel.shape[1] != n:
        raise ValueError(f"selection must have shape (n, n, m) with n = {n}, got {sel.shape}")
    return requests_to_actions(sel, agents)


def from_actions(actions: Mapping[str, Any], n: int, m: int) -> np.ndarray:
    """Inverse of :func:`to_actions`: actions dict (keys ``robot_a``) -> ``bool[n, n, m]``
    (``iknap_env.action_to_requests``, the one implementation: the env reads actions so).

    Missing agents send nothing. Raises ValueError for unknown agent names, wrong lengths or
    values other than 0/1.
    """
    return action_to_requests(actions, n, m)


# ---------------------------------------------------------------------------
# per-agent policies
# ---------------------------------------------------------------------------


def _mask_of(observation: Any) -> np.ndarray:
    if isinstance(observation, Mapping) and "action_mask" in observation:
        return np.asarray(observation["action_mask"]).reshape(-1) != 0
    raise ValueError(
        "this policy needs a Dict observation with an 'action_mask' entry (the env's default, "
        "flat_observation=False); got " + type(observation).__name__
    )


class MaskedRandomAgentPolicy:
    """Requests each slot its ``action_mask`` allows with probability ``p`` (a per-agent
    random-pairwise baseline, and the template of a per-agent policy).

    ``predict`` follows SB3: ``(action, state)``; ``state`` is passed through unchanged. The
    policy is random by design: ``deterministic`` is accepted for API compatibility and
    ignored; reproducibility comes from ``reset(seed)`` (``numpy.random.default_rng``).
    """

    name = "masked random (per agent)"

    def __init__(self, p: float = 0.5, seed: int | None = None) -> None:
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"p must be in [0, 1], got {p!r}")
        self.p = float(p)
        self.rng = np.random.default_rng(seed)

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self.rng = np.random.default_rng(seed)

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        mask = _mask_of(observation)
        action = mask & (self.rng.random(mask.shape[0]) < self.p)
        return action.astype(np.int8), state


class AgentPolicySelector:
    """Runs per-agent policies like a selector.

    Usage in an episode loop (this is what the benchmark does)::

        sel = AgentPolicySelector(policy)            # one shared policy, or {agent: policy}
        obs, infos = env.reset(seed=s); sel.reset(seed=s); sel.observe(obs, episode_start=True)
        while env.agents:
            selection = sel.select(env.unwrapped.uplink())
            obs, rew, term, trunc, infos = env.step(to_actions(selection, env))
            sel.observe(obs)

    ``select`` calls ``predict(observation, state, episode_start, deterministic)`` for every
    agent on the observations last given to :meth:`observe` (the uplink only supplies ``n`` and
    ``m``), keeps each agent's recurrent ``state``, and returns the selection built with
    :func:`from_actions`. ``needs_observations`` tells a runner to call :meth:`observe`.
    """

    needs_observations = True

    def __init__(
        self,
        policy: AgentPolicy | Mapping[str, AgentPolicy],
        *,
        deterministic: bool = True,
        name: str | None = None,
    ) -> None:
        self.policy = policy
        self.deterministic = bool(deterministic)
        self.name = name or getattr(policy, "name", type(policy).__name__)
        self.last_ms = 0.0
        self._obs: Mapping[str, Any] | None = None
        self._state: dict[str, Any] = {}
        self._start: dict[str, bool] = {}

    def _policy_for(self, agent: str) -> AgentPolicy:
        if isinstance(self.policy, Mapping):
            if agent not in self.policy:
                raise ValueError(f"no policy for agent {agent!r}; have {sorted(self.policy)}")
            return self.policy[agent]
        return self.policy

    def reset(self, seed: int | None = None) -> None:
        policies = self.policy.values() if isinstance(self.policy, Mapping) else [self.policy]
        for i, pol in enumerate(policies):
            reset = getattr(pol, "reset", None)
            if callable(reset):
                reset(None if seed is None else seed + i)
        self._obs = None
        self._state = {}
        self._start = {}

    def observe(self, observations: Mapping[str, Any], episode_start: bool = False) -> None:
        """Store the env's observations dict for the next :meth:`select`."""
        self._obs = observations
        for agent in observations:
            if episode_start or agent not in self._start:
                self._start[agent] = True
                self._state[agent] = None

    def act(self, observations: Mapping[str, Any]) -> dict[str, np.ndarray]:
        """One ``predict`` per agent -> the actions dict."""
        actions: dict[str, np.ndarray] = {}
        for agent, obs in observations.items():
            action, state = self._policy_for(agent).predict(
                obs, self._state.get(agent), np.array([self._start.get(agent, True)]),
                self.deterministic)
            actions[agent] = np.asarray(action).reshape(-1)
            self._state[agent] = state
            self._start[agent] = False
        return actions

    def select(self, uplink: Uplink) -> np.ndarray:
        if self._obs is None:
            raise ValueError("AgentPolicySelector.select needs observe(observations) first")
        t0 = time.perf_counter()
        selection = from_actions(self.act(self._obs), uplink.n, uplink.m)
        self.last_ms = (time.perf_counter() - t0) * 1e3
        return selection
