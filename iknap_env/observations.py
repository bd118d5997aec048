"""Per-agent observation vectors, action masks and the global (critic) state.

Everything an agent observes is computed from the :class:`~iknap_env.comm.uplink.Uplink` — the
snapshot the robots upload each cycle, which holds no ground truth — so an observation is what
robot ``a`` knows and nothing more. Only :func:`build_state` (the centralized-critic state) reads
true positions.

Layout
------
The vector of agent ``a`` (float32, fixed size ``10 + 7(n-1) + 9m + (n-1)m`` for ``n`` robots and
``m`` humans) is a sequence of *fields*. Repeated fields are stored field-major, so every field
is one contiguous slice: ``obs[start:stop]`` of ``"humans.has"`` is the has-flag of humans
``0..m-1``; of ``"robots.dx"`` the x offsets of the other robots in receiver order ``r``
(``b < a -> r = b``, ``b > a -> r = b - 1``, the order of the action slots).
:func:`observation_layout` returns ``(name, start, stop)`` for every field. Scales (``L =
max(width, height)`` of the warehouse, ``v_max`` of the robots, ``v_h`` the humans' maximum
speed, ``β_max = β_base + β_dist·diag + β_occl``):

=================  ======  ============================================================
field              size    meaning (unit / scale)
=================  ======  ============================================================
self.x, self.y     1 each  own position / (width, height)                  [0, 1]
self.cos, .sin     1 each  own heading                                      [-1, 1]
self.speed         1       forward speed / v_max                            [-2, 2]
self.goal_dx, _dy  1 each  (goal - position) / L                            [-1, 1]
self.progress      1       path progress / path length                      [0, 1]
self.at_goal       1       1 if at its goal                                 {0, 1}
self.time          1       time / max_time_s                                [0, 1]
robots.dx, .dy     n-1     other robot's position minus own, / L            [-1, 1]
robots.vx, .vy     n-1     other robot's velocity / v_max                   [-2, 2]
robots.cos, .sin   n-1     other robot's heading                            [-1, 1]
robots.at_goal     n-1     1 if that robot is at its goal                   {0, 1}
humans.has         m       1 if the robot has any information on human h    {0, 1}
humans.fresh       m       1 if it holds a fresh own observation of h       {0, 1}
humans.dx, .dy     m       belief mean position minus own, / L (0 if !has)  [-2, 2]
humans.vx, .vy     m       belief mean velocity / v_h (0 if !has)           [-2, 2]
humans.log_sp      m       ln(σ_pos / 1 m) / 5, σ_pos = worst-axis std      [-2, 2]
humans.log_sv      m       ln(σ_vel / 1 m/s) / 5                            [-2, 2]
humans.age         m       min(age, 10 s) / 10 s (1 if no information)     [0, 1]
slot_cost          (n-1)m  β_ab / β_max of slot r·m + h (receiver b = r-th) [0, 1]
action_mask        (n-1)m  (flat mode only) 1 where the slot may be sent   {0, 1}
=================  ======  ============================================================

Every value is clipped to the range in the last column, so there is never a NaN or inf.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numba
import numpy as np

from iknap_env.comm.uplink import Uplink
from iknap_env.config import EnvConfig
from iknap_env.perception.gaussian import pos_sigma

__all__ = [
    "ObsScales",
    "SELF_FIELDS",
    "ROBOT_FIELDS",
    "HUMAN_FIELDS",
    "STATE_ROBOT_FIELDS",
    "STATE_HUMAN_FIELDS",
    "observation_layout",
    "observation_bounds",
    "observation_size",
    "state_layout",
    "state_size",
    "receivers_of",
    "AGENT_PREFIX",
    "agent_name",
    "agent_index",
    "action_to_requests",
    "requests_to_actions",
    "build_observations",
    "observations_and_masks",
    "build_action_masks",
    "build_state",
]

AGE_MAX_S = 10.0  # [s] belief ages are clipped to this
LOG_SCALE = 5.0  # ln σ is divided by this

#: (name, low, high) of the fields of each block.
SELF_FIELDS: tuple[tuple[str, float, float], ...] = (
    ("x", 0.0, 1.0), ("y", 0.0, 1.0), ("cos", -1.0, 1.0), ("sin", -1.0, 1.0),
    ("speed", -2.0, 2.0), ("goal_dx", -1.0, 1.0), ("goal_dy", -1.0, 1.0),
    ("progress", 0.0, 1.0), ("at_goal", 0.0, 1.0), ("time", 0.0, 1.0),
)
ROBOT_FIELDS: tuple[tuple[str, float, float], ...] = (
    ("dx", -1.0, 1.0), ("dy", -1.0, 1.0), ("vx", -2.0, 2.0), ("vy", -2.0, 2.0),
    ("cos", -1.0, 1.0), ("sin", -1.0, 1.0), ("at_goal", 0.0, 1.0),
)
HUMAN_FIELDS: tuple[tuple[str, float, float], ...] = (
    ("has", 0.0, 1.0), ("fresh", 0.0, 1.0), ("dx", -2.0, 2.0), ("dy", -2.0, 2.0),
    ("vx", -2.0, 2.0), ("vy", -2.0, 2.0), ("log_sp", -2.0, 2.0), ("log_sv", -2.0, 2.0),
    ("age", 0.0, 1.0),
)
#: Global state: robots and humans field-major, then time.
STATE_ROBOT_FIELDS: tuple[tuple[str, float, float], ...] = (
    ("x", 0.0, 1.0), ("y", 0.0, 1.0), ("cos", -1.0, 1.0), ("sin", -1.0, 1.0),
    ("speed", -2.0, 2.0), ("goal_x", 0.0, 1.0), ("goal_y", 0.0, 1.0), ("progress", 0.0, 1.0),
    ("at_goal", 0.0, 1.0),
)
STATE_HUMAN_FIELDS: tuple[tuple[str, float, float], ...] = (
    ("x", 0.0, 1.0), ("y", 0.0, 1.0), ("vx", -2.0, 2.0), ("vy", -2.0, 2.0),
)


@dataclass(frozen=True)
class ObsScales:
    """Normalisation constants of the observation (from the config and the layout size)."""

    width: float  # [m]
    height: float  # [m]
    v_max: float  # [m/s] robot cruise speed
    human_speed: float  # [m/s] humans' maximum speed
    cost_max: float  # largest possible pairwise message cost β
    max_time_s: float  # [s]

    @property
    def length(self) -> float:
        """[m] the position scale L = max(width, height)."""
        return max(self.width, self.height)

    @classmethod
    def from_config(cls, config: EnvConfig, width: float, height: float) -> ObsScales:
        c = config.comm
        diag = math.hypot(width, height)
        return cls(width=float(width), height=float(height), v_max=config.robots.v_max,
                   human_speed=config.humans.max_speed,
                   cost_max=c.beta_base + c.beta_dist * diag + c.beta_occl,
                   max_time_s=config.max_time_s)


# ---------------------------------------------------------------------------- layouts
def _fields_layout(n: int, m: int) -> list[tuple[str, int, float, float]]:
    """(name, size, low, high) of every field of the observation, in order."""
    out = [(f"self.{f}", 1, lo, hi) for f, lo, hi in SELF_FIELDS]
    out += [(f"robots.{f}", n - 1, lo, hi) for f, lo, hi in ROBOT_FIELDS]
    out += [(f"humans.{f}", m, lo, hi) for f, lo, hi in HUMAN_FIELDS]
    out.append(("slot_cost", (n - 1) * m, 0.0, 1.0))
    return out


def _spans(fields: list[tuple[str, int, float, float]]) -> list[tuple[str, int, int]]:
    spans, start = [], 0
    for name, size, _lo, _hi in fields:
        spans.append((name, start, start + size))
        start += size
    return spans


def observation_layout(n: int, m: int, flat: bool = False) -> list[tuple[str, int, int]]:
    """``(name, start, stop)`` of every field of the observation vector of ``n`` robots and
    ``m`` humans; with ``flat=True`` the trailing ``action_mask`` of the flat mode is included.
    Fields of size 0 (e.g. ``robots.*`` when n = 1) have ``start == stop``."""
    fields = _fields_layout(n, m)
    if flat:
        fields.append(("action_mask", (n - 1) * m, 0.0, 1.0))
    return _spans(fields)


def observation_size(n: int, m: int, flat: bool = False) -> int:
    """Length of the observation vector (``10 + 7(n-1) + 9m + (n-1)m``, plus ``(n-1)m`` flat)."""
    return observation_layout(n, m, flat)[-1][2]


@functools.lru_cache(maxsize=64)
def observation_bounds(n: int, m: int, flat: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Per-element ``(low, high)`` float32 bounds of the observation vector (cached, read-only
    arrays)."""
    fields = _fields_layout(n, m)
    if flat:
        fields.append(("action_mask", (n - 1) * m, 0.0, 1.0))
    low = np.concatenate([np.full(size, lo, np.float32) for _, size, lo, _ in fields])
    high = np.concatenate([np.full(size, hi, np.float32) for _, size, _, hi in fields])
    return _frozen(low), _frozen(high)


