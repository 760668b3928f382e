"""The built wheel carries what the code loads by default, and gives the repository's benchmark rows.

A non-editable install must not depend on the checkout: the shipped tuned gains and models are
package data, found through the package (``baselines.gains``) and its entry points (``train``).
The wheel is built from this tree, installed into a fresh folder, and run from another folder.
"""

from __future__ import annotations

import csv
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
POLICIES = ["iPDSMC (tuned)", "iPDSMC + residual SAC"]


def _bench(cwd: Path, out: Path, env: dict[str, str]) -> list[dict[str, str]]:
    cmd = [sys.executable, "-m", "baselines.benchmark", "--policies", *POLICIES, "--suites", "paper",
           "--seeds", "1", "--duration", "1", "--no-plots", "--no-progress", "--jobs", "1", "--out", str(out)]
    subprocess.run(cmd, cwd=cwd, env=env, check=True, capture_output=True, text=True, timeout=300)
    with open(out / "benchmark.csv", newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    dist = tmp_path_factory.mktemp("dist")
    src = tmp_path_factory.mktemp("src")
    # built from a copy of the tracked files: an in-tree build would leave build/ and an egg-info
    # (whose metadata would shadow the editable install's) in the checkout
    tracked = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, check=True, capture_output=True).stdout
    for rel in filter(None, tracked.decode().split("\0")):
        if (ROOT / rel).is_file():
            (src / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / rel, src / rel)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(dist),
                    str(src)], check=True, capture_output=True, text=True, timeout=300)
    (whl,) = dist.glob("mecanum_track-*.whl")
    return whl


@pytest.mark.e2e
def test_wheel_holds_the_shipped_artifacts_and_entry_points(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    assert "baselines/data/tuned_gains.json" in names
    for stem in ("residual_ppo", "residual_ppo_tuned", "residual_sac", "sac_scratch"):
        assert f"train/models/{stem}.zip" in names and f"train/models/{stem}.json" in names
    (ep,) = [n for n in names if n.endswith(".dist-info/entry_points.txt")]
    text = zipfile.ZipFile(wheel).read(ep).decode()
    assert "[mecanum_track.policies]" in text and "[mecanum_track.model_loaders]" in text


@pytest.mark.e2e
def test_installed_wheel_run_elsewhere_gives_the_repository_rows(wheel: Path, tmp_path: Path) -> None:
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
                   check=True, capture_output=True, text=True, timeout=300)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    # the installed copy first on the path: its modules and its entry points shadow the checkout's
    env_installed = {**os.environ, "PYTHONPATH": str(target), "NUMBA_CACHE_DIR": str(tmp_path / "nbc")}
    probe = subprocess.run([sys.executable, "-c", "import baselines, train; print(baselines.__file__, train.__file__)"],
                           cwd=elsewhere, env=env_installed, check=True, capture_output=True, text=True)
    assert str(ROOT) not in probe.stdout and str(target) in probe.stdout
    installed = _bench(elsewhere, tmp_path / "out-installed", env_installed)
    env_repo = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    repo = _bench(ROOT, tmp_path / "out-repo", env_repo)
    assert {r["policy"] for r in installed} == set(POLICIES)
    assert installed == repo


def test_pyproject_claims_only_the_python_that_ci_tests():
    """.ci/run tests one Python (this one: its make test runs here); pyproject's requires-python admits it
    and no other minor version (it claimed >= 3.10 while tuning needed 3.11's typing.Self)."""
    import re
    import tomllib

    spec = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["requires-python"]
    low, high = re.fullmatch(r">=3\.(\d+),<3\.(\d+)", spec).groups()
    assert (int(low), int(high)) == (sys.version_info.minor, sys.version_info.minor + 1), spec
