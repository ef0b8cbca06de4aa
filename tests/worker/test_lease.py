"""The heartbeat: one thread per process keeps every lease of that process fresh."""

from __future__ import annotations

import datetime as dt
import threading
import time

from sqlalchemy import update

from app.core.config import Settings
from app.core.db import session_scope
from app.models import Design, utcnow
from worker.lease import claim, heartbeat, new_owner


def running_design(settings: Settings) -> tuple[int, str]:
    with session_scope(settings) as session:
        row = Design(goal_m=[0.3, 0.2, 0.2], weights={})
        session.add(row)
        session.flush()
        design_id = row.id
    owner = new_owner()
    assert claim(settings, Design, design_id, owner)
    with session_scope(settings) as session:  # an old heartbeat, so a refresh shows
        session.execute(update(Design).where(Design.id == design_id)
                        .values(heartbeat_at=utcnow() - dt.timedelta(seconds=30)))
    return design_id, owner


def beat_at(settings: Settings, design_id: int) -> dt.datetime:
    with session_scope(settings) as session:
        row = session.get(Design, design_id)
        assert row is not None and row.heartbeat_at is not None
        return row.heartbeat_at


def heartbeat_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name == "heartbeats"]


def test_leases_share_one_heartbeat_thread_and_stop_being_refreshed(settings: Settings) -> None:
    (first, first_owner), (second, second_owner) = running_design(settings), running_design(settings)
    old = beat_at(settings, first)
    with heartbeat(settings, Design, first, first_owner) as a, heartbeat(settings, Design, second, second_owner) as b:
        time.sleep(3 * settings.heartbeat_interval_s)
        assert beat_at(settings, first) > old + dt.timedelta(seconds=25)
        assert beat_at(settings, second) > old + dt.timedelta(seconds=25)
        assert len(heartbeat_threads()) == 1
        assert not a.lost.is_set() and not b.lost.is_set()
    time.sleep(0.05)  # a beat under way as the context ended lands (fenced, like any write)
    stopped = beat_at(settings, first)
    time.sleep(3 * settings.heartbeat_interval_s)
    assert beat_at(settings, first) == stopped  # no beat after the context ended
    assert len(heartbeat_threads()) == 1  # the thread stays for the next lease


def test_a_lost_lease_sets_lost(settings: Settings) -> None:
    design_id, owner = running_design(settings)
    with heartbeat(settings, Design, design_id, owner) as beat:
        with session_scope(settings) as session:  # another delivery took the lease over
            session.execute(update(Design).where(Design.id == design_id).values(lease_owner="someone else"))
        assert beat.lost.wait(timeout=10 * settings.heartbeat_interval_s)
