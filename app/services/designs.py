"""Design rows: create (and enqueue after the commit), read, list with keyset pagination, present."""

from __future__ import annotations

import base64
import binascii
import re
from typing import Literal

from celery import Celery
from sqlalchemy import func, or_, select
from sqlalchemy.orm import Session

from app.core.db import begin_readonly
from app.core.problems import ApiProblem, InvalidField, NotFound, ServiceUnavailable
from app.core.queue import DESIGN_TASK
from app.models import Design, Policy, PolicyVersion
from app.schemas import DEFAULT_PAYLOAD_KG, DEFAULT_SAFETY_FACTOR, DesignCreate, DesignLinks, DesignPublic, PolicyRef
from app.services.jobs import store_and_enqueue
from app.services.registry import resolve_policy
from app.status import UNFINISHED_STATUSES, JobStatus
from armforge.catalog import builtin_catalogs
from armforge.designers.spec import DEFAULT_CATALOG
from armforge.errors import ArmforgeError
from armforge.task import Task

MAX_ID = 2**31 - 1
"""The largest job id: ids are `integer` columns, 32-bit on PostgreSQL (path parameters say the same)."""
CURSOR_ID = re.compile(r"[1-9][0-9]{0,9}")

RESULT_FIELDS = ("arrangement", "reached", "goals", "goals_reached", "reach_fraction", "position_reached",
                 "feasible", "reason", "position_error_m", "tolerance_m", "joints", "mass_kg", "objective",
                 "ik_solution", "end_effector_m", "torque_nm", "torque_ratio", "clearance_m", "hrdf",
                 "bill_of_materials")
"""The worker's stored result (the core's design JSON) as the API shows it."""


BACKLOG_RETRY_AFTER_S = 5
"""What a 503 for a full backlog tells the client to wait (s)."""


TASK_FIELD = re.compile(r"(?:goals|obstacles)(?:\[\d+\])?(?:\.[a-z_]+(?:\[\d+\])?)*"
                        r"|tolerance_m|payload_kg|safety_factor|floor|name")
"""The field a core TaskError starts with (`goals[1].tool_axis must be a unit vector ...`)."""
GoalFilter = Literal["one", "several"]


def task_problem(exc: ArmforgeError) -> ApiProblem:
    """A core task error as a 422 naming the field under `task` (`task.goals[1].tool_axis`)."""
    message = str(exc)
    found = TASK_FIELD.match(message)
    if found is None or (found.end() < len(message) and message[found.end()] not in " :"):
        return ApiProblem(422, f"task: {message}", field="task")
    return ApiProblem(422, f"task.{message}", field=f"task.{found.group(0)}")


def request_task(design_in: DesignCreate) -> Task:
    """The core's Task for a request: its `task` (checked by Task.parse, 422 naming the field) or the
    one-goal task of its `goal` with `payload_kg` and `safety_factor`. Exactly one of goal and task."""
    given = design_in.model_fields_set
    if ("goal" in given) == ("task" in given):
        if "task" in given:
            raise InvalidField("task", "give either goal (one position) or task (1 to 8 goals), not both")
        raise InvalidField("goal", "field required: give goal (one position) or task (1 to 8 goals)")
    if design_in.task is None:
        assert design_in.goal is not None  # exactly one of them, checked above
        return Task.single(design_in.goal.position, payload_kg=design_in.payload_kg,
                           safety_factor=design_in.safety_factor)
    for name in ("payload_kg", "safety_factor"):
        if name in given:
            raise InvalidField(name, f"beside a task, {name} belongs inside it (task.{name})")
    try:
        return Task.parse(design_in.task.core_json())
    except ArmforgeError as exc:
        raise task_problem(exc) from None


def backlog(session: Session) -> int:
    """Designs queued or running (read through the status index)."""
    return int(session.scalar(select(func.count(Design.id)).where(Design.status.in_(UNFINISHED_STATUSES))) or 0)


def submit_design(*, session: Session, celery_app: Celery, design_in: DesignCreate,
                  default_policy: str | None, max_backlog: int) -> Design:
    """Store a queued design, commit, then publish its task; on a broker failure remove the row (503).

    The policy is resolved in a read transaction of its own, so the write lock (SQLite has one) is
    held only for the backlog count and the insert. With `max_backlog` designs queued or running it
    answers 503 and stores nothing. On SQLite the count and the insert share the write lock, so the
    cap is exact; on PostgreSQL concurrent requests can each see room and pass it by at most their number.
    """
    task = request_task(design_in)
    begin_readonly(session)
    version = resolve_policy(session=session, ref=design_in.policy, default_policy=default_policy, task=task)
    session.commit()
    waiting = backlog(session)
    if waiting >= max_backlog:
        session.rollback()
        raise ServiceUnavailable(f"the design queue is full ({waiting} designs queued or running, the cap is "
                                 f"{max_backlog}); nothing was stored, try again later", BACKLOG_RETRY_AFTER_S)
    design = Design(goal_m=list(task.goals[0].position_m), task=task.to_json(), goal_count=len(task.goals),
                    weights=design_in.weights.model_dump(),
                    policy_requested=design_in.policy, policy_version=version,
                    catalog=version.catalog if version is not None else DEFAULT_CATALOG)
    return store_and_enqueue(session=session, celery_app=celery_app, row=design, task=DESIGN_TASK)


