"""The command lines share one ``--set`` (repeatable, items add up, inf/nan are numbers, bad
values named), one ``--quiet`` (``--no-progress`` the same), ``--version`` and a usage line
that names the program the user typed (``iknap-bench``, or ``python -m iknap_bench.run``)."""

from __future__ import annotations

import csv
import math
import re
import shlex
from pathlib import Path

import pytest

from iknap_bench import cli, gate, run, sensing_coverage, warmup
from iknap_bench.episode import make_selector

REPO = Path(__file__).resolve().parents[2]


# ---------------------------------------------------------------------------- --set values
@pytest.mark.parametrize(("text", "value"), [
    ("30", 30), ("0.5", 0.5), ("inf", math.inf), ("Infinity", math.inf), ("INF", math.inf),
    ("-inf", -math.inf), ("true", True), ("False", False), ("none", None), ("null", None),
    ("paper", "paper"), ("(64, 64)", (64, 64)), ("[1, 2]", [1, 2]),
])
def test_parse_value(text: str, value: object) -> None:
    assert cli.parse_value(text) == value


@pytest.mark.parametrize("text", ["nan", "NaN", "-nan"])
def test_nan_is_a_number(text: str) -> None:
    assert math.isnan(cli.parse_value(text))


@pytest.mark.parametrize(("item", "message"), [
    ("bandwidth=nan", "config field 'bandwidth' = nan is out of range; allowed: a finite "
                      "number in [0, 1e+09], or inf"),
    ("bandwidth=-inf", "config field 'bandwidth' = -inf is out of range; allowed: a finite "
                       "number in [0, 1e+09], or inf"),
    ("n_robots=inf", "config field 'n_robots' = inf has the wrong type (float); allowed: an "
                     "integer in [1, 256]"),
    ("n_robots=nan", "config field 'n_robots' = nan has the wrong type (float); allowed: an "
                     "integer in [1, 256]"),
    ("bandwidth", "--set 'bandwidth' is malformed; allowed: KEY=VALUE"),
    ("=3", "--set '=3' is malformed"),
])
def test_bad_set_items_name_the_field_the_value_and_what_is_allowed(item: str,
                                                                     message: str) -> None:
    with pytest.raises(ValueError) as exc:
        cli.parse_set([item])
    assert message in str(exc.value)


def test_inf_is_allowed_where_the_config_allows_it() -> None:
    assert cli.parse_set(["bandwidth=inf"]) == {"bandwidth": math.inf}


def test_a_key_given_twice_with_two_values_is_refused() -> None:
    with pytest.raises(ValueError, match="--set gives 'robots.n_robots' twice: n_robots=4 and "
                                         "robots.n_robots=6; allowed: one value per key"):
        cli.parse_set(["n_robots=4", "robots.n_robots=6"])
    assert cli.parse_set(["n_robots=4", "n_robots=4"]) == {"n_robots": 4}


# ---------------------------------------------------------------------------- the program name
def test_prog_is_the_console_script_when_started_as_one() -> None:
    assert cli.prog("iknap_bench.run", "/venv/bin/iknap-bench") == "iknap-bench"
    assert cli.prog("iknap_bench.gate", r"C:\venv\Scripts\iknap-gate.exe") == "iknap-gate"
    assert cli.prog("iknap_bench.run", "/repo/benchmarks/run.py") == "python -m iknap_bench.run"
    assert cli.prog("iknap_bench.run", "/venv/bin/iknap-gate") == "python -m iknap_bench.run"
    assert cli.prog("iknap_bench.run", "") == "python -m iknap_bench.run"


def test_every_console_script_has_version_and_names_itself(monkeypatch,
                                                           capsys) -> None:
    """pyproject's [project.scripts] whose module imports without extras: iknap-bench and
    iknap-gate (iknap-train needs the train extra: tests/policies)."""
    for script, main in (("iknap-bench", run.main), ("iknap-gate", gate.main)):
        monkeypatch.setattr("sys.argv", [f"/venv/bin/{script}"])
        with pytest.raises(SystemExit) as exc:
            main(["--version"])
        assert exc.value.code == 0
        assert re.fullmatch(rf"{script} \(iknap-env \d+\.\d+\.\d+\)\n", capsys.readouterr().out)
        with pytest.raises(SystemExit):
            main(["--help"])
        assert capsys.readouterr().out.startswith(f"usage: {script} ")


def test_the_scripts_are_the_ones_pyproject_installs() -> None:
    text = (REPO / "pyproject.toml").read_text()
    scripts = dict(re.findall(r'^(iknap-[a-z]+) = "([a-z_.]+):main"$', text, re.M))
    assert scripts["iknap-bench"] == "iknap_bench.run"
    assert scripts["iknap-gate"] == "iknap_bench.gate"
    assert scripts["iknap-train"] == "iknap_policies.learned.train"


