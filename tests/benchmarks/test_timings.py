"""``iknap_bench.timings`` times a command, keeps the last lines it printed, and merges its row
into the table the README shows (rows of commands not rerun are kept)."""

from __future__ import annotations

from pathlib import Path

from iknap_bench import timings


def test_a_timed_command_keeps_its_last_lines_and_rows_merge(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(timings, "COMMANDS", {"quick": "printf 'a\\nb | c\\nreport: r.md\\n'",
                                              "test": "exit 3"})
    out = tmp_path / "commands.md"
    assert timings.main(["quick", "--root", str(tmp_path), "--markdown", str(out)]) == 0
    text = out.read_text()
    assert "`b / c`<br>`report: r.md`" in text and "| 0 |" in text  # a pipe cannot break the row
    assert timings.main(["test", "--root", str(tmp_path), "--markdown", str(out)]) == 3
    rows = [ln for ln in out.read_text().splitlines() if ln.startswith("| `")]
    assert [r.split("`")[1] for r in rows] == list(timings.COMMANDS.values())  # both, in order
    assert rows[0] in text.splitlines()  # the quick row is kept as it was


def test_the_commands_are_the_readmes() -> None:
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    for command in timings.COMMANDS.values():
        assert f"\n{command} " in readme
