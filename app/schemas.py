"""API schemas (pydantic), separate from the ORM models: `XCreate` in, `XPublic` out, `XsPublic` pages.

Every request schema forbids extra fields and uses strict types, so a string where a number belongs
or a misspelt field is a 422 that names the field, never a silent coercion.
"""

from __future__ import annotations

import datetime as dt
import re
from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, field_validator

from app.status import ImageStatus, JobStatus
from armforge.designers import DesignMode
from armforge.goal import DEFAULT_ANGLE_TOLERANCE_DEG
from armforge.objective import MAX_WEIGHT
from armforge.reach import GOAL_BOUND_M
from armforge.rl.configs import CONFIGS, Algorithm, json_schema
from armforge.task import (
    BASE_CLEARANCE_M,
    DEFAULT_TOLERANCE_M,
    MAX_GOALS,
    MAX_NAME_CHARS,
    MAX_OBSTACLES,
    MAX_PAYLOAD_KG,
    MAX_SAFETY_FACTOR,
    MAX_TOLERANCE_M,
    MIN_OBSTACLE_SIZE_M,
    check_payload_kg,
    check_safety_factor,
)

NAME_PATTERN = r"^[a-z0-9][a-z0-9._-]{0,63}$"
"""Registry names and aliases: lower case letters, digits, '.', '_' and '-', at most 64 characters."""

POLICY_REF_PATTERN = re.compile(
    r"^(?P<name>[a-z0-9][a-z0-9._-]{0,63})(?:@(?P<version>[0-9]{1,9})|:(?P<alias>[a-z0-9][a-z0-9._-]{0,63}))?$")

POLICY_REF_JSON_PATTERN = r"^[a-z0-9][a-z0-9._-]{0,63}(@[0-9]{1,9}|:[a-z0-9][a-z0-9._-]{0,63})?$"
"""The same rule without Python's named groups, for the OpenAPI schema (ECMA-262 regular expressions)."""

Coordinate = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=-GOAL_BOUND_M, le=GOAL_BOUND_M)]
Weight = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0.0, le=MAX_WEIGHT)]


def _integral(value: Any) -> Any:
    """JSON has one number type: 5.0 is the integer 5 (JSON Schema agrees); 5.5 stays a float and is refused."""
    if isinstance(value, float) and value.is_integer() and abs(value) < 2**63:
        return int(value)
    return value


JsonInt = Annotated[int, BeforeValidator(_integral)]
"""An integer request field: strict (no strings, no bools, no 5.5) but 5.0 counts as 5."""
DEFAULT_PAYLOAD_KG = 0.0
DEFAULT_SAFETY_FACTOR = 1.0
"""armforge.task.Task's defaults: no payload, the continuous rating as it is."""
DesignStatus = Literal[JobStatus.QUEUED, JobStatus.RUNNING, JobStatus.SUCCEEDED, JobStatus.FAILED]
"""A design's states: a JobStatus, never cancelled."""
HYPERPARAMETER_NAME_PATTERN = r"^[a-z_][a-z0-9_]{0,63}$"
DESIGNER_MODE_TEXT = ("How designs with the registered version run: 'search' (the policy guides a verified search "
                      "under the request's weights) or 'greedy' (the policy's greedy rollout, one reach check)")


