"""Golden episodes: whole episodes of the control and perception ticks, hashed cycle by cycle.

Every navigation rule is written once, in the kernels (``nav.control``, ``nav.avoidance``,
``perception.tick``); what guards them against an unintended change is a recorded digest of six
whole episodes (a mix of sharing and silence, configs chosen to exercise corner stops,
protective stops, surprises, crowding, no workers at all, the paper's noise model and a faster
control rate). The digest covers, after every cycle, every array the ticks write: poses,
speeds, caps and causes, the navigation timers, tracks, last observations, beliefs, path
progress, the statistics and the bodies' positions.

A change that alters an episode -- on purpose or not -- fails here, and says where: each case's
per-cycle trace (``tests/golden/sim_<case>.npz``, see :mod:`tests.traces`) names the first
divergent cycle, the field and its recorded and new values; the digest stays as the bit-exactness
smoke test. If the change is on purpose (a new rule, a new default), rerun ``python -m
tests.nav.test_control_kernel --record`` and paste the digests it prints, saying in the commit
why the episodes changed.
"""

from __future__ import annotations

import hashlib
import math
import sys

import numpy as np
import pytest

from iknap_env.config import EnvConfig
from iknap_env.simulation import Simulation
from tests import traces

CASES: list[tuple[dict, int]] = [
    ({}, 3), ({"bandwidth": math.inf}, 4), ({"n_robots": 4, "n_humans": 20}, 5),
    ({"noise_alpha": 0.1, "nav.corner_risk": 0.01}, 6), ({"n_humans": 0}, 7),
    ({"noise_model": "paper", "noise_alpha": 0.5, "robots.control_hz": 20.0}, 8),
]

#: sha256 of each case's episode (first recorded when the ticks were checked bit for bit
#: against a plain numpy reference of the control tick).
GOLDEN: dict[int, str] = {
    0: "e9c4e9f6b5c932d7b0ce08ae585162d93cff5e50a5771a16adc7be1e83148b16",
    1: "63857efc9e9d6ad0c26ba6ed857d60ef5e8484ac4a0aadfbef631b15ca1b5cec",
    2: "1560aced19c99733ac1db56d987474941c367e28c4b3d5c26ae53cfbc7dde860",
    3: "82d44a590fba947b58278938c68818fcf83252815f69ae990800e95ba35885c8",
    4: "b7786cad19b9e3eafe28e573d4f4a0ca8250dd2b55575e493d459540127b0388",
    5: "a9ec9766c2f40871cd0cf8728294f57d7da79565549511a695d65a309aa25b25",
}


def state_fields(sim: Simulation) -> dict[str, np.ndarray]:
    """Every array the control and perception ticks write, by name, in a fixed order."""
    b, s = sim.beliefs, sim.stats
    return {
        "pose": sim.pose, "speed": sim.speed, "at_goal": sim.at_goal, "nav.cap": sim.nav.cap,
        "nav.cause": sim.nav.cause, "nav.corner_stop_since": sim.nav.corner_stop_since,
        "nav.ghost_until": sim.nav.pass_through_until, "nav.yield_since": sim.nav.yield_since,
        "nav.protect_until": sim.nav.protect_until, "nav.recover_until": sim.nav.recover_until,
        "tracks.visible": sim.tracks.visible, "tracks.track_since": sim.tracks.track_since,
        "tracks.last_obs_mean": sim.tracks.last_obs_mean,
        "tracks.last_obs_sigma": sim.tracks.last_obs_sigma,
        "tracks.last_obs_time": sim.tracks.last_obs_time,
        "beliefs.mean": b.mean, "beliefs.cov": b.cov, "beliefs.has": b.has,
        "beliefs.t_update": b.t_update, "paths.progress": sim.paths.progress,
        "stats.slowdown": s.slowdown, "stats.arrival": s.arrival,
        "stats.events": np.array([s.corner_stops, s.watchdog, s.hard_stops, s.surprises,
                                  s.collisions.sum(), s.contacts, s.replans, s.delivered]),
        "stats.slow": np.array([s.slow_human, s.slow_corner, s.slow_robot]),
        "world.pos": sim.world.pos,
    }


def state_arrays(sim: Simulation) -> list[np.ndarray]:
    """:func:`state_fields`' arrays in their order (what the digest hashes)."""
    return list(state_fields(sim).values())


def episode_trace(overrides: dict, seed: int
                  ) -> tuple[str, int, list[dict[str, np.ndarray]]]:
    """(sha256 over the state after every cycle, the number of rule events the episode saw,
    the per-cycle named state)."""
    sim = Simulation(EnvConfig().replace(**overrides))
    sim.reset(np.random.default_rng(seed))
    rng = np.random.default_rng(seed + 100)
    n, m = sim.n, sim.m
    h = hashlib.sha256()
    cycles = []
    for _cycle in range(sim.cfg.max_cycles):
        req = rng.random((n, n, m)) < rng.uniform(0.0, 0.5)  # a mix of sharing and silence
        sim.cycle(req)
        fields = state_fields(sim)
        for a in fields.values():
            a = np.ascontiguousarray(a)
            h.update(str((a.dtype.str, a.shape)).encode())
            h.update(a.tobytes())
        cycles.append({k: np.array(v, copy=True) for k, v in fields.items()})
        if sim.done:
            break
    s = sim.stats
    events = s.corner_stops + s.hard_stops + s.surprises + int(sim.at_goal.sum())
    return h.hexdigest(), events, cycles


def episode_digest(overrides: dict, seed: int) -> tuple[str, int]:
    """(sha256 over the state after every cycle, the number of rule events the episode saw)."""
    digest, events, _ = episode_trace(overrides, seed)
    return digest, events


@pytest.mark.parametrize("case", range(len(CASES)))
def test_golden_episode(case: int) -> None:
    """The recorded trace names the first divergent cycle and field; the digest is the
    bit-exactness smoke test over the same state."""
    overrides, seed = CASES[case]
    digest, events, cycles = episode_trace(overrides, seed)
    assert events > 0  # the episode exercises the rules
    diff = traces.compare(f"sim_{case}", cycles)
    assert diff is None, (
        f"episode {overrides} seed {seed} changed: {diff}. If on purpose, record the new "
        f"traces and digests (python -m tests.nav.test_control_kernel --record)")
    assert digest == GOLDEN[case], f"episode {overrides} seed {seed}: digest changed"


def test_the_digest_sees_a_one_ulp_change() -> None:
    """A golden digest is only a guard if it notices the smallest change of a rule's input."""
    sim = Simulation(EnvConfig().replace(n_robots=3, n_humans=4))
    sim.reset(np.random.default_rng(0))
    base = hashlib.sha256(b"".join(np.ascontiguousarray(a).tobytes()
                                   for a in state_arrays(sim))).hexdigest()
    sim.speed[0] = np.nextafter(sim.speed[0], 1.0)
    bumped = hashlib.sha256(b"".join(np.ascontiguousarray(a).tobytes()
                                     for a in state_arrays(sim))).hexdigest()
    assert base != bumped


if __name__ == "__main__":  # print the digests to record (--record: write the traces too)
    for i, (ov, sd) in enumerate(CASES):
        d, ev, cyc = episode_trace(ov, sd)
        if "--record" in sys.argv:
            traces.record(f"sim_{i}", cyc)
        print(f"    {i}: \"{d}\",")  # case {ov}, seed {sd}: {ev} events
    sys.exit(0)
