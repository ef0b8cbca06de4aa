"""End to end with a real Celery worker: on Redis + PostgreSQL, and on the embedded default."""

from __future__ import annotations

import io

import numpy as np
import pytest
from fastapi.testclient import TestClient
from PIL import Image
from sqlalchemy import func, select

from app.core.config import Settings
from app.core.db import session_scope
from app.core.queue import DESIGN_TASK, make_celery
from app.main import create_app
from app.models import Design
from armforge.arrangement import Arrangement
from armforge.catalog import load_catalog
from armforge.experiments.verify import urdf_tip_m
from armforge.kinematics import end_effector_position
from armforge.urdf import joint_names
from tests.app.test_migrations import check_round_trip
from tests.conftest import PostgresServer, free_port
from tests.integration.conftest import Stack

pytestmark = pytest.mark.integration

GOAL = {"goal": {"position": [0.3, 0.2, 0.2]}}


def finished(body: dict[str, object]) -> bool:
    return body["status"] in ("succeeded", "failed", "cancelled")


def tool_position_m(body: dict[str, object]) -> np.ndarray:
    """Where the returned arm puts its tool at the returned joint angles, by numpy forward kinematics
    (armforge.kinematics), not by the PyBullet path the worker's reach check used."""
    data = body["arrangement"]
    assert isinstance(data, dict)
    arrangement = Arrangement.from_json(load_catalog(data["catalog"]), data)
    angles = body["ik_solution"]
    assert isinstance(angles, dict) and sorted(angles) == sorted(joint_names(arrangement))
    return end_effector_position(arrangement, [angles[name] for name in joint_names(arrangement)])


@pytest.fixture(params=["production", "embedded"])
def stack(request: pytest.FixtureRequest) -> Stack:
    return request.getfixturevalue(f"{request.param}_stack")


def test_a_design_is_designed_verified_and_rendered(stack: Stack) -> None:
    response = stack.client.post("/designs", json=GOAL)
    assert response.status_code == 202
    location = response.headers["location"]
    body = stack.wait_for(location, lambda b: finished(b) and b["image_status"] != "pending")
    assert body["status"] == "succeeded", body
    assert body["policy"] == {"name": "tiny-dqn", "version": 1}
    assert body["ik_solution"] and body["arrangement"]["modules"]
    # The design really reaches: numpy FK at the returned angles lands within the tolerance of the goal,
    # at the distance the service reported.
    goal = np.array(GOAL["goal"]["position"])
    error = float(np.linalg.norm(tool_position_m(body) - goal))
    assert body["reached"] is True and error < body["tolerance_m"] <= 0.02
    assert error == pytest.approx(body["position_error_m"], abs=1e-6)
    assert body["image_status"] == "ready"
    image = stack.client.get(f"{location}/image.png")
    assert Image.open(io.BytesIO(image.content)).size == (800, 600)
    urdf = stack.client.get(f"{location}/urdf")
    assert urdf.headers["content-type"].startswith("application/xml") and "<robot" in urdf.text
    # and the URDF the service hands out puts the tool there too (yourdfpy's FK, a third implementation)
    np.testing.assert_allclose(urdf_tip_m(urdf.text, body["ik_solution"]), tool_position_m(body), atol=1e-6)
    assert stack.client.get("/readyz").json()["ready"] is True


def test_a_duplicate_delivery_runs_once(stack: Stack) -> None:
    design_id = stack.client.post("/designs", json=GOAL).json()["id"]
    make_celery(stack.settings).send_task(DESIGN_TASK, args=[design_id], queue="designs")
    stack.wait_for(f"/designs/{design_id}", finished)
    with session_scope(stack.settings) as session:
        row = session.get(Design, design_id)
        assert row is not None and row.attempts == 1 and row.status == "succeeded"


def test_training_registers_a_policy_that_then_designs(stack: Stack) -> None:
    headers = {"X-API-Key": stack.api_key}
    job = {"algorithm": "dqn", "catalog": "hebi-x", "episodes": 20, "seed": 2, "policy_name": "it-dqn"}
    response = stack.client.post("/training-jobs", json=job, headers=headers)
    assert response.status_code == 202, response.text
    body = stack.wait_for(response.headers["location"], finished, timeout_s=120)
    assert body["status"] == "succeeded", body
    assert body["progress"]["episode"] == 20 and body["metrics"]
    policy = body["policy"]
    assert policy["name"] == "it-dqn"
    version = stack.client.get(f"/policies/it-dqn/versions/{policy['version']}").json()
    assert version["source_job_id"] == body["id"] and len(version["sha256"]) == 64
    design = stack.client.post("/designs", json={**GOAL, "policy": f"it-dqn@{policy['version']}"}).json()
    done = stack.wait_for(f"/designs/{design['id']}", finished)
    assert done["status"] == "succeeded" and done["policy"] == policy


def test_a_running_training_job_cancels_cooperatively(stack: Stack) -> None:
    headers = {"X-API-Key": stack.api_key}
    job = {"algorithm": "dqn", "catalog": "hebi-x", "episodes": 5000, "seed": 0}
    location = stack.client.post("/training-jobs", json=job, headers=headers).headers["location"]
    stack.wait_for(location, lambda b: b["progress"]["episode"] > 0, timeout_s=60)
    assert stack.client.post(f"{location}/cancel", headers=headers).status_code == 202
    body = stack.wait_for(location, finished, timeout_s=60)
    assert body["status"] == "cancelled" and 0 < body["progress"]["episode"] < 5000


def test_the_postgres_cluster_lives_outside_pytest_s_temp_root(postgres_server: PostgresServer,
                                                                tmp_path_factory: pytest.TempPathFactory) -> None:
    # Another pytest session resets that root to 0700, which would lock the cluster's own user out mid-run.
    root = tmp_path_factory.getbasetemp().parent
    assert not postgres_server.datadir.resolve().is_relative_to(root.resolve())
    assert postgres_server.create_database("alive").startswith("postgresql+psycopg://")


def test_postgres_migrations_upgrade_downgrade_upgrade(postgres_server: PostgresServer) -> None:
    check_round_trip(Settings(database_url=postgres_server.create_database("mig")))


def test_broker_down_on_postgres_is_503_and_nothing_is_stored(production_stack: Stack) -> None:
    settings = production_stack.settings
    down = Settings(data_dir=settings.data_dir, database_url=settings.database_url,
                    redis_url=f"redis://127.0.0.1:{free_port()}/0", publish_timeout_s=1)
    with session_scope(settings) as session:
        before = session.scalar(select(func.count(Design.id)))
    with TestClient(create_app(down), raise_server_exceptions=False) as client:
        response = client.post("/designs", json=GOAL)
    assert response.status_code == 503 and response.headers["content-type"] == "application/problem+json"
    with session_scope(settings) as session:
        assert session.scalar(select(func.count(Design.id))) == before
