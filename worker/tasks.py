"""Celery tasks: each takes a row id, claims the row's lease, calls armforge, stores the result.

armforge (and with it torch, pybullet, mujoco) is imported inside the task bodies and in `warm_up`,
which runs in each pool child, never in the worker's parent process. The tasks are `shared_task`s:
this module never imports the worker's Celery app (worker.celery_app includes it by name), so the
two modules do not import each other; a task publishes with the app that runs it (`self.app`).
"""

from __future__ import annotations

import datetime as dt
import importlib
import logging
import math
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from celery import Celery, Task, shared_task
from sqlalchemy import select, update

from app.core.config import Settings, get_settings
from app.core.db import begin_readonly, session_scope
from app.core.queue import DESIGN_QUEUE, DESIGN_TASK, RENDER_TASK, TRAIN_TASK, BrokerUnavailable, enqueue, make_celery
from app.models import Design, PolicyVersion, TrainingJob, utcnow
from app.services.registry import ArtifactCorrupt, artifact_path, register_version
from app.status import ImageStatus, JobStatus
from worker import checkpoints
from worker.lease import claim, fenced_update, finish, heartbeat, new_owner
from worker.limits import DesignTimeLimit, time_limit

if TYPE_CHECKING:
    from armforge.designers import DesignMode

log = logging.getLogger("armforge.worker")

MAX_METRICS_POINTS = 500
"""Metrics history kept on a job row; older points are thinned (every other one dropped)."""
PROGRESS_WRITE_INTERVAL_S = 0.5


WARM_UP_GOAL_M = (0.3, 0.2, 0.2)


def warm_up(celery_app: Celery) -> None:
    """Make this pool child's first task a warm one: import the designer and the renderer, and design
    one arm with the core's default designer (its PyBullet client, caches and code paths; the first
    design of a cold child took ~1.3 s, a warm one ~0.08 s)."""
    try:
        import torch

        torch.set_num_threads(1)
        for module in ("armforge.designers.facade", "armforge.render"):
            importlib.import_module(module)
        consumed = set(celery_app.amqp.queues.consume_from or ())  # this worker's -Q, set before the fork
        if consumed and DESIGN_QUEUE not in consumed:
            return  # a renders- or training-only worker designs nothing
        from armforge.designers.facade import design

        design(list(WARM_UP_GOAL_M))
    except Exception:  # the task will report the real error
        log.warning("warm-up failed", exc_info=True)


_senders: dict[tuple[str, str], Celery] = {}


def _sender(settings: Settings, celery_app: Celery | None) -> Celery:
    """The app that publishes follow-up tasks: the running task's own app, else (a task body called
    directly, as the tests do) one made for the settings' broker, cached."""
    if celery_app is not None:
        return celery_app
    key = (settings.celery_broker_url, str(settings.broker_dir))
    if key not in _senders:
        _senders[key] = make_celery(settings)
    return _senders[key]


def _reason(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0][:500]


# --- designs ---------------------------------------------------------------------------------------

@shared_task(name=DESIGN_TASK, bind=True, acks_late=True, reject_on_worker_lost=True, ignore_result=True)
def design_task(self: Task, design_id: int) -> str:
    """Design and verify one queued design row, then queue its picture; returns what happened (for logs)."""
    return run_design(get_settings(), design_id, celery_app=self.app)


