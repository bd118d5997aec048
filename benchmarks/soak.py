"""Reliability soak test: many short random episodes in debug mode (not part of CI).

    python -m iknap_bench.soak [--episodes 1000] [--seed 0] [--workers 1]

Episode ``i`` draws its config, its policy and its env seed from
``numpy.random.default_rng([seed, i])`` (so any episode can be rerun alone, whatever
``--workers``): ``n_robots`` 1..6, ``n_humans`` 0..10, ``n_walls`` 0..8, ``noise_alpha`` in
[0, 0.1], ``latency_s`` in {0, 0.1, 0.5}, ``comm_hz`` in {2, 5, 10}, ``bandwidth`` in
{0, 5, 30, inf}, ``horizon_s`` in [1, 6], ``max_time_s`` 5..20. The episode runs with
``debug=True`` (invariants are checked every cycle and violations raise) through the one
episode loop, ``run_selector``'s env path (observations every cycle), driven by a selector
from ``iknap_policies.make(name)`` or by uniformly random 0/1 actions (masked slots
included). After the reset and in a quarter of the cycles a malformed action (wrong shape,
a value other than 0/1, NaN, strings, an unknown agent, ...; :func:`bad_action`) is stepped
for a random agent first: the env must refuse it with a ValueError naming the agent, without
advancing.

Outcomes:

* **rejected** -- the env refused the config at construction/reset with a ValueError saying
  the warehouse cannot hold the bodies (correct behaviour, not a failure);
* **exception** -- anything else raised (traceback, config and seed are kept);
* **NaN finding** -- NaN/inf in an observation array, a reward or a numeric
  ``infos[agent]["episode"]`` metric (NaN allowed only for ``makespan`` on a timeout,
  ``mean_travel_time`` when no robot arrived and ``belief_rmse`` when no robot ever had a
  belief);
* **budget violation** -- ``infos[agent]["episode"]["budget_violations"] != 0``;
* **invalid-action finding** -- a malformed action accepted, refused with another error or
  without naming the agent, or the env advanced by the refused step.

Memory (``ru_maxrss`` and ``tracemalloc`` current, after ``gc.collect()``; the simulation holds
no reference cycles, so this only tidies what callers leave behind) is sampled every 50
episodes per process and the growth after a warm-up of 100 episodes is reported (tracemalloc
makes the run several times slower).
The summary ends with one line of counts: episodes, invalid actions tried, failures
(episodes with an exception or a finding; 0 expected).
Exit code 1 if any exception, NaN finding, budget violation or invalid-action finding was seen.
"""

from __future__ import annotations

import argparse
import gc
import math
import resource
import sys
import time
import traceback
import tracemalloc
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import iknap_policies
from iknap_bench.episode import Hooks, Step, make_config, run_selector
from iknap_bench.runner import Pool
from iknap_env import action_to_requests
from iknap_env import metrics as metric_table
from iknap_env.env import agent_name
from iknap_env.sim.layout import PlacementError

SELECTORS = ("none", "random_pairwise", "random_broadcast", "iknap", "ocbc", "unlimited")
RANDOM_ACTIONS = "random_actions"
POLICIES = (*SELECTORS, RANDOM_ACTIONS)
#: ValueError texts of the env refusing a config it cannot lay out (too many bodies/walls)
REJECT_MARKERS = ("holds only", "could not place", "wall sites", "no free cell")
MEMORY_EVERY = 50
WARMUP = 100
MAX_FINDINGS_PER_EPISODE = 5
INVALID_ACTION_P = 0.25  # chance per cycle of trying a malformed action first
SHOW_EXCEPTIONS = 5
SHOW_FINDINGS = 10


# ---------------------------------------------------------------------------- data
@dataclass(frozen=True)
class EpisodeSpec:
    """What one episode runs: everything needed to reproduce it."""

    index: int
    seed: int  # env.reset(seed=...); the selector / random actions use seed + offset
    policy: str
    config: dict[str, Any]

    def describe(self) -> str:
        return (f"episode {self.index}, policy {self.policy!r}, seed {self.seed}, "
                f"config {self.config}")


