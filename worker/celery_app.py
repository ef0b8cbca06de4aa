"""The Celery app the worker runs: `celery -A worker.celery_app worker -Q designs,training`.

Configuration is added lazily (`add_defaults` with a callable), so importing this module reads no
settings; the shared config lives in app.core.queue. Signals:

- worker_init (the parent, before it forks): the renderer self-test (its probes run in child
  processes; it sets MUJOCO_GL, which the forked children inherit) is recorded in the database.
- worker_process_init (each child): drop database connections inherited from the parent.
- worker_ready (the parent): start the reconciler thread.
The parent never imports torch or pybullet; only task code in the children does.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
from typing import Any

from celery import Celery
from celery.signals import worker_init, worker_process_init, worker_ready, worker_shutdown

from app.core.config import get_settings
from app.core.queue import celery_config

log = logging.getLogger("armforge.worker")

celery_app = Celery("armforge", include=["worker.tasks"])
celery_app.add_defaults(lambda: {**celery_config(get_settings()), "worker_proc_alive_timeout": 60.0})

_stop_reconciler = threading.Event()


@worker_init.connect
def _record_renderer(**_: Any) -> None:
    if os.environ.get("ARMFORGE_SKIP_RENDER_SELF_TEST") == "1":
        return
    from worker.checks import record_renderer_self_test

    record_renderer_self_test(get_settings(), reporter=f"{socket.gethostname()}:{os.getpid()}")


@worker_process_init.connect
def _child_init(**_: Any) -> None:
    from app.core.db import forget_engines

    forget_engines()
    from worker.tasks import warm_up

    warm_up()


@worker_ready.connect
def _start_reconciler(sender: Any = None, **_: Any) -> None:
    from worker.reconciler import run_forever

    thread = threading.Thread(target=run_forever, args=(get_settings(), celery_app, _stop_reconciler),
                              name="armforge-reconciler", daemon=True)
    thread.start()


@worker_shutdown.connect
def _stop(**_: Any) -> None:
    _stop_reconciler.set()
