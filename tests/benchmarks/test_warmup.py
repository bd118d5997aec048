"""The numba warm-up (iknap_bench.warmup) runs its groups in worker processes or here, and a
failing group does not stop it (best effort: those kernels then compile where first used)."""

from __future__ import annotations

from iknap_bench import warmup


def test_warm_up_in_process(capsys) -> None:
    wall = warmup.warm_up(["iknap"], processes=1, verbose=True)
    out = capsys.readouterr().out
    assert wall > 0
    for group in ("crowd", "control", "selector iknap"):
        assert group in out
    assert "failed" not in out


def test_warm_up_in_worker_processes(monkeypatch, capsys) -> None:
    monkeypatch.setattr(warmup, "WARM_RESET_S", 0.0)  # as on a cold cache: use the processes
    warmup.warm_up([], processes=2, verbose=True)
    out = capsys.readouterr().out
    assert "crowd" in out and "control" in out and "failed" not in out


def test_a_failing_group_is_reported_not_raised() -> None:
    name, _sec, err = warmup._run_group("selector", "no_such_policy")
    assert name == "selector" and err


def test_main_prints_the_total(capsys) -> None:
    warmup.main(["--processes", "1", "iknap"])
    assert "numba kernels compiled or loaded in" in capsys.readouterr().out



def test_default_processes_are_the_idle_cpus(monkeypatch) -> None:
    """One process per idle core: on busy cores, parallel compiling only contends."""
    import os

    cpus = len(os.sched_getaffinity(0))
    assert 1 <= warmup.idle_cpus() <= cpus
    monkeypatch.setattr(os, "getloadavg", lambda: (cpus + 3.0, 0.0, 0.0))
    assert warmup.idle_cpus() == 1
    monkeypatch.setattr(os, "getloadavg", lambda: (0.0, 0.0, 0.0))
    assert warmup.idle_cpus() == cpus


def test_each_stage_is_announced_before_it_runs(monkeypatch, capsys) -> None:
    """A cold warm-up takes a minute or more: every stage says what it does when it starts
    (not only a summary at the end), each group its time as it finishes."""
    seen: dict[str, str] = {}

    def spy(name, original):
        def wrapped(*args):
            seen[name] = capsys.readouterr().out  # printed so far, before this stage ran
            print(seen[name], end="")  # keep it for the final check
            return original(*args)
        return wrapped

    monkeypatch.setattr(warmup, "_reset_sim", spy("reset", warmup._reset_sim))
    monkeypatch.setattr(warmup, "_short_episode", spy("short", warmup._short_episode))
    warmup.warm_up(["none"], processes=1, verbose=True)
    assert "warm-up 1/3: the reset's kernels" in seen["reset"]
    assert "warm-up 2/3: 3 groups (crowd, control, selector none) in 1 process" in seen["short"]
    assert "  crowd " in seen["short"] and "  selector none " in seen["short"]
    assert "warm-up 3/3: a short episode" in seen["short"]
    assert "short episode + rest" in capsys.readouterr().out


def test_quiet_prints_no_stage(capsys) -> None:
    warmup.warm_up(["none"], processes=1, verbose=False)
    assert capsys.readouterr().out == ""
