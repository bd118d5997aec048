"""``ppo``: a learned send/skip probability per candidate message, the channel enforcing B.

One network shared by every candidate (:mod:`iknap_policies.learned.checkpoint`) maps the
candidate's features (:mod:`iknap_policies.learned.features`) to a logit ``s``; the message is
requested with probability ``sigmoid(s)`` (deterministic evaluation: iff ``s > 0``). Requests are
the env's own per-robot ``MultiBinary`` action, so -- unlike ``ppo_knapsack`` -- the budget is *not*
planned: when the requests cost more than B the channel admits them in a random order and drops the
rest (the env's semantics, as for ``random_pairwise``). What the policy must learn is how much to
ask for as well as what.

Because the network sees one candidate at a time, one checkpoint runs at every (n, m).
``iknap_policies.make("ppo")`` loads the checkpoint shipped in the package
(:func:`~iknap_policies.learned.checkpoint.shipped_checkpoint`); ``path=`` loads another one
(a folder written by ``python -m iknap_policies.learned.train --method ppo``).

Training: :mod:`iknap_policies.learned.train` (behaviour cloning of
:class:`iknap_policies.AoI`'s selection, then PPO with a centralized critic).
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

from iknap_policies.base import Uplink
from iknap_policies.learned.checkpoint import Scorer, load_checkpoint, shipped_checkpoint
from iknap_policies.learned.features import CandidateFeatures, candidate_features

__all__ = ["LearnedSelector", "PPOSelector", "bernoulli_selection"]


def bernoulli_selection(scores: np.ndarray, f: CandidateFeatures,
                        rng: np.random.Generator | None = None) -> np.ndarray:
    """bool [N]: candidates requested -- ``scores > 0`` (rng None) or Bernoulli(sigmoid)."""
    s = np.asarray(scores, dtype=np.float64)
    if rng is None:
        return s > 0.0
    p = 1.0 / (1.0 + np.exp(-np.clip(s, -30.0, 30.0)))
    return rng.random(s.size) < p


class LearnedSelector:
    """Shared part of the learned selectors: the checkpoint, features, scores, timing."""

    method = ""
    name = ""

    def __init__(self, path: str | os.PathLike[str] | None = None,
                 deterministic: bool = True, seed: int | None = None) -> None:
        if not isinstance(deterministic, bool | np.bool_):
            raise ValueError(f"deterministic must be True or False, got {deterministic!r}")
        self.path = str(path) if path is not None else str(shipped_checkpoint(self.method))
        self.scorer: Scorer = load_checkpoint(self.path, self.method)
        self.deterministic = bool(deterministic)
        self.rng = np.random.default_rng(seed)
        self.last_ms = 0.0
        self.last_info: dict[str, Any] = {}

    @classmethod
    def from_scorer(cls, scorer: Scorer, deterministic: bool = True,
                    seed: int | None = None) -> LearnedSelector:
        """A selector over an in-memory scorer (training's evaluations)."""
        self = cls.__new__(cls)
        self.path, self.scorer = "<in memory>", scorer
        self.deterministic = bool(deterministic)
        self.rng = np.random.default_rng(seed)
        self.last_ms, self.last_info = 0.0, {}
        return self

    def reset(self, seed: int | None = None) -> None:
        """Reseed the exploration stream (used only with ``deterministic=False``)."""
        self.rng = np.random.default_rng(seed)

    def choose(self, scores: np.ndarray, f: CandidateFeatures) -> np.ndarray:
        raise NotImplementedError

    def select(self, uplink: Uplink) -> np.ndarray:
        t0 = time.perf_counter()
        f = candidate_features(uplink)
        out = np.zeros((uplink.n, uplink.n, uplink.m), dtype=bool)
        n_sel = 0
        if len(f):
            chosen = self.choose(self.scorer(f.x), f)
            out[f.a[chosen], f.b[chosen], f.h[chosen]] = True
            n_sel = int(np.count_nonzero(chosen))
        self.last_ms = (time.perf_counter() - t0) * 1e3
        self.last_info = {"n_candidates": len(f), "n_selected": n_sel}
        return out


class PPOSelector(LearnedSelector):
    """``iknap_policies.make("ppo", path=None, deterministic=True)``: per-candidate Bernoulli."""

    method = "ppo"
    name = "PPO"

    def choose(self, scores: np.ndarray, f: CandidateFeatures) -> np.ndarray:
        return bernoulli_selection(scores, f, None if self.deterministic else self.rng)
