"""iknap-env: bandwidth-constrained observation sharing in multi-robot warehouse navigation.

>>> import iknap_env
>>> env = iknap_env.parallel_env(n_robots=3, n_humans=4, max_time_s=20)
>>> obs, infos = env.reset(seed=0)

``parallel_env`` returns the PettingZoo ParallelEnv (:class:`WarehouseEnv`), ``env`` the AEC
form (order-enforced), ``raw_env`` the AEC form without PettingZoo's wrappers. The submodules
``iknap_env.render`` (frames, GIFs) and ``iknap_env.wrappers`` (TorchRL) load on first use.
Selectors use :class:`Uplink` (``env.unwrapped.uplink()``) and the belief math exported here;
never the simulation internals.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from types import ModuleType
from typing import Any

from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

import iknap_env._numba_cache  # noqa: F401 - first: numba's cache keyed by the sources
from iknap_env import scenarios
from iknap_env._numba_cache import register_sources as register_kernel_sources
from iknap_env.comm.uplink import Uplink, candidates_kernel, to_other_robots
from iknap_env.config import EVAL_SEED_BASE, EnvConfig
from iknap_env.env import WarehouseEnv, action_to_requests, agent_name, requests_to_actions
from iknap_env.observations import observation_layout, state_layout
from iknap_env.perception.gaussian import (
    cv_predict,
    fusion_kl,
    fusion_kl_batch,
    gaussian_fuse,
    gaussian_kl,
    obs_cov,
)

__all__ = [
    "EVAL_SEED_BASE",
    "register_kernel_sources",
    "obs_cov",
    "scenarios",
    "__version__",
    "parallel_env",
    "env",
    "raw_env",
    "WarehouseEnv",
    "EnvConfig",
    "Uplink",
    "to_other_robots",
    "candidates_kernel",
    "action_to_requests",
    "requests_to_actions",
    "agent_name",
    "observation_layout",
    "state_layout",
    "gaussian_fuse",
    "gaussian_kl",
    "fusion_kl",
    "fusion_kl_batch",
    "cv_predict",
]

__version__ = "0.3.0"


def parallel_env(config: EnvConfig | Mapping[str, Any] | None = None, *,
                 render_mode: str | None = None, **overrides: Any) -> WarehouseEnv:
    """The warehouse ParallelEnv. ``config``: an EnvConfig, a (nested or flat) dict or None;
    ``overrides``: flat names (``n_robots=3``, ``bandwidth=20``, ``max_time_s=60``...) or
    dotted ones (``**{"comm.beta_dist": 0.1}``). Unknown names raise ValueError."""
    return WarehouseEnv(config, render_mode=render_mode, **overrides)


def raw_env(config: EnvConfig | Mapping[str, Any] | None = None, *,
            render_mode: str | None = None, **overrides: Any) -> parallel_to_aec_wrapper:
    """The AEC form without PettingZoo's order-enforcing wrapper (PettingZoo's ``raw_env``
    convention); same arguments as :func:`parallel_env`."""
    return parallel_to_aec_wrapper(parallel_env(config, render_mode=render_mode, **overrides))


def env(config: EnvConfig | Mapping[str, Any] | None = None, *,
        render_mode: str | None = None, **overrides: Any) -> OrderEnforcingWrapper:
    """The AEC form: :func:`raw_env` wrapped by PettingZoo's ``OrderEnforcingWrapper``
    (what ``parallel_to_aec(parallel_env(...))`` returns)."""
    return OrderEnforcingWrapper(raw_env(config, render_mode=render_mode, **overrides))


_LAZY_SUBMODULES = ("render", "wrappers")


def __getattr__(name: str) -> ModuleType:
    """``iknap_env.render`` / ``iknap_env.wrappers`` after a bare ``import iknap_env``: imported
    on first access (they pull matplotlib, imageio, pygame or TorchRL only when used)."""
    if name in _LAZY_SUBMODULES:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_LAZY_SUBMODULES])
