"""The benchmark CLI: the paper's studies in one command, on local processes or on Ray.

Run ``iknap-bench --help`` (= ``python -m iknap_bench.run --help``) for the usage. Module layout:

* :func:`main` parses the arguments, plans the episodes (``iknap_bench.studies``), skips those
  already in ``episodes.csv`` (``--resume``), runs the rest on a backend and writes the report
  (``iknap_bench.report``);
* :func:`execute` is the unit of work a worker runs (process pool or Ray task): one
  :func:`iknap_bench.episode.run_episode`, never raising;
* the episodes run on the experiment runner (:mod:`iknap_bench.runner`): its
  :class:`~iknap_bench.runner.Pool` (local processes that exit with the run, or Ray), its
  :class:`~iknap_bench.runner.CsvLog` (``episodes.csv``, one ``fsync``-ed row per finished
  episode, so a run killed at any moment keeps every finished episode) and its
  :class:`~iknap_bench.runner.OutLock` (the one writer of an ``--out`` folder).
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import re
import subprocess
import sys
import textwrap
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from tqdm import tqdm

import iknap_env
from iknap_bench.cli import add_quiet, add_set, add_version, parse_set, parse_value, prog
from iknap_bench.episode import (
    EVAL_SEED_BASE,
    format_error,
    make_config,
    make_selector,
    run_episode,
)
from iknap_bench.runner import CsvLog, OutLock, Pool, cell, interruptible
from iknap_bench.studies import (
    PRESET_DIR,
    STUDIES,
    STUDY_HELP,
    Preset,
    Task,
    available_presets,
    load_preset,
    parse_seed_range,
    plan_tasks,
    preset_studies,
)
from iknap_env.config import EnvConfig
from iknap_env.metrics import SIMULATION_METRICS

__all__ = ["main", "execute", "OutLock", "metric_names", "git_commit", "parse_set",
           "parse_value", "check_policies", "policy_problem"]

#: Columns that place a row in its study (then the metrics, timing, provenance and config).
META_COLUMNS = ("study", "point", "param", "value", "x", "policy", "seed", "seed_offset", "error")
TIMING_COLUMNS = ("optimizer_ms", "wall_s")
PROVENANCE_COLUMNS = ("version", "git_commit")
CONFIG_PREFIX = "config."
EPISODES_FILE = "episodes.csv"


# ---------------------------------------------------------------------------- helpers
def git_commit() -> str:
    """``git rev-parse HEAD`` of the checkout this package lives in, else ``"unknown"``."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent,
                             capture_output=True, text=True, timeout=5, check=True)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() or "unknown"


def metric_names() -> list[str]:
    """The names of ``Simulation.metrics``, in its order (declared in ``iknap_env.metrics``)."""
    return list(SIMULATION_METRICS)


def _import_all(modules: Sequence[str]) -> None:
    for name in modules:
        importlib.import_module(name)


def execute(task: Task, imports: Sequence[str] = ()) -> dict[str, Any]:
    """Run one task and return :func:`run_episode`'s row. Never raises an ``Exception``: a
    failure (including a bad policy or config reaching a worker) becomes a row with
    ``error`` set, so one episode cannot end a sweep."""
    t0 = time.perf_counter()
    try:
        _import_all(imports)
        return run_episode(dict(task.config), task.policy, task.seed)
    except Exception as exc:
        return {"policy": task.policy, "seed": task.seed, "optimizer_ms": math.nan,
                "wall_s": time.perf_counter() - t0, "error": format_error(exc)}


# ---------------------------------------------------------------------------- the CSV log
def row_key(row: Mapping[str, str]) -> tuple[str, str, str, int]:
    """What an ``episodes.csv`` row is the episode of: (study, point, policy, seed)."""
    return (row["study"], row["point"], row["policy"], int(row["seed"]))


