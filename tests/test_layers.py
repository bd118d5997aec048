"""The layers of docs/design.md, checked on the source: config at the bottom, sim below perception
and nav, no private names across packages, a renderer that imports no env."""

from __future__ import annotations

import re
from pathlib import Path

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
    of every config), and the scenarios import nothing of the env at run time."""
    assert [m for m, _ in _imports(PKG / "config.py")] == ["iknap_env"] * 2
    assert all(names == ["scenarios"] for _, names in _imports(PKG / "config.py"))
    for path in (PKG / "scenarios").glob("*.py"):
        for module in _runtime_imports(path):
            assert module.startswith("iknap_env.scenarios") or not module.startswith(
                "iknap_env"), (path.name, module)


def _runtime_imports(path: Path) -> list[str]:
    """Modules imported by ``path`` outside ``if TYPE_CHECKING:`` blocks."""
    import ast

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
