"""Study storage: ``--storage`` URLs, their checks, and opening them as an Optuna RDB storage.

- :func:`resolve_storage_url`: the default SQLite file (under ``runs/tune/``), a URL, or a ``.db`` path,
  made absolute (workers may run in another folder).
- :func:`open_storage`: every check before anything is created (a SQLite file's folder must exist and
  be writable; an existing file must be a SQLite database), then Optuna's
  :class:`~optuna.storages.RDBStorage` with heartbeats; a failed open leaves no new file behind.
- :func:`safe_url` / :func:`display_url`: the URL with its password hidden, for messages and files.

Local workers get the URL through the environment variable :data:`STORAGE_ENV`, never on their
command line (which ``ps`` shows to every user).
"""

from __future__ import annotations

import contextlib
import os
import warnings
from pathlib import Path
from typing import Any

import optuna

from baselines.io import path_too_long
from mecanum_env.optional import try_import

from .config import DEFAULT_STORAGE, TuneError, check_output_dir

with try_import("psycopg2", extra="tune") as _psycopg2:
    import psycopg2  # noqa: F401

with try_import("psycopg", extra="tune") as _psycopg:
    import psycopg  # noqa: F401

__all__ = ["ACCEPTED", "STORAGE_ENV", "display_url", "open_storage", "resolve_storage_url", "safe_url",
           "sqlite_path", "use_wal"]

#: Environment variable with the storage URL (read when ``--storage`` is not given; set for local workers).
STORAGE_ENV = "MECANUM_TUNE_STORAGE"
ACCEPTED = ("--storage takes an Optuna RDB storage URL: sqlite:///PATH.db (a local file, the default "
            f"{DEFAULT_STORAGE}), postgresql://USER:PASSWORD@HOST:PORT/DATABASE (many machines), "
            "mysql+pymysql://USER:PASSWORD@HOST/DATABASE; or a path to a .db file")
_BACKENDS = ("sqlite", "postgresql", "mysql", "mariadb", "oracle", "mssql")


def _default_path() -> Path:
    return Path(DEFAULT_STORAGE[len("sqlite:///"):]).resolve()


def resolve_storage_url(url: str | None) -> str:
    """The absolute storage URL to open: the default SQLite file, a URL, or a ``.db``/``.sqlite`` path.

    Raises:
        TuneError: ``url`` is neither a URL nor a database file path.
    """
    if url is None or url == "":
        return "sqlite:///" + str(_default_path())
    if "://" not in url:
        if url.endswith((".db", ".sqlite", ".sqlite3")):
            return "sqlite:///" + str(Path(url).expanduser().resolve())
        raise TuneError(f"bad --storage {safe_url(url)!r}: not a URL. {ACCEPTED}")
    if url.startswith("sqlite:///") and len(url) > len("sqlite:///") and not url.startswith("sqlite:////"):
        rel = url[len("sqlite:///"):]
        if rel != ":memory:" and "?" not in rel:
            return "sqlite:///" + str(Path(rel).expanduser().resolve())
    return url


def safe_url(url: str) -> str:
    """``url`` with any password masked (for messages, progress lines and the tuned-gains file).

    SQLAlchemy's rendering, then :func:`baselines.io.mask_secrets` over it (query parameters, and
    what SQLAlchemy parses differently); an unparsable URL keeps only what follows its last ``@``.
    """
    from baselines.io import mask_secrets

    try:
        from sqlalchemy.engine import make_url

        return mask_secrets(make_url(url).render_as_string(hide_password=True))
    except Exception:  # noqa: BLE001 - unparsable: nothing to hide reliably
        return mask_secrets(url.split("@")[-1] if "@" in url else url)


def display_url(url: str) -> str:
    """The storage URL for a results file: paths under the current folder relative, passwords hidden."""
    path = sqlite_path(url)
    if path is not None:
        with contextlib.suppress(ValueError):
            return "sqlite:///" + path.relative_to(Path.cwd().resolve()).as_posix()
    return safe_url(url)


def sqlite_path(url: str) -> Path | None:
    """The database file of a ``sqlite:///`` URL (None for other backends and unparsable URLs)."""
    try:
        from sqlalchemy.engine import make_url

        parsed = make_url(url)
    except Exception:  # noqa: BLE001
        return None
    if parsed.get_backend_name() != "sqlite" or not parsed.database or parsed.database == ":memory:":
        return None
    return Path(parsed.database).expanduser().resolve()


