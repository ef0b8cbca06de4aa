"""The embedded broker (app/core/fs_broker.py): atomic writes, and each queue's oldest message first."""

from __future__ import annotations

import time
from queue import Empty

import pytest

from app.core.config import Settings
from app.core.queue import DESIGN_TASK, RENDER_TASK, enqueue, make_celery


def test_each_queue_gives_its_own_messages_oldest_first_and_skips_unfinished_writes(settings: Settings) -> None:
    app = make_celery(settings)
    for job_id in (1, 2, 3):
        enqueue(app, DESIGN_TASK, job_id)
        enqueue(app, RENDER_TASK, 100 + job_id)
        time.sleep(0.002)  # names order by the publish time in ms (then a random uuid)
    (settings.broker_dir / ".0_half-written.designs.msg.part").write_bytes(b"{")  # a publish in progress
    with app.connection_for_write() as connection:
        channel = connection.default_channel
        designs = [channel._get("designs")["headers"]["argsrepr"] for _ in range(3)]
        renders = [channel._get("renders")["headers"]["argsrepr"] for _ in range(3)]
        with pytest.raises(Empty):
            channel._get("designs")
    assert designs == ["[1]", "[2]", "[3]"] and renders == ["[101]", "[102]", "[103]"]
    assert [p.name for p in settings.broker_dir.iterdir() if p.is_file()] == [".0_half-written.designs.msg.part"]