def run_design(settings: Settings, design_id: int, *, celery_app: Celery | None = None) -> str:
    """Run the design a row asks for: its task (goal, payload, safety factor; a row without one is the
    one-goal task of its goal) and weights, with the registry version it resolved to (that version's
    artifact and designer mode), or the core's default designer when it has none."""
    owner = new_owner()
    if not claim(settings, Design, design_id, owner):
        return "skipped (not queued, or another delivery holds it)"
    refused: str | None = None
    with session_scope(settings) as session:
        row = session.get(Design, design_id)
        assert row is not None  # claimed just now
        goal, weights, task_json = list(row.goal_m), dict(row.weights), row.task
        policy: tuple[Path, DesignMode] | None = None
        version_label: dict[str, Any] | None = None
        if row.policy_version_id is not None:
            version = session.get(PolicyVersion, row.policy_version_id)
            assert version is not None  # a foreign key
            version_label = {"name": version.policy.name, "version": version.version}
            try:
                policy = (artifact_path(session=session, sha256=version.sha256,
                                        cache_dir=settings.artifact_cache_dir), version.designer_mode)
            except ArtifactCorrupt as exc:
                refused = f"policy artifact refused: {exc}"
    if refused is not None:  # written after the read session closed (SQLite has one writer)
        finish(settings, Design, design_id, owner, JobStatus.FAILED, error=refused)
        return JobStatus.FAILED
    from armforge.errors import ArmforgeError

    with heartbeat(settings, Design, design_id, owner):
        try:
            from armforge.designers import PolicySpec
            from armforge.designers.facade import design
            from armforge.objective import Weights
            from armforge.task import Task

            spec = None if policy is None else PolicySpec(*policy)
            task = Task.parse(task_json) if task_json is not None else Task.single(goal)
            with time_limit(settings.design_time_limit_s):
                result = design(task, Weights(**weights), policy=spec).to_json()
        except DesignTimeLimit as exc:
            _reset_reach_checker()  # the interrupted check may have left its PyBullet client half-way
            finish(settings, Design, design_id, owner, JobStatus.FAILED, error=str(exc))
            return JobStatus.FAILED
        except ArmforgeError as exc:
            finish(settings, Design, design_id, owner, JobStatus.FAILED, error=_reason(exc))
            return JobStatus.FAILED
        except Exception as exc:
            log.exception("design %s failed unexpectedly", design_id)
            finish(settings, Design, design_id, owner, JobStatus.FAILED, error=f"internal error: {_reason(exc)}")
            return JobStatus.FAILED
        urdf = result.pop("urdf")
        result["policy_used"] = version_label or result.get("policy")
        if not finish(settings, Design, design_id, owner, JobStatus.SUCCEEDED, result=result,
                      reached=bool(result["reached"]), urdf=urdf, enqueued_at=utcnow()):
            return "lease lost"
    try:
        enqueue(_sender(settings, celery_app), RENDER_TASK, design_id)
    except BrokerUnavailable:  # the reconciler re-sends renders still pending
        log.warning("could not queue the render of design %s", design_id, exc_info=True)
    return JobStatus.SUCCEEDED


def _reset_reach_checker() -> None:
    from armforge.reach import default_checker

    default_checker().close()  # the next check connects a fresh client


@shared_task(name=RENDER_TASK, bind=True, acks_late=True, reject_on_worker_lost=True, ignore_result=True)
def render_task(self: Task, design_id: int) -> str:
    """Draw a succeeded design's PNG and thumbnail (idempotent: a drawn design is skipped), after the
    designs waiting in the queue, or `render_defer_max_s` at most."""
    settings = get_settings()
    defer_while_designs_wait(settings)
    return render_design_image(settings, design_id)


RENDER_DEFER_POLL_S = 0.25
"""How often a deferred picture looks at the queue again; each look is a read transaction (looking 20 times a
second, the waiting renders worker used 5.9 ms of CPU per design during a burst, about what the lowered
pictures had taken: 6.2 ms; docs/BENCHMARKS.md, "Service")."""


def defer_while_designs_wait(settings: Settings, *, poll_s: float = RENDER_DEFER_POLL_S) -> float:
    """Wait while designs submitted in the last `render_defer_max_s` are queued, at most that long;
    returns the seconds waited.

    A picture costs 3-4 designs' CPU (docs/BENCHMARKS.md, "Service"); the verified design is the
    answer, so on a machine the two share, the designs waiting for a worker go first. Lowering the
    renders worker's priority (WORKER_NICE) still gave it ~10 % of the CPU during a burst. Older
    queued rows (a lost message the reconciler has yet to re-send) hold no picture back.
    """
    start = time.monotonic()
    deadline = start + settings.render_defer_max_s
    while time.monotonic() < deadline:
        recent = utcnow() - dt.timedelta(seconds=settings.render_defer_max_s)
        with session_scope(settings) as session:
            begin_readonly(session)  # a WAL snapshot: no write lock taken from the designs
            waiting = session.scalar(select(Design.id).where(Design.status == JobStatus.QUEUED,
                                                             Design.created_at >= recent).limit(1))
        if waiting is None:
            break
        time.sleep(poll_s)
    return time.monotonic() - start


