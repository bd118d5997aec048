"""Benchmark runner: run_episode, the CLI's outputs, resume, failures and bad arguments.

Tiny worlds (2 robots, 2 humans, 10 s) keep the whole file well under a minute. This module
also registers ``test_raises`` (a selector that fails on its 3rd call) and
``test_agent_random`` (a per-agent policy): the CLI tests pass ``--import
tests.benchmarks.test_run`` so that worker processes know them too.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import iknap_policies
from iknap_bench import EVAL_SEED_BASE, parse_policy, run_episode
from iknap_bench.episode import make_config, run_selector
from iknap_bench.report import describe, t_quantile
from iknap_bench.run import main
from iknap_env.simulation import Simulation

REPO = Path(__file__).resolve().parents[2]
THIS_MODULE = "tests.benchmarks.test_run"
TINY = {"n_robots": 2, "n_humans": 4, "max_time_s": 10.0}
TIMING = {"optimizer_ms", "wall_s"}


class RaisingSelector:
    """Fails on its third select() call (after the episode has started)."""

    name = "raises"

    def __init__(self) -> None:
        self.last_ms = 0.0
        self.calls = 0

    def reset(self, seed: int | None = None) -> None:
        self.calls = 0

    def select(self, uplink: Any) -> np.ndarray:
        self.calls += 1
        if self.calls >= 3:
            raise RuntimeError("boom from the test selector")
        return np.zeros((uplink.n, uplink.n, uplink.m), dtype=bool)


def _agent_random(p: float = 0.5) -> iknap_policies.AgentPolicySelector:
    return iknap_policies.AgentPolicySelector(iknap_policies.MaskedRandomAgentPolicy(p=p))


iknap_policies.register("test_raises", RaisingSelector, overwrite=True)
iknap_policies.register("test_agent_random", _agent_random, overwrite=True)


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def _without_timing(row: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in row.items() if k not in TIMING}


# ---------------------------------------------------------------------------- run_episode
def test_run_episode_row_has_all_metrics_and_is_deterministic() -> None:
    a = run_episode(TINY, "iknap", EVAL_SEED_BASE)
    b = run_episode(TINY, "iknap", EVAL_SEED_BASE)
    sim = Simulation(make_config(TINY))
    sim.reset(np.random.default_rng(0))
    assert set(sim.metrics(False)) | {"policy", "seed", "optimizer_ms", "wall_s",
                                      "error"} == set(a)
    assert a["error"] == "" and a["policy"] == "iknap" and a["seed"] == EVAL_SEED_BASE
    assert a["optimizer_ms"] > 0 and a["wall_s"] > 0
    assert a.keys() == b.keys()
    assert all(_same(a[k], b[k]) for k in a if k not in TIMING), (a, b)
    other = run_episode(TINY, "iknap", EVAL_SEED_BASE + 1)
    assert any(not _same(a[k], other[k]) for k in ("sim_time", "mean_travel_time",
                                                   "bandwidth_used", "belief_rmse"))


def test_random_policy_with_kwargs_is_seeded() -> None:
    a = run_episode(TINY, "random_pairwise:p=0.3", EVAL_SEED_BASE + 2)
    b = run_episode(TINY, "random_pairwise:p=0.3", EVAL_SEED_BASE + 2)
    assert _without_timing(a) == pytest.approx(_without_timing(b), nan_ok=True)
    assert a["messages_requested"] > 0


def test_env_path_equals_simulation_path() -> None:
    cfg = make_config(TINY)
    via_sim, _ = run_selector(cfg, iknap_policies.make("iknap"), EVAL_SEED_BASE, use_env=False)
    via_env, _ = run_selector(cfg, iknap_policies.make("iknap"), EVAL_SEED_BASE, use_env=True)
    assert via_sim.keys() == via_env.keys()
    assert all(_same(float(via_sim[k]), float(via_env[k])) for k in via_sim), (via_sim,
                                                                               via_env)


def test_per_agent_policy_runs_through_the_env() -> None:
    a = run_episode(TINY, "test_agent_random:p=0.5", EVAL_SEED_BASE)
    b = run_episode(TINY, "test_agent_random:p=0.5", EVAL_SEED_BASE)
    assert a["error"] == ""
    assert a["messages_requested"] > 0
    assert all(_same(a[k], b[k]) for k in a if k not in TIMING)


def test_parse_policy() -> None:
    assert parse_policy("iknap") == ("iknap", {})
    assert parse_policy("random_pairwise:p=0.3") == ("random_pairwise", {"p": 0.3})
    assert parse_policy("random_broadcast:p=1,budget_aware=True") == (
        "random_broadcast", {"p": 1, "budget_aware": True})
    assert parse_policy("ppo:runs/a b/model.zip") == ("ppo", {"path": "runs/a b/model.zip"})
    assert parse_policy("ppo_knapsack:path=m.zip,deterministic=False") == (
        "ppo_knapsack", {"path": "m.zip", "deterministic": False})
    with pytest.raises(ValueError, match=r"unknown policy 'bogus'.*allowed.*iknap"):
        parse_policy("bogus")
    with pytest.raises(ValueError, match="malformed policy argument"):
        parse_policy("random_pairwise:0.3")


def test_run_episode_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="bogus_key"):
        run_episode({"bogus_key": 1}, "none", EVAL_SEED_BASE)
    with pytest.raises(ValueError, match="bandwidth"):
        run_episode({"bandwidth": -1.0}, "none", EVAL_SEED_BASE)
    with pytest.raises(ValueError, match="unknown argument"):
        run_episode(TINY, "random_pairwise:q=1", EVAL_SEED_BASE)
    with pytest.raises(ValueError, match="seed"):
        run_episode(TINY, "none", -3)


def test_failing_selector_is_returned_as_an_error_row() -> None:
    row = run_episode(TINY, "test_raises", EVAL_SEED_BASE)
    assert "RuntimeError: boom from the test selector" in row["error"]
    assert row["seed"] == EVAL_SEED_BASE and "makespan" not in row


def test_t_quantile_and_describe() -> None:
    assert t_quantile(1) == pytest.approx(12.7062, abs=1e-4)
    assert t_quantile(2) == pytest.approx(4.3027, abs=1e-4)
    assert t_quantile(19) == pytest.approx(2.0930, abs=1e-4)
    assert t_quantile(10_000_000) == pytest.approx(1.95996, abs=1e-3)
    s = describe([1.0, 2.0, 3.0, math.nan])
    assert (s.mean, s.n) == (2.0, 3)
    assert s.ci95 == pytest.approx(t_quantile(2) * 1.0 / math.sqrt(3))


# ---------------------------------------------------------------------------- CLI
def _preset(tmp_path: Path) -> Path:
    """Two studies, 14 (study, point, policy) groups, 28 episodes with 2 seeds."""
    preset = {
        "description": "tiny test preset",
        "seeds": 2,
        "base": TINY,
        "policy_overrides": {"unlimited": {"bandwidth": math.inf}},
        "studies": {
            "capability": {
                "policies": ["none", "iknap", "unlimited"],
                "sweeps": [
                    {"name": "noise_alpha", "key": "noise_alpha", "factors": [0, 2]},
                    {"name": "n_walls", "key": "n_walls", "values": [0, 2]},
                ],
            },
            "runtime": {
                "policies": ["iknap"],
                "sweeps": [{"name": "n+m", "keys": ["n_robots", "n_humans"],
                            "values": [[2, 2], [3, 3]]}],
            },
        },
    }
    path = tmp_path / "tiny.json"
    path.write_text(json.dumps(preset))
    return path


def _rows(out: Path) -> list[dict[str, str]]:
    with (out / "episodes.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def _keys(rows: list[dict[str, str]]) -> list[tuple[str, str, str, str]]:
    return [(r["study"], r["point"], r["policy"], r["seed"]) for r in rows]


def test_cli_writes_all_outputs(tmp_path: Path) -> None:
    out = tmp_path / "out"
    code = main(["--study", "all", "--preset", str(_preset(tmp_path)), "--workers", "1",
                 "--out", str(out), "--no-progress"])
    assert code == 0
    rows = _rows(out)
    assert len(rows) == 28 and len(set(_keys(rows))) == 28
    row = rows[0]
    for col in ("study", "point", "param", "value", "x", "policy", "seed", "seed_offset",
                "error", "makespan", "timeout", "mean_travel_time", "collisions",
                "optimizer_ms", "wall_s", "version", "git_commit", "config.comm.bandwidth",
                "config.robots.n_robots", "config.max_time_s"):
        assert col in row, col
    assert {r["seed"] for r in rows} == {str(EVAL_SEED_BASE), str(EVAL_SEED_BASE + 1)}
    assert all(r["error"] == "" for r in rows)
    unlimited = [r for r in rows if r["policy"] == "unlimited"]
    assert unlimited and all(r["config.comm.bandwidth"] == "inf" for r in unlimited)
    walls = {r["value"] for r in rows if r["param"] == "n_walls"}
    assert walls == {"0", "2"}
    alphas = sorted({float(r["config.sensors.noise_alpha"]) for r in rows
                     if r["param"] == "noise_alpha"})
    assert alphas[0] == 0.0 and alphas[1] == pytest.approx(
        2 * make_config({}).sensors.noise_alpha)
    with (out / "summary.csv").open(newline="") as f:
        summary = list(csv.DictReader(f))
    assert len(summary) == 14
    assert {"makespan_mean", "makespan_std", "makespan_ci95", "makespan_n", "timeouts",
            "optimizer_ms_mean", "messages_dropped_ci95"} <= set(summary[0])
    with (out / "paired.csv").open(newline="") as f:
        paired = list(csv.DictReader(f))
    assert paired and {r["reference"] for r in paired} == {"iknap"}
    assert "iknap" not in {r["policy"] for r in paired}
    for name in ("capability.png", "runtime.png", "report.md", "run.json"):
        assert (out / name).stat().st_size > 0, name
    report = (out / "report.md").read_text()
    assert "![capability](capability.png)" in report and "timed-out" in report


@pytest.mark.statistical
def test_interrupted_run_resumes_without_duplicates(tmp_path: Path) -> None:
    preset = str(_preset(tmp_path))
    out = tmp_path / "out"
    base = ["--study", "capability", "--preset", preset, "--workers", "1", "--out", str(out),
            "--no-progress"]
    assert main([*base, "--seeds", "0:1"]) == 0  # the first half, as if interrupted
    first = _rows(out)
    assert len(first) == 12
    with pytest.raises(SystemExit):  # the folder is taken unless --resume/--overwrite
        main(base)
    assert main([*base, "--resume"]) == 0
    rows = _rows(out)
    assert len(rows) == 24 and len(set(_keys(rows))) == 24
    assert rows[:12] == first  # finished rows are kept as they were
    assert main([*base, "--resume"]) == 0  # nothing left to do
    assert len(_rows(out)) == 24
    with pytest.raises(SystemExit):  # resuming with another config is refused
        main([*base, "--resume", "--set", "bandwidth=7"])


@pytest.mark.statistical
def test_killed_subprocess_loses_no_row(tmp_path: Path) -> None:
    preset = str(_preset(tmp_path))
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "iknap_bench.run", "--study", "capability", "--preset", preset,
           "--workers", "1", "--out", str(out), "--no-progress"]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    log = out / "episodes.csv"
    deadline = time.monotonic() + 40
    while time.monotonic() < deadline and proc.poll() is None:
        if log.exists() and log.read_text().count("\n") >= 4:  # header + 3 rows
            break
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    proc.stderr.close()
    partial = _rows(out)
    assert 3 <= len(partial) < 24
    assert main(["--study", "capability", "--preset", preset, "--workers", "1",
                 "--out", str(out), "--no-progress", "--resume"]) == 0
    rows = _rows(out)
    assert len(rows) == 24 and len(set(_keys(rows))) == 24


@pytest.mark.statistical
def test_failing_policy_is_recorded_and_the_sweep_goes_on(tmp_path: Path) -> None:
    out = tmp_path / "out"
    code = main(["--study", "runtime", "--preset", str(_preset(tmp_path)), "--workers", "2",
                 "--policies", "test_raises", "none", "--import", THIS_MODULE,
                 "--out", str(out), "--no-progress"])
    assert code == 1  # some episodes failed
    rows = _rows(out)
    assert len(rows) == 8
    failed = [r for r in rows if r["error"]]
    assert {r["policy"] for r in failed} == {"test_raises"} and len(failed) == 4
    assert all("boom from the test selector" in r["error"] for r in failed)
    assert all(r["seed"] for r in failed)
    assert all(r["makespan"] != "" or r["timeout"] == "True"
               for r in rows if r["policy"] == "none")
    assert "Failed episodes" in (out / "report.md").read_text()


@pytest.mark.parametrize(("args", "message"), [
    (["--study", "bogus"], "--study 'bogus' is not a study; allowed: capability"),
    (["--study", "runtime", "--preset", "bogus"], "unknown preset 'bogus'; allowed"),
    (["--study", "runtime", "--policies", "bogus"], "unknown policy 'bogus'"),
    (["--study", "runtime", "--policies", "random_pairwise:q=2"], "unknown argument"),
    (["--study", "runtime", "--set", "bogus_key=1"], "unknown config key 'bogus_key'"),
    (["--study", "runtime", "--set", "bandwidth=-1"], "'bandwidth' = -1"),
    (["--study", "runtime", "--set", "bandwidth"], "KEY=VALUE"),
    (["--study", "runtime", "--seeds", "5:2"], "seed range '5:2' is invalid"),
    (["--study", "runtime", "--seeds=-1:3"], "0 <= A < B"),
    (["--study", "runtime", "--seeds", "x"], "seed range 'x'"),
    (["--study", "runtime", "--workers", "0"], "--workers 0 is invalid"),
    (["--study", "runtime", "--address", "auto"], "--address needs --backend ray"),
    (["--study", "runtime", "--import", "no_such_module_xyz"], "no_such_module_xyz"),
])
def test_bad_arguments_give_clear_errors(args: list[str], message: str, tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main([*args, "--out", str(tmp_path / "never")])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "never" / "episodes.csv").exists()


def test_help_describes_studies_and_outputs(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["--help"])
    text = capsys.readouterr().out
    for word in ("capability", "robustness", "runtime", "episodes.csv", "summary.csv",
                 "report.md", "--resume", "1000000"):
        assert word in text, word


@pytest.mark.parametrize("name", __import__("iknap_bench.studies").studies.available_presets())
def test_every_shipped_preset_plans_valid_episodes(name: str) -> None:
    """Each preset in benchmarks/presets loads and every one of its episodes has a valid
    config (plan_tasks validates them), with seeds x points x policies episodes per study."""
    from iknap_bench.studies import load_preset, plan_tasks

    preset = load_preset(name)
    tasks = plan_tasks(preset, sorted(preset.studies))
    expected = sum(len(st.policies) * sum(len(sw.values) for sw in st.sweeps)
                   for st in preset.studies.values()) * preset.seeds
    assert len(tasks) == expected
    assert {t.seed for t in tasks} == set(range(1_000_000, 1_000_000 + preset.seeds))


def _row(policy: str, seed: int, makespan: float, collisions: float = 0.0,
         error: str = "") -> dict[str, str]:
    return {"study": "capability", "param": "n_walls", "point": "n_walls=4", "value": "4",
            "x": "4.0", "policy": policy, "seed": str(seed), "error": error,
            "makespan": "" if math.isnan(makespan) else repr(makespan),
            "mean_travel_time": "10.0", "collisions": repr(collisions), "hard_stops": "1",
            "slowdown_time": "0.0"}


def test_paired_differences_are_per_seed_against_iknap() -> None:
    from iknap_bench.report import paired_differences

    rows = [_row("iknap", 1, 30.0, 1), _row("iknap", 2, 40.0, 2), _row("iknap", 3, 50.0, 0),
            _row("iknap", 4, 35.0, 0),
            # none is slower by 2, 4, 6 on seeds 1-3; seed 4 timed out (NaN) -> left out
            _row("none", 1, 32.0, 3), _row("none", 2, 44.0, 4), _row("none", 3, 56.0, 2),
            _row("none", 4, math.nan, 1),
            # a failed episode has no metrics and is left out of every difference
            _row("random_pairwise", 1, 30.0), _row("random_pairwise", 2, 99.0, error="boom")]
    pairs = {(p.policy, p.metric): p for p in paired_differences(rows)}
    assert {p.reference for p in pairs.values()} == {"iknap"}
    mk = pairs[("none", "makespan")].stats
    assert (mk.n, mk.mean) == (3, pytest.approx(4.0))
    assert mk.ci95 == pytest.approx(t_quantile(2) * 2.0 / math.sqrt(3))  # std of 2, 4, 6 = 2
    assert not pairs[("none", "makespan")].apart  # 4.0 < t(2)·2/√3 ≈ 4.97
    col = pairs[("none", "collisions")]  # differences 2, 2, 2, 1: seed 4 counts here
    assert (col.stats.n, col.stats.mean) == (4, pytest.approx(1.75))
    assert abs(col.stats.mean) > col.stats.ci95 and not col.apart  # 4 seeds: not judged
    five = paired_differences(rows + [_row("iknap", 5, 30.0, 0), _row("none", 5, 33.0, 2)])
    assert next(p for p in five if (p.policy, p.metric) == ("none", "collisions")).apart
    rp = pairs[("random_pairwise", "makespan")].stats  # only seed 1 ran without error
    assert (rp.n, rp.mean) == (1, 0.0) and not pairs[("random_pairwise", "makespan")].apart


def test_paired_differences_equal_numpy_on_random_episodes() -> None:
    from iknap_bench.report import paired_differences

    rng = np.random.default_rng(5)
    ref, other = rng.uniform(20, 60, 25), rng.uniform(20, 60, 25)
    rows = [_row("iknap", s, float(ref[s])) for s in range(25)]
    rows += [_row("ocbc", s, float(other[s])) for s in range(25)]
    p = next(p for p in paired_differences(rows) if p.metric == "makespan")
    d = other - ref
    assert p.stats.mean == pytest.approx(d.mean(), rel=1e-12)
    assert p.stats.ci95 == pytest.approx(t_quantile(24) * d.std(ddof=1) / 5.0, rel=1e-9)
    assert p.apart == (abs(d.mean()) > p.stats.ci95)


# ---------------------------------------------------------------------------- one writer per --out
def test_out_naming_a_file_is_a_usage_error(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "a-file"
    target.write_text("not a folder")
    with pytest.raises(SystemExit) as exc:
        main(["--study", "runtime", "--preset", str(_preset(tmp_path)), "--workers", "1",
              "--out", str(target), "--no-progress"])
    assert exc.value.code == 2
    assert f"--out {str(target)!r} is a file" in capsys.readouterr().err
    assert target.read_text() == "not a folder"


def _start_run(preset: str, out: Path, *extra: str) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "iknap_bench.run", "--study", "capability", "--preset", preset,
           "--out", str(out), "--no-progress", *extra]
    return subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _wait_for_rows(proc: subprocess.Popen[bytes], out: Path, rows: int) -> None:
    log = out / "episodes.csv"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if log.exists() and log.read_text().count("\n") >= rows + 1:
            return
        time.sleep(0.05)
    raise AssertionError(f"the run wrote no {rows} rows in time (exit {proc.poll()})")


@pytest.mark.statistical
def test_a_second_run_on_the_same_out_is_refused(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    preset = str(_preset(tmp_path))
    out = tmp_path / "out"
    base = ["--study", "capability", "--preset", preset, "--workers", "1", "--out", str(out),
            "--no-progress"]
    proc = _start_run(preset, out, "--workers", "1")
    try:
        _wait_for_rows(proc, out, 1)
        for extra in (["--resume"], ["--overwrite"], []):
            with pytest.raises(SystemExit) as exc:
                main([*base, *extra])
            assert exc.value.code == 2
            err = capsys.readouterr().err
            assert f"is in use by another run (pid {proc.pid})" in err, err
        assert proc.poll() is None  # the first run went on untouched
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    assert main([*base, "--resume"]) == 0  # the holder died: its lock went with it
    rows = _rows(out)
    assert len(rows) == 24 and len(set(_keys(rows))) == 24


def test_duplicate_rows_are_refused_by_the_report(tmp_path: Path) -> None:
    from iknap_bench import report

    rows = [_row("iknap", 1, 30.0), _row("iknap", 2, 40.0), _row("none", 1, 35.0),
            _row("iknap", 1, 30.0)]  # a copy of seed 1 is not a third seed
    for build in (report.summarize, report.paired_differences):
        with pytest.raises(ValueError, match=r"1 duplicate .*\('capability', 'n_walls=4', "
                                             r"'iknap', '1'\) x2"):
            build(rows)
    assert report.summarize(rows[:3])  # the same rows without the copy are fine
    out = tmp_path / "out"
    assert main(["--study", "runtime", "--preset", str(_preset(tmp_path)), "--workers", "1",
                 "--seeds", "0:1", "--out", str(out), "--no-progress"]) == 0
    log = out / "episodes.csv"
    lines = log.read_text().splitlines(keepends=True)
    log.write_text("".join([*lines, lines[1]]))  # a row written twice
    with pytest.raises(ValueError, match=f"{str(log)!r} hold 1 duplicate"):
        report.write_report(out)
    assert report.main([str(out)]) == 1
    with pytest.raises(SystemExit) as exc:  # and a resume of that folder stops at once
        main(["--study", "runtime", "--preset", str(_preset(tmp_path)), "--workers", "1",
              "--out", str(out), "--no-progress", "--resume"])
    assert exc.value.code == 2


def _children(pid: int) -> set[int]:
    """The live (not zombie) descendants of ``pid``, from /proc."""
    parent_of: dict[int, int] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if fields[0] != "Z":
            parent_of[int(stat.parent.name)] = int(fields[1])
    found, frontier = set(), {pid}
    while frontier:
        frontier = {c for c, p in parent_of.items() if p in frontier} - found
        found |= frontier
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


@pytest.mark.statistical
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")
def test_workers_exit_when_the_run_is_killed(tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = _start_run(str(_preset(tmp_path)), out, "--workers", "2")
    workers: set[int] = set()
    try:
        _wait_for_rows(proc, out, 1)
        workers = {c for c in _children(proc.pid)
                   if b"spawn_main" in Path(f"/proc/{c}/cmdline").read_bytes()}
        assert len(workers) == 2, workers
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(_alive(w) for w in workers):
            time.sleep(0.05)
        assert not [w for w in workers if _alive(w)], "workers outlived the killed run"
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
        for w in workers:  # should the test fail: leave no orphan behind
            if _alive(w):
                os.kill(w, signal.SIGKILL)
