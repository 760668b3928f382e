"""Files: atomic writes, JSON reads that name the file, output-path checks and provenance.

The one home for writing results: every module that writes a file a user keeps (CSV, Markdown,
JSON, PNG, model configs) writes it through :func:`atomic_write_bytes` (or its text and JSON
forms), so that a reader never sees a half-written file and an interrupted writer leaves no partial
one. :func:`provenance` is what every results file records about the code that produced it, with the
password of any URL on its command line masked (:func:`mask_secrets`, the one home of that masking).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import stat
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

__all__ = ["atomic_write_bytes", "atomic_write_text", "atomic_write_json", "read_json", "check_writable_dir",
           "file_sha256", "mask_secrets", "os_error_line", "path_too_long", "provenance", "read_file_bytes",
           "MAX_JSON_BYTES",
           "MAX_NAME_BYTES", "MAX_PATH_BYTES", "git_state", "library_versions", "REPO_ROOT", "VERSIONED_PACKAGES"]

#: The checkout this package was imported from (meaningful for an editable install only).
REPO_ROOT = Path(__file__).resolve().parent.parent
#: The libraries whose versions a results file records.
VERSIONED_PACKAGES = ("mecanum-track", "numpy", "numba", "gymnasium", "optuna", "stable-baselines3", "torch",
                      "scipy", "mujoco")


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes, *, mode: int = 0o644) -> Path:
    """Write ``data`` to ``path`` atomically: a temporary file in the same folder, fsync, rename.

    Concurrent writers get distinct temporary names; on any failure the temporary file is removed
    and ``path`` keeps its old content. Missing parent folders are created.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        # a write or fsync error (a full disk) names no file: name the target
        if isinstance(exc, OSError) and exc.filename is None:
            raise OSError(exc.errno, exc.strerror, str(path)) from exc
        raise
    return path


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """:func:`atomic_write_bytes` of UTF-8 text."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike[str], data: Any) -> Path:
    """:func:`atomic_write_bytes` of ``data`` as indented JSON (NaN and infinity refused)."""
    return atomic_write_text(path, json.dumps(data, indent=2, allow_nan=False) + "\n")


#: The largest JSON file :func:`read_json` reads (the shipped ones are below 100 kB).
MAX_JSON_BYTES = 64 * 2**20
#: The most digits of an integer in a JSON file (a float holds ~1.8e308: 309 digits).
MAX_JSON_INT_DIGITS = 309


def _json_int(text: str) -> int:
    digits = len(text.lstrip("-"))
    if digits > MAX_JSON_INT_DIGITS:
        raise ValueError(f"an integer of {digits} digits (at most {MAX_JSON_INT_DIGITS})")
    return int(text)


def _json_constant(name: str) -> float:
    raise ValueError(f"the non-finite number {name} (not JSON)")


def read_file_bytes(path: str | os.PathLike[str], *, what: str, limit: int) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes, or a one-line ``ValueError`` naming it.

    A folder, device or FIFO is refused unread (``/dev/zero`` has size 0 and never ends: it was read until
    the memory ran out; opening a FIFO waited for a writer), and so is a file that grows past ``limit``
    while it is read.

    Args:
        path: The file.
        what: What the file is, for the message (``"tuned-gains file"``, ``"--vecnormalize"``).
        limit: The most bytes read.
    """
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)  # O_NONBLOCK: a FIFO is opened without a writer
        try:
            st = os.fstat(fd)
            if not stat.S_ISREG(st.st_mode):
                raise ValueError(f"{what} {path} is not a regular file")
            if st.st_size > limit:
                raise ValueError(f"{what} {path} is {st.st_size} bytes, more than {limit}")
            chunks: list[bytes] = []
            left = limit + 1  # a file that grows past the limit while it is read stops here
            while left > 0 and (chunk := os.read(fd, min(left, 1 << 24))):
                chunks.append(chunk)
                left -= len(chunk)
            data = b"".join(chunks)
        finally:
            os.close(fd)
    except FileNotFoundError:
        raise ValueError(f"{what} {path} does not exist") from None
    except OSError as exc:
        raise ValueError(f"{what} {path} cannot be read: {exc.strerror or exc}") from None
    if len(data) > limit:
        raise ValueError(f"{what} {path} is more than {limit} bytes")
    return data


