"""The job lease: claim a row with compare-and-set, keep it with heartbeats, write results fenced by it.

A delivery may arrive twice (late acks, a reconciler re-send, a Redis visibility timeout). Only the
delivery whose UPDATE moves the row from `queued` (or from `running` with a stale heartbeat) to
`running` under its own `lease_owner` does the work; every later write checks that owner.
"""

from __future__ import annotations

import datetime as dt
import logging
import os
import socket
import threading
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from sqlalchemy import or_, update

from app.core.config import Settings
from app.core.db import rows_changed, session_scope
from app.models import Design, TrainingJob, utcnow
from app.status import ImageStatus, JobStatus

log = logging.getLogger("armforge.worker")

JobModel = type[Design] | type[TrainingJob]


def failed_values(model: JobModel) -> dict[str, Any]:
    """What a failed row of `model` gets besides its status: a failed design will never get a picture."""
    return {"image_status": ImageStatus.NONE} if model is Design else {}


def new_owner() -> str:
    """A lease owner unique to this delivery: host, pid and a random suffix."""
    return f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"


def claim(settings: Settings, model: JobModel, job_id: int, owner: str) -> bool:
    """True when this delivery now holds the job's lease (queued, or running with a stale heartbeat)."""
    now = utcnow()
    stale_before = now - dt.timedelta(seconds=settings.stale_after_s)
    with session_scope(settings) as session:
        claimed = rows_changed(
            session,
            update(model)
            .where(model.id == job_id, model.attempts < settings.max_attempts,
                   or_(model.status == JobStatus.QUEUED,
                       (model.status == JobStatus.RUNNING) & (model.heartbeat_at < stale_before)))
            .values(status=JobStatus.RUNNING, lease_owner=owner, heartbeat_at=now, attempts=model.attempts + 1,
                    started_at=now)
        )
        if claimed:
            return True
        # Out of attempts: end the job rather than leave it queued forever.
        session.execute(
            update(model)
            .where(model.id == job_id, model.attempts >= settings.max_attempts,
                   or_(model.status == JobStatus.QUEUED,
                       (model.status == JobStatus.RUNNING) & (model.heartbeat_at < stale_before)))
            .values(status=JobStatus.FAILED, finished_at=now, lease_owner=None, **failed_values(model),
                    error=f"gave up after {settings.max_attempts} attempts (the worker was lost each time)")
        )
    return False


def fenced_update(settings: Settings, model: JobModel, job_id: int, owner: str, **values: Any) -> bool:
    """Write `values` only while `owner` still holds the lease; False when the lease was lost."""
    with session_scope(settings) as session:
        return bool(rows_changed(
            session,
            update(model).where(model.id == job_id, model.lease_owner == owner, model.status == JobStatus.RUNNING)
            .values(**values)))


def finish(settings: Settings, model: JobModel, job_id: int, owner: str, status: JobStatus,
           **values: Any) -> bool:
    """Move a leased job to a final status (fenced), releasing the lease (a failed design's picture: none)."""
    if status == JobStatus.FAILED:
        values = {**failed_values(model), **values}
    return fenced_update(settings, model, job_id, owner, status=status, finished_at=utcnow(), lease_owner=None,
                         **values)


class Heartbeat:
    """A lease kept fresh every `interval_s` by the process's one heartbeat thread; `lost` is set once the
    lease is gone.

    Every lease of a process shares one daemon thread (`_Beater`), started on first use in that process (a
    forked pool child starts its own), so a design does not start and join a thread of its own (that cost
    ~1 ms of the pool child's time a design: docs/BENCHMARKS.md, "Service").
    """

    def __init__(self, settings: Settings, model: JobModel, job_id: int, owner: str) -> None:
        self.settings, self.model, self.job_id, self.owner = settings, model, job_id, owner
        self.lost = threading.Event()
        self.due = 0.0

    def beat(self) -> None:
        """Refresh the lease once (from the heartbeat thread); a lost lease sets `lost`."""
        try:
            if not fenced_update(self.settings, self.model, self.job_id, self.owner, heartbeat_at=utcnow()):
                self.lost.set()
        except Exception:  # a transient database error: try again next beat
            log.warning("heartbeat for %s %s failed", self.model.__tablename__, self.job_id, exc_info=True)

    def start(self) -> None:
        _beater().add(self)

    def stop(self) -> None:
        """No beat is scheduled after this returns (one already under way is fenced by the lease like any write)."""
        _beater().remove(self)


class _Beater:
    """The one thread of a process that refreshes its leases, each on its own schedule."""

    def __init__(self) -> None:
        self.pid = os.getpid()
        self._wake = threading.Condition()
        self._beats: set[Heartbeat] = set()
        self._thread = threading.Thread(target=self._run, name="heartbeats", daemon=True)
        self._thread.start()

    def add(self, beat: Heartbeat) -> None:
        with self._wake:
            beat.due = time.monotonic() + beat.settings.heartbeat_interval_s
            self._beats.add(beat)
            self._wake.notify()

    def remove(self, beat: Heartbeat) -> None:
        with self._wake:
            self._beats.discard(beat)

    def _run(self) -> None:
        while True:
            with self._wake:
                now = time.monotonic()
                due = [beat for beat in self._beats if beat.due <= now]
                if not due:
                    self._wake.wait(min((beat.due for beat in self._beats), default=now + 60) - now)
                    continue
                for beat in due:
                    beat.due = now + beat.settings.heartbeat_interval_s
            for beat in due:
                with self._wake:
                    if beat not in self._beats:  # stopped meanwhile
                        continue
                beat.beat()
                if beat.lost.is_set():
                    self.remove(beat)


_beaters: list[_Beater] = []
_beaters_lock = threading.Lock()


def _beater() -> _Beater:
    """This process's heartbeat thread (a fresh one in a forked child: threads do not survive a fork)."""
    with _beaters_lock:
        if not _beaters or _beaters[0].pid != os.getpid():
            _beaters[:] = [_Beater()]
        return _beaters[0]


@contextmanager
def heartbeat(settings: Settings, model: JobModel, job_id: int, owner: str) -> Iterator[Heartbeat]:
    beat = Heartbeat(settings, model, job_id, owner)
    beat.start()
    try:
        yield beat
    finally:
        beat.stop()
