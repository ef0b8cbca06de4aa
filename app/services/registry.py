"""The policy registry: immutable auto-numbered versions, movable aliases with an audit history, and
artifacts in a content-addressed store (the `artifacts` table, keyed by sha256, verified on load)."""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path
from typing import Any

from sqlalchemy import delete, func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.core.db import rows_changed
from app.core.problems import InvalidField, NotFound
from app.models import (
    DEFAULT_DESIGNER_MODE,
    AliasEvent,
    Artifact,
    Policy,
    PolicyAlias,
    PolicyVersion,
    TrainingJob,
    utcnow,
)
from app.schemas import POLICY_REF_PATTERN
from armforge.designers import DESIGN_MODES, DesignMode, default_designer
from armforge.task import Task

DEFAULT_ALIAS = "default"


class ArtifactCorrupt(Exception):
    """A stored artifact's bytes no longer hash to its sha256."""


def put_artifact(*, session: Session, data: bytes) -> str:
    """Store bytes under their sha256 (idempotent) and return the hex digest."""
    digest = hashlib.sha256(data).hexdigest()
    if session.get(Artifact, digest) is None:
        session.add(Artifact(sha256=digest, size_bytes=len(data), data=data))
        session.flush()
    return digest


def _check_digest(sha256: str) -> None:
    if len(sha256) != 64 or any(c not in "0123456789abcdef" for c in sha256):
        raise ArtifactCorrupt(f"not a sha256 digest: {sha256!r}")


def fetch_artifact(*, session: Session, sha256: str, dest: Path) -> Path:
    """Write the stored artifact to `dest` (atomically: a temporary file, then os.replace), verified
    against its sha256; ArtifactCorrupt when it is missing or its bytes no longer match."""
    _check_digest(sha256)
    row = session.get(Artifact, sha256)
    if row is None:
        raise ArtifactCorrupt(f"artifact {sha256} is missing from the store")
    if hashlib.sha256(row.data).hexdigest() != sha256:
        raise ArtifactCorrupt(f"artifact {sha256} fails its sha256 check (tampered or corrupt)")
    dest.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=dest.parent, suffix=".part")
    with os.fdopen(fd, "wb") as handle:
        handle.write(row.data)
    os.replace(tmp, dest)
    return dest


def artifact_path(*, session: Session, sha256: str, cache_dir: Path) -> Path:
    """A local file holding the artifact, verified against its sha256 (fetched from the store if absent).

    The sha256 is the file name, so a path can never leave `cache_dir`; a cached file that no longer
    matches its digest is discarded and fetched again, and a stored blob that does not match raises.
    """
    _check_digest(sha256)
    path = cache_dir / f"{sha256}.pt"
    try:
        stat = path.stat()
    except FileNotFoundError:
        return fetch_artifact(session=session, sha256=sha256, dest=path)
    key = (stat.st_ino, stat.st_size, stat.st_mtime_ns, stat.st_ctime_ns)
    if _verified.get(path) == key:
        return path
    if hashlib.sha256(path.read_bytes()).hexdigest() == sha256:
        _verified[path] = key
        return path
    _verified.pop(path, None)
    return fetch_artifact(session=session, sha256=sha256, dest=path)


_verified: dict[Path, tuple[int, int, int, int]] = {}
"""Cached artifact files whose digest was checked, with their (inode, size, mtime, ctime) then: a file
rewritten in place or replaced changes its ctime or inode, so it is hashed again (hashing one on every
design cost ~0.4 ms of the design worker's time: docs/BENCHMARKS.md, "Service")."""


def drop_artifact_if_unused(*, session: Session, sha256: str) -> bool:
    """Delete a stored artifact no policy version and no training job's checkpoint refers to; True if deleted."""
    used = session.scalar(select(PolicyVersion.id).where(PolicyVersion.sha256 == sha256).limit(1)) is not None or \
        session.scalar(select(TrainingJob.id).where(TrainingJob.checkpoint_sha256 == sha256).limit(1)) is not None
    if used:
        return False
    return rows_changed(session, delete(Artifact).where(Artifact.sha256 == sha256)) > 0


def get_policy(*, session: Session, name: str) -> Policy:
    policy = session.scalar(select(Policy).where(Policy.name == name))
    if policy is None:
        raise NotFound(f"no policy named {name!r}")
    return policy


def get_version(*, session: Session, name: str, version: int) -> PolicyVersion:
    policy = get_policy(session=session, name=name)
    row = session.scalar(select(PolicyVersion).where(PolicyVersion.policy_id == policy.id,
                                                     PolicyVersion.version == version))
    if row is None:
        raise NotFound(f"policy {name!r} has no version {version}")
    return row


def list_policies(*, session: Session) -> list[Policy]:
    return list(session.scalars(select(Policy).order_by(Policy.name)))


def alias_history(*, session: Session, policy: Policy) -> list[AliasEvent]:
    return list(session.scalars(select(AliasEvent).where(AliasEvent.policy_id == policy.id)
                                .order_by(AliasEvent.id)))


def aliases_of(version: PolicyVersion) -> list[str]:
    return [a.alias for a in version.policy.aliases if a.version_id == version.id]


