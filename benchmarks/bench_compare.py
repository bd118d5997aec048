"""Paired speed comparison of this checkout against another revision, in one run.

Machines differ about 2x for the same code, so an absolute figure measured on one machine says
little about a goal met on another. This benchmark measures the ratio instead: the working tree
(``HEAD`` here; or a revision given by ``--new``) and a git revision (``REF``, checked out into
a temporary worktree) run the same
workloads *at the same time*, one per CPU core (``taskset``), swapping cores every round, so
that both arms share whatever else the machine is doing. Each round gives one ratio
``HEAD / REF`` per figure; the summary is their geometric mean, printed with the range. Cores
of a virtual machine can differ in speed by several per cent: over an even number of rounds
each arm ran half of them on each core, and the core's factor cancels from the geometric mean
(it would not from a median), so the round count must be even.

    python -m iknap_bench.bench_compare HEAD~1                  # default: 6 rounds
    python -m iknap_bench.bench_compare REF --new REV --rounds 5 --episodes 2
    python -m iknap_bench.bench_compare REF --markdown docs/speed/compare.md

The workloads use only the public API (``iknap_env.parallel_env``, ``env.unwrapped.uplink``,
``iknap_policies.make`` / ``to_actions``), so any revision with that API can be the reference:

- ``env default``: the PettingZoo env at the default config, a fixed random action per agent
  per episode (``bench_speed``'s env line): env steps per wall s;
- ``RL loop iknap`` / ``RL loop random_pairwise``: ``env.step(to_actions(sel.select(
  env.unwrapped.uplink()), env))`` at 10 + 10 robots/workers, ``comm_hz`` 10, 60 simulated s
  (``bench_speed``'s RL-loop lines): simulated s per wall s.

Each arm is a fresh ``python -P`` process whose import path is a folder of links to that
revision's package folders (``iknap_env``, and ``iknap_policies`` / ``iknap_bench`` from their
``package-dir`` folders), so the two arms import different code from one venv; a first round
compiles and caches both arms' numba kernels and is not counted. Every arm also reports the
env steps it ran: when the two arms ran different episodes (the world changed between the
revisions), the ratio is flagged, since it compares different work.

With ``--reference-figures`` the ratios are also applied to the figures measured at ``REF`` on
the machine that measured them (e.g. the README's ``2022,261`` for env steps/s and the iKnap
RL loop's sim-s/s): the figures HEAD would reach there, and whether the speed goals hold.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: figure name -> (unit, goal from docs/design.md "Speed goals", or None)
FIGURES: dict[str, tuple[str, float | None]] = {
    "env default": ("env steps per wall s", 2000.0),
    "RL loop iknap": ("sim-s per wall s", 200.0),
    "RL loop random_pairwise": ("sim-s per wall s", None),
}

#: The repo folder each installed package is imported from (pyproject's package-dir).
PACKAGE_DIRS = {"iknap_env": "iknap_env", "iknap_policies": "policies",
                "iknap_bench": "benchmarks"}

REPO = Path(__file__).resolve().parent.parent


# --------------------------------------------------------------------------------- the worker
# Runs inside an arm's process: imports only that arm's packages, through the public API.

def _env_default(episodes: int, seed: int) -> tuple[float, int]:
    import iknap_env
    import iknap_policies

    wall, steps = 0.0, 0
    for ep in range(episodes):
        env = iknap_env.parallel_env()
        env.reset(seed=seed + ep)
        base = env.unwrapped
        n, m = base.config.n_robots, base.config.n_humans
        requests = np.random.default_rng(seed + ep).integers(0, 2, (n, n, m)) == 1
        t0 = time.perf_counter()
        while env.agents:
            env.step(iknap_policies.to_actions(requests, env))
            steps += 1
        wall += time.perf_counter() - t0
        env.close()
    return steps / wall, steps


def _rl_loop(selector: str, episodes: int, seed: int) -> tuple[float, int]:
    import iknap_env
    import iknap_policies

    wall, sim_s, steps = 0.0, 0.0, 0
    sel = iknap_policies.make(selector)
    for ep in range(episodes):
        env = iknap_env.parallel_env(n_robots=10, n_humans=10, comm_hz=10.0, max_time_s=60.0)
        env.reset(seed=seed + ep)
        sel.reset(seed + ep)
        base = env.unwrapped
        t0 = time.perf_counter()
        while env.agents:
            env.step(iknap_policies.to_actions(sel.select(base.uplink()), env))
            steps += 1
        wall += time.perf_counter() - t0
        sim_s += base.sim.t
        env.close()
    return sim_s / wall, steps


def worker(episodes: int, seed: int) -> dict[str, dict[str, float]]:
    """Every figure once, in this process: {figure: {"value": ..., "steps": ...}}."""
    out: dict[str, dict[str, float]] = {}
    value, steps = _env_default(episodes, seed)
    out["env default"] = {"value": value, "steps": steps}
    for selector in ("iknap", "random_pairwise"):
        value, steps = _rl_loop(selector, episodes, seed)
        out[f"RL loop {selector}"] = {"value": value, "steps": steps}
    return out


# ------------------------------------------------------------------------------------ the arms

def _package_links(tree: Path, into: Path) -> Path:
    """A folder of links named like the installed packages, to ``tree``'s package folders."""
    into.mkdir(parents=True)
    for name, folder in PACKAGE_DIRS.items():
        src = tree / folder
        if not (src / "__init__.py").is_file():
            raise SystemExit(f"{tree} has no package folder {folder!r} for {name}")
        (into / name).symlink_to(src, target_is_directory=True)
    return into


