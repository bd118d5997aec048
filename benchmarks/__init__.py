"""Benchmarks for iknap-env: the paper's studies (capability, robustness, optimizer runtime).

``run_episode(config, policy, seed)`` runs one seeded episode and returns its metrics row;
``python -m benchmarks.run --help`` runs whole studies (see ``benchmarks.studies`` for the
protocol and ``benchmarks.report`` for the statistics).
"""

from __future__ import annotations

from benchmarks.episode import EVAL_SEED_BASE, SELECTOR_SEED_OFFSET, parse_policy, run_episode

__all__ = ["run_episode", "parse_policy", "EVAL_SEED_BASE", "SELECTOR_SEED_OFFSET"]
