"""Without the benchmarl extra (the main venv), importing iknap_policies.learned.benchmarl says
how to install it; with it, tests/policies/test_benchmarl.py runs instead."""

from __future__ import annotations

import importlib
import importlib.util

import pytest


@pytest.mark.skipif(importlib.util.find_spec("benchmarl") is not None,
                    reason="benchmarl is installed: tests/policies/test_benchmarl.py runs")
def test_importing_the_module_without_the_extra_names_the_extra() -> None:
    with pytest.raises(ImportError, match=r'pip install -e "\.\[benchmarl\]"'):
        importlib.import_module("iknap_policies.learned.benchmarl")