def check_config(log: CsvLog, task: Task, config_row: Mapping[str, Any]) -> None:
    """ValueError if the row already logged for ``task`` ran another config."""
    row = log.done[task.key]
    for key, value in config_row.items():
        if key in row and row[key] != cell(value):
            raise ValueError(
                f"cannot resume: {str(log.path)!r} has {task.key} with {key} = "
                f"{row[key]!r}, this run plans {cell(value)!r} (another --set or preset, "
                "or the iknap_env defaults changed since); use the same settings as the "
                "interrupted run, or another --out")


class RowBuilder:
    """Turns a task and its :func:`execute` result into a full ``episodes.csv`` row."""

    def __init__(self, seed_base: int, version: str, commit: str) -> None:
        self.seed_base = seed_base
        self.version, self.commit = version, commit
        self._configs: dict[str, dict[str, Any]] = {}

    def config_columns(self, task: Task) -> dict[str, Any]:
        key = json.dumps(dict(task.config), sort_keys=True, default=str)
        if key not in self._configs:
            flat = make_config(task.config).flat_dict()
            self._configs[key] = {CONFIG_PREFIX + k: v for k, v in flat.items()}
        return self._configs[key]

    def row(self, task: Task, result: Mapping[str, Any]) -> dict[str, Any]:
        row: dict[str, Any] = {
            "study": task.study, "point": task.point, "param": task.param,
            "value": task.value, "x": task.x, "policy": task.policy, "seed": task.seed,
            "seed_offset": task.seed - self.seed_base,
        }
        row.update({k: v for k, v in result.items() if k not in ("policy", "seed")})
        row.update(version=self.version, git_commit=self.commit)
        row.update(self.config_columns(task))
        return row


# ---------------------------------------------------------------------------- fail fast
def policy_problem(selector: Any, config: EnvConfig) -> str | None:
    """Why ``selector`` cannot run episodes of ``config``, or None. Asks the selector's own
    ``check_config(config)`` (raising ValueError) when it has one; a learned selector's
    checkpoint (``meta`` with ``n_robots`` / ``n_humans``) must match the point's sizes."""
    check = getattr(selector, "check_config", None)
    if callable(check):
        try:
            check(config)
        except ValueError as exc:
            return str(exc)
    meta = getattr(selector, "meta", None)
    if isinstance(meta, Mapping) and {"n_robots", "n_humans"} <= set(meta):
        trained = (int(meta["n_robots"]), int(meta["n_humans"]))
        if trained != (config.n_robots, config.n_humans):
            where = getattr(selector, "path", "")
            return (f"checkpoint {where!r} was trained for n_robots={trained[0]}, "
                    f"n_humans={trained[1]}; this point has n_robots={config.n_robots}, "
                    f"n_humans={config.n_humans}")
    return None


def check_policies(tasks: Sequence[Task]) -> None:
    """Reject, before the first episode, a policy that cannot run at some study point
    (a checkpoint trained for other sizes, a selector's own ``check_config``): ValueError
    naming the policy, the study, the point and the reason. Each selector is built once;
    each (policy, point) is checked once."""
    selectors: dict[str, Any] = {}
    seen: set[tuple[str, str, str]] = set()
    problems: list[str] = []
    for task in tasks:
        key = (task.policy, task.study, task.point)
        if key in seen:
            continue
        seen.add(key)
        if task.policy not in selectors:
            selectors[task.policy] = make_selector(task.policy)
        problem = policy_problem(selectors[task.policy], make_config(task.config))
        if problem:
            problems.append(f"policy {task.policy!r} cannot run at study {task.study!r} point "
                            f"{task.point!r} ({task.param} = {task.value}): {problem}")
    if problems:
        more = f" (and {len(problems) - 3} more points)" if len(problems) > 3 else ""
        raise ValueError("; ".join(problems[:3]) + more + "; allowed: policies that run at "
                         "every point: drop the policy (--policies) or the study")