def render_design_image(settings: Settings, design_id: int) -> str:
    """Draw the design's PNG and thumbnail and store them (image_status ready, or failed with the reason).

    The arm is drawn at every goal's IK solution (the result's `goals`, in task order; the first with a
    solution solid, the others ghosted) with the task's goals and obstacles; a result from before tasks
    had goals is its one `ik_solution` and goal.
    """
    with session_scope(settings) as session:
        row = session.get(Design, design_id)
        if (row is None or row.status != JobStatus.SUCCEEDED or row.image_status != ImageStatus.PENDING
                or not row.result):
            return "skipped"
        result, urdf = dict(row.result), row.urdf or ""
        goals = result.get("goals") or []
        poses = [goal.get("ik_solution") for goal in goals] if goals else [dict(result["ik_solution"])]
        task = result.get("task") or row.task or list(row.goal_m)
        selected = next((i for i, angles in enumerate(poses) if angles is not None), 0)
    try:
        from armforge.render import render_images

        rendering = render_images(urdf, poses, task, selected=selected)
        values: dict[str, Any] = {"image_status": ImageStatus.READY, "image_png": rendering.png,
                                  "thumbnail_png": rendering.thumbnail_png}
    except Exception as exc:
        log.warning("rendering design %s failed", design_id, exc_info=True)
        values = {"image_status": ImageStatus.FAILED, "image_error": _reason(exc)}
    with session_scope(settings) as session:
        session.execute(update(Design).where(Design.id == design_id, Design.image_status == ImageStatus.PENDING)
                        .values(**values))
    return str(values["image_status"])


# --- training --------------------------------------------------------------------------------------

class TrainingReporter:
    """The training callback: writes progress and metrics (throttled), polls the cancel flag.

    Returns False (stop cleanly) when cancellation was requested or the lease was lost.
    """

    def __init__(self, settings: Settings, job_id: int, owner: str, lost: Any, metrics: list[Any],
                 copier: checkpoints.CheckpointCopier) -> None:
        self.settings, self.job_id, self.owner, self.lost = settings, job_id, owner, lost
        self.metrics, self.copier = metrics, copier
        self.cancelled = False
        self._last_write = 0.0
        self._last_poll = 0.0
        self._last_validation: float | None = None

    def __call__(self, progress: Any) -> bool:
        now = time.monotonic()
        final = progress.episode >= progress.total_episodes
        validation = progress.validation_success
        new_validation = validation is not None and validation != self._last_validation
        if final or new_validation or now - self._last_write >= PROGRESS_WRITE_INTERVAL_S:
            self._write(progress)
            self._last_write = now
        if not self.copier(progress.episode):
            self.lost.set()
        if now - self._last_poll >= self.settings.cancel_poll_interval_s:
            self._last_poll = now
            with session_scope(self.settings) as session:
                row = session.get(TrainingJob, self.job_id)
                self.cancelled = bool(row is not None and row.cancel_requested)
        return not (self.cancelled or self.lost.is_set())

    def _write(self, progress: Any) -> None:
        point = {"episode": progress.episode, "mean_reward": _finite(progress.mean_reward),
                 "success_rate": _finite(progress.success_rate),
                 "validation_success": _finite(progress.validation_success),
                 "episodes_per_s": _finite(progress.episodes_per_s)}
        self._last_validation = progress.validation_success
        self.metrics.append(point)
        if len(self.metrics) > MAX_METRICS_POINTS:
            self.metrics[:] = self.metrics[:-1:2] + self.metrics[-1:]
        state = {"episode": progress.episode, "total": progress.total_episodes,
                 "recent_reward": point["mean_reward"], "validation_success": point["validation_success"],
                 "success_rate": point["success_rate"], "episodes_per_s": point["episodes_per_s"]}
        if not fenced_update(self.settings, TrainingJob, self.job_id, self.owner, progress=state,
                             metrics=list(self.metrics), heartbeat_at=utcnow()):
            self.lost.set()


def _finite(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)


@shared_task(name=TRAIN_TASK, bind=True, acks_late=True, reject_on_worker_lost=True, ignore_result=True)
def train_task(self: Task, job_id: int) -> str:
    """Run (or resume from its checkpoint) one training job; register the policy it produces."""
    return run_training(get_settings(), job_id)


