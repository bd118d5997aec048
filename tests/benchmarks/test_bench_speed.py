"""The speed benchmark runs end to end and prints its figures (tiny sizes; the figures
themselves are the benchmark's business)."""

from __future__ import annotations

import re

import pytest

from iknap_bench import bench_speed


@pytest.mark.statistical
def test_bench_speed_prints_rates_memory_profile_and_env_rate(capsys, monkeypatch) -> None:
    monkeypatch.setattr(bench_speed, "PEER_STEPS", 50)
    bench_speed.main(["--sizes", "3", "--sim-seconds", "3", "--env-episodes", "1"])
    out = capsys.readouterr().out
    assert re.search(r"n = m = 3 .*\n\s+3\.0 simulated s in [\d.]+ wall s .* -> [\d.]+ sim-s", out)
    assert "peak memory: process max RSS" in out
    for phase in bench_speed.PHASES:
        assert phase in out
    for selector in ("random_pairwise", "iknap"):
        assert re.search(rf"RL loop .*{selector}.*: \d+ sim-s per wall s \(goal 200: "
                         rf"(not )?reached\), \d+ env steps", out)
    assert re.search(r"PettingZoo parallel_env \(default config.*: \d+ env steps per wall s "
                     r"\(goal 2000: (not )?reached\)", out)
    assert re.search(r"PettingZoo parallel_env \(scenario v0.*: \d+ env steps per wall s", out)
    # each peer env is timed in the same run, or said to be missing (the peers extra)
    for peer in bench_speed.PEERS:
        assert re.search(rf"peer {re.escape(peer)} \(random actions, 50 steps, best of 2\): \d+ "
                         rf"env steps per wall s; iknap default / peer = [\d.]+|peer "
                         rf"{re.escape(peer)}: not installed \(\w+; pip install", out), peer


@pytest.mark.statistical
def test_bench_speed_writes_its_output_as_the_readme_block(tmp_path, capsys) -> None:
    out = tmp_path / "speed.md"
    bench_speed.main(["--sizes", "3", "--sim-seconds", "2", "--env-episodes", "0",
                      "--no-profile", "--markdown", str(out)])
    text = out.read_text()
    assert text.startswith("    $ python -m iknap_bench.bench_speed --sizes 3 --sim-seconds 2 "
                           "--env-episodes 0 --no-profile\n")
    assert "    n = m = 3 " in text and all(line.startswith("    ")
                                              for line in text.splitlines())
