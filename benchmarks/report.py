"""Summary tables, plots and ``report.md`` from a benchmark folder's ``episodes.csv``.

``python -m iknap_bench.report DIR`` rebuilds them (``iknap_bench.run`` calls it at the end).

Statistics per (study, point, policy) and metric: mean, sample standard deviation, the
half-width of the 95% confidence interval of the mean from the t-distribution
(``t_{0.975, n-1} · std / sqrt(n)``) and ``n``, the number of episodes with a finite value.
NaN values are left out of the means and counted: ``makespan`` is NaN for a timed-out episode
(and ``mean_travel_time`` when no robot arrived), so its mean is over *finished* episodes and
the tables show the timeouts beside it; failed episodes (``error`` set) have no metrics and
are counted as errors.

Every policy runs on the same seeded scenarios (common random numbers, down to the crowd), so
policies are also compared *paired by seed*: ``paired.csv`` and the report's "paired" tables give
the mean difference (policy − reference, the reference being iKnap where it ran) over the seeds
both finished, with the t-interval of that mean. Seed-to-seed variation (one warehouse is simply
slower than another) cancels in the differences, so they resolve effects that the per-policy
intervals hide.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import sys
from collections import Counter, defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import scipy.stats

from iknap_bench.studies import study_kind
from iknap_env import metrics as metric_table

__all__ = [
    "SUMMARY_METRICS",
    "t_quantile",
    "describe",
    "paired_stats",
    "format_ci",
    "sweep_endpoints",
    "read_episodes",
    "summarize",
    "write_summary",
    "paired_differences",
    "write_paired",
    "plot_study",
    "study_figure",
    "policy_color",
    "policy_colors",
    "hidden_lines",
    "is_apart",
    "MIN_PAIRED_N",
    "CI_LABEL",
    "write_report",
    "main",
]

#: Metrics summarized per study point and policy (in summary.csv and the detail tables) and
#: compared paired by seed (paired.csv and the report's paired tables): iknap_env.metrics.
SUMMARY_METRICS: tuple[str, ...] = metric_table.names("summary")
PAIRED_METRICS: tuple[str, ...] = metric_table.names("paired")

#: Paired differences over fewer seeds than this are shown but never marked as apart (bold
#: in report.md, ``apart`` in paired.csv): with 2-4 seeds the t interval is unreliable, and
#: two identical differences give a zero-width interval around a "significant" mean.
MIN_PAIRED_N = 5
#: How the report names its intervals (every interval here is Student's t, :func:`describe`).
CI_LABEL = "95% CI (t)"

#: Display name, colour and line style per registered policy (the paper's figure colours).
#: Any other name (a variant such as ``random_pairwise:p=0.3``, a custom selector) gets a
#: colour of :data:`EXTRA_COLORS` chosen by a hash of its name (:func:`policy_colors`).
POLICY_STYLE: dict[str, tuple[str, str, str]] = {
    "iknap": ("iKnap", "tab:blue", "-"),
    "aoi": ("AoI (age of information)", "tab:cyan", "-"),
    "iknap_mc": ("iKnap MC (one per receiver-worker)", "tab:olive", "-."),
    "greedy_ratio": ("Greedy θ/β (½-approx.)", "tab:brown", ":"),
    "ocbc": ("OCBC (reconstructed)", "tab:green", "-"),
    "random_pairwise": ("Random pairwise", "tab:red", "-"),
    "random_broadcast": ("Random broadcast", "tab:orange", "-"),
    "none": ("No communication", "tab:purple", "-"),
    "unlimited": ("Unlimited (B = inf)", "tab:gray", "--"),
}
POLICY_ORDER = tuple(POLICY_STYLE)
#: Colours for the policies POLICY_STYLE does not name: none of its colours, distinct from
#: each other, dark enough for a line (tab20b's darker shades, tab:pink and black).
EXTRA_COLORS: tuple[str, ...] = (
    "#e377c2", "#393b79", "#5254a3", "#6b6ecf", "#637939", "#8ca252", "#8c6d31", "#bd9e39",
    "#843c39", "#ad494a", "#d6616b", "#7b4173", "#a55194", "#ce6dbd", "#000000",
)

#: Axis labels of the swept parameters.
PARAM_LABEL: dict[str, str] = {
    "n+m": "robots + humans  n + m",
    "noise_alpha": "noise parameter  α",
    "latency_s": "communication latency (s)",
    "n_walls": "wall count  w",
    "comm_hz": "communication frequency (Hz)",
    "bandwidth": "bandwidth limit  B",
    "horizon_s": "prediction horizon  t_H (s)",
}
METRIC_LABEL: dict[str, str] = {m.name: metric_table.label(m.name)
                                for m in metric_table.METRICS if m.title}


# ---------------------------------------------------------------------------- statistics
def t_quantile(df: int, confidence: float = 0.95) -> float:
    """The two-sided ``confidence`` quantile of Student's t with ``df`` >= 1 degrees of freedom
    (12.706 at df = 1, 2.093 at df = 19): ``scipy.stats.t.ppf``, the one CI routine."""
    if df < 1:
        raise ValueError(f"df must be >= 1, got {df}")
    return float(scipy.stats.t.ppf(0.5 + confidence / 2.0, df))


@dataclass(frozen=True)
class Stats:
    mean: float
    std: float
    ci95: float
    n: int


def describe(values: Iterable[float]) -> Stats:
    """Mean, sample std, 95% CI half-width (t) and count of the finite values."""
    xs = [v for v in values if math.isfinite(v)]
    n = len(xs)
    if n == 0:
        return Stats(math.nan, math.nan, math.nan, 0)
    mean = math.fsum(xs) / n
    if n == 1:
        return Stats(mean, math.nan, math.nan, 1)
    std = math.sqrt(math.fsum((x - mean) ** 2 for x in xs) / (n - 1))
    return Stats(mean, std, t_quantile(n - 1) * std / math.sqrt(n), n)


def paired_stats(a: Sequence[Mapping[str, Any]], b: Sequence[Mapping[str, Any]],
                 key: str) -> Stats:
    """:func:`describe` of the per-seed differences ``a[i][key] - b[i][key]`` of two arms' rows
    in the same seed order (a seed where either value is not finite drops out)."""
    return describe(float(x[key]) - float(y[key]) for x, y in zip(a, b, strict=True))


# ---------------------------------------------------------------------------- reading
def _float(text: str | None) -> float:
    if text is None or text == "":
        return math.nan
    if text in ("True", "False"):
        return float(text == "True")
    try:
        return float(text)
    except ValueError:
        return math.nan


def read_episodes(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def check_unique(rows: Sequence[Mapping[str, str]], where: str = "the rows") -> None:
    """ValueError naming the (study, point, policy, seed) keys that occur more than once in
    ``rows``: a copy of an episode is not another seed (it would shrink the intervals)."""
    seen: set[tuple[str, str, str, str]] = set()
    duplicates: dict[tuple[str, str, str, str], int] = {}
    for r in rows:
        key = (r["study"], r["point"], r["policy"], r["seed"])
        if key in seen:
            duplicates[key] = duplicates.get(key, 1) + 1
        seen.add(key)
    if duplicates:
        named = ", ".join(f"{k} x{n}" for k, n in list(duplicates.items())[:5])
        more = f" and {len(duplicates) - 5} more" if len(duplicates) > 5 else ""
        raise ValueError(f"{where} hold {len(duplicates)} duplicate (study, point, policy, "
                         f"seed) rows: {named}{more}; each episode must appear once (were two "
                         "runs writing the same folder?): delete the extra lines")


@dataclass
class Group:
    """The episodes of one (study, param, point, policy)."""

    study: str
    param: str
    point: str
    value: str
    x: float
    policy: str
    episodes: int = 0
    errors: int = 0
    timeouts: int = 0
    stats: dict[str, Stats] = field(default_factory=dict)


def _policy_rank(policy: str) -> tuple[int, str]:
    base = policy.split(":", 1)[0]
    return (POLICY_ORDER.index(base) if base in POLICY_ORDER else len(POLICY_ORDER), policy)


def summarize(rows: Sequence[Mapping[str, str]]) -> list[Group]:
    """One :class:`Group` per (study, param, point, policy), in study/sweep/x/policy order.
    ValueError if a (study, point, policy, seed) occurs twice (:func:`check_unique`)."""
    check_unique(rows)
    by_key: dict[tuple[str, str, str, str], list[Mapping[str, str]]] = defaultdict(list)
    for row in rows:
        by_key[(row["study"], row["param"], row["point"], row["policy"])].append(row)
    study_order = {s: i for i, s in enumerate(dict.fromkeys(r["study"] for r in rows))}
    param_order = {p: i for i, p in enumerate(dict.fromkeys(r["param"] for r in rows))}
    groups = []
    for (study, param, point, policy), items in by_key.items():
        ok = [r for r in items if not r.get("error")]
        g = Group(study, param, point, items[0]["value"], _float(items[0]["x"]), policy,
                  episodes=len(items), errors=len(items) - len(ok),
                  timeouts=sum(r.get("timeout") == "True" for r in ok))
        for metric in dict.fromkeys((*SUMMARY_METRICS, *study_kind(study).metrics)):
            g.stats[metric] = describe(_float(r.get(metric)) for r in ok)
        groups.append(g)
    groups.sort(key=lambda g: (study_order[g.study], param_order[g.param], g.x,
                               _policy_rank(g.policy)))
    return groups


def write_summary(groups: Sequence[Group], path: Path) -> None:
    header = ["study", "param", "point", "value", "x", "policy", "episodes", "errors",
              "timeouts"]
    for metric in SUMMARY_METRICS:
        header += [f"{metric}_mean", f"{metric}_std", f"{metric}_ci95", f"{metric}_n"]
    with path.open("w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        for g in groups:
            line: list[Any] = [g.study, g.param, g.point, g.value, repr(g.x), g.policy,
                               g.episodes, g.errors, g.timeouts]
            for metric in SUMMARY_METRICS:
                s = g.stats[metric]
                line += [repr(s.mean), repr(s.std), repr(s.ci95), s.n]
            w.writerow(line)


# ---------------------------------------------------------------------------- paired comparisons
@dataclass(frozen=True)
class Paired:
    """Seed-paired difference ``policy − reference`` of one metric at one study point."""

    study: str
    param: str
    point: str
    value: str
    x: float
    policy: str
    reference: str
    metric: str
    stats: Stats

    @property
    def apart(self) -> bool:
        """The 95% interval of the mean difference excludes 0, over at least
        :data:`MIN_PAIRED_N` seeds (:func:`is_apart`)."""
        return is_apart(self.stats)


def is_apart(s: Stats) -> bool:
    """A paired difference is marked as apart from 0: at least :data:`MIN_PAIRED_N` seeds
    and a finite 95% interval that excludes 0."""
    return s.n >= MIN_PAIRED_N and math.isfinite(s.ci95) and abs(s.mean) > s.ci95


def _diff_cell(s: Stats, digits: int) -> str:
    """A paired difference in report.md: ``+1.2 ± 0.8``, bold when :func:`is_apart`; under
    :data:`MIN_PAIRED_N` seeds never bold, with its n (``+1.00 ± 0.00 (n = 2)``)."""
    if s.n == 0:
        return "–"
    txt = f"{s.mean:+.{digits}f}" + (f" ± {s.ci95:.{digits}f}" if math.isfinite(s.ci95) else "")
    if s.n < MIN_PAIRED_N:
        return f"{txt} (n = {s.n})"
    return f"**{txt}**" if is_apart(s) else txt


def _reference(policies: Iterable[str]) -> str:
    pols = sorted(set(policies), key=_policy_rank)
    return "iknap" if "iknap" in pols else pols[0]


def paired_differences(rows: Sequence[Mapping[str, str]]) -> list[Paired]:
    """Per (study, point, policy != reference, metric): the differences policy − reference
    over the seeds where both have a finite value (failed episodes left out). Studies
    declared unpaired (``StudyKind.paired``: the runtime study, whose episodes are cut short on
    purpose) are left out. ValueError on duplicate rows (:func:`check_unique`)."""
    check_unique(rows)
    points: dict[tuple[str, str, str], list[Mapping[str, str]]] = defaultdict(list)
    for r in rows:
        if study_kind(r["study"]).paired:
            points[(r["study"], r["param"], r["point"])].append(r)
    out = []
    for (study, param, point), items in points.items():
        # the reference is chosen among every policy that ran at the point, failed or not: a
        # failed iKnap leaves its point without pairs instead of silently changing the reference
        ref = _reference(r["policy"] for r in items)
        by_pol: dict[str, dict[str, Mapping[str, str]]] = defaultdict(dict)
        for r in items:
            if not r.get("error"):
                by_pol[r["policy"]][r["seed"]] = r
        if ref not in by_pol:
            continue
        for pol in sorted(by_pol, key=_policy_rank):
            if pol == ref:
                continue
            common = sorted(set(by_pol[pol]) & set(by_pol[ref]), key=int)
            for metric in PAIRED_METRICS:
                diffs = [_float(by_pol[pol][sd].get(metric)) - _float(by_pol[ref][sd].get(metric))
                         for sd in common]
                out.append(Paired(study, param, point, items[0]["value"], _float(items[0]["x"]),
                                  pol, ref, metric, describe(diffs)))
    order = {s: i for i, s in enumerate(dict.fromkeys(r["study"] for r in rows))}
    out.sort(key=lambda p: (order[p.study], p.param, p.x, _policy_rank(p.policy),
                            PAIRED_METRICS.index(p.metric)))
    return out


def sweep_endpoints(rows: Sequence[Mapping[str, str]],
                    metrics: Sequence[str] = ("makespan", "collisions")
                    ) -> list[tuple[str, str, str, str, str, dict[str, Stats]]]:
    """Does each sweep act? Per (study, swept parameter, policy): the paired difference last −
    first point of the sweep over the seeds where both finished, per metric ->
    ``(study, param, policy, first value, last value, {metric: Stats})``. Studies declared
    unpaired (``StudyKind.paired``) are left out."""
    by: dict[tuple[str, str, str], dict[float, dict[str, Mapping[str, str]]]] = defaultdict(
        lambda: defaultdict(dict))
    values: dict[tuple[str, str, float], str] = {}
    for r in rows:
        if not study_kind(r["study"]).paired or r.get("error"):
            continue
        x = _float(r["x"])
        by[(r["study"], r["param"], r["policy"])][x][r["seed"]] = r
        values[(r["study"], r["param"], x)] = r["value"]
    out = []
    for (study, param, pol), points in by.items():
        if len(points) < 2:
            continue
        lo, hi = min(points), max(points)
        common = sorted(set(points[lo]) & set(points[hi]), key=int)
        stats = {m: describe([_float(points[hi][sd].get(m)) - _float(points[lo][sd].get(m))
                              for sd in common]) for m in metrics}
        out.append((study, param, pol, values[(study, param, lo)], values[(study, param, hi)],
                    stats))
    order = {s: i for i, s in enumerate(dict.fromkeys(r["study"] for r in rows))}
    out.sort(key=lambda t: (order[t[0]], t[1], _policy_rank(t[2])))
    return out


def write_paired(pairs: Sequence[Paired], path: Path) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["study", "param", "point", "value", "x", "policy", "reference", "metric",
                    "diff_mean", "diff_std", "diff_ci95", "n", "apart"])
        for p in pairs:
            s = p.stats
            w.writerow([p.study, p.param, p.point, p.value, repr(p.x), p.policy, p.reference,
                        p.metric, repr(s.mean), repr(s.std), repr(s.ci95), s.n, p.apart])


def _paired_cell(p: Paired, digits: int) -> str:
    return _diff_cell(p.stats, digits)


# ---------------------------------------------------------------------------- plots
def _style(policy: str) -> tuple[str, str, str]:
    """(label, colour, line style): a registered name its POLICY_STYLE entry; any other
    string is labelled by itself, drawn in its base name's line style (``-`` for a name
    POLICY_STYLE lacks) and in :func:`policy_color`'s colour."""
    if policy in POLICY_STYLE:
        return POLICY_STYLE[policy]
    return policy, policy_color(policy), POLICY_STYLE.get(policy.split(":", 1)[0],
                                                          ("", "", "-"))[2]


