"""The paper's studies as sweeps, read from a preset file, and the tasks (episodes) they expand to.

Protocol (paper Sec. V-F..V-H): one parameter is swept at a time; every other parameter stays
where it is. The paper holds the others "at half of their maximum tested value"; here they
stay at the ``EnvConfig`` defaults (plus the preset's and the study's ``base`` overrides and
``--set``). The sweep ranges of ``presets/paper.json`` are chosen so that the default is half
of the largest tested value where the paper's rule allows it; ``report.md`` checks it per
sweep against the defaults of the installed version and says where they differ (e.g. the
default ``latency_s`` is 0, the ideal channel, not half of the largest tested latency).

Each study is a :class:`StudyKind` registered by name (:func:`register_study`): its help line,
its metrics (the first is its main one) and how the report treats it are declared there, and
nothing else names a study. A new study is one ``register_study`` call in any module imported
before its preset is loaded. The built-in studies:

* ``capability`` (Sec. V-F, Fig. 3): makespan vs ``n + m`` (robots and humans swept together),
  ``noise_alpha``, ``latency_s`` and ``n_walls``; all policies;
* ``robustness`` (Sec. V-H, Fig. 5): makespan vs ``comm_hz``, ``bandwidth`` and ``horizon_s``;
* ``runtime`` (Sec. V-G, Fig. 4): the selectors' ``select()`` time (``optimizer_ms``) vs
  ``n + m`` for iKnap and OCBC, on short episodes (the study's ``base`` sets ``max_time_s``);
* ``ablation``: iKnap's terms and variants under latency and budget;
* ``default``: every policy of the preset's studies at one point, the held config (no sweep);
  every preset has it without defining it (:func:`default_study`).

A preset (``presets/<name>.json``) holds ``seeds`` (evaluation seeds per point), an optional
``scenario`` (a name of ``iknap_env.scenarios.available()``, e.g. ``"v0"`` for the first
release's world: every other value is changed from that scenario's config), ``base`` (config
overrides for every
study), ``policy_overrides`` (config overrides per policy name: the
``unlimited`` ceiling runs with ``bandwidth = inf``, as its selector assumes) and per study its
``policies``, an optional ``base`` and its ``sweeps``: ``{"name", "key", "values"}`` for one
config key (flat or dotted, as ``EnvConfig.replace`` takes them) or ``{"name", "keys",
"values"}`` with one list of values per point for keys swept together. Instead of
``values``, ``factors`` gives multiples of the held value (default + ``base`` + ``--set``;
integers are rounded): ``"factors": [0.25, 0.5, 1, 1.5, 2]`` tests up to twice the held value,
so the held value is half of the largest tested one -- the paper's rule, whatever the
defaults of the installed version are.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

from iknap_bench.episode import EVAL_SEED_BASE, make_config, make_selector, parse_policy
from iknap_env.config import FLAT_KEYS

__all__ = [
    "STUDIES",
    "STUDY_HELP",
    "DEFAULT_STUDY",
    "StudyKind",
    "register_study",
    "study_kind",
    "unregister",
    "PRESET_DIR",
    "Sweep",
    "Study",
    "Preset",
    "Task",
    "available_presets",
    "load_preset",
    "plan_tasks",
    "default_study",
    "preset_studies",
    "parse_seed_range",
]

PRESET_DIR = Path(__file__).resolve().parent / "presets"

@dataclass(frozen=True)
class StudyKind:
    """What a study is, registered by name (:func:`register_study`): its help line and how
    the report treats it. A preset's ``studies`` name registered kinds and give each its
    policies and sweeps (:class:`Study`).

    Attributes
    ----------
    name: the study's name in presets, ``--study`` and the ``study`` column.
    help: one line for the CLI help.
    metrics: the metrics plotted (one row of axes each) and noted when lines hide others; the
        first is the main metric of the report's per-sweep tables. Any registered metric.
    paired: the report compares policies paired by seed and sweep end points against each
        other (False where the episodes are cut short on purpose and their outcomes mean
        nothing).
    held_table: the report checks the paper's protocol (each swept key held at half of its
        largest tested value in the other sweeps).
    note: a paragraph under the study's heading in the report ("" : none).
    caption: the second line of the figure's title.
    """

    name: str
    help: str
    metrics: tuple[str, ...] = ("makespan", "mean_travel_time")
    paired: bool = True
    held_table: bool = True
    note: str = ""
    caption: str = "timed-out episodes are not in the makespan mean (see report.md)"


_KINDS: dict[str, StudyKind] = {}


def register_study(kind: StudyKind, *, replace: bool = False) -> StudyKind:
    """Register ``kind``: presets may define it, ``--study`` takes it, the report follows
    it. ValueError naming the problem: a name already registered (unless ``replace``), no
    metric or one that ``iknap_env.metrics`` does not know."""
    from iknap_env import metrics

    if not isinstance(kind, StudyKind):
        raise ValueError(f"register_study takes a StudyKind, got {type(kind).__name__}")
    if not kind.name or not kind.name.isidentifier():
        raise ValueError(f"study name {kind.name!r} is not allowed; allowed: a Python "
                         "identifier (it names files: <study>.png)")
    if kind.name in _KINDS and not replace:
        raise ValueError(f"study {kind.name!r} is already registered; allowed: a new name "
                         f"(registered: {list(_KINDS)}) or replace=True")
    if not kind.metrics:
        raise ValueError(f"study {kind.name!r}: metrics must name at least one metric")
    for m in kind.metrics:
        metrics.metric(m)  # KeyError naming the known metrics
    _KINDS[kind.name] = kind
    return kind


def unregister(name: str) -> None:
    """Remove the study ``name`` if registered (a test that registers one cleans up)."""
    _KINDS.pop(name, None)


def study_kind(name: str) -> StudyKind:
    """The registered study ``name``; a name not registered in this process (a folder
    written by a run that registered its own study) reads as a plain sweep study."""
    return _KINDS.get(name) or StudyKind(name, help="")


class _Live(Sequence[str]):
    """The registered study names, read on every access (registrations after import
    included)."""

    def __getitem__(self, i: Any) -> Any:
        return tuple(_KINDS)[i]

    def __len__(self) -> int:
        return len(_KINDS)

    def __repr__(self) -> str:
        return repr(tuple(_KINDS))


class _LiveHelp(Mapping[str, str]):
    """Study name -> its help line, read on every access."""

    def __getitem__(self, name: str) -> str:
        return _KINDS[name].help

    def __iter__(self) -> Iterator[str]:
        return iter(tuple(_KINDS))

    def __len__(self) -> int:
        return len(_KINDS)


#: The registered studies' names, in registration order (the built-in ones first).
STUDIES: Sequence[str] = _Live()
#: Study name -> one-line description (the CLI help uses these).
STUDY_HELP: Mapping[str, str] = _LiveHelp()
#: The study every preset has without defining it: one point, no sweep (:func:`default_study`).
DEFAULT_STUDY = "default"
for _kind in (
    StudyKind("capability", "makespan vs n+m, sensor noise alpha, latency and wall count "
                            "(paper Sec. V-F, Fig. 3)"),
    StudyKind("robustness", "makespan vs communication frequency, bandwidth limit and "
                            "prediction horizon (paper Sec. V-H, Fig. 5)"),
    StudyKind("runtime", "optimizer (select) time vs n+m for iKnap and OCBC on short episodes "
                         "(paper Sec. V-G, Fig. 4)",
              metrics=("optimizer_ms",), paired=False, held_table=False,
              note="Median `select()` wall time per episode (utilities included), averaged "
                   "over the seeds. The episodes are cut short on purpose (the study's "
                   "`max_time_s`), so their timeouts are expected here.",
              caption="median select() time per episode, short episodes cut on purpose"),
    StudyKind("ablation", "iKnap's terms and variants (kappa / tau only, unseen only, multiple "
                          "choice, latency-aware, greedy) beside aoi, random pairwise and none, "
                          "under latency and budget (beyond the paper)"),
    StudyKind(DEFAULT_STUDY, "the default point only: every policy of the preset's studies at "
                             "the held config (defaults + the preset's base + --set), no sweep; "
                             "the quickest comparison",
              held_table=False,
              note="One point, no sweep: every policy at the held config (the defaults, the "
                   "preset's base and `--set`)."),
):
    register_study(_kind)
#: The name of its one point (``point``, ``param`` and ``value`` of its rows).
DEFAULT_POINT = "default"


@dataclass(frozen=True)
class Sweep:
    """One swept parameter: ``keys`` take ``values[i]`` together at point i."""

    name: str
    keys: tuple[str, ...]
    values: tuple[tuple[Any, ...], ...]

    def overrides(self, i: int) -> dict[str, Any]:
        return dict(zip(self.keys, self.values[i], strict=True))

    def value_label(self, i: int) -> str:
        if not self.keys:  # the default study's one point: nothing is changed
            return DEFAULT_POINT
        return "+".join(str(v) for v in self.values[i])

    def x(self, i: int) -> float:
        """The plotted abscissa: the value, or the sum of the values (``n + m``); a categorical
        sweep (a string value, e.g. ``scenario``) is plotted at its position in the sweep."""
        if any(isinstance(v, str) for v in self.values[i]):
            return float(i)
        return float(sum(float(v) for v in self.values[i]))

    def point(self, i: int) -> str:
        if not self.keys:
            return DEFAULT_POINT
        return f"{self.name}={self.value_label(i)}"


@dataclass(frozen=True)
class Study:
    name: str
    policies: tuple[str, ...]
    sweeps: tuple[Sweep, ...]
    base: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Preset:
    name: str
    description: str
    seeds: int
    base: Mapping[str, Any]
    policy_overrides: Mapping[str, Mapping[str, Any]]
    studies: Mapping[str, Study]


@dataclass(frozen=True)
class Task:
    """One episode to run: where it belongs in the study, its policy, seed and config."""

    study: str
    point: str
    param: str
    value: str
    x: float
    policy: str
    seed: int
    config: Mapping[str, Any]

    @property
    def key(self) -> tuple[str, str, str, int]:
        return (self.study, self.point, self.policy, self.seed)


def available_presets() -> list[str]:
    """The study presets of ``presets/`` (panel files, which hold ``points``, are run by
    ``iknap_bench.panel`` instead)."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.json")
                  if "points" not in json.loads(p.read_text(encoding="utf-8")))