def _check_sqlite_file(db: Path, shown: str) -> None:
    """Refuse, before anything is created, a SQLite path that cannot hold a study."""
    why = path_too_long(db)
    if why is not None:  # Path.exists would raise OSError: File name too long
        raise TuneError(f"bad --storage {shown[:80]!r}: the database file {why}")
    folder = db.parent
    if db == _default_path():
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise TuneError(f"bad --storage {shown!r}: cannot create its folder {folder} "
                            f"({exc.strerror or exc})") from None
    if not folder.is_dir():
        raise TuneError(f"bad --storage {shown!r}: folder {folder} does not exist (create it first; "
                        "mecanum-tune creates only the default runs/tune/studies)")
    try:
        check_output_dir(folder, name="--storage's folder")
    except TuneError as exc:
        raise TuneError(f"bad --storage {shown!r}: {exc} (SQLite writes a journal beside the database)") from None
    if db.exists():
        if not db.is_file():
            raise TuneError(f"bad --storage {shown!r}: {db} exists and is not a file")
        # No open() of the file here: closing any descriptor of a database drops every POSIX lock this
        # process holds on it (SQLite's locks of an open storage included), which corrupts it. A file
        # that is not a database is refused by SQLite itself below.
        if not os.access(db, os.R_OK | os.W_OK):
            raise TuneError(f"bad --storage {shown!r}: {db} is not readable and writable")
        _check_sqlite_contents(db, shown)


#: Tables every Optuna RDB storage has (a file with tables but not these belongs to another application).
_OPTUNA_TABLES = frozenset({"studies", "version_info"})


