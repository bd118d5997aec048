"""The experiment runner: arms × points × seeds -> jobs -> one resumable episode log.

Every tool of the benchmark (``run``, the gate, the paired arms, the learned report, the panel, the
tuner and the soak) runs its episodes through this module:

* :class:`Experiment` turns arms (name -> policy and config overrides), points (name -> config)
  and seeds into :class:`Job` s, each with the key it is logged under;
* :class:`Pool` runs jobs on local processes or on Ray and yields each result as it finishes.
  A pool worker exits when the run's process dies, even by ``kill -9``
  (:func:`exit_with_parent`); a job that raises becomes a row with ``error`` set;
* :class:`JsonlLog` (one ``{"key", "row"}`` JSON line per episode) and :class:`CsvLog`
  (``episodes.csv``, one row per line) are append-only: each line is written with one
  ``write`` on an ``O_APPEND`` descriptor and ``fsync``-ed, so a run killed at any moment keeps
  every finished episode, and a torn last line is cut off when the log is opened again. A
  JSON-lines log is locked (``flock``) while open, and :class:`OutLock` locks a results
  folder: two runs never write one log;
* :func:`pending` is the jobs a log does not hold yet (or holds from another config: a row
  recorded with a digest that no longer matches), :func:`run_jobs` runs them, appending each
  row as it finishes, and :func:`rows` reads the logged rows of jobs back, in job order;
* :func:`redigest` re-stamps stale rows whose episodes did not change (a new config field at a
  default that changes nothing): it first re-runs a sample of them -- one per distinct config
  and one per distinct policy -- and rewrites nothing unless each re-run row equals its
  logged row.

The episode itself is :func:`iknap_bench.episode.run_episode` (the one episode loop, which lives
with the policies because the trainers evaluate through it too); :func:`record` is the unit of
work of a job.
"""

from __future__ import annotations

import contextlib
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
import signal
import sys
import threading
import time
from collections.abc import Callable, Generator, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from iknap_bench.episode import episode_digest, format_error, run_episode
from iknap_env import metrics as metric_table

__all__ = ["Job", "Experiment", "Pool", "JsonlLog", "CsvLog", "OutLock", "record", "pending",
           "run_jobs", "redigest", "rows", "by_arm", "interruptible", "exit_with_parent", "cell"]

LOCK_FILE = ".lock"


# ---------------------------------------------------------------------------- jobs
@dataclass(frozen=True)
class Job:
    """One episode: ``policy`` on ``config`` with ``seed``, logged under ``key``.

    ``record``: the metrics its row keeps (missing ones are NaN); ``labels``: fields copied
    into its row as they are (e.g. the arm and the seed); ``digest``: when set, the
    :func:`iknap_bench.episode.episode_digest` of what it runs, stored in its row, and a
    logged row with another digest is stale (:func:`pending` runs it again); ``wall``:
    whether its row keeps the episode's wall time (``wall_s``, ms precision)."""

    key: str
    policy: str
    config: Mapping[str, Any]
    seed: int
    arm: str = ""
    point: str = ""
    record: tuple[str, ...] = ()
    labels: Mapping[str, Any] = field(default_factory=dict)
    digest: str = ""
    wall: bool = False


def _gate_key(job: Job) -> str:
    return json.dumps([job.arm, job.seed, {k: str(v) for k, v in sorted(job.config.items())}])


@dataclass(frozen=True)
class Experiment:
    """Arms × points × seeds: every arm (name -> (policy, config overrides)) at every point
    (name -> config) on every seed, each job's config ``{**base, **point, **overrides}``.

    ``key(job)`` names a job in its log (default: arm, seed and config); ``record`` and
    ``labels(job)`` shape its row (:class:`Job`); ``digest``: rows carry the digest of what
    they ran and stale ones run again."""

    arms: Mapping[str, tuple[str, Mapping[str, Any]]]
    seeds: Sequence[int]
    base: Mapping[str, Any] = field(default_factory=dict)
    points: Mapping[str, Mapping[str, Any]] = field(default_factory=lambda: {"": {}})
    record: tuple[str, ...] = ()
    key: Callable[[Job], str] = _gate_key
    labels: Callable[[Job], Mapping[str, Any]] = lambda job: {}
    digest: bool = False
    wall: bool = False

    def jobs(self) -> list[Job]:
        """In arm, point, seed order."""
        out = []
        digests: dict[str, str] = {}
        for arm, (policy, overrides) in self.arms.items():
            for point, config in self.points.items():
                cfg = {**self.base, **config, **overrides}
                digest = ""
                if self.digest:
                    ck = json.dumps([policy, cfg], sort_keys=True, default=str)
                    if ck not in digests:
                        digests[ck] = episode_digest(policy, cfg)
                    digest = digests[ck]
                for seed in self.seeds:
                    job = Job("", policy, cfg, seed, arm, point, self.record, {}, digest,
                              self.wall)
                    out.append(Job(self.key(job), policy, cfg, seed, arm, point, self.record,
                                   dict(self.labels(job)), digest, self.wall))
        return out


