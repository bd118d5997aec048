"""The speed benchmark runs end to end and prints its figures (tiny sizes; the figures
themselves are the benchmark's business)."""

from __future__ import annotations

import re

from iknap_bench import bench_speed


def test_bench_speed_prints_rates_memory_profile_and_env_rate(capsys) -> None:
    bench_speed.main(["--sizes", "3", "--sim-seconds", "3", "--env-episodes", "1"])
    out = capsys.readouterr().out
    assert re.search(r"n = m = 3 .*\n\s+3\.0 simulated s in [\d.]+ wall s .* -> [\d.]+ sim-s", out)
    assert "peak memory: process max RSS" in out
    for phase in bench_speed.PHASES:
        assert phase in out
    for selector in ("random_pairwise", "iknap"):
        assert re.search(rf"RL loop .*{selector}.*: \d+ sim-s per wall s, \d+ env steps", out)
    assert re.search(r"PettingZoo parallel_env .*: \d+ env steps per wall s", out)
