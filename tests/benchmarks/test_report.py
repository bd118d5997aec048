"""report.md and the study figures say what was run: no ceiling claim without ``unlimited``,
no makespan caption on the runtime figure, and a point whose episodes all failed reads
"failed (see episodes.csv)" instead of empty cells. Built from a hand-written episodes.csv, so
the wording is checked without running episodes."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from iknap_bench import report

COLUMNS = ["study", "param", "point", "value", "x", "policy", "seed", "error", "timeout",
           "makespan", "mean_travel_time", "collisions", "hard_stops", "slowdown_time",
           "bandwidth_used", "messages_dropped", "optimizer_ms", "version", "git_commit"]


def _row(study: str, value: float, policy: str, seed: int, *, error: str = "",
         makespan: float = 30.0) -> dict[str, str]:
    ok = not error
    metrics = {"makespan": makespan, "mean_travel_time": makespan - 5, "collisions": 1,
               "hard_stops": 0, "slowdown_time": 2.0, "bandwidth_used": 10.0,
               "messages_dropped": 0, "optimizer_ms": 0.5}
    row = {"study": study, "param": "latency_s", "point": f"latency_s={value}",
           "value": str(value), "x": str(value), "policy": policy, "seed": str(seed),
           "error": error, "timeout": "False" if ok else "", "version": "0", "git_commit": "x"}
    row.update({k: (str(v) if ok else "") for k, v in metrics.items()})
    return row


def _write(out: Path, rows: list[dict[str, str]]) -> str:
    out.mkdir(parents=True, exist_ok=True)
    with (out / "episodes.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    report.write_report(out)
    return (out / "report.md").read_text()


@pytest.fixture()
def capability_rows() -> list[dict[str, str]]:
    """Two latency points, iknap / ocbc / none, 2 seeds; ocbc fails every episode at 1.0 s."""
    rows = []
    for value in (0.0, 1.0):
        for policy in ("iknap", "ocbc", "none"):
            for seed in (1_000_000, 1_000_001):
                failed = policy == "ocbc" and value == 1.0
                rows.append(_row("capability", value, policy, seed,
                                 error="ValueError: boom" if failed else "",
                                 makespan=30.0 + seed % 2 + (policy == "none")))
    return rows


def test_no_ceiling_claim_without_unlimited(tmp_path: Path, capability_rows) -> None:
    md = _write(tmp_path / "a", capability_rows)
    assert "ceiling" not in md
    with_unlimited = capability_rows + [_row("capability", v, "unlimited", s)
                                        for v in (0.0, 1.0) for s in (1_000_000, 1_000_001)]
    assert "`unlimited` is the ceiling" in _write(tmp_path / "b", with_unlimited)


def test_failed_point_reads_failed_not_empty(tmp_path: Path, capability_rows) -> None:
    md = _write(tmp_path, capability_rows)
    lines = md.splitlines()
    makespan = next(i for i, ln in enumerate(lines)
                    if ln.startswith("### latency_s: makespan (s), mean ± 95% CI (t)"))
    table = [ln for ln in lines[makespan + 2:makespan + 6] if ln.startswith("| 1.0 |")]
    assert table and report.FAILED_CELL in table[0]  # the main table
    paired = [ln for ln in lines if ln.startswith("| 1.0 |") and " / " not in ln.split("|")[2]]
    assert any(report.FAILED_CELL in ln for ln in paired)  # the paired table's ocbc cell
    for ln in lines:  # no empty cell anywhere in a table
        if ln.startswith("| "):
            assert "|  |" not in ln and not ln.endswith("|  |"), ln
    assert "Failed episodes" in md


def test_failed_reference_keeps_the_reference(tmp_path: Path) -> None:
    """iKnap failing at a point leaves that point without pairs (read as failed) instead of
    silently pairing against another policy."""
    rows = [_row("capability", v, p, s, error="RuntimeError: x" if (p, v) == ("iknap", 1.0)
                 else "") for v in (0.0, 1.0) for p in ("iknap", "none")
            for s in (1_000_000, 1_000_001)]
    pairs = report.paired_differences(rows)
    assert {p.reference for p in pairs} == {"iknap"}
    assert {p.value for p in pairs} == {"0.0"}
    md = _write(tmp_path, rows)
    assert f"iKnap {report.FAILED_CELL}" in md


def test_runtime_figure_has_no_makespan_caption(tmp_path: Path, monkeypatch) -> None:
    captions: list[str] = []
    import matplotlib.figure

    original = matplotlib.figure.Figure.suptitle

    def spy(self, text, *args, **kwargs):
        captions.append(text)
        return original(self, text, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "suptitle", spy)
    rows = [_row("runtime", 0.0, p, s) for p in ("iknap", "ocbc") for s in (1, 2)]
    rows += [_row("capability", 0.0, p, s) for p in ("iknap", "none") for s in (1, 2)]
    _write(tmp_path, rows)
    by_study = {c.split(":", 1)[0]: c for c in captions}
    assert "makespan" not in by_study["runtime"] and "select()" in by_study["runtime"]
    assert "makespan" in by_study["capability"]


def test_sweep_endpoints_pair_the_last_and_first_points_by_seed() -> None:
    from iknap_bench.report import sweep_endpoints

    rows = []
    for seed, (lo, hi) in enumerate([(10.0, 13.0), (20.0, 22.0), (30.0, 34.0)]):
        for x, v in ((0.0, lo), (1.0, (lo + hi) / 2), (2.0, hi)):
            rows.append({"study": "robustness", "param": "bandwidth", "point": f"b={x}",
                         "value": str(x), "x": str(x), "policy": "aoi", "seed": str(seed),
                         "makespan": str(v), "collisions": "1", "error": ""})
    rows.append({**rows[0], "seed": "9", "x": "2.0", "value": "2.0"})  # no first-point pair
    ((study, param, pol, first, last, st),) = sweep_endpoints(rows)
    assert (study, param, pol, first, last) == ("robustness", "bandwidth", "aoi", "0.0", "2.0")
    assert st["makespan"].n == 3 and st["makespan"].mean == 3.0
    assert st["collisions"].mean == 0.0


# ---------------------------------------------------------------------------- small n
def _sweep_rows(n_seeds: int, policies=("iknap", "none"), makespan=None) -> list[dict[str, str]]:
    """Two latency points; ``none`` is slower than iKnap by exactly 1 s on every seed (a
    zero-width interval), and both are 1 s slower at the last point."""
    makespan = makespan or {"iknap": 30.0, "none": 31.0}
    return [_row("capability", v, p, 1_000_000 + s, makespan=makespan[p] + s + v)
            for v in (0.0, 1.0) for p in policies for s in range(n_seeds)]


def test_no_significance_mark_below_the_minimum_seeds(tmp_path: Path) -> None:
    md = _write(tmp_path / "two", _sweep_rows(2))
    assert "**+1.0 ± 0.0**" not in md and "**+1.00 ± 0.00**" not in md
    assert "+1.0 ± 0.0 (n = 2)" in md  # the paired table names its count instead
    sweep = [ln for ln in md.splitlines() if ln.startswith("| latency_s | 0.0 → 1.0 |")]
    assert sweep and all(ln.endswith("| 2 (< 5: not judged) |") and "**" not in ln
                         for ln in sweep)
    pairs = report.paired_differences(_sweep_rows(2))
    assert not any(p.apart for p in pairs)


def test_significance_is_marked_from_the_minimum_seeds_on(tmp_path: Path) -> None:
    n = report.MIN_PAIRED_N
    md = _write(tmp_path, _sweep_rows(n))
    assert "**+1.0 ± 0.0**" in md
    assert not any("(n = " in ln for ln in md.splitlines() if ln.startswith("| "))
    assert any(ln.startswith("| latency_s | 0.0 → 1.0 |") and ln.endswith(f"| {n} |")
               for ln in md.splitlines())
    assert any(p.apart for p in report.paired_differences(_sweep_rows(n)))


def test_intervals_are_labelled(tmp_path: Path) -> None:
    md = _write(tmp_path, _sweep_rows(3))
    assert report.CI_LABEL == "95% CI (t)"
    assert "### latency_s: makespan (s), mean ± 95% CI (t)" in md
    assert "Paired by seed, policy − iKnap, mean ± 95% CI (t)" in md
    assert "last − first point of each sweep (mean ± 95% CI (t)" in md


# ---------------------------------------------------------------------------- colours
def _hex(color: str) -> str:
    from matplotlib.colors import to_hex

    return to_hex(color)


def test_every_policy_colour_is_its_own() -> None:
    colors = [_hex(report.policy_color(p)) for p in report.POLICY_STYLE]
    extra = [_hex(c) for c in report.EXTRA_COLORS]
    assert len(set(colors + extra)) == len(colors) + len(extra)


def test_an_unknown_policy_gets_a_stable_colour_of_its_own() -> None:
    registered = {_hex(style[1]) for style in report.POLICY_STYLE.values()}
    for name in ("my_selector", "random_pairwise:p=0.3", "iknap:tuned", "x"):
        color = report.policy_color(name)
        assert color in report.EXTRA_COLORS and _hex(color) not in registered
        assert report.policy_color(name) == color  # a hash of the name: the same every time
    # the same in another process (Python's own str hash is salted per process)
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", "from iknap_bench.report import policy_color;"
                          "print(policy_color('my_selector'))"], capture_output=True,
                         text=True, check=True, env={"PYTHONHASHSEED": "123",
                                                     **__import__("os").environ})
    assert out.stdout.strip() == report.policy_color("my_selector")


def test_one_figure_never_gives_two_policies_one_colour() -> None:
    names = [f"custom_{k}" for k in range(len(report.EXTRA_COLORS))] + ["iknap", "none"]
    colors = report.policy_colors(names)
    assert len(set(colors.values())) == len(names)
    assert colors["iknap"] == "tab:blue" and colors["none"] == "tab:purple"
    assert report.policy_colors(reversed(names)) == colors  # the set decides, not the order


def _figure(rows):
    groups = report.summarize(rows)
    return report.study_figure(groups, "capability")


def test_the_figure_draws_each_policy_in_its_colour() -> None:
    import matplotlib.pyplot as plt

    rows = _sweep_rows(3, ("iknap", "my_selector"), {"iknap": 30.0, "my_selector": 35.0})
    fig = _figure(rows)
    lines = {ln.get_label(): ln.get_color() for ln in fig.axes[0].get_lines()}
    assert lines["iKnap"] == "tab:blue"
    assert lines["my_selector"] == report.policy_color("my_selector") != "tab:blue"
    plt.close(fig)


# ---------------------------------------------------------------------------- hidden lines
def test_a_line_hidden_under_another_is_noted(tmp_path: Path) -> None:
    import matplotlib.pyplot as plt

    rows = _sweep_rows(3, ("iknap", "ocbc", "none"),
                       {"iknap": 30.0, "ocbc": 33.0, "none": 33.0})
    assert ("latency_s", "ocbc", "none") in report.hidden_lines(report.summarize(rows),
                                                                "capability", "makespan")
    fig = _figure(rows)
    texts = [t.get_text() for t in fig.axes[0].texts]
    assert "OCBC (reconstructed) = No communication (hidden under it)" in texts
    plt.close(fig)
    md = _write(tmp_path, rows)
    assert ("In the figure, OCBC (reconstructed)'s makespan (s) line vs latency_s lies under "
            "No communication's: the same mean at every point.") in md


def test_distinct_lines_get_no_note() -> None:
    rows = _sweep_rows(3, ("iknap", "none"))
    assert report.hidden_lines(report.summarize(rows), "capability", "makespan") == []


# ---------------------------------------------------------------------------- one point
def test_a_one_point_sweep_gets_error_bars() -> None:
    import matplotlib.pyplot as plt
    from matplotlib.container import ErrorbarContainer

    rows = [r for r in _sweep_rows(3) if r["value"] == "0.0"]
    fig = _figure(rows)
    bars = [c for c in fig.axes[0].containers if isinstance(c, ErrorbarContainer)]
    assert len(bars) == 2  # iKnap and no communication
    (segments,) = [c.lines[2][0].get_segments() for c in bars][:1]
    (low, high) = segments[0][:, 1]
    assert high - low > 0  # the interval, drawn
    assert [c.get_label() for c in bars] == ["iKnap", "No communication"]
    xs = [c.lines[0].get_xdata()[0] for c in bars]
    assert xs[0] < 0.0 < xs[1]  # side by side around the point, none covering another
    plt.close(fig)
    same = [r for r in _sweep_rows(3, ("iknap", "ocbc", "none"),
                                   {"iknap": 30.0, "ocbc": 33.0, "none": 33.0})
            if r["value"] == "0.0"]
    assert report.hidden_lines(report.summarize(same), "capability", "makespan") == []
