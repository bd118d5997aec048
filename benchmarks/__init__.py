"""Benchmarks for iknap-env: the paper's studies (capability, robustness, optimizer runtime).

``run_episode(config, policy, seed)`` runs one seeded episode and returns its metrics row;
``python -m iknap_bench.run --help`` runs whole studies (see ``iknap_bench.studies`` for the
protocol and ``iknap_bench.report`` for the statistics).
"""

from __future__ import annotations

from iknap_bench.episode import (
    EVAL_SEED_BASE,
    SELECTOR_SEED_OFFSET,
    Hooks,
    Step,
    parse_policy,
    record_episode,
    run_episode,
    run_selector,
)

# The folder benchmarks/ is installed as iknap_bench (pyproject: package-dir). Imported by the
# folder's name (from the repo root, where the folder shadows any installed name), it would run
# a second copy of every module beside the installed one, with its own selector registry.
if __name__ != "iknap_bench":
    raise ImportError(f"the repo folder benchmarks/ is the package iknap_bench: import it by that "
                      f"name (python -m iknap_bench.run), not as {__name__!r}")

__all__ = ["run_episode", "run_selector", "record_episode", "Hooks", "Step", "parse_policy",
           "EVAL_SEED_BASE", "SELECTOR_SEED_OFFSET"]
