"""Security: keys on every mutating operation, id-only artifact routes, size and cost caps, weights_only.

The operation lists come from the app's own OpenAPI schema at test time, so an endpoint added later
is checked without touching this file: a new mutating operation must either refuse callers without a
valid key or be added, on purpose, to OPEN_MUTATIONS.
"""

from __future__ import annotations

import ast
import os
import pickle
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import torch
from fastapi.testclient import TestClient
from sqlalchemy import func, select

from app.core.config import Settings
from app.core.db import dispose_engines, session_scope
from app.core.security import new_key
from app.main import create_app
from app.models import AliasEvent, Design, TrainingJob
from tests.reliability.conftest import ROOT, SeededApp

OPEN_MUTATIONS = {"POST /designs"}
"""Mutating operations anyone may call (the brief: designing and browsing are open)."""

SAMPLE_PATH_VALUES = {"design_id": "1", "job_id": "1", "name": "fuzz-dqn", "alias": "default", "version": "1"}
SAMPLE_BODIES: dict[str, dict[str, Any]] = {
    "POST /training-jobs": {"algorithm": "dqn", "catalog": "hebi-x", "episodes": 5},
    "PUT /policies/{name}/aliases/{alias}": {"version": 1},
    "POST /training-jobs/{job_id}/cancel": {},
}


@pytest.fixture(scope="module")
def client(seeded_app: SeededApp) -> Iterator[TestClient]:
    with TestClient(seeded_app.app, raise_server_exceptions=False) as test_client:
        yield test_client


def operations(client: TestClient) -> list[tuple[str, str, dict[str, Any]]]:
    """(METHOD, path template, operation) for every operation in the live OpenAPI schema."""
    schema = client.get("/openapi.json").json()
    return [(method.upper(), path, op) for path, ops in schema["paths"].items() for method, op in ops.items()]


def concrete(path: str) -> str:
    return re.sub(r"\{(\w+)\}", lambda m: SAMPLE_PATH_VALUES[m.group(1)], path)


def counts(settings: Settings) -> tuple[int, int, int, int]:
    with session_scope(settings) as session:
        cancelled = session.scalar(select(func.count()).where(TrainingJob.cancel_requested.is_(True)))
        return (session.scalar(select(func.count(Design.id))) or 0,
                session.scalar(select(func.count(TrainingJob.id))) or 0, cancelled or 0,
                session.scalar(select(func.count(AliasEvent.id))) or 0)


def test_every_mutating_operation_refuses_missing_and_wrong_keys(client: TestClient, seeded_app: SeededApp) -> None:
    mutating = [(m, p, op) for m, p, op in operations(client) if m not in ("GET", "HEAD", "OPTIONS")]
    labels = {f"{m} {p}" for m, p, _ in mutating}
    assert labels >= {"POST /training-jobs", "POST /training-jobs/{job_id}/cancel",
                      "PUT /policies/{name}/aliases/{alias}"}, labels
    wrong = new_key()  # well-formed, never stored
    attempts = [{}, {"Authorization": f"Bearer {wrong}"}, {"X-API-Key": wrong}, {"Authorization": "Bearer "},
                {"X-API-Key": ""}, {"Authorization": f"Basic {seeded_app.api_key}"},
                {"X-API-Key": seeded_app.api_key[:-1]}, {"Authorization": f"Bearer {seeded_app.api_key}x"}]
    before = counts(seeded_app.settings)
    for method, path, op in mutating:
        label = f"{method} {path}"
        if label in OPEN_MUTATIONS:
            continue
        assert op.get("security"), f"{label} does not declare its API-key security in the OpenAPI schema"
        assert "401" in op["responses"], f"{label} does not declare 401"
        for headers in attempts:
            response = client.request(method, concrete(path), json=SAMPLE_BODIES.get(label, {}), headers=headers)
            assert response.status_code == 401, (label, headers, response.status_code, response.text)
            assert response.headers["content-type"] == "application/problem+json"
            assert response.headers["www-authenticate"].startswith("Bearer")
    assert counts(seeded_app.settings) == before, "a refused request changed the database"
    # And the right key gets past the check (so the 401s above were about the key, not the request).
    ok = client.post("/training-jobs", json=SAMPLE_BODIES["POST /training-jobs"],
                     headers={"Authorization": f"Bearer {seeded_app.api_key}"})
    assert ok.status_code == 202, ok.text


