"""What every command line of the project shares: ``--set``, ``--quiet``, ``--version`` and
the program name in its usage.

* ``--set KEY=VALUE`` (:func:`add_set`, :func:`parse_set`): repeatable (``--set n_robots=4
  --set n_humans=6``), and one ``--set`` may take several items (``--set n_robots=4
  n_humans=6``); the items add up either way. Keys are flat (``bandwidth``) or dotted
  (``comm.beta_dist``); a key given twice with different values is an error. Values are JSON
  or Python literals, ``inf`` / ``-inf`` / ``nan`` (any case), ``none`` / ``null``,
  ``true`` / ``false``, else a string (``--set sensors.noise_model=paper``). The config
  checks every value and names the field, the value and what it allows.
* ``--quiet`` (:func:`add_quiet`): no progress output (bars, stage lines); results, warnings
  and errors are still printed. ``--no-progress`` is the same flag.
* ``--version`` (:func:`add_version`): ``<program> <iknap-env version>``.
* :func:`prog`: ``iknap-bench`` when the command was started as that console script,
  ``python -m iknap_bench.run`` otherwise, so that usage lines show what the user typed.
"""

from __future__ import annotations

import argparse
import ast
import json
import math
import re
import sys
from collections.abc import Sequence
from importlib import metadata
from typing import Any

import iknap_env
from iknap_env.config import FLAT_KEYS, EnvConfig

__all__ = ["prog", "add_version", "add_quiet", "add_set", "parse_value", "parse_set"]

_SET_EXAMPLE = "e.g. --set bandwidth=30 --set comm.beta_dist=0.1"


def prog(module: str, argv0: str | None = None) -> str:
    """The program name for ``module``'s usage: the console script it was started as (the
    entry point of ``pyproject.toml`` whose target is ``module:main`` and whose name is the
    file name of ``argv0``, default ``sys.argv[0]``), else ``python -m module``."""
    if argv0 is None:
        argv0 = sys.argv[0] if sys.argv and sys.argv[0] else ""
    name = re.split(r"[\\/]", argv0)[-1]  # either separator: a Windows path too
    name = name[:-4] if name.lower().endswith(".exe") else name
    if name and not name.endswith(".py"):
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


def parse_value(text: str) -> Any:
    """A ``--set`` value: ``inf`` / ``-inf`` / ``nan`` (any case, also JSON's ``Infinity``
    and ``NaN``), ``none`` / ``null``, ``true`` / ``false``, JSON, a Python literal
    (``(64, 64)``), else the string itself."""
    low = text.strip().lower()
    if low in ("inf", "+inf", "infinity", "+infinity"):
        return math.inf
    if low in ("-inf", "-infinity"):
        return -math.inf
    if low in ("nan", "+nan", "-nan"):
        return math.nan
    if low in ("none", "null"):
        return None
    if low in ("true", "false"):
        return low == "true"
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        pass
    try:
        return ast.literal_eval(text.strip())
    except (ValueError, SyntaxError, MemoryError, RecursionError):
        return text.strip()


def _canonical(key: str) -> str:
    return ".".join(FLAT_KEYS[key]) if key in FLAT_KEYS else key


def _same(a: Any, b: Any) -> bool:
    nan = isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b)
    return nan or (type(a) is type(b) and a == b)


def parse_set(items: Sequence[str], validate: bool = True) -> dict[str, Any]:
    """``["bandwidth=30", "comm.beta_dist=0.1"]`` -> ``{"bandwidth": 30, "comm.beta_dist":
    0.1}``. ValueError for an item without ``=``, a key given twice with different values
    (``bandwidth`` and ``comm.bandwidth`` are one key) and, with ``validate``, a key or value
    the config refuses (its message names the field, the value and what is allowed)."""
    out: dict[str, Any] = {}
    seen: dict[str, tuple[str, str]] = {}
    for item in items:
        key, eq, text = str(item).partition("=")
        key = key.strip()
        if not eq or not key:
            raise ValueError(f"--set {item!r} is malformed; allowed: KEY=VALUE, {_SET_EXAMPLE}")
        value = parse_value(text)
        canon = _canonical(key)
        if canon in seen and not _same(out[seen[canon][0]], value):
            first, first_text = seen[canon]
            raise ValueError(f"--set gives {canon!r} twice: {first}={first_text} and "
                             f"{key}={text.strip()}; allowed: one value per key")
        seen.setdefault(canon, (key, text.strip()))
        out[key] = value
    if validate:
        try:
            EnvConfig.from_dict(dict(out))
        except ValueError as exc:
            raise ValueError(f"--set: {exc}") from None
    return out