def read_json(path: str | os.PathLike[str], *, what: str = "file") -> Any:
    """Parse a JSON file; every failure is a one-line ``ValueError`` that names the file.

    Refused as well, before they can become a traceback later: a file over :data:`MAX_JSON_BYTES`, a
    folder, device or FIFO (unread: ``/dev/zero`` never ends, a FIFO waits for a writer), integers of more than :data:`MAX_JSON_INT_DIGITS` digits, ``NaN``/``Infinity``, and nesting deeper
    than the parser's recursion limit.

    Args:
        path: The file.
        what: What the file is, for the message (e.g. ``"tuned-gains file"``).
    """
    path = Path(path)
    data = read_file_bytes(path, what=what, limit=MAX_JSON_BYTES)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{what} {path} cannot be read: {exc}") from None
    try:
        return json.loads(text, parse_int=_json_int, parse_constant=_json_constant)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{what} {path} is not valid JSON ({exc}); fix or delete it") from None
    except RecursionError:
        raise ValueError(f"{what} {path} is nested too deeply to be read; fix or delete it") from None
    except ValueError as exc:
        raise ValueError(f"{what} {path} holds {exc}; fix or delete it") from None


def check_writable_dir(path: str | os.PathLike[str], *, name: str, create: bool = False) -> Path:
    """Check, before any work and without creating anything, that folder ``path`` can hold new files.

    The folder may be missing (whatever writes the first file creates it); then its nearest
    existing ancestor must be a writable folder. A refused run therefore leaves no folder behind.

    Args:
        path: The output folder.
        name: The parameter that named it, for the message (e.g. ``"--out"``).
        create: Create the folder once the check passed (for the code that starts writing into it).

    Raises:
        ValueError: One line naming ``name`` if the folder cannot be created or written.
    """
    path = Path(path)
    probe = path
    while not probe.exists() and probe.parent != probe:
        probe = probe.parent
    if not probe.is_dir():
        raise ValueError(f"{name} must be a writable folder, got {str(path)!r} ({probe} is not a folder)")
    try:  # a real probe: permission bits say nothing for root or on special file systems such as /proc
        if probe == path:
            with tempfile.TemporaryFile(dir=probe):
                pass
        else:
            os.rmdir(tempfile.mkdtemp(dir=probe, prefix=".mecanum-probe."))
        if create:
            path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"{name} must be a writable folder, got {str(path)!r} (cannot create in {probe}: "
                         f"{exc.strerror or exc})") from None
    return path


#: What Linux and its file systems allow: a name of at most 255 bytes, a path of at most 4095.
MAX_NAME_BYTES, MAX_PATH_BYTES = 255, 4095


def path_too_long(path: str | os.PathLike[str]) -> str | None:
    """Why ``path`` is too long for the file system, or None: checked before any work, since ``Path.exists``
    and ``is_file`` raise ``OSError: File name too long`` rather than answer."""
    raw = os.fsencode(path)
    longest = max(len(part) for part in raw.split(b"/"))
    if longest <= MAX_NAME_BYTES and len(raw) <= MAX_PATH_BYTES:
        return None
    return (f"must be a path of at most {MAX_PATH_BYTES} bytes whose every name is at most {MAX_NAME_BYTES} bytes, "
            f"got {len(raw)} bytes with a name of {longest}: {os.fsdecode(raw)[:60]!r}...")


def os_error_line(exc: OSError) -> str:
    """One line for a failed write or read: what failed, on which path (``No space left on device: <path>``)."""
    where = exc.filename if exc.filename is not None else "(unknown path)"
    what = exc.strerror or type(exc).__name__
    return f"{what}: {where}" + (f" -> {exc.filename2}" if exc.filename2 else "")


