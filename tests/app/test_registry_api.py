"""The policy registry: versions, aliases with history, resolution for designs, the artifact store."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import update

from app.core.config import Settings
from app.core.db import dispose_engines, session_scope
from app.core.problems import InvalidField
from app.main import create_app
from app.models import Artifact
from app.services.registry import (
    ArtifactCorrupt,
    artifact_path,
    core_default_policy,
    put_artifact,
    register_version,
    set_alias,
)
from armforge.designers import default_designer
from armforge.task import Task


def register(settings: Settings, name: str, data: bytes, *, default: bool = False, **extra: Any) -> int:
    with session_scope(settings) as session:
        version = register_version(session=session, name=name, data=data, algorithm="dqn", catalog="hebi-x",
                                   metadata={"seed": 1}, metrics={"validation_success": 0.8}, source="test",
                                   **extra)
        if default:
            set_alias(session=session, name=name, alias="default", version=version.version, actor="test")
        return version.version


def test_versions_are_auto_numbered_and_browsable(client: TestClient, settings: Settings) -> None:
    assert register(settings, "arm-dqn", b"one", default=True) == 1
    assert register(settings, "arm-dqn", b"two") == 2
    listing = client.get("/policies").json()["items"]
    assert listing == [{"name": "arm-dqn", "description": "", "latest_version": 2, "aliases": {"default": 1}}]
    policy = client.get("/policies/arm-dqn").json()
    assert [v["version"] for v in policy["versions"]] == [1, 2]
    version = client.get("/policies/arm-dqn/versions/2").json()
    import hashlib

    assert version["sha256"] == hashlib.sha256(b"two").hexdigest()
    assert version["metrics"] == {"validation_success": 0.8} and version["aliases"] == []
    assert version["designer_mode"] == "search"  # the core's default mode when none was registered
    assert client.get("/policies/arm-dqn/versions/3").status_code == 404
    assert client.get("/policies/nobody").status_code == 404
    assert client.get("/policies/Bad%20Name").status_code == 422


def test_moving_an_alias_needs_a_key_and_is_audited(client: TestClient, settings: Settings, api_key: str) -> None:
    register(settings, "arm-dqn", b"one", default=True)
    register(settings, "arm-dqn", b"two")
    url = "/policies/arm-dqn/aliases/default"
    assert client.put(url, json={"version": 2}).status_code == 401
    assert client.put(url, json={"version": 2}, headers={"X-API-Key": "wrong"}).status_code == 401
    moved = client.put(url, json={"version": 2}, headers={"Authorization": f"Bearer {api_key}"})
    assert moved.status_code == 200 and moved.json()["version"] == 2
    champion = client.put("/policies/arm-dqn/aliases/champion", json={"version": 1}, headers={"X-API-Key": api_key})
    assert champion.status_code == 200
    history = client.get("/policies/arm-dqn").json()["alias_history"]
    assert [(e["alias"], e["from_version"], e["to_version"], e["actor"]) for e in history] == [
        ("default", None, 1, "test"), ("default", 1, 2, "tester"), ("champion", None, 1, "tester")]
    bad = client.put(url, json={"version": 9}, headers={"X-API-Key": api_key})
    assert bad.status_code == 422 and "version" in bad.json()["detail"]
    assert client.put(url, json={"version": "2"}, headers={"X-API-Key": api_key}).status_code == 422
    assert client.put(url, json={"version": 1, "x": 1}, headers={"X-API-Key": api_key}).status_code == 422
    assert client.put("/policies/nobody/aliases/default", json={"version": 1},
                      headers={"X-API-Key": api_key}).status_code == 404


@pytest.mark.parametrize(("ref", "expected"), [("arm-dqn", 1), ("arm-dqn@2", 2), ("arm-dqn:default", 1),
                                               ("arm-dqn:champion", 2)])
def test_designs_resolve_policy_references(client: TestClient, settings: Settings, ref: str,
                                           expected: int) -> None:
    register(settings, "arm-dqn", b"one", default=True)
    register(settings, "arm-dqn", b"two")
    with session_scope(settings) as session:
        set_alias(session=session, name="arm-dqn", alias="champion", version=2, actor="test")
    response = client.post("/designs", json={"goal": {"position": [0.3, 0.2, 0.2]}, "policy": ref})
    assert response.status_code == 202, response.text
    assert response.json()["policy"] == {"name": "arm-dqn", "version": expected}
    listed = client.get("/designs", params={"policy": "arm-dqn"}).json()["items"]
    assert [d["id"] for d in listed] == [response.json()["id"]]


def test_unknown_alias_or_version_is_422(client: TestClient, settings: Settings) -> None:
    register(settings, "arm-dqn", b"one", default=True)
    for ref in ("arm-dqn:nope", "arm-dqn@5", "other"):
        response = client.post("/designs", json={"goal": {"position": [0.3, 0.2, 0.2]}, "policy": ref})
        assert response.status_code == 422 and response.json()["errors"][0]["field"] == "policy"


def test_no_registered_policy_leaves_the_choice_to_the_designer(client: TestClient, settings: Settings) -> None:
    """Other names holding a `default` alias are not the default: with the core's default designer
    unregistered, the design carries no version and the worker runs the core's default designer."""
    register(settings, "aaa-dqn", b"first by name", default=True)
    body = client.post("/designs", json={"goal": {"position": [0.3, 0.2, 0.2]}}).json()
    assert body["policy"] is None


