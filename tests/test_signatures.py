"""No function in the three packages takes more than 12 parameters.

Long positional lists let a swapped pair of same-shaped arrays pass silently; kernels take their
inputs grouped in NamedTuples instead. The walk reads the source by AST, so numba kernels are
counted as written, and ``self``/``cls`` of methods are not counted.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("iknap_env", "policies", "benchmarks")
MAX_PARAMETERS = 12

# Functions that still take more; each entry names why it is allowed for now.
EXEMPT: dict[tuple[str, str], str] = {}


def _count(node: ast.FunctionDef | ast.AsyncFunctionDef, in_class: bool) -> int:
    args = node.args
    names = [a.arg for a in (*args.posonlyargs, *args.args)]
    n = len(names) + len(args.kwonlyargs)
    n += (args.vararg is not None) + (args.kwarg is not None)
    is_static = any(
        isinstance(d, ast.Name) and d.id == "staticmethod" for d in node.decorator_list
    )
    if in_class and not is_static and names and names[0] in ("self", "cls"):
        n -= 1
    return n


def long_signatures(source: str, filename: str) -> list[tuple[str, str, int]]:
    """(file, function, count) for every function in ``source`` above the limit."""
    found: list[tuple[str, str, int]] = []

    def visit(node: ast.AST, in_class: bool, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.ClassDef):
                visit(child, True, f"{prefix}{child.name}.")
            elif isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = _count(child, in_class)
                if n > MAX_PARAMETERS:
                    found.append((filename, f"{prefix}{child.name}", n))
                visit(child, False, f"{prefix}{child.name}.")
            else:
                visit(child, in_class, prefix)

    visit(ast.parse(source, filename=filename), False, "")
    return found


def _package_files() -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))


def test_no_function_takes_more_than_twelve_parameters() -> None:
    offenders = []
    for path in _package_files():
        rel = path.relative_to(ROOT).as_posix()
        for file, func, n in long_signatures(path.read_text(encoding="utf-8"), rel):
            if (file, func) not in EXEMPT:
                offenders.append(f"{file}: {func} takes {n} parameters")
    assert not offenders, (
        f"functions over {MAX_PARAMETERS} parameters (group them in a NamedTuple):\n"
        + "\n".join(offenders)
    )


def test_exemptions_are_still_needed() -> None:
    current = {
        (file, func)
        for path in _package_files()
        for file, func, _ in long_signatures(
            path.read_text(encoding="utf-8"), path.relative_to(ROOT).as_posix()
        )
    }
    stale = sorted(set(EXEMPT) - current)
    assert not stale, f"exempt functions no longer over the limit, remove them: {stale}"


def test_the_walk_covers_the_packages() -> None:
    files = {p.relative_to(ROOT).as_posix() for p in _package_files()}
    assert "iknap_env/nav/control.py" in files
    assert "policies/iknap.py" in files
    assert "benchmarks/run.py" in files


@pytest.mark.parametrize(
    ("source", "expected"),
    [
        ("def f(a, b, c, d, e, f, g, h, i, j, k, l, m):\n    pass\n", [("x.py", "f", 13)]),
        ("def f(a, b, c, d, e, f, g, h, i, j, k, l):\n    pass\n", []),
        ("def f(a, b, c, d, e, f, g, h, i, j, k, *, l, m):\n    pass\n", [("x.py", "f", 13)]),
        ("def f(a, b, c, d, e, f, g, h, i, j, k, *args, **kw):\n    pass\n", [("x.py", "f", 13)]),
        (
            "class C:\n    def m(self, a, b, c, d, e, f, g, h, i, j, k, l):\n        pass\n",
            [],
        ),
        (
            "class C:\n    @staticmethod\n"
            "    def m(self, a, b, c, d, e, f, g, h, i, j, k, l):\n        pass\n",
            [("x.py", "C.m", 13)],
        ),
        (
            "def outer():\n    def inner(a, b, c, d, e, f, g, h, i, j, k, l, m):\n"
            "        pass\n",
            [("x.py", "outer.inner", 13)],
        ),
    ],
)
def test_the_walk_counts_parameters(source: str, expected: list[tuple[str, str, int]]) -> None:
    assert long_signatures(source, "x.py") == expected


def _namedtuple_classes(trees: list[ast.Module]) -> set[str]:
    return {node.name for tree in trees for node in ast.walk(tree)
            if isinstance(node, ast.ClassDef)
            and any(isinstance(b, ast.Name) and b.id == "NamedTuple" for b in node.bases)}


def positional_unpacks(tree: ast.Module, groups: set[str]) -> list[tuple[str, str]]:
    """(kernel, parameter) for every numba kernel that unpacks a NamedTuple parameter by
    position (``a, b = params``): a kernel reads a group by field name, so the order of the
    fields lives in the class alone."""
    found = []
    for fn in ast.walk(tree):
        if not isinstance(fn, ast.FunctionDef):
            continue
        if not any("njit" in ast.unparse(d) for d in fn.decorator_list):
            continue
        typed = {a.arg for a in (*fn.args.posonlyargs, *fn.args.args, *fn.args.kwonlyargs)
                 if isinstance(a.annotation, ast.Name) and a.annotation.id in groups}
        for node in ast.walk(fn):
            if (isinstance(node, ast.Assign) and isinstance(node.value, ast.Name)
                    and node.value.id in typed
                    and any(isinstance(t, ast.Tuple) for t in node.targets)):
                found.append((fn.name, node.value.id))
    return found


def test_kernels_read_their_parameter_groups_by_field_name() -> None:
    trees = {p.relative_to(ROOT).as_posix(): ast.parse(p.read_text(encoding="utf-8"))
             for p in _package_files()}
    groups = _namedtuple_classes(list(trees.values()))
    assert {"AvoidanceParams", "ControlParams", "Obstacles", "OrcaParams"} <= groups
    offenders = [f"{file}: {fn} unpacks {param} by position"
                 for file, tree in trees.items() for fn, param in positional_unpacks(tree, groups)]
    assert not offenders, "\n".join(offenders)


def test_a_positional_unpack_is_found() -> None:
    source = ("@numba.njit(cache=True)\ndef k(p: Params, x: float) -> float:\n"
              "    a, b = p\n    return a + b + x\n")
    assert positional_unpacks(ast.parse(source), {"Params"}) == [("k", "p")]
    by_name = source.replace("    a, b = p\n", "    a, b = p.a, p.b\n")
    assert positional_unpacks(ast.parse(by_name), {"Params"}) == []
