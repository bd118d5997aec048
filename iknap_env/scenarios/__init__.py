"""Scenarios: what a world *is* — its defaults, its tasks and how its episodes run — one file each.

A scenario is a :class:`Scenario` subclass in one module (MPE's ``make_world`` /
``reset_world``, VMAS's scenario classes): its ``overrides`` set the world's mechanisms as config
values (layout family, human reactivity, the robots' caution rules: ``humans.avoid_robots``,
``nav.corner_stop_s``, ``nav.anticipation``, ...), and its hooks sample the start state and the
tasks (:meth:`Scenario.place`, :meth:`Scenario.advance`) and say whether robots get new tasks
(``lifelong``). The config names its scenario (``EnvConfig.scenario``, ``"scenario"`` in
``run_episode`` configs and presets; ``iknap_env.parallel_env(scenario="paper", n_robots=8)``)
and every benchmark row records it.

Built in (:func:`available`): ``v0`` (the first release's world), ``v1`` (the installed
defaults), ``paper`` (as close to the iKnap paper's setting as the simulator allows) and
``lifelong`` (continuous operation: tasks pick → drop, fixed duration, throughput).

Adding a scenario is one file plus its registration::

    # my_scenarios.py
    from iknap_env.scenarios import Scenario, register

    @register
    class Narrow(Scenario):
        name = "narrow"
        description = "narrow aisles"
        overrides = {"world.aisle_width": 1.8}

After ``import my_scenarios``, ``parallel_env(scenario="narrow")`` works in that process. A
scenario given as ``"package.module:Class"`` is imported on first use, so benchmark worker
processes (which do not share the parent's imports) find it too.

This module imports nothing of the simulation: the config (the bottom layer) reads the
scenarios' overrides, and the hooks get the layout and the generator as arguments.
"""

from __future__ import annotations

import importlib
from typing import Any

from iknap_env.scenarios.base import Scenario

__all__ = ["Scenario", "register", "get", "available", "describe"]

#: Built-in scenarios: name -> "module:Class" (imported on first use).
_BUILTIN: dict[str, str] = {
    "v0": "iknap_env.scenarios.v0:V0",
    "v1": "iknap_env.scenarios.v1:V1",
    "paper": "iknap_env.scenarios.paper:Paper",
    "lifelong": "iknap_env.scenarios.lifelong:Lifelong",
}
_REGISTERED: dict[str, type[Scenario]] = {}
_INSTANCES: dict[str, Scenario] = {}


def register(cls: type[Scenario]) -> type[Scenario]:
    """Register a :class:`Scenario` subclass under ``cls.name`` (usable as a decorator).
    A name already taken by another class raises ValueError."""
    if not (isinstance(cls, type) and issubclass(cls, Scenario)):
        raise ValueError(f"register({cls!r}): allowed: a subclass of iknap_env.scenarios.Scenario")
    name = cls.name
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"scenario name {name!r} of {cls.__name__} is not allowed; allowed: an "
                         f"identifier such as 'narrow_aisles'")
    known = _REGISTERED.get(name)
    if known is not None and known is not cls and (known.__module__, known.__qualname__) != (
            cls.__module__, cls.__qualname__):
        raise ValueError(f"scenario {name!r} is already registered by {known.__module__}."
                         f"{known.__qualname__}")
    if name in _BUILTIN and f"{cls.__module__}:{cls.__qualname__}" != _BUILTIN[name]:
        raise ValueError(f"scenario name {name!r} is a built-in one; allowed: another name")
    _REGISTERED[name] = cls
    _INSTANCES.pop(name, None)
    cls.validate_class()
    return cls


def _import(spec: str) -> type[Scenario]:
    module, _, attr = spec.partition(":")
    try:
        cls = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as e:
        raise ValueError(f"config field 'scenario' = {spec!r} cannot be imported ({e}); allowed: "
                         f"{available()} or 'package.module:Class'") from None
    if not (isinstance(cls, type) and issubclass(cls, Scenario)):
        raise ValueError(f"config field 'scenario' = {spec!r} is not a Scenario subclass")
    return cls


def get(name: str) -> Scenario:
    """The scenario called ``name`` (a registered name or ``"package.module:Class"``);
    ValueError naming the value and the available names otherwise."""
    if not isinstance(name, str):
        raise ValueError(f"config field 'scenario' = {name!r} has the wrong type "
                         f"({type(name).__name__}); allowed: one of {available()}")
    inst = _INSTANCES.get(name)
    if inst is not None:
        return inst
    if name in _REGISTERED:
        cls = _REGISTERED[name]
    elif name in _BUILTIN:
        cls = register(_import(_BUILTIN[name]))
    elif ":" in name:
        cls = _import(name)
    else:
        raise ValueError(f"config field 'scenario' = {name!r} is not a known scenario; allowed: "
                         f"one of {available()} or 'package.module:Class'")
    inst = _INSTANCES[name] = cls()
    return inst


def available() -> list[str]:
    """The names of the built-in and registered scenarios, sorted."""
    return sorted({*_BUILTIN, *_REGISTERED})


def describe() -> dict[str, dict[str, Any]]:
    """name -> {description, lifelong, overrides} of every available scenario."""
    return {name: {"description": s.description, "lifelong": s.lifelong,
                   "overrides": dict(s.overrides)}
            for name in available() for s in [get(name)]}
