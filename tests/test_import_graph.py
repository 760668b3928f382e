"""Dependencies point one way: mecanum_env <- baselines <- tuning, train; and no module imports itself back.

The graph is read statically with ``ast`` from every ``.py`` file of the four packages, imports inside
functions included (a lazy import is still a dependency), relative imports resolved; ``from pkg
import name`` counts as an import of the submodule ``pkg.name`` where that is a module, else of ``pkg``.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("mecanum_env", "baselines", "tuning", "train")
#: What each package may import of the others.
ALLOWED: dict[str, set[str]] = {"mecanum_env": set(), "baselines": {"mecanum_env"},
                                "tuning": {"mecanum_env", "baselines"}, "train": {"mecanum_env", "baselines"}}


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph(root: Path = ROOT, packages: tuple[str, ...] = PACKAGES) -> dict[str, set[str]]:
    """``module -> modules of the packages it imports`` (anywhere in the file)."""
    files = {_module_name(p, root): p for pkg in packages if (root / pkg).is_dir()
             for p in sorted((root / pkg).rglob("*.py"))}

    def resolve(name: str) -> str | None:
        while name and name not in files:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {}
    for mod, path in files.items():
        package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        targets: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parent = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(parent + ([base] if base else []))
                names = [f"{base}.{a.name}" for a in node.names]
            for name in names:
                if name.split(".")[0] in packages and (target := resolve(name)) and target != mod:
                    targets.add(target)
        graph[mod] = targets
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def upward_edges(graph: dict[str, set[str]]) -> list[str]:
    """Every import from a package to one it may not import (see :data:`ALLOWED`)."""
    return sorted(f"{m} -> {t}" for m, ts in graph.items() for t in ts
                  if t.split(".")[0] != m.split(".")[0] and t.split(".")[0] not in ALLOWED[m.split(".")[0]])


def test_dependencies_point_one_way():
    bad = upward_edges(import_graph())
    assert not bad, "imports against the layering mecanum_env <- baselines <- tuning, train:\n" + "\n".join(bad)


def test_no_import_cycles():
    found = cycles(import_graph())
    assert not found, "import cycles:\n" + "\n".join(" <-> ".join(c) for c in found)


def test_the_graph_sees_lazy_relative_and_from_imports(tmp_path):
    """The checker itself: a function-level import, a relative import and a cycle are all found."""
    for pkg, files in {"mecanum_env": {"__init__.py": "", "a.py": "def f():\n    from baselines import b\n"},
                       "baselines": {"__init__.py": "", "b.py": "from .c import x\n",
                                     "c.py": "def g():\n    from . import b\n"},
                       "tuning": {"__init__.py": ""}, "train": {"__init__.py": "import tuning\n"}}.items():
        (tmp_path / pkg).mkdir()
        for name, text in files.items():
            (tmp_path / pkg / name).write_text(text)
    g = import_graph(tmp_path)
    assert g["mecanum_env.a"] == {"baselines.b"} and g["baselines.b"] == {"baselines.c"}
    assert upward_edges(g) == ["mecanum_env.a -> baselines.b", "train -> tuning"]
    assert cycles(g) == [["baselines.b", "baselines.c"]]


@pytest.mark.parametrize("pkg", PACKAGES)
def test_every_package_is_in_the_graph(pkg):
    assert any(m == pkg or m.startswith(pkg + ".") for m in import_graph())
