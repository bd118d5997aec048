"""A study added through its registry, in this one file: its name, main metric and how the
report treats it are declared on the study; a preset names it, the benchmark runs it and the
report follows the declaration."""

from __future__ import annotations

import csv
import json
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from iknap_bench import studies
from iknap_bench.studies import StudyKind, register_study

NAME = "test_delivery"
NOTE = "Messages delivered against the budget: the sending policies only."


@pytest.fixture
def delivery_study() -> Iterator[StudyKind]:
    kind = register_study(StudyKind(
        NAME, "messages delivered vs the per-cycle budget (a test's study)",
        metrics=("messages_delivered", "makespan"), held_table=False, note=NOTE,
        caption="messages fused into receivers' beliefs"))
    yield kind
    studies.unregister(NAME)


def _preset(tmp_path: Path) -> Path:
    path = tmp_path / "delivery.json"
    path.write_text(json.dumps({
        "description": "one registered study", "seeds": 1,
        "base": {"n_robots": 2, "n_humans": 3, "max_time_s": 6.0},
        "studies": {NAME: {"policies": ["random_pairwise", "iknap"],
                           "sweeps": [{"key": "bandwidth", "values": [1, 30]}]}}}))
    return path


def test_a_registered_study_runs_and_the_report_follows_it(
        delivery_study: StudyKind, tmp_path: Path) -> None:
    from iknap_bench.run import main

    out = tmp_path / "out"
    assert main(["--study", NAME, "--preset", str(_preset(tmp_path)), "--workers", "1",
                 "--out", str(out), "--quiet"]) == 0
    with (out / "episodes.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert sorted((r["study"], r["value"], r["policy"]) for r in rows) == [
        (NAME, v, p) for v in ("1", "30") for p in ("iknap", "random_pairwise")]
    assert all(r["error"] == "" for r in rows)
    report = (out / "report.md").read_text(encoding="utf-8")
    section = report.split(f"## {NAME}", 1)[1]
    assert NOTE in section and "paper rule" not in section  # its note, no protocol table
    assert "### bandwidth: messages delivered, mean" in section  # its main metric
    assert "Paired by seed, policy −" in section  # paired: it did not opt out
    assert (out / f"{NAME}.png").stat().st_size > 0
    assert NAME in studies.STUDIES and studies.STUDY_HELP[NAME].startswith("messages")


def test_an_unregistered_study_is_refused_by_name(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=rf"{NAME}: unknown study; allowed: \['capability'"):
        studies.load_preset(str(_preset(tmp_path)))


def test_registration_errors_name_the_problem(delivery_study: StudyKind) -> None:
    with pytest.raises(ValueError, match="already registered"):
        register_study(StudyKind(NAME, "again"))
    with pytest.raises(KeyError, match="unknown metric 'speed'"):
        register_study(StudyKind("fast", "by speed", metrics=("speed",)))
    with pytest.raises(ValueError, match="at least one metric"):
        register_study(StudyKind("empty", "no metric", metrics=()))
    with pytest.raises(ValueError, match="'two words' is not allowed"):
        register_study(StudyKind("two words", "a file name"))
    assert "fast" not in studies.STUDIES and "empty" not in studies.STUDIES


def test_a_study_registered_by_an_import_module_is_named_on_the_command_line(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture) -> None:
    from iknap_bench.run import main

    module = "iknap_test_study_module"
    (tmp_path / f"{module}.py").write_text(
        "from iknap_bench.studies import StudyKind, register_study\n"
        f"register_study(StudyKind({NAME!r}, 'registered on import', "
        "metrics=('messages_delivered',)), replace=True)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, module, raising=False)
    try:
        with pytest.raises(SystemExit):  # without the module, the name is unknown
            main(["--study", NAME, "--preset", str(_preset(tmp_path)), "--quiet"])
        assert f"--study {NAME!r} is not a study; allowed: capability" in capsys.readouterr().err
        out = tmp_path / "out"
        assert main(["--import", module, "--study", NAME, "--preset", str(_preset(tmp_path)),
                     "--workers", "1", "--out", str(out), "--quiet"]) == 0
        assert (out / "episodes.csv").read_text().count(f"\n{NAME},") == 4
    finally:
        studies.unregister(NAME)
        sys.modules.pop(module, None)
