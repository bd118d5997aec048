"""scripts/quick.sh runs twice in a row (the second run resumes the first, and says so;
--overwrite starts over), passes iknap-bench options through, and scripts/setup.sh is never
silent: each step is announced and pip is not silenced."""

from __future__ import annotations

import csv
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
TINY = ["--study", "default", "--policies", "none", "--seeds", "0:1", "--workers", "1",
        "--quiet", "--set", "max_time_s=1"]


def _quick(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["bash", str(REPO / "scripts" / "quick.sh"), *args],
                          capture_output=True, text=True, timeout=300)


def _episodes(out: Path) -> list[dict[str, str]]:
    with (out / "episodes.csv").open(newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.install
@pytest.mark.skipif(not (REPO / ".venv" / "bin" / "python").exists(),
                    reason="quick.sh runs .venv/bin/python (made by scripts/setup.sh)")
def test_quick_runs_twice_in_a_row_and_says_what_it_does(tmp_path: Path) -> None:
    out = tmp_path / "quick"
    first = _quick(str(out), "--no-setup", *TINY)
    assert first.returncode == 0, first.stderr
    assert f"quick.sh: writing a new run to {out}" in first.stdout
    assert len(_episodes(out)) == 1
    second = _quick(str(out), "--no-setup", *TINY)
    assert second.returncode == 0, second.stderr
    assert f"quick.sh: {out} holds an earlier run: resuming it" in second.stdout
    assert "0 episodes in" in second.stdout and f"report: {out}/report.md" in second.stdout
    assert len(_episodes(out)) == 1
    more = _quick(str(out), "--no-setup", *TINY, "--seeds", "0:2")  # the last --seeds wins
    assert more.returncode == 0, more.stderr
    assert "1 episodes in" in more.stdout and len(_episodes(out)) == 2  # resumed, one more
    again = _quick(str(out), "--no-setup", "--overwrite", *TINY)
    assert again.returncode == 0, again.stderr
    assert f"quick.sh: {out} holds an earlier run: overwriting it (--overwrite)" in again.stdout
    assert len(_episodes(out)) == 1


@pytest.mark.install
def test_quick_refuses_resume_and_overwrite_together(tmp_path: Path) -> None:
    both = _quick(str(tmp_path), "--no-setup", "--resume", "--overwrite")
    assert both.returncode == 2
    assert "--resume and --overwrite exclude each other" in both.stderr


def test_setup_announces_every_step_and_does_not_silence_pip() -> None:
    text = (REPO / "scripts" / "setup.sh").read_text()
    commands = [ln.strip() for ln in text.splitlines() if ln.strip() and
                not ln.strip().startswith("#")]
    assert not [c for c in commands if "pip install" in c and " -q" in c]
    assert [c for c in commands if c.startswith("step ")]  # what it does, before it does it
    assert sum(c.startswith("step 1/4") for c in commands) == 2  # either branch of the venv
    for n in ("2/4", "3/4", "4/4"):
        assert any(c.startswith(f"step {n}") for c in commands), n
    assert any("iknap_bench.warmup" in c and "--quiet" not in c for c in commands)