def get_design(*, session: Session, design_id: int) -> Design:
    design = session.get(Design, design_id)
    if design is None:
        raise NotFound(f"no design with id {design_id}")
    return design


def encode_cursor(last_id: int) -> str:
    return base64.urlsafe_b64encode(f"id:{last_id}".encode()).decode().rstrip("=")


def decode_cursor(cursor: str) -> int:
    """The id a cursor stands for; InvalidField('cursor') when it is not one this API issued."""
    try:
        text = base64.urlsafe_b64decode(cursor + "=" * (-len(cursor) % 4)).decode()
        kind, _, value = text.partition(":")
        # ASCII digits, no leading zero, within the ids the API hands out: str.isdigit() alone let
        # '١٢٣' through and a 20-digit id overflowed the database driver (a 500).
        if kind != "id" or not CURSOR_ID.fullmatch(value) or int(value) > MAX_ID:
            raise ValueError(text)
        return int(value)
    except (ValueError, binascii.Error, UnicodeDecodeError):
        raise InvalidField("cursor", "not a cursor this API issued (use next_cursor from a page)") from None


def list_designs(*, session: Session, limit: int, cursor: str | None, status: JobStatus | None = None,
                 reached: bool | None = None, catalog: str | None = None,
                 policy: str | None = None, goals: GoalFilter | None = None) -> tuple[list[Design], str | None]:
    """Designs newest first (by id, keyset), optionally filtered; and the cursor of the next page.

    An unknown catalog or policy name is an InvalidField naming it (a typo should not read as "no
    designs"): catalogs are the built-in ones and those of registered versions, policies the
    registered names.
    """
    query = select(Design).order_by(Design.id.desc()).limit(limit + 1)
    if cursor is not None:
        query = query.where(Design.id < decode_cursor(cursor))
    if status is not None:
        query = query.where(Design.status == status)
    if reached is not None:
        query = query.where(Design.reached.is_(reached))
    if goals == "one":  # rows from before goal_count was stored are one-goal designs
        query = query.where(or_(Design.goal_count.is_(None), Design.goal_count == 1))
    elif goals == "several":
        query = query.where(Design.goal_count > 1)
    if catalog is not None:
        known = set(builtin_catalogs()) | set(session.scalars(select(PolicyVersion.catalog).distinct()))
        if catalog not in known:
            raise InvalidField("catalog", f"unknown catalog {catalog!r} (known: {', '.join(sorted(known))})")
        query = query.where(Design.catalog == catalog)
    if policy is not None:
        policy_id = session.scalar(select(Policy.id).where(Policy.name == policy))
        if policy_id is None:
            names = ", ".join(session.scalars(select(Policy.name).order_by(Policy.name))) or "none registered"
            raise InvalidField("policy", f"unknown policy {policy!r} (known: {names})")
        query = query.join(PolicyVersion, Design.policy_version_id == PolicyVersion.id).where(
            PolicyVersion.policy_id == policy_id)
    rows = list(session.scalars(query).unique())
    next_cursor = encode_cursor(rows[limit - 1].id) if len(rows) > limit else None
    return rows[:limit], next_cursor


def design_public(design: Design) -> DesignPublic:
    """The API view of a design row."""
    base = f"/designs/{design.id}"
    policy = None
    if design.policy_version is not None:
        policy = PolicyRef(name=design.policy_version.policy.name, version=design.policy_version.version)
    fields = {}
    if design.status == JobStatus.SUCCEEDED and design.result:
        fields = {k: design.result.get(k) for k in RESULT_FIELDS}
    task = design.task or {}
    return DesignPublic.model_validate({
        "id": design.id, "status": design.status, "created_at": design.created_at,
        "started_at": design.started_at, "finished_at": design.finished_at,
        "goal": {"position": design.goal_m}, "task": design.task, "goal_count": design.goal_count or 1,
        "weights": design.weights,
        "payload_kg": task.get("payload_kg", DEFAULT_PAYLOAD_KG),
        "safety_factor": task.get("safety_factor", DEFAULT_SAFETY_FACTOR),
        "policy_requested": design.policy_requested, "policy": policy, "catalog": design.catalog,
        "image_status": design.image_status,
        "error": design.error if design.status == JobStatus.FAILED else None,
        "links": DesignLinks(self=base, urdf=f"{base}/urdf", hrdf=f"{base}/hrdf", image=f"{base}/image.png",
                             thumbnail=f"{base}/thumbnail.png"),
        **fields,
    })