def _hashed(policy: str) -> int:
    """A number from ``policy``'s name that is the same in every process and on every
    machine (Python's ``hash`` of a string is salted per process)."""
    return int.from_bytes(hashlib.sha256(policy.encode("utf-8")).digest()[:8], "big")


def policy_color(policy: str) -> str:
    """The colour of ``policy`` in every figure: POLICY_STYLE's for a registered name, else
    the entry of :data:`EXTRA_COLORS` that a hash of the name picks (never a registered
    policy's colour)."""
    if policy in POLICY_STYLE:
        return POLICY_STYLE[policy][1]
    return EXTRA_COLORS[_hashed(policy) % len(EXTRA_COLORS)]


def policy_colors(policies: Iterable[str]) -> dict[str, str]:
    """Colours for the policies of one figure, each its own: :func:`policy_color`, except
    that an unregistered name whose hashed colour another policy of the figure already has
    takes the next free entry of :data:`EXTRA_COLORS` (names in sorted order, so the result
    depends only on the set of names)."""
    pols = list(dict.fromkeys(policies))
    out = {p: POLICY_STYLE[p][1] for p in pols if p in POLICY_STYLE}
    used = set(out.values())
    for p in sorted(p for p in pols if p not in POLICY_STYLE):
        start = _hashed(p) % len(EXTRA_COLORS)
        for k in range(len(EXTRA_COLORS)):
            color = EXTRA_COLORS[(start + k) % len(EXTRA_COLORS)]
            if color not in used:
                break
        else:  # more unregistered policies than colours: share the hashed one
            color = EXTRA_COLORS[start]
        out[p] = color
        used.add(color)
    return out