def file_sha256(path: str | os.PathLike[str]) -> str:
    """The SHA-256 of a file's bytes, as hex."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def library_versions(packages: Sequence[str] = VERSIONED_PACKAGES) -> dict[str, str | None]:
    """Installed versions of ``packages`` (None where absent) and of Python, without importing them."""
    out: dict[str, str | None] = {"python": sys.version.split()[0]}
    for pkg in packages:
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    return out


def git_state(root: str | os.PathLike[str] = REPO_ROOT) -> dict[str, Any]:
    """``{"git_revision": sha or None, "git_dirty": bool or None}`` of the checkout at ``root``.

    Dirty means a tracked file differs from the revision (untracked files are ignored).
    """
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], check=False, cwd=root, capture_output=True,
                             text=True, timeout=10)
        if rev.returncode != 0:
            return {"git_revision": None, "git_dirty": None}
        st = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], check=False, cwd=root,
                            capture_output=True, text=True, timeout=10)
        return {"git_revision": rev.stdout.strip(), "git_dirty": bool(st.stdout.strip())}
    except (OSError, subprocess.SubprocessError):
        return {"git_revision": None, "git_dirty": None}


#: ``scheme://user:password@``: the password runs to the last ``@`` before the host's ``/`` (so an
#: unencoded ``@`` in it is masked too), never across whitespace.
_URL_PASSWORD = re.compile(r"(?P<head>\b[A-Za-z][A-Za-z0-9+.\-]*://[^\s:/@]*):[^\s/]*@")
#: ``?password=...`` (libpq and SQLAlchemy accept credentials as query parameters as well).
_QUERY_PASSWORD = re.compile(r"(?i)(?P<head>[?&;](?:password|passwd|pwd)=)[^&;\s]*")


def mask_secrets(text: str) -> str:
    """``text`` with the password of every URL in it replaced by ``***`` (for files, messages and logs).

    ``postgresql://tuner:pw@db/x`` becomes ``postgresql://tuner:***@db/x``; a ``password=`` query
    parameter is masked the same way. Text without credentials is returned unchanged.
    """
    return _QUERY_PASSWORD.sub(r"\g<head>***", _URL_PASSWORD.sub(r"\g<head>:***@", text))


def provenance(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """What a results file records about its origin: command line, git revision and dirty flag, versions.

    Args:
        argv: The command's arguments (default ``sys.argv``); the program name is reduced to its base name,
            and passwords in URLs are masked (:func:`mask_secrets`), so that no results file holds one.
    """
    args = [mask_secrets(str(a)) for a in (sys.argv if argv is None else argv)]
    if args:
        args[0] = Path(args[0]).name
    return {"command": shell_words(args), **git_state(), "versions": library_versions()}


def shell_words(args: Sequence[str]) -> str:
    """``args`` as one line that bash reads back as the same words: printable arguments in POSIX shell
    quoting (:func:`shlex.quote`: ``--policies 'iPDSMC (paper)'``), others in bash's ``$'...'``.

    One line whatever the arguments hold, since benchmark.md and claims.md print it as a line of its own.
    """
    import shlex

    return " ".join(shlex.quote(a) if a.isprintable() else _ansi_c_quoted(a) for a in args)


def _ansi_c_quoted(arg: str) -> str:
    """An argument with a newline or another non-printable character as bash's ``$'...'`` (``$'a\\nb'``)."""
    named = {"\n": "\\n", "\t": "\\t", "\r": "\\r", "\\": "\\\\", "'": "\\'"}

    def one(c: str) -> str:
        if c in named:
            return named[c]
        if c.isprintable():
            return c
        code = ord(c)
        if 0xDC80 <= code <= 0xDCFF:  # a byte of argv that was not UTF-8 (surrogateescape): that byte
            return f"\\x{code - 0xDC00:02x}"
        # UTF-8 bytes rather than \u: bash reads \u back only in a UTF-8 locale
        return "".join(f"\\x{b:02x}" for b in c.encode("utf-8", "surrogatepass"))

    return "$'" + "".join(one(c) for c in arg) + "'"