def test_help_of_the_module_form_says_python_m(monkeypatch, capsys) -> None:
    monkeypatch.setattr("sys.argv", [str(REPO / "benchmarks" / "run.py")])
    with pytest.raises(SystemExit):
        run.main(["--help"])
    text = capsys.readouterr().out
    assert text.startswith("usage: python -m iknap_bench.run ")
    assert "\n  python -m iknap_bench.run --study default " in text


def test_the_help_examples_parse_and_their_checkpoint_exists(monkeypatch, capsys) -> None:
    """Every example of ``--help`` parses, and every policy it names builds (a learned
    checkpoint is a folder, ``ppo:PATH``), run from the repository root."""
    monkeypatch.setattr("sys.argv", ["/venv/bin/iknap-bench"])
    monkeypatch.chdir(REPO)
    with pytest.raises(SystemExit):
        run.main(["--help"])
    text = capsys.readouterr().out.split("\nexamples:\n", 1)[1].replace("\\\n", " ")
    commands = [shlex.split(line.split("#", 1)[0])[1:] for line in text.splitlines()
                if line.startswith("  iknap-bench")]
    assert len(commands) >= 5
    parser = run.build_parser()
    for argv in commands:
        for policy in parser.parse_args(argv).policies or ():
            make_selector(policy)
    assert any(p.startswith("ppo:") and Path(p[4:]).is_dir() for c in commands for p in c)


# ---------------------------------------------------------------------------- --set and --quiet
def _config_of(out: Path) -> dict[str, str]:
    with (out / "episodes.csv").open(newline="") as f:
        return next(csv.DictReader(f))


@pytest.mark.parametrize("sets", [
    ["--set", "n_robots=3", "--set", "n_humans=5"],
    ["--set", "n_robots=3", "n_humans=5"],
])
def test_the_benchmark_adds_up_repeated_sets(sets: list[str], tmp_path: Path) -> None:
    out = tmp_path / "o"
    assert run.main(["--study", "default", "--policies", "none", "--seeds", "0:1",
                     "--workers", "1", "--quiet", "--set", "max_time_s=1", *sets,
                     "--out", str(out)]) == 0
    row = _config_of(out)
    assert (row["config.robots.n_robots"], row["config.humans.n_humans"]) == ("3", "5")
    assert row["config.max_time_s"] == "1.0"


def test_the_benchmark_names_a_bad_set_value(tmp_path: Path, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        run.main(["--study", "default", "--set", "bandwidth=nan", "--out", str(tmp_path)])
    assert exc.value.code == 2
    assert "--set: config field 'bandwidth' = nan is out of range" in capsys.readouterr().err


@pytest.mark.parametrize("flag", ["--quiet", "--no-progress"])
def test_quiet_and_no_progress_are_one_flag(flag: str) -> None:
    for parser_args in (run.build_parser().parse_args([flag]),):
        assert parser_args.quiet is True
    assert run.build_parser().parse_args([]).quiet is False


def test_quiet_hides_the_progress_bar(tmp_path: Path, capsys) -> None:
    argv = ["--study", "default", "--policies", "none", "--seeds", "0:1", "--workers", "1",
            "--set", "max_time_s=1"]
    assert run.main([*argv, "--out", str(tmp_path / "a")]) == 0
    assert "default (quick)" in capsys.readouterr().err  # the bar's name
    assert run.main([*argv, "--quiet", "--out", str(tmp_path / "b")]) == 0
    captured = capsys.readouterr()
    assert "default (quick)" not in captured.err
    assert "1 episodes in" in captured.out  # the result is still printed


def test_sensing_coverage_adds_up_repeated_sets(monkeypatch, capsys) -> None:
    seen = {}

    def fake(config, seeds):
        seen.update(config)
        return 0.5, 0.75

    monkeypatch.setattr(sensing_coverage, "sensing_coverage", fake)
    argv = ["--seeds", "1", "--set", "n_robots=3", "--set", "n_humans=5"]
    assert sensing_coverage.main(argv) == 0
    assert seen == {"n_robots": 3, "n_humans": 5}
    with pytest.raises(SystemExit):
        sensing_coverage.main(["--set", "noise_alpha=nan"])
    assert "config field 'noise_alpha' = nan" in capsys.readouterr().err


def test_the_warm_up_takes_quiet(capsys) -> None:
    warmup.main(["--processes", "1", "--quiet", "none"])
    out = capsys.readouterr().out
    assert "warm-up" not in out and "numba kernels compiled or loaded in" in out