def _resolve(rev: str, what: str) -> str:
    sha = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--verify", f"{rev}^{{commit}}"],
                         capture_output=True, text=True)
    if sha.returncode != 0:
        raise SystemExit(f"{what} {rev!r} is not a revision of {REPO}: {sha.stderr.strip()}")
    return sha.stdout.strip()


@contextlib.contextmanager
def _worktree(rev: str | None, path: Path) -> Iterator[Path]:
    """``rev`` checked out (detached) into a temporary git worktree at ``path``, removed
    afterwards; ``rev`` None: this checkout's working tree itself."""
    if rev is None:
        yield REPO
        return
    try:  # an interrupted ``add`` leaves a half-made worktree: removed too (or pruned below)
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", "--quiet",
                        str(path), rev], check=True)
        yield path
    finally:
        subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(path)],
                       check=False, capture_output=True)


def _launch(pythonpath: Path, core: int | None, episodes: int,
            seed: int) -> subprocess.Popen[str]:
    cmd = [sys.executable, "-P", str(Path(__file__).resolve()), "--worker",
           "--episodes", str(episodes), "--seed", str(seed)]
    if core is not None:
        cmd = ["taskset", "-c", str(core), *cmd]
    env = dict(os.environ, PYTHONPATH=str(pythonpath), OMP_NUM_THREADS="1")
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _collect(proc: subprocess.Popen[str], arm: str) -> dict[str, dict[str, float]]:
    out, err = proc.communicate()
    if proc.returncode != 0:
        raise SystemExit(f"the {arm} arm failed (exit {proc.returncode}):\n{err[-3000:]}")
    return json.loads(out.strip().splitlines()[-1])


def _cores() -> list[int] | None:
    """Two cores to pin the arms to (None: no taskset, or fewer than two cores usable)."""
    if shutil.which("taskset") is None or not hasattr(os, "sched_getaffinity"):
        return None
    cores = sorted(os.sched_getaffinity(0))
    return cores[:2] if len(cores) >= 2 else None


def compare(ref: str, rounds: int, episodes: int, seed: int,
            new: str | None = None) -> dict[str, Any]:
    """Run both arms ``rounds`` times (plus an uncounted warm-up round), at once, one per core,
    swapping cores each round. ``ref``: a git revision; ``new``: another one, or None for this
    checkout's working tree. Returns the per-round figures of both arms."""
    ref_sha = _resolve(ref, "REF")
    new_sha = None if new is None else _resolve(new, "--new")
    try:
        return _compare_in(ref, ref_sha, new, new_sha, rounds, episodes, seed)
    finally:  # git's record of a worktree whose folder is gone (an interrupted add)
        subprocess.run(["git", "-C", str(REPO), "worktree", "prune"], check=False,
                       capture_output=True)


def _compare_in(ref: str, ref_sha: str, new: str | None, new_sha: str | None, rounds: int,
                episodes: int, seed: int) -> dict[str, Any]:
    cores = _cores()
    with tempfile.TemporaryDirectory(prefix="iknap-compare-") as tmp:
        tmp_path = Path(tmp)
        with _worktree(ref_sha, tmp_path / "ref") as ref_tree, \
                _worktree(new_sha, tmp_path / "new") as new_tree:
            paths = {"HEAD": _package_links(new_tree, tmp_path / "head-packages"),
                     "REF": _package_links(ref_tree, tmp_path / "ref-packages")}
            rows: list[dict[str, Any]] = []
            for r in range(rounds + 1):  # round 0: compile and cache, not counted
                order = ("HEAD", "REF") if r % 2 == 0 else ("REF", "HEAD")
                procs = {arm: _launch(paths[arm], None if cores is None else cores[i],
                                      1 if r == 0 else episodes, seed)
                         for i, arm in enumerate(order)}
                try:
                    got = {arm: _collect(p, arm) for arm, p in procs.items()}
                finally:  # interrupted or an arm failed: stop the other before cleaning up
                    for p in procs.values():
                        if p.poll() is None:
                            p.kill()
                            p.wait()
                if r > 0:
                    rows.append({"round": r, "head_core": order.index("HEAD"), **got})
                    print(round_line(rows[-1]), flush=True)
    return {"ref": ref, "new": new, "rounds": rows, "pinned": cores is not None}


def round_line(row: Mapping[str, Any]) -> str:
    """One round's figures, HEAD / REF, and the core HEAD ran on (0 or 1 of the two used)."""
    return (f"  round {row['round']} (HEAD on core {row['head_core']}): " + "; ".join(
        f"{name} {row['HEAD'][name]['value']:.1f} / {row['REF'][name]['value']:.1f}"
        for name in FIGURES))


