"""The benchmark CLI: the paper's studies in one command, on local processes or on Ray.

Run ``iknap-bench --help`` (= ``python -m iknap_bench.run --help``) for the usage. Module layout:

* :func:`main` parses the arguments, plans the episodes (``iknap_bench.studies``), skips those
  already in ``episodes.csv`` (``--resume``), runs the rest on a backend and writes the report
  (``iknap_bench.report``);
* :func:`execute` is the unit of work a worker runs (process pool or Ray task): one
  :func:`iknap_bench.episode.run_episode`, never raising;
* :class:`EpisodeLog` appends rows to ``episodes.csv``: one row per line, each written with a
  single ``write`` on an ``O_APPEND`` descriptor and ``fsync``-ed, so a run killed at any moment
  keeps every finished episode and never leaves half a row (a torn last line, should the OS
  ever leave one, is cut off on resume);
* :class:`OutLock` makes a run the only writer of its ``--out`` folder (``flock`` on
  ``<out>/.lock``, held until the report is written); a second run on the folder is refused;
* the pool's workers exit when the run's process dies, even by ``kill -9``
  (:func:`_worker_init`).
"""

from __future__ import annotations

import argparse
import csv
import ctypes
import ctypes.util
import errno
import importlib
import io
import json
import logging
import math
import multiprocessing
import os
import re
import signal
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Callable, Generator, Iterable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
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

__all__ = ["main", "execute", "EpisodeLog", "OutLock", "metric_names", "git_commit",
           "parse_set", "parse_value", "check_policies", "policy_problem"]

#: Columns that place a row in its study (then the metrics, timing, provenance and config).
META_COLUMNS = ("study", "point", "param", "value", "x", "policy", "seed", "seed_offset", "error")
TIMING_COLUMNS = ("optimizer_ms", "wall_s")
PROVENANCE_COLUMNS = ("version", "git_commit")
CONFIG_PREFIX = "config."
EPISODES_FILE = "episodes.csv"
LOCK_FILE = ".lock"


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


