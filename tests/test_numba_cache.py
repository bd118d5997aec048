"""numba's cache lives in a directory keyed by the sources (``iknap_env._numba_cache``): an edit
of any kernel's file selects a fresh cache, so no kernel runs stale code compiled into a caller
(numba only checks the caller's own file)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numba
import numpy as np
import pytest

import iknap_env  # noqa: F401
from iknap_env._numba_cache import cache_dir, prune, source_digest, source_roots

REPO = Path(__file__).resolve().parents[1]


def test_the_project_kernels_cache_under_the_source_keyed_directory() -> None:
    """The env's kernels under the digest of the env's sources; the policies' (which compile
    the env's in) under the digest of both, registered by iknap_policies."""
    from iknap_env.nav import control
    from iknap_policies import knapsack

    env_root, policies_root = REPO / "iknap_env", REPO / "policies"
    assert source_roots() == [env_root, policies_root]
    if os.environ.get("NUMBA_CACHE_DIR"):  # the user's choice wins (tested below)
        return
    assert numba.config.CACHE_DIR == str(cache_dir())
    assert cache_dir() == cache_dir([env_root, policies_root]) != cache_dir([env_root])
    assert Path(control.control_tick._cache._cache_path).is_relative_to(cache_dir([env_root]))
    assert Path(knapsack._solve01_kernel._cache._cache_path).is_relative_to(cache_dir())


def test_the_env_alone_keys_its_cache_by_its_own_sources() -> None:
    code = ("import numba, iknap_env; from iknap_env._numba_cache import cache_dir, source_roots; "
            "print(source_roots()); print(numba.config.CACHE_DIR); print(cache_dir())")
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    roots, configured, current = subprocess.run(
        [sys.executable, "-c", code], env=env, text=True, capture_output=True, timeout=300,
        check=True).stdout.splitlines()[-3:]
    assert roots == repr([REPO / "iknap_env"])
    assert configured == current == str(cache_dir([REPO / "iknap_env"]))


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


def test_a_directory_in_use_by_this_process_is_never_pruned(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The env's kernels and the policies' use two directories: pruning for one keeps the
    other, however old."""
    from iknap_env import _numba_cache

    dirs = []
    for k in range(5):
        d = tmp_path / f"digest{k}"
        d.mkdir()
        os.utime(d, (1_000_000 + k, 1_000_000 + k))
        dirs.append(d)
    monkeypatch.setattr(_numba_cache, "_in_use", {dirs[0]})
    prune(tmp_path, dirs[1], keep=1)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["digest0", "digest1", "digest4"]


# ---------------------------------------------------------------------------- cache faults
#: one real kernel of the env, small enough to compile in about a second
KERNEL_SCRIPT = ("import numpy as np, iknap_env; from iknap_env.summation import pairwise_sum; "
                 "print(repr(pairwise_sum(np.arange(1000.0) / 7.0)))")
EXPECTED = repr(float(np.sum(np.arange(1000.0) / 7.0)))


def _in_tree_cache_files() -> dict[str, float]:
    """numba cache files under the source tree, with their modification times."""
    files = {}
    for root in (REPO / "iknap_env", REPO / "policies"):
        for pattern in ("*.nbi", "*.nbc"):
            files.update({str(p): p.stat().st_mtime for p in root.rglob(pattern)})
    return files


def _run_kernel(cache: Path, tmp: Path) -> tuple[str, int]:
    """(the kernel's result, NumbaCacheWarnings printed) in a fresh process whose numba cache
    is ``cache`` and whose temporary directory (the fall-back's parent) is ``tmp``."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "TMPDIR": str(tmp)}
    proc = subprocess.run([sys.executable, "-c", KERNEL_SCRIPT], env=env, text=True,
                          capture_output=True, timeout=120, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip(), proc.stderr.count("NumbaCacheWarning")


@pytest.fixture(scope="module")
def filled_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("filled")
    assert _run_kernel(root / "cache", root) == (EXPECTED, 0)
    assert list((root / "cache").rglob("summation.pairwise_sum-*.nbc"))
    return root / "cache"


def _entry(cache: Path, suffix: str) -> Path:
    (path,) = cache.rglob(f"summation.pairwise_sum-*{suffix}")
    return path


def _random_bytes(path: Path) -> None:
    path.write_bytes(np.random.default_rng(0).bytes(path.stat().st_size))


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _flip_one_byte(path: Path) -> None:  # pickle still loads: the checksum catches it
    data = bytearray(path.read_bytes())
    data[-100] ^= 0xFF
    path.write_bytes(bytes(data))


@pytest.mark.parametrize(("suffix", "damage"), [
    (".nbc", _random_bytes), (".nbc", _truncate), (".nbc", _flip_one_byte),
    (".nbi", _random_bytes), (".nbi", _truncate)],
    ids=["nbc-random", "nbc-truncated", "nbc-one-byte", "nbi-random", "nbi-truncated"])
def test_a_corrupt_cache_entry_is_discarded_and_recompiled(
        filled_cache: Path, tmp_path: Path, suffix: str, damage: Any) -> None:
    cache = tmp_path / "cache"
    shutil.copytree(filled_cache, cache)
    damage(_entry(cache, suffix))
    before = _in_tree_cache_files()
    assert _run_kernel(cache, tmp_path) == (EXPECTED, 1)  # same result, one warning
    if suffix == ".nbc" and damage is _random_bytes:  # the entry was rewritten: clean now
        assert _run_kernel(cache, tmp_path) == (EXPECTED, 0)
    assert _in_tree_cache_files() == before
    assert not (tmp_path / f"iknap-numba-{os.getuid()}").exists()  # no fall-back needed


def _blocked_root(tmp_path: Path) -> Path:
    (tmp_path / "a-file").write_text("")
    return tmp_path / "a-file" / "cache"  # cannot be created, whoever runs the test


def _blocked_subdirectory(tmp_path: Path) -> Path:
    cache = tmp_path / "cache"
    cache.mkdir()
    from numba.core.caching import _CacheLocator

    subpath = _CacheLocator.get_suitable_cache_subpath(str(REPO / "iknap_env" / "summation.py"))
    (cache / subpath).write_text("")  # a file where numba wants the kernel's directory
    return cache


@pytest.mark.parametrize("block", [_blocked_root, _blocked_subdirectory],
                         ids=["root", "subdirectory"])
def test_an_unwritable_cache_falls_back_to_a_private_temporary_cache(
        tmp_path: Path, block: Any) -> None:
    cache = block(tmp_path)
    before = _in_tree_cache_files()
    assert _run_kernel(cache, tmp_path) == (EXPECTED, 1)
    fallback = tmp_path / f"iknap-numba-{os.getuid()}"
    assert list(fallback.rglob("summation.pairwise_sum-*.nbc"))
    assert os.stat(fallback).st_mode & 0o077 == 0
    assert _run_kernel(cache, tmp_path) == (EXPECTED, 1)  # warned again, loaded from there
    assert _in_tree_cache_files() == before  # numba's own fall-back is __pycache__ in the tree


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0,
                    reason="root writes into read-only directories")
def test_a_read_only_cache_falls_back(filled_cache: Path, tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    shutil.copytree(filled_cache, cache)
    for path in [cache, *cache.rglob("*")]:
        path.chmod(path.stat().st_mode & ~0o222)
    try:
        before = _in_tree_cache_files()
        assert _run_kernel(cache, tmp_path) == (EXPECTED, 1)
        assert _in_tree_cache_files() == before
    finally:
        for path in [cache, *cache.rglob("*")]:
            path.chmod(path.stat().st_mode | 0o200)
