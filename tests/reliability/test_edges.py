"""Edge values the fuzzer does not reach on its own, on both databases: ids at and past the 32- and
64-bit limits, cursors that decode to huge or non-ASCII numbers. Each is a 4xx or an empty page,
never a 500 (PostgreSQL's `integer` columns are 32-bit; SQLite's are 64-bit)."""

from __future__ import annotations

import base64
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.core.config import Settings
from app.core.db import dispose_engines
from app.core.security import new_key
from app.main import create_app
from tests.conftest import PostgresServer

IDS = ["2147483647", "2147483648", str(2**62), str(2**62 + 1), str(2**63), str(2**64)]
CURSOR_IDS = ["2147483648", str(2**62), str(2**63), "9" * 30, "١٢٣", "²", "-1", "0", "01"]
ID_PATHS = ["/designs/{id}", "/designs/{id}/urdf", "/designs/{id}/image.png", "/designs/{id}/thumbnail.png",
            "/training-jobs/{id}"]


def cursor(text: str) -> str:
    return base64.urlsafe_b64encode(f"id:{text}".encode()).decode().rstrip("=")


@pytest.fixture(params=["sqlite", "postgresql"])
def client(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[tuple[TestClient, str]]:
    database_url = None
    if request.param == "postgresql":
        server: PostgresServer = request.getfixturevalue("postgres_server")
        database_url = server.create_database("edges")
    key = new_key()
    settings = Settings(data_dir=tmp_path / "var", database_url=database_url, api_key=key)
    with TestClient(create_app(settings), raise_server_exceptions=False) as test_client:
        yield test_client, key
    dispose_engines()


@pytest.mark.integration
def test_huge_ids_and_odd_cursors_are_4xx_or_empty_never_500(client: tuple[TestClient, str]) -> None:
    http, key = client
    for template in ID_PATHS:
        for value in IDS:
            response = http.get(template.replace("{id}", value))
            assert response.status_code in (404, 422), (template, value, response.status_code, response.text)
    for value in IDS:
        response = http.post(f"/training-jobs/{value}/cancel", headers={"X-API-Key": key})
        assert response.status_code in (404, 422), (value, response.status_code, response.text)
    for version in ("2147483647", "2147483648", str(2**63)):
        assert http.get(f"/policies/none/versions/{version}").status_code in (404, 422)
    for path in ("/designs", "/training-jobs"):
        for value in CURSOR_IDS:
            response = http.get(path, params={"cursor": cursor(value)})
            assert response.status_code in (200, 422), (path, value, response.status_code, response.text)
            if response.status_code == 200:
                assert response.json()["items"] == []
            if not value.isascii() or int(value) > 2**31 - 1 or value.startswith(("-", "0")):
                assert response.status_code == 422, (path, value, response.text)
