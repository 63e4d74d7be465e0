"""The package's shape: one import root, stages that import in one direction, no import cycles.

The import graph is read from the source (every ``import`` statement, those inside functions
included), so a cycle hidden behind a function-level import is found too.
"""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
# where each installed sub-package's files live in the repository (pyproject.toml's package-dir)
FOLDERS = {"gtpmip": "gtpmip", "gtpmip.dsl": "dsl", "gtpmip.hfg": "hfg", "gtpmip.solve": "solve",
           "gtpmip.robots": "robots", "gtpmip.examples": "examples"}
# what each stage may import of this package (itself always); DESIGN.md's "data flows one way".  Two
# edges go by name: Problem.solve calls the solver (imported when called), and the encoder writes its
# constraints in SCIP's vocabulary, which the backend's one pyscipopt module holds.
STAGE_IMPORTS = {
    "gtpmip.dsl": {"gtpmip.logs"},
    "gtpmip.dsl.model": {"gtpmip.logs", "gtpmip.dsl", "gtpmip.solve"},
    "gtpmip.hfg": {"gtpmip.dsl", "gtpmip.logs"},
    "gtpmip.solve.plan": {"gtpmip.dsl", "gtpmip.hfg", "gtpmip.logs", "gtpmip.solve.options", "gtpmip.solve.status"},
    "gtpmip.solve.model": {"gtpmip.dsl", "gtpmip.hfg", "gtpmip.logs", "gtpmip.solve.options", "gtpmip.solve.status",
                           "gtpmip.solve.plan", "gtpmip.solve.backend.scip"},
    "gtpmip.solve.backend": {"gtpmip.dsl", "gtpmip.hfg", "gtpmip.logs", "gtpmip.solve.options", "gtpmip.solve.status",
                             "gtpmip.solve.plan", "gtpmip.solve.model"},
    "gtpmip.solve.bounds": {"gtpmip.dsl", "gtpmip.hfg", "gtpmip.logs", "gtpmip.solve.options", "gtpmip.solve.status",
                            "gtpmip.solve.plan", "gtpmip.solve.model"},
    "gtpmip.solve.strips": {"gtpmip.dsl", "gtpmip.hfg", "gtpmip.logs", "gtpmip.solve.options", "gtpmip.solve.status",
                            "gtpmip.solve.plan", "gtpmip.solve.backend"},
    "gtpmip.solve.policy": {"gtpmip.dsl", "gtpmip.hfg", "gtpmip.logs", "gtpmip.solve"},
    "gtpmip.robots": {"gtpmip.dsl", "gtpmip.hfg", "gtpmip.logs", "gtpmip.solve.plan", "gtpmip.cli.args"},
}


def _modules() -> dict[str, Path]:
    """Every module of the package, by its installed name."""
    found = {}
    for root, folder in FOLDERS.items():
        for path in (REPO / folder).rglob("*.py"):
            parts = list(path.relative_to(REPO / folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            if parts and parts[0] in FOLDERS and root == "gtpmip":  # gtpmip/ holds only the facade and cli
                continue
            found[".".join([root, *parts])] = path
    return found


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The package modules ``name`` imports (the deepest module each import statement names)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")
                base = ".".join(up[:len(up) - node.level + 1] + ([node.module] if node.module else []))
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
        else:
            continue
        for target in targets:
            while target and target not in modules:
                target = target.rpartition(".")[0]
            if target and target != name:
                out.add(target)
    return out


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(name, path, modules) for name, path in modules.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_the_import_graph_has_no_cycles():
    assert _cycles(_graph()) == []


def test_each_stage_imports_only_the_stages_below_it():
    wrong = []
    for name, targets in _graph().items():
        stage = max((s for s in STAGE_IMPORTS if name == s or name.startswith(s + ".")), key=len, default=None)
        if stage is None:
            continue
        allowed = STAGE_IMPORTS[stage] | {stage}
        wrong += [f"{name} imports {t}" for t in sorted(targets)
                  if not any(t == a or t.startswith(a + ".") for a in allowed)]
    assert wrong == []


def test_only_the_backend_imports_pyscipopt():
    importers = sorted(name for name, path in _modules().items()
                       if any(isinstance(n, (ast.Import, ast.ImportFrom)) and "pyscipopt" in (
                           [a.name for a in n.names] if isinstance(n, ast.Import) else [n.module or ""])[0]
                              for n in ast.walk(ast.parse(path.read_text(encoding="utf-8")))))
    assert importers == ["gtpmip.solve.backend.scip"]


def test_nothing_imports_the_folders_as_top_level_packages():
    """``import solve`` would load a second copy of the stage beside ``gtpmip.solve`` (and fails once
    installed): examples, benchmarks and tests import the ``gtpmip`` names only."""
    wrong = []
    for path in [*REPO.glob("*/**/*.py")]:
        if ".git" in path.parts or "build" in path.parts:
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else [])
            wrong += [f"{path.relative_to(REPO)}:{node.lineno}: {n}" for n in names
                      if n.split(".")[0] in ("dsl", "hfg", "solve", "robots", "examples")]
    assert wrong == []


def test_no_script_edits_sys_path():
    edits = [str(p.relative_to(REPO)) for folder in ("examples", "benchmarks", "dsl", "hfg", "solve", "robots",
                                                     "gtpmip")
             for p in (REPO / folder).rglob("*.py") if "sys.path.insert" in p.read_text(encoding="utf-8")]
    assert edits == []


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel ``pip wheel .`` builds from a copy of this checkout's package files (setuptools writes
    its build folder beside the sources; no network: the installed setuptools)."""
    source, out = tmp_path_factory.mktemp("source"), tmp_path_factory.mktemp("wheel")
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, source / name)
    for folder in FOLDERS.values():
        shutil.copytree(REPO / folder, source / folder, ignore=shutil.ignore_patterns("__pycache__"))
    done = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                           "-w", str(out), str(source)], capture_output=True, text=True, check=False,
                          cwd=out)
    if done.returncode != 0:
        pytest.skip(f"pip wheel could not build here: {done.stderr.strip()[-300:]}")
    return next(out.glob("gtpmip-*.whl"))


def test_the_wheel_installs_one_top_level_package_with_every_module(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names}
    assert {t for t in tops if not t.endswith(".dist-info")} == {"gtpmip"}
    expected = {"/".join(name.split(".")) + ("/__init__.py" if path.name == "__init__.py" else ".py")
                for name, path in _modules().items()}
    assert expected - set(names) == set()
    assert "gtpmip/robots/digit/digit.urdf" in names and "gtpmip/robots/digit/stance_regions.json" in names


def test_from_the_wheel_gtpmip_imports_and_the_stage_folders_do_not(wheel, tmp_path):
    """Installed from the wheel alone (its files in a folder of their own, the dependencies those of
    this environment): ``import gtpmip`` works, ``import solve`` (or dsl, hfg, robots) does not."""
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
                   check=True, capture_output=True)
    probe = ("import sys; sys.path.insert(0, sys.argv[1]); import gtpmip; "
             "assert gtpmip.__file__.startswith(sys.argv[1]), gtpmip.__file__; "
             "gtpmip.Domain; gtpmip.solve.plan.plan.Plan; print('ok')\n"
             "import importlib.util as u\n"
             "print([m for m in ('dsl', 'hfg', 'solve', 'robots', 'examples') if u.find_spec(m)])")
    done = subprocess.run([sys.executable, "-I", "-c", probe, str(target)], capture_output=True, text=True,
                          cwd=tmp_path, check=False)
    assert done.stdout.split() == ["ok", "[]"], done.stderr
