"""Default paths: a toy ``mecanum-tune`` run with every default writes only under the git-ignored
``runs/tune/`` of the current folder and changes no tracked file.

The run happens in a fresh commit of this checkout's tracked files (the current folder, as a user
would run it), with the code imported from this checkout (so a path computed from ``__file__``
would write into this checkout, which is checked too).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from baselines.gains import SHIPPED_TUNED_GAINS

ROOT = Path(__file__).resolve().parent.parent


def _git(cwd: Path, *args: str) -> str:
    return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, check=True).stdout


def _state(root: Path) -> tuple[str, str]:
    """This checkout's status and the hash of every modified tracked file (it may be dirty already)."""
    status = _git(root, "status", "--porcelain", "--untracked-files=no")
    h = hashlib.sha256(_git(root, "diff", "--binary").encode())
    return status, h.hexdigest()


def test_a_tiny_run_with_default_paths_changes_no_tracked_file(tmp_path):
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("needs a git checkout")
    copy = tmp_path / "checkout"
    for name in _git(ROOT, "ls-files", "-z").split("\0"):
        src = ROOT / name
        if name and src.is_file():
            (copy / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, copy / name)
    _git(copy, "init", "-q")
    _git(copy, "add", "-A")
    _git(copy, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "checkout")
    shipped = SHIPPED_TUNED_GAINS.read_bytes()
    before = _state(ROOT)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop("MECANUM_TUNE_STORAGE", None)
    run = subprocess.run([sys.executable, "-P", "-m", "tuning",  # -P: the code of this checkout
                          "--controller", "ipd", "--trials", "2", "--batch", "2",
                          "--episodes", "1", "--duration", "0.3", "--report-every", "0.1", "--holdout-episodes", "1",
                          "--top", "1", "--no-progress"], cwd=copy, env=env, capture_output=True, text=True,
                         timeout=300, check=False)
    assert run.returncode == 0, run.stderr
    assert _git(copy, "status", "--porcelain") == ""  # nothing tracked changed, nothing unignored added
    out = copy / "runs" / "tune"
    assert json.loads((out / "tuned_gains.json").read_text())["controllers"]["ipd"]["study"]["storage"] == \
        "sqlite:///runs/tune/studies/mecanum.db"
    assert (out / "studies" / "mecanum.db").is_file() and (out / "plots" / "ipd" / "history.png").is_file()
    assert _state(ROOT) == before and SHIPPED_TUNED_GAINS.read_bytes() == shipped
