"""The docs site builds with warnings as errors (``mkdocs build --strict``), as CI requires: a
broken link, a page missing from the files or an API reference that does not resolve fails."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.install
def test_docs_build_strict(tmp_path: Path) -> None:
    pytest.importorskip("mkdocs", reason="the docs tools come with the dev extra")
    pytest.importorskip("mkdocstrings")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--quiet",
         "--config-file", str(ROOT / "mkdocs.yml"), "--site-dir", str(tmp_path / "site")],
        cwd=ROOT, capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert (tmp_path / "site" / "index.html").is_file()
    api = (tmp_path / "site" / "api" / "index.html").read_text()
    assert "parallel_env" in api and "load_preset" in api  # mkdocstrings rendered the API


def test_every_docs_page_is_in_the_nav() -> None:
    yaml = pytest.importorskip("yaml")

    from iknap_bench.readme import PAGES

    nav = yaml.safe_load((ROOT / "mkdocs.yml").read_text())["nav"]
    in_nav = {"docs/" + next(iter(item.values())) for item in nav}
    assert in_nav == {p for p in PAGES if p.startswith("docs/")}