def _need(cond: bool, where: str, msg: str) -> None:
    if not cond:
        raise ValueError(f"preset {where}: {msg}")


def _sweep(data: Mapping[str, Any], where: str, held: Callable[[str], Any]) -> Sweep:
    _need(isinstance(data, Mapping), where, f"a sweep must be an object, got {data!r}")
    unknown = set(data) - {"name", "key", "keys", "values", "factors"}
    _need(not unknown, where, f"unknown sweep fields {sorted(unknown)}; allowed: name, key, "
          "keys, values, factors")
    _need(("key" in data) != ("keys" in data), where, "give exactly one of 'key' or 'keys'")
    _need(("values" in data) != ("factors" in data), where,
          "give exactly one of 'values' or 'factors'")
    keys = (data["key"],) if "key" in data else tuple(data["keys"])
    name = str(data.get("name") or "+".join(keys))
    if "factors" in data:
        factors = data["factors"]
        _need(isinstance(factors, list) and len(factors) > 0
              and all(isinstance(f, int | float) for f in factors), where,
              "'factors' must be a non-empty list of numbers")
        vals = tuple(tuple(_scaled(held(k), f, where) for k in keys) for f in factors)
        return Sweep(name=name, keys=keys, values=vals)
    values = data["values"]
    _need(isinstance(values, list) and len(values) > 0, where, "'values' must be a non-empty "
          "list")
    if "key" in data:
        vals = tuple((v,) for v in values)
    else:
        _need(all(isinstance(v, list) and len(v) == len(keys) for v in values), where,
              f"with keys {list(keys)} every value must be a list of {len(keys)} entries")
        vals = tuple(tuple(v) for v in values)
    return Sweep(name=name, keys=keys, values=vals)