def run_training(settings: Settings, job_id: int) -> str:
    """Train (or resume) the job's request; a finished run registers the next version of its policy name,
    with the designer mode the request asked for.

    A delivery resumes from the job's checkpoint in the database (worker/checkpoints.py: written by
    whichever worker ran it last) or, when none was stored yet, from one in its own DATA_DIR.
    """
    from armforge.rl.configs import as_stored  # a row of an older release lacks the fields added since

    owner = new_owner()
    if not claim(settings, TrainingJob, job_id, owner):
        return "skipped (not queued, or another delivery holds it)"
    with session_scope(settings) as session:
        job = session.get(TrainingJob, job_id)
        assert job is not None
        request: dict[str, Any] = {"algorithm": job.algorithm, "catalog": job.catalog, "episodes": job.episodes,
                   "seed": job.seed, "weights": dict(job.weights),
                   "hyperparameters": as_stored(job.algorithm, job.hyperparameters)}
        policy_name, designer_mode, metrics = job.policy_name, job.designer_mode, list(job.metrics or [])
    out_dir = settings.training_dir / f"job-{job_id}"
    from armforge.rl.artifacts import CHECKPOINT_NAME

    checkpoint_path = out_dir / CHECKPOINT_NAME
    try:
        checkpoints.restore(settings, job_id, checkpoint_path)
    except ArtifactCorrupt as exc:
        return _end_training(settings, job_id, owner, JobStatus.FAILED,
                             error=f"cannot resume: the stored checkpoint is refused ({exc})")
    resume = checkpoint_path.is_file()
    if resume:
        with session_scope(settings) as session:
            job = session.get(TrainingJob, job_id)
            assert job is not None
            job.resumed_count += 1
    from armforge.errors import ArmforgeError
    from armforge.objective import Weights
    from armforge.rl.artifacts import load_policy
    from armforge.rl.training import train

    with heartbeat(settings, TrainingJob, job_id, owner) as beat:
        copier = checkpoints.CheckpointCopier(settings, job_id, owner, checkpoint_path)
        reporter = TrainingReporter(settings, job_id, owner, beat.lost, metrics, copier)
        try:
            result = train(request["algorithm"], catalog=request["catalog"], episodes=request["episodes"],
                           seed=request["seed"], weights=Weights(**request["weights"]),
                           hyperparameters=request["hyperparameters"], out_dir=out_dir, callback=reporter,
                           resume=resume, command=f"POST /training-jobs (job {job_id})")
        except ArmforgeError as exc:
            return _end_training(settings, job_id, owner, JobStatus.FAILED, error=_reason(exc))
        except Exception as exc:
            log.exception("training job %s failed unexpectedly", job_id)
            return _end_training(settings, job_id, owner, JobStatus.FAILED, error=f"internal error: {_reason(exc)}")
        if beat.lost.is_set():
            return "lease lost"
        if result.stopped:
            return _end_training(settings, job_id, owner, JobStatus.CANCELLED, error="cancelled on request",
                                 metrics=list(reporter.metrics))
        try:
            artifact = load_policy(result.policy_path)
        except ArmforgeError as exc:
            return _end_training(settings, job_id, owner, JobStatus.FAILED,
                                 error=f"trained policy refused: {_reason(exc)}")
        data = Path(result.policy_path).read_bytes()
        with session_scope(settings) as session:
            job = session.get(TrainingJob, job_id)
            assert job is not None
            if job.lease_owner != owner or job.status != JobStatus.RUNNING:
                return "lease lost"
            version = register_version(session=session, name=policy_name, data=data,
                                       algorithm=request["algorithm"], catalog=request["catalog"],
                                       metadata=artifact.metadata, metrics=dict(result.summary),
                                       designer_mode=designer_mode, source_job_id=job_id,
                                       source=f"training job {job_id}")
            job.policy_version_id = version.id
            job.status, job.finished_at, job.lease_owner = JobStatus.SUCCEEDED, utcnow(), None
            job.metrics = list(reporter.metrics)
    checkpoints.release(settings, job_id)
    return JobStatus.SUCCEEDED


def _end_training(settings: Settings, job_id: int, owner: str, status: JobStatus, **values: Any) -> str:
    """Finish a training job (fenced by its lease) and delete its stored checkpoint; returns the status."""
    if not finish(settings, TrainingJob, job_id, owner, status, **values):
        return "lease lost"
    checkpoints.release(settings, job_id)
    return status