def test_every_open_mutation_is_rate_limited_per_client_unless_keyed(tmp_path: Path) -> None:
    """What a key changes on an open write: without one, a client is held to its bucket (429 problem+json
    with Retry-After, declared in the schema, nothing written); with one, it is not."""
    key = new_key()
    settings = Settings(data_dir=tmp_path / "var", api_key=key, rate_limit_per_s=0.1, rate_limit_burst=2)
    with TestClient(create_app(settings), raise_server_exceptions=False, client=("198.51.100.20", 1)) as client:
        open_ops = [(m, p, op) for m, p, op in operations(client) if f"{m} {p}" in OPEN_MUTATIONS]
        assert {f"{m} {p}" for m, p, _ in open_ops} == OPEN_MUTATIONS
        for method, path, op in open_ops:
            assert "Retry-After" in op["responses"]["429"]["headers"], f"{method} {path} does not declare 429"
            body = {"goal": {"position": [0.3, 0.2, 0.2]}}
            assert [client.request(method, path, json=body).status_code for _ in range(2)] == [202, 202]
            before = counts(settings)
            for headers in ({}, {"X-API-Key": new_key()}, {"Authorization": f"Bearer {key}"[:-1]}):
                refused = client.request(method, path, json=body, headers=headers)
                assert refused.status_code == 429, (method, path, headers, refused.text)
                assert refused.headers["content-type"] == "application/problem+json"
                assert int(refused.headers["retry-after"]) >= 1
            assert counts(settings) == before, "a refused write changed the database"
            for headers in ({"X-API-Key": key}, {"Authorization": f"Bearer {key}"}):
                assert client.request(method, path, json=body, headers=headers).status_code == 202
    dispose_engines()


TRAVERSALS = ["..%2f..%2fpyproject.toml", "%2e%2e", "1%2f..%2f..%2fpyproject.toml", "1;ls", "-1", "0", "1.5",
              "0x1", "1e3", "%00", "99999999999999999999999", "%2fetc%2fpasswd"]


def test_artifact_routes_take_ids_only(client: TestClient, seeded_app: SeededApp) -> None:
    good = seeded_app.succeeded_design_id
    served = 0
    for method, path, _ in operations(client):
        if method != "GET" or "{design_id}" not in path:
            continue
        assert client.get(path.replace("{design_id}", str(good))).status_code == 200, path
        served += 1
        for bad in TRAVERSALS:
            response = client.get(path.replace("{design_id}", bad))
            assert response.status_code in (404, 422), (path, bad, response.status_code)
            assert b"[build-system]" not in response.content and b"root:" not in response.content
            assert response.headers["content-type"] == "application/problem+json", (path, bad)
    assert served >= 4  # the design, its URDF, image and thumbnail
    # The static site and the version route cannot be steered outside their folder / table either.
    for path in ("/../pyproject.toml", "/%2e%2e/pyproject.toml", "/..%2fpyproject.toml", "/%2e%2e%2fapp/main.py",
                 "/policies/..%2f..%2fetc/versions/1", "/policies/fuzz-dqn/versions/..%2f1"):
        response = client.get(path)
        assert response.status_code in (404, 422), (path, response.status_code)
        assert b"[build-system]" not in response.content and b"create_app" not in response.content


def test_artifact_store_paths_are_digests_only(seeded_app: SeededApp, tmp_path: Path) -> None:
    from app.services.registry import ArtifactCorrupt, artifact_path

    with session_scope(seeded_app.settings) as session:
        for bad in ("../" * 4 + "etc/passwd", "/etc/passwd", "a" * 63 + "/", "A" * 64, "0" * 64 + ".pt", ""):
            with pytest.raises(ArtifactCorrupt):
                artifact_path(session=session, sha256=bad, cache_dir=tmp_path)
    assert list(tmp_path.iterdir()) == []


@pytest.fixture
def small_cap_client(tmp_path: Path) -> Iterator[tuple[TestClient, str]]:
    key = new_key()
    settings = Settings(data_dir=tmp_path / "var", api_key=key, max_body_bytes=2048)
    with TestClient(create_app(settings), raise_server_exceptions=False) as test_client:
        yield test_client, key
    dispose_engines()


