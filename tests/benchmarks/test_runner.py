"""The experiment runner: jobs from arms × points × seeds, one append-only log per run that
survives a kill, skips what it holds on a rerun and refuses a second writer."""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from iknap_bench.runner import (
    CsvLog,
    Experiment,
    Job,
    JsonlLog,
    OutLock,
    Pool,
    by_arm,
    pending,
    record,
    rows,
    run_jobs,
)

REPO = Path(__file__).resolve().parents[2]
TINY = {"n_robots": 2, "n_humans": 2, "max_time_s": 4.0}

WORK = """\
import os, time

def work(job):
    # one line per call, so the test sees which jobs ran in which run
    with open(os.environ["CALLS"], "a") as f:
        f.write(f"{os.environ['RUN']} {job.key}\\n")
    time.sleep(0.05)
    return {"seed": job.seed, "error": ""}

def boom(job):
    raise RuntimeError(f"no episode for {job.key}")
"""

DRIVER = """\
import sys
from pathlib import Path
sys.path.insert(0, sys.argv[1])
import slow
from iknap_bench.runner import Job, JsonlLog, Pool, pending, run_jobs

if __name__ == "__main__":  # spawned workers import this file too
    jobs = [Job(f"job{i}", "none", {}, i) for i in range(int(sys.argv[3]))]
    with JsonlLog(Path(sys.argv[2])) as log:
        todo = pending(jobs, log)
        print(len(todo), flush=True)
        run_jobs(todo, log, Pool(workers=int(sys.argv[4]), warm=False), work=slow.work)
    print("finished", flush=True)
"""


def _keys(log: Path) -> list[str]:
    return [json.loads(line)["key"] for line in log.read_text().splitlines()]


def _start(tmp_path: Path, run: str, n: int, workers: int) -> subprocess.Popen[str]:
    env = {**os.environ, "CALLS": str(tmp_path / "calls.txt"), "RUN": run,
           "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    return subprocess.Popen([sys.executable, str(tmp_path / "driver.py"), str(tmp_path),
                             str(tmp_path / "log.jsonl"), str(n), str(workers)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env, cwd=tmp_path)


@pytest.mark.statistical
@pytest.mark.parametrize(("sig", "workers"), [(signal.SIGKILL, 2), (signal.SIGTERM, 1)])
def test_a_run_killed_mid_way_loses_nothing_and_the_rerun_runs_each_job_once(
        tmp_path: Path, sig: int, workers: int) -> None:
    (tmp_path / "slow.py").write_text(WORK)
    (tmp_path / "driver.py").write_text(DRIVER)
    n = 40
    log = tmp_path / "log.jsonl"
    proc = _start(tmp_path, "first", n, workers)
    try:
        deadline = time.monotonic() + 120
        while not (log.exists() and len(log.read_bytes().splitlines()) >= 5):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no episode logged in 120 s"
            time.sleep(0.02)
        os.kill(proc.pid, sig)
        proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode != 0  # it did not get to the end
    first = _keys(log)
    assert 5 <= len(first) < n and len(set(first)) == len(first)

    proc = _start(tmp_path, "second", n, workers)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert out.split() == [str(n - len(first)), "finished"]
    keys = _keys(log)
    assert sorted(keys) == sorted(f"job{i}" for i in range(n))  # each job exactly once
    assert keys[: len(first)] == first  # nothing logged was touched
    calls = [line.split() for line in (tmp_path / "calls.txt").read_text().splitlines()]
    assert not {k for run, k in calls if run == "second"} & set(first)  # none ran again


def test_a_locked_log_and_a_locked_folder_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "log.jsonl"
    with JsonlLog(path) as log:
        log.append("a", {"x": 1})
        with pytest.raises(ValueError, match="is in use by another run"):
            JsonlLog(path)
    with JsonlLog(path) as again:  # the holder closed it: free again
        assert again.done == {"a": {"x": 1}}
    lock = OutLock(tmp_path / "out")
    with pytest.raises(ValueError, match=rf"in use by another run \(pid {os.getpid()}\)"):
        OutLock(tmp_path / "out")
    lock.release()
    OutLock(tmp_path / "out").release()


def test_a_torn_last_line_is_cut_and_the_next_row_starts_a_line(tmp_path: Path) -> None:
    path = tmp_path / "log.jsonl"
    with JsonlLog(path) as log:
        log.append("a", {"x": 1})
    with path.open("a") as f:
        f.write('{"key": "b", "row": {"x"')  # a write cut short by a kill
    with JsonlLog(path) as log:
        assert list(log.done) == ["a"]
        log.append("b", {"x": 2})
    assert _keys(path) == ["a", "b"]


def test_a_csv_log_refuses_duplicates_and_cuts_a_torn_line(tmp_path: Path) -> None:
    path = tmp_path / "episodes.csv"
    log = CsvLog(path, ["k", "v"], resume=False, key_of=lambda r: r["k"])
    log.append({"k": "a", "v": 1.5})
    log.close()
    with path.open("a") as f:
        f.write("b,2")
    log = CsvLog(path, ["k", "v"], resume=True, key_of=lambda r: r["k"])
    assert log.done == {"a": {"k": "a", "v": "1.5"}}
    log.append({"k": "a", "v": 3})
    log.close()
    with pytest.raises(ValueError, match="duplicate"):
        CsvLog(path, ["k", "v"], resume=True, key_of=lambda r: r["k"])
    with pytest.raises(ValueError, match="exists; pass --resume"):
        CsvLog(path, ["k", "v"], resume=False, key_of=lambda r: r["k"])


