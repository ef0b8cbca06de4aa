"""/healthz, /readyz, the OpenAPI document, and the rule that app/ never imports torch or pybullet."""

from __future__ import annotations

import subprocess
import sys

from fastapi.testclient import TestClient

from app.core.config import Settings
from app.main import create_app
from tests.conftest import free_port
from worker.checks import record_check


def test_healthz(client: TestClient) -> None:
    assert client.get("/healthz").json() == {"status": "ok"}


def test_readyz_waits_for_a_worker_renderer_report(client: TestClient, settings: Settings) -> None:
    response = client.get("/readyz")
    assert response.status_code == 503
    checks = response.json()["checks"]
    assert checks["database"]["ok"] and checks["broker"]["ok"] and not checks["renderer"]["ok"]
    record_check(settings, name="renderer", ok=True, detail={"backend": "osmesa", "detail": "fine"}, reporter="t")
    ready = client.get("/readyz")
    assert ready.status_code == 200 and ready.json()["ready"] is True
    record_check(settings, name="renderer", ok=False, detail={"detail": "blank"}, reporter="t")
    assert client.get("/readyz").status_code == 503


def test_readyz_reports_an_unreachable_broker(settings: Settings) -> None:
    down = Settings(data_dir=settings.data_dir, redis_url=f"redis://127.0.0.1:{free_port()}/0", publish_timeout_s=1)
    with TestClient(create_app(down)) as client:
        record_check(down, name="renderer", ok=True, detail={}, reporter="t")
        body = client.get("/readyz").json()
    assert body["ready"] is False and body["checks"]["broker"]["ok"] is False and body["checks"]["database"]["ok"]


def test_openapi_declares_problem_json_errors_and_security(client: TestClient) -> None:
    schema = client.get("/openapi.json").json()
    post = schema["paths"]["/designs"]["post"]
    assert "application/problem+json" in post["responses"]["422"]["content"]
    assert "application/problem+json" in post["responses"]["503"]["content"]
    assert "Problem" in schema["components"]["schemas"]
    assert schema["paths"]["/training-jobs"]["post"]["security"]
    assert "security" not in post  # designing is open
    assert schema["paths"]["/designs/{design_id}/urdf"]["get"]["responses"]["200"]["content"] == {
        "application/xml": {"schema": {"type": "string"}}}


def test_the_api_never_imports_torch_or_pybullet() -> None:
    code = ("import sys; from app.main import create_app; from fastapi.testclient import TestClient; "
            "import tempfile; from app.core.config import Settings; "
            "c = TestClient(create_app(Settings(data_dir=tempfile.mkdtemp()))); c.__enter__(); "
            "c.post('/designs', json={'goal': {'position': [0.3, 0.2, 0.2]}}); "
            "print(sorted(m for m in ('torch', 'pybullet', 'mujoco') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-W", "ignore", "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stderr