def _scaled(held: Any, factor: float, where: str) -> Any:
    _need(isinstance(held, int | float) and not isinstance(held, bool) and held != 0, where,
          f"'factors' need a non-zero numeric held value, got {held!r}; use 'values'")
    value = held * factor
    return round(value) if isinstance(held, int) else float(f"{value:.12g}")  # 0.1*3 -> 0.3


def _held_value(base: Mapping[str, Any], key: str) -> Any:
    """The value ``key`` (flat or dotted) has in the config built from ``base``."""
    flat = make_config(base).flat_dict()
    dotted = ".".join(FLAT_KEYS[key]) if key in FLAT_KEYS else key
    if dotted not in flat:
        raise ValueError(f"unknown config key {key!r} in a sweep; allowed: {sorted(FLAT_KEYS)}"
                         " or a dotted section.field")
    return flat[dotted]


def _preset_from(name: str, data: Mapping[str, Any],
                 overrides: Mapping[str, Any]) -> Preset:
    unknown = set(data) - {"description", "seeds", "scenario", "base", "policy_overrides",
                           "studies"}
    _need(not unknown, name, f"unknown fields {sorted(unknown)}")
    if "scenario" in data:  # the preset's scenario (iknap_env.scenarios) goes into its base
        _need("scenario" not in dict(data.get("base", {})), name,
              "'scenario' given both at the top and in 'base'")
        data = {**data, "base": {"scenario": data["scenario"], **dict(data.get("base", {}))}}
    try:  # a bad base (an unknown scenario, key or value) fails at load, not in a worker
        make_config(dict(data.get("base", {})))
    except ValueError as e:
        _need(False, name, f"base: {e}")
    seeds = data.get("seeds")
    _need(isinstance(seeds, int) and seeds >= 1, name, f"'seeds' must be an int >= 1, got "
          f"{seeds!r}")
    studies: dict[str, Study] = {}
    for sname, sdata in dict(data.get("studies", {})).items():
        where = f"{name}/{sname}"
        _need(sname != DEFAULT_STUDY, where, "the default study is not defined in a preset: "
              "it is every policy of the other studies at the held config; remove it")
        _need(sname in STUDIES, where, "unknown study; allowed: "
              f"{[s for s in STUDIES if s != DEFAULT_STUDY]}")
        unknown = set(sdata) - {"policies", "sweeps", "base"}
        _need(not unknown, where, f"unknown fields {sorted(unknown)}")
        pols = tuple(sdata.get("policies", ()))
        _need(len(pols) > 0, where, "'policies' must be a non-empty list")
        sbase = {**dict(data.get("base", {})), **dict(sdata.get("base", {})), **overrides}
        sweeps = tuple(_sweep(s, f"{where}/sweep {i}", partial(_held_value, sbase)) for i, s in
                       enumerate(sdata.get("sweeps", ())))
        _need(len(sweeps) > 0, where, "'sweeps' must be a non-empty list")
        studies[sname] = Study(sname, pols, sweeps, dict(sdata.get("base", {})))
    assert isinstance(seeds, int)  # checked above
    return Preset(name=name, description=str(data.get("description", "")), seeds=seeds,
                  base=dict(data.get("base", {})),
                  policy_overrides={k: dict(v) for k, v in
                                    dict(data.get("policy_overrides", {})).items()},
                  studies=studies)