def test_an_experiment_is_every_arm_at_every_point_on_every_seed() -> None:
    exp = Experiment(arms={"a": ("none", {"bandwidth": 5}), "b": ("iknap", {})},
                     seeds=[3, 4], base={"n_robots": 2, "bandwidth": 1},
                     points={"p": {"n_humans": 1}, "q": {"n_humans": 2, "bandwidth": 7}},
                     key=lambda j: f"{j.arm}|{j.point}|{j.seed}",
                     labels=lambda j: {"arm": j.arm})
    jobs = exp.jobs()
    assert [j.key for j in jobs] == [f"{a}|{p}|{s}" for a in "ab" for p in "pq" for s in (3, 4)]
    by_key = {j.key: j for j in jobs}
    assert by_key["a|q|3"].config == {"n_robots": 2, "bandwidth": 5, "n_humans": 2}
    assert by_key["b|q|4"].config == {"n_robots": 2, "bandwidth": 7, "n_humans": 2}
    assert by_key["b|p|4"].policy == "iknap" and by_key["b|p|4"].labels == {"arm": "b"}


def test_pending_skips_logged_jobs_and_reruns_stale_digests() -> None:
    exp = Experiment(arms={"none": ("none", {})}, seeds=[0, 1, 2], base=TINY, digest=True)
    jobs = exp.jobs()
    assert len({j.digest for j in jobs}) == 1 and len(jobs[0].digest) == 16
    log = JsonlLog(None)
    log.append(jobs[0].key, {"digest": jobs[0].digest})
    log.append(jobs[1].key, {"digest": "another config"})
    assert pending([*jobs, *jobs], log) == jobs[1:]
    plain = Experiment(arms={"none": ("none", {})}, seeds=[0, 1], base=TINY).jobs()
    plain_log = JsonlLog(None)
    plain_log.append(plain[1].key, {})  # a row without a digest counts as done
    assert [j.digest for j in plain] == ["", ""] and pending(plain, plain_log) == plain[:1]


def test_record_keeps_the_asked_metrics_labels_and_digest() -> None:
    job = Experiment(arms={"x": ("none", {})}, seeds=[1_000_000], base=TINY,
                     record=("makespan", "collisions", "no_such_metric"), digest=True,
                     labels=lambda j: {"arm": j.arm, "seed": j.seed}, wall=True).jobs()[0]
    row = record(job)
    assert set(row) == {"makespan", "collisions", "no_such_metric", "wall_s", "timeout",
                        "error", "arm", "seed", "digest"}
    assert math.isnan(row["no_such_metric"]) and row["error"] == ""
    assert row["arm"] == "x" and row["seed"] == 1_000_000 and row["digest"] == job.digest
    assert row["timeout"] is (not math.isfinite(row["makespan"]))


def test_a_failed_job_is_an_error_row_and_reading_it_back_names_it(tmp_path: Path) -> None:
    sys.path.insert(0, str(tmp_path))
    (tmp_path / "slow_fail.py").write_text(WORK)
    try:
        import slow_fail

        jobs = [Job("k0", "none", {}, 7, arm="armA"), Job("k1", "none", {}, 8, arm="armB")]
        log = JsonlLog(None)
        assert run_jobs(jobs[:1], log, Pool(), work=slow_fail.boom) == 1
        assert "RuntimeError: no episode for k0" in log.done["k0"]["error"]
        log.append("k1", {"v": 1})
        with pytest.raises(RuntimeError, match="episode armA seed 7 failed: RuntimeError"):
            rows(log, jobs)
        assert by_arm(log, jobs[1:]) == {"armB": [{"v": 1}]}
    finally:
        sys.path.remove(str(tmp_path))


def test_a_pool_refuses_bad_settings() -> None:
    with pytest.raises(ValueError, match="workers = 0 is invalid; allowed: an integer >= 1"):
        Pool(workers=0)
    with pytest.raises(ValueError, match="backend = 'slurm' is invalid; allowed: local, ray"):
        Pool(backend="slurm")


def test_one_mean_ci_formatter_writes_every_table() -> None:
    from iknap_bench.report import format_ci

    assert format_ci(1.234, 0.5) == "1.2 ± 0.5"
    assert format_ci(1.234, 0.5, 2) == "1.23 ± 0.50"
    assert format_ci(60.0, math.nan, 2) == "60.00"  # one value: no interval
    assert format_ci(math.nan, math.nan) == "–"  # no value
    formatting = re.compile(r"f\} ± \{")  # an f-string writing "mean ± half" itself
    others = [p.name for p in sorted((REPO / "benchmarks").glob("*.py"))
              if p.name != "report.py" and formatting.search(p.read_text(encoding="utf-8"))]
    assert others == []


def test_paired_stats_are_the_stats_of_the_per_seed_differences() -> None:
    import numpy as np

    from iknap_bench.report import paired_stats, t_quantile

    rng = np.random.default_rng(3)
    a, b = rng.uniform(20, 60, 12), rng.uniform(20, 60, 12)
    a[4] = math.nan  # a timeout drops out of the pairs
    s = paired_stats([{"m": x} for x in a], [{"m": y} for y in b], "m")
    d = np.delete(a - b, 4)
    assert s.n == 11 and s.mean == pytest.approx(d.mean(), rel=1e-12)
    assert s.ci95 == pytest.approx(t_quantile(10) * d.std(ddof=1) / math.sqrt(11), rel=1e-12)
    with pytest.raises(ValueError):  # rows of different seed counts are not pairs
        paired_stats([{"m": 1.0}], [{"m": 1.0}, {"m": 2.0}], "m")


def test_the_learned_report_labels_its_columns_as_the_metrics_declare() -> None:
    from iknap_bench import learned
    from iknap_env.metrics import label

    assert not hasattr(learned, "LABELS")
    assert label("makespan") == "makespan (s)"
    assert label("mean_travel_time") == "mean travel time (s)"
