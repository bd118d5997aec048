"""The ``default`` study: every preset has it, one point at the held config, every policy of
the preset's studies; ``all`` leaves it out and a preset cannot redefine it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from iknap_bench.studies import (
    DEFAULT_STUDY,
    load_preset,
    plan_tasks,
    preset_studies,
)


def test_default_is_one_point_per_policy_at_the_held_config() -> None:
    preset = load_preset("quick")
    tasks = plan_tasks(preset, [DEFAULT_STUDY], seeds=(0, 2), overrides={"bandwidth": 30})
    policies = list(dict.fromkeys(p for s in preset.studies.values() for p in s.policies))
    assert [t.policy for t in tasks[::2]] == policies
    assert {(t.study, t.point, t.param, t.value, t.x) for t in tasks} == {
        ("default", "default", "default", "default", 0.0)}
    by_policy = {t.policy: dict(t.config) for t in tasks}
    assert by_policy["iknap"] == {"bandwidth": 30}  # no study's base (runtime's max_time_s)
    assert by_policy["unlimited"] == {"bandwidth": float("inf")}  # policy_overrides last


def test_all_leaves_default_out() -> None:
    preset = load_preset("quick")
    assert preset_studies(preset, "all") == ["capability", "robustness", "runtime"]
    assert preset_studies(preset, DEFAULT_STUDY) == [DEFAULT_STUDY]


def test_a_preset_cannot_define_the_default_study(tmp_path: Path) -> None:
    path = tmp_path / "p.json"
    path.write_text(json.dumps({"seeds": 1, "studies": {"default": {"policies": ["none"]}}}))
    with pytest.raises(ValueError, match="the default study is not defined in a preset"):
        load_preset(str(path))
