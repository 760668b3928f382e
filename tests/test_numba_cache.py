"""The project's numba cache: keyed on each module's own sources, in its own folder, numba's settings left alone."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from mecanum_env import _numba_cache as C

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("mecanum_env", "baselines")


def _copy_tree(dest: Path) -> None:
    for pkg in PACKAGES:
        shutil.copytree(ROOT / pkg, dest / pkg, ignore=shutil.ignore_patterns("__pycache__"))


def _kernel_modules(root: Path) -> list[Path]:
    """The project's modules that compile functions (they import the project's decorator)."""
    return [p for pkg in PACKAGES for p in sorted((root / pkg).rglob("*.py"))
            if re.search(r"\bjit import\b", p.read_text(encoding="utf-8")) and p.name != "jit.py"]


def _append(path: Path, text: str = "\n# an edit\n") -> None:
    path.write_text(path.read_text(encoding="utf-8") + text, encoding="utf-8")


def test_the_key_follows_a_module_s_own_sources_only(tmp_path: Path) -> None:
    _copy_tree(tmp_path)
    modules = _kernel_modules(tmp_path)
    assert len(modules) >= 10
    keys = {m: C.source_digest(m, variant="tuned") for m in modules}
    assert C.source_digest(modules[0], variant="tuned") == keys[modules[0]]  # deterministic
    assert C.source_digest(modules[0], variant="stock") != keys[modules[0]]  # the pipeline is part of it
    # an edit of a file no kernel imports (a report) keeps every key
    _append(tmp_path / "baselines" / "paper" / "report.py")
    assert {m: C.source_digest(m, variant="tuned") for m in modules} == keys
    # an edit of a file that kernels import (numba's own key, the defining file, would not see it) changes theirs
    vmath = tmp_path / "mecanum_env" / "vmath.py"
    core = tmp_path / "mecanum_env" / "core.py"
    assert vmath in C.sources(core)
    _append(vmath)
    after = {m: C.source_digest(m, variant="tuned") for m in modules}
    assert after[core] != keys[core] and after[vmath] != keys[vmath]
    untouched = [m for m in modules if vmath not in C.sources(m)]
    assert untouched and all(after[m] == keys[m] for m in untouched)
    # the compiler layer is part of every key
    assert all(tmp_path / "mecanum_env" / "_jit_tuned.py" in C.sources(m) for m in modules)


def test_sources_follow_module_level_imports_of_the_project_only(tmp_path: Path) -> None:
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("from .names import N\n")
    (pkg / "names.py").write_text("N = 3\n")
    (pkg / "sub.py").write_text("X = 1\n")
    (pkg / "lazy.py").write_text("Y = 2\n")
    (pkg / "kern.py").write_text("import numpy as np\nfrom . import sub\nfrom pkg import N\n"
                                 "try:\n    from .names import N as M\nexcept ImportError:\n    pass\n"
                                 "def f():\n    from . import lazy\n")
    got = {p.relative_to(tmp_path).as_posix() for p in C.sources(pkg / "kern.py")}
    # a submodule imported by name; a name of the package: its __init__ and what that imports; no numpy,
    # no import inside a function (no compiled function can see it)
    assert got == {"pkg/kern.py", "pkg/sub.py", "pkg/__init__.py", "pkg/names.py"}


_CHILD = r"""
import json, sys
import numpy as np
import numba
before = numba.config.CACHE_DIR
from baselines.allocation import allocate_rows
out = np.zeros((3, 4))
allocate_rows(np.ones((3, 3)), np.zeros(3), 0.3, out)
s = allocate_rows.stats
print(json.dumps({"hits": sum(s.cache_hits.values()), "misses": sum(s.cache_misses.values()),
                  "path": s.cache_path, "numba_dir": numba.config.CACHE_DIR, "before": before}))