@dataclass
class Outcome:
    spec: EpisodeSpec
    status: str  # "ok", "rejected" or "exception"
    traceback: str = ""
    nan_findings: list[str] = field(default_factory=list)
    budget_violations: int = 0
    invalid_tried: int = 0
    invalid_findings: list[str] = field(default_factory=list)

    @property
    def failed(self) -> bool:
        return bool(self.status == "exception" or self.nan_findings or self.budget_violations
                    or self.invalid_findings)


@dataclass(frozen=True)
class MemorySample:
    episodes: int  # episodes run by this process so far
    maxrss_mib: float
    traced_mib: float


@dataclass
class ChunkReport:
    worker: int
    outcomes: list[Outcome]
    memory: list[MemorySample]


# ---------------------------------------------------------------------------- drawing
def draw_spec(seed: int, index: int) -> EpisodeSpec:
    """Episode ``index``'s config, policy and env seed, from ``default_rng([seed, index])``."""
    rng = np.random.default_rng([seed, index])
    config: dict[str, Any] = {
        "n_robots": int(rng.integers(1, 7)),
        "n_humans": int(rng.integers(0, 11)),
        "n_walls": int(rng.integers(0, 9)),
        "noise_alpha": float(rng.uniform(0.0, 0.1)),
        "latency_s": float(rng.choice([0.0, 0.1, 0.5])),
        "comm_hz": float(rng.choice([2.0, 5.0, 10.0])),
        "bandwidth": float(rng.choice([0.0, 5.0, 30.0, math.inf])),
        "horizon_s": float(rng.uniform(1.0, 6.0)),
        "max_time_s": float(rng.integers(5, 21)),
    }
    policy = str(rng.choice(POLICIES))
    return EpisodeSpec(index, int(rng.integers(2**31)), policy, config)


# ---------------------------------------------------------------------------- checks
def _nonfinite(values: Any) -> list[int]:
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    return np.nonzero(~np.isfinite(arr))[0][:10].tolist()


def check_observations(observations: Mapping[str, Any], where: str, out: list[str]) -> None:
    for agent, obs in observations.items():
        parts = obs.items() if isinstance(obs, Mapping) else [("observation", obs)]
        for key, arr in parts:
            bad = _nonfinite(arr)
            if bad:
                out.append(f"{where}: {agent} {key} holds NaN/inf at indices {bad}")


def check_rewards(rewards: Mapping[str, Any], where: str, out: list[str]) -> None:
    for agent, reward in rewards.items():
        if not math.isfinite(float(reward)):
            out.append(f"{where}: reward of {agent} is {reward}")


def nan_allowed(name: str, metrics: Mapping[str, Any], saw_belief: bool) -> bool:
    """Whether ``name`` may be NaN in this episode (the rule: ``iknap_env.metrics``)."""
    when = metric_table.metric(name).nan_when if name in metric_table.SIMULATION_METRICS \
        else None
    if when == "timeout":
        return bool(metrics.get("timeout"))
    if when == "none_arrived":
        return metrics.get("robots_arrived") == 0
    if when == "no_belief":
        return not saw_belief
    return False


def check_metrics(metrics: Mapping[str, Any], saw_belief: bool, out: list[str]) -> None:
    for name, value in metrics.items():
        if isinstance(value, bool) or not isinstance(value, int | float):
            continue
        if math.isnan(value) and nan_allowed(name, metrics, saw_belief):
            continue
        if not math.isfinite(value):
            out.append(f"episode metric {name} = {value} (timeout={metrics.get('timeout')}, "
                       f"robots_arrived={metrics.get('robots_arrived')}, "
                       f"saw_belief={saw_belief})")


# ---------------------------------------------------------------------------- invalid actions
BAD_ACTION_KINDS = ("short", "long", "2d", "two", "minus_one", "half", "nan", "inf", "strings",
                    "string", "scalar", "dict", "unknown_agent")
