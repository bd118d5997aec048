"""The pre-registered panel: where does the selection matter, and how sure are we?

A panel (``presets/panel.json``) is a list of scenario × config **points** spanning team
density, human reactivity, blind-corner caution, latency, cycle frequency and the ``paper`` and
``lifelong`` scenarios; the **arms** every point runs (none, unlimited, random pairwise and the
paper-faithful and tuned versions of aoi, iKnap and OCBC); the **primary metrics** (one-shot:
mean travel time and collisions; lifelong: throughput and collisions per hour), the secondary
ones (makespan; mean task time) and the **contrasts**, all fixed in the file before its first
evaluation run (git history shows the order). Two commands:

``pilot`` (training seeds only) runs the pilot arms at every point and writes into the panel
file, per point, the standard deviations of the paired differences of the power contrasts
(``power.power_contrasts``), the best tuned selector on training seeds, the seed count that
gives 80% power for the pre-registered effect (a ``target_effect`` share of none's primary
metric), bounded by ``min_seeds`` / ``max_seeds`` (a point that needs more is marked
``underpowered``), its mean episode time, and the run's estimated wall time::

    python -m iknap_bench.panel pilot --write benchmarks/presets/panel.json

Seeds come in two tiers: the **confirmatory** arms (``power.confirmatory_arms``, e.g. none,
unlimited, random pairwise and the point's best) run the point's registered seeds; every other
arm runs the first ``base_seeds`` of them, and a contrast pairs the seeds both of its arms ran
(its seed count and MDE are printed beside it). A file without ``confirmatory_arms`` runs every
arm at the registered seeds.

``run`` (evaluation seeds) runs every arm at every point with its registered seeds and the
bandwidth curves, and writes the report (per-point tables, the contrasts with 95% intervals,
minimum detectable effects and Holm-adjusted p-values, the pooled table, the headroom share
with its bootstrap interval, seeds for 80% power, the heat map of where the selection matters,
performance-bandwidth curves per scenario) with the per-episode log it was computed from::

    python -m iknap_bench.panel run --out docs/panel          # = iknap-gate --panel

The log (``episodes.jsonl``; the repo keeps it as ``episodes.jsonl.gz``, unpacked by the next
run) is resumable: a rerun skips finished episodes whose digest (the
resolved config and policy, :func:`episode_digest`) still matches, and runs stale ones again
(a scenario, a default or a tuned setting changed since). The run exits 1
when a pooled gate check fails (headroom, or the selection matters), 0 otherwise.
"""

from __future__ import annotations

import argparse
import gzip
import json
import math
import os
import shlex
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.stats

from iknap_bench import runner
from iknap_bench.episode import (
    EVAL_SEED_BASE,
    episode_digest,
    make_config,
    parse_policy,
)
from iknap_bench.report import _table, describe, format_ci
from iknap_bench.runner import Job, JsonlLog, Pool, pending
from iknap_bench.runner import run_jobs as run_logged
from iknap_bench.warmup import warm_for
from iknap_env import scenarios

__all__ = ["Panel", "load_panel", "holm", "seeds_for_power", "mde", "main"]

HERE = Path(__file__).resolve().parent
DEFAULT_PANEL = HERE / "presets" / "panel.json"
#: z_{0.975} + z_{0.8}: a two-sided 5% test with 80% power
Z_POWER = float(scipy.stats.norm.ppf(0.975) + scipy.stats.norm.ppf(0.8))
#: the metrics every panel episode records
RECORD = ("makespan", "mean_travel_time", "collisions", "throughput", "mean_task_time",
          "collisions_per_hour", "corner_stops", "hard_stops", "slowdown_time",
          "messages_delivered", "bandwidth_used", "timeout", "optimizer_ms")
#: higher is better for these; lower for every other metric
HIGHER_BETTER = ("throughput",)


# ---------------------------------------------------------------------------- statistics
def mde(sd: float, n: int) -> float:
    """Minimum detectable paired effect (80% power, two-sided 5%) with ``n`` seeds."""
    return Z_POWER * sd / math.sqrt(n) if n > 0 else math.nan


