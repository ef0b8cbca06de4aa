"""`Annotated` dependency aliases: the session, the settings, the Celery sender and the API key."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from celery import Celery
from fastapi import Depends, Request
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session

from app.core.config import Settings
from app.core.db import session_factory
from app.core.problems import Unauthorized
from app.core.security import verify_key


def get_settings_dep(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


SettingsDep = Annotated[Settings, Depends(get_settings_dep)]


def get_session(request: Request, settings: SettingsDep) -> Iterator[Session]:
    """One session per request (read-only for GET); rolled back if the route raised before committing."""
    session = session_factory(settings, readonly=request.method in ("GET", "HEAD"))()
    try:
        yield session
    finally:
        session.rollback()
        session.close()


SessionDep = Annotated[Session, Depends(get_session)]


def get_celery(request: Request) -> Celery:
    celery_app: Celery = request.app.state.celery
    return celery_app


CeleryDep = Annotated[Celery, Depends(get_celery)]

_bearer = HTTPBearer(auto_error=False, description="An armforge API key as a bearer token")
_header = APIKeyHeader(name="X-API-Key", auto_error=False, description="An armforge API key")


def require_api_key(session: SessionDep,
                    bearer: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
                    header: Annotated[str | None, Depends(_header)]) -> str:
    """The name of the caller's API key; 401 when it is missing or wrong."""
    key = bearer.credentials if bearer is not None else header
    if not key:
        raise Unauthorized("an API key is required (Authorization: Bearer <key> or X-API-Key)")
    name = verify_key(session=session, key=key)
    if name is None:
        raise Unauthorized("the API key is not valid")
    return name


ApiKeyDep = Annotated[str, Depends(require_api_key)]
