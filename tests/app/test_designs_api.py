"""POST/GET /designs in-process: submission, every bad input, 404s, pagination, URDF and image routes."""

from __future__ import annotations

import json

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select, update

from app.core.config import Settings
from app.core.db import session_scope
from app.models import Design
from tests.app.conftest import queued_messages

GOAL = {"goal": {"position": [0.3, 0.2, 0.2]}}


def count_designs(settings: Settings) -> int:
    with session_scope(settings) as session:
        return int(session.scalar(select(func.count(Design.id))) or 0)


def test_post_design_queues_a_row_and_publishes_its_task(client: TestClient, settings: Settings) -> None:
    response = client.post("/designs", json={**GOAL, "weights": {"joints": 0.05, "mass": 0.2}})
    assert response.status_code == 202
    body = response.json()
    assert response.headers["location"] == f"/designs/{body['id']}"
    assert int(response.headers["retry-after"]) >= 1
    assert body["status"] == "queued"
    assert body["goal"] == {"position": [0.3, 0.2, 0.2]}
    assert body["weights"] == {"joints": 0.05, "mass": 0.2}
    assert body["links"]["urdf"] == f"/designs/{body['id']}/urdf"
    messages = queued_messages(settings)
    assert len(messages) == 1
    payload = json.loads(messages[0].read_text())
    assert payload["headers"]["task"] == "armforge.design"
    assert payload["headers"]["argsrepr"] == f"[{body['id']}]"
    polled = client.get(response.headers["location"])
    assert polled.status_code == 200 and polled.json()["status"] == "queued"


def test_default_weights_are_the_papers(client: TestClient) -> None:
    body = client.post("/designs", json=GOAL).json()
    assert body["weights"] == {"joints": 0.025, "mass": 0.1}


BAD_DESIGNS = [
    ({"goal": {"position": [0.3, 0.2]}}, "goal.position"),
    ({"goal": {"position": [0.3, 0.2, 0.2, 0.1]}}, "goal.position"),
    ({"goal": {"position": [0.3, "a", 0.2]}}, "goal.position.1"),
    ({"goal": {"position": ["0.3", 0.2, 0.2]}}, "goal.position.0"),
    ({"goal": {"position": [True, 0.2, 0.2]}}, "goal.position.0"),
    ({"goal": {"position": [3.5, 0.2, 0.2]}}, "goal.position.0"),
    ({"goal": {"position": [0.3, -9.0, 0.2]}}, "goal.position.1"),
    ({"goal": {"position": 0.3}}, "goal.position"),
    ({"goal": [0.3, 0.2, 0.2]}, "goal"),
    ({}, "goal"),
    ({**GOAL, "weights": {"joints": -0.1}}, "weights.joints"),
    ({**GOAL, "weights": {"mass": 1e9}}, "weights.mass"),
    ({**GOAL, "weights": {"mass": "heavy"}}, "weights.mass"),
    ({**GOAL, "weights": {"masses": 0.1}}, "weights.masses"),
    ({**GOAL, "colour": "red"}, "colour"),
    ({"goal": {"position": [0.3, 0.2, 0.2], "frame": "world"}}, "goal.frame"),
    ({**GOAL, "policy": "No Such Policy!"}, "policy"),
    ({**GOAL, "policy": 7}, "policy"),
    ({**GOAL, "policy": "unknown-policy"}, "policy"),
    ({**GOAL, "policy": "unknown-policy@3"}, "policy"),
    ({**GOAL, "payload_kg": -0.1}, "payload_kg"),
    ({**GOAL, "payload_kg": 25}, "payload_kg"),
    ({**GOAL, "payload_kg": 1e300}, "payload_kg"),
    ({**GOAL, "payload_kg": "0.5"}, "payload_kg"),
    ({**GOAL, "payload_kg": True}, "payload_kg"),
    ({**GOAL, "payload_kg": None}, "payload_kg"),
    ({**GOAL, "safety_factor": 0.5}, "safety_factor"),
    ({**GOAL, "safety_factor": 11}, "safety_factor"),
    ({**GOAL, "safety_factor": "2"}, "safety_factor"),
]


@pytest.mark.parametrize(("body", "field"), BAD_DESIGNS)
def test_bad_design_input_is_a_4xx_naming_the_field(client: TestClient, settings: Settings,
                                                    body: dict[str, object], field: str) -> None:
    response = client.post("/designs", json=body)
    assert response.status_code == 422, response.text
    assert response.headers["content-type"] == "application/problem+json"
    problem = response.json()
    assert problem["status"] == 422 and problem["title"]
    assert field in [e["field"] for e in problem["errors"]], problem
    assert field in problem["detail"]
    assert count_designs(settings) == 0
    assert queued_messages(settings) == []