def load_preset(name_or_path: str, overrides: Mapping[str, Any] | None = None) -> Preset:
    """A preset by name (``quick``, ``paper``) or by path to a JSON file. ``overrides``
    (``--set``) take part in the held values that ``factors`` sweeps scale."""
    path = Path(name_or_path)
    if path.suffix != ".json":
        if name_or_path not in available_presets():
            raise ValueError(f"unknown preset {name_or_path!r}; allowed: {available_presets()} "
                             "or a path to a .json preset file")
        path = PRESET_DIR / f"{name_or_path}.json"
    if not path.is_file():
        raise ValueError(f"preset file {str(path)!r} does not exist")
    with path.open() as f:
        try:
            data = json.load(f)
        except json.JSONDecodeError as exc:
            raise ValueError(f"preset file {str(path)!r} is not valid JSON: {exc}") from exc
    from iknap_bench.preset_schema import validate  # benchmarks/preset.schema.json

    validate(data, path.stem)
    return _preset_from(path.stem, data, dict(overrides or {}))


def default_study(preset: Preset) -> Study:
    """The ``default`` study of ``preset``: every policy its studies name (in their order,
    the runtime study's included), at one point -- the held config, the preset's ``base``
    (no study's ``base``) and ``--set`` -- with no sweep."""
    pols = tuple(dict.fromkeys(p for study in preset.studies.values() for p in study.policies))
    return Study(DEFAULT_STUDY, pols, (Sweep(name=DEFAULT_POINT, keys=(), values=((),)),))


