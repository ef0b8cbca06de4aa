"""/healthz (the process answers) and /readyz (database at head, broker reachable, renderer self-test).

The renderer is not imported here (app/ never imports pybullet or mujoco): each worker runs
`armforge.render.self_test()` at start and records the outcome in `service_checks`; /readyz reads it.
"""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse

from app.api.deps import CeleryDep, SessionDep, SettingsDep
from app.core.db import get_engine
from app.core.migrate import current_revision, head_revision
from app.core.queue import broker_reachable
from app.models import ServiceCheck
from app.schemas import Health, Readiness, ReadyCheck

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health)
def healthz() -> Health:
    """Alive."""
    return Health(status="ok")


@router.get("/readyz", response_model=Readiness, responses={503: {"model": Readiness, "description": "Not ready"}})
def readyz(request: Request, session: SessionDep, settings: SettingsDep, celery_app: CeleryDep) -> JSONResponse:
    """Ready when the database is at the migration head, the broker answers and a worker's renderer works."""
    checks: dict[str, ReadyCheck] = {}
    try:
        current, head = current_revision(get_engine(settings)), head_revision()
        checks["database"] = ReadyCheck(ok=current == head and head is not None,
                                        detail=f"revision {current}, head {head}")
    except Exception as exc:
        checks["database"] = ReadyCheck(ok=False, detail=f"{type(exc).__name__}: {exc}"[:300])
    ok, detail = broker_reachable(celery_app, settings.publish_timeout_s)
    checks["broker"] = ReadyCheck(ok=ok, detail=detail[:300])
    try:
        row = session.get(ServiceCheck, "renderer")
        if row is None:
            checks["renderer"] = ReadyCheck(ok=False, detail="no worker has reported its renderer self-test yet")
        else:
            when = f"{row.checked_at:%Y-%m-%dT%H:%M:%SZ}"
            detail = f"{row.detail.get('detail', '')} (reported by {row.reporter} at {when})"
            checks["renderer"] = ReadyCheck(ok=row.ok, detail=detail)
    except Exception as exc:
        checks["renderer"] = ReadyCheck(ok=False, detail=f"{type(exc).__name__}: {exc}"[:300])
    body = Readiness(ready=all(c.ok for c in checks.values()), checks=checks)
    return JSONResponse(body.model_dump(), status_code=200 if body.ready else 503)
