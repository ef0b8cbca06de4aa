"""Engines and sessions. SQLite gets WAL mode, a busy timeout and foreign keys on every connection."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, cast

from sqlalchemy import CursorResult, Engine, Executable, create_engine, event
from sqlalchemy.orm import Session, sessionmaker

from app.core.config import Settings

_engines: dict[str, Engine] = {}
_makers: dict[tuple[str, bool], sessionmaker[Session]] = {}
READONLY_OPTION = "armforge_readonly"
_lock = threading.Lock()
SQLITE_POOL_SIZE = 40
"""AnyIO runs sync routes on up to 40 threads; each keeps its connection instead of opening one."""


def _sqlite_pragmas(busy_timeout_ms: int) -> Any:
    def on_connect(dbapi_connection: Any, _record: Any) -> None:
        # Let SQLAlchemy issue BEGIN itself so "BEGIN IMMEDIATE" can be used for writes.
        dbapi_connection.isolation_level = None
        cursor = dbapi_connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute(f"PRAGMA busy_timeout={int(busy_timeout_ms)}")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.execute("PRAGMA synchronous=NORMAL")
        cursor.close()

    return on_connect


def _sqlite_begin(conn: Any) -> None:
    # Write transactions take the lock up front: a deferred transaction that later writes can fail
    # with "database is locked" at once, without waiting for the busy timeout. Read-only sessions
    # (GET requests) begin deferred and read a WAL snapshot without blocking anyone.
    readonly = conn.get_execution_options().get(READONLY_OPTION, False)
    conn.exec_driver_sql("BEGIN" if readonly else "BEGIN IMMEDIATE")


def make_engine(settings: Settings) -> Engine:
    """A new engine for the settings' database (SQLite files get their directory created)."""
    url = settings.sqlalchemy_url
    if url.startswith("sqlite"):
        path = url.split("///", 1)[1]
        if path and path != ":memory:":
            Path(path).parent.mkdir(parents=True, exist_ok=True)
        # One connection per concurrent request thread, kept: a new SQLite connection costs its pragmas.
        engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": 30},
                               pool_size=SQLITE_POOL_SIZE, max_overflow=SQLITE_POOL_SIZE)
        event.listen(engine, "connect", _sqlite_pragmas(settings.sqlite_busy_timeout_ms))
        event.listen(engine, "begin", _sqlite_begin)
        return engine
    return create_engine(url, pool_pre_ping=True, pool_size=10, max_overflow=20)


def get_engine(settings: Settings) -> Engine:
    """The process-wide engine for these settings' database, created on first use."""
    url = settings.sqlalchemy_url
    with _lock:
        engine = _engines.get(url)
        if engine is None:
            engine = _engines[url] = make_engine(settings)
        return engine


def dispose_engines() -> None:
    """Close every pooled connection (after fork, and in tests)."""
    with _lock:
        for engine in _engines.values():
            engine.dispose()
        _engines.clear()
        _makers.clear()


def forget_engines() -> None:
    """After fork: drop the parent's engines without closing its connections (they are the parent's)."""
    with _lock:
        for engine in _engines.values():
            engine.dispose(close=False)
        _engines.clear()
        _makers.clear()


def begin_readonly(session: Session) -> None:
    """Start `session`'s transaction as a read-only one (SQLite: deferred, no write lock).

    The next commit ends it; the session's following transaction is an ordinary (writing) one.
    """
    session.connection(execution_options={READONLY_OPTION: True})


def session_factory(settings: Settings, *, readonly: bool = False) -> sessionmaker[Session]:
    """Sessions on the settings' engine; `readonly` ones never take SQLite's write lock.

    Kept per database and mode: each sessionmaker defines a Session subclass with its own event
    dispatch, which cost ~0.3 ms of CPU per request when made anew (docs/BENCHMARKS.md).
    """
    key = (settings.sqlalchemy_url, readonly)
    maker = _makers.get(key)
    if maker is None:
        engine = get_engine(settings)
        if readonly:
            engine = engine.execution_options(**{READONLY_OPTION: True})
        maker = _makers.setdefault(key, sessionmaker(bind=engine, expire_on_commit=False))
    return maker


@contextmanager
def session_scope(settings: Settings) -> Iterator[Session]:
    """A session that commits on success and rolls back on error."""
    session = session_factory(settings)()
    try:
        yield session
        session.commit()
    except BaseException:
        session.rollback()
        raise
    finally:
        session.close()


def rows_changed(session: Session, statement: Executable) -> int:
    """Execute an UPDATE/DELETE and return how many rows it changed (compare-and-set checks read this)."""
    result = session.execute(statement)
    return int(cast(CursorResult[Any], result).rowcount)
