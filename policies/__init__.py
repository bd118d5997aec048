"""Communication selectors for iknap-env.

``iknap_policies.make(name, **kwargs)`` builds a selector by name:

================== ==========================================================================
``none``            :class:`NoComm` — never sends
``random_broadcast`` :class:`RandomBroadcast` — each fresh (a, h) to everyone with prob. ``p``
``random_pairwise`` :class:`RandomPairwise` — each candidate (a, b, h) with prob. ``p``
``ocbc``            :class:`OCBC` — broadcasts by forward simulation + bandit (reconstructed)
``iknap``           :class:`IKnap` — pairwise utility + exact knapsack (the paper's method)
``iknap_mc``        :class:`IKnapMC` — iKnap, at most one message per (receiver, worker): exact MCKP
``greedy_ratio``    :class:`GreedyRatio` — iKnap's θ, θ/β greedy + best single item (½-approx.)
``unlimited``       :class:`Unlimited` — every fresh observation to everyone (budget ignored)
``aoi``             :class:`AoI` — age of information × path relevance, one per (receiver, worker)
================== ==========================================================================

Learned policies (``ppo``, ``ppo_knapsack``) register themselves with :func:`register` from
``iknap_policies.learned``; :func:`make` imports that module on first use of those names.
A selection is ``bool[n, n, m]``; :func:`to_actions` turns it into the env's actions dict.
"""

from __future__ import annotations

import importlib
import inspect
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import iknap_env  # noqa: F401 - first: it sets numba's cache directory (iknap_env._numba_cache)
import iknap_policies._kernel_sources  # noqa: F401 - next: this package's kernels' cache key
from iknap_policies.aoi import AoI
from iknap_policies.base import (
    AgentPolicy,
    AgentPolicySelector,
    MaskedRandomAgentPolicy,
    Selector,
    agent_name,
    from_actions,
    to_actions,
)
from iknap_policies.iknap import GreedyRatio, IKnap, IKnapMC
from iknap_policies.ocbc import OCBC
from iknap_policies.scripted import NoComm, RandomBroadcast, RandomPairwise, Unlimited

# The folder policies/ is installed as iknap_policies (pyproject: package-dir). Imported by the
# folder's name (from the repo root, where the folder shadows any installed name), it would run
# a second copy of every module beside the installed one, with its own selector registry.
if __name__ != "iknap_policies":
    raise ImportError(f"the repo folder policies/ is the package iknap_policies: import it by that "
                      f"name (import iknap_policies), not as {__name__!r}")

__all__ = [
    "TUNED_DIR",
    "tuned",
    "AoI",
    "AgentPolicy",
    "AgentPolicySelector",
    "GreedyRatio",
    "IKnap",
    "IKnapMC",
    "MaskedRandomAgentPolicy",
    "NoComm",
    "OCBC",
    "RandomBroadcast",
    "RandomPairwise",
    "Selector",
    "Unlimited",
    "agent_name",
    "available",
    "from_actions",
    "make",
    "register",
    "to_actions",
]

_REGISTRY: dict[str, Callable[..., Any]] = {
    "none": NoComm,
    "random_broadcast": RandomBroadcast,
    "random_pairwise": RandomPairwise,
    "ocbc": OCBC,
    "iknap": IKnap,
    "iknap_mc": IKnapMC,
    "greedy_ratio": GreedyRatio,
    "unlimited": Unlimited,
    "aoi": AoI,
}

#: names whose factories live in a module that registers them on import
_LAZY: dict[str, str] = {"ppo": "iknap_policies.learned", "ppo_knapsack": "iknap_policies.learned"}


def register(name: str, factory: Callable[..., Any], *, overwrite: bool = False) -> None:
    """Make ``make(name, **kwargs)`` call ``factory(**kwargs)``.

    Raises ValueError if ``name`` is taken (unless ``overwrite``) or not a non-empty string.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"policy name must be a non-empty string, got {name!r}")
    if not callable(factory):
        raise ValueError(f"factory for {name!r} must be callable, got {factory!r}")
    if name in _REGISTRY and not overwrite and _REGISTRY[name] is not factory:
        raise ValueError(f"policy {name!r} is already registered (pass overwrite=True)")
    _REGISTRY[name] = factory


#: The folder of the tuned settings: ``<name>.json`` per parameterised selector
#: (written by ``python -m iknap_bench.tune``; read by :func:`tuned`, i.e. ``NAME:tuned``).
TUNED_DIR = Path(__file__).resolve().parent / "tuned"


def tuned(name: str) -> tuple[str, dict[str, Any]]:
    """The tuned setting of selector ``name`` (``iknap``, ``aoi``, ``ocbc``): the registry name it
    builds (``iknap`` may tune into ``iknap_mc``) and its keyword arguments. ValueError naming
    the file when there is none or it is malformed."""
    path = TUNED_DIR / f"{name}.json"
    if not path.is_file():
        have = sorted(p.stem for p in TUNED_DIR.glob("*.json")) if TUNED_DIR.is_dir() else []
        raise ValueError(f"policy {name + ':tuned'!r}: no tuned setting {path}; allowed: "
                         f"{[h + ':tuned' for h in have]} (python -m iknap_bench.tune writes them)")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        policy, kwargs = data["policy"], data["kwargs"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ValueError(f"tuned setting {path} is malformed ({e}); allowed: a JSON object with "
                         f"'policy' (a registry name) and 'kwargs' (a dict)") from None
    if policy not in available() or not isinstance(kwargs, dict):
        raise ValueError(f"tuned setting {path}: policy = {policy!r}, kwargs = {kwargs!r}; "
                         f"allowed: a name of {available()} and a dict")
    return policy, dict(kwargs)


def available() -> list[str]:
    """Registered names plus the learned names that load on demand."""
    return sorted(set(_REGISTRY) | set(_LAZY))


def _check_kwargs(name: str, factory: Callable[..., Any], kwargs: dict[str, Any]) -> None:
    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):  # builtins without a signature: let the call decide
        return
    params = sig.parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return
    allowed = [k for k, p in params.items()
               if p.kind in (inspect.Parameter.POSITIONAL_OR_KEYWORD,
                             inspect.Parameter.KEYWORD_ONLY)]
    unknown = sorted(set(kwargs) - set(allowed))
    if unknown:
        raise ValueError(
            f"unknown argument(s) {unknown} for policy {name!r}; allowed: {allowed}")


def make(name: str, **kwargs: Any) -> Any:
    """Build the selector registered as ``name`` with ``kwargs``.

    Raises ValueError for an unknown name (listing the allowed ones) or unknown kwargs.
    """
    if name not in _REGISTRY and name in _LAZY:
        try:
            importlib.import_module(_LAZY[name])
        except ImportError as exc:
            raise ValueError(
                f"policy {name!r} needs the training extras (pip install 'iknap-env[train]'): "
                f"{exc}") from exc
    if name not in _REGISTRY:
        raise ValueError(f"unknown policy {name!r}; allowed: {available()}")
    factory = _REGISTRY[name]
    _check_kwargs(name, factory, kwargs)
    return factory(**kwargs)
