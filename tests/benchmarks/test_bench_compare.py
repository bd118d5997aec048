"""The paired speed comparison: its report's arithmetic, its input errors, and one worker run
on this checkout's packages through the links it builds."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from iknap_bench import bench_compare


def _rows(head: list[float], ref: list[float], steps=(100, 100)) -> dict:
    rows = []
    for i, (h, r) in enumerate(zip(head, ref, strict=True)):
        fig = {name: {"value": h * (k + 1), "steps": steps[0]}
               for k, name in enumerate(bench_compare.FIGURES)}
        ref_fig = {name: {"value": r * (k + 1), "steps": steps[1]}
                   for k, name in enumerate(bench_compare.FIGURES)}
        rows.append({"round": i + 1, "head_core": i % 2, "HEAD": fig, "REF": ref_fig})
    return {"rounds": rows}


def test_summary_gives_the_geometric_mean_ratio_its_range_and_the_scaled_reference() -> None:
    # HEAD 10% faster in both rounds (the machine slower in the second)
    lines = bench_compare.summarise(_rows([110.0, 88.0], [100.0, 80.0]),
                                    reference=[2000.0, 250.0])
    first = lines[0]
    assert first.startswith("env default: HEAD / REF = 1.100 (range 1.100-1.100 over 2 rounds)")
    assert "medians HEAD 99, REF 90 env steps per wall s" in first
    assert lines[1] == ("  REF measured 2000 env steps per wall s on its machine -> HEAD "
                        "there: 2000 x 1.100 = 2200 (goal 2000: met)")
    assert lines[3].endswith("250 x 1.100 = 275 (goal 200: met)")
    # a core 10% slower for whichever arm runs on it: the geometric mean cancels it
    lines = bench_compare.summarise(_rows([100.0 * 0.9, 100.0], [100.0, 100.0 * 0.9]))
    assert lines[0].startswith("env default: HEAD / REF = 1.000 (range 0.900-1.111")
    assert "REF measured" not in "".join(lines[4:])  # no reference figure for the third
    assert "different episodes" not in "".join(lines)


def test_summary_flags_arms_that_ran_different_episodes_and_unmet_goals() -> None:
    lines = bench_compare.summarise(_rows([50.0], [100.0], steps=(90, 100)), reference=[2000.0])
    assert "[the arms ran different episodes" in lines[0]
    assert lines[1].endswith("2000 x 0.500 = 1000 (goal 2000: not met)")


@pytest.mark.parametrize("argv, message", [
    (["HEAD", "--rounds", "0"], "--rounds must be >= 1, got 0"),
    (["HEAD", "--rounds", "3"], "--rounds must be even"),
    (["HEAD", "--reference-figures", "2000,x"], "must be comma-separated numbers"),
    (["HEAD", "--reference-figures", "1,2,3,4"], "takes 1 to 3 positive numbers"),
    ([], "REF (a git revision) is required"),
])
def test_bad_arguments_are_refused_with_the_value(argv, message, capsys) -> None:
    with pytest.raises(SystemExit):
        bench_compare.main(argv)
    assert message in capsys.readouterr().err


def test_an_unknown_revision_is_refused_before_anything_runs() -> None:
    with pytest.raises(SystemExit, match="REF 'no-such-rev' is not a revision"):
        bench_compare.compare("no-such-rev", rounds=1, episodes=1, seed=0)


# install tier: the worker imports the packages under the links' paths, which numba caches
# apart from the checkout's, so it compiles every kernel afresh (about a minute)
@pytest.mark.install
def test_the_worker_imports_the_linked_packages_and_reports_every_figure(tmp_path) -> None:
    links = bench_compare._package_links(bench_compare.REPO, tmp_path / "pkgs")
    assert sorted(p.name for p in links.iterdir()) == sorted(bench_compare.PACKAGE_DIRS)
    env = dict(os.environ, PYTHONPATH=str(links))
    probe = subprocess.run([sys.executable, "-P", "-c", "import iknap_policies, iknap_bench; "
                            "print(iknap_policies.__file__, iknap_bench.__file__)"],
                           env=env, capture_output=True, text=True, check=True)
    assert str(links) in probe.stdout.split()[0] and str(links) in probe.stdout.split()[1]
    out = subprocess.run([sys.executable, "-P", str(Path(bench_compare.__file__)), "--worker",
                          "--episodes", "1"], env=env, capture_output=True, text=True,
                         check=True)
    figures = json.loads(out.stdout.strip().splitlines()[-1])
    assert list(figures) == list(bench_compare.FIGURES)
    for fig in figures.values():
        assert fig["value"] > 0 and fig["steps"] > 0


def test_sigterm_stops_the_arms_and_removes_the_worktrees() -> None:
    def worktrees() -> list[str]:
        out = subprocess.run(["git", "-C", str(bench_compare.REPO), "worktree", "list"],
                             capture_output=True, text=True, check=True).stdout
        return [line for line in out.splitlines() if "iknap-compare-" in line]

    before = worktrees()
    proc = subprocess.Popen([sys.executable, "-m", "iknap_bench.bench_compare", "HEAD",
                             "--new", "HEAD", "--rounds", "2", "--episodes", "1"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while len(worktrees()) < len(before) + 2 and time.monotonic() < deadline:
        time.sleep(0.2)  # until both arms' worktrees exist
    assert len(worktrees()) == len(before) + 2
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "temporary worktrees removed" in err
    assert worktrees() == before


def test_a_round_line_names_the_core_and_both_arms_figures() -> None:
    row = _rows([110.0], [100.0])["rounds"][0]
    assert bench_compare.round_line(row) == (
        "  round 1 (HEAD on core 0): env default 110.0 / 100.0; RL loop iknap 220.0 / 200.0; "
        "RL loop random_pairwise 330.0 / 300.0")
