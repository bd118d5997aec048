"""One benchmark episode: a config, a policy string and a seed in, one row of metrics out.

The episode loop lives in :mod:`iknap_policies.episode` (the trainers evaluate through it too);
this module is its face in the benchmark, with the same names.
"""

from __future__ import annotations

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
]
