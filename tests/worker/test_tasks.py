"""The task bodies against a real database, the real designer, renderer and trainer (no broker here;
tests/integration runs them under a real Celery worker)."""

from __future__ import annotations

import datetime as dt
import io
import threading
import time
from pathlib import Path

import pytest
from PIL import Image
from sqlalchemy import select, update
from sqlalchemy.orm import undefer

from app.core.config import Settings
from app.core.db import session_scope
from app.models import Artifact, Design, PolicyVersion, TrainingJob, utcnow
from app.services.registry import register_version
from worker.lease import claim, fenced_update, new_owner
from worker.tasks import render_design_image, run_design, run_training


def queue_design(settings: Settings, version_id: int | None, goal: tuple[float, float, float] = (0.3, 0.2, 0.2)) -> int:
    with session_scope(settings) as session:
        row = Design(goal_m=list(goal), weights={"joints": 0.025, "mass": 0.1}, policy_version_id=version_id)
        session.add(row)
        session.flush()
        return row.id


def load(settings: Settings, model: type[Design] | type[TrainingJob], job_id: int) -> Design | TrainingJob:
    """The whole row (deferred columns too), detached from its session."""
    with session_scope(settings) as session:
        row = session.get(model, job_id, options=[undefer("*")])
        assert row is not None
        session.expunge(row)
        return row


def test_a_design_runs_is_verified_and_rendered(settings: Settings, registered_policy: int) -> None:
    design_id = queue_design(settings, registered_policy)
    assert run_design(settings, design_id) == "succeeded"
    row = load(settings, Design, design_id)
    assert isinstance(row, Design)
    assert row.status == "succeeded" and row.attempts == 1 and row.lease_owner is None
    assert row.result is not None and isinstance(row.reached, bool)
    assert row.result["reached"] == row.reached
    assert row.reached == (row.result["position_error_m"] <= row.result["tolerance_m"])
    assert row.result["policy_used"] == {"name": "tiny-dqn", "version": 1}
    assert row.urdf is not None and row.urdf.startswith("<?xml") and "<robot" in row.urdf
    assert set(row.result["ik_solution"]) and row.result["arrangement"]["modules"][0]["group"] == "actuator"
    assert row.image_status == "pending"  # drawn by its own task, queued on the renders queue
    assert [p.name.endswith(".renders.msg") for p in settings.broker_dir.glob("*.msg")] == [True]
    assert render_design_image(settings, design_id) == "ready"
    assert render_design_image(settings, design_id) == "skipped"
    row = load(settings, Design, design_id)
    assert isinstance(row, Design)
    assert row.image_status == "ready", row.image_error
    assert row.image_png is not None and row.thumbnail_png is not None
    assert Image.open(io.BytesIO(row.image_png)).size == (800, 600)
    assert Image.open(io.BytesIO(row.thumbnail_png)).size == (200, 150)


def test_a_duplicate_delivery_runs_once(settings: Settings, registered_policy: int) -> None:
    design_id = queue_design(settings, registered_policy)
    assert run_design(settings, design_id) == "succeeded"
    assert run_design(settings, design_id).startswith("skipped")
    assert load(settings, Design, design_id).attempts == 1