def summarise(result: dict[str, Any], reference: Sequence[float] | None = None) -> list[str]:
    """The report's lines: per figure the geometric mean of the rounds' HEAD / REF ratios, their
    range, both arms' medians, and (``reference``: figures measured at REF elsewhere, in
    FIGURES' order up to its length) what the ratio makes of them."""
    rows = result["rounds"]
    lines = []
    for i, (name, (unit, goal)) in enumerate(FIGURES.items()):
        head = [row["HEAD"][name]["value"] for row in rows]
        ref = [row["REF"][name]["value"] for row in rows]
        ratios = [h / r for h, r in zip(head, ref, strict=True)]
        ratio = statistics.geometric_mean(ratios)
        same = all(row["HEAD"][name]["steps"] == row["REF"][name]["steps"] for row in rows)
        line = (f"{name}: HEAD / REF = {ratio:.3f} (range "
                f"{min(ratios):.3f}-{max(ratios):.3f} over {len(rows)} rounds); medians "
                f"HEAD {statistics.median(head):.0f}, REF {statistics.median(ref):.0f} {unit}")
        if not same:
            line += " [the arms ran different episodes: the ratio compares different work]"
        lines.append(line)
        if reference is not None and i < len(reference):
            scaled = reference[i] * ratio
            goal_text = "" if goal is None else (
                f" (goal {goal:.0f}: {'met' if scaled >= goal else 'not met'})")
            lines.append(f"  REF measured {reference[i]:.0f} {unit} on its machine -> HEAD "
                         f"there: {reference[i]:.0f} x {ratio:.3f} = "
                         f"{scaled:.0f}{goal_text}")
    return lines


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m iknap_bench.bench_compare",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("ref", nargs="?", help="the git revision to compare with (REF)")
    ap.add_argument("--new", default=None,
                    help="a git revision to measure as HEAD instead of the working tree (which "
                         "must not change during the run: each arm compiles what it imports)")
    ap.add_argument("--rounds", type=int, default=6,
                    help="counted rounds, an even number (default 6)")
    ap.add_argument("--episodes", type=int, default=3, help="episodes per figure per round")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--reference-figures", default=None,
                    help="comma-separated figures measured at REF on another machine, in the "
                         "order " + ", ".join(FIGURES))
    ap.add_argument("--markdown", type=Path, default=None,
                    help="also write the report, headed by the command, to this file")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    for key in ("rounds", "episodes"):
        if getattr(args, key) < 1:
            ap.error(f"--{key} must be >= 1, got {getattr(args, key)}")
    if args.rounds % 2:
        ap.error(f"--rounds must be even (each arm runs half of the rounds on each core), got "
                 f"{args.rounds}")
    if args.worker:
        print(json.dumps(worker(args.episodes, args.seed)))
        return 0
    if args.ref is None:
        ap.error("REF (a git revision) is required")
    reference = None
    if args.reference_figures is not None:
        try:
            reference = [float(x) for x in args.reference_figures.split(",")]
        except ValueError:
            ap.error(f"--reference-figures must be comma-separated numbers, got "
                     f"{args.reference_figures!r}")
        if not 1 <= len(reference) <= len(FIGURES) or min(reference) <= 0:
            ap.error(f"--reference-figures takes 1 to {len(FIGURES)} positive numbers, got "
                     f"{args.reference_figures!r}")
    described = subprocess.run(["git", "-C", str(REPO), "describe", "--always",
                                *(["--dirty"] if args.new is None else [args.new])],
                               capture_output=True, text=True).stdout.strip()
    head = (f"{args.new} ({described})" if args.new is not None
            else f"working tree at {described}")
    t0 = time.perf_counter()
    # SIGTERM unwinds like Ctrl-C, so the arms are stopped and the worktrees removed
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        result = compare(args.ref, args.rounds, args.episodes, args.seed, args.new)
    except KeyboardInterrupt:
        print("interrupted: the arms were stopped and the temporary worktrees removed",
              file=sys.stderr)
        return 130
    pinned = "one arm per core, cores swapped each round" if result["pinned"] else \
        "not pinned (no taskset or one core)"
    lines = [f"HEAD = {head}, REF = {args.ref}; {args.rounds} rounds after a "
             f"warm-up round, {args.episodes} episodes per figure per round, both arms at once "
             f"({pinned}); {time.perf_counter() - t0:.0f} s",
             *summarise(result, reference)]
    print("\n".join(lines))
    if args.markdown is not None:
        command = " ".join(["python -m iknap_bench.bench_compare",
                            *[a for a in (argv if argv is not None else sys.argv[1:])
                              if a not in ("--markdown", str(args.markdown))]])
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        rounds = [round_line(row) for row in result["rounds"]]  # the per-round log
        args.markdown.write_text("".join(f"    {line}\n"
                                         for line in [f"$ {command}", *lines, *rounds]))
        print(f"wrote {args.markdown}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
