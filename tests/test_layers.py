"""The layers of docs/design.md, checked on the source: config at the bottom, sim below perception
and nav, no private names across packages, a renderer that imports no env."""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "iknap_env"


def _imports(path: Path) -> list[tuple[str, list[str]]]:
    """(module, imported names) of every ``iknap_env`` import in ``path``."""
    text = path.read_text(encoding="utf-8")
    out = []
    for m in re.finditer(r"^\s*from (iknap_env[\w.]*) import (\([^)]*\)|[^\n]*)", text, re.M):
        names = [n.strip().split(" as ")[0] for n in m.group(2).strip("()").split(",")]
        out.append((m.group(1), [n.split("#")[0].strip() for n in names if n.strip()]))
    for m in re.finditer(r"^\s*import (iknap_env[\w.]*)", text, re.M):
        out.append((m.group(1), []))
    return out


def _package(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 2 else ""  # iknap_env.sim.layout -> sim; top level -> ""


def test_config_is_the_bottom_layer() -> None:
    """The config reads only the scenario registry (the scenarios' own overrides are the base
    of every config) and the noise-model registry (the names ``sensors.noise_model`` takes),
    and neither imports anything of the env at run time."""
    assert sorted(_imports(PKG / "config.py")) == [
        ("iknap_env", ["scenarios"]), ("iknap_env", ["scenarios"]),
        ("iknap_env.perception", ["noise"])]
    assert not [m for m in _runtime_imports(PKG / "perception" / "noise.py")
                if m.startswith("iknap_env")]
    for path in (PKG / "scenarios").glob("*.py"):
        for module in _runtime_imports(path):
            assert module.startswith("iknap_env.scenarios") or not module.startswith(
                "iknap_env"), (path.name, module)


def _runtime_imports(path: Path) -> list[str]:
    """Modules imported by ``path`` outside ``if TYPE_CHECKING:`` blocks."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    skip = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If)
            and getattr(node.test, "id", "") == "TYPE_CHECKING" for n in ast.walk(node)}
    out = []
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.ImportFrom) and node.module:
            out.append(node.module)
        elif isinstance(node, ast.Import):
            out += [a.name for a in node.names]
    return out


def test_sim_never_imports_perception_or_nav() -> None:
    for path in (PKG / "sim").glob("*.py"):
        for module, _ in _imports(path):
            assert _package(module) not in ("perception", "nav", "comm"), (path.name, module)
            assert module not in ("iknap_env.simulation", "iknap_env.env"), (path.name, module)


def test_no_private_name_crosses_a_package() -> None:
    for path in PKG.rglob("*.py"):
        here = path.relative_to(PKG).parts
        here_pkg = here[0] if len(here) > 1 else ""
        for module, names in _imports(path):
            if _package(module) == here_pkg:
                continue
            private = [n for n in names if n.startswith("_") and not n.startswith("__")]
            assert not private, f"{path.relative_to(ROOT)} imports {private} from {module}"


def test_paths_and_pure_pursuit_live_in_nav() -> None:
    from iknap_env.nav import paths
    from iknap_env.sim import robots

    assert hasattr(paths, "Paths") and hasattr(paths, "pure_pursuit")
    assert not hasattr(robots, "Paths") and not hasattr(robots, "pure_pursuit")


def test_the_gaussian_math_is_apart_from_the_store() -> None:
    from iknap_env.perception import belief, gaussian

    assert belief.gaussian_fuse is gaussian.gaussian_fuse  # one copy, re-exported
    assert gaussian.pos_sigma.__module__ == "iknap_env.perception.gaussian"
    assert not any(name == "Beliefs" for name in dir(gaussian))


# ------------------------------------------------------------------ the three packages
#: the installed name of each package folder (pyproject [tool.setuptools.package-dir])
PACKAGES = {"iknap_env": ROOT / "iknap_env", "iknap_policies": ROOT / "policies",
            "iknap_bench": ROOT / "benchmarks"}


def _lint_imports(cwd: Path) -> subprocess.CompletedProcess[str]:
    """import-linter's contracts of ``pyproject.toml`` on the packages importable from ``cwd``
    (first on the path)."""
    pytest.importorskip("importlinter", reason="import-linter comes with the dev extra")
    code = ("import sys; from importlinter.cli import lint_imports; "
            f"sys.exit(lint_imports(config_filename={str(ROOT / 'pyproject.toml')!r}))")
    env = {**os.environ, "PYTHONPATH": str(cwd)}
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, text=True,
                          capture_output=True, timeout=120)


def test_the_import_contracts_hold() -> None:
    """iknap_bench above iknap_policies above iknap_env: no module imports a higher layer."""
    proc = _lint_imports(ROOT)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "1 kept, 0 broken" in proc.stdout, proc.stdout


def test_the_import_contracts_catch_an_upward_import(tmp_path: Path) -> None:
    for pkg in PACKAGES:
        (tmp_path / pkg).mkdir()
        (tmp_path / pkg / "__init__.py").write_text("")
    (tmp_path / "iknap_env" / "trainer.py").write_text("import iknap_policies.tool\n")
    (tmp_path / "iknap_policies" / "tool.py").write_text("from iknap_bench import x  # noqa\n")
    proc = _lint_imports(tmp_path)
    assert proc.returncode != 0, proc.stdout
    assert "iknap_env.trainer -> iknap_policies.tool" in proc.stdout, proc.stdout
    assert "iknap_policies.tool -> iknap_bench" in proc.stdout, proc.stdout


def _parsed() -> dict[str, ast.Module]:
    out = {}
    for pkg, folder in PACKAGES.items():
        for path in folder.rglob("*.py"):
            out[f"{pkg}/{path.relative_to(folder).as_posix()}"] = ast.parse(
                path.read_text(encoding="utf-8"))
    return out


#: the public API of a NamedTuple, underscored so as not to clash with field names
NAMEDTUPLE_API = {"_fields", "_field_defaults", "_make", "_replace", "_asdict"}


def _private(name: str) -> bool:
    return any(p.startswith("_") and not p.startswith("__") and p not in NAMEDTUPLE_API
               for p in name.split("."))


def test_no_private_name_is_imported_from_another_package() -> None:
    """No module takes a private name (or a name from a private module) of another of the
    three packages: ``from iknap_env.x import _y``, ``from iknap_env._x import y`` and
    ``import iknap_env.x as m; m._y`` alike."""
    found = []
    for where, tree in _parsed().items():
        here = where.split("/")[0]
        others: dict[str, str] = {}  # local name -> module of another package
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                top = node.module.split(".")[0]
                if top in PACKAGES and top != here:
                    found += [f"{where}: from {node.module} import {a.name}" for a in node.names
                              if _private(a.name) or _private(node.module)]
                    others.update({a.asname or a.name: node.module for a in node.names})
            elif isinstance(node, ast.Import):
                for a in node.names:
                    top = a.name.split(".")[0]
                    if top in PACKAGES and top != here:
                        if _private(a.name) and a.asname:
                            found.append(f"{where}: import {a.name}")
                        others[a.asname or top] = a.name
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and _private(node.attr)
                    and ast.unparse(node.value).split(".")[0] in others):
                found.append(f"{where}:{node.lineno}: {ast.unparse(node)}")
    assert not found, found


def test_the_env_names_no_package_above_it() -> None:
    """The env finds nothing of iknap_policies or iknap_bench by name either (no
    ``find_spec("iknap_policies")``): a package above registers what the env must know."""
    named = [f"{where}:{node.lineno}" for where, tree in _parsed().items()
             if where.startswith("iknap_env/") for node in ast.walk(tree)
             if isinstance(node, ast.Constant) and isinstance(node.value, str)
             and node.value.split(".")[0] in ("iknap_policies", "iknap_bench")]
    assert not named, named