def cell(value: Any) -> str:
    """One CSV cell. Floats round-trip (``repr``); ``None`` is empty; newlines are escaped so
    that every row stays on one line."""
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    return str(value).replace("\\", "\\\\").replace("\r", "\\r").replace("\n", "\\n")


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
class EpisodeLog:
    """``episodes.csv``: header once, then one row per finished episode, appended atomically.

    ``columns`` fixes the header of a new file; an existing file keeps its own header
    (``resume``). ``done`` holds the rows already present, by (study, point, policy, seed).
    """

    def __init__(self, path: Path, columns: Sequence[str], *, resume: bool) -> None:
        self.path = path
        self.done: dict[tuple[str, str, str, int], dict[str, str]] = {}
        if path.exists() and path.stat().st_size > 0:
            if not resume:
                raise ValueError(f"{str(path)!r} exists; pass --resume to continue that run, "
                                 "--overwrite to start over, or choose another --out")
            self._cut_torn_line()
            with path.open(newline="") as f:
                reader = csv.DictReader(f)
                self.columns = list(reader.fieldnames or [])
                missing = [c for c in columns if c not in self.columns]
                if missing:
                    raise ValueError(f"cannot resume: {str(path)!r} lacks the columns "
                                     f"{missing[:5]}{' ...' if len(missing) > 5 else ''} "
                                     "(another iknap_env version, or not an episodes file); "
                                     "use another --out or --overwrite")
                duplicates = []
                for row in reader:
                    key = (row["study"], row["point"], row["policy"], int(row["seed"]))
                    if key in self.done:
                        duplicates.append(key)
                    self.done[key] = row
                if duplicates:
                    raise ValueError(
                        f"cannot resume: {str(path)!r} holds {len(duplicates)} duplicate "
                        f"(study, point, policy, seed) rows, e.g. {duplicates[:3]} (two runs "
                        "wrote to it at once?); delete the extra lines or use another --out")
            self._fd = os.open(path, os.O_WRONLY | os.O_APPEND)
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            self.columns = list(columns)
            self._fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_TRUNC, 0o644)
            self._write_line(self.columns)

    def _cut_torn_line(self) -> None:
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            with self.path.open("r+b") as f:
                f.truncate(data.rfind(b"\n") + 1)

    def _write_line(self, cells: Iterable[str]) -> None:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(list(cells))
        os.write(self._fd, buf.getvalue().encode())
        os.fsync(self._fd)

    def append(self, row: Mapping[str, Any]) -> None:
        extra = sorted(set(row) - set(self.columns))
        if extra:
            raise ValueError(f"{str(self.path)!r} has no columns {extra} (written by another "
                             "version?); use a new --out or --overwrite")
        self._write_line(cell(row.get(c)) for c in self.columns)

    def close(self) -> None:
        os.close(self._fd)

    def check_config(self, task: Task, config_row: Mapping[str, Any]) -> None:
        """ValueError if the row already logged for ``task`` ran another config."""
        row = self.done[task.key]
        for key, value in config_row.items():
            if key in row and row[key] != cell(value):
                raise ValueError(
                    f"cannot resume: {str(self.path)!r} has {task.key} with {key} = "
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


class OutLock:
    """The one writer of a results folder: an exclusive ``flock`` on ``<out>/.lock``, held
    from before ``episodes.csv`` is opened until the report is written, and released by the
    kernel when the process ends (however it ends). The file holds the holder's PID."""

    def __init__(self, out: Path) -> None:
        """Create ``out`` if needed and take its lock; ValueError if ``out`` is not a folder
        or another process holds the lock."""
        if out.exists() and not out.is_dir():
            raise ValueError(f"--out {str(out)!r} is a file; allowed: a folder (new or of an "
                             "earlier run)")
        try:
            out.mkdir(parents=True, exist_ok=True)
            self.path = out / LOCK_FILE
            self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise ValueError(f"--out {str(out)!r} cannot be used: {exc.strerror or exc}"
                             ) from exc
        try:
            import fcntl

            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except ImportError:  # no flock (Windows): the folder is not guarded
            pass
        except OSError as exc:
            holder = os.pread(self._fd, 32, 0).decode(errors="replace").strip()
            os.close(self._fd)
            if exc.errno not in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                raise ValueError(f"--out {str(out)!r}: cannot lock {str(self.path)!r}: "
                                 f"{exc}") from exc
            raise ValueError(
                f"--out {str(out)!r} is in use by another run (pid {holder or '?'}); one run "
                "writes a results folder at a time: wait for it to finish, or choose another "
                "--out") from None
        os.ftruncate(self._fd, 0)
        os.pwrite(self._fd, f"{os.getpid()}\n".encode(), 0)

    def release(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)  # drops the flock
            self._fd = -1


#: PR_SET_PDEATHSIG of prctl(2): the signal a process gets when its parent dies
_PR_SET_PDEATHSIG = 1


def _exit_with_parent(parent: int) -> None:
    """End this worker when process ``parent`` dies: on Linux the kernel sends SIGKILL
    (``prctl(PR_SET_PDEATHSIG)``); everywhere a daemon thread also checks ``os.getppid()``
    twice a second (the parent may have died before the prctl, or there is no prctl)."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(0.5)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _worker_init(parent: int, imports: Sequence[str]) -> None:
    """Initializer of a pool worker: exit with the run's process, import ``imports``."""
    _exit_with_parent(parent)
    _import_all(imports)


# ---------------------------------------------------------------------------- backends
def run_local(tasks: Sequence[Task], workers: int, imports: Sequence[str],
              say: Callable[[str], None] | None = None
              ) -> Generator[tuple[Task, dict[str, Any]], None, None]:
    """Yield (task, row) as episodes finish, on ``workers`` processes (1: in this process).
    ``say`` receives a line before and after the numba warm-up of a pool (None: silent)."""
    if not tasks:
        return
    if workers == 1:
        for task in tasks:
            yield task, execute(task, imports)
        return
    # compile the numba kernels of the env and of every policy of the run once, before the
    # workers start, instead of every worker compiling them at once (iknap_bench.warmup; one
    # process per idle core). Every policy: a selector left out (aoi's knapsack, say) would
    # compile in all workers at the same time, ~20 s each on a fresh clone.
    from iknap_bench.warmup import warm_up

    if say is not None:
        say("compiling or loading the numba kernels before the workers start (about a "
            "minute after an install or an edit of the sources, seconds otherwise) ...")
    wall = warm_up(list(dict.fromkeys(t.policy for t in tasks)))
    if say is not None:
        say(f"numba kernels ready in {wall:.1f} s; starting {workers} workers")
    ctx = multiprocessing.get_context("spawn")  # no fork of a process holding threads
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init,
                               initargs=(os.getpid(), tuple(imports)))
    futures: dict[Future, Task] = {}
    queue = iter(tasks)
    try:
        for task in queue:  # keep a bounded number in flight (cheap cancel on Ctrl-C)
            futures[pool.submit(execute, task, tuple(imports))] = task
            if len(futures) >= 2 * workers:
                break
        while futures:
            done, _ = wait(futures, return_when=FIRST_COMPLETED)
            for fut in done:
                task = futures.pop(fut)
                try:
                    result = fut.result()
                except BrokenProcessPool as exc:
                    raise RuntimeError(
                        "a worker process died (killed or out of memory) while running "
                        f"{task.key} or a neighbour; finished episodes are saved, rerun "
                        "with --resume") from exc
                except Exception as exc:  # e.g. a result that cannot be pickled
                    result = {"error": format_error(exc), "optimizer_ms": math.nan}
                yield task, result
                nxt = next(queue, None)
                if nxt is not None:
                    futures[pool.submit(execute, nxt, tuple(imports))] = nxt
    finally:
        pool.shutdown(wait=not futures, cancel_futures=True)