# ---------------------------------------------------------------------------- CLI
def _preset_help(width: int = 88) -> str:
    """One entry per preset file: its name, seeds per point, studies and the first sentence
    of its description (so that ``--help`` lists every preset there is)."""
    lines = []
    for name in available_presets():
        try:
            data = json.loads((PRESET_DIR / f"{name}.json").read_text())
            description = str(data.get("description", ""))
            first = re.split(r"(?<!Sec)(?<=[a-z0-9)\]])\.\s+(?=[A-Z'\"])", description)[0]
            first = first.rstrip(".") + "."
            extra = (f" [{data.get('seeds', '?')} seeds per point; studies: "
                     f"{', '.join(data.get('studies', {}))}]")
        except (OSError, ValueError, AttributeError) as exc:
            first, extra = f"(unreadable: {exc})", ""
        text = textwrap.wrap(first + extra, width - 14)
        lines.append(f"  {name:<11} " + f"\n{' ' * 14}".join(text))
    return "\n".join(lines)


def _epilog(name: str) -> str:
    """The end of ``--help``: studies, presets, protocol, seeds, outputs and examples, with
    the program called ``name``."""
    from iknap_bench.report import MIN_PAIRED_N

    studies = "\n".join(f"  {study:<11} " + f"\n{' ' * 14}".join(textwrap.wrap(text, 74))
                        for study, text in STUDY_HELP.items())
    return f"""\
studies (--study; default: all):
{studies}
  all         every study the preset defines (quick and paper: capability, robustness,
              runtime), into one output folder; default is not among them

presets (benchmarks/presets/*.json; sweep values, seeds per point, policies):
{_preset_help()}

protocol: one parameter swept at a time, every other one at the EnvConfig defaults. The
paper holds them at half of the largest tested value: preset sweeps given as "factors" test
multiples of the held value up to 2x, so that holds by construction; report.md checks it
per sweep (the default latency, 0 s, is the exception).
seeds: every policy runs on the same scenarios: evaluation seed = {EVAL_SEED_BASE} + offset
(training uses 0 ... {EVAL_SEED_BASE - 1}); the selector is seeded with the episode seed +
2**31.

outputs (in --out, default results/<study>-<preset>):
  episodes.csv  one row per episode: study, point, param, value, x, policy, seed,
                seed_offset, error, every metric of the episode, optimizer_ms (median
                select() time), wall_s, version, git_commit and the full config
                (config.<section>.<field>); appended and fsync-ed per episode
  summary.csv   per study point and policy: mean, std, 95% CI (t), n for makespan,
                mean_travel_time, collisions, slowdown_time, bandwidth_used,
                messages_dropped, optimizer_ms; episodes, timeouts, errors. Makespan is NaN
                for a timed-out episode: means are over finished episodes, timeouts counted
  paired.csv    per study point and policy: the mean difference policy − iKnap over the
                seeds both finished (same scenarios), its std, 95% CI (t), n and whether the
                interval excludes 0 (judged from {MIN_PAIRED_N} seeds on), for makespan,
                mean_travel_time, collisions, hard_stops, slowdown_time
  <study>.png   the paper's figure: makespan (and mean travel time) vs each swept
                parameter, one line per policy, 95% CI (t) bands (error bars where a sweep
                has one point); runtime.png: optimizer ms vs n+m, log scale
  report.md     the tables and the plots
  run.json      how the run was invoked (arguments, version, commit, wall time)

interrupting (Ctrl-C, kill) loses no finished episode; --resume skips the (study, point,
policy, seed) rows already in episodes.csv (failed ones included: delete their lines to
rerun them). One run writes an --out folder at a time (a lock on <out>/.lock); a second
one is refused. Exit status: 0 all episodes ran, 1 some failed (see the error column),
2 bad arguments or --out in use, 130 interrupted.

examples:
  {name}                     # = --study all --preset quick
  {name} --study default --preset paper --seeds 0:20
  {name} --study capability --preset paper --workers 16
  {name} --study robustness --preset paper --policies iknap ocbc \\
      --seeds 0:5 --set max_time_s=120 --set bandwidth=30 --out results/rob-small
  {name} --study all --preset paper --backend ray --address auto
      (every Ray node needs iknap-env installed, same version)
  {name} --study default --policies iknap aoi ppo:policies/learned/checkpoints/ppo
      (a learned checkpoint is a folder, ppo:PATH: e.g. one written by
      iknap-train --method ppo --out PATH)
"""