def test_only_one_of_two_concurrent_claims_wins(settings: Settings) -> None:
    design_id = queue_design(settings, None)
    results: list[bool] = []
    barrier = threading.Barrier(4)

    def contend() -> None:
        barrier.wait()
        results.append(claim(settings, Design, design_id, new_owner()))

    threads = [threading.Thread(target=contend) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(results) == [False, False, False, True]


def test_a_stale_lease_can_be_taken_over_and_fences_the_old_owner(settings: Settings) -> None:
    design_id = queue_design(settings, None)
    first, second = new_owner(), new_owner()
    assert claim(settings, Design, design_id, first)
    assert not claim(settings, Design, design_id, second)  # fresh heartbeat: still the first one's
    with session_scope(settings) as session:
        session.execute(update(Design).values(heartbeat_at=utcnow() - dt.timedelta(seconds=60)))
    assert claim(settings, Design, design_id, second)
    assert not fenced_update(settings, Design, design_id, first, error="late write")
    assert load(settings, Design, design_id).error is None


def test_a_job_out_of_attempts_ends_failed(settings: Settings) -> None:
    design_id = queue_design(settings, None)
    with session_scope(settings) as session:
        session.execute(update(Design).values(attempts=settings.max_attempts))
    assert run_design(settings, design_id).startswith("skipped")
    row = load(settings, Design, design_id)
    assert row.status == "failed" and "attempts" in (row.error or "")
    assert row.image_status == "none"  # it will never get a picture


def test_a_tampered_policy_artifact_fails_the_design_with_a_reason(settings: Settings, registered_policy: int) -> None:
    with session_scope(settings) as session:
        version = session.get(PolicyVersion, registered_policy)
        assert version is not None
        session.execute(update(Artifact).where(Artifact.sha256 == version.sha256).values(data=b"evil"))
    design_id = queue_design(settings, registered_policy)
    assert run_design(settings, design_id) == "failed"
    row = load(settings, Design, design_id)
    assert row.status == "failed" and "sha256" in (row.error or "")
    assert row.image_status == "none"


def test_a_design_past_its_time_limit_ends_failed_with_the_reason(settings: Settings, registered_policy: int) -> None:
    """The worker's own wall-time cap: the policy-guided search takes far more than 5 ms."""
    capped = settings.model_copy(update={"design_time_limit_s": 0.005})
    design_id = queue_design(settings, registered_policy)
    started = time.monotonic()
    assert run_design(capped, design_id) == "failed"
    assert time.monotonic() - started < 5
    row = load(settings, Design, design_id)
    assert isinstance(row, Design)
    assert row.status == "failed" and row.lease_owner is None and row.result is None
    assert row.error == "design stopped: it ran past its time limit of 0.005 s (DESIGN_TIME_LIMIT_S)", row.error
    assert row.image_status == "none"
    assert not list(settings.broker_dir.glob("*.renders.msg"))  # no picture is queued for it
    # The interrupted designer is usable again: the next design in this process runs normally.
    assert run_design(settings, queue_design(settings, registered_policy)) == "succeeded"


def queue_training(settings: Settings, episodes: int, *, complete: bool = True, **extra: object) -> int:
    """A queued DQN job; its row holds the complete config of `hp`, as the service stores it, unless not
    `complete` (a row as given: one the service would have refused, or one of an older release)."""
    import dataclasses
    import json

    from armforge.rl.configs import DQNConfig, make_config

    hp: dict[str, object] = dict(extra.pop("hp", {}))  # type: ignore[call-overload]
    if complete:
        hp = json.loads(json.dumps(dataclasses.asdict(make_config(DQNConfig, hp))))
    with session_scope(settings) as session:
        job = TrainingJob(algorithm="dqn", catalog="hebi-x", episodes=episodes, seed=3,
                          weights={"joints": 0.025, "mass": 0.1}, hyperparameters=hp,
                          policy_name="trained-dqn", progress={"episode": 0, "total": episodes}, metrics=[], **extra)
        session.add(job)
        session.flush()
        return job.id


def test_training_registers_a_version_linked_to_its_job(settings: Settings) -> None:
    job_id = queue_training(settings, 20)
    assert run_training(settings, job_id) == "succeeded"
    job = load(settings, TrainingJob, job_id)
    assert isinstance(job, TrainingJob)
    assert job.status == "succeeded" and job.progress and job.progress["episode"] == 20
    assert job.metrics and job.metrics[-1]["episode"] == 20
    with session_scope(settings) as session:
        version = session.get(PolicyVersion, job.policy_version_id)
        assert version is not None and version.source_job_id == job_id and version.version == 1
        assert version.policy.name == "trained-dqn" and version.meta["algorithm"] == "dqn"


def test_training_with_a_bad_hyperparameter_fails_with_a_reason(settings: Settings) -> None:
    job_id = queue_training(settings, 5, hp={"no_such_setting": 1}, complete=False)
    assert run_training(settings, job_id) == "failed"
    job = load(settings, TrainingJob, job_id)
    assert job.status == "failed" and "no_such_setting" in (job.error or "")


def test_cancellation_is_cooperative(settings: Settings) -> None:
    job_id = queue_training(settings, 5000)

    def cancel_when_running() -> None:
        for _ in range(400):
            row = load(settings, TrainingJob, job_id)
            if isinstance(row, TrainingJob) and row.progress and row.progress.get("episode", 0) > 0:
                break
            time.sleep(0.02)
        with session_scope(settings) as session:
            session.execute(update(TrainingJob).values(cancel_requested=True))

    thread = threading.Thread(target=cancel_when_running)
    thread.start()
    started = time.monotonic()
    assert run_training(settings, job_id) == "cancelled"
    thread.join()
    job = load(settings, TrainingJob, job_id)
    assert isinstance(job, TrainingJob)
    assert job.status == "cancelled" and job.progress and 0 < job.progress["episode"] < 5000
    assert job.policy_version_id is None
    assert time.monotonic() - started < 60


def test_a_job_whose_worker_died_resumes_from_its_checkpoint(settings: Settings) -> None:
    from armforge.rl.training import train

    job_id = queue_training(settings, 30)
    out_dir: Path = settings.training_dir / f"job-{job_id}"
    train("dqn", catalog="hebi-x", episodes=30, seed=3, out_dir=out_dir, callback=lambda p: p.episode < 12)
    with session_scope(settings) as session:  # the state a dead worker leaves: running, silent, 1 attempt
        session.execute(update(TrainingJob).values(status="running", attempts=1, lease_owner="dead:1:x",
                                                   heartbeat_at=utcnow() - dt.timedelta(seconds=60)))
    assert run_training(settings, job_id) == "succeeded"
    job = load(settings, TrainingJob, job_id)
    assert isinstance(job, TrainingJob)
    assert job.resumed_count == 1 and job.attempts == 2 and job.progress and job.progress["episode"] == 30
    assert job.metrics[0]["episode"] > 12  # this attempt started after the checkpoint, not from episode 1


def test_a_job_stored_before_fields_were_added_resumes_the_way_it_ran(settings: Settings) -> None:
    """A job's row holds the complete config of its day. A job queued before an upgrade that added fields
    (armforge.rl.configs.FIELDS_ADDED) and resumed after it reads them as its day's runs had them, so its
    checkpoint, written without them, is continued instead of refused as another run's."""
    import dataclasses
    import json

    from armforge.rl.artifacts import CHECKPOINT_NAME, load_checkpoint, save_checkpoint
    from armforge.rl.configs import FIELDS_ADDED, DQNConfig
    from armforge.rl.training import train

    added = FIELDS_ADDED[DQNConfig]
    old = {k: v for k, v in json.loads(json.dumps(dataclasses.asdict(DQNConfig(
        train_every=2, target_update_every=200)))).items() if k not in added}  # the row of an older release
    job_id = queue_training(settings, 30, hp=old, complete=False)
    out_dir: Path = settings.training_dir / f"job-{job_id}"
    train("dqn", catalog="hebi-x", episodes=30, seed=3, out_dir=out_dir, hyperparameters={**old, **added},
          callback=lambda p: p.episode < 12)
    path = out_dir / CHECKPOINT_NAME
    state = load_checkpoint(path)
    config = json.loads(state["config"])
    assert {k: config.pop(k) for k in added} == added  # what the older trainer wrote: the fields absent
    state["config"] = json.dumps(config)
    save_checkpoint(path, state)
    with session_scope(settings) as session:
        session.execute(update(TrainingJob).values(status="running", attempts=1, lease_owner="dead:1:x",
                                                   heartbeat_at=utcnow() - dt.timedelta(seconds=60)))
    assert run_training(settings, job_id) == "succeeded"
    job = load(settings, TrainingJob, job_id)
    assert isinstance(job, TrainingJob)
    assert job.resumed_count == 1 and job.progress and job.progress["episode"] == 30
    with session_scope(settings) as session:
        version = session.get(PolicyVersion, job.policy_version_id)
        assert version is not None
        assert {k: version.meta["hyperparameters"][k] for k in added} == added


def test_checkpoints_go_to_the_database_and_a_worker_with_its_own_data_dir_resumes(settings: Settings) -> None:
    """Machine A trains and copies its checkpoints into the database, then loses the job; machine B, with
    an empty DATA_DIR of its own, resumes from the stored copy and finishes; the copy is then deleted."""
    from app.models import Artifact

    machine_a = settings.model_copy(update={"checkpoint_store_interval_s": 0.0})
    machine_b = settings.model_copy(update={"data_dir": settings.data_dir.parent / "machine-b",
                                            "database_url": settings.sqlalchemy_url})
    job_id = queue_training(settings, 60, hp={"checkpoint_every": 10, "validate_every": 1000})
    outcome: list[str] = []
    first = threading.Thread(target=lambda: outcome.append(run_training(machine_a, job_id)))
    first.start()

    def stored_episode() -> int:
        return load(settings, TrainingJob, job_id).checkpoint_episode or 0  # type: ignore[union-attr]

    deadline = time.monotonic() + 120
    while stored_episode() < 20 and time.monotonic() < deadline:
        time.sleep(0.05)
    # A dies: its lease goes (its next write is refused and it stops), the row is left running and silent.
    with session_scope(settings) as session:
        session.execute(update(TrainingJob).values(lease_owner="dead:1:x",
                                                   heartbeat_at=utcnow() - dt.timedelta(seconds=60)))
    first.join(timeout=60)
    assert outcome == ["lease lost"]
    stored = load(settings, TrainingJob, job_id)
    assert isinstance(stored, TrainingJob) and stored.checkpoint_sha256 is not None
    assert 20 <= (stored.checkpoint_episode or 0) < 60
    assert not (machine_b.training_dir / f"job-{job_id}").exists()
    assert run_training(machine_b, job_id) == "succeeded"
    job = load(settings, TrainingJob, job_id)
    assert isinstance(job, TrainingJob)
    assert job.resumed_count == 1 and job.attempts == 2 and job.progress and job.progress["episode"] == 60
    # B's first progress point comes right after the stored checkpoint, not after episode 0.
    first_of_b = job.metrics[len(stored.metrics)]["episode"]
    assert stored.checkpoint_episode < first_of_b <= stored.checkpoint_episode + 10, (  # type: ignore[operator]
        stored.checkpoint_episode, job.metrics)
    assert (machine_b.training_dir / f"job-{job_id}" / "checkpoint.pt").is_file()
    assert job.checkpoint_sha256 is None  # a finished job will not resume: its copy is gone
    with session_scope(settings) as session:
        shas = set(session.scalars(select(Artifact.sha256)))
        versions = set(session.scalars(select(PolicyVersion.sha256)))
    assert shas == versions, "a checkpoint copy was left in the artifact store"


def test_a_stored_checkpoint_that_fails_its_sha256_ends_the_job_failed(settings: Settings) -> None:
    from worker.checkpoints import store

    job_id = queue_training(settings, 30, status="running", lease_owner="a", attempts=1, heartbeat_at=utcnow())
    assert store(settings, job_id, "a", b"checkpoint bytes", 10)
    assert not store(settings, job_id, "someone else", b"other bytes", 20)  # fenced by the lease
    with session_scope(settings) as session:
        job = session.get(TrainingJob, job_id)
        assert job is not None and job.checkpoint_episode == 10
        session.execute(update(Artifact).where(Artifact.sha256 == job.checkpoint_sha256).values(data=b"evil"))
        session.execute(update(TrainingJob).values(heartbeat_at=utcnow() - dt.timedelta(seconds=60)))
    assert run_training(settings, job_id) == "failed"
    job = load(settings, TrainingJob, job_id)
    assert isinstance(job, TrainingJob)
    assert "cannot resume: the stored checkpoint is refused" in (job.error or "") and "sha256" in (job.error or "")


def register_tiny(settings: Settings, tiny_policy: Path, name: str, mode: str) -> int:
    from armforge.rl.artifacts import load_policy

    with session_scope(settings) as session:
        version = register_version(session=session, name=name, data=tiny_policy.read_bytes(), algorithm="dqn",
                                   catalog="hebi-x", metadata=load_policy(tiny_policy).metadata, metrics={},
                                   designer_mode=mode, source="test")  # type: ignore[arg-type]
        return version.id


def test_the_version_s_designer_mode_decides_how_the_worker_designs(settings: Settings, tiny_policy: Path) -> None:
    """The worker passes the request and the version's (artifact, mode), nothing else: its result is
    the core's design for that PolicySpec, goal and weights."""
    from armforge.designers import PolicySpec
    from armforge.designers.facade import design
    from armforge.objective import Weights

    goal = (0.25, 0.15, 0.3)
    for mode in ("greedy", "search"):
        design_id = queue_design(settings, register_tiny(settings, tiny_policy, f"tiny-{mode}", mode), goal)
        assert run_design(settings, design_id) == "succeeded"
        result = load(settings, Design, design_id).result
        assert result is not None and result["policy"]["mode"] == mode
        assert result["policy_used"] == {"name": f"tiny-{mode}", "version": 1}
        direct = design(list(goal), Weights(joints=0.025, mass=0.1), policy=PolicySpec(tiny_policy, mode)).to_json()
        assert result["arrangement"] == direct["arrangement"] and result["objective"] == direct["objective"]


def test_without_a_version_the_worker_runs_the_core_default_designer(settings: Settings) -> None:
    from armforge.designers import default_designer
    from armforge.task import Task

    design_id = queue_design(settings, None)
    assert run_design(settings, design_id) == "succeeded"
    result = load(settings, Design, design_id).result
    assert result is not None
    core = default_designer("hebi-x", Task.single((0.3, 0.2, 0.2)))  # a plain goal: the hybrid guides the search
    assert (result["policy"]["name"], result["policy"]["mode"]) == (core.policy, core.mode) == ("hebi-x-hybrid",
                                                                                                "search")
    assert result["policy_used"] == result["policy"]


def test_training_registers_its_version_with_the_requested_designer_mode(settings: Settings) -> None:
    job_id = queue_training(settings, 10, designer_mode="greedy")
    assert run_training(settings, job_id) == "succeeded"
    job = load(settings, TrainingJob, job_id)
    assert isinstance(job, TrainingJob)
    with session_scope(settings) as session:
        version = session.get(PolicyVersion, job.policy_version_id)
        assert version is not None and version.designer_mode == "greedy"


def test_a_design_with_a_payload_reports_torques_clearance_hrdf_and_bill_of_materials(
        settings: Settings, registered_policy: int) -> None:
    """Through the API and the worker: the payload and safety factor reach the core's task; the design
    carries each joint's torque and its use of the rating, the clearance, the HRDF (which HEBI's own
    model loads, with the reported mass) and the bill of materials; /hrdf downloads it."""
    import hebi
    from fastapi.testclient import TestClient

    from app.core.db import dispose_engines
    from app.main import create_app

    settings = settings.model_copy(update={"default_policy": "tiny-dqn"})
    with TestClient(create_app(settings), raise_server_exceptions=False) as client:
        light, heavy = (client.post("/designs", json={"goal": {"position": [0.3, 0.2, 0.2]}, "payload_kg": payload,
                                                      "safety_factor": 1.5}).json()["id"] for payload in (0.0, 0.5))
        for design_id in (light, heavy):
            assert run_design(settings, design_id) == "succeeded"
        bodies = [client.get(f"/designs/{i}").json() for i in (light, heavy)]
        for body, payload in zip(bodies, (0.0, 0.5), strict=True):
            assert body["status"] == "succeeded" and (body["payload_kg"], body["safety_factor"]) == (payload, 1.5)
            row = load(settings, Design, body["id"])
            assert isinstance(row, Design) and row.result is not None
            assert (row.result["task"]["payload_kg"], row.result["task"]["safety_factor"]) == (payload, 1.5)
            if body["reached"]:
                assert body["feasible"] is True and body["reason"] is None
                assert set(body["torque_nm"]) == set(body["torque_ratio"]) == set(body["ik_solution"])
                assert all(0 <= r <= 1 for r in body["torque_ratio"].values())  # feasible: within the rating
                assert body["clearance_m"] is not None and body["clearance_m"] > 0
            else:
                assert body["reason"], body
            bom = body["bill_of_materials"]
            assert bom["total_mass_kg"] == pytest.approx(body["mass_kg"])
            assert sum(part["count"] for part in bom["parts"]) == len(body["arrangement"]["modules"])
            assert body["hrdf"] is not None  # the hebi-x kit builds every arm its rules allow
            download = client.get(body["links"]["hrdf"])
            assert download.status_code == 200 and download.text == body["hrdf"]
            model = hebi.robot_model.import_from_hrdf_string(download.text)
            assert model is not None and model.dof_count == body["joints"]
            assert float(sum(model.masses)) == pytest.approx(body["mass_kg"], abs=1e-6)
    dispose_engines()


PICK_PLACE = {"goals": [{"position": [0.35, 0.1, 0.08], "tool_axis": [0, 0, -1]},
                        {"position": [0.1, -0.4, 0.12], "tool_axis": [0, 0, -1]}],
              "payload_kg": 0.3, "obstacles": [{"box": {"center": [0.3, -0.1, 0.02], "size": [0.3, 0.3, 0.04]}}]}


def test_a_two_goal_task_is_designed_goal_by_goal_and_its_picture_drawn(settings: Settings) -> None:
    """POST /designs with a task, the worker's core default designer, the renderer: the design carries one
    result per goal in task order (each axis error measured against the tool-down requirement), and
    the picture shows both poses (it differs from one drawn at the first pose alone)."""
    from fastapi.testclient import TestClient

    from app.core.db import dispose_engines
    from app.main import create_app
    from armforge.render import render_images

    with TestClient(create_app(settings), raise_server_exceptions=False) as client:
        created = client.post("/designs", json={"task": PICK_PLACE})
        assert created.status_code == 202, created.text
        design_id = created.json()["id"]
        assert created.json()["goal_count"] == 2 and created.json()["goal"]["position"] == [0.35, 0.1, 0.08]
        assert run_design(settings, design_id) == "succeeded"
        body = client.get(f"/designs/{design_id}").json()
        assert body["status"] == "succeeded" and len(body["goals"]) == 2
        assert [g["position"] for g in body["goals"]] == [g["position"] for g in PICK_PLACE["goals"]]
        assert body["goals_reached"] == sum(g["reached"] for g in body["goals"])
        assert body["reach_fraction"] == pytest.approx(body["goals_reached"] / 2)
        assert body["reached"] == (body["goals_reached"] == 2)
        for goal in body["goals"]:
            if goal["reached"]:
                assert goal["axis_error_deg"] <= 10.0 and goal["position_error_m"] <= 0.02
                assert set(goal["torque_ratio"]) == set(goal["ik_solution"])
        assert body["task"]["payload_kg"] == 0.3 and len(body["task"]["obstacles"]) == 1
        assert client.get("/designs", params={"goals": "several"}).json()["items"][0]["id"] == design_id
        assert client.get("/designs", params={"goals": "one"}).json()["items"] == []
        assert render_design_image(settings, design_id) == "ready"
        row = load(settings, Design, design_id)
        assert isinstance(row, Design) and row.image_png is not None and row.urdf is not None
        assert Image.open(io.BytesIO(row.image_png)).size == (800, 600)
        poses = [g["ik_solution"] for g in body["goals"]]
        if all(p is not None for p in poses):
            first_only = render_images(row.urdf, poses[:1], row.result["task"]).png
            assert first_only != row.image_png  # the second pose is in the picture too
        image = client.get(body["links"]["image"])
        assert image.status_code == 200 and image.content == row.image_png
    dispose_engines()


def test_a_picture_waits_for_the_queued_designs_at_most_its_cap(settings: Settings) -> None:
    from worker.tasks import defer_while_designs_wait

    assert defer_while_designs_wait(settings) < 0.5  # nothing queued: no wait
    stray = queue_design(settings, None)
    with session_scope(settings) as session:  # a row queued an hour ago (its message lost) holds nothing back
        session.execute(update(Design).where(Design.id == stray)
                        .values(created_at=utcnow() - dt.timedelta(hours=1)))
    assert defer_while_designs_wait(settings) < 0.5
    design_id = queue_design(settings, None)
    capped = settings.model_copy(update={"render_defer_max_s": 0.4})
    assert 0.4 <= defer_while_designs_wait(capped, poll_s=0.02) < 1.5  # still queued at the cap: drawn anyway
    assert defer_while_designs_wait(capped.model_copy(update={"render_defer_max_s": 0})) < 0.1  # 0: never waits

    def claim_soon() -> None:
        time.sleep(0.3)
        assert claim(settings, Design, design_id, new_owner())

    claimer = threading.Thread(target=claim_soon)
    claimer.start()
    waited = defer_while_designs_wait(settings.model_copy(update={"render_defer_max_s": 10}), poll_s=0.02)
    claimer.join()
    assert 0.3 <= waited < 2.0  # the design left the queue (a worker took it): the picture goes ahead