@pytest.mark.parametrize("raw", [b"[NaN, 1]", b'{"goal": {"position": [NaN, 0.2, 0.2]}}',
                                 b'{"goal": {"position": [Infinity, 0.2, 0.2]}}',
                                 b'{"goal": {"position": [0.3, 0.2, 0.2]}, "payload_kg": NaN}',
                                 b'{"goal": {"position": [0.3, 0.2, 0.2]}, "safety_factor": Infinity}'])
def test_non_finite_goal_is_refused(client: TestClient, raw: bytes) -> None:
    response = client.post("/designs", content=raw, headers={"content-type": "application/json"})
    assert response.status_code in (400, 422), response.text
    assert response.headers["content-type"] == "application/problem+json"


def test_payload_and_safety_factor_are_stored_as_the_core_s_task(client: TestClient, settings: Settings) -> None:
    body = client.post("/designs", json={**GOAL, "payload_kg": 0.5, "safety_factor": 1.5}).json()
    assert (body["payload_kg"], body["safety_factor"]) == (0.5, 1.5)
    assert body["links"]["hrdf"] == f"/designs/{body['id']}/hrdf"
    with session_scope(settings) as session:
        row = session.get(Design, body["id"])
        assert row is not None and row.task is not None
        from armforge.task import Task

        task = Task.parse(row.task)  # what the worker hands the core
        assert (task.payload_kg, task.safety_factor, task.goal.position_m) == (0.5, 1.5, (0.3, 0.2, 0.2))
    plain = client.post("/designs", json=GOAL).json()
    assert (plain["payload_kg"], plain["safety_factor"]) == (0.0, 1.0)  # the core's defaults


@pytest.mark.parametrize(("value", "words"), [(-1, "must not be negative"), (25, "absurd (at most 10 kg)")])
def test_a_bad_payload_gets_the_core_s_message(client: TestClient, value: float, words: str) -> None:
    problem = client.post("/designs", json={**GOAL, "payload_kg": value}).json()
    assert problem["errors"] == [{"field": "payload_kg", "message": problem["errors"][0]["message"]}]
    assert words in problem["detail"] and problem["detail"].startswith("payload_kg: payload_kg")


def test_malformed_json_is_400(client: TestClient, settings: Settings) -> None:
    response = client.post("/designs", content=b'{"goal": {"position": [0.3, 0.2,', headers={
        "content-type": "application/json"})
    assert response.status_code == 400
    assert response.json()["errors"][0]["field"] == "body"
    assert count_designs(settings) == 0


