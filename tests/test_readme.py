"""The README and the docs pages work as written: every code block runs (Python blocks as
written, shell commands parsed by their own CLIs, the selector and TorchRL recipes end to end),
the generated result blocks equal their files, and the README stays short."""

from __future__ import annotations

import csv
import importlib
import importlib.util
import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

import iknap_env
import iknap_policies
from iknap_bench.readme import PAGES
from iknap_bench.run import main

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
#: blocks that show text, not code (a directory tree, a citation)
NOT_CODE = ("text", "bibtex")
#: (page, section title) of the "your own selector" recipes: a module, then the benchmark on it
SELECTOR_RECIPES = (("README.md", "Your own selector in ten lines"),
                    ("docs/selectors.md", "Your own selector"))


def _section(page: str, title: str) -> str:
    text = (ROOT / page).read_text()
    start = re.search(rf"(?m)^#+ {re.escape(title)}$", text).end()
    end = re.search(r"(?m)^#+ ", text[start:])
    return text[start:start + end.start()] if end else text[start:]


@pytest.mark.statistical
@pytest.mark.parametrize(("page", "title"), SELECTOR_RECIPES)
def test_your_own_selector_example(page: str, title: str, tmp_path: Path, monkeypatch) -> None:
    section = _section(page, title)
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    cmd = re.search(r"```bash\n(.*?)```", section, re.S).group(1).replace("\\\n", " ")
    name = re.search(r"register\(\"(\w+)\"", code).group(1)
    (tmp_path / "my_selectors.py").write_text(code)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.chdir(tmp_path)
    # undone afterwards
    monkeypatch.setattr(iknap_policies, "_REGISTRY", dict(iknap_policies._REGISTRY))
    monkeypatch.delitem(sys.modules, "my_selectors", raising=False)
    importlib.import_module("my_selectors")  # registers the example's name

    # the selector never exceeds the budget and sends only sendable messages
    env = iknap_env.parallel_env(bandwidth=8.0)
    env.reset(seed=3)
    sel = iknap_policies.make(name)
    sel.reset(seed=0)
    sent = 0
    for _ in range(30):
        up = env.unwrapped.uplink()
        s = sel.select(up)
        assert not (s & ~up.fresh[:, None, :]).any()
        assert up.costs[np.nonzero(s)[:2]].sum() <= up.bandwidth + 1e-9
        sent += int(s.sum())
        env.step(iknap_policies.to_actions(s, env))
    assert sent > 0
    # the benchmark command, on one seed and one worker to stay quick
    args = shlex.split(cmd)[3:]  # drop "python -m iknap_bench.run"
    out = Path(args[args.index("--out") + 1])
    assert main(args + ["--seeds", "0:1", "--workers", "1", "--no-progress"]) == 0
    with (out / "episodes.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert {r["policy"] for r in rows} == {name, "iknap", "none"}
    assert all(r["error"] == "" for r in rows)
    assert f"| {name} |" in (out / "report.md").read_text()
    sys.modules.pop("my_selectors", None)


# ---------------------------------------------------------------------------- every block
def _blocks(page: str = "README.md") -> list[tuple[str, str, str]]:
    """(section title, language, code) of every fenced block of a page (README or docs)."""
    out = []
    text = (ROOT / page).read_text()
    for match in re.finditer(r"(?m)^```(\w*)\n(.*?)^```$", text, re.S):
        title = re.findall(r"(?m)^#+ (.*)$", text[:match.start()])[-1]
        out.append((title, match.group(1), match.group(2)))
    return out


def _commands(code: str) -> list[list[str]]:
    """The shell commands of a bash block (continuations joined, comments dropped)."""
    lines = code.replace("\\\n", " ").splitlines()
    return [shlex.split(line, comments=True) for line in lines if line.split("#")[0].strip()]


def _parse_only(argv: list[str]) -> None:
    """Check that a documented command's module exists and its parser accepts the arguments
    (``...`` in the README stands for more of the same and is dropped)."""
    argv = [a for a in argv if a != "..."]
    if argv[:2] == ["bash", argv[1]] and argv[1].endswith(".sh"):
        script = ROOT / argv[1]
        assert script.is_file(), argv
        assert subprocess.run(["bash", "-n", str(script)]).returncode == 0
        return
    if argv[:2] == ["source", ".venv/bin/activate"]:
        return
    if argv[0] == "mkdocs":  # tests/test_docs.py runs the build
        assert argv[1] in ("build", "serve") and (ROOT / "mkdocs.yml").is_file(), argv
        return
    if argv[0].startswith("iknap-"):
        assert argv[0] in CONSOLE_SCRIPTS, argv
        # the console script's main() is called: anything but --help would run the job itself
        assert argv[1:] in (["--help"], ["-h"]), (
            f"README runs {argv[0]} with {argv[1:]}: write it as python -m MODULE ... (only "
            f"parsed here) or as {argv[0]} --help")
        module, func = CONSOLE_SCRIPTS[argv[0]].split(":")
        if module.startswith("iknap_policies.learned") and importlib.util.find_spec(
                "stable_baselines3") is None:
            return  # needs the train extra (not installed): the other commands still run
        with pytest.raises(SystemExit) as e:
            getattr(importlib.import_module(module), func)(argv[1:])
        assert e.value.code == 0, argv
        return
    assert argv[:2] == ["python", "-m"], argv
    module, args = argv[2], argv[3:]
    if module == "iknap_bench.run":
        from iknap_bench.run import build_parser

        build_parser().parse_args(args)
    elif module == "iknap_policies.learned.train":
        pytest.importorskip("stable_baselines3")
        from iknap_policies.learned.train import _parser

        _parser().parse_args(args)
    else:
        importlib.import_module(module)


CONSOLE_SCRIPTS: dict[str, str] = tomllib.loads(
    (ROOT / "pyproject.toml").read_text())["project"]["scripts"]


@pytest.mark.parametrize("page", PAGES)
def test_every_code_block_is_run_by_a_test(page: str, tmp_path: Path, monkeypatch) -> None:
    """Python blocks run as written (in a temporary folder); shell commands are parsed by
    their own CLIs; the selector and TorchRL blocks are run by the tests for them."""
    monkeypatch.chdir(tmp_path)
    skip = {t for p, t in SELECTOR_RECIPES if p == page}  # test_your_own_selector_example
    for title, lang, code in _blocks(page):
        if title in skip or lang in NOT_CODE:
            continue
        if lang == "python":
            if "benchmarl" in code:  # the benchmarl extra: its own venv (scripts/test_benchmarl.sh)
                pytest.importorskip("benchmarl")
            if "torchrl" in code:
                pytest.importorskip("torchrl")
            if "supersuit" in code:  # the train extra
                pytest.importorskip("supersuit")
                pytest.importorskip("stable_baselines3")
            exec(compile(code, f"{page} ({title})", "exec"), {"__name__": "__docs__"})
        elif lang == "bash":
            for argv in _commands(code):
                _parse_only(argv)
        else:
            raise AssertionError(f"{page}: a block in {title!r} has language {lang!r}; allowed: "
                                 f"python, bash, or {NOT_CODE} for text that is not code")
    if page == "docs/environment.md":
        assert (tmp_path / "episode.gif").is_file()


def test_the_docs_hold_code_blocks_in_the_expected_languages() -> None:
    langs = [lang for page in PAGES for _, lang, _ in _blocks(page)]
    assert langs.count("python") >= 8 and langs.count("bash") >= 6


def test_torchrl_training_commands_run(tmp_path: Path, monkeypatch) -> None:
    """The TorchRL section's train-then-evaluate commands, as written but with a handful of
    frames, one seed and short episodes."""
    pytest.importorskip("torchrl")
    from iknap_bench.run import main as bench
    from iknap_policies.learned.torchrl_ppo import main as train_main

    monkeypatch.chdir(tmp_path)
    code = [c for t, lang, c in _blocks("docs/torchrl.md") if lang == "bash"]
    commands = _commands(code[0])
    trainer = "iknap_policies.learned.torchrl_ppo"
    assert [c[2] for c in commands] == [trainer] * 2 + ["iknap_bench.run"]
    for argv in commands[:2]:
        args = argv[3:]
        args[args.index("--frames") + 1] = "40"
        assert train_main([*args, "--frames-per-batch", "20", "--quiet"]) == 0
    args = commands[2][3:] + ["--seeds", "0:1", "--workers", "1", "--no-progress",
                              "--set", "max_time_s=2"]
    assert bench(args) == 0
    with (tmp_path / "results" / "torchrl" / "episodes.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert {r["error"] for r in rows} == {""}
    assert len({r["policy"] for r in rows}) == 4


def test_generated_result_blocks_match_the_files_the_scripts_wrote(capsys) -> None:
    """Tables between ``<!-- BEGIN generated: FILE -->`` markers, in the README and the docs
    pages, are the scripts' own output (``python -m iknap_bench.readme`` copies them in), and a
    figure "x ± y" quoted outside them matches a committed result file."""
    from iknap_bench import readme

    assert README.read_text().count("<!-- BEGIN generated:") >= 2
    assert readme.main(["--check"]) == 0, capsys.readouterr().err


def test_a_stale_figure_outside_the_blocks_is_caught(tmp_path: Path) -> None:
    from iknap_bench import readme

    (tmp_path / "docs" / "study").mkdir(parents=True)
    (tmp_path / "docs" / "study" / "r.md").write_text("| a | 12.34 ± 1.56 |\n")
    (tmp_path / "README.md").write_text("ahead by 12.3 ± 1.6 s, and 12.34 ± 1.56; but 9.9 ± 1.0\n")
    assert readme.stale_figures("README.md", tmp_path) == ["9.9 ± 1.0"]
    (tmp_path / "README.md").write_text("-12.3 ± 1.6 (the sign is free), 12.4 ± 1.6 is stale\n")
    assert readme.stale_figures("README.md", tmp_path) == ["12.4 ± 1.6"]


def test_readme_is_short_and_links_the_docs_licence_and_citation() -> None:
    import iknap_env

    text = README.read_text()
    assert len(text.splitlines()) <= 300
    assert "bash scripts/quick.sh" in text and "bash scripts/test.sh" in text
    assert text.index("bash scripts/test.sh") < 2000  # near the top
    for heading in ("How to cite", "Licence", "Where things are", "Headline results"):
        assert re.search(rf"(?m)^## {heading}$", text), heading
    assert f"version = {{{iknap_env.__version__}}}" in text  # the citation's version is current
    assert (ROOT / "LICENSE").read_text().startswith("MIT License")
    assert tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["license"] == "MIT"
    for link in re.findall(r"\]\(((?:docs/)?[\w/.-]+\.md)(?:#[\w-]+)?\)", text):
        assert (ROOT / link).is_file(), link


def test_generated_blocks_take_a_file_or_one_section_of_it(tmp_path: Path) -> None:
    from iknap_bench import readme

    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "r.md").write_text("# t\n\n## A b\n\nx | y\n\n### sub\n\nz\n\n## C\n\nw\n")
    text = ("<!-- BEGIN generated: docs/r.md#A b -->\nstale\n<!-- END generated: docs/r.md#A b -->"
            "\n<!-- BEGIN generated: docs/r.md -->\n<!-- END generated: docs/r.md -->\n")
    out = readme.render(text, tmp_path)
    assert "x | y\n\n### sub\n\nz\n<!-- END generated: docs/r.md#A b -->" in out
    assert "stale" not in out and "## C\n\nw\n<!-- END generated: docs/r.md -->" in out
    with pytest.raises(ValueError, match="does not exist"):
        readme.render("<!-- BEGIN generated: docs/no.md -->\n<!-- END generated: docs/no.md -->",
                      tmp_path)
