"""numba's cache lives in a directory keyed by the sources (``iknap_env._numba_cache``): an edit
of any kernel's file selects a fresh cache, so no kernel runs stale code compiled into a caller
(numba only checks the caller's own file)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numba

import iknap_env  # noqa: F401
from iknap_env._numba_cache import cache_dir, prune, source_digest


def test_the_project_kernels_cache_under_the_source_keyed_directory() -> None:
    from iknap_env.nav import control
    from iknap_policies import knapsack

    if os.environ.get("NUMBA_CACHE_DIR"):  # the user's choice wins (tested below)
        return
    assert numba.config.CACHE_DIR == str(cache_dir())
    for kernel in (control.control_tick, knapsack._solve01_kernel):
        assert Path(kernel._cache._cache_path).is_relative_to(cache_dir())


def test_the_digest_changes_with_any_source_byte(tmp_path: Path) -> None:
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "a.py").write_text("x = 1\n")
    (pkg / "sub" / "b.py").write_text("def f():\n    return 2\n")
    before = source_digest([pkg])
    assert source_digest([pkg]) == before  # deterministic
    (pkg / "sub" / "b.py").write_text("def f():\n    return 3\n")
    changed = source_digest([pkg])
    (pkg / "sub" / "b.py").write_text("def f():\n    return 2\n")
    assert changed != before and source_digest([pkg]) == before
    (pkg / "sub" / "c.py").write_text("")  # a new file counts too
    assert source_digest([pkg]) != before


def test_a_cache_directory_set_by_the_user_wins(tmp_path: Path) -> None:
    code = ("import numba, iknap_policies; from iknap_policies import knapsack; "
            "print(numba.config.CACHE_DIR); print(knapsack._solve01_kernel._cache._cache_path)")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", code], env=env, text=True, capture_output=True,
                         timeout=300, check=True).stdout.splitlines()
    assert out[0] == str(tmp_path) and Path(out[1]).is_relative_to(tmp_path)


def test_importing_the_policies_first_still_uses_the_keyed_directory() -> None:
    code = ("import iknap_policies, numba; from iknap_policies import knapsack; "
            "from iknap_env._numba_cache import cache_dir; "
            "print(knapsack._solve01_kernel._cache._cache_path); print(cache_dir())")
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    path, root = subprocess.run([sys.executable, "-c", code], env=env, text=True,
                                capture_output=True, timeout=300,
                                check=True).stdout.splitlines()[-2:]
    assert Path(path).is_relative_to(root) and ".numba_cache" in root


def test_old_cache_directories_are_pruned_to_the_most_recent(tmp_path: Path) -> None:
    dirs = []
    for k in range(6):
        d = tmp_path / f"digest{k}"
        d.mkdir()
        os.utime(d, (1_000_000 + k, 1_000_000 + k))
        dirs.append(d)
    prune(tmp_path, dirs[0], keep=2)  # the current one is kept whatever its age
    assert sorted(p.name for p in tmp_path.iterdir()) == ["digest0", "digest4", "digest5"]
