"""The panel and the tuning: statistics against their definitions, a tiny panel end to end."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest
import scipy.stats
from hypothesis import given, settings
from hypothesis import strategies as st

from iknap_bench import panel, tune

TINY = {"n_robots": 2, "n_humans": 2, "max_time_s": 40.0}


@given(st.lists(st.floats(1e-6, 1.0), min_size=1, max_size=7))
@settings(max_examples=60, deadline=None)
def test_holm_equals_its_definition(ps: list[float]) -> None:
    """Holm: p_(i) adjusted = max_{j <= i} min(1, (k - j) p_(j)), by brute force over ranks."""
    k = len(ps)
    order = sorted(range(k), key=lambda i: ps[i])
    want = [0.0] * k
    for rank, i in enumerate(order):
        want[i] = max(min(1.0, (k - j) * ps[order[j]]) for j in range(rank + 1))
    assert panel.holm(ps) == pytest.approx(want)


def test_holm_keeps_nan_out_of_the_family() -> None:
    assert panel.holm([0.01, math.nan, 0.02])[0] == pytest.approx(0.02)
    assert math.isnan(panel.holm([0.01, math.nan])[1])


def test_paired_test_is_scipys_paired_t_test() -> None:
    rng = np.random.default_rng(3)
    a, b = rng.normal(10, 2, 25), rng.normal(9.5, 2, 25)
    mean, half, sd, p, n = panel.paired_test((a - b).tolist())
    ref = scipy.stats.ttest_rel(a, b)
    assert p == pytest.approx(ref.pvalue) and n == 25
    assert mean == pytest.approx(float(np.mean(a - b)))
    assert half == pytest.approx(scipy.stats.t.ppf(0.975, 24) * sd / 5)


def test_power_and_mde_are_inverse() -> None:
    n = panel.seeds_for_power(2.0, 0.8)
    assert panel.mde(2.0, n) <= 0.8 < panel.mde(2.0, n - 1)
    # simulated power of the paired test at that n is about 80%
    rng = np.random.default_rng(0)
    hits = sum(scipy.stats.ttest_1samp(rng.normal(0.8, 2.0, n), 0).pvalue < 0.05
               for _ in range(400))
    assert 0.70 < hits / 400 < 0.90
    assert panel.seeds_for_power(1.0, 0.0) == math.inf


def test_the_bootstrap_share_brackets_the_share() -> None:
    rng = np.random.default_rng(1)
    a = rng.normal(30, 3, 40)
    b = a - rng.normal(3, 1, 40)
    share, lo, hi = panel.bootstrap_share(a, b, np.random.default_rng(0))
    assert lo < share < hi and share == pytest.approx((a.mean() - b.mean()) / a.mean())


def test_every_selector_gets_the_same_tuning_budget_starting_at_its_default() -> None:
    budgets = {s: tune.settings(s, 5, 0) for s in tune.SPACES}
    assert {len(v) for v in budgets.values()} == {5}
    assert all(v[0] == {} for v in budgets.values())
    assert tune.settings("iknap", 5, 0) == tune.settings("iknap", 5, 0)  # seeded
    for s, v in budgets.items():
        for params in v[1:]:
            assert set(params) == set(tune.SPACES[s])
    assert tune.policy_string("iknap", {"mc": True, "p1": 2.0}) == "iknap_mc:p1=2.0"
    assert tune.policy_string("iknap", {"mc": False}) == "iknap"


def test_the_tuning_objective_is_relative_to_none_and_weighs_points_equally() -> None:
    none = {("v1", 0): {"mean_travel_time": 20.0}, ("v1", 1): {"mean_travel_time": 10.0},
            ("lifelong", 0): {"throughput": 50.0}}
    rows = {("v1", 0): {"mean_travel_time": 18.0}, ("v1", 1): {"mean_travel_time": 10.0},
            ("lifelong", 0): {"throughput": 100.0}}
    assert tune.objective(rows, none) == pytest.approx(((0.9 + 1.0) / 2 + 0.5) / 2)


def test_the_shipped_tuned_settings_load_and_name_their_tuning() -> None:
    import iknap_policies
    from iknap_bench.episode import make_selector, parse_policy

    for name in ("aoi", "iknap", "ocbc"):
        record = json.loads((iknap_policies.TUNED_DIR / f"{name}.json").read_text())
        assert record["budget"] == json.loads(
            (iknap_policies.TUNED_DIR / "aoi.json").read_text())["budget"]
        assert all(s < 1_000_000 for s in record["seeds"])  # training seeds only
        pol, kwargs = parse_policy(f"{name}:tuned")
        assert (pol, kwargs) == (record["policy"], record["kwargs"])
        make_selector(f"{name}:tuned")
    with pytest.raises(ValueError, match="no tuned setting"):
        parse_policy("random_pairwise:tuned")


def _tiny_panel(tmp_path, seeds: int = 2) -> panel.Panel:
    data = json.loads(panel.DEFAULT_PANEL.read_text())
    data["arms"] = {k: data["arms"][k] for k in ("none", "unlimited", "random_pairwise", "aoi")}
    data["contrasts"] = [["none", "unlimited"], ["random_pairwise", "best"],
                         ["random_pairwise", "aoi"]]
    data["power"].update(pilot_seeds=3, pilot_arms=["none", "unlimited", "random_pairwise",
                                                    "aoi"], best_candidates=["aoi"],
                         min_seeds=seeds, max_seeds=seeds)
    data["points"] = [
        {"name": "a", "config": {"scenario": "v1", **TINY},
         "axes": {"nav.corner_stop_s": 4.0, "humans.avoid_robots": "none", "scenario": "v1",
                  "density": "default", "comm.latency_s": 0.0, "comm.comm_hz": 5.0}},
        {"name": "life", "config": {"scenario": "lifelong", **TINY}, "axes": {}},
    ]
    data["curves"] = {"points": ["a"], "arms": ["aoi"], "factors": [0.5, 1, math.inf],
                      "seeds": 2}
    path = tmp_path / "panel.json"
    path.write_text(json.dumps(data))
    return panel.load_panel(path)


@pytest.mark.statistical
def test_a_tiny_panel_pilots_registers_runs_and_reports(tmp_path, capsys) -> None:
    p = _tiny_panel(tmp_path)
    reg = tmp_path / "registered.json"
    panel.pilot(p, 1, tmp_path / "pilot.jsonl", reg)
    registered = panel.load_panel(reg)
    assert [q.best for q in registered.points] == ["aoi", "aoi"]
    assert [q.seeds for q in registered.points] == [2, 2]
    code = panel.run(registered, tmp_path / "out", 1, "test")
    assert code in (0, 1)
    out = tmp_path / "out"
    text = (out / "report.md").read_text()
    for needle in ("## Per point", "### life", "throughput", "## Pooled over the points",
                   "## Seeds for 80% power", "random pairwise − aoi", "p(Holm)",
                   "heatmap.png", "bandwidth_a.png", "## Gate"):
        assert needle in text, needle
    assert (out / "heatmap.png").stat().st_size > 0 and (out / "contrasts.csv").exists()
    lines = (out / "episodes.jsonl").read_text().splitlines()
    # 2 points x 4 arms x 2 seeds, plus the curve's B/2 and B = inf levels (B at factor 1 is
    # the panel's own aoi arm)
    assert len(lines) == 2 * 4 * 2 + 2 * 2
    capsys.readouterr()
    panel.run(registered, out, 1, "test")  # resumed: nothing to run again
    assert "panel: 0 of" in capsys.readouterr().out
    keys = [json.loads(x)["key"] for x in lines]
    assert len(set(keys)) == len(keys)
    # a row whose config or policy no longer resolves the same (a scenario or a tuned setting
    # changed) is stale: it runs again, and its new row wins
    rec = json.loads(lines[0])
    rec["row"]["digest"] = "0" * 16
    (out / "episodes.jsonl").write_text("\n".join([json.dumps(rec), *lines[1:]]) + "\n")
    panel.run(registered, out, 1, "test")
    printed = capsys.readouterr().out
    assert "panel: 1 of" in printed and "1 logged episodes are stale" in printed
    again = (out / "episodes.jsonl").read_text().splitlines()
    assert len(again) == len(lines) + 1
    assert json.loads(again[-1])["key"] == rec["key"]
    assert json.loads(again[-1])["row"]["digest"] == json.loads(lines[0])["row"]["digest"]
    # redigest: a stale row whose episode re-runs as logged is re-stamped, not re-run ...
    rec = json.loads(again[1])
    rec["row"]["digest"] = "f" * 16
    (out / "episodes.jsonl").write_text("\n".join([again[0], json.dumps(rec), *again[2:]])
                                        + "\n")
    assert panel.redigest(registered, out / "episodes.jsonl", 1) == (1, 1)
    # ... but one that re-runs differently is refused, and nothing is rewritten
    restamped = (out / "episodes.jsonl").read_text()
    bad = json.loads(again[2])
    bad["row"]["digest"], bad["row"]["collisions"] = "e" * 16, bad["row"]["collisions"] + 1
    tampered = "\n".join([*restamped.splitlines()[:2], json.dumps(bad), *again[3:]]) + "\n"
    (out / "episodes.jsonl").write_text(tampered)
    with pytest.raises(RuntimeError, match=r"re-ran with collisions = .* the episodes changed"):
        panel.redigest(registered, out / "episodes.jsonl", 1)
    assert (out / "episodes.jsonl").read_text() == tampered
    (out / "episodes.jsonl").write_text(restamped)
    panel.run(registered, out, 1, "test")
    assert "panel: 0 of" in capsys.readouterr().out
    # the log travels compressed: a run from the .gz alone resumes from it
    plain = (out / "episodes.jsonl").read_bytes()
    (out / "episodes.jsonl").unlink()
    panel.run(registered, out, 1, "test")
    assert "panel: 0 of" in capsys.readouterr().out
    assert (out / "episodes.jsonl").read_bytes() == plain


def test_the_episode_digest_sees_a_scenario_and_a_tuned_setting() -> None:
    base = panel.episode_digest("aoi", {"scenario": "v1"})
    assert base == panel.episode_digest("aoi", {"scenario": "v1", "n_robots": 12})
    assert base != panel.episode_digest("aoi", {"scenario": "v0"})
    assert base != panel.episode_digest("aoi:tuned", {"scenario": "v1"})
    assert base != panel.episode_digest("aoi", {"scenario": "v1", "bandwidth": 16.0})


def test_the_registered_panel_spans_what_it_promises() -> None:
    p = panel.load_panel()
    axes = {k: {q.axes.get(k) for q in p.points} for k in
            ("density", "humans.avoid_robots", "nav.corner_stop_s", "comm.latency_s",
             "comm.comm_hz", "scenario")}
    assert {"small", "default", "dense"} <= axes["density"]
    assert {"none", "seen", "all"} <= axes["humans.avoid_robots"]
    assert {0.0, 2.0, 4.0} <= axes["nav.corner_stop_s"]
    assert {0.0, 0.5} <= axes["comm.latency_s"] and {2.5, 5.0, 10.0} <= axes["comm.comm_hz"]
    assert {"paper", "lifelong"} <= axes["scenario"]
    assert len(p.points) >= 8
    for a, b in itertools.product(("aoi", "iknap", "ocbc"), ("", ":tuned")):
        assert a + b in p.arms
    assert all(q.best is not None and q.seeds >= p.data["power"]["min_seeds"]
               for q in p.points)


@pytest.mark.statistical
def test_the_tuning_command_writes_one_file_per_selector_with_its_record(tmp_path,
                                                                         monkeypatch) -> None:
    monkeypatch.setattr(tune, "POINTS", {"v1": {"scenario": "v1", **TINY},
                                         "lifelong": {"scenario": "lifelong", **TINY}})
    out, write = tmp_path / "out", tmp_path / "tuned"
    args = ["--selectors", "aoi", "iknap", "--budget", "2", "--seeds", "2", "--workers", "1",
            "--out", str(out), "--write", str(write)]
    assert tune.main(args) == 0
    for name in ("aoi", "iknap"):
        record = json.loads((write / f"{name}.json").read_text())
        assert record["budget"] == 2 and len(record["tried"]) == 2
        assert record["objective"] == min(t["objective"] for t in record["tried"])
        assert record["tried"][0]["policy"] == name  # the default comes first
    assert "## aoi" in (out / "tuning.md").read_text()
    n = len((out / "tuning.jsonl").read_text().splitlines())
    assert n == (1 + 2 + 2) * 2 * 2  # none + 2 settings each, 2 points, 2 seeds
    assert tune.main(args) == 0  # resumed from the log: nothing runs twice
    assert len((out / "tuning.jsonl").read_text().splitlines()) == n
    # --redigest re-stamps a stale row whose episode re-runs unchanged, running nothing else
    lines = (out / "tuning.jsonl").read_text().splitlines()
    rec = json.loads(lines[0])
    fresh_digest, rec["row"]["digest"] = rec["row"]["digest"], "0" * 16
    (out / "tuning.jsonl").write_text("\n".join([json.dumps(rec), *lines[1:]]) + "\n")
    assert tune.main([*args, "--redigest"]) == 0
    again = (out / "tuning.jsonl").read_text().splitlines()
    assert len(again) == n and json.loads(again[0])["row"]["digest"] == fresh_digest
    with pytest.raises(SystemExit):
        tune.main(["--seed0", "999999", "--seeds", "5"])  # would reach evaluation seeds


@pytest.mark.statistical
def test_the_gate_runs_a_panel_and_its_exit_code_is_the_pooled_verdict(tmp_path) -> None:
    from iknap_bench import gate

    p = _tiny_panel(tmp_path)
    data = dict(p.data)
    for spec in data["points"]:
        spec.update(best="aoi", seeds=2)
    (tmp_path / "reg.json").write_text(json.dumps(data))
    code = gate.main(["--panel", str(tmp_path / "reg.json"), "--panel-out",
                      str(tmp_path / "g"), "--workers", "1"])
    text = (tmp_path / "g" / "report.md").read_text()
    verdicts = [line for line in text.splitlines() if line.startswith("- pooled")]
    assert len(verdicts) == 2
    assert code == (0 if all(v.endswith("passed") for v in verdicts) else 1)


@pytest.mark.statistical
def test_seed_tiers_confirmatory_arms_run_the_power_seeds_the_others_base_seeds(
        tmp_path) -> None:
    """Two tiers: none, unlimited, random pairwise and the point's best run ``seeds``; any other
    arm runs the first ``base_seeds``; a contrast pairs the seeds both arms ran; the pilot
    marks a point whose power analysis asks for more than ``max_seeds`` and estimates the run
    from its own episode times."""
    data = json.loads(panel.DEFAULT_PANEL.read_text())
    data["arms"] = {k: data["arms"][k] for k in ("none", "unlimited", "random_pairwise", "aoi",
                                                 "iknap")}
    data["contrasts"] = [["none", "unlimited"], ["random_pairwise", "best"],
                         ["random_pairwise", "iknap"]]
    data["power"].update(pilot_seeds=3, pilot_arms=["none", "unlimited", "random_pairwise",
                                                    "aoi"], best_candidates=["aoi"],
                         min_seeds=3, max_seeds=3, base_seeds=2, target_effect=1e-6,
                         confirmatory_arms=["none", "unlimited", "random_pairwise", "best"],
                         power_contrasts=[["random_pairwise", "best"]])
    small = {"scenario": "v1", "n_robots": 4, "n_humans": 8, "max_time_s": 30.0}
    data["points"] = [{"name": "a", "config": small, "axes": {}}]
    data.pop("curves")
    data.pop("heatmap")
    path = tmp_path / "panel.json"
    path.write_text(json.dumps(data))
    reg = tmp_path / "registered.json"
    panel.pilot(panel.load_panel(path), 1, tmp_path / "pilot.jsonl", reg)
    registered = panel.load_panel(reg)
    (pt,) = registered.points
    assert (pt.best, pt.seeds, pt.base_seeds, pt.underpowered) == ("aoi", 3, 2, True)
    assert registered.confirmatory(pt) == {"none", "unlimited", "random_pairwise", "aoi"}
    assert [registered.n_seeds(pt, a) for a in registered.arms] == [3, 3, 3, 3, 2]
    spec = json.loads(reg.read_text())
    walls = spec["points"][0]["pilot"]["episode_wall_s"]
    assert spec["power"]["estimated_run_min"] == pytest.approx(round(walls * 14 / 60, 1))
    panel.run(registered, tmp_path / "out", 1, "test")
    rows = [json.loads(x) for x in (tmp_path / "out" / "episodes.jsonl").read_text()
            .splitlines()]
    per_policy = {}
    for r in rows:
        pol = json.loads(r["key"])[0]
        per_policy[pol] = per_policy.get(pol, 0) + 1
    assert per_policy == {"none": 3, "unlimited": 3, "random_pairwise": 3, "aoi": 3, "iknap": 2}
    csv_rows = (tmp_path / "out" / "contrasts.csv").read_text().splitlines()
    import csv
    recs = list(csv.DictReader(csv_rows))
    n_of = {(r["contrast"], r["metric"]): int(r["n"]) for r in recs}
    assert n_of[("random_pairwise − best", "mean_travel_time")] == 3
    assert n_of[("random_pairwise − iknap", "mean_travel_time")] == 2
    assert "**underpowered**" in (tmp_path / "out" / "report.md").read_text()


def test_the_panel_cli_is_quiet_on_request_and_names_its_version(tmp_path, capsys) -> None:
    p = _tiny_panel(tmp_path)
    reg = tmp_path / "registered.json"
    panel.pilot(p, 1, tmp_path / "pilot.jsonl", reg, quiet=True)
    printed = capsys.readouterr().out
    assert "episodes," not in printed and "warm-up" not in printed
    assert "pilot: " in printed  # the count to run is still said
    code = panel.main(["run", "--panel", str(reg), "--out", str(tmp_path / "out"),
                       "--workers", "1", "--quiet"])
    printed = capsys.readouterr().out
    assert code in (0, 1) and "episodes," not in printed and "report.md" in printed
    with pytest.raises(SystemExit) as exc:
        panel.main(["--version"])
    assert exc.value.code == 0
    assert "iknap_bench.panel (iknap-env " in capsys.readouterr().out