AXIS_TASK = {"task": {"goals": [{"position": [0.3, 0.2, 0.2], "tool_axis": [0, 0, -1]}]}}
"""A request whose task is not a plain goal (armforge.designers.plain_goal): the core's default designer for it is
hebi-x-dqn's search."""
PLAIN = {"goal": {"position": [0.3, 0.2, 0.2]}}


def _default_for(settings: Settings, request: dict[str, Any] | None = None, **overrides: Any) -> dict[str, Any]:
    """POST /designs of `request` (None: AXIS_TASK) without a policy to an app with these settings; the response
    body."""
    with TestClient(create_app(settings.model_copy(update=overrides)), raise_server_exceptions=False) as client:
        response = client.post("/designs", json=AXIS_TASK if request is None else request)
    dispose_engines()
    body: dict[str, Any] = response.json()
    body["status_code"] = response.status_code
    return body


def test_the_default_policy_is_configuration_never_alphabetical(client: TestClient, settings: Settings) -> None:
    assert core_default_policy() == default_designer("hebi-x").policy == "hebi-x-dqn"
    register(settings, "aaa-dqn", b"first by name", default=True)
    register(settings, core_default_policy(), b"core default v1")
    register(settings, core_default_policy(), b"core default v2")
    assert _default_for(settings)["policy"] == {"name": "hebi-x-dqn", "version": 2}  # no alias: its latest
    with session_scope(settings) as session:
        set_alias(session=session, name="hebi-x-dqn", alias="default", version=1, actor="test")
    assert _default_for(settings)["policy"] == {"name": "hebi-x-dqn", "version": 1}
    assert _default_for(settings, default_policy="aaa-dqn")["policy"] == {"name": "aaa-dqn", "version": 1}
    assert _default_for(settings, default_policy="hebi-x-dqn@2")["policy"] == {"name": "hebi-x-dqn", "version": 2}
    missing = _default_for(settings, default_policy="gone-dqn")
    assert missing["status_code"] == 422 and missing["errors"][0]["field"] == "policy"
    assert "configured default policy 'gone-dqn'" in missing["detail"]


def test_a_plain_goal_s_default_is_the_hybrid_guide(client: TestClient, settings: Settings) -> None:
    """Unconfigured, the default follows the core's choice per task (armforge.designers.default_designer): the
    hybrid for a plain goal, the DQN otherwise, each from the registry when registered; a configured default is
    used for every task."""
    plain = PLAIN
    register(settings, "hebi-x-dqn", b"dqn v1")
    assert core_default_policy(Task.single((0.3, 0.2, 0.2))) == "hebi-x-hybrid"
    assert _default_for(settings, plain)["policy"] is None  # the hybrid is not registered: the worker runs it
    register(settings, "hebi-x-hybrid", b"hybrid v1")
    assert _default_for(settings, plain)["policy"] == {"name": "hebi-x-hybrid", "version": 1}
    assert _default_for(settings)["policy"] == {"name": "hebi-x-dqn", "version": 1}
    assert _default_for(settings, plain, default_policy="hebi-x-dqn")["policy"] == {"name": "hebi-x-dqn", "version": 1}


def test_a_version_keeps_the_designer_mode_it_was_registered_with(client: TestClient, settings: Settings) -> None:
    register(settings, "arm-dqn", b"one")
    register(settings, "arm-dqn", b"two", designer_mode="greedy")
    versions = client.get("/policies/arm-dqn").json()["versions"]
    assert [v["designer_mode"] for v in versions] == ["search", "greedy"]
    assert client.get("/policies/arm-dqn/versions/2").json()["designer_mode"] == "greedy"
    with pytest.raises(InvalidField, match="designer_mode"):
        register(settings, "arm-dqn", b"three", designer_mode="beam")


def test_artifacts_are_content_addressed_and_verified(tmp_path: Path, client: TestClient,
                                                      settings: Settings) -> None:
    with session_scope(settings) as session:
        digest = put_artifact(session=session, data=b"weights")
        assert put_artifact(session=session, data=b"weights") == digest
        path = artifact_path(session=session, sha256=digest, cache_dir=tmp_path)
        assert path.read_bytes() == b"weights" and path.parent == tmp_path
        path.write_bytes(b"tampered cache")  # a bad cached copy is replaced from the store
        assert artifact_path(session=session, sha256=digest, cache_dir=tmp_path).read_bytes() == b"weights"
        assert artifact_path(session=session, sha256=digest, cache_dir=tmp_path) == path  # verified: remembered
        path.write_bytes(b"weightz")  # the same size, rewritten in place after it was verified: hashed again
        assert artifact_path(session=session, sha256=digest, cache_dir=tmp_path).read_bytes() == b"weights"
        session.execute(update(Artifact).values(data=b"tampered store"))
        path.unlink()
        with pytest.raises(ArtifactCorrupt, match="sha256"):
            artifact_path(session=session, sha256=digest, cache_dir=tmp_path)
        for bad in ("../" * 3 + "etc/passwd", "0" * 63, "g" * 64):
            with pytest.raises(ArtifactCorrupt):
                artifact_path(session=session, sha256=bad, cache_dir=tmp_path)