def run_ray(tasks: Sequence[Task], workers: int, address: str | None,
            imports: Sequence[str]) -> Generator[tuple[Task, dict[str, Any]], None, None]:
    """Yield (task, row) as Ray tasks finish (one task per episode, 1 CPU each).

    ``address``: an existing cluster (``ray.init(address=...)``, e.g. ``auto``); its nodes
    must have this package (and any ``--import`` module) installed in the same version.
    Without it a local Ray starts with ``num_cpus=workers`` and this process's ``sys.path``.
    A Ray already initialized by the caller is used as it is and left running."""
    try:
        import ray
    except ImportError as exc:
        raise ValueError("--backend ray needs Ray: pip install 'iknap-env[ray]' "
                         "(or 'ray[default]')") from exc
    started = False
    if not ray.is_initialized():
        if address:
            ray.init(address=address, logging_level=logging.WARNING)
        else:  # local: workers import this checkout's packages like the driver does
            path = os.pathsep.join([os.getcwd(), *[p for p in sys.path if p]])
            ray.init(num_cpus=workers, include_dashboard=False, logging_level=logging.WARNING,
                     runtime_env={"env_vars": {"PYTHONPATH": path}})
        started = True
    remote = ray.remote(num_cpus=1, max_retries=0)(execute)
    in_flight = max(2 * int(ray.cluster_resources().get("CPU", workers)), 2)
    refs: dict[Any, Task] = {}
    queue = iter(tasks)
    try:
        for task in queue:
            refs[remote.remote(task, tuple(imports))] = task
            if len(refs) >= in_flight:
                break
        while refs:
            done, _ = ray.wait(list(refs), num_returns=1)
            for ref in done:
                task = refs.pop(ref)
                try:
                    result = ray.get(ref)
                except Exception as exc:  # a worker crash, a lost node: record, go on
                    result = {"error": format_error(exc), "optimizer_ms": math.nan}
                yield task, result
                nxt = next(queue, None)
                if nxt is not None:
                    refs[remote.remote(nxt, tuple(imports))] = nxt
    finally:
        for ref in refs:
            ray.cancel(ref, force=True)
        if started:
            ray.shutdown()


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
    parser.add_argument("--study", default="all", choices=[*STUDIES, "all"],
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


def _on_sigterm(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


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
        log = EpisodeLog(log_path, columns, resume=args.resume)
        todo = []
        for task in tasks:
            if task.key in log.done:
                log.check_config(task, builder.config_columns(task))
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

    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    t0 = time.perf_counter()
    errors = 0
    progress = tqdm(total=len(todo), unit="ep", desc=f"{args.study} ({preset.name})",
                    disable=args.quiet, dynamic_ncols=True, smoothing=0.05)
    if len(todo) < len(tasks):
        progress.write(f"resuming: {len(tasks) - len(todo)} of {len(tasks)} episodes already "
                       f"in {log_path}")
    say = None if args.quiet else progress.write
    results = (run_ray(todo, args.workers, args.address, args.imports)
               if args.backend == "ray" else run_local(todo, args.workers, args.imports, say))
    try:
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
        signal.signal(signal.SIGTERM, previous)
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
