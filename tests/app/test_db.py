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