def record(job: Job) -> dict[str, Any]:
    """Run ``job``'s episode -> its log row: the metrics of ``job.record`` (NaN when the
    episode has none, e.g. a failed one), ``timeout``, ``error``, then ``job.labels``, the
    wall time and the digest where the job asks for them."""
    t0 = time.perf_counter()
    row = run_episode(dict(job.config), job.policy, job.seed)
    out: dict[str, Any] = {k: row.get(k, math.nan) for k in job.record}
    if job.wall:
        out["wall_s"] = round(time.perf_counter() - t0, 3)
    timeout = row.get("timeout", False)
    out["timeout"] = bool(timeout) if timeout == timeout else False
    out["error"] = row.get("error", "")
    out.update(job.labels)
    if job.digest:
        out["digest"] = job.digest
    return out


# ---------------------------------------------------------------------------- locks
def _lock(fd: int, what: str, holder: Callable[[], str] = lambda: "") -> None:
    """An exclusive, non-blocking ``flock`` on ``fd``; ValueError when another process holds
    it (the kernel drops it when the holder's process ends, however it ends)."""
    try:
        import fcntl
    except ImportError:  # no flock (Windows): not guarded
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        pid = holder()
        if exc.errno not in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
            raise ValueError(f"{what}: cannot lock it: {exc}") from exc
        raise ValueError(
            f"{what} is in use by another run{f' (pid {pid})' if pid else ''}; one run writes "
            "it at a time: wait for that run to finish, or choose another") from None


