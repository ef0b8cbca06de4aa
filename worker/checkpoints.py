"""Training checkpoints every worker can read: copies in the database's content-addressed artifact store.

The trainer writes `checkpoint.pt` atomically into the job's local folder (`DATA_DIR/training/job-N/`)
every `checkpoint_every` episodes, just before it reports that episode. The worker's training
callback notices the new file and copies it into the `artifacts` table (throttled to one copy per
`checkpoint_store_interval_s`), pointing `training_jobs.checkpoint_sha256` at it with a write fenced
by the job's lease; the previous copy is deleted. A delivery that resumes the job, on any machine,
first restores that copy (sha256-verified) into its own folder, unless that folder holds a newer
checkpoint by this machine's own note (each new checkpoint gets a note of its episode beside it:
copies are throttled, so the machine that wrote one can be ahead of the store), or, for a file written
just before its worker died and never noted, by the episode the checkpoint records. When the job ends
the copy is deleted.

Why the database and not a shared folder: it needs no shared volume (the database is already
shared), and copying is cheap next to training (measured: 0.14 s for 16 MB and 0.33 s for 50 MB on
SQLite, docs/BENCHMARKS.md).
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path

from sqlalchemy import update

from app.core.config import Settings
from app.core.db import rows_changed, session_scope
from app.models import TrainingJob, utcnow
from app.services.registry import ArtifactCorrupt, drop_artifact_if_unused, fetch_artifact, put_artifact
from app.status import JobStatus

Signature = tuple[int, int, int]
"""A file's (mtime in ns, size, inode): it changes whenever the trainer replaces the checkpoint."""


def _signature(path: Path) -> Signature | None:
    try:
        stat = path.stat()
    except FileNotFoundError:
        return None
    return stat.st_mtime_ns, stat.st_size, stat.st_ino


def _note_path(path: Path) -> Path:
    return path.with_name(path.name + ".episode.json")


def local_episode(path: Path) -> int | None:
    """The episode of the checkpoint at `path` as this machine's worker noted it; when the note is missing
    or is about another file, the episode the checkpoint records itself (a worker killed after the trainer
    replaced the file but before its callback noted the new one: the file is whole, writes are atomic);
    None when there is no readable checkpoint."""
    try:
        note = json.loads(_note_path(path).read_text())
        if tuple(note["signature"]) == _signature(path):
            return int(note["episode"])
    except (OSError, ValueError, KeyError, TypeError):
        pass
    return _recorded_episode(path)


def _recorded_episode(path: Path) -> int | None:
    """The "episode" a trainer's checkpoint holds (every trainer writes it), or None."""
    if not path.is_file():
        return None
    from armforge.errors import ArmforgeError
    from armforge.rl.artifacts import load_checkpoint

    try:
        episode = load_checkpoint(path).get("episode")
    except (ArmforgeError, OSError, ValueError):
        return None
    return episode if isinstance(episode, int) and not isinstance(episode, bool) else None


def _note(path: Path, signature: Signature, episode: int) -> None:
    note = _note_path(path)
    tmp = note.with_suffix(".part")
    tmp.write_text(json.dumps({"episode": episode, "signature": list(signature)}))
    os.replace(tmp, note)


def restore(settings: Settings, job_id: int, path: Path) -> int | None:
    """Make `path` hold the newest checkpoint of the job this machine can get; returns its episode when known.

    The copy in the database (written by whichever worker ran the job last) is put at `path` unless a
    checkpoint there is the same or newer by this machine's own note (copies are throttled, so the
    local file can be ahead of the stored one). With no stored copy, a checkpoint already at `path`
    is used as it is. Raises ArtifactCorrupt when the stored copy is missing or fails its sha256.
    """
    with session_scope(settings) as session:
        job = session.get(TrainingJob, job_id)
        if job is None or job.checkpoint_sha256 is None:
            return local_episode(path)
        stored_episode = job.checkpoint_episode or 0
        mine = local_episode(path)
        if mine is not None and mine >= stored_episode:
            return mine
        if not (path.is_file() and hashlib.sha256(path.read_bytes()).hexdigest() == job.checkpoint_sha256):
            fetch_artifact(session=session, sha256=job.checkpoint_sha256, dest=path)
        return job.checkpoint_episode


def store(settings: Settings, job_id: int, owner: str, data: bytes, episode: int) -> bool:
    """Copy checkpoint bytes into the store for the job, fenced by `owner`'s lease; False when the lease
    is gone (nothing is kept then). The job's previous copy is deleted."""
    with session_scope(settings) as session:
        job = session.get(TrainingJob, job_id)
        previous = job.checkpoint_sha256 if job is not None else None
        sha256 = put_artifact(session=session, data=data)
        moved = rows_changed(session, update(TrainingJob).where(
            TrainingJob.id == job_id, TrainingJob.lease_owner == owner, TrainingJob.status == JobStatus.RUNNING)
            .values(checkpoint_sha256=sha256, checkpoint_episode=episode, heartbeat_at=utcnow()))
        if not moved:
            session.rollback()
            return False
        if previous is not None and previous != sha256:
            drop_artifact_if_unused(session=session, sha256=previous)
    return True


def release(settings: Settings, job_id: int) -> None:
    """Forget a finished job's stored checkpoint and delete its copy (the job will not resume)."""
    with session_scope(settings) as session:
        job = session.get(TrainingJob, job_id)
        if job is None or job.checkpoint_sha256 is None or not job.status.final:
            return
        previous, job.checkpoint_sha256 = job.checkpoint_sha256, None
        session.flush()
        drop_artifact_if_unused(session=session, sha256=previous)


class CheckpointCopier:
    """Called after every episode with the episode count: copies a checkpoint the trainer wrote during
    that episode into the store, at most once per `interval_s` (0: every one).

    A checkpoint is recognised by its file's (mtime, size, inode) changing since the previous call; it
    was written for the episode being reported (the trainers checkpoint just before they report).
    """

    def __init__(self, settings: Settings, job_id: int, owner: str, path: Path) -> None:
        self.settings, self.job_id, self.owner, self.path = settings, job_id, owner, path
        self.interval_s = settings.checkpoint_store_interval_s
        self._signature = _signature(path)  # the checkpoint a resume started from is known already
        self._last_copy = -float("inf")
        self.copies = 0

    def __call__(self, episode: int) -> bool:
        """Copy a new checkpoint if one was written and the interval allows; False when the lease is lost.

        Every new checkpoint gets a note of its episode beside it, copied or not, so a restart on this
        machine can tell whether its own file is newer than the stored copy.
        """
        signature = _signature(self.path)
        if signature is None or signature == self._signature:
            return True
        self._signature = signature
        _note(self.path, signature, episode)
        now = time.monotonic()
        if now - self._last_copy < self.interval_s:
            return True
        self._last_copy = now
        try:
            data = self.path.read_bytes()
        except FileNotFoundError:
            return True
        if not store(self.settings, self.job_id, self.owner, data, episode):
            return False
        self.copies += 1
        return True


__all__ = ["ArtifactCorrupt", "CheckpointCopier", "release", "restore", "store"]