#: kinds that are malformed whatever the slot count (with 0 slots a value can be nothing)
SHAPE_KINDS = ("long", "2d", "string", "scalar", "dict", "unknown_agent")


def bad_action(rng: np.random.Generator, slots: int) -> tuple[str, Any]:
    """A random malformed action for an agent with ``slots`` slots: (kind, action). For
    ``unknown_agent`` the action is well formed; the agent name is what is wrong."""
    kinds = BAD_ACTION_KINDS if slots else SHAPE_KINDS
    kind = str(kinds[int(rng.integers(len(kinds)))])
    good = rng.integers(0, 2, size=slots).astype(np.int8)
    at = int(rng.integers(max(slots, 1)))
    if kind == "short":
        return kind, good[:-1]
    if kind == "long":
        return kind, np.concatenate([good, [0]])
    if kind == "2d":
        return kind, np.zeros((2, slots + 1), np.int8)
    if kind in ("two", "minus_one", "half", "nan", "inf"):
        value = {"two": 2, "minus_one": -1, "half": 0.5, "nan": np.nan, "inf": np.inf}[kind]
        bad = good.astype(np.float64)
        bad[at] = value
        return kind, bad
    if kind == "strings":
        return kind, np.array(["1"] * slots)
    if kind == "string":
        return kind, "robot"
    if kind == "scalar":
        return kind, 3
    if kind == "dict":
        return kind, {"slots": good}
    return kind, good  # unknown_agent


def try_invalid_action(env: Any, rng: np.random.Generator) -> tuple[str, str | None]:
    """Step ``env`` with one malformed action for a random agent (the others send nothing);
    it must be refused with a ValueError naming the agent, and the env must not advance.
    Returns (kind, finding or None)."""
    env = env.unwrapped
    slots = env.n_slots
    kind, action = bad_action(rng, slots)
    agent = env.possible_agents[int(rng.integers(len(env.possible_agents)))]
    if kind == "unknown_agent":
        agent = f"robot_{len(env.possible_agents) + int(rng.integers(100))}"
    cycles = env.cycles
    try:
        env.step({agent: action})
    except ValueError as exc:
        if agent not in str(exc):
            return kind, f"{kind} action for {agent} refused without naming it: {exc}"
        if env.cycles != cycles:
            return kind, f"{kind} action for {agent} refused, but the env advanced"
        return kind, None
    except Exception as exc:  # noqa: BLE001 - the finding is the point
        return kind, f"{kind} action for {agent} raised {type(exc).__name__}: {exc}"
    return kind, f"{kind} action for {agent} accepted: {action!r}"


# ---------------------------------------------------------------------------- one episode
def _is_rejection(exc: ValueError) -> bool:
    return isinstance(exc, PlacementError) or any(marker in str(exc) for marker in REJECT_MARKERS)


def run_episode(spec: EpisodeSpec) -> Outcome:
    """Run one episode; every exception is caught and returned in the outcome."""
    try:
        return _run_episode(spec)
    except Exception:  # the point of a soak: record and go on
        return Outcome(spec, "exception", traceback=traceback.format_exc())


class RandomActions:
    """Uniformly random 0/1 actions for every agent, masked slots included (the soak's one
    policy that is not a selector), as a selector for the one episode loop."""

    name = "random actions"
    last_ms = 0.0

    def reset(self, seed: int | None = None) -> None:
        self.rng = np.random.default_rng(seed)

    def select(self, uplink: Any) -> np.ndarray:
        n, m = uplink.n, uplink.m
        actions = {agent_name(a): self.rng.integers(0, 2, size=(n - 1) * m, dtype=np.int8)
                   for a in range(n)}
        return action_to_requests(actions, n, m)


