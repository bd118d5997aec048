"""Adapters to RL libraries. Each imports its library only when called.

* :func:`torchrl_env` — a TorchRL ``EnvBase`` (``pip install -e ".[torchrl]"``);
* a small MAPPO / IPPO trainer on it, and the ``torchrl_ppo`` benchmark selector for the
  trained actor, live above the env: :mod:`iknap_policies.learned.torchrl_ppo`.
"""

from __future__ import annotations

from iknap_env.wrappers.torchrl import TorchRLView, flat_info_keys, torchrl_env

__all__ = ["torchrl_env", "TorchRLView", "flat_info_keys"]