def test_every_body_is_size_capped(small_cap_client: tuple[TestClient, str]) -> None:
    client, key = small_cap_client
    body_ops = [(m, p) for m, p, op in operations(client) if "requestBody" in op]
    assert len(body_ops) >= 3, body_ops
    big = b'{"goal": {"position": [0.3, 0.2, 0.2]}, "pad": "' + b"x" * 4096 + b'"}'
    for method, path in body_ops:
        url = concrete(path)
        headers = {"content-type": "application/json", "X-API-Key": key}
        declared = client.request(method, url, content=big, headers=headers)
        assert declared.status_code == 413, (method, path, declared.status_code)

        def chunks() -> Iterator[bytes]:  # no Content-Length: the cap is enforced while reading
            for i in range(0, len(big), 512):
                yield big[i:i + 512]

        streamed = client.request(method, url, content=chunks(), headers=headers)
        assert streamed.status_code == 413, (method, path, streamed.status_code)
        assert streamed.headers["content-type"] == "application/problem+json"


def test_costly_request_parameters_are_capped(client: TestClient, seeded_app: SeededApp) -> None:
    headers = {"X-API-Key": seeded_app.api_key}
    cap = seeded_app.settings.max_episodes
    job = {"algorithm": "dqn", "catalog": "hebi-x"}
    for episodes in (cap + 1, 10**9, 2**63):
        response = client.post("/training-jobs", json={**job, "episodes": episodes}, headers=headers)
        assert response.status_code == 422 and "episodes" in response.json()["detail"], response.text
    many = {f"h{i}": 1 for i in range(65)}
    long = {"name": "x" * 201}
    for hp in (many, long):
        response = client.post("/training-jobs", json={**job, "episodes": 5, "hyperparameters": hp}, headers=headers)
        assert response.status_code == 422 and "hyperparameters" in response.json()["detail"], response.text
    for path in ("/designs?limit=101", "/training-jobs?limit=101", "/designs?limit=100000000"):
        response = client.get(path)
        assert response.status_code == 422 and "limit" in response.json()["detail"], (path, response.text)


@pytest.mark.parametrize(("algorithm", "hyperparameters", "field"), [
    ("dqn", {"buffer_size": 10**12}, "buffer_size"),
    ("dqn", {"batch_size": 10**9}, "batch_size"),
    ("dqn", {"ik_restarts": 10**6}, "ik_restarts"),
    ("dqn", {"torch_threads": 512}, "torch_threads"),
    ("sac-relaxed", {"updates_per_step": 10**4}, "updates_per_step"),
    ("hybrid", {"buffer_size": 10**12}, "buffer_size"),
])
def test_costly_hyperparameters_fail_the_job_before_training(tmp_path: Path, algorithm: str,
                                                            hyperparameters: dict[str, int], field: str) -> None:
    """The API cannot import the learners (no torch), so their configs range-check on construction in
    the worker: the job ends failed naming the field, without allocating the buffer or training."""
    import time

    from app.core import migrate
    from worker.tasks import run_training

    settings = Settings(data_dir=tmp_path / "var")
    migrate.upgrade(settings)
    with session_scope(settings) as session:
        job = TrainingJob(algorithm=algorithm, catalog="hebi-x", episodes=100, seed=0,
                          weights={"joints": 0.025, "mass": 0.1}, hyperparameters=hyperparameters,
                          policy_name="x", progress={"episode": 0, "total": 100}, metrics=[])
        session.add(job)
        session.flush()
        job_id = job.id
    started = time.monotonic()
    assert run_training(settings, job_id) == "failed"
    assert time.monotonic() - started < 30
    with session_scope(settings) as session:
        row = session.get(TrainingJob, job_id)
        assert row is not None and row.status == "failed" and field in (row.error or ""), row.error
        assert (row.progress or {}).get("episode", 0) == 0
    dispose_engines()


# --- weights_only ----------------------------------------------------------------------------------

SOURCE_DIRS = ("armforge", "app", "worker")
UNSAFE_CALLS = {("pickle", "load"), ("pickle", "loads"), ("pickle", "Unpickler"), ("dill", "load"),
                ("dill", "loads"), ("joblib", "load"), ("cloudpickle", "load"), ("cloudpickle", "loads")}


def python_sources() -> list[Path]:
    return sorted(p for d in SOURCE_DIRS for p in (ROOT / d).rglob("*.py"))