def _run_episode(spec: EpisodeSpec) -> Outcome:
    try:
        cfg = make_config({**spec.config, "debug": True})
    except ValueError as exc:
        if _is_rejection(exc):
            return Outcome(spec, "rejected")
        raise
    selector = (RandomActions() if spec.policy == RANDOM_ACTIONS
                else iknap_policies.make(spec.policy))
    findings: list[str] = []
    invalid: list[str] = []
    tried = [0]
    seen = {"reset": False, "belief": False}
    bad_rng = np.random.default_rng([spec.seed, 7])  # apart from the episode's own streams

    def try_invalid(step: Step, p: float) -> None:
        if step.env is not None and step.env.agents and bad_rng.random() < p:
            tried[0] += 1
            _kind, finding = try_invalid_action(step.env, bad_rng)
            if finding is not None:
                invalid.append(f"cycle {step.cycles}: {finding}")

    def on_reset(step: Step) -> None:
        seen["reset"] = True
        seen["belief"] |= bool(step.sim.uplink.belief_has.any())
        check_observations(step.observations or {}, "reset", findings)
        try_invalid(step, 1.0)

    def on_cycle(step: Step) -> None:
        seen["belief"] |= bool(step.sim.uplink.belief_has.any())
        where = f"cycle {step.cycles}"
        check_observations(step.observations or {}, where, findings)
        check_rewards(step.rewards or {}, where, findings)
        try_invalid(step, INVALID_ACTION_P)

    try:
        metrics, _ = run_selector(cfg, selector, spec.seed, use_env=True,
                                  hooks=Hooks(on_reset=on_reset, on_cycle=on_cycle))
    except ValueError as exc:  # the env refusing the layout at reset is not a failure
        if not seen["reset"] and _is_rejection(exc):
            return Outcome(spec, "rejected")
        raise
    check_metrics(metrics, seen["belief"], findings)
    return Outcome(spec, "ok", nan_findings=findings[:MAX_FINDINGS_PER_EPISODE],
                   budget_violations=int(metrics.get("budget_violations", 0)),
                   invalid_tried=tried[0], invalid_findings=invalid[:MAX_FINDINGS_PER_EPISODE])


# ---------------------------------------------------------------------------- a process's share
def memory_sample(episodes: int) -> MemorySample:
    """maxrss and the live traced memory; cyclic garbage (finished envs) is collected first."""
    gc.collect()
    maxrss_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    current, _peak = tracemalloc.get_traced_memory()
    return MemorySample(episodes, maxrss_kib / 1024, current / 2**20)


def run_chunk(worker: int, seed: int, indices: Sequence[int]) -> ChunkReport:
    """Run the episodes ``indices`` in this process, sampling memory every MEMORY_EVERY."""
    tracemalloc.start()
    outcomes: list[Outcome] = []
    memory: list[MemorySample] = []
    t0 = time.perf_counter()
    for k, index in enumerate(indices, start=1):
        outcomes.append(run_episode(draw_spec(seed, index)))
        if k % MEMORY_EVERY == 0 or k == len(indices):
            sample = memory_sample(k)
            memory.append(sample)
            rejected = sum(o.status == "rejected" for o in outcomes)
            failed = sum(o.status == "exception" for o in outcomes)
            print(f"[worker {worker}] {k}/{len(indices)} episodes, {rejected} rejected, "
                  f"{failed} exceptions, maxrss {sample.maxrss_mib:.1f} MiB, traced "
                  f"{sample.traced_mib:.1f} MiB, {time.perf_counter() - t0:.0f} s",
                  file=sys.stderr, flush=True)
    tracemalloc.stop()
    return ChunkReport(worker, outcomes, memory)


def _chunk(job: tuple[int, int, Sequence[int]]) -> ChunkReport:
    """:func:`run_chunk` as the runner's unit of work (one job per process)."""
    return run_chunk(*job)


# ---------------------------------------------------------------------------- summary
def memory_lines(report: ChunkReport) -> list[str]:
    label = f"worker {report.worker}"
    warm = next((s for s in report.memory if s.episodes == WARMUP), None)
    if warm is None or not report.memory:
        return [f"  {label}: fewer than {WARMUP} episodes, no growth figure"]
    end = report.memory[-1]
    return [
        f"  {label}: at {warm.episodes} episodes maxrss {warm.maxrss_mib:.1f} MiB, traced "
        f"{warm.traced_mib:.1f} MiB; at {end.episodes} episodes maxrss {end.maxrss_mib:.1f} MiB, "
        f"traced {end.traced_mib:.1f} MiB; growth maxrss {end.maxrss_mib - warm.maxrss_mib:+.1f}"
        f" MiB, traced {end.traced_mib - warm.traced_mib:+.2f} MiB",
    ]


