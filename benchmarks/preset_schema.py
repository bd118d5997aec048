"""The JSON Schema of a study preset (``preset.schema.json`` beside this module), and the check
that ``iknap_bench.studies.load_preset`` runs on every preset file before reading it.

The schema fixes the file's shape (fields, types, one of ``key``/``keys`` and of
``values``/``factors`` per sweep); the loader then checks what depends on the installed version
(config keys and values, scenario, study and policy names, which studies need sweeps). An
editor that reads JSON Schema can check a preset against the same file.
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path
from typing import Any

__all__ = ["SCHEMA_PATH", "schema", "validate"]

SCHEMA_PATH = Path(__file__).resolve().parent / "preset.schema.json"


@cache
def schema() -> dict[str, Any]:
    return json.loads(SCHEMA_PATH.read_text(encoding="utf-8"))


def validate(data: Any, where: str) -> None:
    """Raise ValueError naming the preset, the place in it and the rule it breaks."""
    import jsonschema

    validator = jsonschema.Draft202012Validator(schema())
    error = jsonschema.exceptions.best_match(validator.iter_errors(data))
    if error is not None:
        at = "/".join(str(p) for p in error.absolute_path) or "the top level"
        raise ValueError(f"preset {where}: at {at}: {error.message} (the preset schema: "
                         f"{SCHEMA_PATH.name} in iknap_bench)")