def preset_studies(preset: Preset, study: str) -> list[str]:
    """The studies ``--study`` names: ``all`` -> every study the preset defines (in
    ``STUDIES`` order; not ``default``), else ``[study]``."""
    if study == "all":
        return [s for s in STUDIES if s in preset.studies]
    return [study]


def parse_seed_range(text: str) -> tuple[int, int]:
    """``"A:B"`` -> (A, B): evaluation seed offsets A ... B-1 (0 <= A < B)."""
    a, sep, b = str(text).partition(":")
    try:
        lo, hi = int(a), int(b)
    except ValueError:
        lo = hi = -1
    if not sep or lo < 0 or lo >= hi:
        raise ValueError(f"seed range {text!r} is invalid; allowed: A:B with integers "
                         "0 <= A < B (offsets into the evaluation seeds "
                         f"{EVAL_SEED_BASE} + A ... {EVAL_SEED_BASE} + B - 1)")
    return lo, hi


def plan_tasks(preset: Preset, studies: Sequence[str], *,
               policies: Sequence[str] | None = None,
               seeds: tuple[int, int] | None = None,
               overrides: Mapping[str, Any] | None = None) -> list[Task]:
    """Every episode of ``studies``: points x policies x seeds, configs validated.

    ``policies`` replaces each study's list (validated by name); ``seeds`` = (A, B) offsets
    into the evaluation seeds (default: 0 ... preset.seeds - 1); ``overrides`` (``--set``) are
    applied on top of the preset's and the study's ``base`` for every episode -- a key that
    is also swept is overridden by the sweep, and ``policy_overrides`` come last (the
    ``unlimited`` ceiling keeps ``bandwidth = inf`` even in the bandwidth sweep). Raises
    ValueError for unknown studies, policies or config keys/values.
    """
    for s in studies:
        if s not in STUDIES:
            raise ValueError(f"unknown study {s!r}; allowed: {list(STUDIES)} or 'all'")
        if s not in preset.studies and s != DEFAULT_STUDY:
            raise ValueError(f"preset {preset.name!r} defines no study {s!r}; it has "
                             f"{sorted(preset.studies)}")
    for p in policies or ():
        parse_policy(p)
    checked: set[str] = set()
    lo, hi = seeds if seeds is not None else (0, preset.seeds)
    overrides = dict(overrides or {})
    make_config(overrides)  # a bad --set key fails here, naming the key
    tasks: list[Task] = []
    for sname in studies:
        study = default_study(preset) if sname == DEFAULT_STUDY else preset.studies[sname]
        pols = tuple(policies) if policies else study.policies
        for p in sorted(set(pols) - checked):
            make_selector(p)  # builds it once: bad arguments or checkpoints fail here
            checked.add(p)
        for sweep in study.sweeps:
            for i in range(len(sweep.values)):
                for pol in pols:
                    name = parse_policy(pol)[0]
                    cfg = {**preset.base, **study.base, **overrides, **sweep.overrides(i),
                           **preset.policy_overrides.get(name, {})}
                    make_config(cfg)  # validate once per point and policy
                    for off in range(lo, hi):
                        tasks.append(Task(study=sname, point=sweep.point(i), param=sweep.name,
                                          value=sweep.value_label(i), x=sweep.x(i),
                                          policy=pol, seed=EVAL_SEED_BASE + off, config=cfg))
    return tasks