def hidden_lines(groups: Sequence[Group], study: str, metric: str
                 ) -> list[tuple[str, str, str]]:
    """The lines of ``study``'s figure that another line covers: per swept parameter,
    (param, hidden policy, covering policy) where both have the same points and equal means
    of ``metric`` at each of them (e.g. OCBC when it sends nothing it differs from no
    communication in nothing). Of policies drawn in the figure's order, the one drawn later
    covers; the hidden one is named once, with the first policy drawn over it. A sweep of
    one point is left out: its error bars stand side by side."""
    out = []
    mine = [g for g in groups if g.study == study]
    for param in dict.fromkeys(g.param for g in mine):
        if len({g.x for g in mine if g.param == param}) < 2:
            continue
        series: dict[str, dict[float, float]] = {}
        for g in mine:
            if g.param == param:
                series.setdefault(g.policy, {})[g.x] = g.stats[metric].mean
        pols = sorted(series, key=_policy_rank)
        for i, low in enumerate(pols):
            a = series[low]
            if not any(math.isfinite(v) for v in a.values()):
                continue
            for high in pols[i + 1:]:
                b = series[high]
                if set(a) == set(b) and all(
                        (math.isnan(a[x]) and math.isnan(b[x]))
                        or math.isclose(a[x], b[x], rel_tol=1e-9, abs_tol=1e-12) for x in a):
                    out.append((param, low, high))
                    break
    return out


