"""Install-safe import names: the project's packages import from any directory, in the editable
install this venv has and in a regular (wheel) install, beside other wheels' top-level folders.

torchrl 0.15's wheel puts a top-level ``benchmarks/`` (no ``__init__.py``) into site-packages;
before the rename, ``from benchmarks import run_episode`` found that folder as a namespace package
from any directory but the repo root. Each subprocess here runs from an empty temporary
directory with stray ``benchmarks/`` and ``policies/`` folders first on ``PYTHONPATH`` (as any
wheel might ship them), besides torchrl's real one where the TorchRL extra is installed.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
SETUPTOOLS = PYPROJECT["tool"]["setuptools"]

#: What a user does first, run in the subprocess: it prints where each package came from. The
#: episode only where the numba cache is warm (a fresh wheel install compiles for ~30 s).
PROBE = """
import importlib.util, json, sys
import iknap_env, iknap_policies, iknap_bench
from iknap_bench import run_episode
from iknap_bench.studies import load_preset
if sys.argv[1] == "episode":
    row = run_episode({"n_robots": 2, "n_humans": 1, "max_time_s": 2.0}, "iknap", 1_000_000)
    assert row["error"] == "", row["error"]
iknap_policies.make("iknap")
load_preset("quick")  # package data
iknap_policies.make("ppo_knapsack")  # the shipped checkpoint: package data too
print(json.dumps({
    "files": {m.__name__: m.__file__ for m in (iknap_env, iknap_policies, iknap_bench)},
    "learned": importlib.util.find_spec("iknap_policies.learned").origin,
    "registry": iknap_policies.available(),
}))
"""


def _folder_of(package: str) -> Path:
    """The repo folder setuptools builds ``package`` from (``[tool.setuptools.package-dir]``)."""
    mapping = SETUPTOOLS.get("package-dir", {})
    parts = package.split(".")
    for k in range(len(parts), 0, -1):
        if ".".join(parts[:k]) in mapping:
            return ROOT / mapping[".".join(parts[:k])] / Path(*parts[k:])
    return ROOT / Path(*parts)


def _stray_folders(tmp_path: Path) -> Path:
    """A directory holding ``benchmarks/`` and ``policies/`` without ``__init__.py``."""
    stray = tmp_path / "stray"
    for name in ("benchmarks", "policies"):
        (stray / name).mkdir(parents=True)
        (stray / name / "not_ours.py").write_text("")
    return stray


def _probe(cwd: Path, pythonpath: list[Path], episode: bool) -> dict:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(map(str, pythonpath)))
    argv = [sys.executable, "-c", PROBE, "episode" if episode else "import"]
    proc = subprocess.run(argv, cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_packages_list_names_every_package_folder() -> None:
    """The explicit ``packages`` list (needed for the name mapping) misses no package folder, so
    a new subpackage cannot silently drop out of wheels."""
    listed = set(SETUPTOOLS["packages"])
    folders = {_folder_of(p).resolve() for p in listed}
    for top in ("iknap_env", "policies", "benchmarks"):
        for init in (ROOT / top).rglob("__init__.py"):
            assert init.parent.resolve() in folders, (
                f"{init.parent.relative_to(ROOT)} is a package folder missing from "
                "[tool.setuptools] packages in pyproject.toml")
    for p in listed:
        folder = _folder_of(p)
        assert (folder / "__init__.py").is_file() or not any(folder.glob("*.py")), (
            f"{p}: {folder} is neither a package nor a data-only folder")
    assert not {"benchmarks", "policies"} & {p.split(".")[0] for p in listed}


@pytest.mark.install
def test_editable_install_imports_from_any_directory(tmp_path: Path) -> None:
    """This venv's install (editable in development, what ``scripts/setup.sh`` makes)."""
    work = tmp_path / "elsewhere"
    work.mkdir()
    out = _probe(work, [_stray_folders(tmp_path)], episode=True)
    for name, file in out["files"].items():
        assert Path(file).resolve().is_relative_to(ROOT), (name, file)
    assert "iknap" in out["registry"]


