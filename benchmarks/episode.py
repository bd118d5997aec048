"""One benchmark episode: a config, a policy string and a seed in, one row of metrics out.

The episode loop lives in :mod:`iknap_policies.episode` (the trainers evaluate through it too);
this module is its face in the benchmark, with the same names.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from typing import Any

from iknap_policies.episode import (
    EVAL_SEED_BASE,
    SELECTOR_SEED_OFFSET,
    Hooks,
    Step,
    format_error,
    make_config,
    make_selector,
    parse_policy,
    record_episode,
    run_episode,
    run_selector,
)

__all__ = [
    "EVAL_SEED_BASE",
    "SELECTOR_SEED_OFFSET",
    "parse_policy",
    "make_selector",
    "make_config",
    "run_episode",
    "run_selector",
    "record_episode",
    "Hooks",
    "Step",
    "format_error",
    "episode_digest",
]


def episode_digest(policy: str, config: Mapping[str, Any]) -> str:
    """sha256 (16 hex digits) of what an episode runs: the resolved config (its scenario's
    overrides applied) and the resolved policy (``NAME:tuned`` read from its file). A logged
    row whose digest differs is stale — a scenario, a default or a tuned setting changed since
    it ran — and is run again."""
    text = json.dumps([make_config(dict(config)).flat_dict(), parse_policy(policy)],
                      sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]