def summarize(reports: Sequence[ChunkReport], wall_s: float) -> int:
    """Print the summary; return the exit code."""
    outcomes = sorted((o for r in reports for o in r.outcomes), key=lambda o: o.spec.index)
    exceptions = [o for o in outcomes if o.status == "exception"]
    rejected = sum(o.status == "rejected" for o in outcomes)
    findings = [(o, f) for o in outcomes for f in o.nan_findings]
    violations = [o for o in outcomes if o.budget_violations]
    by_policy = {p: sum(o.spec.policy == p and o.status == "ok" for o in outcomes)
                 for p in POLICIES}

    print("\n=== soak summary ===")
    print(f"episodes:          {len(outcomes)} ({len(outcomes) - rejected - len(exceptions)} "
          f"completed, {rejected} rejected configs, {len(exceptions)} exceptions)")
    print(f"completed by policy: {by_policy}")
    print(f"exceptions:        {len(exceptions)}")
    for o in exceptions[:SHOW_EXCEPTIONS]:
        print(f"--- {o.spec.describe()}\n{o.traceback.rstrip()}")
    print(f"NaN findings:      {len(findings)} (in {len({o.spec.index for o, _ in findings})} "
          f"episodes)")
    for o, f in findings[:SHOW_FINDINGS]:
        print(f"  - {f}  [{o.spec.describe()}]")
    print(f"budget violations: {sum(o.budget_violations for o in violations)} "
          f"(in {len(violations)} episodes)")
    for o in violations[:SHOW_FINDINGS]:
        print(f"  - {o.budget_violations}  [{o.spec.describe()}]")
    invalid = [(o, f) for o in outcomes for f in o.invalid_findings]
    tried = sum(o.invalid_tried for o in outcomes)
    print(f"invalid actions:   {tried} tried, {len(invalid)} not refused as required")
    for o, f in invalid[:SHOW_FINDINGS]:
        print(f"  - {f}  [{o.spec.describe()}]")
    print("memory (per process, after a warm-up of "
          f"{WARMUP} episodes; samples every {MEMORY_EVERY}):")
    for report in sorted(reports, key=lambda r: r.worker):
        for line in memory_lines(report):
            print(line)
    print(f"wall time:         {wall_s:.1f} s")
    failures = sum(o.failed for o in outcomes)
    print(f"counts: episodes {len(outcomes)}, invalid actions tried {tried}, failures {failures}")
    failed = failures > 0
    print("result:            " + ("FAIL" if failed else "OK"))
    return 1 if failed else 0


# ---------------------------------------------------------------------------- CLI
def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m iknap_bench.soak", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=1000, help="episodes to run (1000)")
    parser.add_argument("--seed", type=int, default=0, help="master seed (0)")
    parser.add_argument("--workers", type=int, default=1, help="processes (1)")
    args = parser.parse_args(argv)
    if args.episodes < 1 or args.workers < 1 or args.seed < 0:
        parser.error("--episodes and --workers must be >= 1, --seed >= 0")

    t0 = time.perf_counter()
    workers = min(args.workers, args.episodes)
    jobs = [(w, args.seed, range(w, args.episodes, workers)) for w in range(workers)]
    reports = []
    for (w, _, _), report in Pool(workers=workers, warm=False).map(_chunk, jobs):
        if not isinstance(report, ChunkReport):  # the process itself failed
            raise RuntimeError(f"soak worker {w} failed: {report.get('error')}")
        reports.append(report)
    return summarize(reports, time.perf_counter() - t0)


if __name__ == "__main__":
    sys.exit(main())