@pytest.mark.install
def test_torchrl_stray_folder_does_not_shadow() -> None:
    """Where the TorchRL extra is installed, its top-level ``benchmarks`` is what
    ``import benchmarks`` finds; ours is ``iknap_bench``, untouched by it."""
    torchrl = pytest.importorskip("torchrl")
    stray = Path(torchrl.__file__).resolve().parents[1] / "benchmarks"
    if not stray.is_dir():
        pytest.skip(f"this torchrl ({torchrl.__version__}) ships no top-level benchmarks/")
    code = ("import importlib.util as u; s = u.find_spec('benchmarks'); "
            "print(list(s.submodule_search_locations)); import iknap_bench; "
            "print(iknap_bench.__file__)")
    proc = subprocess.run([sys.executable, "-c", code], cwd=stray.parent.parent, text=True,
                          capture_output=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert str(stray) in proc.stdout
    assert Path(proc.stdout.splitlines()[-1]).resolve().is_relative_to(ROOT)


@pytest.mark.install
def test_wheel_install_imports_from_any_directory(tmp_path: Path) -> None:
    """A regular install: build the wheel from a copy of the sources, ``pip install --target``
    it, and import it from elsewhere (the target first on the path, ahead of the editable
    install's finder, which Python asks only after the path)."""
    src = tmp_path / "src"
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.nbi", "*.nbc")
    for name in ("iknap_env", "policies", "benchmarks"):
        shutil.copytree(ROOT / name, src / name, ignore=ignore)
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run([*pip, "wheel", "--no-deps", "--no-build-isolation", "--no-index",
                    "-w", str(tmp_path / "dist"), str(src)], check=True, timeout=300)
    (wheel,) = (tmp_path / "dist").glob("iknap_env-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == {"iknap_env", "iknap_policies", "iknap_bench"}, tops
    assert "iknap_bench/presets/quick.json" in names
    for package, patterns in SETUPTOOLS.get("package-data", {}).items():  # under the new names
        for pattern in patterns:
            for file in _folder_of(package).glob(pattern):
                rel = file.relative_to(_folder_of(package)).as_posix()
                assert f"{package.replace('.', '/')}/{rel}" in names, (package, rel)
    entry_points = next(zipfile.ZipFile(wheel).read(n).decode() for n in names
                        if n.endswith(".dist-info/entry_points.txt"))
    for script, target in PYPROJECT["project"]["scripts"].items():
        assert f"{script} = {target}" in entry_points

    site = tmp_path / "site"
    subprocess.run([*pip, "install", "--no-deps", "--no-index", "--target", str(site),
                    str(wheel)], check=True, timeout=300)
    work = tmp_path / "elsewhere"
    work.mkdir()
    out = _probe(work, [_stray_folders(tmp_path), site], episode=False)
    for name, file in [*out["files"].items(), ("iknap_policies.learned", out["learned"])]:
        assert Path(file).resolve().is_relative_to(site), (name, file)


#: An import, ``-m`` module or dotted reference by a folder's name rather than its installed
#: name (``tests.benchmarks`` and paths like ``benchmarks/run.py`` are fine).
OLD_NAME = re.compile(r"(?<![\w/.\-])(?:benchmarks|policies)\.(?=[A-Za-z_])"
                      r"|(?<![\w.])(?:from|import) (?:benchmarks|policies)\b(?![.\w/])"
                      r"|-m (?:benchmarks|policies)\b")


def test_no_example_uses_the_folder_names() -> None:
    """Code, docs, scripts and messages name the installed packages (``iknap_policies``,
    ``iknap_bench``): the folder names raise the import guard's ImportError."""
    files = subprocess.run(["git", "ls-files", "*.py", "*.md", "*.sh", "*.toml", ".ci/run"],
                           cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    if not files:
        pytest.skip("not a git checkout")
    hits = []
    for name in files:
        path = ROOT / name
        if name == "tests/test_install.py" or not path.is_file():
            continue
        text = path.read_text(encoding="utf-8")
        if name == "docs/install.md":  # the section that quotes the old, failing import
            start = text.index("## Import names")
            text = text[:start] + text[text.index("\n## ", start + 1):]
        hits += [f"{name}: {line.strip()}" for line in text.splitlines() if OLD_NAME.search(line)]
    assert not hits, "old import names (see docs/install.md, Import names):\n" + "\n".join(hits)