def _alias(policy: Policy, alias: str) -> PolicyAlias | None:
    return next((a for a in policy.aliases if a.alias == alias), None)


def core_default_policy(task: Task | None = None) -> str:
    """The registry name of the core's default designer for hebi-x and `task` (None: for any task; the
    shipped policy's file stem, the name worker/register_defaults.py registers it under): hebi-x-hybrid for a
    plain goal, hebi-x-dqn otherwise (armforge.designers.default_designer)."""
    return str(default_designer("hebi-x", task).policy)


class _Unresolved(Exception):
    """A policy reference names nothing in the registry (the message says why)."""


def _resolve_ref(session: Session, ref: str) -> PolicyVersion:
    match = POLICY_REF_PATTERN.match(ref)
    if match is None:
        raise _Unresolved("must be 'name', 'name@version' or 'name:alias'")
    name = match["name"]
    policy = session.scalar(select(Policy).where(Policy.name == name))
    if policy is None:
        known = ", ".join(p.name for p in list_policies(session=session)) or "none registered"
        raise _Unresolved(f"unknown policy {name!r} (known: {known})")
    if match["version"]:
        version = next((v for v in policy.versions if v.version == int(match["version"])), None)
        if version is None:
            raise _Unresolved(f"policy {name!r} has no version {match['version']}")
        return version
    alias_name = match["alias"] or DEFAULT_ALIAS
    alias = _alias(policy, alias_name)
    if alias is not None:
        return alias.version
    if match["alias"]:
        raise _Unresolved(f"policy {name!r} has no alias {alias_name!r}")
    if not policy.versions:
        raise _Unresolved(f"policy {name!r} has no versions yet")
    return policy.versions[-1]


def resolve_policy(*, session: Session, ref: str | None, default_policy: str | None,
                   field: str = "policy", task: Task | None = None) -> PolicyVersion | None:
    """The version a reference names: 'name' (its default alias, else latest), 'name@v' or 'name:alias'.

    With no reference, the service's configured default (`Settings.default_policy`, a reference too).
    Left unset, that is the core's default designer for `task` (`core_default_policy(task)`), from the registry
    when it is registered, else None: the worker then runs the core's default designer itself. A default
    that was set explicitly must resolve. Raises InvalidField naming `field` when a reference does not.
    """
    if ref is None and default_policy is None:
        ref = core_default_policy(task)
        if session.scalar(select(Policy.id).where(Policy.name == ref)) is None:
            return None
    try:
        return _resolve_ref(session, ref if ref is not None else str(default_policy))
    except _Unresolved as exc:
        if ref is None:
            raise InvalidField(field, f"the configured default policy {default_policy!r} does not resolve: "
                                      f"{exc}") from None
        raise InvalidField(field, str(exc)) from None


def register_version(*, session: Session, name: str, data: bytes, algorithm: str, catalog: str,
                     metadata: dict[str, Any], metrics: dict[str, Any],
                     designer_mode: DesignMode = DEFAULT_DESIGNER_MODE, source_job_id: int | None = None,
                     source: str = "", description: str = "") -> PolicyVersion:
    """Store the artifact and add the next version of `name` (creating the name if new), designing
    in `designer_mode` ("greedy" | "search"; InvalidField naming designer_mode otherwise)."""
    if designer_mode not in DESIGN_MODES:
        raise InvalidField("designer_mode", f"must be one of {', '.join(DESIGN_MODES)} (got {designer_mode!r})")
    sha256 = put_artifact(session=session, data=data)
    policy = session.scalar(select(Policy).where(Policy.name == name))
    if policy is None:
        policy = Policy(name=name, description=description)
        session.add(policy)
        session.flush()
    for _ in range(5):
        latest = session.scalar(select(func.max(PolicyVersion.version)).where(PolicyVersion.policy_id == policy.id))
        row = PolicyVersion(policy_id=policy.id, version=(latest or 0) + 1, sha256=sha256, algorithm=algorithm,
                            catalog=catalog, meta=metadata, metrics=metrics, designer_mode=designer_mode,
                            source_job_id=source_job_id, source=source)
        try:
            with session.begin_nested():
                session.add(row)
                session.flush()
        except IntegrityError:  # another writer took that number; take the next one
            continue
        session.refresh(policy)
        return row
    raise RuntimeError(f"could not number a new version of {name!r}")


def set_alias(*, session: Session, name: str, alias: str, version: int, actor: str) -> PolicyAlias:
    """Point `name:alias` at a version, recording the move in the audit history."""
    policy = get_policy(session=session, name=name)
    target = next((v for v in policy.versions if v.version == version), None)
    if target is None:
        raise InvalidField("version", f"policy {name!r} has no version {version}")
    row = _alias(policy, alias)
    previous = row.version.version if row is not None else None
    if row is None:
        row = PolicyAlias(policy_id=policy.id, alias=alias, version_id=target.id, updated_at=utcnow())
        session.add(row)
    else:
        row.version_id, row.updated_at = target.id, utcnow()
    session.add(AliasEvent(policy_id=policy.id, alias=alias, from_version=previous, to_version=version,
                           actor=actor))
    session.flush()
    session.refresh(row)
    session.refresh(policy)
    return row
