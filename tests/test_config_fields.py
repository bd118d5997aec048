"""Every config field against bad values: each refused at construction with a ValueError naming
the field, the value and what is allowed, fast.

The fields are enumerated from the dataclasses (every section of EnvConfig and its top-level
fields), so a new field is covered without editing this file; the bad values are chosen by the
field's annotated type.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import iknap_env
from iknap_env.config import RENAMED_KEYS, EnvConfig, parse_overrides

DEFAULT = EnvConfig()


def _fields() -> list[tuple[str, str, Any]]:
    """(key for ``replace``, annotated type, default) of every field."""
    out = []
    for f in dataclasses.fields(EnvConfig):
        value = getattr(DEFAULT, f.name)
        if dataclasses.is_dataclass(value):
            out += [(f"{f.name}.{g.name}", str(g.type), getattr(value, g.name))
                    for g in dataclasses.fields(value)]
        else:
            out.append((f.name, str(f.type), value))
    return out


FIELDS = _fields()

#: bad values by annotated type: wrong type, bool for a number, NaN, +-inf, out of range,
#: absurd sizes (no field accepts any of these)
BAD: dict[str, list[Any]] = {
    "float": ["x", "1.0", None, [1.0], True, False, math.nan, -math.inf, 1e12, -1e12, 10**400,
              1 + 2j],
    "int": ["x", "3", None, [1], True, False, 1.5, 2.0, math.nan, math.inf, -1, 10**9, 10**400],
    "bool": ["false", "true", "", 0, 1, 0.0, None, [1], math.nan, np.float64(1.0)],
    "str": [1, None, True, ["none"], "no_such_value", ""],
    "str | None": [1, True, [1], {"a": 1}, "x" * 2_000_000],
}
#: fields that allow +inf (documented "inf allowed"); every other float field refuses it too
INF_ALLOWED = {"sensors.max_range", "comm.bandwidth"}


def _cases() -> list[tuple[str, Any]]:
    cases = []
    for key, kind, _default in FIELDS:
        assert kind in BAD, f"field {key} has a type ({kind}) this test has no bad values for"
        values = list(BAD[kind])
        if kind == "float" and key not in INF_ALLOWED:
            values.append(math.inf)
        cases += [(key, v) for v in values]
    return cases


def _shown(value: Any) -> list[str]:
    """What the message must contain for ``value``: its repr, or for an absurd one its start
    or its length."""
    r = repr(value)
    if len(r) <= 120:
        return [r]
    return [r[:40], str(len(value)) if isinstance(value, str) else r[:40]]


def _ident(case: tuple[str, Any]) -> str:
    key, value = case
    r = repr(value)
    return f"{key}={r[:20]}{'...' if len(r) > 20 else ''}"


CASES = _cases()


@pytest.mark.parametrize("key, value", CASES, ids=[_ident(c) for c in CASES])
def test_bad_value_refused_at_construction(key: str, value: Any) -> None:
    field_name = key.rsplit(".", 1)[-1]
    t0 = time.perf_counter()
    with pytest.raises(ValueError) as info:
        EnvConfig().replace(**{key: value})
    elapsed = time.perf_counter() - t0
    msg = str(info.value)
    assert field_name in msg, (key, msg)
    assert any(s in msg for s in _shown(value)), (value, msg)
    assert "allowed" in msg, msg
    assert elapsed < 1.0, (key, elapsed)
    # and through the env's constructor (flat or dotted keys, as users pass them)
    with pytest.raises(ValueError):
        iknap_env.parallel_env(**{key: value})


def test_every_field_is_covered() -> None:
    keys = {k for k, _ in CASES}
    assert keys == {k for k, _, _ in FIELDS}
    assert len(keys) > 100


def test_defaults_are_valid() -> None:
    assert EnvConfig().validate() == DEFAULT


@pytest.mark.parametrize("key", [k for k, kind, d in FIELDS if kind == "float"
                                 and math.isfinite(d) and float(d).is_integer()])
def test_int_for_a_float_field_becomes_a_float(key: str) -> None:
    """An int would compile a numba specialisation of its own (10-40 s in every process)."""
    default = dict((k, d) for k, _, d in FIELDS)[key]
    cfg = EnvConfig().replace(**{key: int(default)})
    sec, _, name = key.rpartition(".")
    value = getattr(getattr(cfg, sec) if sec else cfg, name)
    assert type(value) is float and value == default
    assert cfg == DEFAULT


def test_numpy_numbers_become_python_numbers() -> None:
    cfg = EnvConfig().replace(**{"nav.corner_speed": np.float32(0.5), "n_robots": np.int64(3),
                                 "bandwidth": np.int32(10)})
    assert type(cfg.nav.corner_speed) is float and type(cfg.comm.bandwidth) is float
    assert type(cfg.robots.n_robots) is int and cfg.n_robots == 3
    with pytest.raises(ValueError, match="'nav.oracle' = np.True_|'nav.oracle' = True"):
        EnvConfig().replace(**{"nav.oracle": np.bool_(True)})


@pytest.mark.parametrize(
    "changes, words",
    [
        ({"nav.oracle": "false"}, ["nav.oracle", "'false'", "wrong type", "bool"]),
        ({"flat_observation": [1]}, ["flat_observation", "[1]", "bool"]),
        ({"n_robots": True}, ["n_robots", "True", "wrong type", "integer"]),
        ({"humans.dwell_max_s": "x"}, ["dwell_max_s", "'x'", "wrong type"]),
        ({"humans.dwell_max_s": math.inf}, ["dwell_max_s", "inf", "[0, 3600]"]),
        ({"humans.dwell_min_s": 9.0}, ["dwell_min_s", "9.0", "at most dwell_max_s"]),
        ({"world.width": 1e9}, ["world.width", "1000000000.0", "(0, 200]"]),
        ({"world.height": 1e9}, ["world.height", "1000000000.0", "(0, 200]"]),
        ({"world.dt": 1e-9}, ["world.dt", "1e-09", "[0.0001, 0.05]"]),
        ({"nav.corner_step": 1e-9}, ["nav.corner_step", "1e-09", "[0.01, 10]"]),
        ({"comm.comm_hz": 1e-9}, ["comm_hz", "1e-09", "[0.01, 100]"]),
        ({"nav.prediction_dt": 1e-9}, ["nav.prediction_dt", "1e-09", "[0.01, 10]"]),
        ({"world.grid_resolution": 0.02}, ["grid_resolution", "0.02", "1000000 grid cells"]),
        ({"world.aisle_width": 1e-3, "world.shelf_depth": 1e-3},
         ["aisle_width", "0.001", "500 shelf rows"]),
        ({"world.dt": 1e-4, "max_time_s": 3600.0}, ["max_time_s", "3600", "physics steps"]),
        ({"n_robots": 256, "n_humans": 1000}, ["n_robots", "256", "n_humans"]),
        ({"world.ascii_map": "S." * 20 + "\n" + ".S" * 20, "world.ascii_cell": 10.0},
         ["ascii_map", "400 x 20 m", "200 m"]),
        ({"noise_model": "paper", "noise_alpha": 0.0}, ["noise_alpha", "0.0", "paper"]),
        ({"robots.emergency_decel": 0.5}, ["emergency_decel", "0.5", "decel_max"]),
    ],
)
def test_issue_examples(changes: dict, words: list[str]) -> None:
    with pytest.raises(ValueError) as info:
        EnvConfig().replace(**changes)
    for w in words:
        assert w in str(info.value), (w, str(info.value))


def test_paper_noise_model_with_alpha_is_accepted() -> None:
    cfg = EnvConfig().replace(noise_model="paper", noise_alpha=0.05)
    assert cfg.sensors.noise_alpha == 0.05


def test_reset_wraps_only_placement_failures() -> None:
    """A layout that cannot hold the bodies is named with the counts; any other error at
    reset keeps its own message."""
    from iknap_env.sim.layout import PlacementError

    env = iknap_env.parallel_env(n_robots=3, n_humans=4, max_time_s=2.0,
                                 ascii_map="S.q.S\n.....\n")
    with pytest.raises(ValueError) as info:
        env.reset(seed=0)
    assert not isinstance(info.value, PlacementError)
    assert "cannot set up" not in str(info.value) and "'q'" in str(info.value)

    env = iknap_env.parallel_env(n_robots=3, n_humans=5000)
    with pytest.raises(PlacementError, match="cannot set up an episode with n_robots=3"):
        env.reset(seed=0)


# ------------------------------------------------------------------ renamed keys
#: a training run's record written while robots.turn_in_place_angle was called turn_in_place
OLD_RUN = Path(__file__).resolve().parents[1] / "docs/learned/runs/ppo_s1/config.json"


def test_saved_config_with_an_old_key_loads_under_the_new_name() -> None:
    saved = json.loads(OLD_RUN.read_text())["env_config"]
    assert "turn_in_place" in saved["robots"] and "turn_in_place_angle" not in saved["robots"]
    flat = EnvConfig.from_saved(saved).flat_dict()
    for sec, values in saved.items():  # every saved value is carried, under its current name
        for sub, value in (values.items() if isinstance(values, dict) else [("", values)]):
            key = f"{sec}.{sub}" if sub else sec
            key = RENAMED_KEYS.get(key, key)
            assert json.dumps(flat[key]) == json.dumps(value), (key, flat[key], value)
    saved["robots"]["turn_in_place"] = 0.7  # the value is carried, not the default
    cfg = EnvConfig.from_saved(saved)
    assert cfg.robots.turn_in_place_angle == 0.7
    assert EnvConfig.from_saved(cfg.to_dict()) == cfg
    assert EnvConfig.from_saved({"robots.turn_in_place": 0.6}).robots.turn_in_place_angle == 0.6
    assert "turn_in_place" in saved["robots"]  # the caller's record is left as it was


def test_saved_config_with_both_names_must_agree() -> None:
    same = EnvConfig.from_saved({"robots": {"turn_in_place": 0.7, "turn_in_place_angle": 0.7}})
    assert same.robots.turn_in_place_angle == 0.7
    with pytest.raises(ValueError, match=r"'robots.turn_in_place' = 0.7 and "
                                         r"'robots.turn_in_place_angle' = 0.9"):
        EnvConfig.from_saved({"robots": {"turn_in_place": 0.7},
                              "robots.turn_in_place_angle": 0.9})


@pytest.mark.parametrize("changes", [{"robots.turn_in_place": 0.5},
                                     {"robots": {"turn_in_place": 0.5}}])
def test_an_override_with_an_old_key_names_the_new_one(changes: dict) -> None:
    with pytest.raises(ValueError, match="unknown config key 'robots.turn_in_place': its name "
                                         "is 'robots.turn_in_place_angle'"):
        EnvConfig().replace(**changes)
    with pytest.raises(ValueError, match="its name is 'robots.turn_in_place_angle'"):
        parse_overrides(["robots.turn_in_place=0.5"])


def test_renamed_keys_point_at_fields() -> None:
    flat = EnvConfig().flat_dict()
    for old, new in RENAMED_KEYS.items():
        assert new in flat and old not in flat, (old, new)