def study_figure(groups: Sequence[Group], study: str) -> Any:
    """The paper-style figure of one study (a matplotlib Figure, not saved): a column per
    swept parameter, a line per policy in its own colour (:func:`policy_colors`), the 95% CI
    (t) as a band, or as error bars where the sweep has one point; a note under an axes
    whose lines hide others (:func:`hidden_lines`). A row of axes per metric of the study
    (``StudyKind.metrics``; optimizer ms on a log scale), its caption under the title."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mine = [g for g in groups if g.study == study]
    params = list(dict.fromkeys(g.param for g in mine))
    kind = study_kind(study)
    metrics = list(kind.metrics)
    colors = policy_colors(sorted(dict.fromkeys(g.policy for g in mine), key=_policy_rank))
    fig, axes = plt.subplots(len(metrics), len(params), squeeze=False,
                             figsize=(max(4.0 * len(params), 6.0), 3.2 * len(metrics) + 0.9))
    for row, metric in enumerate(metrics):
        hidden = {(param, low): high for param, low, high in hidden_lines(mine, study, metric)}
        for col, param in enumerate(params):
            pg = [g for g in mine if g.param == param]
            pols = sorted(dict.fromkeys(g.policy for g in pg), key=_policy_rank)
            ax = axes[row][col]
            one_point = len({g.x for g in pg}) == 1
            for k, pol in enumerate(pols):
                pts = sorted((g for g in pg if g.policy == pol), key=lambda g: g.x)
                xs = [g.x for g in pts]
                if one_point:  # side by side, so that no bar covers another
                    xs = [x + (k - (len(pols) - 1) / 2) * 0.1 for x in xs]
                mean = [g.stats[metric].mean for g in pts]
                ci = [g.stats[metric].ci95 if math.isfinite(g.stats[metric].ci95) else 0.0
                      for g in pts]
                label, _, ls = _style(pol)
                if one_point:  # a band over one point is invisible: error bars instead
                    ax.errorbar(xs, mean, yerr=ci, fmt="o", ms=4, capsize=4,
                                color=colors[pol], label=label)
                    continue
                ax.plot(xs, mean, ls, marker="o", ms=3, label=label, color=colors[pol])
                ax.fill_between(xs, [m - c for m, c in zip(mean, ci, strict=True)],
                                [m + c for m, c in zip(mean, ci, strict=True)],
                                color=colors[pol], alpha=0.18, lw=0)
            notes = [f"{_style(low)[0]} = {_style(high)[0]} (hidden under it)"
                     for (p, low), high in hidden.items() if p == param]
            if notes:
                ax.text(0.01, 0.01, "\n".join(notes), transform=ax.transAxes, fontsize=6.5,
                        va="bottom", ha="left", color="0.25")
            means = [g.stats[metric].mean for g in pg if math.isfinite(g.stats[metric].mean)]
            if metric == "optimizer_ms" and any(m > 0 for m in means):
                ax.set_yscale("log")
                pos = [m for m in means if m > 0]
                ax.set_ylim(min(pos) / 3.0, max(pos) * 3.0)
            elif means:  # few seeds give huge t intervals: keep the lines readable
                lo, hi = min(means), max(means)
                pad = max(hi - lo, 0.1 * abs(hi), 1e-9)
                ax.set_ylim(max(lo - pad, 0.0) if lo >= 0 else lo - pad, hi + pad)
            if one_point:  # no sweep axis to read: the point's value, the bars around it
                ax.set_xticks([pg[0].x], [pg[0].value])
                ax.set_xlim(pg[0].x - 0.1 * len(pols), pg[0].x + 0.1 * len(pols))
            ax.set_xlabel(PARAM_LABEL.get(param, param))
            ax.set_ylabel(METRIC_LABEL.get(metric, metric))
            ax.grid(alpha=0.3)
    by_label: dict[str, Any] = {}
    for ax in axes.flat:  # every policy of the figure, once, in the order drawn
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            by_label.setdefault(label, handle)
    fig.legend(list(by_label.values()), list(by_label), loc="lower center",
               ncol=min(len(by_label), 6) or 1, fontsize=8, frameon=False)
    fig.suptitle(f"{study}: mean and {CI_LABEL} band (clipped to the axes)\n{kind.caption}",
                 fontsize=9)
    fig.tight_layout(rect=(0, 0.09, 1, 0.92))
    return fig


def plot_study(groups: Sequence[Group], study: str, path: Path) -> Path:
    """:func:`study_figure`, saved to ``path``."""
    fig = study_figure(groups, study)
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------- report.md
def format_ci(mean: float, half: float, digits: int = 1) -> str:
    """``mean ± half`` with ``digits`` decimals, as every table of the benchmark writes a mean
    and the half-width of its 95% interval: ``–`` without a mean (no finite value), the mean
    alone without an interval (one value)."""
    if not math.isfinite(mean):
        return "–"
    if not math.isfinite(half):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {half:.{digits}f}"


def _ms(s: Stats) -> str:
    if s.n == 0:
        return "–"
    digits = 3 if abs(s.mean) < 1 else 2
    return format_ci(s.mean, s.ci95, digits)


#: The cell of a study point where every episode of a policy failed (no metrics to show).
FAILED_CELL = "failed (see episodes.csv)"


def _table(header: Sequence[str], lines: Iterable[Sequence[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(line) + " |" for line in lines]
    return out


def _held_values(rows: Sequence[Mapping[str, str]], study: str) -> list[list[str]]:
    """Per sweep of ``study``: the value each swept key had in the *other* sweeps (what the
    protocol held it at) against half of its largest tested value."""
    from iknap_env.config import FLAT_KEYS

    mine = [r for r in rows if r["study"] == study and not r.get("error")]
    params = list(dict.fromkeys(r["param"] for r in mine))
    out = []
    for param in params:
        tested = [r for r in mine if r["param"] == param]
        others = [r for r in mine if r["param"] != param]
        names = param.split("+") if param == "n+m" else [param]
        keys = ["robots.n_robots", "humans.n_humans"] if param == "n+m" else [
            ".".join(FLAT_KEYS[n]) if n in FLAT_KEYS else n for n in names]
        if any(math.isnan(_float(part)) for r in tested  # categorical (scenario)
               for part in r["value"].split("+")):
            held_cat = Counter(r.get("config." + keys[0], "") for r in others).most_common(1)
            out.append([param, held_cat[0][0] if held_cat else "–", "–",
                        "n/a (categorical sweep)"])
            continue
        values = sorted({r["value"] for r in tested}, key=lambda v: sum(map(_float,
                                                                           v.split("+"))))
        maxima = [max(_float(v.split("+")[i]) for v in values) for i in range(len(keys))]
        half = "+".join(f"{m / 2:g}" for m in maxima)
        if not others:
            out.append([param, "–", half, "n/a (only sweep of the study)"])
            continue
        held = []
        for key in keys:
            col = "config." + key
            common = Counter(r.get(col, "") for r in others).most_common(1)
            held.append(common[0][0] if common else "")
        held_txt = "+".join(f"{_float(h):g}" for h in held)
        agree = all(math.isclose(_float(h), m / 2) for h, m in zip(held, maxima, strict=True))
        out.append([param, held_txt, half, "yes" if agree else "**no**"])
    return out


def _all_failed(g: Group | None) -> bool:
    """Every episode of the group failed (it has no metrics)."""
    return g is not None and g.episodes > 0 and g.errors == g.episodes


def write_report(out: Path) -> list[Path]:
    """summary.csv, one PNG per study and report.md from ``out/episodes.csv``; returns the
    paths written."""
    rows = read_episodes(out / "episodes.csv")
    if not rows:
        raise ValueError(f"{str(out / 'episodes.csv')!r} has no episodes")
    check_unique(rows, repr(str(out / "episodes.csv")))
    groups = summarize(rows)
    written = [out / "summary.csv", out / "paired.csv"]
    write_summary(groups, written[0])
    pairs = paired_differences(rows)
    write_paired(pairs, written[1])
    studies = list(dict.fromkeys(g.study for g in groups))
    for study in studies:
        written.append(plot_study(groups, study, out / f"{study}.png"))
    info: dict[str, Any] = {}
    if (out / "run.json").exists():
        info = json.loads((out / "run.json").read_text())
    n_err = sum(bool(r.get("error")) for r in rows)
    n_to = sum(r.get("timeout") == "True" for r in rows)
    md = [f"# iknap-env benchmark: {', '.join(studies)}", ""]
    md += [f"- preset: `{info.get('preset', '?')}` — {info.get('preset_description', '')}",
           f"- episodes: {len(rows)} ({n_err} failed, {n_to} timed out); evaluation seeds "
           f"{sorted({int(r['seed']) for r in rows})[0]} … "
           f"{sorted({int(r['seed']) for r in rows})[-1]}, the same scenarios for every policy",
           f"- version {', '.join(sorted({r.get('version', '?') for r in rows}))}, commit "
           f"`{', '.join(sorted({r.get('git_commit', '?') for r in rows}))}`"
           + (f", overrides `{info['set']}`" if info.get("set") else "")
           + (f", wall time {info['wall_s']:.0f} s on {info.get('workers')} "
              f"{info.get('backend')} workers" if "wall_s" in info else ""), ""]
    md += [f"Cells: mean ± the half-width of its {CI_LABEL}, Student's t, over the episodes "
           "with a finite "
           "value. **Makespan is NaN for a timed-out episode**: its mean is over finished "
           "episodes only and the timeouts are counted beside it (`n/N, k to`: n finished of "
           "N, k timeouts). "
           + ("`unlimited` is the ceiling: every fresh observation to everyone with bandwidth "
              "= inf (also in the bandwidth sweep). "
              if any(r["policy"].split(":", 1)[0] == "unlimited" for r in rows) else "")
           + f"A point where every episode of a policy failed reads `{FAILED_CELL}`. "
           "**Paired** tables: mean "
           f"difference policy − iKnap over the same seeds, ± its {CI_LABEL}; **bold** where "
           f"the interval excludes 0 and at least {MIN_PAIRED_N} seeds pair up (negative = "
           "lower than iKnap's: faster, fewer collisions); with this many cells, about one "
           f"in twenty is bold by chance alone. A difference over fewer than {MIN_PAIRED_N} "
           "seeds is never bold and shows its count, `(n = 2)`: so few seeds give no usable "
           "interval (two equal differences give a zero-width one).",
           ""]
    ends = sweep_endpoints(rows)
    if ends:
        md += ["## Does each sweep act?", "",
               f"Paired by seed, last − first point of each sweep (mean ± {CI_LABEL}; "
               f"**bold** where the interval excludes 0 over at least {MIN_PAIRED_N} seeds): "
               "a sweep acts on a policy when its end points are apart.", ""]
        lines = []
        for _study, param, pol, lo, hi, st in ends:
            n = st["makespan"].n
            cells = [_diff_cell(st[met], digits) if st[met].n >= MIN_PAIRED_N else
                     _diff_cell(st[met], digits).rsplit(" (n = ", 1)[0]
                     for met, digits in (("makespan", 1), ("collisions", 2))]
            seeds = str(n) if n >= MIN_PAIRED_N else f"{n} (< {MIN_PAIRED_N}: not judged)"
            lines.append([param, f"{lo} → {hi}", _style(pol)[0], *cells, seeds])
        md += _table(["sweep", "first → last", "policy", "Δ makespan (s)", "Δ collisions",
                      "seeds"], lines) + [""]
    for study in studies:
        sg = [g for g in groups if g.study == study]
        kind = study_kind(study)
        md += [f"## {study}", "", f"![{study}]({study}.png)", ""]
        for metric in kind.metrics:
            for param, low, high in hidden_lines(sg, study, metric):
                md += [f"In the figure, {_style(low)[0]}'s {METRIC_LABEL.get(metric, metric)} "
                       f"line vs {param} lies under {_style(high)[0]}'s: the same mean at "
                       "every point.", ""]
        if kind.held_table:
            md += ["Protocol: one parameter swept, the others at the config defaults. The "
                   "paper holds them at half of the largest tested value; does the held value "
                   "equal that?", ""]
            md += _table(["swept", "held in the other sweeps", "half of max tested",
                          "paper rule"], _held_values(rows, study))
            md += [""]
        if kind.note:
            md += [kind.note, ""]
        metric = kind.metrics[0]
        for param in dict.fromkeys(g.param for g in sg):
            pg = [g for g in sg if g.param == param]
            pols = sorted(dict.fromkeys(g.policy for g in pg), key=_policy_rank)
            points = sorted(dict.fromkeys((g.x, g.value) for g in pg))
            cellmap = {(g.value, g.policy): g for g in pg}
            md += [f"### {param}: {METRIC_LABEL.get(metric, metric)}, mean ± {CI_LABEL} "
                   "(finished/episodes)", ""]
            lines = []
            for _, value in points:
                line = [value]
                for pol in pols:
                    g = cellmap.get((value, pol))
                    if g is None:
                        line.append("not run")
                        continue
                    if g.errors == g.episodes:
                        line.append(f"{FAILED_CELL} ({g.errors} err)")
                        continue
                    s = g.stats[metric]
                    txt = _ms(s) if metric == "optimizer_ms" else format_ci(s.mean, s.ci95)
                    notes = [f"{s.n}/{g.episodes}"]
                    if g.timeouts:
                        notes.append(f"{g.timeouts} to")
                    if g.errors:
                        notes.append(f"{g.errors} err")
                    line.append(f"{txt} ({', '.join(notes)})")
                lines.append(line)
            md += _table([param] + [_style(p)[0] for p in pols], lines) + [""]
            pp = [p for p in pairs if p.study == study and p.param == param]
            if kind.paired and pp:
                ref = pp[0].reference
                others = sorted(dict.fromkeys(p.policy for p in pp), key=_policy_rank)
                pmap = {(p.value, p.policy, p.metric): p for p in pp}
                md += [f"Paired by seed, policy − {_style(ref)[0]}, mean ± {CI_LABEL}: "
                       "makespan (s) / travel (s) / collisions / hard stops", ""]
                lines = []
                for _, value in points:
                    line = [value]
                    for pol in others:
                        paired: list[Any] = [pmap.get((value, pol, met)) for met in
                                 ("makespan", "mean_travel_time", "collisions", "hard_stops")]
                        if all(c is None for c in paired):
                            failed_ref = _all_failed(cellmap.get((value, ref)))
                            line.append(f"{_style(ref)[0]} {FAILED_CELL}" if failed_ref else
                                        FAILED_CELL if _all_failed(cellmap.get((value, pol)))
                                        else "not run")
                            continue
                        line.append(" / ".join(
                            "" if c is None else _paired_cell(c, 2 if i >= 2 else 1)
                            for i, c in enumerate(paired)))
                    lines.append(line)
                md += _table([param] + [_style(p)[0] for p in others], lines) + [""]
            md += [f"<details><summary>{param}: all metrics</summary>", ""]
            md += _table(
                [param, "policy", "N", "timeouts", "errors", "makespan (s)", "travel (s)",
                 "collisions", "slowdown (s)", "bandwidth used", "dropped", "select (ms)"],
                ([g.value, _style(g.policy)[0], str(g.episodes), str(g.timeouts),
                  str(g.errors)] + ([FAILED_CELL] + ["–"] * 6 if _all_failed(g) else [
                      *(format_ci(g.stats[k].mean, g.stats[k].ci95, d) for k, d in (
                          ("makespan", 1), ("mean_travel_time", 1), ("collisions", 2),
                          ("slowdown_time", 1), ("bandwidth_used", 0), ("messages_dropped", 0))),
                      _ms(g.stats["optimizer_ms"])]) for g in pg))
            md += ["", "</details>", ""]
    failed = [r for r in rows if r.get("error")]
    if failed:
        md += ["## Failed episodes", ""]
        md += _table(["study", "point", "policy", "seed", "error"],
                     ([r["study"], r["point"], r["policy"], r["seed"],
                       r["error"].replace("|", "\\|")] for r in failed[:200]))
        if len(failed) > 200:
            md += ["", f"… and {len(failed) - 200} more (see episodes.csv)"]
        md += [""]
    report = out / "report.md"
    report.write_text("\n".join(md))
    written.append(report)
    return written


def main(argv: Sequence[str] | None = None) -> int:
    import argparse

    from iknap_bench.cli import add_version, prog

    parser = argparse.ArgumentParser(
        prog=prog("iknap_bench.report"),
        description="Rebuild summary.csv, the study plots and report.md from DIR/episodes.csv")
    add_version(parser)
    parser.add_argument("dir", type=Path, help="a benchmark output folder")
    args = parser.parse_args(argv)
    if not (args.dir / "episodes.csv").is_file():
        parser.error(f"{str(args.dir / 'episodes.csv')!r} does not exist")
    try:
        written = write_report(args.dir)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    for path in written:
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