"""


def _run(tree: Path, cache: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree), "NUMBA_CACHE_DIR": str(cache)}
    env.pop("MECANUM_JIT", None)
    out = subprocess.run([sys.executable, "-c", _CHILD], env=env, cwd=tree, capture_output=True, text=True,
                         timeout=300, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(C.UNAVAILABLE is not None, reason="the project's functions are compiled uncached here")
def test_an_unrelated_edit_keeps_the_cache_and_a_kernel_source_edit_starts_a_new_one(tmp_path: Path) -> None:
    tree, cache = tmp_path / "tree", tmp_path / "cache"
    _copy_tree(tree)
    first = _run(tree, cache)
    assert (first["hits"], first["misses"]) == (0, 1)
    # in the user's NUMBA_CACHE_DIR, in the folder of the module and its key; numba's setting untouched
    assert Path(first["path"]).parent == cache
    assert Path(first["path"]).name == f"baselines.allocation-{C.source_digest(tree / 'baselines/allocation.py', variant='tuned')}"
    assert first["numba_dir"] == first["before"] == str(cache)
    _append(tree / "baselines" / "paper" / "report.py")
    _append(tree / "mecanum_env" / "scenarios.py")
    second = _run(tree, cache)
    assert (second["hits"], second["misses"], second["path"]) == (1, 0, first["path"])
    _append(tree / "mecanum_env" / "kinematics.py")  # imported by baselines/allocation.py
    third = _run(tree, cache)
    assert (third["hits"], third["misses"]) == (0, 1) and third["path"] != first["path"]


_USER = r"""
import json, sys
sys.path.insert(0, sys.argv[1])
if sys.argv[2] == "1":
    import mecanum_env  # noqa: F401
    import baselines.allocation  # noqa: F401
import numba
import user_code
user_code.f(2.0)
print(json.dumps({"dir": numba.config.CACHE_DIR, "path": user_code.f.stats.cache_path}))
"""


@pytest.mark.parametrize("numba_cache_dir", [False, True])
def test_a_user_s_cached_function_is_cached_where_numba_puts_it(tmp_path: Path, numba_cache_dir: bool) -> None:
    """Importing the project changes neither numba's CACHE_DIR nor where a user's ``cache=True`` function goes
    (beside its source in __pycache__, or under the user's NUMBA_CACHE_DIR)."""
    code = tmp_path / "code"
    code.mkdir()
    (code / "user_code.py").write_text("import numba\n\n@numba.njit(cache=True)\ndef f(x):\n    return x * 2.0\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("NUMBA_CACHE_DIR", None)
    if numba_cache_dir:
        env["NUMBA_CACHE_DIR"] = str(tmp_path / "user-cache")
    runs = {}
    for with_project in ("0", "1"):
        out = subprocess.run([sys.executable, "-c", _USER, str(code), with_project], env=env, capture_output=True,
                             text=True, timeout=300, check=True)
        runs[with_project] = json.loads(out.stdout.strip().splitlines()[-1])
    assert runs["1"] == runs["0"]
    files = sorted(p.name for p in Path(runs["1"]["path"]).glob("user_code.f-*.nbi"))
    assert len(files) == 1
    if numba_cache_dir:
        assert runs["1"]["dir"] == str(tmp_path / "user-cache")
        assert Path(runs["1"]["path"]).is_relative_to(tmp_path / "user-cache")
    else:
        assert runs["1"]["dir"] == "" and Path(runs["1"]["path"]) == code / "__pycache__"


def test_the_base_folder_is_numba_cache_dir_or_the_user_cache(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "a"))
    assert C.base_dir() == tmp_path / "a"
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert C.base_dir() == tmp_path / "xdg" / "mecanum-track" / "numba"


def test_outside_the_tested_numba_the_functions_compile_uncached(tmp_path: Path) -> None:
    code = ("import numba; numba.__version__ = '0.99.0'\n"
            "from mecanum_env import jit, _numba_cache\n"
            "assert jit.PIPELINE == 'stock' and 'outside the tested range' in jit.STOCK_REASON\n"
            "assert 'outside the tested range' in _numba_cache.UNAVAILABLE\n"
            "from baselines.allocation import allocate_rows\n"
            "import numpy as np; out = np.zeros((1, 4)); allocate_rows(np.ones((1, 3)), np.zeros(1), 0.3, out)\n"
            "assert allocate_rows.stats.cache_path is None\n"
            "print(out.tolist())\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "NUMBA_CACHE_DIR": str(tmp_path / "c")}
    env.pop("MECANUM_JIT", None)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert not (tmp_path / "c").exists() or not any((tmp_path / "c").rglob("*.nbi"))


def test_every_compiled_function_of_the_project_goes_through_its_decorator() -> None:
    """A function compiled by ``numba.njit`` directly would be cached under numba's own key (its file only),
    where a change of another file goes unseen: the project compiles through ``mecanum_env.jit.kernel``."""
    layer = {ROOT / "mecanum_env" / "jit.py", ROOT / "mecanum_env" / "_jit_tuned.py"}
    direct = [f"{p.relative_to(ROOT)}:{i}" for pkg in ("mecanum_env", "baselines", "tuning", "train")
              for p in sorted((ROOT / pkg).rglob("*.py")) if p not in layer
              for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
              if re.search(r"\b(njit|jit|generated_jit)\(", line) and not line.lstrip().startswith("#")]
    assert not direct, f"compiled with numba directly: {direct}"
