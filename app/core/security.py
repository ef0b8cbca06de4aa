"""API keys: random 256-bit tokens, stored as sha256 hex, compared in constant time."""

from __future__ import annotations

import hashlib
import hmac
import secrets

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.models import ApiKey

KEY_PREFIX = "afk_"


def new_key() -> str:
    """A fresh API key (shown once; only its hash is stored)."""
    return KEY_PREFIX + secrets.token_urlsafe(32)


def hash_key(key: str) -> str:
    """The stored form of a key: sha256 hex of its UTF-8 bytes."""
    return hashlib.sha256(key.encode("utf-8")).hexdigest()


def add_key(*, session: Session, name: str, key: str) -> ApiKey:
    """Store a key under a name, or return the existing row if that key is already stored."""
    digest = hash_key(key)
    existing = session.scalar(select(ApiKey).where(ApiKey.key_sha256 == digest))
    if existing is not None:
        return existing
    row = session.scalar(select(ApiKey).where(ApiKey.name == name))
    if row is None:
        row = ApiKey(name=name, key_sha256=digest)
        session.add(row)
    else:
        row.key_sha256, row.revoked = digest, False
    session.flush()
    return row


def verify_key(*, session: Session, key: str) -> str | None:
    """The name of the stored key equal to `key`, or None. Every stored hash is compared in constant time."""
    digest = hash_key(key).encode()
    match: str | None = None
    for name, stored in session.execute(select(ApiKey.name, ApiKey.key_sha256).where(ApiKey.revoked.is_(False))):
        if hmac.compare_digest(stored.encode(), digest):
            match = name
    return match
