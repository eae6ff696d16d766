"""Where a study lives, and opening it with a one-line error where it cannot be used.

- ``None``: a SQLite file ``optuna.db`` in the output folder;
- any SQLAlchemy URL of SQLite, PostgreSQL or MySQL (``sqlite:///file.db``,
  ``postgresql://user@host/db``): an RDB storage with heartbeats, so that the trial of a
  worker that died (even by SIGKILL) is marked FAIL once its heartbeat is older than the grace
  period, and re-queued;
- ``journal:PATH`` or a path ending in ``.journal``: Optuna's journal file (one machine or a
  shared file system; it has no heartbeat, so a killed worker's trial stays RUNNING);
- a path ending in ``.db``, ``.sqlite`` or ``.sqlite3``: that SQLite file.
"""

from __future__ import annotations

import codecs
import importlib.util
import json
import os
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

#: The file name of the default SQLite storage inside the output folder.
DEFAULT_DB_NAME = "optuna.db"
#: File suffixes that make a path a SQLite storage.
SQLITE_SUFFIXES: tuple[str, ...] = (".db", ".sqlite", ".sqlite3")
#: The database kinds an RDB storage URL may name (its scheme before any ``+driver``).
RDB_SCHEMES: tuple[str, ...] = ("sqlite", "postgresql", "postgres", "mysql")
#: The accepted storage forms, as error messages list them.
STORAGE_FORMS = (
    "a .db/.sqlite/.sqlite3 file (SQLite), a .journal file or 'journal:PATH' (Optuna journal), "
    "or an RDB URL (sqlite:///PATH, postgresql://USER@HOST/DB, mysql://USER@HOST/DB)"
)
#: How long a SQLite connection waits for another worker's lock [s].
SQLITE_BUSY_TIMEOUT_S = 120
#: How long connecting to a database server may take before the storage is given up [s].
CONNECT_TIMEOUT_S = 10
#: Attempts to open an RDB storage whose tables another worker may be creating.
_SCHEMA_RETRIES = 5
#: The first bytes of every SQLite 3 database file.
_SQLITE_MAGIC = b"SQLite format 3\x00"
#: The most of a journal file's first line read to check that it is a journal record [bytes].
_JOURNAL_PROBE_BYTES = 1 << 20


def resolve_storage(storage: str | os.PathLike | None, out_dir: str | os.PathLike) -> str:
    """The storage as a canonical string: an RDB URL or ``journal:ABSOLUTE_PATH``."""
    if storage is None:
        path = Path(out_dir).resolve() / DEFAULT_DB_NAME
        path.parent.mkdir(parents=True, exist_ok=True)
        return f"sqlite:///{path}"
    text = os.fspath(storage)
    if text.startswith("journal:"):
        path = Path(text[len("journal:") :]).expanduser()
        if not path.name:
            raise ValueError("storage 'journal:PATH' needs a file path after 'journal:'")
        path.resolve().parent.mkdir(parents=True, exist_ok=True)
        return f"journal:{path.resolve()}"
    if "://" in text:
        scheme = text.split("://", 1)[0].split("+", 1)[0].lower()
        if scheme not in RDB_SCHEMES:
            raise ValueError(
                f"storage {redact(text)!r}: unknown database kind {scheme!r}; give {STORAGE_FORMS}"
            )
        return _with_postgres_driver(text)
    suffix = Path(text).suffix.lower()
    if suffix == ".journal":
        return resolve_storage(f"journal:{text}", out_dir)
    if suffix in SQLITE_SUFFIXES:
        path = Path(text).expanduser().resolve()
        path.parent.mkdir(parents=True, exist_ok=True)
        return f"sqlite:///{path}"
    raise ValueError(
        f"storage {text!r}: unknown kind; give None (OUT/{DEFAULT_DB_NAME}) or {STORAGE_FORMS}"
    )


def _with_postgres_driver(url: str) -> str:
    """``postgresql://`` names no driver, and SQLAlchemy 2.1 then wants psycopg 3; with only
    psycopg2 installed (the ``postgres`` extra) the URL gets ``+psycopg2``."""
    scheme, rest = url.split("://", 1)
    if scheme not in ("postgresql", "postgres"):
        return url
    if importlib.util.find_spec("psycopg") is None and importlib.util.find_spec("psycopg2"):
        return f"postgresql+psycopg2://{rest}"
    return f"postgresql://{rest}"


