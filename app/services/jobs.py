"""What every job submission does once its row is built: commit it, then publish its task."""

from __future__ import annotations

from typing import TypeVar

from celery import Celery
from sqlalchemy.orm import Session

from app.core.problems import ServiceUnavailable
from app.core.queue import BrokerUnavailable, enqueue
from app.models import Design, TrainingJob

Job = TypeVar("Job", Design, TrainingJob)


def store_and_enqueue(*, session: Session, celery_app: Celery, row: Job, task: str) -> Job:
    """Commit `row` (status queued), then publish `task(row.id)`; if the broker refuses, delete the row
    again and answer 503, so a job is never stored without its message."""
    session.add(row)
    session.commit()
    try:
        enqueue(celery_app, task, row.id)
    except BrokerUnavailable as exc:
        session.delete(row)
        session.commit()
        raise ServiceUnavailable(f"the job queue is unavailable; nothing was stored ({exc})") from exc
    return row
