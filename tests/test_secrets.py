"""No secret reaches a written file or a log: every copy of a storage URL is masked.

The one masking function is :func:`baselines.io.mask_secrets`; :func:`baselines.io.provenance`
(the ``command`` of every results file: tuned gains, Pareto files, PNG text chunks, benchmark and
training provenance) and :func:`tuning.storage.safe_url` (messages, progress lines, the tuned-gains
file's ``storage``) go through it. The end-to-end test runs ``mecanum-tune`` on a real PostgreSQL
server with a password in the URL (``.ci/run`` starts one and sets MECANUM_PG_URL; it trusts local
connections, so any password is accepted) and searches every file and both output streams.
"""

from __future__ import annotations

import contextlib
import json
import os
import shlex
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from baselines.io import mask_secrets, provenance

ROOT = Path(__file__).resolve().parents[1]
SECRET = "Pw-s3cr3t-9f2c"


@pytest.mark.parametrize("text, shown", [
    ("postgresql://tuner:%s@db.example:5432/mecanum" % SECRET, "postgresql://tuner:***@db.example:5432/mecanum"),
    ("postgresql+psycopg2://tuner:%s@db/x" % SECRET, "postgresql+psycopg2://tuner:***@db/x"),
    ("--storage=mysql://u:%s@h/db" % SECRET, "--storage=mysql://u:***@h/db"),
    ("postgresql://:%s@h/db" % SECRET, "postgresql://:***@h/db"),
    ("postgresql://u:p@%s@h/db" % SECRET, "postgresql://u:***@h/db"),  # an unencoded @ in the password
    ("postgresql://u@h/db?password=%s&sslmode=require" % SECRET, "postgresql://u@h/db?password=***&sslmode=require"),
    ("sqlite:///runs/tune/studies.db", "sqlite:///runs/tune/studies.db"),
    ("user@example.org", "user@example.org"),
])
def test_mask_secrets_hides_every_password_form(text, shown):
    assert mask_secrets(text) == shown
    assert SECRET not in mask_secrets(text)


def test_provenance_masks_the_command_line():
    argv = ["mecanum-tune", "--storage", f"postgresql://tuner:{SECRET}@db.example/mecanum", "--trials", "3"]
    prov = provenance(argv)
    assert prov["command"] == "mecanum-tune --storage 'postgresql://tuner:***@db.example/mecanum' --trials 3"


def test_safe_url_masks_unparsable_and_schemeless_urls():
    from tuning.storage import safe_url

    for url in (f"postgresql://u:{SECRET}@h:5432/db", f"u:{SECRET}@h/db", f"postgresql://u:{SECRET}@[bad/db"):
        assert SECRET not in safe_url(url), url


def _png_text(path: Path) -> str:
    from PIL import Image

    with Image.open(path) as im:
        im.load()
        return " ".join(f"{k}={v}" for k, v in im.text.items())  # tEXt, zTXt and iTXt, decompressed


@pytest.mark.postgres
@pytest.mark.parametrize("objective", ["single", "multi"])
def test_no_file_or_output_of_a_tuning_on_postgresql_holds_its_password(tmp_path, objective):
    from sqlalchemy.engine import make_url

    base = os.environ.get("MECANUM_PG_URL")
    if not base:
        pytest.skip("MECANUM_PG_URL is not set (.ci/run starts a PostgreSQL server and sets it)")
    url = make_url(base).set(password=SECRET).render_as_string(hide_password=False)
    name = f"ci-{uuid.uuid4().hex[:8]}"
    argv = [sys.executable, "-m", "tuning", "--controller", "ipd", "--trials", "2", "--batch", "2", "--storage", url,
            "--study-name", name, "--output", str(tmp_path / "out" / "tuned.json"), "--plots-dir",
            str(tmp_path / "out" / "plots"), "--episodes", "2", "--duration", "0.5", "--report-every", "0.25",
            "--holdout-episodes", "2", "--top", "2", "--verbose",
            *(["--multi-objective"] if objective == "multi" else [])]
    env = {k: v for k, v in os.environ.items() if k != "MECANUM_TUNE_STORAGE"}
    env["PYTHONPATH"] = str(ROOT)
    try:
        proc = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=300, check=False)
        assert proc.returncode == 0, proc.stderr
        assert SECRET not in proc.stdout and SECRET not in proc.stderr
        entry = json.loads((tmp_path / "out" / "tuned.json").read_text())["controllers"]["ipd"]
        masked = shlex.quote(make_url(url).render_as_string(hide_password=True))
        assert f"--storage {masked} " in entry["command"]
        files = [p for p in (tmp_path / "out").rglob("*") if p.is_file()]
        pngs = [p for p in files if p.suffix == ".png"]
        assert pngs and (objective == "single" or any(p.name == "pareto.json" for p in files))
        for p in files:
            assert SECRET.encode() not in p.read_bytes(), p
        for p in pngs:
            text = _png_text(p)
            assert "mecanum-tune" in text and SECRET not in text, p
    finally:
        import optuna

        from tuning.storage import open_storage

        with contextlib.suppress(KeyError):
            optuna.delete_study(study_name=name, storage=open_storage(url))
