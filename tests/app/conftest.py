"""In-process API fixtures: a fresh SQLite database and filesystem broker per test, FastAPI TestClient."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.core.config import Settings
from app.core.db import dispose_engines, session_scope
from app.core.security import add_key, new_key
from app.main import create_app


@pytest.fixture
def settings(tmp_path: Path) -> Settings:
    return Settings(data_dir=tmp_path / "var", max_episodes=1000)


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    with TestClient(create_app(settings), raise_server_exceptions=False) as test_client:
        yield test_client
    dispose_engines()


@pytest.fixture
def api_key(client: TestClient, settings: Settings) -> str:
    key = new_key()
    with session_scope(settings) as session:
        add_key(session=session, name="tester", key=key)
    return key


def queued_messages(settings: Settings) -> list[Path]:
    """Message files the filesystem broker holds (one per published task)."""
    return sorted(p for p in settings.broker_dir.glob("*.msg"))