def _frozen(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


def _state_fields(n: int, m: int) -> list[tuple[str, int, float, float]]:
    out = [(f"robots.{f}", n, lo, hi) for f, lo, hi in STATE_ROBOT_FIELDS]
    out += [(f"humans.{f}", m, lo, hi) for f, lo, hi in STATE_HUMAN_FIELDS]
    out.append(("time", 1, 0.0, 1.0))
    return out


def state_layout(n: int, m: int) -> list[tuple[str, int, int]]:
    """``(name, start, stop)`` of the global state vector (``9n + 4m + 1`` float32): every
    robot's x/W, y/H, cos, sin, speed/v_max, goal x/W, goal y/H, progress, at_goal; every
    human's *true* x/W, y/H, vx/v_h, vy/v_h; time/max_time_s. Field-major like the observation."""
    return _spans(_state_fields(n, m))


def state_size(n: int, m: int) -> int:
    return 9 * n + 4 * m + 1


@functools.lru_cache(maxsize=64)
def state_bounds(n: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-element ``(low, high)`` float32 bounds of the state vector (cached, read-only)."""
    fields = _state_fields(n, m)
    low = np.concatenate([np.full(size, lo, np.float32) for _, size, lo, _ in fields])
    high = np.concatenate([np.full(size, hi, np.float32) for _, size, _, hi in fields])
    return _frozen(low), _frozen(high)


# ---------------------------------------------------------------------------- action layout
#: Agent names are ``AGENT_PREFIX + str(i)`` (``robot_0`` ... ``robot_{n-1}``).
AGENT_PREFIX = "robot_"


@functools.lru_cache(maxsize=64)
def receivers_of(n: int) -> np.ndarray:
    """int [n, n-1]: row a lists the receivers b != a in increasing order (slot order r)
    (cached, read-only)."""
    idx = np.arange(n)
    return _frozen(np.array([idx[idx != a] for a in range(n)], dtype=np.int64).reshape(n, n - 1))


def agent_name(i: int) -> str:
    """The PettingZoo name of robot ``i`` (``robot_i``)."""
    return f"{AGENT_PREFIX}{i}"


def agent_index(agent: Any, n: int) -> int:
    """Index of agent ``robot_i`` among ``n`` robots; ValueError naming it otherwise."""
    if isinstance(agent, str) and agent.startswith(AGENT_PREFIX):
        tail = agent[len(AGENT_PREFIX):]
        if tail.isdigit() and str(int(tail)) == tail and int(tail) < n:
            return int(tail)
    raise ValueError(f"unknown agent {agent!r}; allowed: {agent_name(0)} ... {agent_name(n - 1)}")


def _validate_action(agent: str, action: Any, slots: int) -> np.ndarray:
    """One agent's action as bool [slots]; ValueError naming the agent, the value and what is
    allowed (a 0/1 vector of shape (slots,): bool, int, or float equal to 0 or 1)."""
    allowed = (f"allowed: a 0/1 vector of shape ({slots},) — bool or integer, or floats equal "
               f"to 0.0 or 1.0 (slot r*m + h requests sending to the r-th other robot the "
               f"observation of human h)")
    if action is None:
        return np.zeros(slots, dtype=bool)
    try:
        arr = np.asarray(action)
    except Exception as e:  # ragged lists and the like
        raise ValueError(f"action of agent {agent!r} = {action!r} is not an array; "
                         f"{allowed}") from e
    if arr.shape != (slots,):
        raise ValueError(f"action of agent {agent!r} has shape {arr.shape} (value {action!r}); "
                         f"{allowed}")
    kind = arr.dtype.kind
    if kind == "b":
        return arr.copy()
    if kind in "iuf":
        binary = (arr == 0) | (arr == 1)
        if not np.all(binary):
            bad = arr[~binary]
            raise ValueError(f"action of agent {agent!r} holds values {bad[:8].tolist()} "
                             f"(dtype {arr.dtype}, value {action!r}); {allowed}")
        return arr == 1
    raise ValueError(f"action of agent {agent!r} has dtype {arr.dtype} (value {action!r}); "
                     f"{allowed}")


def action_to_requests(actions: Mapping[str, Any] | None, n: int, m: int) -> np.ndarray:
    """The agents' actions as requests bool [n, n, m] (``[a, b, h]``: send a's fresh observation
    of human h to robot b). Agent a's slot ``r*m + h`` addresses the r-th robot b != a in
    increasing order. Missing agents (and ``None`` actions) request nothing; unknown agents and
    malformed actions raise ValueError."""
    return requests_and_counts(actions, n, m, None)[0]


def requests_and_counts(actions: Mapping[str, Any] | None, n: int, m: int,
                        fresh: np.ndarray | None) -> tuple[np.ndarray, list[int], list[int]]:
    """:func:`action_to_requests` and, per sender, :func:`own_request_counts` against ``fresh``
    bool [n, m] (what the env's infos report; both lists empty when ``fresh`` is None), in one
    pass in the common case of an RL loop (stacked numpy actions): the env's ``step()``."""
    if actions is not None and not isinstance(actions, Mapping):
        raise ValueError(f"actions must be a dict {{agent: action}}, got {type(actions).__name__}"
                         f" {actions!r}")
    count = fresh is not None
    if actions:
        stacked = _stacked_actions(actions, n, (n - 1) * m)
        if stacked is not None:
            rows, vec = stacked
            requests, ok, req, masked = _scatter_actions(
                vec, rows, receivers_of(n), m, _NO_FRESH if fresh is None else fresh, count)
            if ok:
                return requests, req.tolist(), masked.tolist()
    # the per-agent path: any input it accepts, and the error messages
    requests = np.zeros((n, n, m), dtype=bool)
    recv = receivers_of(n)
    for agent, action in (actions or {}).items():
        a = agent_index(agent, n)
        vec = _validate_action(agent, action, (n - 1) * m)
        requests[a, recv[a], :] = vec.reshape(n - 1, m)
    if not count:
        return requests, [], []
    assert fresh is not None  # count
    req, masked = own_request_counts(requests, fresh)
    return requests, req.tolist(), masked.tolist()


_NO_FRESH = np.zeros((0, 0), dtype=np.bool_)


@numba.njit(cache=True)
def _scatter_actions(vec: np.ndarray, rows: np.ndarray, recv: np.ndarray, m: int,
                     fresh: np.ndarray, count: bool
                     ) -> tuple[np.ndarray, bool, np.ndarray, np.ndarray]:
    """Requests bool [n, n, m] from the stacked actions ``vec`` [k, (n-1)m] of robots ``rows``,
    whether every value was 0 or 1 (False: the caller takes the per-agent path, which names
    the bad value), and with ``count`` :func:`own_request_counts` against ``fresh`` (zeros
    otherwise). Slot ``r*m + h`` of robot a is the request (a, recv[a, r], h)."""
    n = recv.shape[0]
    requests = np.zeros((n, n, m), dtype=np.bool_)
    req = np.zeros(n, dtype=np.int64)
    masked = np.zeros(n, dtype=np.int64)
    ok = True
    # branch-free: random actions make every data-dependent branch a coin flip (a
    # mispredicted branch per slot cost ~3x the loop)
    for q in range(rows.shape[0]):
        a = rows[q]
        n_req = 0
        n_masked = 0
        for r in range(n - 1):
            b = recv[a, r]
            for h in range(m):
                v = vec[q, r * m + h]
                one = v == 1
                ok &= one | (v == 0)
                requests[a, b, h] = one
                n_req += one
                n_masked += (one & (not fresh[a, h])) if count else 0
        if count:
            req[a] = n_req
            masked[a] = n_masked
    return requests, ok, req, masked


@numba.njit(cache=True)
def own_request_counts(requests: np.ndarray, fresh: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per sender a: the requests it made, and those masked because it holds no fresh
    observation of the worker (int64 [n] each; the env's ``own_requested``/``own_masked``)."""
    n, _, m = requests.shape
    req = np.zeros(n, dtype=np.int64)
    masked = np.zeros(n, dtype=np.int64)
    for a in range(n):
        for b in range(n):
            for h in range(m):
                if requests[a, b, h]:
                    req[a] += 1
                    if not fresh[a, h]:
                        masked[a] += 1
    return req, masked


@functools.lru_cache(maxsize=64)
def _agent_indices(n: int) -> dict[str, int]:
    """``{robot_i: i}`` of n robots: exactly the names :func:`agent_index` accepts."""
    return {agent_name(i): i for i in range(n)}


def _stacked_actions(actions: Mapping[str, Any], n: int,
                     slots: int) -> tuple[np.ndarray, np.ndarray] | None:
    """The common case of an RL loop in one pass: every action a numpy array of shape
    ``(slots,)`` and one numeric dtype, every name known. Returns (robot indices, the actions
    stacked [k, slots]); None for anything else, which the per-agent path then handles (and
    raises on, with its messages). Validating k agents at once instead of one by one is what
    makes ``step()`` cheap at 10 robots (the values are checked by ``_scatter_actions``); the
    result is the one the per-agent path gives."""
    if not actions:
        return np.zeros(0, dtype=np.int64), np.zeros((0, slots), dtype=bool)
    try:  # every name known (a KeyError or an unhashable name: the per-agent path)
        rows = np.fromiter(map(_agent_indices(n).__getitem__, actions), np.int64, len(actions))
    except (KeyError, TypeError):
        return None
    values = list(actions.values())
    first = values[0]
    if {type(v) for v in values} != {np.ndarray} or first.dtype.kind not in "biuf" \
            or {(v.shape, v.dtype) for v in values} != {((slots,), first.dtype)}:
        return None
    return rows, np.concatenate(values).reshape(len(rows), slots)


def requests_to_actions(requests: np.ndarray, agents: Sequence[str]) -> dict[str, np.ndarray]:
    """Requests bool [n, n, m] as the actions dict ``{agent: int8[(n-1)m]}`` of ``agents``
    (``agents[i]`` is robot i, e.g. ``env.possible_agents``). The diagonal (a robot messaging
    itself) has no slot and is dropped. The actions are the rows of one ``[n, (n-1)m]`` array
    (one gather for all agents: an RL loop calls this every step)."""
    req = np.asarray(requests, dtype=bool)
    n = len(agents)
    if req.ndim != 3 or req.shape[0] != n or req.shape[1] != n:
        raise ValueError(f"requests must have shape ({n}, {n}, m) for {n} agents, got "
                         f"{req.shape}")
    return dict(zip(agents, _gather_actions(req, receivers_of(n)), strict=True))


@numba.njit(cache=True)
def _gather_actions(req: np.ndarray, recv: np.ndarray) -> np.ndarray:
    """int8 [n, (n-1)m]: ``req[a, recv[a, r], h]`` at slot ``r*m + h`` of row a."""
    n, _, m = req.shape
    out = np.empty((n, (n - 1) * m), dtype=np.int8)
    for a in range(n):
        for r in range(n - 1):
            b = recv[a, r]
            for h in range(m):
                out[a, r * m + h] = 1 if req[a, b, h] else 0
    return out


# ---------------------------------------------------------------------------- builders
def build_action_masks(up: Uplink) -> np.ndarray:
    """int8 [n, (n-1)m]: mask[a, r·m + h] = 1 iff robot a holds a fresh observation of h."""
    return _action_masks(np.asarray(up.fresh, dtype=np.bool_))


@numba.njit(cache=True)
def _action_masks(fresh: np.ndarray) -> np.ndarray:
    """The rule of :func:`build_action_masks` in a new array (:func:`_fill_action_masks`)."""
    n, m = fresh.shape
    mask = np.empty((n, max(n - 1, 0) * m), dtype=np.int8)
    _fill_action_masks(fresh, mask)
    return mask


@numba.njit(cache=True)
def _fill_action_masks(fresh: np.ndarray, mask: np.ndarray) -> None:
    """The rule of :func:`build_action_masks`, into ``mask`` int8 [n, (n-1)m] (one copy: the
    observation kernel fills the env's masks with it)."""
    n, m = fresh.shape
    for a in range(n):
        for r in range(n - 1):
            for h in range(m):
                mask[a, r * m + h] = 1 if fresh[a, h] else 0


@functools.lru_cache(maxsize=64)
def _obs_offsets(n: int, m: int) -> tuple[int, int, int, int]:
    """(start of robots.*, of humans.*, of slot_cost, D) from the layout: the blocks
    :func:`_fill_observations` fills."""
    spans = dict((name, (a, b)) for name, a, b in observation_layout(n, m))
    return (spans["robots.dx"][0], spans["humans.has"][0], spans["slot_cost"][0],
            observation_size(n, m))


@functools.lru_cache(maxsize=64)
def _obs_offsets_array(n: int, m: int) -> np.ndarray:
    return _frozen(np.array(_obs_offsets(n, m), dtype=np.int64))


def build_observations(up: Uplink, scales: ObsScales, strict: bool = False) -> np.ndarray:
    """float32 [n, D]: the observation vector of every agent (layout: module docstring).

    A non-finite value (which would be a bug upstream) becomes 0; with ``strict`` (the env's
    ``debug`` mode) it raises ValueError naming the agent and the field instead -- checking
    the returned vector cannot find one, since it is already sanitized."""
    return observations_and_masks(up, scales, strict)[0]


def observations_and_masks(up: Uplink, scales: ObsScales, strict: bool = False,
                           flat: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(observations float32 [n, D], action masks int8 [n, (n-1)m]) in one pass: what the env
    hands out every step. With ``flat`` the observations are the flat mode's ``[n, D +
    (n-1)m]`` (the mask appended as floats). See :func:`build_observations`.

    The env calls this every step, so one numba kernel (:func:`_fill_observations`) writes
    every field and the mask, sanitizes and clips in one pass; only the transcendental
    functions (cos, sin, log) run in numpy, on the same values as the field-by-field formulas
    of the layout table, so that nothing depends on which libm numba links: every value is
    the same IEEE operation on the same operands (``tests/test_env_golden.py``)."""
    n, m = up.n, up.m
    offsets = _obs_offsets_array(n, m)
    size = int(offsets[3])
    head = up.robot_heading
    sigmas = _belief_sigmas(up.belief_cov)  # [2, n, m]: σ_pos (worst direction), σ_vel
    log_sig = np.log(np.maximum(sigmas, 1e-12, out=sigmas), out=sigmas)
    log_sig /= LOG_SCALE
    low, high = _bounds64(n, m)
    out = np.empty((n, size + ((n - 1) * m if flat else 0)), dtype=np.float32)
    mask = np.empty((n, (n - 1) * m), dtype=np.int8)  # the kernel fills it
    scalars = np.array([up.time, scales.length, scales.width, scales.height, scales.v_max,
                        scales.human_speed, scales.cost_max, scales.max_time_s, AGE_MAX_S])
    robots = ObsRobots(pos=up.robot_pos, vel=up.robot_vel, cos=np.cos(head), sin=np.sin(head),
                       goal=up.goal, at_goal=up.at_goal, arc=up.path_arc, count=up.path_count,
                       progress=up.path_progress)
    beliefs = ObsBeliefs(has=up.belief_has, fresh=up.fresh, mean=up.belief_mean,
                         log_sig=log_sig, age=up.belief_age)
    bad, first = _fill_observations(out, mask, tuple(robots), tuple(beliefs), up.costs,
                                    receivers_of(n), low, high, scalars, offsets, flat, strict)
    if bad and strict:
        a, k = divmod(int(first), size)
        name = next(f for f, lo, hi in observation_layout(n, m) if lo <= k < hi)
        raise ValueError(f"observation of agent {a} holds {out[a, k]} at index {k} (field "
                         f"{name!r}) before sanitizing, at t = {up.time:.2f} s; "
                         f"{int(bad)} non-finite values in all")
    return out, mask


@functools.lru_cache(maxsize=64)
def _bounds64(n: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    low, high = observation_bounds(n, m)
    return _frozen(low.astype(np.float64)), _frozen(high.astype(np.float64))


@numba.njit(cache=True)
def _belief_sigmas(cov: np.ndarray) -> np.ndarray:
    """[2, n, m]: ``pos_sigma(cov)`` and sqrt(max(cov_vx, cov_vy, 0)) (the velocity σ)."""
    n, m = cov.shape[0], cov.shape[1]
    out = np.empty((2, n, m))
    out[0] = pos_sigma(cov)
    for i in range(n):
        for j in range(m):
            out[1, i, j] = math.sqrt(max(max(cov[i, j, 2, 2], cov[i, j, 3, 3]), 0.0))
    return out


class ObsRobots(NamedTuple):
    """The robots' part of the uplink an observation reads ([n] rows)."""

    pos: np.ndarray  # [n, 2] [m]
    vel: np.ndarray  # [n, 2] [m/s]
    cos: np.ndarray  # [n] cosine of the heading
    sin: np.ndarray  # [n] its sine
    goal: np.ndarray  # [n, 2] [m]
    at_goal: np.ndarray  # bool [n]
    arc: np.ndarray  # [n, w] path arc lengths [m]
    count: np.ndarray  # type: ignore[assignment]  # int [n]; the field shadows tuple.count
    progress: np.ndarray  # [n] [m]


class ObsBeliefs(NamedTuple):
    """Each robot's knowledge of each worker ([n, m] rows) an observation reads."""

    has: np.ndarray  # bool [n, m] a belief exists
    fresh: np.ndarray  # bool [n, m] a fresh own observation
    mean: np.ndarray  # [n, m, 4]
    log_sig: np.ndarray  # [2, n, m] log σ_pos, log σ_vel over LOG_SCALE
    age: np.ndarray  # [n, m] [s]


@numba.njit(cache=True)
def _fill_observations(out, mask, robots_fields, beliefs_fields, costs, recv, low, high,
                       scalars, offsets, flat, strict):  # pragma: no cover - numba
    """Fill ``out`` float32 [n, D (+ (n-1)m if flat: then the action masks follow as floats)]
    and ``mask`` int8 [n, (n-1)m] with the action masks (:func:`_fill_action_masks`) (see
    :func:`observations_and_masks`); returns (the number of
    non-finite raw values, the flat index of the first). Non-finite values become 0 (unless
    ``strict``: then the raw value is kept for the message); every value is then clipped to
    [low, high] as ``np.clip`` does and rounded to float32. ``scalars``: time, L, W, H,
    v_max, v_h, β_max, max_time_s, AGE_MAX_S; ``offsets``: :func:`_obs_offsets`.
    ``robots_fields`` and ``beliefs_fields`` are ``tuple()`` of an :class:`ObsRobots` and an
    :class:`ObsBeliefs`, rebuilt here by class (numba's dispatcher types a plain tuple in C,
    a NamedTuple by its field names)."""
    robots = ObsRobots(*robots_fields)
    beliefs = ObsBeliefs(*beliefs_fields)
    pos, vel, cos, sin, goal = robots.pos, robots.vel, robots.cos, robots.sin, robots.goal
    at_goal, arc, count, progress = robots.at_goal, robots.arc, robots.count, robots.progress
    has, fresh, mean = beliefs.has, beliefs.fresh, beliefs.mean
    log_sig, age = beliefs.log_sig, beliefs.age
    t, L, W, H, v_max, human_speed, cost_max, max_time_s, age_max = scalars
    rs, hs, cs, size = offsets[0], offsets[1], offsets[2], offsets[3]
    n = pos.shape[0]
    m = has.shape[1]
    k1 = n - 1
    _fill_action_masks(fresh, mask)
    row = np.empty(size)
    bad = 0
    first = -1
    for a in range(n):
        row[0] = pos[a, 0] / W
        row[1] = pos[a, 1] / H
        row[2] = cos[a]
        row[3] = sin[a]
        row[4] = (vel[a, 0] * cos[a] + vel[a, 1] * sin[a]) / v_max
        row[5] = (goal[a, 0] - pos[a, 0]) / L
        row[6] = (goal[a, 1] - pos[a, 1]) / L
        length = arc[a, max(count[a], 1) - 1]
        row[7] = progress[a] / max(length, 1e-9) if length > 1e-9 else 1.0
        row[8] = 1.0 if at_goal[a] else 0.0
        row[9] = t / max_time_s
        for r in range(k1):
            b = recv[a, r]
            row[rs + r] = (pos[b, 0] - pos[a, 0]) / L
            row[rs + k1 + r] = (pos[b, 1] - pos[a, 1]) / L
            row[rs + 2 * k1 + r] = vel[b, 0] / v_max
            row[rs + 3 * k1 + r] = vel[b, 1] / v_max
            row[rs + 4 * k1 + r] = cos[b]
            row[rs + 5 * k1 + r] = sin[b]
            row[rs + 6 * k1 + r] = 1.0 if at_goal[b] else 0.0
        for h in range(m):
            known = has[a, h]
            row[hs + h] = 1.0 if known else 0.0
            row[hs + m + h] = 1.0 if fresh[a, h] else 0.0
            row[hs + 2 * m + h] = (mean[a, h, 0] - pos[a, 0]) / L if known else 0.0
            row[hs + 3 * m + h] = (mean[a, h, 1] - pos[a, 1]) / L if known else 0.0
            row[hs + 4 * m + h] = (mean[a, h, 2] if known else 0.0) / human_speed
            row[hs + 5 * m + h] = (mean[a, h, 3] if known else 0.0) / human_speed
            row[hs + 6 * m + h] = log_sig[0, a, h]
            row[hs + 7 * m + h] = log_sig[1, a, h]
            g = age[a, h]
            g = g if (g < age_max or g != g) else age_max  # np.minimum (NaN stays NaN)
            row[hs + 8 * m + h] = (g if known else age_max) / age_max
        for r in range(k1):
            c = costs[a, recv[a, r]] / cost_max
            for h in range(m):
                row[cs + r * m + h] = c
        for k in range(size):
            v = row[k]
            if not math.isfinite(v):
                bad += 1
                if first < 0:
                    first = a * size + k
                if strict:
                    out[a, k] = v
                    continue
                v = 0.0
            # np.clip: max(v, lo) then min(., hi), ties to the bound, as numpy's macros
            v = v if v > low[k] else low[k]
            v = v if v < high[k] else high[k]
            out[a, k] = v
        if flat:
            for k in range(mask.shape[1]):
                out[a, size + k] = mask[a, k]
    return bad, first


def build_state(sim, scales: ObsScales) -> np.ndarray:
    """float32 [9n + 4m + 1]: the global state (true positions; see :func:`state_layout`).

    ``sim`` is the :class:`~iknap_env.simulation.Simulation` (typed loosely to keep this module
    free of the simulation import)."""
    n, m = sim.n, sim.m
    W, H = scales.width, scales.height
    pos = sim.world.robot_pos
    head = sim.pose[:, 2]
    length = sim.paths.length
    frac = np.where(length > 1e-9, sim.paths.progress / np.maximum(length, 1e-9), 1.0)
    hpos, hvel = sim.world.human_pos, sim.world.human_vel
    parts = [
        pos[:, 0] / W, pos[:, 1] / H, np.cos(head), np.sin(head), sim.speed / scales.v_max,
        sim.goal[:, 0] / W, sim.goal[:, 1] / H, frac, sim.at_goal.astype(np.float64),
        hpos[:, 0] / W, hpos[:, 1] / H, hvel[:, 0] / scales.human_speed,
        hvel[:, 1] / scales.human_speed, np.array([sim.t / scales.max_time_s]),
    ]
    state = np.concatenate([np.asarray(p, dtype=np.float64).reshape(-1) for p in parts])
    low, high = state_bounds(n, m)
    state = np.nan_to_num(state, nan=0.0, posinf=0.0, neginf=0.0)
    return np.clip(state, low, high).astype(np.float32)
