"""Self-tests a worker records in `service_checks` for /readyz."""

from __future__ import annotations

import logging

from app.core.config import Settings
from app.core.db import session_scope
from app.models import ServiceCheck, utcnow

log = logging.getLogger("armforge.worker")


def record_check(settings: Settings, *, name: str, ok: bool, detail: dict[str, object], reporter: str) -> None:
    with session_scope(settings) as session:
        row = session.get(ServiceCheck, name)
        if row is None:
            session.add(ServiceCheck(name=name, ok=ok, detail=detail, reporter=reporter, checked_at=utcnow()))
        else:
            row.ok, row.detail, row.reporter, row.checked_at = ok, detail, reporter, utcnow()


def record_renderer_self_test(settings: Settings, *, reporter: str) -> bool:
    """Run armforge.render.self_test() (its probes run in child processes) and store the outcome."""
    from armforge.render import self_test

    status = self_test()
    log.info("renderer self-test: %s ok=%s %s", status.backend, status.ok, status.detail)
    record_check(settings, name="renderer", ok=status.ok,
                 detail={"backend": status.backend, "detail": status.detail}, reporter=reporter)
    return status.ok