RESTRICTED_UNPICKLERS = {"armforge/rl/reach_process.py": "_MessageUnpickler"}
"""The one pickle.Unpickler subclass allowed: the training run's pipe to its own reach child; its
find_class refuses every global outside reach_process.MESSAGE_CLASSES (tested below)."""


def test_every_torch_load_is_weights_only_and_nothing_unpickles() -> None:
    torch_loads = 0
    for path in python_sources():
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef) and any(
                    isinstance(b, ast.Attribute) and b.attr == "Unpickler" or isinstance(b, ast.Name)
                    and b.id == "Unpickler" for b in node.bases):
                rel = str(path.relative_to(ROOT))
                assert RESTRICTED_UNPICKLERS.get(rel) == node.name, f"{rel}:{node.lineno}: an Unpickler subclass"
                assert any(isinstance(f, ast.FunctionDef) and f.name == "find_class" for f in node.body), \
                    f"{rel}:{node.lineno}: an Unpickler without find_class"
            if not isinstance(node, ast.Call) or not isinstance(node.func, ast.Attribute):
                continue
            owner = node.func.value.id if isinstance(node.func.value, ast.Name) else None
            where = f"{path.relative_to(ROOT)}:{node.lineno}"
            if node.func.attr == "load" and owner == "torch":
                torch_loads += 1
                flags = {k.arg: k.value for k in node.keywords}
                value = flags.get("weights_only")
                assert isinstance(value, ast.Constant) and value.value is True, f"{where}: torch.load, no weights_only"
            assert (owner, node.func.attr) not in UNSAFE_CALLS, f"{where}: {owner}.{node.func.attr} unpickles"
            if node.func.attr == "load" and owner in ("np", "numpy"):
                flags = {k.arg: k.value for k in node.keywords}
                pickle_flag = flags.get("allow_pickle")
                assert not (isinstance(pickle_flag, ast.Constant) and pickle_flag.value), f"{where}: allow_pickle"
    assert torch_loads >= 2  # load_policy and load_checkpoint: the scan found them


class Exploit:
    """Unpickling this runs `touch <marker>`: what a malicious 'policy' would do."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[Any, tuple[str]]:
        return os.system, (f"touch {self.marker}",)


def malicious_file(tmp_path: Path, marker: Path) -> Path:
    path = tmp_path / "evil.pt"
    torch.save({"metadata": "{}", "state_dicts": {"q": {"w": Exploit(marker)}}}, path)
    # The exploit is real: plain pickle runs it.
    probe = tmp_path / "probe"
    pickle.loads(pickle.dumps(Exploit(probe)))
    assert probe.exists()
    return path


def test_a_malicious_pickle_is_refused_by_policy_and_checkpoint_loaders(tmp_path: Path) -> None:
    from armforge.errors import ArmforgeError
    from armforge.rl.artifacts import load_checkpoint, load_policy

    marker = tmp_path / "pwned"
    evil = malicious_file(tmp_path, marker)
    with pytest.raises(ArmforgeError, match="not a readable policy artifact"):
        load_policy(evil)
    with pytest.raises(ArmforgeError, match="unreadable"):
        load_checkpoint(evil)
    assert not marker.exists(), "loading ran code from the file"


def test_the_reach_child_s_unpickler_builds_only_its_message_classes() -> None:
    import io

    from armforge.catalog import load_catalog
    from armforge.rl import reach_process
    from armforge.task import Task

    class Exploit:
        def __reduce__(self) -> tuple[object, tuple[str]]:
            import os

            return os.system, ("echo owned",)

    task = Task.parse({"goals": [[0.3, 0.1, 0.2]],
                       "obstacles": [{"sphere": {"center": [0.3, -0.2, 0.2], "radius": 0.05}}]})
    message = ("check", load_catalog("hebi-x"), task, 1.5)
    buffer = io.BytesIO()
    reach_process._send(buffer, message)
    buffer.seek(0)
    assert reach_process._receive(buffer) == message
    for bad in (Exploit(), getattr, reach_process._Child):
        buffer = io.BytesIO()
        reach_process._send(buffer, ("check", bad))
        buffer.seek(0)
        with pytest.raises(pickle.UnpicklingError, match="may not name"):
            reach_process._receive(buffer)
