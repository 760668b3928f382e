"""SQLite files that cannot hold a study, and what a refused one keeps: each is one line, exit status 2,
before Optuna touches the file (its bytes and journal mode unchanged); and stale-trial recovery that
reports only the trials it failed.
"""

from __future__ import annotations

import random
import sqlite3
import threading
import time
from pathlib import Path

import optuna
import pytest

from tuning.cli import main
from tuning.liveness import OWNER_KEY, owner, recover_stale
from tuning.storage import open_storage

optuna.logging.set_verbosity(optuna.logging.WARNING)

FAST = ["--trials", "1", "--episodes", "1", "--duration", "0.1", "--no-plots", "--no-holdout", "--no-progress"]


def _journal_mode(db: Path) -> str:
    con = sqlite3.connect(str(db))
    try:
        return con.execute("PRAGMA journal_mode").fetchone()[0]
    finally:
        con.close()


def _plain_study_file(db: Path, name: str = "ipdsmc", trials: int = 0) -> None:
    """A study made by Optuna itself (no mecanum-tune signature), in SQLite's default rollback journal."""
    study = optuna.create_study(storage=f"sqlite:///{db}", study_name=name)
    for i in range(trials):
        study.add_trial(optuna.trial.create_trial(params={"x": float(i)}, value=float(i),
                                                  distributions={"x": optuna.distributions.FloatDistribution(0, 99)},
                                                  user_attrs={"pad": "p" * 3000}))
    del study
    assert _journal_mode(db) == "delete"


def _refused(argv: list[str], capsys) -> str:
    rc = main([*argv, *FAST])
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert rc == 2 and len(err) == 1 and "Traceback" not in err[0], err
    assert err[0].startswith("mecanum-tune: error:") and "--storage" in err[0], err
    return err[0]


def test_a_damaged_study_file_is_one_line_and_left_as_it_was(tmp_path, capsys):
    db = tmp_path / "s.db"
    _plain_study_file(db, name="other", trials=40)
    data = bytearray(db.read_bytes())
    pages = len(data) // 4096
    rng = random.Random(0)
    for page in range(pages // 2, pages):  # the trials' pages; the schema (page 1) stays readable
        data[page * 4096 + 8: page * 4096 + 300] = rng.randbytes(292)
    db.write_bytes(bytes(data))
    before = db.read_bytes()
    line = _refused(["--storage", str(db)], capsys)
    assert "damaged" in line or "not a readable SQLite database" in line, line
    assert db.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["s.db"]


def test_a_file_that_is_not_a_database_is_one_line(tmp_path, capsys):
    db = tmp_path / "s.db"
    db.write_bytes(random.Random(1).randbytes(4096))
    before = db.read_bytes()
    assert "not a readable SQLite database" in _refused(["--storage", str(db)], capsys)
    assert db.read_bytes() == before


def test_another_applications_sqlite_file_gets_no_optuna_tables(tmp_path, capsys):
    db = tmp_path / "notes.db"
    con = sqlite3.connect(str(db))
    con.execute("CREATE TABLE notes (body TEXT)")
    con.execute("INSERT INTO notes VALUES ('keep me')")
    con.commit()
    con.close()
    before = db.read_bytes()
    line = _refused(["--storage", str(db)], capsys)
    assert "another application's SQLite database (tables notes)" in line, line
    assert db.read_bytes() == before
    with pytest.raises(Exception, match="another application"):
        open_storage(str(db))


def test_a_refused_plain_optuna_study_keeps_its_journal_mode(tmp_path, capsys):
    db = tmp_path / "plain.db"
    _plain_study_file(db)
    before = db.read_bytes()
    rc = main(["--storage", str(db), *FAST])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "not created by mecanum-tune" in err[0], err
    assert _journal_mode(db) == "delete" and db.read_bytes() == before  # it used to be switched to WAL


def test_an_accepted_study_runs_with_the_write_ahead_log(tmp_path, capsys):
    db = tmp_path / "plain.db"
    _plain_study_file(db, name="someone-elses")  # an Optuna storage with another study: accepted
    assert main(["--storage", str(db), *FAST]) == 0
    assert _journal_mode(db) == "wal"
    fresh = tmp_path / "fresh.db"
    assert main(["--storage", str(fresh), *FAST]) == 0
    assert _journal_mode(fresh) == "wal"


def test_recover_stale_never_reports_a_trial_that_finished_normally(tmp_path):
    """A trial that completes (or is told FAIL by its own worker) while a recovery looks is not 'gone'."""
    storage = open_storage(str(tmp_path / "s.db"), heartbeat=60, grace_period=3600)
    study = optuna.create_study(storage=storage, study_name="race")
    stop = threading.Event()
    told: list[int] = []

    def worker() -> None:
        me = owner()
        i = 0
        while not stop.is_set():
            trial = study.ask()
            trial.set_user_attr(OWNER_KEY, me)
            if i % 3 == 2:
                trial.set_user_attr("over_budget", True)
                study.tell(trial, state=optuna.trial.TrialState.FAIL)
            else:
                study.tell(trial, 1.0)
            i += 1
            told.append(i)

    thread = threading.Thread(target=worker, daemon=True)
    thread.start()
    reported: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while len(told) < 30 and time.monotonic() < deadline:  # recoveries race 30 asks and tells
            reported += recover_stale(study, grace_period=3600)
    finally:
        stop.set()
        thread.join(timeout=30)
    assert len(told) >= 30
    assert reported == []
    # a trial whose owner is really gone is still reported
    dead = study.ask()
    dead.set_user_attr(OWNER_KEY, {**owner(), "start": "0"})  # this pid, another start time: not alive
    assert recover_stale(study, grace_period=3600) == [dead.number]


# ----------------------------------------------------------------------------- the Optuna small ones

def test_optuna_studies_lists_no_signature_and_the_dataframe_names_the_cost(tmp_path):
    """``optuna studies`` shows user attributes: the long signature is a system attribute instead; the
    trials' data frame names the objective by its metric, ``value_cost`` (docs/tuning.md)."""
    import subprocess
    import sys

    db = tmp_path / "s.db"
    assert main(["--storage", str(db), "--trials", "2", "--batch", "2", *FAST[2:]]) == 0
    out = subprocess.run([str(Path(sys.executable).with_name("optuna")), "studies", "--storage", f"sqlite:///{db}"],
                         capture_output=True, text=True, check=True).stdout
    lines = out.strip().splitlines()
    assert "ipdsmc" in out and "user_attrs" not in out and max(map(len, lines)) < 200, out
    study = optuna.load_study(study_name="ipdsmc", storage=f"sqlite:///{db}")
    frame = study.trials_dataframe()
    assert "value_cost" in frame.columns and "value" not in frame.columns


def test_a_study_without_intermediate_values_writes_no_empty_plot(tmp_path, capfd):
    """``--report-every`` equal to ``--duration`` gives no checkpoint: intermediate.png is skipped, said so."""
    pytest.importorskip("matplotlib")
    plots = tmp_path / "plots"
    argv = ["--storage", str(tmp_path / "s.db"), "--trials", "2", "--batch", "2", "--episodes", "1",
            "--duration", "0.1", "--report-every", "0.1", "--no-holdout", "--no-progress", "--plots-dir", str(plots)]
    assert main(argv) == 0  # the plots are drawn in a forked child: its warning is on the process's stderr
    assert "skipped intermediate.png: no trial has intermediate values" in capfd.readouterr().err
    written = sorted(p.name for p in (plots / "ipdsmc").iterdir())
    assert "intermediate.png" not in written and "history.png" in written
