"""What every command line of the project shares, in one import for the benchmark's commands:
``--set`` (:func:`add_set`, :func:`parse_set`), ``--quiet``, ``--version`` and the program name
in its usage. The argument helpers live in :mod:`iknap_policies.cli` (the trainers use them
too), the parsing of ``KEY=VALUE`` overrides with the config
(:func:`iknap_env.config.parse_overrides`); their conventions are described there.
"""

from __future__ import annotations

from iknap_env.config import parse_override_value as parse_value
from iknap_env.config import parse_overrides as parse_set
from iknap_policies.cli import add_quiet, add_set, add_version, prog

__all__ = ["prog", "add_version", "add_quiet", "add_set", "parse_value", "parse_set"]
