"""The command-line conventions of every program of the project (the trainers here, the
benchmark's commands through ``iknap_bench.cli``): ``--set``, ``--quiet``, ``--version`` and
the program name in its usage.

* ``--set KEY=VALUE`` (:func:`add_set`; the items are parsed by
  :func:`iknap_env.config.parse_overrides`): repeatable (``--set n_robots=4 --set
  n_humans=6``), and one ``--set`` may take several items (``--set n_robots=4 n_humans=6``);
  the items add up either way. Keys are flat (``bandwidth``) or dotted (``comm.beta_dist``); a
  key given twice with different values is an error. Values are JSON or Python literals,
  ``inf`` / ``-inf`` / ``nan`` (any case), ``none`` / ``null``, ``true`` / ``false``, else a
  string (``--set sensors.noise_model=paper``). The config checks every value and names the
  field, the value and what it allows.
* ``--quiet`` (:func:`add_quiet`): no progress output (bars, stage lines); results, warnings
  and errors are still printed. ``--no-progress`` is the same flag.
* ``--version`` (:func:`add_version`): ``<program> <iknap-env version>``.
* :func:`prog`: ``iknap-bench`` when the command was started as that console script,
  ``python -m iknap_bench.run`` otherwise, so that usage lines show what the user typed.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Iterable
from importlib import metadata
from typing import Any

import iknap_env

__all__ = ["prog", "add_version", "add_quiet", "add_set"]


def prog(module: str, argv0: str | None = None) -> str:
    """The program name for ``module``'s usage: the console script it was started as (the
    entry point of ``pyproject.toml`` whose target is ``module:main`` and whose name is the
    file name of ``argv0``, default ``sys.argv[0]``), else ``python -m module``."""
    if argv0 is None:
        argv0 = sys.argv[0] if sys.argv and sys.argv[0] else ""
    name = re.split(r"[\\/]", argv0)[-1]  # either separator: a Windows path too
    name = name[:-4] if name.lower().endswith(".exe") else name
    if name and not name.endswith(".py"):
        scripts: Iterable[Any]
        try:
            scripts = metadata.entry_points(group="console_scripts")
        except Exception:  # a broken distribution elsewhere in the environment
            scripts = ()
        for ep in scripts:
            if ep.name == name and ep.value.split(":", 1)[0].strip() == module:
                return name
    return f"python -m {module}"


def add_version(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--version", action="version",
                        version=f"%(prog)s (iknap-env {iknap_env.__version__})",
                        help="print the program's name and iknap-env's version, then exit")


def add_quiet(parser: argparse.ArgumentParser) -> None:
    """``--quiet`` (alias ``--no-progress``) -> ``args.quiet``."""
    parser.add_argument("--quiet", "--no-progress", dest="quiet", action="store_true",
                        help="no progress output (bars, stage lines); results, warnings and "
                             "errors are still printed (--no-progress: the same)")


def add_set(parser: argparse.ArgumentParser, what: str = "every episode") -> None:
    """``--set KEY=VALUE ...`` (repeatable; items add up) -> ``args.sets`` (a list)."""
    parser.add_argument("--set", dest="sets", action="extend", nargs="+", default=[],
                        metavar="KEY=VALUE",
                        help=f"config override for {what}: flat (bandwidth=30) or dotted "
                             "(comm.beta_dist=0.1) key; repeatable, and one --set may take "
                             "several (--set n_robots=4 n_humans=6); inf and nan are numbers")
