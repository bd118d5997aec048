"""The README's "Your own selector" example works as written: the module registers, the
selector honours the budget, and the benchmark runs it with ``--import``."""

from __future__ import annotations

import csv
import importlib
import re
import shlex
import sys
from pathlib import Path

import numpy as np

import iknap_env
import policies
from benchmarks.run import main

README = Path(__file__).resolve().parents[1] / "README.md"


def _section(title: str) -> str:
    text = README.read_text()
    start = text.index(title)
    end = text.index("\n### ", start + len(title))
    return text[start:end]


def test_your_own_selector_example(tmp_path: Path, monkeypatch) -> None:
    section = _section("### Your own selector")
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    cmd = re.search(r"```bash\n(.*?)```", section, re.S).group(1).replace("\\\n", " ")
    (tmp_path / "my_selectors.py").write_text(code)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(policies, "_REGISTRY", dict(policies._REGISTRY))  # undone afterwards
    monkeypatch.delitem(sys.modules, "my_selectors", raising=False)
    importlib.import_module("my_selectors")  # registers "nearest"

    # the selector never exceeds the budget and sends only sendable messages
    env = iknap_env.parallel_env(bandwidth=8.0)
    env.reset(seed=3)
    sel = policies.make("nearest")
    sel.reset(seed=0)
    for _ in range(30):
        up = env.unwrapped.uplink()
        s = sel.select(up)
        assert not (s & ~up.fresh[:, None, :]).any()
        assert up.costs[np.nonzero(s)[:2]].sum() <= up.budget + 1e-9
        env.step(policies.to_actions(s, env))
    # the benchmark command, on one seed and one worker to stay quick
    args = shlex.split(cmd)[3:]  # drop "python -m benchmarks.run"
    out = tmp_path / "results" / "nearest"
    assert main(args + ["--seeds", "0:1", "--workers", "1", "--no-progress"]) == 0
    with (out / "episodes.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert {r["policy"] for r in rows} == {"nearest", "iknap", "none"}
    assert all(r["error"] == "" for r in rows)
    assert "| nearest |" in (out / "report.md").read_text()
    sys.modules.pop("my_selectors", None)