def build_parser() -> argparse.ArgumentParser:
    name = prog("iknap_bench.run")
    parser = argparse.ArgumentParser(
        prog=name,
        description="Run the iKnap paper's benchmark studies (capability, robustness, "
                    "optimizer runtime) over seeded warehouse scenarios and write CSV rows, "
                    "summary tables with 95% confidence intervals, plots and a report.",
        epilog=_epilog(name), formatter_class=argparse.RawDescriptionHelpFormatter)
    add_version(parser)
    # checked after --import runs (a module may register a study): not argparse choices
    parser.add_argument("--study", default="all", metavar="{" + ",".join([*STUDIES, "all"])
                        + "} or a registered study",
                        help="which study to run (see below; default: all)")
    parser.add_argument("--preset", default="quick", metavar="{" + ",".join(
        available_presets()) + "} or FILE.json",
                        help="sweep values, seeds and policies (default: quick)")
    parser.add_argument("--policies", nargs="+", metavar="POLICY",
                        help="replace the preset's policies: registry names (iknap, aoi, "
                             "iknap_mc, greedy_ratio, ocbc, random_pairwise, random_broadcast, "
                             "none, unlimited), "
                             "NAME:key=value,... (random_pairwise:p=0.3) or ppo:PATH / "
                             "ppo_knapsack:PATH")
    parser.add_argument("--seeds", metavar="A:B",
                        help=f"evaluation seed offsets A..B-1 (seeds {EVAL_SEED_BASE}+A ...); "
                             "default: 0:<preset seeds>")
    add_set(parser, "every episode (a swept key is still swept)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                        help="parallel episodes (local processes, or local Ray CPUs); "
                             "default: the number of CPUs")
    parser.add_argument("--backend", choices=["local", "ray"], default="local",
                        help="local: a process pool; ray: one Ray task per episode")
    parser.add_argument("--address", default=None,
                        help="Ray cluster address (e.g. auto or ray://host:10001); "
                             "default: start a local Ray with --workers CPUs")
    parser.add_argument("--out", type=Path, default=None,
                        help="output folder (default: results/<study>-<preset>)")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--resume", action="store_true",
                       help="continue the run in --out, skipping episodes already logged")
    group.add_argument("--overwrite", action="store_true",
                       help="discard an existing episodes.csv in --out")
    parser.add_argument("--import", dest="imports", action="append", default=[],
                        metavar="MODULE",
                        help="import MODULE in every worker first (e.g. one that calls "
                             "iknap_policies.register for a custom selector); repeatable")
    add_quiet(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.workers < 1:
        parser.error(f"--workers {args.workers} is invalid; allowed: an integer >= 1")
    if args.address and args.backend != "ray":
        parser.error("--address needs --backend ray")
    try:
        _import_all(args.imports)
    except ImportError as exc:
        parser.error(f"--import: {exc}")
    if args.study not in (*STUDIES, "all"):
        parser.error(f"--study {args.study!r} is not a study; allowed: "
                     f"{', '.join([*STUDIES, 'all'])} (or one that an --import module registers)")
    try:
        overrides = parse_set(args.sets)
        preset = load_preset(args.preset, overrides)
        studies = preset_studies(preset, args.study)
        seeds = parse_seed_range(args.seeds) if args.seeds else None
        tasks = plan_tasks(preset, studies, policies=args.policies, seeds=seeds,
                           overrides=overrides)
        check_policies(tasks)
    except ValueError as exc:
        parser.error(str(exc))
    out: Path = args.out or Path("results") / f"{args.study}-{preset.name}"
    try:
        lock = OutLock(out)
    except ValueError as exc:
        parser.error(str(exc))
    try:
        return _run(parser, args, argv, out, preset, studies, seeds, overrides, tasks)
    finally:
        lock.release()


def _run(parser: argparse.ArgumentParser, args: argparse.Namespace,
         argv: Sequence[str] | None, out: Path, preset: Preset, studies: list[str],
         seeds: tuple[int, int] | None, overrides: dict[str, Any],
         tasks: list[Task]) -> int:
    """The run of :func:`main` once its arguments are checked and ``out`` is locked."""
    version, commit = iknap_env.__version__, git_commit()
    builder = RowBuilder(EVAL_SEED_BASE, version, commit)
    columns = [*META_COLUMNS, *metric_names(), *TIMING_COLUMNS, *PROVENANCE_COLUMNS,
               *builder.config_columns(tasks[0]).keys()]
    log_path = out / EPISODES_FILE
    if args.overwrite and log_path.exists():
        log_path.unlink()
    try:
        log = CsvLog(log_path, columns, resume=args.resume, key_of=row_key)
        todo = []
        for task in tasks:
            if task.key in log.done:
                check_config(log, task, builder.config_columns(task))
            else:
                todo.append(task)
    except ValueError as exc:
        parser.error(str(exc))
    (out / "run.json").write_text(json.dumps({
        "argv": list(argv if argv is not None else sys.argv[1:]), "studies": studies,
        "preset": preset.name, "preset_description": preset.description,
        "seeds": list(seeds or (0, preset.seeds)), "set": overrides, "backend": args.backend,
        "workers": args.workers, "version": version, "git_commit": commit,
        "episodes_planned": len(tasks), "episodes_skipped": len(tasks) - len(todo),
    }, indent=2, default=str) + "\n")

    t0 = time.perf_counter()
    errors = 0
    progress = tqdm(total=len(todo), unit="ep", desc=f"{args.study} ({preset.name})",
                    disable=args.quiet, dynamic_ncols=True, smoothing=0.05)
    if len(todo) < len(tasks):
        progress.write(f"resuming: {len(tasks) - len(todo)} of {len(tasks)} episodes already "
                       f"in {log_path}")
    pool = Pool(workers=args.workers, backend=args.backend, address=args.address,
                imports=tuple(args.imports), say=None if args.quiet else progress.write)
    results = pool.map(execute, todo)
    try:
        with interruptible():  # SIGTERM ends the run as Ctrl-C does
            for task, result in results:
                log.append(builder.row(task, result))
                if result.get("error"):
                    errors += 1
                    progress.write(f"episode failed: {task.key}: {result['error']}")
                    progress.set_postfix(failed=errors)
                progress.update(1)
    except KeyboardInterrupt:
        progress.close()
        print(f"\ninterrupted: finished episodes are in {log_path}; continue with the same "
              "arguments plus --resume", file=sys.stderr)
        return 130
    except (RuntimeError, ValueError) as exc:
        progress.close()
        print(f"error: {exc}", file=sys.stderr)
        return 1
    finally:
        results.close()  # stops the workers (or Ray tasks) still running
        log.close()
    progress.close()
    wall = time.perf_counter() - t0

    from iknap_bench.report import write_report

    run_info = json.loads((out / "run.json").read_text())
    run_info["wall_s"] = wall
    (out / "run.json").write_text(json.dumps(run_info, indent=2, default=str) + "\n")
    try:
        written = write_report(out)
    except ValueError as exc:  # e.g. duplicate rows left by an earlier unguarded run
        print(f"error: the report cannot be written: {exc}", file=sys.stderr)
        return 1
    print(f"{len(todo)} episodes in {wall:.1f} s ({errors} failed); wrote "
          + ", ".join(str(p) for p in [log_path, *written]))
    if errors:
        print(f"warning: {errors} episodes failed; see the error column of {log_path}",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