def _check_sqlite_contents(db: Path, shown: str) -> None:
    """Refuse, before Optuna touches it, a file that is not a sound SQLite database of Optuna's.

    Through SQLite itself (``sqlite3``, the library SQLAlchemy uses, so this process's locks on the
    file are kept when it closes): the schema must be readable, ``PRAGMA quick_check`` must pass, and
    a file with tables must have Optuna's. A corrupted study file used to be opened and fail at the
    first write (tracebacks, or "a full disk?"), and another application's database silently got
    Optuna's tables.
    """
    import sqlite3

    try:
        con = sqlite3.connect(str(db), timeout=60)
        try:
            tables = {row[0] for row in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
            check = [row[0] for row in con.execute("PRAGMA quick_check(3)")]
        finally:
            con.close()
    except sqlite3.Error as exc:
        raise TuneError(f"bad --storage {shown!r}: {db} is not a readable SQLite database ({exc}); restore it "
                        "from a copy or give another file") from None
    if check != ["ok"]:
        raise TuneError(f"bad --storage {shown!r}: {db} is damaged (SQLite's quick_check: "
                        f"{' '.join('; '.join(map(str, check)).split())[:200]}); restore it from a copy or give another file")
    if tables and not _OPTUNA_TABLES <= tables:
        names = ", ".join(sorted(tables)[:5]) + (", ..." if len(tables) > 5 else "")
        raise TuneError(f"bad --storage {shown!r}: {db} is another application's SQLite database (tables {names}), "
                        "not an Optuna storage; give another file")


def _driver(parsed: Any, shown: str) -> Any:
    """PostgreSQL: SQLAlchemy 2.1 defaults to psycopg 3; use whichever driver is installed."""
    if parsed.drivername != "postgresql":
        return parsed
    for name, found in (("psycopg", _psycopg), ("psycopg2", _psycopg2)):
        if found.is_successful():
            return parsed.set(drivername=f"postgresql+{name}")
    raise TuneError(f"cannot open --storage {shown!r}: no PostgreSQL driver; pip install psycopg2-binary "
                    "(the 'tune' extra) or psycopg")


def open_storage(url: str | None, *, heartbeat: int | None = None,
                 grace_period: int | None = None) -> optuna.storages.RDBStorage:
    """Open ``url`` (see :func:`resolve_storage_url`) as an Optuna RDB storage.

    SQLite gets a 60 s busy timeout, so that several worker processes on one file wait for each
    other's writes instead of failing with "database is locked", and ``BEGIN IMMEDIATE``
    transactions (:func:`_serialise_sqlite`); server databases get pre-ping and a 10 s connect
    timeout.

    Args:
        url: The storage URL or ``.db`` path; None for the default file.
        heartbeat: Seconds between heartbeats of running trials (Optuna's ``heartbeat_interval``), or None.
        grace_period: Seconds without a heartbeat after which a running trial is stale.

    Raises:
        TuneError: The URL does not parse, names an unknown backend, a SQLite file's folder is missing
            or read-only, the file is not a database, or the server cannot be reached; one line naming
            the URL (password hidden). A database file this call created is removed again.
    """
    full = resolve_storage_url(url)
    shown = safe_url(full)
    try:
        from sqlalchemy.engine import make_url

        parsed = make_url(full)
        backend = parsed.get_backend_name()
    except Exception as exc:  # noqa: BLE001
        raise TuneError(f"bad --storage {shown!r}: {str(exc).splitlines()[0] if str(exc) else exc!r}. "
                        f"{ACCEPTED}") from None
    if backend not in _BACKENDS:
        raise TuneError(f"bad --storage {shown!r}: unknown database backend {backend!r}. {ACCEPTED}")
    parsed = _driver(parsed, shown)
    created: Path | None = None
    if backend == "sqlite":
        db = sqlite_path(full)
        if db is None:
            raise TuneError(f"bad --storage {shown!r}: an in-memory SQLite database cannot be shared or resumed; "
                            f"give a file. {ACCEPTED}")
        _check_sqlite_file(db, shown)
        created = None if db.exists() else db
        engine_kwargs: dict[str, Any] = {"connect_args": {"timeout": 60}}
    else:
        engine_kwargs = {"pool_pre_ping": True}
        if backend == "postgresql":
            engine_kwargs["connect_args"] = {"connect_timeout": 10}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            storage = optuna.storages.RDBStorage(parsed.render_as_string(hide_password=False),
                                                 engine_kwargs=engine_kwargs, heartbeat_interval=heartbeat,
                                                 grace_period=grace_period)
    except Exception as exc:  # noqa: BLE001 - sqlalchemy/driver errors of every kind
        if created is not None:
            for path in [created] + [created.with_name(created.name + x) for x in ("-journal", "-wal", "-shm")]:
                with contextlib.suppress(FileNotFoundError):
                    path.unlink()
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise TuneError(f"cannot open --storage {shown!r}: {type(exc).__name__}: {msg}. {ACCEPTED}") from None
    if backend == "sqlite":
        _serialise_sqlite(storage.engine)
    return storage


def _serialise_sqlite(engine: Any) -> None:
    """Make every SQLite transaction ``BEGIN IMMEDIATE`` (take the write lock when it starts).

    Also ``synchronous=NORMAL``; the write-ahead log is switched on by :func:`use_wal` once the study
    is accepted (the journal mode is stored in the file: a refused study's file keeps its own).

    Optuna's RDB storage relies on ``SELECT ... FOR UPDATE`` for read-modify-write steps, e.g. popping
    a queued (WAITING) trial; SQLite ignores it, so two processes could both read "WAITING" and both
    run the same trial. With the write lock taken up front, such steps are serialised (the busy
    timeout makes the others wait). This is SQLAlchemy's documented pysqlite recipe.
    """
    from sqlalchemy import event

    @event.listens_for(engine, "connect")
    def _no_implicit_begin(dbapi_connection: Any, record: Any) -> None:
        dbapi_connection.isolation_level = None  # let SQLAlchemy, not pysqlite, emit BEGIN
        # no fsync per commit (with the write-ahead log of use_wal): each trial writes ~20 small
        # transactions, which otherwise wait for the disk; a crash of a process loses nothing, a
        # power cut at most the last trials (a rerun runs them again)
        dbapi_connection.execute("PRAGMA synchronous=NORMAL")

    @event.listens_for(engine, "begin")
    def _begin_immediate(conn: Any) -> None:
        conn.exec_driver_sql("BEGIN IMMEDIATE")

    engine.dispose()  # connections opened by the table check predate the listeners


def use_wal(storage: optuna.storages.BaseStorage) -> None:
    """Switch a SQLite storage to write-ahead logging (one machine only, which SQLite needs anyway).

    Called by :func:`tuning.study.open_study` after the study passed its checks, so that a file
    holding a study this tool refuses (another tool's, another code version's) is left as it was.
    The mode is recorded in the database file: every later connection uses it. Other backends: no-op.
    """
    if not isinstance(storage, optuna.storages.RDBStorage) or storage.engine.dialect.name != "sqlite":
        return
    raw = storage.engine.raw_connection()
    try:
        raw.driver_connection.execute("PRAGMA journal_mode=WAL")
    finally:
        raw.close()
