"""The README's "Your own selector" example works as written: the module registers, the
selector honours the budget, and the benchmark runs it with ``--import``."""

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
from iknap_bench.run import main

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
    # undone afterwards
    monkeypatch.setattr(iknap_policies, "_REGISTRY", dict(iknap_policies._REGISTRY))
    monkeypatch.delitem(sys.modules, "my_selectors", raising=False)
    importlib.import_module("my_selectors")  # registers "nearest"

    # the selector never exceeds the budget and sends only sendable messages
    env = iknap_env.parallel_env(bandwidth=8.0)
    env.reset(seed=3)
    sel = iknap_policies.make("nearest")
    sel.reset(seed=0)
    for _ in range(30):
        up = env.unwrapped.uplink()
        s = sel.select(up)
        assert not (s & ~up.fresh[:, None, :]).any()
        assert up.costs[np.nonzero(s)[:2]].sum() <= up.budget + 1e-9
        env.step(iknap_policies.to_actions(s, env))
    # the benchmark command, on one seed and one worker to stay quick
    args = shlex.split(cmd)[3:]  # drop "python -m iknap_bench.run"
    out = tmp_path / "results" / "nearest"
    assert main(args + ["--seeds", "0:1", "--workers", "1", "--no-progress"]) == 0
    with (out / "episodes.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert {r["policy"] for r in rows} == {"nearest", "iknap", "none"}
    assert all(r["error"] == "" for r in rows)
    assert "| nearest |" in (out / "report.md").read_text()
    sys.modules.pop("my_selectors", None)


# ---------------------------------------------------------------------------- every block
def _blocks() -> list[tuple[str, str, str]]:
    """(section title, language, code) of every fenced block in the README."""
    out = []
    text = README.read_text()
    for match in re.finditer(r"```(\w+)\n(.*?)```", text, re.S):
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
        script = README.parent / argv[1]
        assert script.is_file(), argv
        assert subprocess.run(["bash", "-n", str(script)]).returncode == 0
        return
    if argv[:2] == ["source", ".venv/bin/activate"]:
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
    (README.parent / "pyproject.toml").read_text())["project"]["scripts"]


def test_every_code_block_is_run_by_a_test(tmp_path: Path, monkeypatch) -> None:
    """Python blocks run as written (in a temporary folder); shell commands are parsed by
    their own CLIs; the selector and TorchRL blocks are run by the tests for them."""
    monkeypatch.chdir(tmp_path)
    seen = 0
    for title, lang, code in _blocks():
        if title in ("Your own selector",):  # test_your_own_selector_example
            continue
        if lang == "python":
            if "torchrl" in code:
                pytest.importorskip("torchrl")
            exec(compile(code, f"README.md ({title})", "exec"), {"__name__": "__readme__"})
        elif lang == "bash":
            for argv in _commands(code):
                _parse_only(argv)
        else:
            raise AssertionError(f"README block in {title!r} has language {lang!r}")
        seen += 1
    assert seen >= 6
    assert (tmp_path / "episode.gif").is_file()


def test_torchrl_training_commands_run(tmp_path: Path, monkeypatch) -> None:
    """The TorchRL section's train-then-evaluate commands, as written but with a handful of
    frames, one seed and short episodes."""
    pytest.importorskip("torchrl")
    from iknap_bench.run import main as bench
    from iknap_env.wrappers.torchrl_ppo import main as train_main

    monkeypatch.chdir(tmp_path)
    code = [c for t, lang, c in _blocks() if t == "TorchRL / BenchMARL" and lang == "bash"]
    commands = _commands(code[0])
    assert [c[2] for c in commands] == ["iknap_env.wrappers.torchrl_ppo"] * 2 + ["iknap_bench.run"]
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


def test_generated_result_blocks_match_the_files_the_scripts_wrote() -> None:
    """README tables between ``<!-- BEGIN generated: FILE -->`` markers are the scripts' own
    output (``python -m iknap_bench.readme`` copies them in); nothing there is typed by hand."""
    from iknap_bench import readme

    text = README.read_text()
    assert text.count("<!-- BEGIN generated:") >= 2
    assert readme.render(text, README.parent) == text, "run: python -m iknap_bench.readme"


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