def open_storage(
    storage: str,
    *,
    heartbeat_interval: int = 10,
    grace_period: int | None = 30,
    max_retry: int = 2,
) -> Any:
    """An Optuna storage object for a :func:`resolve_storage` string.

    RDB storages get heartbeats and a callback that re-queues a heartbeat-stale trial
    (Optuna's ``RetryHeartbeatStaleTrialCallback``, formerly ``RetryFailedTrialCallback``).
    A storage that cannot be used (a file of another kind, a server that does not answer
    within :data:`CONNECT_TIMEOUT_S`, a missing database driver) raises ValueError naming it.
    """
    import optuna
    from optuna.storages import (
        JournalStorage,
        RDBStorage,
        RetryHeartbeatStaleTrialCallback,
    )
    from optuna.storages.journal import JournalFileBackend

    if storage.startswith("journal:"):
        path = storage[len("journal:") :]
        _check_journal_file(Path(path))
        return JournalStorage(JournalFileBackend(path))
    from sqlalchemy.exc import DBAPIError

    engine_kwargs = _engine_kwargs(storage)
    _check_database(storage, engine_kwargs)
    # Workers that meet an empty database at the same moment race to create Optuna's tables;
    # the losers fail once with an integrity error and find the tables on the next try.
    for attempt in range(_SCHEMA_RETRIES):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                return RDBStorage(
                    storage,
                    engine_kwargs=engine_kwargs,
                    heartbeat_interval=heartbeat_interval,
                    grace_period=grace_period,
                    heartbeat_stale_trial_callback=RetryHeartbeatStaleTrialCallback(
                        max_retry=max_retry
                    ),
                )
        except DBAPIError as err:
            if attempt == _SCHEMA_RETRIES - 1:
                raise ValueError(
                    f"storage {redact(storage)}: cannot be opened as an Optuna storage "
                    f"({_reason(err)})"
                ) from err
            time.sleep(0.5 * (attempt + 1) + 0.5 * np.random.default_rng().random())
    raise AssertionError("unreachable")


def _engine_kwargs(url: str) -> dict[str, Any]:
    """SQLite waits for other workers' locks; a server connection is checked before use and
    given up after :data:`CONNECT_TIMEOUT_S`."""
    if url.startswith("sqlite"):
        return {"connect_args": {"timeout": SQLITE_BUSY_TIMEOUT_S}}
    return {
        "pool_pre_ping": True,
        "connect_args": {"connect_timeout": CONNECT_TIMEOUT_S},
    }


def _check_database(url: str, engine_kwargs: dict[str, Any]) -> None:
    """Fail at once, with the reason, where an RDB URL cannot be a storage: a malformed URL,
    a SQLite file of another kind, a missing driver, a server that does not answer."""
    import sqlalchemy
    from sqlalchemy.exc import ArgumentError, DBAPIError

    try:
        parsed = sqlalchemy.engine.make_url(url)
    except (ArgumentError, ValueError) as err:
        raise ValueError(
            f"storage {redact(url)!r}: not a database URL ({err}); give {STORAGE_FORMS}"
        ) from err
    if parsed.get_backend_name() == "sqlite":
        if parsed.database and parsed.database != ":memory:":
            _check_sqlite_file(Path(parsed.database))
        return
    try:
        engine = sqlalchemy.create_engine(url, **engine_kwargs)
    except ImportError as err:
        raise ValueError(
            f"storage {redact(url)}: its database driver is not installed ({err}); "
            "for PostgreSQL: pip install 'scara-pdm[postgres]'"
        ) from err
    try:
        with engine.connect():
            pass
    except DBAPIError as err:
        raise ValueError(f"storage {redact(url)}: cannot connect ({_reason(err)})") from err
    finally:
        engine.dispose()


def _check_sqlite_file(path: Path) -> None:
    """A SQLite storage file must be new, empty (Optuna fills it) or a SQLite database."""
    if path.is_dir():
        raise ValueError(f"storage {path}: a folder, not an SQLite database / Optuna storage")
    try:
        with path.open("rb") as handle:
            head = handle.read(len(_SQLITE_MAGIC))
    except FileNotFoundError:
        return
    if head and head != _SQLITE_MAGIC:
        raise ValueError(
            f"storage {path}: not an SQLite database / Optuna storage (a file of another "
            "kind); give a new file or one Optuna wrote"
        )


def _check_journal_file(path: Path) -> None:
    """A journal storage file must be new, empty or start with an Optuna journal record: a
    JSON object on its first line, UTF-8 text. A first line still being written (no newline
    yet, or longer than the probe) must at least begin as one: ``{`` and UTF-8 so far. Only
    reads the file (in binary), so that a file of another kind is refused before Optuna
    opens it and appends to it."""
    if path.is_dir():
        raise ValueError(f"storage {path}: a folder, not an Optuna journal file")
    try:
        with path.open("rb") as handle:
            first = handle.readline(_JOURNAL_PROBE_BYTES)
    except FileNotFoundError:
        return
    except OSError as err:
        raise ValueError(f"storage {path}: cannot be read ({err.strerror or err})") from err
    if not first:
        return
    if first.endswith(b"\n"):
        try:
            record = json.loads(first)
        except ValueError:  # UnicodeDecodeError too
            record = None
        ok = isinstance(record, dict) and "op_code" in record
    else:
        try:
            codecs.getincrementaldecoder("utf-8")().decode(first, final=False)
        except UnicodeDecodeError:
            ok = False
        else:
            ok = first.startswith(b"{")
    if not ok:
        raise ValueError(
            f"storage {path}: not an Optuna journal file (its first line is no journal "
            "record); give a new file or one Optuna wrote"
        )


def _reason(err: Exception) -> str:
    """The first line of a database error's own message (SQLAlchemy adds SQL and links)."""
    orig = getattr(err, "orig", None) or err
    lines = str(orig).strip().splitlines()
    return lines[0].strip() if lines else type(orig).__name__


def redact(url: str) -> str:
    """The storage URL without a password."""
    if "://" in url and "@" in url:
        scheme, rest = url.split("://", 1)
        creds, host = rest.rsplit("@", 1)
        user = creds.split(":", 1)[0]
        return f"{scheme}://{user}:***@{host}" if ":" in creds else url
    return url
