"""SQLite sessions: read-only transactions never wait for the write lock; writing ones take it up front."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from sqlalchemy import text
from sqlalchemy.exc import OperationalError

from app.core.config import Settings
from app.core.db import begin_readonly, dispose_engines, session_factory
from app.core.migrate import upgrade


@pytest.fixture
def quick_settings(settings: Settings) -> Iterator[Settings]:
    quick = settings.model_copy(update={"sqlite_busy_timeout_ms": 50})
    upgrade(quick)
    yield quick
    dispose_engines()


def test_begin_readonly_reads_while_another_session_holds_the_write_lock(quick_settings: Settings) -> None:
    writer = session_factory(quick_settings)()
    writer.execute(text("INSERT INTO api_keys (name, key_sha256, created_at, revoked) "
                        "VALUES ('w', 'x', '2026-01-01', 0)"))
    try:
        reader = session_factory(quick_settings)()
        begin_readonly(reader)
        assert reader.execute(text("SELECT count(*) FROM api_keys")).scalar_one() == 0  # the committed snapshot
        reader.commit()
        # After the commit the same session writes again: its next transaction is BEGIN IMMEDIATE and
        # so waits for the lock the writer holds (and gives up after the 50 ms busy timeout).
        with pytest.raises(OperationalError, match="locked"):
            reader.execute(text("SELECT 1"))
        reader.rollback()
        reader.close()
    finally:
        writer.rollback()
        writer.close()


def test_session_factories_are_kept_per_database_and_mode_until_engines_are_dropped(quick_settings: Settings) -> None:
    writing, reading = session_factory(quick_settings), session_factory(quick_settings, readonly=True)
    assert session_factory(quick_settings) is writing and session_factory(quick_settings, readonly=True) is reading
    assert reading is not writing
    engine = writing.kw["bind"]
    dispose_engines()
    fresh = session_factory(quick_settings)
    assert fresh is not writing and fresh.kw["bind"] is not engine  # never a maker on a disposed engine
    with fresh() as session:
        assert session.execute(text("SELECT 1")).scalar_one() == 1