def test_oversize_body_is_413(client: TestClient, settings: Settings) -> None:
    body = json.dumps({**GOAL, "policy": "x" * (settings.max_body_bytes + 10)}).encode()
    response = client.post("/designs", content=body, headers={"content-type": "application/json"})
    assert response.status_code == 413
    assert response.headers["content-type"] == "application/problem+json"

    def chunks():  # no Content-Length: the limit applies while streaming
        yield b'{"goal": {"position": [0.3, 0.2, 0.2]}, "policy": "'
        for _ in range(settings.max_body_bytes // 1000 + 2):
            yield b"x" * 1000
        yield b'"}'

    response = client.post("/designs", content=chunks(), headers={"content-type": "application/json"})
    assert response.status_code == 413
    assert count_designs(settings) == 0


@pytest.mark.parametrize("path", ["/designs/999", "/designs/999/urdf", "/designs/999/image.png",
                                  "/designs/999/thumbnail.png"])
def test_unknown_design_is_404(client: TestClient, path: str) -> None:
    response = client.get(path)
    assert response.status_code == 404
    assert response.headers["content-type"] == "application/problem+json"
    assert "999" in response.json()["detail"]


@pytest.mark.parametrize("path", ["/designs/abc", "/designs/0", "/designs/-1", "/designs/99999999999999999999"])
def test_malformed_design_id_is_422(client: TestClient, path: str) -> None:
    assert client.get(path).status_code == 422


def _finish(settings: Settings, design_id: int, *, reached: bool) -> None:
    """What a worker stores (tests/worker checks that a real one does)."""
    result = {"arrangement": {"catalog": "hebi-x", "modules": [{"name": "X5-4", "group": "actuator"}]},
              "reached": reached, "position_error_m": 0.001, "tolerance_m": 0.02, "joints": 1, "mass_kg": 0.3,
              "objective": 0.9, "ik_solution": {"joint_0": 0.5}, "end_effector_m": [0.3, 0.2, 0.2]}
    with session_scope(settings) as session:
        session.execute(update(Design).where(Design.id == design_id).values(
            status="succeeded", result=result, reached=reached, urdf="<robot name='arm'/>",
            image_status="ready", image_png=b"\x89PNG-full", thumbnail_png=b"\x89PNG-small"))


def test_the_hrdf_waits_for_the_result_then_downloads_or_is_404_when_hebi_cannot_build_it(
        client: TestClient, settings: Settings) -> None:
    design_id, unbuildable = (client.post("/designs", json=GOAL).json()["id"] for _ in range(2))
    early = client.get(f"/designs/{design_id}/hrdf")
    assert early.status_code == 409 and early.headers["content-type"] == "application/problem+json"
    hrdf = '<?xml version="1.0" encoding="UTF-8"?>\n<robot version="1.2.0"><actuator type="X8-9"/></robot>\n'
    with session_scope(settings) as session:
        for row_id, text in ((design_id, hrdf), (unbuildable, None)):
            session.execute(update(Design).where(Design.id == row_id).values(
                status="succeeded", result={"reached": True, "hrdf": text, "bill_of_materials": {"parts": []}}))
    served = client.get(f"/designs/{design_id}/hrdf")
    assert served.status_code == 200 and served.headers["content-type"].startswith("application/xml")
    assert served.headers["content-disposition"] == f'attachment; filename="design-{design_id}.hrdf"'
    assert served.text == hrdf == client.get(f"/designs/{design_id}").json()["hrdf"]
    missing = client.get(f"/designs/{unbuildable}/hrdf")
    assert missing.status_code == 404 and "HEBI's kit cannot build" in missing.json()["detail"]


def test_urdf_and_images_wait_for_the_result_then_serve_it(client: TestClient, settings: Settings) -> None:
    design_id = client.post("/designs", json=GOAL).json()["id"]
    for suffix in ("urdf", "image.png", "thumbnail.png"):
        early = client.get(f"/designs/{design_id}/{suffix}")
        assert early.status_code == 409 and early.headers["content-type"] == "application/problem+json"
    _finish(settings, design_id, reached=True)
    body = client.get(f"/designs/{design_id}").json()
    assert body["status"] == "succeeded" and body["reached"] is True
    assert body["ik_solution"] == {"joint_0": 0.5} and body["arrangement"]["modules"][0]["group"] == "actuator"
    urdf = client.get(f"/designs/{design_id}/urdf")
    assert urdf.status_code == 200 and urdf.headers["content-type"].startswith("application/xml")
    assert urdf.text == "<robot name='arm'/>"
    image = client.get(f"/designs/{design_id}/image.png")
    assert image.headers["content-type"] == "image/png" and image.content == b"\x89PNG-full"
    assert client.get(f"/designs/{design_id}/thumbnail.png").content == b"\x89PNG-small"


def test_polling_a_design_says_when_to_poll_again_until_it_and_its_picture_are_done(client: TestClient,
                                                                                   settings: Settings) -> None:
    design_id = client.post("/designs", json=GOAL).json()["id"]
    assert int(client.get(f"/designs/{design_id}").headers["retry-after"]) >= 1  # queued
    with session_scope(settings) as session:
        session.execute(update(Design).where(Design.id == design_id).values(status="succeeded"))
    assert client.get(f"/designs/{design_id}").json()["image_status"] == "pending"
    assert "retry-after" in client.get(f"/designs/{design_id}").headers  # the picture is still to come
    _finish(settings, design_id, reached=True)
    assert "retry-after" not in client.get(f"/designs/{design_id}").headers
    failed_id = client.post("/designs", json=GOAL).json()["id"]
    with session_scope(settings) as session:
        session.execute(update(Design).where(Design.id == failed_id).values(status="failed", error="no arm"))
    assert "retry-after" not in client.get(f"/designs/{failed_id}").headers  # nothing more will come


def test_head_answers_as_get_without_the_body(client: TestClient, settings: Settings) -> None:
    design_id = client.post("/designs", json=GOAL).json()["id"]
    _finish(settings, design_id, reached=True)
    for path, content_type in ((f"/designs/{design_id}", "application/json"),
                               (f"/designs/{design_id}/image.png", "image/png"), ("/designs", "application/json"),
                               ("/healthz", "application/json")):
        get, head = client.get(path), client.head(path)
        assert head.status_code == get.status_code == 200, path
        assert head.headers["content-type"].startswith(content_type) and head.content == b""
        assert head.headers["content-length"] == get.headers["content-length"] == str(len(get.content))
    missing = client.head("/designs/999")
    assert missing.status_code == 404 and missing.content == b""


def test_list_is_newest_first_with_keyset_pages_and_filters(client: TestClient, settings: Settings) -> None:
    ids = [client.post("/designs", json=GOAL).json()["id"] for _ in range(5)]
    _finish(settings, ids[1], reached=True)
    _finish(settings, ids[3], reached=False)
    seen: list[int] = []
    cursor = None
    for _ in range(5):
        params: dict[str, object] = {"limit": 2, **({"cursor": cursor} if cursor else {})}
        page = client.get("/designs", params=params).json()
        seen += [d["id"] for d in page["items"]]
        cursor = page["next_cursor"]
        if cursor is None:
            break
    assert seen == sorted(ids, reverse=True)
    reached = client.get("/designs", params={"reached": "true"}).json()["items"]
    assert [d["id"] for d in reached] == [ids[1]]
    not_reached = client.get("/designs", params={"reached": "false"}).json()["items"]
    assert [d["id"] for d in not_reached] == [ids[3]]
    unknown = client.get("/designs", params={"policy": "nobody"})  # a typo is named, not read as "no designs"
    assert unknown.status_code == 422 and "unknown policy 'nobody'" in unknown.json()["detail"], unknown.text


@pytest.mark.parametrize("params", [{"limit": 0}, {"limit": 1000}, {"limit": "x"}, {"cursor": "not-a-cursor"},
                                    {"reached": "maybe"}, {"policy": "Bad Name"}])
def test_bad_list_parameters_are_422(client: TestClient, params: dict[str, object]) -> None:
    response = client.get("/designs", params=params)
    assert response.status_code == 422
    assert response.headers["content-type"] == "application/problem+json"
    assert next(iter(params)) in response.json()["detail"]


def test_broker_down_is_503_and_nothing_is_stored(tmp_path, settings: Settings) -> None:
    from tests.conftest import free_port

    down = Settings(data_dir=settings.data_dir, redis_url=f"redis://127.0.0.1:{free_port()}/0", publish_timeout_s=1)
    with TestClient(create_app_for(down), raise_server_exceptions=False) as client:
        response = client.post("/designs", json=GOAL)
        assert response.status_code == 503, response.text
        assert response.headers["content-type"] == "application/problem+json"
        assert "retry-after" in response.headers
        assert count_designs(down) == 0
        assert client.get("/designs").json()["items"] == []


def create_app_for(settings: Settings):  # noqa: ANN201 - a FastAPI app
    from app.main import create_app

    return create_app(settings)


TWO_GOALS = {"goals": [{"position": [0.35, 0.1, 0.08], "tool_axis": [0, 0, -1]},
                       {"position": [0.1, -0.4, 0.12], "tool_axis": [0, 0, -1], "axis_tolerance_deg": 15}],
             "payload_kg": 0.3, "obstacles": [{"box": {"center": [0.3, -0.1, 0.02], "size": [0.3, 0.3, 0.04]}}]}


def test_a_task_is_stored_as_the_core_s_task_json(client: TestClient, settings: Settings) -> None:
    response = client.post("/designs", json={"task": TWO_GOALS, "weights": {"joints": 0.05, "mass": 0.1}})
    assert response.status_code == 202, response.text
    body = response.json()
    assert body["goal_count"] == 2 and body["goal"] == {"position": [0.35, 0.1, 0.08]}
    assert (body["payload_kg"], body["safety_factor"]) == (0.3, 1.0)
    assert body["task"]["goals"][1]["axis_tolerance_deg"] == 15 and body["task"]["goals"][0]["tool_axis"] == [0, 0, -1]
    assert body["task"]["goals"][0]["axis_tolerance_deg"] == 10  # the core's default, filled in
    with session_scope(settings) as session:
        row = session.get(Design, body["id"])
        assert row is not None and row.task is not None and row.goal_count == 2
        from armforge.task import Task

        task = Task.parse(row.task)  # what the worker hands the core
        assert len(task.goals) == 2 and task.payload_kg == 0.3 and len(task.obstacles) == 1
    assert len(queued_messages(settings)) == 1


def test_a_goal_may_be_a_bare_position_as_in_a_task_file(client: TestClient, settings: Settings) -> None:
    response = client.post("/designs", json={"task": {"goals": [[0.3, 0.1, 0.2], {"position": [0.1, 0.3, 0.2]}]}})
    assert response.status_code == 202, response.text
    assert [g["position"] for g in response.json()["task"]["goals"]] == [[0.3, 0.1, 0.2], [0.1, 0.3, 0.2]]
    with session_scope(settings) as session:
        row = session.get(Design, response.json()["id"])
        assert row is not None and row.task is not None and row.task["goals"][0] == {"position": [0.3, 0.1, 0.2]}


BAD_TASKS = [
    ({"goals": []}, "task.goals", "must hold 1 to 8 goals (got 0)"),
    ({"goals": [[0.3, 0.2]]}, "task.goals[0].position", "at least 3 items"),
    ({"goals": [[0.3, 0.2, 0.2], [0.3, 0.2, 4]]}, "task.goals[1].position[2]", "less than or equal to 3"),
    ({"goals": [{"position": [0.3, 0.2, 0.2]}] * 9}, "task.goals", "(got 9)"),
    ({"goals": [{"position": [0.3, 0.2, 0.2]}, {"position": [0.3, 0.2, 0.2], "tool_axis": [0, 0, -2]}]},
     "task.goals[1].tool_axis", "must be a unit vector (its length is 2)"),
    ({"goals": [{"position": [0.3, 0.2, 0.2], "axis_tolerance_deg": 5}]}, "task.goals[0].axis_tolerance_deg",
     "needs a tool_axis"),
    ({"goals": [{"position": [0.3, 0.2, 0.2], "tool_axis": [0, 0, -1], "axis_tolerance_deg": 0}]},
     "task.goals[0].axis_tolerance_deg", "more than 0"),
    ({"goals": [{"position": [0.3, 0.2, 0.2], "tool_axis": [0, 0, 1], "orientation": [0, 0, 0, 1]}]}, "task.goals[0]",
     "not both"),
    ({"goals": [{"position": [0.3, "a", 0.2]}]}, "task.goals[0].position[1]", "valid number"),
    ({"goals": [{"position": [0.3, 0.2, 9.0]}]}, "task.goals[0].position[2]", "less than or equal to 3"),
    ({"goals": [{"position": [0.3, 0.2, 0.2], "speed": 1}]}, "task.goals[0].speed", "unknown field"),
    ({"goals": [{"position": [0.3, 0.2, 0.2]}], "payload_kg": -0.5}, "task.payload_kg", "must not be negative"),
    ({"goals": [{"position": [0.3, 0.2, 0.2]}], "payload_kg": 50}, "task.payload_kg", "absurd"),
    ({"goals": [{"position": [0.3, 0.2, 0.2]}], "safety_factor": 0.5}, "task.safety_factor", "[1, 10]"),
    ({"goals": [{"position": [0.3, 0.2, 0.2]}], "tolerance_m": 0}, "task.tolerance_m", "more than 0"),
    ({"goals": [{"position": [0.3, 0.2, 0.2]}], "floor": "yes"}, "task.floor", "valid boolean"),
    ({"goals": [{"position": [0.3, 0.2, 0.2]}], "obstacles": [{"box": {"center": [0, 0, 0.02],
                                                                        "size": [0.1, 0.1, 0.1]}}]},
     "task.obstacles[0]", "covers the base"),
    ({"goals": [{"position": [0.3, 0.2, 0.2]}], "obstacles": [{"sphere": {"center": [0.3, 0.2, 0.2], "radius": 0.1}}]},
     "task.goals[0].position", "inside obstacles[0]"),
    ({"goals": [{"position": [0.3, 0.2, 0.2]}], "obstacles": [{}]}, "task.obstacles[0]", "must be"),
    ({"goals": [{"position": [0.3, 0.2, 0.2]}], "obstacles": [{"box": {"center": [0.3, 0.2, 0.0],
                                                                        "size": [0.1, 0.1, 0]}}]},
     "task.obstacles[0].box.size", "at least 0.001 m"),
    ({"goals": [{"position": [0.3, 0.2, 0.2]}], "base": [0, 0, 0]}, "task.base", "unknown field"),
]


@pytest.mark.parametrize(("task", "field", "words"), BAD_TASKS)
def test_a_bad_task_is_a_422_naming_the_field_and_nothing_is_stored(client: TestClient, settings: Settings,
                                                                    task: dict[str, object], field: str,
                                                                    words: str) -> None:
    response = client.post("/designs", json={"task": task})
    assert response.status_code == 422, response.text
    assert response.headers["content-type"] == "application/problem+json"
    problem = response.json()
    assert [e["field"] for e in problem["errors"]] == [field], problem
    assert field in problem["detail"] and words in problem["detail"], problem["detail"]
    assert count_designs(settings) == 0 and queued_messages(settings) == []


@pytest.mark.parametrize(("body", "field"), [
    ({"goal": {"position": [0.3, 0.2, 0.2]}, "task": {"goals": [{"position": [0.3, 0.2, 0.2]}]}}, "task"),
    ({"task": {"goals": [{"position": [0.3, 0.2, 0.2]}]}, "payload_kg": 0.2}, "payload_kg"),
    ({"task": {"goals": [{"position": [0.3, 0.2, 0.2]}]}, "safety_factor": 2}, "safety_factor"),
    ({"weights": {"joints": 0.1}}, "goal"),
])
def test_exactly_one_of_goal_and_task_with_the_payload_inside_a_task(client: TestClient, settings: Settings,
                                                                     body: dict[str, object], field: str) -> None:
    problem = client.post("/designs", json=body).json()
    assert problem["status"] == 422 and problem["errors"][0]["field"] == field, problem
    assert count_designs(settings) == 0


def test_a_finished_task_shows_every_goal_s_outcome(client: TestClient, settings: Settings) -> None:
    design_id = client.post("/designs", json={"task": TWO_GOALS}).json()["id"]
    goals = [{"position": g["position"], "reached": k == 0, "position_reached": True, "feasible": k == 0,
              "reason": None if k == 0 else "slot2_X5-4_joint needs 1.2 times its continuous rating",
              "position_error_m": 0.003, "axis_error_deg": 2.0, "ik_solution": {"j0": 0.1},
              "torque_nm": {"j0": 1.0}, "torque_ratio": {"j0": 0.4 if k == 0 else 1.2}, "clearance_m": 0.01}
             for k, g in enumerate(TWO_GOALS["goals"])]
    result = {"reached": False, "goals": goals, "goals_reached": 1, "reach_fraction": 0.5, "joints": 1,
              "bill_of_materials": {"parts": [], "total_mass_kg": 1.0}, "hrdf": "<robot/>"}
    with session_scope(settings) as session:
        session.execute(update(Design).where(Design.id == design_id).values(
            status="succeeded", result=result, reached=False))
    body = client.get(f"/designs/{design_id}").json()
    assert (body["goals_reached"], body["reach_fraction"], body["reached"]) == (1, 0.5, False)
    assert [g["reached"] for g in body["goals"]] == [True, False]
    assert body["goals"][1]["torque_ratio"] == {"j0": 1.2} and "1.2 times" in body["goals"][1]["reason"]
    assert body["links"]["hrdf"].endswith("/hrdf") and body["links"]["image"].endswith("/image.png")
    assert client.get("/designs", params={"goals": "several", "reached": "false"}).json()["items"][0]["id"] == design_id
    assert client.get("/designs", params={"goals": "one"}).json()["items"] == []
    assert client.get("/designs", params={"goals": "many"}).status_code == 422


def test_the_schema_documents_the_task_with_a_pick_and_place_example(client: TestClient) -> None:
    schema = client.get("/openapi.json").json()
    operation = schema["paths"]["/designs"]["post"]
    examples = operation["requestBody"]["content"]["application/json"]["examples"]
    assert len(examples["pick-and-place"]["value"]["task"]["goals"]) == 2
    assert client.post("/designs", json=examples["pick-and-place"]["value"]).status_code == 202
    assert client.post("/designs", json=examples["goal"]["value"]).status_code == 202
    components = schema["components"]["schemas"]
    for name in ("TaskIn", "TaskGoalIn", "BoxIn", "SphereIn", "ObstacleIn", "GoalResultPublic", "TaskPublic"):
        for field, spec in components[name]["properties"].items():
            assert spec.get("description") or spec.get("examples") or "$ref" in spec or "items" in spec, (name, field)
    assert "oneOf" in components["DesignCreate"]
