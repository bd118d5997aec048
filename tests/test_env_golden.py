"""Golden env episodes: everything the PettingZoo env and the uplink hand out, hashed step by step.

``tests/nav/test_control_kernel.py`` guards the simulation's own state; this file guards the
layer above it, which speed work rewrites: the observations (dict and flat
mode), action masks, rewards, terminations, truncations, every info value (``comm`` counters,
reward components, the final ``episode`` metrics), the centralized state and every field of the
uplink selectors read. The actions come from reference selectors reading that uplink (iKnap,
AoI, random pairwise) and from fixed random actions, so a change in the uplink also changes the
episode.

A change that alters one of these -- on purpose or not -- fails here, and says where: each case's
per-step trace (``tests/golden/env_<case>.npz``, see :mod:`tests.traces`) names the first
divergent step, the field (``uplink.pos``, ``obs.mask``, ``infos.comm.sent``, ...) and its
recorded and new values; the digest stays as the bit-exactness smoke test. If the change is on
purpose, rerun ``python -m tests.test_env_golden --record`` and paste the digests it prints,
saying in the commit why.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import sys

import numpy as np
import pytest

import iknap_env
import iknap_policies
from iknap_env.observations import requests_to_actions
from tests import traces

CASES: list[tuple[dict, str, int]] = [
    ({}, "iknap", 11),
    ({}, "fixed_random", 12),
    ({"n_robots": 10, "n_humans": 10, "comm_hz": 10.0, "max_time_s": 30.0}, "aoi", 13),
    ({"flat_observation": True, "n_robots": 5, "n_humans": 7, "latency_s": 0.3},
     "random_pairwise", 14),
]

GOLDEN: dict[int, str] = {
    0: "80e267e3b7e58eb35d7174f6dc3c99ed6b3185f6705c05f10bbf9f28a313f073",
    1: "376b755d096d23ee1c594c2ee416ab89b7f06249a3f8a38d58782b4551fc99ed",
    2: "150b5fb9ce22e1fe36013167ed5e578bc29a8b1d9b3b0e4b126117ad54f2b06b",
    3: "f3915bd1cfc87f96101ad79c119e35d0a428fb4754d947b3b27c9e8215f37997",
}

#: Uplink fields whose name in the recorded traces is another one (the traces store values
#: under a name; the digest reads the values only, in field order).
RECORDED_AS: dict[str, str] = {"bandwidth": "budget"}


def _update(h, value) -> None:
    if isinstance(value, np.ndarray):
        a = np.ascontiguousarray(value)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    elif isinstance(value, dict):
        for k in sorted(value):
            h.update(str(k).encode())
            _update(h, value[k])
    else:
        h.update(repr(value).encode())


def by_agent(prefix: str, per_agent: dict) -> dict[str, np.ndarray]:
    """{agent: nested values} -> {"prefix.path": values of every agent stacked} (a path whose
    values differ in shape across agents is kept per agent)."""
    flat = {a: traces.flatten(v) for a, v in per_agent.items()}
    out: dict[str, np.ndarray] = {}
    for path in sorted({p for f in flat.values() for p in f}):
        vals = [flat[a].get(path) for a in sorted(flat)]
        if all(v is not None for v in vals) and len({(v.shape, v.dtype) for v in vals}) == 1:
            out[f"{prefix}.{path}" if path else prefix] = np.stack(vals)
        else:
            for a, v in zip(sorted(flat), vals, strict=True):
                if v is not None:
                    out[f"{prefix}.{a}.{path}" if path else f"{prefix}.{a}"] = v
    return out


def episode_trace(overrides: dict, policy: str, seed: int
                  ) -> tuple[str, int, list[dict[str, np.ndarray]]]:
    """(sha256 over the reset's and every step's outputs and uplink, the number of steps, the
    per-step named fields: the step's uplink, state and outputs)."""
    env = iknap_env.parallel_env(**overrides)
    h = hashlib.sha256()
    obs, infos = env.reset(seed=seed)
    _update(h, obs)
    _update(h, infos)
    cycles = []
    rng = np.random.default_rng(seed + 1)
    fixed = None
    sel = None if policy == "fixed_random" else iknap_policies.make(policy)
    if sel is not None:
        sel.reset(seed)
    steps = 0
    while env.agents:
        up = env.unwrapped.uplink()
        fields: dict[str, np.ndarray] = {}
        for f in dataclasses.fields(up):
            _update(h, getattr(up, f.name))
            label = f"uplink.{RECORDED_AS.get(f.name, f.name)}"
            fields.update(traces.flatten(getattr(up, f.name), label))
        state = env.unwrapped.state()
        _update(h, state)
        fields["state"] = np.array(state, copy=True)
        if sel is None:
            if fixed is None:
                fixed = {a: rng.integers(0, 2, env.action_space(a).shape).astype(np.int8)
                         for a in env.agents}
            actions = fixed
        else:
            actions = requests_to_actions(sel.select(up), env.possible_agents)
        obs, rewards, terms, truncs, infos = env.step(actions)
        for out in (obs, rewards, terms, truncs):
            _update(h, out)
        h.update(json.dumps(infos, sort_keys=True).encode())
        for name, out in (("obs", obs), ("reward", rewards), ("terminated", terms),
                          ("truncated", truncs), ("infos", infos)):
            fields.update(by_agent(name, out))
        cycles.append({k: np.array(v, copy=True) for k, v in fields.items()})
        steps += 1
    env.close()
    return h.hexdigest(), steps, cycles


def episode_digest(overrides: dict, policy: str, seed: int) -> tuple[str, int]:
    """(sha256 over every step's outputs and uplink, the number of steps)."""
    digest, steps, _ = episode_trace(overrides, policy, seed)
    return digest, steps


@pytest.mark.parametrize("case", range(len(CASES)))
def test_golden_env_episode(case: int) -> None:
    """The recorded trace names the first divergent step and field; the digest is the
    bit-exactness smoke test over the same outputs."""
    overrides, policy, seed = CASES[case]
    digest, steps, cycles = episode_trace(overrides, policy, seed)
    assert steps > 5
    diff = traces.compare(f"env_{case}", cycles)
    assert diff is None, (
        f"env episode {overrides} {policy} seed {seed} changed: {diff}. If on purpose, record "
        f"the new traces and digests (python -m tests.test_env_golden --record)")
    assert digest == GOLDEN[case], f"env episode {overrides} {policy} seed {seed}: digest changed"


if __name__ == "__main__":  # print the digests to record (--record: write the traces too)
    for i, (ov, pol, sd) in enumerate(CASES):
        d, steps, cyc = episode_trace(ov, pol, sd)
        if "--record" in sys.argv:
            traces.record(f"env_{i}", cyc)
        print(f"    {i}: \"{d}\",  # {steps} steps")
    sys.exit(0)