class OutLock:
    """The one writer of a results folder: an exclusive ``flock`` on ``<out>/.lock``, held
    from before its episode log is opened until its report is written, and released by the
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
        fd = self._fd
        try:
            _lock(fd, f"--out {str(out)!r}",
                  lambda: os.pread(fd, 32, 0).decode(errors="replace").strip() or "?")
        except ValueError:
            os.close(fd)
            raise
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)

    def release(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)  # drops the flock
            self._fd = -1


# ---------------------------------------------------------------------------- logs
def _cut_torn_line(path: Path) -> None:
    """Drop a last line without its newline (a write cut short), so the next append starts
    a line of its own."""
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with path.open("r+b") as f:
            f.truncate(data.rfind(b"\n") + 1)


def _append(fd: int, text: str) -> None:
    os.write(fd, text.encode())
    os.fsync(fd)


class JsonlLog:
    """Finished episodes as JSON lines ``{"key": KEY, "row": ROW}``, appended with one
    ``write`` + ``fsync`` each and locked while open (ValueError if another run holds it).
    ``done`` maps each key to its row (the last one logged). ``path`` None: kept in memory
    only."""

    def __init__(self, path: Path | None) -> None:
        self.path = path
        self.done: dict[str, dict[str, Any]] = {}
        self._fd: int | None = None
        if path is None:
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            _lock(fd, f"the episode log {str(path)!r}")
        except ValueError:
            os.close(fd)
            raise
        self._fd = fd
        _cut_torn_line(path)
        for line in path.read_text(encoding="utf-8").splitlines():
            rec = json.loads(line)
            self.done[rec["key"]] = rec["row"]

    def append(self, key: str, row: Mapping[str, Any]) -> None:
        self.done[key] = dict(row)
        if self._fd is not None:
            _append(self._fd, json.dumps({"key": key, "row": row}) + "\n")

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> JsonlLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def cell(value: Any) -> str:
    """One CSV cell. Floats round-trip (``repr``); ``None`` is empty; newlines are escaped so
    that every row stays on one line."""
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    return str(value).replace("\\", "\\\\").replace("\r", "\\r").replace("\n", "\\n")


class CsvLog:
    """A CSV episode log: header once, then one row per finished episode, appended
    atomically. ``columns`` fixes the header of a new file; an existing file keeps its own
    (``resume``). ``done`` holds the rows already present by ``key_of(row)``; two rows with
    one key are refused (two runs wrote the file at once)."""

    def __init__(self, path: Path, columns: Sequence[str], *, resume: bool,
                 key_of: Callable[[Mapping[str, str]], Any]) -> None:
        self.path = path
        self.done: dict[Any, dict[str, str]] = {}
        if path.exists() and path.stat().st_size > 0:
            if not resume:
                raise ValueError(f"{str(path)!r} exists; pass --resume to continue that run, "
                                 "--overwrite to start over, or choose another --out")
            _cut_torn_line(path)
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
                    key = key_of(row)
                    if key in self.done:
                        duplicates.append(key)
                    self.done[key] = row
                if duplicates:
                    raise ValueError(
                        f"cannot resume: {str(path)!r} holds {len(duplicates)} duplicate "
                        f"rows, e.g. {duplicates[:3]} (two runs wrote to it at once?); delete "
                        "the extra lines or use another --out")
            self._fd = os.open(path, os.O_WRONLY | os.O_APPEND)
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            self.columns = list(columns)
            self._fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_TRUNC, 0o644)
            self._write_line(self.columns)

    def _write_line(self, cells: Iterable[str]) -> None:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(list(cells))
        _append(self._fd, buf.getvalue())

    def append(self, row: Mapping[str, Any]) -> None:
        extra = sorted(set(row) - set(self.columns))
        if extra:
            raise ValueError(f"{str(self.path)!r} has no columns {extra} (written by another "
                             "version?); use a new --out or --overwrite")
        self._write_line(cell(row.get(c)) for c in self.columns)

    def close(self) -> None:
        os.close(self._fd)


# ---------------------------------------------------------------------------- running
def pending(jobs: Iterable[Job], log: JsonlLog) -> list[Job]:
    """The distinct jobs (by key, first seen first) that ``log`` does not hold, or holds
    from another config (a digest that differs from the job's)."""
    out: dict[str, Job] = {}
    for job in jobs:
        if job.key in out:
            continue
        row = log.done.get(job.key)
        if row is None or (job.digest and row.get("digest") != job.digest):
            out[job.key] = job
    return list(out.values())


def run_jobs(todo: Sequence[Job], log: JsonlLog, pool: Pool,
             on_row: Callable[[Job, Mapping[str, Any]], None] | None = None,
             work: Callable[[Job], Mapping[str, Any]] = record) -> int:
    """Run ``todo`` on ``pool`` with ``work`` (:func:`record`: the job's episode), appending
    each row to ``log`` as it finishes (then calling ``on_row``); returns how many ran."""
    ran = 0
    with interruptible():
        results = pool.map(work, todo)
        try:
            for job, row in results:
                log.append(job.key, row)
                ran += 1
                if on_row is not None:
                    on_row(job, row)
        finally:
            results.close()
    return ran


#: row fields a re-run may change without the episode having changed (and the metrics the
#: benchmark times around the episode, e.g. ``optimizer_ms``)
_UNSTABLE = ("wall_s", "digest")


def _unstable(name: str) -> bool:
    return name in _UNSTABLE or any(m.name == name and m.measured_by != "simulation"
                                    for m in metric_table.METRICS)


def _same(a: Any, b: Any) -> bool:
    return a == b or (isinstance(a, float) and isinstance(b, float) and a != a and b != b)


def redigest(jobs: Sequence[Job], path: Path, pool: Pool,
             work: Callable[[Job], Mapping[str, Any]] = record) -> tuple[int, int]:
    """Stamp the current digest into the logged rows of ``jobs`` (in the JSON-lines log at
    ``path``) that carry another one, once a sample of them re-run equal to what they logged:
    for every distinct config and every distinct policy among the stale jobs, its first job
    is run again with ``work`` and its row compared field by field (the wall time, the digest
    and the benchmark's timings excepted; NaN equals NaN). Returns (rows re-stamped,
    episodes re-run).

    RuntimeError naming the first differing job, field and both values if any re-run row
    differs: the change altered episodes, nothing is rewritten, and the stale rows must be
    run again (the tool's ordinary run does that)."""
    with JsonlLog(path) as log:
        stale = [j for j in {j.key: j for j in jobs}.values()
                 if j.digest and j.key in log.done and log.done[j.key].get("digest") != j.digest]
        if not stale:
            return 0, 0
        sample: dict[str, Job] = {}
        seen: set[str] = set()
        for job in stale:
            for facet in (json.dumps(job.config, sort_keys=True, default=str), job.policy):
                if facet not in seen:
                    seen.add(facet)
                    sample.setdefault(job.key, job)
        with interruptible():
            results = pool.map(work, list(sample.values()))
            try:
                for job, row in results:
                    logged = log.done[job.key]
                    for name in sorted(set(logged) | set(row)):
                        if _unstable(name):
                            continue
                        a, b = logged.get(name, "<absent>"), row.get(name, "<absent>")
                        if not _same(a, b):
                            raise RuntimeError(
                                f"{job.arm or job.policy}{f' at {job.point}' if job.point else ''}"
                                f" seed {job.seed} (key {job.key}) re-ran with {name} = {b!r}, "
                                f"logged {a!r}: the episodes changed, so their digests are not "
                                "rewritten; run the stale episodes again instead")
            finally:
                results.close()
        want = {j.key: j.digest for j in stale}
        lines = []
        for line in path.read_text(encoding="utf-8").splitlines():
            rec = json.loads(line)
            if rec["key"] in want:
                rec["row"]["digest"] = want[rec["key"]]
            lines.append(json.dumps(rec))
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
        tmp.replace(path)
        return len(stale), len(sample)


def rows(log: JsonlLog, jobs: Iterable[Job]) -> list[dict[str, Any]]:
    """The logged rows of ``jobs``, in their order; RuntimeError naming the first that
    failed (its ``error``)."""
    out = []
    for job in jobs:
        row = log.done[job.key]
        if row.get("error"):
            raise RuntimeError(f"episode {job.arm or job.policy}"
                               f"{f' at {job.point}' if job.point else ''} seed {job.seed} "
                               f"failed: {row['error']}")
        out.append(row)
    return out


def by_arm(log: JsonlLog, jobs: Sequence[Job]) -> dict[str, list[dict[str, Any]]]:
    """Arm -> the logged rows of its jobs, in job order (:func:`rows`)."""
    out: dict[str, list[Job]] = {}
    for job in jobs:
        out.setdefault(job.arm, []).append(job)
    return {arm: rows(log, js) for arm, js in out.items()}


def _on_sigterm(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


@contextlib.contextmanager
def interruptible() -> Iterator[None]:
    """SIGTERM raises KeyboardInterrupt inside the block (as Ctrl-C does), so a terminated run
    stops its workers and closes its log like an interrupted one. A no-op off the main
    thread."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


# ---------------------------------------------------------------------------- workers
#: PR_SET_PDEATHSIG of prctl(2): the signal a process gets when its parent dies
_PR_SET_PDEATHSIG = 1


def exit_with_parent(parent: int) -> None:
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


def _import_all(modules: Sequence[str]) -> None:
    for name in modules:
        importlib.import_module(name)


def _worker_init(parent: int, imports: Sequence[str]) -> None:
    """Initializer of a pool worker: exit with the run's process, import ``imports``."""
    exit_with_parent(parent)
    _import_all(imports)


def _call(work: Callable[[Any], Any], job: Any, imports: Sequence[str]) -> Any:
    """``work(job)`` after importing ``imports``; an exception becomes ``{"error": ...}``."""
    t0 = time.perf_counter()
    try:
        _import_all(imports)
        return work(job)
    except Exception as exc:
        return {"error": format_error(exc), "optimizer_ms": math.nan,
                "wall_s": time.perf_counter() - t0}


def _warm(jobs: Sequence[Any]) -> float:
    """Compile or load the numba kernels of the env and of every policy of the jobs
    (:func:`iknap_bench.warmup.warm_up`, one process per idle core); every policy, since one
    left out would compile in all workers at once. Jobs without a policy warm nothing."""
    from iknap_bench.warmup import warm_up

    policies = list(dict.fromkeys(str(j.policy) for j in jobs if hasattr(j, "policy")))
    return warm_up(policies) if policies else 0.0


@dataclass(frozen=True)
class Pool:
    """How jobs run: ``workers`` local processes (1: in this process), or one Ray task per
    job (``backend="ray"``, on the cluster at ``address`` or a local Ray with ``workers``
    CPUs). ``imports``: modules every worker imports first (e.g. one that registers a custom
    selector); ``warm``: fill the numba cache before a local pool's workers start (instead
    of every worker compiling at once), announced through ``say``."""

    workers: int = 1
    backend: str = "local"
    address: str | None = None
    imports: tuple[str, ...] = ()
    warm: bool = True
    say: Callable[[str], None] | None = None

    def __post_init__(self) -> None:
        if self.workers < 1:
            raise ValueError(f"workers = {self.workers} is invalid; allowed: an integer >= 1")
        if self.backend not in ("local", "ray"):
            raise ValueError(f"backend = {self.backend!r} is invalid; allowed: local, ray")

    def map(self, work: Callable[[Any], Any], jobs: Sequence[Any]
            ) -> Generator[tuple[Any, Any], None, None]:
        """Yield (job, ``work(job)``) as jobs finish. ``work`` is a module-level function
        (workers import it by name). Closing the generator stops the jobs still running."""
        if self.backend == "ray":
            return self._ray(work, jobs)
        return self._local(work, jobs)

    def _local(self, work: Callable[[Any], Any], jobs: Sequence[Any]
               ) -> Generator[tuple[Any, Any], None, None]:
        if not jobs:
            return
        if self.workers == 1:
            for job in jobs:
                yield job, _call(work, job, self.imports)
            return
        if self.warm:
            if self.say is not None:
                self.say("compiling or loading the numba kernels before the workers start "
                         "(about a minute after an install or an edit of the sources, seconds "
                         "otherwise) ...")
            wall = _warm(jobs)
            if self.say is not None:
                self.say(f"numba kernels ready in {wall:.1f} s; starting {self.workers} "
                         "workers")
        ctx = multiprocessing.get_context("spawn")  # no fork of a process holding threads
        pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx,
                                   initializer=_worker_init,
                                   initargs=(os.getpid(), self.imports))
        futures: dict[Future, Any] = {}
        queue = iter(jobs)
        try:
            for job in queue:  # keep a bounded number in flight (cheap cancel on Ctrl-C)
                futures[pool.submit(_call, work, job, self.imports)] = job
                if len(futures) >= 2 * self.workers:
                    break
            while futures:
                done, _ = wait(futures, return_when=FIRST_COMPLETED)
                for fut in done:
                    job = futures.pop(fut)
                    try:
                        result = fut.result()
                    except BrokenProcessPool as exc:
                        raise RuntimeError(
                            "a worker process died (killed or out of memory) while running "
                            f"{getattr(job, 'key', job)} or a neighbour; finished episodes "
                            "are saved, run again to resume") from exc
                    except Exception as exc:  # e.g. a result that cannot be pickled
                        result = {"error": format_error(exc), "optimizer_ms": math.nan}
                    yield job, result
                    nxt = next(queue, None)
                    if nxt is not None:
                        futures[pool.submit(_call, work, nxt, self.imports)] = nxt
        finally:
            pool.shutdown(wait=not futures, cancel_futures=True)

    def _ray(self, work: Callable[[Any], Any], jobs: Sequence[Any]
             ) -> Generator[tuple[Any, Any], None, None]:
        """Ray: ``address`` names an existing cluster (``ray.init(address=...)``, e.g.
        ``auto``), whose nodes must have this package (and the ``imports``) installed in the
        same version; without it a local Ray starts with ``num_cpus=workers`` and this
        process's ``sys.path``. A Ray the caller initialized is used and left running."""
        try:
            import ray
        except ImportError as exc:
            raise ValueError("--backend ray needs Ray: pip install 'iknap-env[ray]' "
                             "(or 'ray[default]')") from exc
        started = False
        if not ray.is_initialized():
            if self.address:
                ray.init(address=self.address, logging_level=logging.WARNING)
            else:  # local: workers import this checkout's packages like the driver does
                path = os.pathsep.join([os.getcwd(), *[p for p in sys.path if p]])
                ray.init(num_cpus=self.workers, include_dashboard=False,
                         logging_level=logging.WARNING,
                         runtime_env={"env_vars": {"PYTHONPATH": path}})
            started = True
        remote = ray.remote(num_cpus=1, max_retries=0)(_call)
        in_flight = max(2 * int(ray.cluster_resources().get("CPU", self.workers)), 2)
        refs: dict[Any, Any] = {}
        queue = iter(jobs)
        try:
            for job in queue:
                refs[remote.remote(work, job, self.imports)] = job
                if len(refs) >= in_flight:
                    break
            while refs:
                done, _ = ray.wait(list(refs), num_returns=1)
                for ref in done:
                    job = refs.pop(ref)
                    try:
                        result = ray.get(ref)
                    except Exception as exc:  # a worker crash, a lost node: record, go on
                        result = {"error": format_error(exc), "optimizer_ms": math.nan}
                    yield job, result
                    nxt = next(queue, None)
                    if nxt is not None:
                        refs[remote.remote(work, nxt, self.imports)] = nxt
        finally:
            for ref in refs:
                ray.cancel(ref, force=True)
            if started:
                ray.shutdown()
