"""The README, the docs pages and the packages carry no work history: no commit hashes and no
references to this project's issues (CHANGELOG.md holds what changed; a generated report under
docs/<study>/ may stamp the commit it was made at, which is provenance). References to other
projects' trackers ("numba issue 6845") are fine."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from iknap_bench.readme import PAGES

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("iknap_env", "policies", "benchmarks")
SUFFIXES = {".py", ".json", ".md", ".toml", ".sh"}
#: a git object name: 7-40 hex digits with a letter and a digit, standing alone as a word
HASH = re.compile(r"(?<![\w.#/-])(?=[0-9a-f]*[a-f])(?=[0-9a-f]*[0-9])[0-9a-f]{7,40}(?![\w-])"
                  r"|(?i:\bcommits?\s+)[0-9a-f]{7,40}\b")
#: "issue 11", "issues 11 and 13", "#12" -- unless another project's tracker is named first
ISSUE = re.compile(r"(?i)(?<!\w)(?:(\w[\w.-]*)\s+)?issues?\s+#?\d+|(?<![\w&#])#\d{1,4}\b")
OTHER_PROJECTS = {"numba", "numpy", "pettingzoo", "gymnasium", "torchrl", "pymunk", "ray",
                  "pytorch", "torch", "supersuit", "stable-baselines3", "sb3", "mkdocs",
                  "setuptools", "pip", "matplotlib", "scipy"}


def _files() -> list[Path]:
    files = [ROOT / p for p in PAGES] + [ROOT / "pyproject.toml"]
    for pkg in PACKAGES:
        files += [f for f in sorted((ROOT / pkg).rglob("*")) if f.suffix in SUFFIXES
                  and "__pycache__" not in f.parts]
    files += sorted((ROOT / "scripts").glob("*.sh"))
    return files


def _hits(text: str) -> list[str]:
    out = [m.group(0) for m in HASH.finditer(text)]
    for m in ISSUE.finditer(text):
        if (m.group(1) or "").lower() not in OTHER_PROJECTS:
            out.append(m.group(0))
    return out


@pytest.mark.parametrize("path", _files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_commit_hash_or_issue_number(path: Path) -> None:
    hits = _hits(path.read_text(encoding="utf-8"))
    assert not hits, (f"{path.relative_to(ROOT)} refers to work history {hits}: say what the code "
                      "does today, and put what changed, with its commits, in CHANGELOG.md")


def test_the_patterns_catch_what_they_are_for() -> None:
    assert _hits("measured at commit 0738809") != []  # all digits: caught by "commit"
    assert _hits("run at b0b9b2a") == ["b0b9b2a"]
    assert _hits("the speed work of issue 11 found") != []
    assert _hits("see #23") == ["#23"]
    for fine in ("numba issue 6845", "sha256 of 1.4142135623730951", "colour #637939",
                 "seed 1000000", "0x7fffffff", "a digest 2a1911e7-style id-ea7be11"):
        assert _hits(fine) == [], fine
    assert _hits("deadbeef") == []  # no digit: a word, not a hash