class StrictModel(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class Goal(StrictModel):
    """A goal position for the tool, in m, each coordinate within the workspace bound."""

    position: list[Coordinate] = Field(min_length=3, max_length=3, examples=[[0.3, 0.2, 0.2]],
                                       description=f"x, y, z in m, each within +/-{GOAL_BOUND_M}")


class WeightsIn(StrictModel):
    """Objective penalty weights: w_J per actuated joint, w_M per kg."""

    joints: Weight = Field(0.025, description=f"w_J, per actuated joint, 0..{MAX_WEIGHT}", examples=[0.025])
    mass: Weight = Field(0.1, description=f"w_M, per kg of arm mass, 0..{MAX_WEIGHT}", examples=[0.1])


# The bounds are the core's (armforge.task), checked by its own validators below so the message is the
# CLI's; the schema states them too.
PayloadKg = Annotated[float, Field(strict=True, allow_inf_nan=False,
                                   json_schema_extra={"minimum": 0.0, "maximum": MAX_PAYLOAD_KG})]
SafetyFactor = Annotated[float, Field(strict=True, allow_inf_nan=False,
                                      json_schema_extra={"minimum": 1.0, "maximum": MAX_SAFETY_FACTOR})]
PAYLOAD_TEXT = (f"Mass held at the tool point (kg), 0..{MAX_PAYLOAD_KG:g}: every joint must hold the arm and it "
                "against gravity at the reached pose")
SAFETY_FACTOR_TEXT = (f"1..{MAX_SAFETY_FACTOR:g}: a joint is within its rating when |torque| times this is at most "
                      "the actuator's continuous torque rating")


# --- tasks -------------------------------------------------------------------------------------------
# The request's task is the core's task JSON (docs/TASKS.md). Its models here check only shapes and
# types (strict: no strings for numbers, no unknown fields); every value is checked by the core's own
# Task.parse (app/services/designs.py), whose message names the field, so the API, the CLI and the
# frontend refuse the same things with the same words. The bounds below are the core's, stated for the
# schema's readers and generators (json_schema_extra), not checked twice.

Number = Annotated[float, Field(strict=True, allow_inf_nan=False)]


def _no_null(schema: dict[str, Any]) -> None:
    """An optional request field's schema without pydantic's null branch: leave the field out instead
    (`OmittableModel` refuses null)."""
    branches = [b for b in schema.pop("anyOf", []) if b.get("type") != "null"]
    if len(branches) == 1:
        schema.update(branches[0])
    elif branches:
        schema["anyOf"] = branches


def omittable(*, json_schema_extra: dict[str, Any] | None = None, **kwargs: Any) -> Any:
    """Field(None, ...) for an optional request field: its schema offers no null."""
    def extra(schema: dict[str, Any]) -> None:
        _no_null(schema)
        schema.update(json_schema_extra or {})

    return Field(None, json_schema_extra=extra, **kwargs)


class OmittableModel(StrictModel):
    """A request model whose optional fields are left out, never null (null would read as "the default"
    to one client and as an error to the schema)."""

    @field_validator("*", mode="before")
    @classmethod
    def _not_null(cls, value: Any) -> Any:
        if value is None:
            raise ValueError("must not be null (leave the field out for its default)")
        return value
AngleDeg = Annotated[float, Field(strict=True, allow_inf_nan=False,
                                  json_schema_extra={"exclusiveMinimum": 0.0, "maximum": 180.0})]
TOOL_DOWN = [0.0, 0.0, -1.0]
PICK_PLACE_TASK: dict[str, Any] = {
    "goals": [{"position": [0.35, 0.1, 0.08], "tool_axis": TOOL_DOWN, "axis_tolerance_deg": 10},
              {"position": [0.1, -0.4, 0.12], "tool_axis": TOOL_DOWN}],
    "tolerance_m": 0.02, "payload_kg": 0.3, "safety_factor": 1.0, "floor": True,
    "obstacles": [{"box": {"center": [0.3, -0.1, 0.02], "size": [0.3, 0.3, 0.04]}}],
    "name": "pick and place over a table"}
"""The pick-and-place example of the schema: two goals, the gripper pointing down, a table, 0.3 kg."""


class TaskGoalIn(OmittableModel):
    """One goal of a task: a tool position and optionally the gripper's direction (a tool axis) or its
    whole orientation, each with an angular tolerance."""

    position: list[Coordinate] = Field(min_length=3, max_length=3, examples=[[0.35, 0.1, 0.08]],
                                       description=f"x, y, z of the tool point in m, each within +/-{GOAL_BOUND_M:g}")
    tool_axis: list[Number] | None = omittable(
        min_length=3, max_length=3, examples=[TOOL_DOWN],
        description="The direction the gripper must point, a unit vector (the z axis of the URDF's end_effector "
                    "frame, out of the gripper): [0, 0, -1] is pointing down. Omitted: any direction")
    axis_tolerance_deg: AngleDeg | None = omittable(
        examples=[10.0], description=f"Largest angle between the tool axis and tool_axis, (0, 180]; "
                                           f"{DEFAULT_ANGLE_TOLERANCE_DEG:g} when omitted (needs a tool_axis)")
    orientation: list[Number] | None = omittable(
        min_length=4, max_length=4, examples=[[1.0, 0.0, 0.0, 0.0]],
        description="The whole gripper frame, a unit quaternion [x, y, z, w] in the world frame (not beside "
                    "a tool_axis)")
    orientation_tolerance_deg: AngleDeg | None = omittable(
        examples=[15.0], description=f"Largest rotation between the tool frame and orientation, (0, 180]; "
                                           f"{DEFAULT_ANGLE_TOLERANCE_DEG:g} when omitted (needs an orientation)")


ObstacleLength = Annotated[float, Field(strict=True, allow_inf_nan=False,
                                        json_schema_extra={"minimum": MIN_OBSTACLE_SIZE_M})]
Radius = Annotated[float, Field(strict=True, allow_inf_nan=False,
                                json_schema_extra={"minimum": MIN_OBSTACLE_SIZE_M, "maximum": GOAL_BOUND_M})]


class BoxIn(OmittableModel):
    """An axis-aligned box: its centre and its full edge lengths (m)."""

    center: list[Coordinate] = Field(min_length=3, max_length=3, examples=[[0.3, -0.1, 0.02]])
    size: list[ObstacleLength] = Field(min_length=3, max_length=3, examples=[[0.3, 0.3, 0.04]],
                                       description=f"Full edge lengths along x, y, z (m), each at least "
                                                   f"{MIN_OBSTACLE_SIZE_M:g}")


class SphereIn(OmittableModel):
    """A sphere: its centre and radius (m)."""

    center: list[Coordinate] = Field(min_length=3, max_length=3, examples=[[-0.3, -0.3, 0.1]])
    radius: Radius = Field(examples=[0.05], description=f"{MIN_OBSTACLE_SIZE_M:g} to {GOAL_BOUND_M:g} m")


class ObstacleIn(OmittableModel):
    """An obstacle no module may overlap: exactly one of `box` and `sphere`. It must stay
    BASE_CLEARANCE_M from the origin (where the first actuator stands), and no goal may lie inside it."""

    model_config = ConfigDict(json_schema_extra={"minProperties": 1, "maxProperties": 1})

    box: BoxIn | None = omittable(description="A box obstacle (a table, a crate)")
    sphere: SphereIn | None = omittable(description="A sphere obstacle")


def _goal_items(schema: dict[str, Any]) -> None:
    """A task's goals: 1 to MAX_GOALS, each a goal object or a bare [x, y, z] position."""
    schema.update(minItems=1, maxItems=MAX_GOALS)
    schema["items"] = {"anyOf": [schema["items"], {
        "type": "array", "minItems": 3, "maxItems": 3, "examples": [[0.35, 0.1, 0.08]],
        "items": {"type": "number", "minimum": -GOAL_BOUND_M, "maximum": GOAL_BOUND_M},
        "description": "A bare [x, y, z] (m): the goal {\"position\": [x, y, z]}"}]}


class TaskIn(OmittableModel):
    """A task (the core's task JSON, docs/TASKS.md): 1 to 8 goals the one arm must reach, each in its
    own feasible pose, and what every pose must meet. Only `goals[].position` is required."""

    model_config = ConfigDict(json_schema_extra={"examples": [PICK_PLACE_TASK]})

    goals: list[TaskGoalIn] = Field(json_schema_extra=_goal_items,
                                    description=f"1 to {MAX_GOALS} goals, in the order the arm visits them; "
                                                "a goal may be written as a bare [x, y, z] (as in a task "
                                                "file), which is the goal {\"position\": [x, y, z]}")
    tolerance_m: Number | None = omittable(json_schema_extra={"exclusiveMinimum": 0.0, "maximum": MAX_TOLERANCE_M},
                                examples=[DEFAULT_TOLERANCE_M],
                                description=f"The tool point must come this close to every goal position (m), "
                                            f"(0, {MAX_TOLERANCE_M:g}]; {DEFAULT_TOLERANCE_M:g} when omitted")
    payload_kg: PayloadKg | None = omittable(description=PAYLOAD_TEXT + "; 0 when omitted", examples=[0.3])
    safety_factor: SafetyFactor | None = omittable(description=SAFETY_FACTOR_TEXT + "; 1 when omitted",
                                                  examples=[1.5])
    floor: bool | None = omittable(examples=[True],
                                  description="Nothing but the base may go below z = 0 (true when omitted)")
    obstacles: list[ObstacleIn] | None = omittable(
        json_schema_extra={"maxItems": MAX_OBSTACLES}, examples=[PICK_PLACE_TASK["obstacles"]],
        description=f"Up to {MAX_OBSTACLES} boxes and spheres no module may overlap; none within "
                    f"{BASE_CLEARANCE_M:g} m of the origin, no goal inside one")
    name: str | None = omittable(json_schema_extra={"maxLength": MAX_NAME_CHARS}, examples=["pick and place"],
                      description=f"A label, at most {MAX_NAME_CHARS} characters")

    @field_validator("goals", mode="before")
    @classmethod
    def _bare_goals(cls, value: Any) -> Any:
        if isinstance(value, list):
            return [{"position": goal} if isinstance(goal, list) else goal for goal in value]
        return value

    def core_json(self) -> dict[str, Any]:
        """What the request said, as the task JSON Task.parse reads (omitted fields stay the core's defaults)."""
        return self.model_dump(exclude_unset=True)


def _goal_xor_task(schema: dict[str, Any]) -> None:
    """Exactly one of `goal` and `task`; `payload_kg` and `safety_factor` only beside a `goal` (a task
    states its own)."""
    schema["oneOf"] = [
        {"required": ["goal"], "not": {"required": ["task"]}},
        {"required": ["task"], "not": {"anyOf": [{"required": [name]}
                                                 for name in ("goal", "payload_kg", "safety_factor")]}}]


class DesignCreate(StrictModel):
    """A design request: one goal position (`goal`, with `payload_kg` and `safety_factor` beside it) or a
    task (`task`: several goals, tool axes, obstacles, its own payload and safety factor), never both."""

    model_config = ConfigDict(json_schema_extra=_goal_xor_task)

    goal: Goal | None = omittable(description="One goal position (the one-goal task); give this or `task`")
    task: TaskIn | None = omittable(description="A task (docs/TASKS.md); give this or `goal`")
    weights: WeightsIn = Field(default_factory=WeightsIn)
    payload_kg: PayloadKg = Field(DEFAULT_PAYLOAD_KG, description=PAYLOAD_TEXT + " (beside `goal` only)",
                                  examples=[0.25])
    safety_factor: SafetyFactor = Field(DEFAULT_SAFETY_FACTOR, description=SAFETY_FACTOR_TEXT + " (beside `goal` "
                                        "only)", examples=[1.5])
    policy: str | None = Field(None, max_length=140, examples=["dqn", "dqn@1", "dqn:default"],
                               json_schema_extra={"pattern": POLICY_REF_JSON_PATTERN},
                               description="'name' (its default alias, else its latest version), "
                                           "'name@version' or 'name:alias'; omitted: the service's DEFAULT_POLICY "
                                           "(unset: the core's default designer for the task, hebi-x-hybrid by search "
                                           "for a plain goal, hebi-x-dqn by search otherwise)")

    @field_validator("policy")
    @classmethod
    def _policy_ref(cls, value: str | None) -> str | None:
        if value is not None and not POLICY_REF_PATTERN.match(value):
            raise ValueError("must be 'name', 'name@version' or 'name:alias' (lower-case name)")
        return value

    @field_validator("goal", "task", mode="before")
    @classmethod
    def _not_null(cls, value: Any) -> Any:
        return OmittableModel._not_null(value)

    @field_validator("payload_kg")
    @classmethod
    def _payload(cls, value: float) -> float:
        return check_payload_kg(value, "payload_kg")

    @field_validator("safety_factor")
    @classmethod
    def _safety_factor(cls, value: float) -> float:
        return check_safety_factor(value, "safety_factor")


DESIGN_EXAMPLES = {
    "goal": {"summary": "One goal position", "value": {"goal": {"position": [0.3, 0.2, 0.2]}, "payload_kg": 0.25}},
    "pick-and-place": {"summary": "A pick-and-place task: two goals, gripper down, a table, 0.3 kg",
                       "value": {"task": PICK_PLACE_TASK, "weights": {"joints": 0.025, "mass": 0.1}}},
}
"""The request examples OpenAPI shows (POST /designs)."""


class PolicyRef(BaseModel):
    name: str = Field(examples=["hebi-x-dqn"])
    version: int = Field(examples=[1])


class DesignLinks(BaseModel):
    self: str = Field(examples=["/designs/7"])
    urdf: str = Field(description="The arm as URDF", examples=["/designs/7/urdf"])
    hrdf: str = Field(description="The arm in HEBI's robot format (404 when HEBI's kit cannot build it)",
                      examples=["/designs/7/hrdf"])
    image: str = Field(description="800x600 PNG: the arm at every goal's pose (the others ghosted), the goals, "
                                   "tool axes and obstacles", examples=["/designs/7/image.png"])
    thumbnail: str = Field(description="200x150 PNG of the same picture", examples=["/designs/7/thumbnail.png"])


class ModulePublic(BaseModel):
    model_config = ConfigDict(extra="allow")

    name: str = Field(examples=["X8-9"])
    group: str = Field(examples=["actuator"])


class ArrangementPublic(BaseModel):
    model_config = ConfigDict(extra="allow")

    catalog: str = Field(examples=["hebi-x"])
    modules: list[ModulePublic] = Field(examples=[[{"name": "X8-9", "group": "actuator", "mass_kg": 0.48},
                                                   {"name": "gripper", "group": "end_effector", "mass_kg": 0.2}]])


BOM_EXAMPLE = {"catalog": "hebi-x", "parts": [
    {"part": "X8-9", "group": "actuator", "modules": ["X8-9"], "count": 2, "mass_kg": 0.96},
    {"part": "X5", "group": "link", "modules": ["X5-link"], "count": 1, "mass_kg": 0.319,
     "links": [{"position": 4, "extension_m": 0.3, "twist_rad": 0.0, "mass_kg": 0.319}]},
    {"part": "Custom", "group": "end_effector", "modules": ["gripper"], "count": 1, "mass_kg": 0.2}],
    "modules": 5, "joints": 2, "total_mass_kg": 1.479}
HRDF_EXAMPLE = ('<?xml version="1.0" encoding="UTF-8"?>\n<robot version="1.2.0">\n  <actuator type="X8-9"/>\n'
                '  <link type="X5" extension="0.3" twist="0"/>\n  <actuator type="X8-9"/>\n'
                '  <end-effector type="Custom" mass="0.2" com_trans="0 0 0.04" output_trans="0 0 0.08"/>\n</robot>\n')


class TaskGoalPublic(BaseModel):
    """A goal as the task stores it (the core's task JSON: tool axes normalised, tolerances filled in)."""

    model_config = ConfigDict(extra="allow")

    position: list[float] = Field(examples=[[0.35, 0.1, 0.08]])
    tool_axis: list[float] | None = Field(None, examples=[TOOL_DOWN])
    axis_tolerance_deg: float | None = Field(None, examples=[10.0])
    orientation: list[float] | None = Field(None, examples=[None])
    orientation_tolerance_deg: float | None = Field(None, examples=[None])


class TaskPublic(BaseModel):
    """The task a design was made for, as the core stores it (Task.to_json; docs/TASKS.md); a one-goal
    request is the one-goal task of its goal with its payload and safety factor."""

    model_config = ConfigDict(extra="allow", json_schema_extra={"examples": [PICK_PLACE_TASK]})

    goals: list[TaskGoalPublic]
    tolerance_m: float = Field(DEFAULT_TOLERANCE_M, examples=[0.02])
    payload_kg: float = Field(DEFAULT_PAYLOAD_KG, examples=[0.3])
    safety_factor: float = Field(DEFAULT_SAFETY_FACTOR, examples=[1.0])
    floor: bool = Field(True, examples=[True])
    obstacles: list[dict[str, Any]] = Field(default_factory=list, examples=[PICK_PLACE_TASK["obstacles"]])
    name: str | None = Field(None, examples=["pick and place over a table"])


JOINT_EXAMPLE = {"slot0_X5-1_joint": 1.78, "slot2_X5-4_joint": 1.85}


class GoalResultPublic(BaseModel):
    """One goal's outcome, in task order: whether the arm reached it at a feasible pose, the errors
    measured by forward kinematics, the pose and its torques."""

    model_config = ConfigDict(extra="allow")

    position: list[float] = Field(description="The goal position (m)", examples=[[0.35, 0.1, 0.08]])
    reached: bool = Field(description="Within tolerance (position, and axis where asked) at a feasible pose",
                          examples=[True])
    position_reached: bool | None = Field(None, description="The pose requirement met, feasible or not",
                                          examples=[True])
    feasible: bool | None = Field(None, description="The pose holds (null when no pose reached)", examples=[True])
    reason: str | None = Field(None, description="Why this goal was not reached", examples=[None])
    position_error_m: float | None = Field(None, examples=[0.0037])
    axis_error_deg: float | None = Field(None, description="Angle between the tool axis and the one asked for",
                                         examples=[2.1])
    orientation_error_deg: float | None = Field(None, examples=[None])
    tool_axis: list[float] | None = Field(None, description="The tool's z axis the pose achieved",
                                          examples=[[-0.036, -0.009, -0.999]])
    orientation: list[float] | None = Field(None, description="The tool frame's quaternion [x, y, z, w]",
                                            examples=[[0.7, 0.7, 0.0, 0.0]])
    ik_solution: dict[str, float] | None = Field(None, description="Joint angles, base to tip (rad)",
                                                 examples=[JOINT_EXAMPLE])
    end_effector_m: list[float] | None = Field(None, examples=[[0.349, 0.099, 0.083]])
    torque_nm: dict[str, float] | None = Field(None, description="Static gravity torque per joint (N m)",
                                               examples=[{"slot0_X5-1_joint": 0.0, "slot2_X5-4_joint": 0.87}])
    torque_ratio: dict[str, float] | None = Field(None, description="|torque| x safety factor / continuous "
                                                                    "rating per joint", examples=[
                                                      {"slot0_X5-1_joint": 0.0, "slot2_X5-4_joint": 0.22}])
    clearance_m: float | None = Field(None, examples=[0.0074])
    ik_calls: int | None = Field(None, examples=[2])
    restarts: int | None = Field(None, examples=[0])
    tolerance_m: float | None = Field(None, examples=[0.02])


class DesignPublic(BaseModel):
    """A design: its request, status and, once succeeded, the verified arm. The result fields are null
    until the design succeeded; `reached` means within tolerance at a feasible pose (every joint within
    its rating with the payload, no self-collision, nothing below the floor)."""

    id: int = Field(examples=[7])
    status: DesignStatus = Field(examples=["succeeded"])
    created_at: dt.datetime = Field(examples=["2026-12-16T07:30:00Z"])
    started_at: dt.datetime | None = Field(None, examples=["2026-12-16T07:30:00.050Z"])
    finished_at: dt.datetime | None = Field(None, examples=["2026-12-16T07:30:00.140Z"])
    goal: Goal = Field(description="The goal position (a task's first goal)")
    task: TaskPublic | None = Field(None, description="The task it was made for (null on designs from before "
                                                      "tasks were stored: the one-goal task of `goal`)")
    goal_count: int = Field(1, description="Goals in its task", examples=[2])
    weights: WeightsIn
    payload_kg: float = Field(DEFAULT_PAYLOAD_KG, description=PAYLOAD_TEXT, examples=[0.25])
    safety_factor: float = Field(DEFAULT_SAFETY_FACTOR, description=SAFETY_FACTOR_TEXT, examples=[1.5])
    policy_requested: str | None = Field(None, description="The policy the request named", examples=["hebi-x-dqn"])
    policy: PolicyRef | None = Field(None, description="The registry version that designed it")
    catalog: str = Field(description="The module catalog it is built from", examples=["hebi-x"])
    arrangement: ArrangementPublic | None = None
    reached: bool | None = Field(None, description="Every goal within tolerance at a feasible pose",
                                 examples=[True])
    goals: list[GoalResultPublic] | None = Field(None, description="Each goal's outcome, in task order")
    goals_reached: int | None = Field(None, description="Goals reached at a feasible pose", examples=[2])
    reach_fraction: float | None = Field(None, description="goals_reached / goal_count: F's reach term",
                                         examples=[1.0])
    position_reached: bool | None = Field(None, description="Within tolerance, feasible or not", examples=[True])
    feasible: bool | None = Field(None, description="The pose holds: torques within ratings, no self-collision, "
                                                     "nothing below the floor (null when no pose reached)",
                                  examples=[True])
    reason: str | None = Field(None, description="Why it did not reach, when it did not (readable)",
                               examples=["slot2_X8-9_joint needs 1.32 times its continuous rating"])
    position_error_m: float | None = Field(None, description="The largest goal's position error (m)",
                                           examples=[0.0004])
    tolerance_m: float | None = Field(None, examples=[0.02])
    joints: int | None = Field(None, description="Actuated joints", examples=[4])
    mass_kg: float | None = Field(None, examples=[2.713])
    objective: float | None = Field(None, description="F = reach - w_J joints - w_M mass", examples=[0.6287])
    ik_solution: dict[str, float] | None = Field(None, description="The first goal's joint angles by joint name, "
                                                 "base to tip (rad); every goal's are in `goals`",
                                                 examples=[{"slot0_X8-9_joint": 2.72, "slot2_X8-9_joint": 1.70}])
    end_effector_m: list[float] | None = Field(None, examples=[[0.3, 0.2, 0.2]])
    torque_nm: dict[str, float] | None = Field(None, description="Static gravity torque of each joint at the first "
                                                                 "goal's pose, payload included (N m)",
                                               examples=[{"slot0_X8-9_joint": 0.0, "slot2_X8-9_joint": -2.03}])
    torque_ratio: dict[str, float] | None = Field(
        None, description="Each joint's |torque| times the safety factor over its continuous rating (1 = at the "
                          "rating), at the first goal's pose (every goal's are in `goals`)",
        examples=[{"slot0_X8-9_joint": 0.0, "slot2_X8-9_joint": 0.23}])
    clearance_m: float | None = Field(None, description="Smallest gap between modules that are not neighbours, "
                                                        "and to the floor (m)", examples=[0.018])
    hrdf: str | None = Field(None, description="The arm in HEBI's robot format (HRDF 1.2.0); null when HEBI's kit "
                                               "cannot build it", examples=[HRDF_EXAMPLE])
    bill_of_materials: dict[str, Any] | None = Field(
        None, description="The parts to order by HEBI's names, counts, each link's extension and twist, and the "
                          "arm's mass (kg)", examples=[BOM_EXAMPLE])
    image_status: ImageStatus = Field(ImageStatus.PENDING, description=(
        "The picture: pending (to be drawn), ready, failed (could not be drawn; the design is fine) or none "
        "(the design failed and will never get one); every value but pending is final"), examples=["ready"])
    error: str | None = Field(None, description="Why the design failed",
                              examples=["design stopped: it ran past its time limit of 30 s (DESIGN_TIME_LIMIT_S)"])
    links: DesignLinks


class DesignsPublic(BaseModel):
    """A page of designs, newest first; pass `next_cursor` as `cursor` for the next page."""

    items: list[DesignPublic]
    next_cursor: str | None = None


def catalog_names(schema: dict[str, Any]) -> None:
    """Documents the built-in catalog names as an enum (read when the schema is generated, not at import)."""
    from armforge.catalog import builtin_catalogs

    schema["enum"] = sorted(builtin_catalogs())


def _hyperparameters_by_algorithm(schema: dict[str, Any]) -> None:
    """Each algorithm's hyperparameters (armforge.rl.configs: names, types, bounds, defaults, what each
    means), as one branch per algorithm: the JSON Schema of what POST /training-jobs accepts."""
    schema["oneOf"] = [{"properties": {"algorithm": {"const": algorithm}, "hyperparameters": json_schema(cls)}}
                       for algorithm, cls in CONFIGS.items()]


class TrainingJobCreate(StrictModel):
    """A training job request. Its `hyperparameters` are those of its `algorithm` (one schema branch per
    algorithm); a rule relating two of them (temperature_min <= temperature_start, batch_size <=
    buffer_size, log_std_min < log_std_max) is checked at submission too."""

    model_config = ConfigDict(json_schema_extra=_hyperparameters_by_algorithm)

    algorithm: Algorithm
    catalog: str = Field("hebi-x", max_length=100, description="A built-in catalog name",
                         json_schema_extra=catalog_names)
    episodes: JsonInt = Field(ge=1, description="Training episodes (capped by the server, see 422 detail)")
    seed: JsonInt = Field(0, ge=0, le=2**31 - 1)
    weights: WeightsIn = Field(default_factory=WeightsIn)
    hyperparameters: dict[str, Any] = Field(
        default_factory=dict, max_length=64, examples=[{"learning_rate": 0.0005, "hidden": [64, 64]}],
        description="Overrides of the algorithm's defaults; an unknown name, a wrong type or a value out of "
                    "bounds is a 422 naming `hyperparameters.<name>`. The job stores the complete config.")
    policy_name: str | None = Field(None, pattern=NAME_PATTERN,
                                    description="Registry name for the trained policy (default: the algorithm)")
    designer_mode: DesignMode = Field("search", description=DESIGNER_MODE_TEXT)

    @field_validator("hyperparameters")
    @classmethod
    def _names(cls, value: dict[str, Any]) -> dict[str, Any]:
        """Names only: the values are checked against the algorithm's config when the job is submitted."""
        for key in value:
            if not re.match(HYPERPARAMETER_NAME_PATTERN, key):
                raise ValueError(f"hyperparameter name {key!r} is not a lower-case identifier")
        return value


class Progress(BaseModel):
    episode: int = 0
    total: int = 0
    recent_reward: float | None = None
    validation_success: float | None = None


class TrainingJobLinks(BaseModel):
    self: str
    cancel: str


class TrainingJobPublic(BaseModel):
    """A training job: request, status, live progress, metrics history and the version it produced."""

    id: int
    status: JobStatus
    algorithm: str
    catalog: str
    episodes: int
    seed: int
    weights: WeightsIn
    hyperparameters: dict[str, Any] = Field(description="The algorithm's complete config the job runs with")
    policy_name: str
    designer_mode: DesignMode = Field(description=DESIGNER_MODE_TEXT)
    created_at: dt.datetime
    started_at: dt.datetime | None = None
    finished_at: dt.datetime | None = None
    cancel_requested: bool = False
    attempts: int = 0
    resumed_count: int = 0
    progress: Progress
    metrics: list[dict[str, Any]] = Field(default_factory=list)
    policy: PolicyRef | None = Field(None, description="The registry version this job produced")
    error: str | None = None
    links: TrainingJobLinks


class TrainingJobsPublic(BaseModel):
    items: list[TrainingJobPublic]
    next_cursor: str | None = None


class PolicyVersionPublic(BaseModel):
    """An immutable registry version."""

    name: str
    version: int
    algorithm: str
    catalog: str
    sha256: str
    designer_mode: DesignMode = Field(description=DESIGNER_MODE_TEXT)
    metadata: dict[str, Any]
    metrics: dict[str, Any]
    source_job_id: int | None = None
    source: str = ""
    aliases: list[str] = Field(default_factory=list)
    created_at: dt.datetime


class AliasPublic(BaseModel):
    alias: str
    version: int
    updated_at: dt.datetime


class AliasEventPublic(BaseModel):
    alias: str
    from_version: int | None
    to_version: int
    actor: str
    at: dt.datetime


class PolicyPublic(BaseModel):
    """A registered policy name with its versions, aliases and alias history."""

    name: str
    description: str
    created_at: dt.datetime
    latest_version: int | None
    aliases: list[AliasPublic]
    versions: list[PolicyVersionPublic]
    alias_history: list[AliasEventPublic]


class PolicySummary(BaseModel):
    name: str
    description: str
    latest_version: int | None
    aliases: dict[str, int]


class PoliciesPublic(BaseModel):
    items: list[PolicySummary]


class AliasUpdate(StrictModel):
    version: JsonInt = Field(ge=1)


class Health(BaseModel):
    status: Literal["ok"]


class ReadyCheck(BaseModel):
    ok: bool
    detail: str


class Readiness(BaseModel):
    ready: bool
    checks: dict[str, ReadyCheck]


class ProblemError(BaseModel):
    field: str
    message: str


class Problem(BaseModel):
    """An RFC 9457 problem detail (application/problem+json)."""

    type: str = "about:blank"
    title: str
    status: int
    detail: str
    instance: str | None = None
    errors: list[ProblemError] | None = None
