"""Import boundaries.

Model-free means model-free: iPD, iPDSMC, the LESO and the allocation never touch the plant's physics.
Dependencies point one way: mecanum_env <- baselines <- tuning, train, and no module imports itself
back. The graph is read statically with ``ast`` from every ``.py`` file of the four packages, imports
inside functions included (a lazy import is still a dependency), relative imports resolved; ``from
pkg import name`` counts as an import of the submodule ``pkg.name`` where that is a module, else of
``pkg``.
"""

import ast
import inspect
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MODEL_FREE = ("baselines/controllers.py", "baselines/control_laws.py", "baselines/observer.py", "baselines/allocation.py",
              "baselines/boost.py")
# mecanum_env.jit is the project's numba decorator (how kernels are compiled, no physics)
ALLOWED_PROJECT = {"mecanum_env.observation", "mecanum_env.kinematics", "mecanum_env.jit", "baselines.controllers", "baselines.control_laws", "baselines.boost",
                   "baselines.observer", "baselines.allocation"}
# numba is a compiler, not physics: the control laws are compiled kernels of their own
ALLOWED_THIRD_PARTY = {"numpy", "numba"}


def _imports(path: Path, package: str | None = None) -> list[str]:
    """Every module a file imports, anywhere in it (relative imports resolved), as dotted names."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    if package is None:
        package = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parent + ([base] if base else []))
            # `from pkg import name` may import the submodule pkg.name
            names += [f"{base}.{a.name}" if base in ("mecanum_env", "baselines") else base for a in node.names]
        elif isinstance(node, ast.Call) and isinstance(node.func, (ast.Name, ast.Attribute)):
            fn = node.func.id if isinstance(node.func, ast.Name) else node.func.attr
            if fn in ("__import__", "import_module"):
                names.append("<dynamic import>")
    return names


@pytest.mark.parametrize("rel", MODEL_FREE)
def test_model_free_modules_import_no_physics(rel):
    bad = []
    for name in _imports(ROOT / rel):
        top = name.split(".")[0]
        if top in ("mecanum_env", "baselines"):
            if name not in ALLOWED_PROJECT:
                bad.append(name)
        elif top in sys.stdlib_module_names and top not in ("importlib",):
            continue
        elif top not in ALLOWED_THIRD_PARTY:
            bad.append(name)
    assert not bad, f"{rel} imports {bad}; model-free code may import only {sorted(ALLOWED_PROJECT)} and {sorted(ALLOWED_THIRD_PARTY)}"


def test_the_checker_sees_forbidden_imports(tmp_path):
    """The static check would catch the ways a physics import can be written."""
    probe = tmp_path / "probe.py"
    probe.write_text("from mecanum_env import RobotParams\nfrom .model_based import ClassicalSMC\n"
                     "def f():\n    import mecanum_env.dynamics\n    __import__('x')\n", encoding="utf-8")
    names = _imports(probe, package="baselines")
    assert {"mecanum_env.RobotParams", "baselines.model_based", "mecanum_env.dynamics", "<dynamic import>"} <= set(names)


_RUNTIME_PROBE = r"""
import importlib.abc, sys, types
from pathlib import Path
root = Path(sys.argv[1])
# load mecanum_env.observation without mecanum_env/__init__ (which pulls the whole plant in)
stub = types.ModuleType("mecanum_env")
stub.__path__ = [str(root / "mecanum_env")]
sys.modules["mecanum_env"] = stub
FORBIDDEN = ("mecanum_env.params", "mecanum_env.dynamics", "mecanum_env.integrator", "mecanum_env.core",
             "mecanum_env.batch", "mecanum_env.scenarios", "mecanum_env.references", "mecanum_env.disturbances",
             "mecanum_env.env", "mecanum_env.vector_env", "baselines.model_based", "baselines.policies",
             "gymnasium")  # numba is allowed: a compiler, not physics
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name in FORBIDDEN or name.startswith(tuple(f + "." for f in FORBIDDEN)):
            raise ImportError(f"model-free code imported {name}")
        return None
sys.meta_path.insert(0, Block())
sys.path.insert(0, str(root))
import numpy as np
from baselines.controllers import IPD, IPDSMC
from baselines.observer import LESO
from baselines.allocation import Geometry
obs = np.zeros((2, 19)); obs[:, 6:9] = [0.0, 0.6, 0.0]; obs[:, 9:12] = [0.12, 0.0, 0.12]
for ctrl in (IPD(kp=9, kd=6, omega0=100, alpha=1.2, geometry=Geometry()),
             IPDSMC(lam=3, k1=0.8, k2=0.8, gamma=2, beta=0.6, omega0=100, alpha=1.2)):
    for _ in range(3):
        tau = ctrl(obs)
    assert np.all(np.isfinite(tau))
print("ok", sorted(m for m in sys.modules if m.startswith(("mecanum_env", "baselines"))))
"""


def test_model_free_controllers_run_with_the_physics_unimportable():
    out = subprocess.run([sys.executable, "-c", _RUNTIME_PROBE, str(ROOT)], capture_output=True, text=True,
                         timeout=120, check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("ok")
    assert "mecanum_env.observation" in out.stdout and "mecanum_env.kinematics" in out.stdout


def test_only_the_model_based_controllers_take_a_model():
    from baselines.controllers import IPD, IPDSMC
    from baselines.model_based import ClassicalSMC, ComputedTorque

    for cls in (IPD, IPDSMC):
        assert "model" not in inspect.signature(cls).parameters
    for cls in (ClassicalSMC, ComputedTorque):
        assert inspect.signature(cls).parameters["model"].kind is inspect.Parameter.KEYWORD_ONLY


# ------------------------------------------------------------------ the package graph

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
