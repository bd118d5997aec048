"""Every preset file is validated against ``benchmarks/preset.schema.json`` when it is loaded:
the shipped presets conform, and a file that breaks the schema is refused naming where."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest

from iknap_bench.preset_schema import SCHEMA_PATH, schema, validate
from iknap_bench.studies import PRESET_DIR, available_presets, load_preset

ROOT = Path(__file__).resolve().parents[2]


def test_the_schema_is_a_valid_json_schema_shipped_with_the_package() -> None:
    jsonschema = pytest.importorskip("jsonschema")
    jsonschema.Draft202012Validator.check_schema(schema())
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert SCHEMA_PATH.name in data["package-data"]["iknap_bench"]


@pytest.mark.parametrize("name", available_presets())
def test_every_shipped_preset_conforms(name: str) -> None:
    validate(json.loads((PRESET_DIR / f"{name}.json").read_text()), name)
    load_preset(name)


@pytest.mark.parametrize(("data", "message"), [
    ({"seeds": "2", "studies": {}}, r"at seeds: '2' is not of type 'integer'"),
    ({"seeds": 0}, r"at seeds: 0 is less than the minimum of 1"),
    ({"seeds": 1, "sweeps": []}, r"at the top level: Additional properties .*'sweeps'"),
    ({"seeds": 1, "studies": {"capability": {"policies": ["none"], "sweeps": [
        {"key": "n_walls", "keys": ["n_walls"], "values": [0]}]}}},
     r"at studies/capability/sweeps/0: .* is valid under each of"),
    ({"seeds": 1, "studies": {"capability": {"policies": ["none"], "sweeps": [
        {"key": "n_walls", "factors": ["twice"]}]}}},
     r"at studies/capability/sweeps/0/factors/0: 'twice' is not of type 'number'"),
    ({"seeds": 1, "policy_overrides": {"unlimited": 5}},
     r"at policy_overrides/unlimited: 5 is not of type 'object'"),
])
def test_a_preset_that_breaks_the_schema_is_refused(data, message, tmp_path: Path) -> None:
    path = tmp_path / "mine.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=rf"preset mine: {message}.*preset.schema.json"):
        load_preset(str(path))


def test_infinity_is_a_number_to_the_schema() -> None:
    validate({"seeds": 1, "policy_overrides": {"unlimited": {"bandwidth": float("inf")}}}, "x")