def seeds_for_power(sd: float, effect: float) -> float:
    """Paired seeds for 80% power to detect ``effect`` (normal approximation)."""
    if not (math.isfinite(sd) and math.isfinite(effect)) or effect == 0:
        return math.inf
    return math.ceil((Z_POWER * sd / abs(effect)) ** 2)


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values (family-wise error), NaN kept as NaN."""
    idx = [i for i, p in enumerate(pvalues) if math.isfinite(p)]
    order = sorted(idx, key=lambda i: pvalues[i])
    out = [math.nan] * len(pvalues)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (len(order) - rank) * pvalues[i]))
        out[i] = running
    return out


def paired_test(d: Sequence[float]) -> tuple[float, float, float, float, int]:
    """(mean, 95% half-width, sd, two-sided p of a paired t-test, n) of differences ``d``."""
    s = describe(d)
    if s.n < 2:
        return s.mean, math.nan, math.nan, math.nan, s.n
    if s.std == 0:
        p = 1.0 if s.mean == 0 else 0.0
    else:
        t = s.mean / (s.std / math.sqrt(s.n))
        p = float(2 * scipy.stats.t.sf(abs(t), s.n - 1))
    return s.mean, s.ci95, s.std, p, s.n


def bootstrap_share(a: np.ndarray, b: np.ndarray, rng: np.random.Generator,
                    reps: int = 2000) -> tuple[float, float, float]:
    """(mean(a − b) / mean(a), 2.5% and 97.5% bootstrap quantiles over seeds)."""
    def share(x: np.ndarray, y: np.ndarray) -> float:
        return float((x.mean() - y.mean()) / x.mean())
    idx = rng.integers(0, len(a), (reps, len(a)))
    boots = np.array([share(a[i], b[i]) for i in idx])
    lo, hi = np.nanquantile(boots, [0.025, 0.975])
    return share(a, b), float(lo), float(hi)


# ---------------------------------------------------------------------------- the panel
@dataclass(frozen=True)
class Point:
    name: str
    config: dict[str, Any]
    axes: dict[str, Any]
    #: seeds of the confirmatory arms (from the power analysis)
    seeds: int
    best: str | None
    #: seeds of every other arm (descriptive; at most ``seeds``)
    base_seeds: int
    #: the power analysis asked for more seeds than ``max_seeds``
    underpowered: bool = False

    @property
    def lifelong(self) -> bool:
        return scenarios.get(str(self.config.get("scenario", "v1"))).lifelong


@dataclass(frozen=True)
class Panel:
    path: Path
    data: dict[str, Any]
    points: tuple[Point, ...]
    arms: dict[str, tuple[str, dict[str, Any]]]

    def primary(self, p: Point) -> list[str]:
        return list(self.data["primary"]["lifelong" if p.lifelong else "one_shot"])

    def secondary(self, p: Point) -> list[str]:
        return list(self.data["secondary"]["lifelong" if p.lifelong else "one_shot"])

    @property
    def contrasts(self) -> list[tuple[str, str]]:
        return [(a, b) for a, b in self.data["contrasts"]]

    @property
    def seed0(self) -> int:
        return int(self.data["seed0"])

    def confirmatory(self, p: Point) -> set[str]:
        """The arms that run the point's power-analysed seed count: ``power.confirmatory_arms``
        (``"best"`` is the point's best tuned selector), every arm when the file names none."""
        names = self.data["power"].get("confirmatory_arms")
        if names is None:
            return set(self.arms)
        return {str(p.best) if a == "best" else str(a) for a in names
                if a != "best" or p.best is not None}

    def n_seeds(self, p: Point, arm: str) -> int:
        """How many of the point's evaluation seeds ``arm`` runs there."""
        return p.seeds if arm in self.confirmatory(p) else min(p.base_seeds, p.seeds)

    def power_contrasts(self) -> list[tuple[str, str]]:
        """The contrasts whose pilot standard deviation sets a point's seed count (the
        largest need wins): ``power.power_contrasts``, by default random pairwise − best and
        none − unlimited."""
        spec = self.data["power"].get("power_contrasts",
                                      [["random_pairwise", "best"], ["none", "unlimited"]])
        return [(a, b) for a, b in spec]


def _need(ok: bool, path: Path, msg: str) -> None:
    if not ok:
        raise ValueError(f"panel {path}: {msg}")


def load_panel(path: Path | str = DEFAULT_PANEL) -> Panel:
    """Read and check a panel file (every point's config is built, every arm's policy parsed)."""
    path = Path(path)
    return panel_from_data(path, json.loads(path.read_text(encoding="utf-8")))


def panel_from_data(path: Path, data: Mapping[str, Any]) -> Panel:
    """Check ``data`` as the contents of the panel file ``path`` (named in errors)."""
    data = dict(data)
    for key in ("points", "arms", "primary", "secondary", "contrasts", "seed0", "power"):
        _need(key in data, path, f"missing field {key!r}")
    arms: dict[str, tuple[str, dict[str, Any]]] = {}
    for name, spec in data["arms"].items():
        parse_policy(spec["policy"])
        arms[name] = (spec["policy"], dict(spec.get("config", {})))
    points = []
    for p in data["points"]:
        make_config(p["config"])
        best = p.get("best")
        _need(best is None or best in arms, path, f"point {p['name']}: best {best!r} not an arm")
        seeds = int(p.get("seeds", data["power"]["min_seeds"]))
        base = int(p.get("base_seeds", data["power"].get("base_seeds", seeds)))
        _need(base >= 2, path, f"point {p['name']}: base_seeds must be >= 2, got {base}")
        points.append(Point(p["name"], dict(p["config"]), dict(p.get("axes", {})), seeds, best,
                            base, bool(p.get("underpowered", False))))
    for a, b in [*data["contrasts"], *data["power"].get("power_contrasts", [])]:
        _need(a in arms and (b in arms or b == "best"), path, f"contrast {a} − {b}: unknown arm")
    for a in data["power"].get("confirmatory_arms", []):
        _need(a in arms or a == "best", path, f"confirmatory arm {a!r}: unknown arm")
    _need(len({p.name for p in points}) == len(points), path, "point names must be unique")
    _need(int(data["seed0"]) >= EVAL_SEED_BASE, path, "seed0 must be an evaluation seed")
    return Panel(path, data, tuple(points), arms)


# ---------------------------------------------------------------------------- running
def _key(policy: str, config: Mapping[str, Any], seed: int) -> str:
    return json.dumps([policy, {k: str(v) for k, v in sorted(config.items())}, seed])


def run_jobs(jobs: Sequence[tuple[str, dict[str, Any], int]], log: JsonlLog, workers: int,
             label: str, quiet: bool = False) -> int:
    """Run the jobs not in ``log`` yet or stale there (appending each as it finishes; a row
    keeps :data:`RECORD`, its wall time and its digest), printing progress (``quiet``: only
    the count to run); returns how many ran."""
    todo = pending(_logged_jobs(jobs), log)
    stale = sum(j.key in log.done for j in todo)
    print(f"{label}: {len(todo)} of {len(jobs)} episodes to run ({workers} workers"
          + (f"; {stale} logged episodes are stale and run again" if stale else "") + ")",
          flush=True)
    if not todo:
        return 0
    secs = warm_for([j.policy for j in todo], [j.config for j in todo])
    if not quiet:
        print(f"  warm-up {secs:.0f} s", flush=True)
    t0 = time.perf_counter()
    step = max(1, len(todo) // 20)
    ran = [0]

    def progress(job: Job, row: Mapping[str, Any]) -> None:
        ran[0] += 1
        i = ran[0]
        if not quiet and (i % step == 0 or i == len(todo)):
            el = time.perf_counter() - t0
            print(f"  {i}/{len(todo)} episodes, {el:.0f} s elapsed, "
                  f"≈ {el / i * (len(todo) - i):.0f} s left", flush=True)

    return run_logged(todo, log, Pool(workers=workers, warm=False), on_row=progress)


def unpack_log(path: Path) -> None:
    """``path`` from its committed ``path.gz`` copy when only that exists (the repo keeps the
    logs compressed; a run appends to the plain file)."""
    packed = path.with_name(path.name + ".gz")
    if not path.exists() and packed.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(gzip.decompress(packed.read_bytes()))


def pack_log(path: Path) -> None:
    """Write ``path.gz`` beside ``path`` (byte-stable: no name or time in the header)."""
    packed = path.with_name(path.name + ".gz")
    tmp = packed.with_suffix(".tmp")
    with open(tmp, "wb") as raw, gzip.GzipFile(filename="", mode="wb", fileobj=raw,
                                                mtime=0) as f:
        f.write(path.read_bytes())
    tmp.replace(packed)


def _logged_jobs(jobs: Sequence[tuple[str, dict[str, Any], int]]) -> list[Job]:
    """The runner's jobs of (policy, config, seed) triples: logged under :func:`_key`, a row
    keeping :data:`RECORD`, its wall time and the current digest."""
    want = _wanted_digests(jobs)
    return [Job(_key(*j), *j, record=RECORD, digest=want[_key(*j)], wall=True) for j in jobs]


def _wanted_digests(jobs: Sequence[tuple[str, dict[str, Any], int]]) -> dict[str, str]:
    """Log key -> the current :func:`episode_digest` of each job (once per policy and config)."""
    cache: dict[str, str] = {}
    out = {}
    for pol, cfg, seed in jobs:
        ck = json.dumps([pol, cfg], sort_keys=True, default=str)
        if ck not in cache:
            cache[ck] = episode_digest(pol, cfg)
        out[_key(pol, cfg, seed)] = cache[ck]
    return out


def _seeds_of(panel: Panel) -> dict[str, list[int]]:
    """Each point's registered evaluation seeds (an arm runs the first
    :meth:`Panel.n_seeds` of them)."""
    return {p.name: list(range(panel.seed0, panel.seed0 + p.seeds)) for p in panel.points}


def _point_jobs(panel: Panel, seeds_of: Mapping[str, list[int]]
                ) -> list[tuple[str, tuple[str, dict[str, Any], int]]]:
    """(point name, (policy, config, seed)) of every arm at every point."""
    return [(p.name, (*_arm_config(panel, p, a), s)) for p in panel.points for a in panel.arms
            for s in seeds_of[p.name][: panel.n_seeds(p, a)]]


def _panel_jobs(panel: Panel, seeds_of: Mapping[str, list[int]]
                ) -> list[tuple[str, dict[str, Any], int]]:
    """(policy, config, seed) of every arm at every point."""
    return [job for _, job in _point_jobs(panel, seeds_of)]


def _rows(log: JsonlLog, policy: str, config: Mapping[str, Any],
          seeds: Sequence[int]) -> list[dict[str, Any]]:
    out = []
    for s in seeds:
        row = log.done[_key(policy, dict(config), s)]
        if row.get("error"):
            raise RuntimeError(f"{policy} {config} seed {s} failed: {row['error']}")
        out.append(row)
    return out


def _arm_config(panel: Panel, point: Point, arm: str) -> tuple[str, dict[str, Any]]:
    """(policy, config) of ``arm`` at ``point``; an arm's ``bandwidth_factor`` is a multiple
    of the point's own budget B."""
    pol, over = panel.arms[arm]
    over = dict(over)
    if "bandwidth_factor" in over:
        factor = float(over.pop("bandwidth_factor"))
        over["bandwidth"] = make_config(point.config).comm.bandwidth * factor
    return pol, {**point.config, **over}


def _values(rows: Sequence[Mapping[str, Any]], metric: str) -> np.ndarray:
    return np.array([float(r[metric]) for r in rows], dtype=float)


# ---------------------------------------------------------------------------- pilot
def _estimate_wall(panel: Panel, workers: int) -> float | None:
    """Seconds the evaluation run would take: every job at its point's mean pilot episode
    time (``pilot.episode_wall_s``), spread over ``workers``; None without pilot times."""
    specs = {s["name"]: s for s in panel.data["points"]}
    walls = {n: (s.get("pilot") or {}).get("episode_wall_s") for n, s in specs.items()}
    if any(w is None for w in walls.values()):
        return None
    seeds_of = _seeds_of(panel)
    # distinct job -> its point (the curves repeat the factor-1 jobs)
    point_of = {_key(*job): pname for pname, job in _point_jobs(panel, seeds_of)}
    for pname, _, _, pol, c, s in _curve_jobs(panel, seeds_of):
        point_of.setdefault(_key(pol, c, s), pname)
    total = sum(float(walls[pname] or 0.0) for pname in point_of.values())
    return total / max(1, workers)


def pilot(panel: Panel, workers: int, log_path: Path, write: Path | None,
          quiet: bool = False) -> dict[str, Any]:
    """Pilot arms on training seeds -> per point: sds, best tuned selector, seeds to register."""
    pw = panel.data["power"]
    seeds = list(range(int(pw["pilot_seed0"]), int(pw["pilot_seed0"]) + int(pw["pilot_seeds"])))
    _need(seeds[-1] < EVAL_SEED_BASE, panel.path, "pilot seeds must be training seeds")
    arms = list(pw["pilot_arms"])
    unpack_log(log_path)
    log = JsonlLog(log_path)
    jobs = [(*_arm_config(panel, p, a), s) for p in panel.points for a in arms for s in seeds]
    run_jobs(jobs, log, workers, "pilot", quiet)
    out: dict[str, Any] = {}
    points = []
    for p, spec in zip(panel.points, panel.data["points"], strict=True):
        m = panel.primary(p)[0]
        sign = -1.0 if m in HIGHER_BETTER else 1.0
        rows = {a: _rows(log, *_arm_config(panel, p, a), seeds) for a in arms}
        vals = {a: _values(r, m) for a, r in rows.items()}
        cands = [a for a in pw["best_candidates"]]
        best = min(cands, key=lambda a: sign * float(np.nanmean(vals[a])))
        none_mean = float(np.nanmean(vals["none"]))
        sds = {}
        for a, b in panel.power_contrasts():
            b = best if b == "best" else b
            sds[f"{a} − {b}"] = float(np.nanstd(vals[a] - vals[b], ddof=1))
        effect = float(pw["target_effect"]) * abs(none_mean)
        need = max(seeds_for_power(sd, effect) for sd in sds.values())
        n = int(min(max(need, int(pw["min_seeds"])), int(pw["max_seeds"])))
        walls = [float(r.get("wall_s", math.nan)) for rs in rows.values() for r in rs]
        spec = {**spec, "best": best, "seeds": n,
                "pilot": {"metric": m, "none_mean": round(none_mean, 4),
                          "target_effect": round(effect, 4),
                          "sd": {k: round(v, 4) for k, v in sds.items()},
                          "seeds_for_power": need,
                          "means": {a: round(float(np.nanmean(v)), 4) for a, v in vals.items()},
                          "episode_wall_s": round(float(np.nanmean(walls)), 3)
                          if np.isfinite(walls).any() else None}}
        if "base_seeds" in pw:
            spec["base_seeds"] = int(pw["base_seeds"])
        spec.pop("underpowered", None)
        if need > int(pw["max_seeds"]):
            spec["underpowered"] = True
        points.append(spec)
        out[p.name] = spec
        print(f"  {p.name:<18s} best {best:<12s} sd {max(sds.values()):6.2f} effect "
              f"{effect:5.2f} -> {need} seeds for 80% power, registered {n}"
              + (" (UNDERPOWERED: max_seeds)" if need > int(pw["max_seeds"]) else ""),
              flush=True)
    est = _estimate_wall(panel_from_data(panel.path, {**panel.data, "points": points}),
                         workers)
    if est is not None:
        print(f"estimated run: {est / 60:.1f} min with {workers} workers (pilot episode "
              f"times per point)", flush=True)
    log.close()
    pack_log(log_path)
    if write is not None:
        data = {**panel.data, "points": points}
        if est is not None:
            data["power"] = {**data["power"], "estimated_run_min": round(est / 60, 1),
                             "estimated_workers": workers}
        write.write_text(json.dumps(data, indent=2, allow_nan=True) + "\n", encoding="utf-8")
        print(f"wrote {write}")
    return out


# ---------------------------------------------------------------------------- run + report
def _curve_jobs(panel: Panel, seeds_of: Mapping[str, list[int]]
                ) -> list[tuple[str, str, float, str, dict[str, Any], int]]:
    """(point, arm, B factor, policy, config, seed) of the bandwidth curves."""
    cv = panel.data.get("curves")
    if not cv:
        return []
    out = []
    by_name = {p.name: p for p in panel.points}
    for pname in cv["points"]:
        p = by_name[pname]
        budget = make_config(p.config).comm.bandwidth
        seeds = seeds_of[pname][: int(cv["seeds"])]
        for arm in cv["arms"]:
            pol, cfg = _arm_config(panel, p, arm)
            for f in cv["factors"]:
                f = float(f)
                c = dict(cfg) if f == 1.0 else {**cfg, "bandwidth": budget * f}
                out += [(pname, arm, f, pol, c, s) for s in seeds]
    return out


def run(panel: Panel, out: Path, workers: int, command: str, quiet: bool = False) -> int:
    out.mkdir(parents=True, exist_ok=True)
    unpack_log(out / "episodes.jsonl")
    log = JsonlLog(out / "episodes.jsonl")
    seeds_of = _seeds_of(panel)
    jobs = _panel_jobs(panel, seeds_of)
    curve = _curve_jobs(panel, seeds_of)
    t0 = time.perf_counter()
    ran = run_jobs(jobs + [(pol, c, s) for _, _, _, pol, c, s in curve], log, workers,
                   "panel", quiet)
    wall = time.perf_counter() - t0
    log.close()
    pack_log(out / "episodes.jsonl")
    report, ok = write_report(panel, log, seeds_of, curve, out)
    report.insert(1, f"\n`{command}` — {len(jobs) + len(curve)} episodes ({len(log.done)} "
                     f"distinct), {ran} of them run by this call in {wall:.0f} s with "
                     f"{workers} workers, the rest read from the per-episode log "
                     f"`episodes.jsonl.gz` (keyed by policy, config and seed; each row carries "
                     f"the digest of the config and policy it ran).\n")
    (out / "report.md").write_text("\n".join(report) + "\n", encoding="utf-8")
    print(f"wrote {out / 'report.md'}; pooled gate {'PASSED' if ok else 'FAILED'}")
    return 0 if ok else 1


def _contrast_rows(panel: Panel, log: JsonlLog, seeds_of: Mapping[str, list[int]]
                   ) -> list[dict[str, Any]]:
    """One record per (point, contrast, metric) of the primary and secondary metrics."""
    recs = []
    for p in panel.points:
        seeds = seeds_of[p.name]
        vals = {a: {m: _values(_rows(log, *_arm_config(panel, p, a),
                                     seeds[: panel.n_seeds(p, a)]), m)
                    for m in panel.primary(p) + panel.secondary(p)} for a in panel.arms}
        for a, spec in panel.contrasts:
            b = p.best if spec == "best" else spec
            if b is None:
                continue
            # paired over the seeds both arms ran (the first n of the point's range)
            k = min(panel.n_seeds(p, a), panel.n_seeds(p, b))
            for m in panel.primary(p) + panel.secondary(p):
                d = vals[a][m][:k] - vals[b][m][:k]
                d = d[np.isfinite(d)]
                mean, half, sd, pv, n = paired_test(d.tolist())
                ref = float(np.nanmean(vals["none"][m][:k]))
                recs.append({"point": p.name, "a": a, "b": b, "contrast": f"{a} − {spec}",
                             "metric": m,
                             "primary": m in panel.primary(p), "mean": mean, "ci": half,
                             "sd": sd, "p": pv, "n": n, "mde": mde(sd, n),
                             "none": ref, "rel": mean / ref if ref else math.nan,
                             "seeds80": seeds_for_power(sd, mean)})
    # the Holm family: every distinct primary cell once ("best" repeats a named selector)
    cells: dict[tuple[str, str, str, str], list[dict[str, Any]]] = {}
    for r in recs:
        if r["primary"]:
            cells.setdefault((str(r["point"]), str(r["a"]), str(r["b"]), str(r["metric"])),
                             []).append(r)
    family = list(cells.values())
    for same, adj in zip(family, holm([c[0]["p"] for c in family]), strict=True):
        for r in same:
            r["p_holm"] = adj
    for r in recs:
        r.setdefault("p_holm", math.nan)
    return recs


def write_report(panel: Panel, log: JsonlLog, seeds_of: Mapping[str, list[int]],
                 curve: Sequence[tuple[str, str, float, str, dict[str, Any], int]],
                 out: Path) -> tuple[list[str], bool]:
    recs = _contrast_rows(panel, log, seeds_of)
    lines = [f"# The panel ({panel.path.name})", ""]
    lines += [panel.data.get("description", ""), "",
              "Paired differences a − b over the same evaluation seeds (same warehouse, "
              "crowd and sensor noise), 95% t-intervals; MDE: the minimum detectable effect "
              "with 80% power at the seeds used; p(Holm): Holm-adjusted over every distinct "
              "primary cell of the panel (point × contrast × primary metric); **apart**: p(Holm) "
              "< 0.05. Throughput is higher-better (a negative difference means a is worse); "
              "every other metric is lower-better.", ""]
    # ---- per-point tables
    lines += ["## Per point", ""]
    for p in panel.points:
        seeds = seeds_of[p.name]
        metrics = panel.primary(p) + panel.secondary(p)
        tiers = (f"{len(seeds)} seeds from {seeds[0]} for "
                 f"{', '.join(f'`{a}`' for a in panel.arms if a in panel.confirmatory(p))}, "
                 f"the first {min(p.base_seeds, p.seeds)} for the other arms"
                 if panel.confirmatory(p) != set(panel.arms) else
                 f"{len(seeds)} seeds from {seeds[0]}")
        lines += [f"### {p.name}", "",
                  f"config `{json.dumps(p.config)}`; {tiers}; best tuned selector on training "
                  f"seeds: `{p.best}`"
                  + ("; **underpowered**: the power analysis asked for more than max_seeds"
                     if p.underpowered else ""), ""]
        body = []
        for a in panel.arms:
            rows = _rows(log, *_arm_config(panel, p, a), seeds[: panel.n_seeds(p, a)])
            cells = []
            for m in metrics + ["corner_stops", "bandwidth_used"]:
                s = describe(_values(rows, m).tolist())
                cells.append(format_ci(s.mean, s.ci95, 1 if m != "collisions" else 2))
            timeouts = sum(bool(r["timeout"]) for r in rows)
            body.append([f"`{a}`", str(len(rows)), *cells, str(timeouts)])
        lines += _table(["arm", "seeds", *metrics, "corner stops", "bandwidth used",
                         "timeouts"], body)
        lines.append("")
        body = [[f"{r['a']} − {r['b']}", r["metric"], str(r["n"]), format_ci(r["mean"], r["ci"], 2),
                 f"{r['mde']:.2f}", f"{r['p_holm']:.3g}" if r["primary"] else "–",
                 "**apart**" if r["primary"] and r["p_holm"] < 0.05 else ""]
                for r in recs if r["point"] == p.name]
        lines += _table(["contrast", "metric", "seeds", "difference", "MDE", "p(Holm)", ""],
                        body)
        lines.append("")
    # ---- headroom
    lines += ["## Headroom (none vs unlimited, first primary metric)", "",
              "Share of none's value that unlimited sharing recovers, with a 95% bootstrap "
              "interval over seeds (2,000 resamples).", ""]
    rng = np.random.default_rng(0)
    body = []
    for p in panel.points:
        m = panel.primary(p)[0]
        k = min(panel.n_seeds(p, "none"), panel.n_seeds(p, "unlimited"))
        none_v = _values(_rows(log, *_arm_config(panel, p, "none"), seeds_of[p.name][:k]), m)
        unl_v = _values(_rows(log, *_arm_config(panel, p, "unlimited"), seeds_of[p.name][:k]),
                        m)
        ok = np.isfinite(none_v) & np.isfinite(unl_v)
        share, lo, hi = bootstrap_share(none_v[ok], unl_v[ok], rng)
        if m in HIGHER_BETTER:
            share, lo, hi = -share, -hi, -lo
        body.append([p.name, m, f"{100 * share:.1f}%", f"[{100 * lo:.1f}, {100 * hi:.1f}]"])
    lines += _table(["point", "metric", "headroom", "95% interval"], body)
    lines.append("")
    # ---- pooled
    lines += ["## Pooled over the points", "",
              "Each contrast's first-primary-metric difference as a share of none's value at "
              "its point (sign: positive = a worse), averaged over the points with equal "
              "weight; 95% normal interval from the per-point standard errors.", ""]
    pooled_rows, verdicts = _pooled(panel, recs)
    lines += _table(["contrast", "points", "pooled difference", "95% interval", ""],
                    pooled_rows)
    lines.append("")
    # ---- power
    lines += ["## Seeds for 80% power (observed effect, paired)", "",
              "Seeds needed to detect the observed difference with 80% power (two-sided 5%), "
              "per primary metric: random pairwise − the best tuned selector (chosen on "
              "training seeds) and random pairwise − aoi; one-shot and lifelong side by "
              "side.", ""]
    body = []
    for p in panel.points:
        for m in panel.primary(p):
            cells = []
            for ref in (p.best, "aoi"):
                r = next((r for r in recs if r["point"] == p.name and r["a"] ==
                          "random_pairwise" and r["b"] == ref and r["metric"] == m), None)
                cells.append("–" if r is None else
                             f"{r['seeds80']} (d = {r['mean']:.2f}, sd = {r['sd']:.2f})")
            body.append([p.name, m, *cells])
    lines += _table(["point", "metric", "random pairwise − best", "random pairwise − aoi"], body)
    lines.append("")
    # ---- the compact table (README)
    summary = _summary(panel, recs, seeds_of)
    (out / "summary.md").write_text("\n".join(summary + ["", *_table(
        ["contrast", "points", "pooled difference", "95% interval", ""], pooled_rows)])
        + "\n", encoding="utf-8")
    lines += ["## At a glance", ""] + summary + [""]
    # ---- figures
    figs = _figures(panel, log, seeds_of, recs, curve, out)
    lines += ["## Figures", ""] + [f"![{f.stem}]({f.name})" for f in figs] + [""]
    _write_csv(recs, out / "contrasts.csv")
    ok = all(verdicts.values())
    lines += ["## Gate", ""] + [f"- {k}: {'passed' if v else 'FAILED'}"
                                for k, v in verdicts.items()] + [""]
    return lines, ok


#: The contrasts of the compact table, by column title.
SUMMARY_COLUMNS = (("none − unlimited", "none", "unlimited"),
                   ("random pairwise − best", "random_pairwise", "best"),
                   ("random pairwise − aoi", "random_pairwise", "aoi"),
                   ("iknap − aoi", "iknap", "aoi"),
                   ("iknap:tuned − aoi:tuned", "iknap:tuned", "aoi:tuned"),
                   ("iknap:tuned − iknap", "iknap:tuned", "iknap"),
                   ("aoi:tuned at B/4 − at 2B", "aoi:tuned @ B/4", "aoi:tuned @ 2B"))


def _summary(panel: Panel, recs: Sequence[Mapping[str, Any]],
             seeds_of: Mapping[str, list[int]]) -> list[str]:
    """Per point, the first primary metric's key contrasts (difference ± 95% interval; *:
    apart after Holm)."""
    body = []
    columns = [c for c in SUMMARY_COLUMNS if c[1] in panel.arms
               and (c[2] == "best" or c[2] in panel.arms)]
    for p in panel.points:
        m = panel.primary(p)[0]
        cells = []
        for _, a, spec in columns:
            ref = p.best if spec == "best" else spec
            r = next((r for r in recs if r["point"] == p.name and r["a"] == a and r["b"] == ref
                      and r["metric"] == m), None)
            cells.append("–" if r is None else format_ci(r["mean"], r["ci"], 1)
                         + (" *" if r["p_holm"] < 0.05 else ""))
        body.append([p.name, m.replace("_", " "), str(len(seeds_of[p.name])), f"`{p.best}`",
                     *cells])
    return _table(["point", "metric", "seeds", "best (training)",
                   *(c for c, _, _ in columns)], body)


def _pooled(panel: Panel, recs: Sequence[Mapping[str, Any]]
            ) -> tuple[list[list[str]], dict[str, bool]]:
    rows, verdicts = [], {}
    for a, b in panel.contrasts:
        cells = [r for r in recs if r["contrast"] == f"{a} − {b}"
                 and r["metric"] == panel.primary(_point(panel, r["point"]))[0]]
        if not cells:
            continue
        # a cell without two finite pairs or a reference of 0 has no relative difference
        cells = [r for r in cells if r["n"] >= 2 and math.isfinite(r["sd"]) and r["none"]
                 and math.isfinite(r["none"])]
        if not cells:
            continue
        rel, se = [], []
        for r in cells:
            sign = -1.0 if r["metric"] in HIGHER_BETTER else 1.0
            rel.append(sign * r["rel"])
            se.append(r["sd"] / math.sqrt(r["n"]) / abs(r["none"]))
        m = float(np.mean(rel))
        h = 1.96 * math.sqrt(sum(s * s for s in se)) / len(se)
        name = f"{a} − {b}"
        apart = m - h > 0
        if (a, b) in (("none", "unlimited"), ("random_pairwise", "best")):
            verdicts[f"pooled {name} > 0"] = apart
        rows.append([name, str(len(cells)), f"{100 * m:+.1f}%", f"± {100 * h:.1f}",
                     "**apart**" if apart or m + h < 0 else ""])
    return rows, verdicts


def _point(panel: Panel, name: str) -> Point:
    return next(p for p in panel.points if p.name == name)


def _write_csv(recs: Sequence[Mapping[str, Any]], path: Path) -> None:
    import csv

    keys = ["point", "contrast", "a", "b", "metric", "primary", "mean", "ci", "sd", "n", "mde",
            "p", "p_holm", "none", "rel", "seeds80"]
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        for r in recs:
            w.writerow(r)


def _figures(panel: Panel, log: JsonlLog, seeds_of: Mapping[str, list[int]],
             recs: Sequence[Mapping[str, Any]],
             curve: Sequence[tuple[str, str, float, str, dict[str, Any], int]],
             out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs: list[Path] = []
    hm = panel.data.get("heatmap")
    if hm:
        xs, ys = hm["x_values"], hm["y_values"]
        grid = np.full((len(ys), len(xs)), np.nan)
        text = [["" for _ in xs] for _ in ys]
        for p in panel.points:
            if hm["x"] not in p.axes or hm["y"] not in p.axes or p.best is None:
                continue
            if any(p.axes.get(k) != v for k, v in hm.get("fixed", {}).items()):
                continue
            i, j = ys.index(p.axes[hm["y"]]), xs.index(p.axes[hm["x"]])
            m = panel.primary(p)[0]
            r = next(r for r in recs if r["point"] == p.name and r["a"] == "random_pairwise"
                     and r["b"] == p.best and r["metric"] == m)
            grid[i, j] = 100 * r["rel"]
            text[i][j] = (f"{100 * r['rel']:+.1f}%\n±{100 * r['ci'] / abs(r['none']):.1f}"
                          + (" *" if r["p_holm"] < 0.05 else ""))
        fig, ax = plt.subplots(figsize=(5.5, 4.2))
        lim = np.nanmax(np.abs(grid)) if np.isfinite(grid).any() else 1.0
        im = ax.imshow(grid, cmap="RdBu_r", vmin=-lim, vmax=lim, origin="lower")
        for i in range(len(ys)):
            for j in range(len(xs)):
                ax.text(j, i, text[i][j], ha="center", va="center", fontsize=8)
        ax.set_xticks(range(len(xs)), [str(x) for x in xs])
        ax.set_yticks(range(len(ys)), [str(y) for y in ys])
        ax.set_xlabel(hm["x"])
        ax.set_ylabel(hm["y"])
        ax.set_title("random pairwise − best selector, mean travel time\n(% of none; * apart "
                     "after Holm)", fontsize=9)
        fig.colorbar(im, ax=ax, label="% of none's mean travel time")
        fig.tight_layout()
        path = out / "heatmap.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        figs.append(path)
    cv = panel.data.get("curves")
    if cv and curve:
        for pname in cv["points"]:
            p = _point(panel, pname)
            m = panel.primary(p)[0]
            seeds = seeds_of[pname][: int(cv["seeds"])]
            fig, ax = plt.subplots(figsize=(5.5, 4.0))
            factors = [float(f) for f in cv["factors"]]
            xpos = list(range(len(factors)))
            for arm in cv["arms"]:
                ys_, hs = [], []
                for f in factors:
                    rows = [log.done[_key(pol, c, s)] for (pn, a, ff, pol, c, s) in curve
                            if pn == pname and a == arm and ff == f]
                    st = describe(_values(rows, m).tolist())
                    ys_.append(st.mean)
                    hs.append(st.ci95)
                ax.errorbar(xpos, ys_, yerr=hs, marker="o", capsize=3, label=arm)
            for ref, style in (("none", ":"), ("unlimited", "--")):
                st = describe(_values(_rows(log, *_arm_config(panel, p, ref), seeds),
                                      m).tolist())
                ax.axhline(st.mean, color="gray", ls=style, label=f"{ref} (B = "
                           f"{'0' if ref == 'none' else '∞'})")
            ax.set_xticks(xpos, [("∞" if not math.isfinite(f) else f"{f:g}B") for f in factors])
            ax.set_xlabel("per-cycle budget (multiples of the point's B)")
            ax.set_ylabel(m.replace("_", " "))
            ax.set_title(f"{pname}: {m.replace('_', ' ')} against the budget "
                         f"({len(seeds)} seeds, 95% CI)", fontsize=9)
            ax.legend(fontsize=7)
            fig.tight_layout()
            path = out / f"bandwidth_{pname}.png"
            fig.savefig(path, dpi=120)
            plt.close(fig)
            figs.append(path)
    return figs


# ---------------------------------------------------------------------------- CLI
def main(argv: Sequence[str] | None = None) -> int:
    from iknap_bench.cli import add_quiet, add_version, prog

    ap = argparse.ArgumentParser(prog=prog("iknap_bench.panel"), description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_version(ap)
    ap.add_argument("command", choices=["pilot", "run", "redigest"],
                    help="pilot: training seeds, registers seeds and best selectors; run: the "
                    "evaluation; redigest: record the current digest in the stale logged rows "
                    "of the panel's episodes, after re-running one per distinct config and "
                    "policy and finding it unchanged (e.g. after a new config field whose "
                    "default changes nothing); refused if any differs")
    ap.add_argument("--panel", type=Path, default=DEFAULT_PANEL,
                    help=f"the panel file (default {DEFAULT_PANEL.relative_to(HERE.parent)})")
    ap.add_argument("--out", type=Path, default=Path("docs/panel"),
                    help="run: the results folder (default docs/panel)")
    ap.add_argument("--log", type=Path, default=Path("docs/panel/pilot.jsonl"),
                    help="pilot: its per-episode log (default docs/panel/pilot.jsonl)")
    ap.add_argument("--write", type=Path, default=None,
                    help="pilot: write the registered seeds and best selectors into this file")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    add_quiet(ap)
    args = ap.parse_args(argv)
    panel = load_panel(args.panel)
    command = "python -m iknap_bench.panel " + shlex.join(
        list(argv) if argv is not None else sys.argv[1:])
    if args.command == "pilot":
        args.log.parent.mkdir(parents=True, exist_ok=True)
        pilot(panel, args.workers, args.log, args.write, args.quiet)
        return 0
    if args.command == "redigest":
        unpack_log(args.out / "episodes.jsonl")
        n, checked = redigest(panel, args.out / "episodes.jsonl", args.workers)
        pack_log(args.out / "episodes.jsonl")
        print(f"{n} stale logged rows now carry the current digest ({checked} of them re-ran "
              "equal to their logged rows first)")
        return 0
    return run(panel, args.out, args.workers, command, args.quiet)


def redigest(panel: Panel, path: Path, workers: int) -> tuple[int, int]:
    """Stamp the current :func:`episode_digest` into the stale logged rows of the panel's jobs
    (arms and curves) at ``path``, after re-running a sample of them unchanged
    (:func:`iknap_bench.runner.redigest`); returns (rows re-stamped, episodes re-run)."""
    seeds_of = _seeds_of(panel)
    jobs = _panel_jobs(panel, seeds_of)
    jobs += [(pol, c, s) for _, _, _, pol, c, s in _curve_jobs(panel, seeds_of)]
    return runner.redigest(_logged_jobs(jobs), path, Pool(workers=workers))


if __name__ == "__main__":
    raise SystemExit(main())
