"""Is a pose buildable and holdable? Static torque, self-collision and the floor at one joint configuration.

`check_pose` judges a pose of a body loaded by the reach checker and returns a `Feasibility` value
(never an exception for an infeasible pose):

- **Torque.** The static holding torque of every joint is PyBullet's inverse dynamics at zero velocity
  and acceleration (fixed base, gravity set after every resetSimulation, inertials from the URDF), plus
  a payload of m kg at the tool point as J^T (0, 0, m g) with J the tool point's linear Jacobian
  (`calculateJacobian`). A joint is within its rating when |torque| * safety_factor <= the actuator's
  continuous rating (`rating_nm`).
- **Self-collision** between modules that are not neighbours. Neighbours, never checked: (a) modules
  next to each other in the chain (they share a face); (b) modules with no revolute joint between them
  (their relative pose never changes, so an overlap of our primitive shapes there is a modelling
  artefact of parts HEBI bolts together, not a pose to avoid); (c) pairs already touching in the home
  pose (all joint angles zero), as Timor-python does: an actuator housing is a cylinder about its own
  joint axis, so a part that touches it in the home pose across that joint touches it in every pose.
  `getClosestPoints` ignores collision filters, so the pairs are chosen here, not by PyBullet flags.
- **Floor** (when the task has one): nothing but the base (the modules fixed to the world: the first
  actuator's housing) may reach below z = 0, tested against a plane body with `getClosestPoints`.
- **Obstacles** (the task's boxes and spheres, static PyBullet collision bodies the checker owns):
  no module may overlap one, tested with `getClosestPoints` for the modules whose bounding boxes come
  near the obstacle's. Only the poses are checked, not the motion between them.

Distances come from `getClosestPoints` (signed: negative is penetration). Primitives that merely touch
read up to about 1 mm apart or overlapping (measured: a cylinder standing on the plane reads -1.0 mm),
and the boxes and cylinders of the URDF approximate the parts to a few mm, so two shapes collide when
they overlap by more than `CONTACT_SLACK_M`. Only pairs whose axis-aligned bounding boxes come within
`CLEARANCE_RANGE_M` are queried (a box gap is a lower bound on the shapes' distance), so a check costs
one inverse-dynamics call, one AABB per link and a few distance queries.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from armforge.arrangement import Arrangement
from armforge.catalog import Module
from armforge.kinematics import frames, pose
from armforge.task import Task
from armforge.urdf import module_shapes

GRAVITY_M_S2 = 9.81
"""Standard gravity; the checker's world and the payload term both use it."""
CONTACT_SLACK_M = 0.002
"""Two shapes collide (or a module is below the floor) when they overlap by more than this (m)."""
CLEARANCE_RANGE_M = 0.05
"""Clearances are measured up to this distance (m); a clearance at least this large is reported as it."""
_FAR_M = 10.0
_PROBE_ANGLES_RAD = (1.1, 2.3, -2.0, -0.7)

HOME_TORQUE_BAND = 1e-6
"""`home_verdict` leaves a torque ratio within this of 1 to PyBullet (its figures differ from PyBullet's by the
URDF's rounding of numbers to 1e-9)."""
HOME_FLOOR_BAND_M = 0.005
"""`home_verdict` leaves a floor clearance within this (m) of -CONTACT_SLACK_M to PyBullet (whose contact
distances read up to about 1 mm off a shape's true one)."""

SELF_COLLISION = "self-collision"
"""How the reason of a pose refused for a self-collision begins (torque, floor and obstacle refusals begin
"torque", "floor" and "obstacle")."""


def rating_nm(module: Module) -> float:
    """The torque (N m) an actuator may hold continuously: its continuous rating (the catalog requires one
    for every actuator; a module without it, not an actuator, is given no limit: inf)."""
    return module.continuous_torque_nm if module.continuous_torque_nm > 0.0 else math.inf


def joint_ratings_nm(arrangement: Arrangement) -> np.ndarray:
    """(n_joints,) continuous ratings (N m) of the arrangement's actuators, base to tip."""
    return np.array([rating_nm(m) for m in arrangement.modules if m.is_actuator], dtype=float)


@dataclass(frozen=True)
class Feasibility:
    """Whether one pose is feasible, why not, and the figures that decide it.

    torque_nm: the static holding torque per joint (N m, signed, payload included); torque_ratio:
    |torque| * safety_factor / continuous rating per joint (feasible when every one is <= 1);
    clearance_m: the smallest signed distance (m) among the checked module pairs and, with a floor,
    between the non-base modules and the floor (negative: overlap), at most CLEARANCE_RANGE_M.
    reason: the first failure (torque, then floor, then obstacles, then self-collision), readable; None
    when feasible. The clearance includes the obstacles.
    """

    feasible: bool
    reason: str | None
    torque_nm: dict[str, float]
    torque_ratio: dict[str, float]
    clearance_m: float

    def to_json(self) -> dict[str, Any]:
        return {"feasible": self.feasible, "reason": self.reason, "torque_nm": dict(self.torque_nm),
                "torque_ratio": dict(self.torque_ratio), "clearance_m": self.clearance_m}


@dataclass(frozen=True)
class BodyModel:
    """What the checks need of one loaded body, found once per body (by link names, in the home pose).

    links: PyBullet link index per module slot; shaped: the slots with collision shapes; pairs: (k, 2)
    slot pairs checked for self-collision; above: the shaped slots not fixed to the world (the base is
    exempt from the floor test); tool_local: the tool frame's origin in its link's centre-of-mass frame
    (calculateJacobian's input). Pairs one joint apart whose distance is the same at every sampled
    angle of that joint (the first part round about the joint's axis) are not queried per pose: their
    distance enters the clearance as `constant_clearance_m`.
    """

    link_names: tuple[str, ...]
    links: np.ndarray
    shaped: np.ndarray
    pairs: np.ndarray
    above: tuple[int, ...]
    tool_local: tuple[float, float, float]
    constant_clearance_m: float = CLEARANCE_RANGE_M
    """The smallest distance among the pairs whose distance no pose changes (not queried per pose)."""


def build_body_model(p: Any, body_id: int, slot_names: Sequence[str], joint_indices: Sequence[int],
                     tool_link: int, *, exclusions: bool = True) -> BodyModel:
    """The BodyModel of a loaded arm; `slot_names`: the URDF link name of each module, base to tip.

    exclusions: False leaves out the home-pose distance queries that find neighbours (c) and the pairs of
    constant distance, and keeps every pair of (a) and (b)'s rule: a superset of the pairs, so a pose that
    passes with this model passes with the full one (the same queries, and more), and one that fails may
    not. Leaves the body in the home pose (every joint at zero).
    """
    by_name = {p.getJointInfo(body_id, j)[12].decode(): j for j in range(p.getNumJoints(body_id))}
    links = np.array([by_name[name] for name in slot_names], dtype=int)
    revolute = set(int(j) for j in joint_indices)
    # A link's segment counts the revolute joints on the way from the base: equal segments are rigid.
    segments = np.array([sum(1 for j in revolute if j <= link) for link in links], dtype=int)
    shaped = np.array([i for i, link in enumerate(links) if p.getCollisionShapeData(body_id, int(link))], dtype=int)
    for j in joint_indices:
        p.resetJointState(body_id, j, 0.0)

    def distance(a: int, b: int) -> float:
        points = p.getClosestPoints(body_id, body_id, _FAR_M, linkIndexA=int(links[a]), linkIndexB=int(links[b]))
        return min((float(pt[8]) for pt in points), default=_FAR_M)

    boxes = {int(i): p.getAABB(body_id, int(links[i])) for i in shaped} if exclusions else {}
    pairs = []
    constant = CLEARANCE_RANGE_M
    for a_pos, a in enumerate(shaped):
        for b in shaped[a_pos + 1:]:
            if b - a < 2 or segments[a] == segments[b]:
                continue  # chain neighbours and rigidly joined modules
            if not exclusions:
                pairs.append((int(a), int(b)))
                continue
            gap = _box_gap(boxes[int(a)], boxes[int(b)])  # a lower bound on their distance: skip queries
            home = distance(int(a), int(b)) if gap < CLEARANCE_RANGE_M else _FAR_M
            if home < CONTACT_SLACK_M:
                continue  # touching in the home pose: neighbours (Timor's rule)
            if segments[b] - segments[a] == 1 and home < CLEARANCE_RANGE_M:
                # One joint between them: when the part before it is round about that joint (an
                # actuator housing about its own axis), their distance never changes; sampled here.
                joint = next(j for j in joint_indices if links[a] < j <= links[b])
                samples = [home]
                for angle in _PROBE_ANGLES_RAD:
                    p.resetJointState(body_id, joint, angle)
                    samples.append(distance(int(a), int(b)))
                p.resetJointState(body_id, joint, 0.0)
                if max(samples) - min(samples) < 1e-7:
                    constant = min(constant, home)
                    continue
            pairs.append((int(a), int(b)))
    state = p.getLinkState(body_id, tool_link)
    inertial_pos, inertial_orn = state[2], state[3]  # the link's centre-of-mass frame in its link frame
    rotation = np.array(p.getMatrixFromQuaternion(inertial_orn), dtype=float).reshape(3, 3)
    tool_local = rotation.T @ -np.asarray(inertial_pos, dtype=float)
    return BodyModel(tuple(slot_names), links, shaped, np.array(pairs, dtype=int).reshape(-1, 2),
                     tuple(int(i) for i in shaped if segments[i] > 0),
                     (float(tool_local[0]), float(tool_local[1]), float(tool_local[2])), constant)


def home_verdict(arrangement: Arrangement, task: Task) -> bool | None:
    """Whether the home pose (every joint at zero) passes `check_pose`, judged in numpy from the catalog's
    masses and centres of mass and the URDF's shapes, with no body loaded; None where PyBullet must decide: a
    task with obstacles, or a torque ratio or the floor clearance within its band of the limit
    (HOME_TORQUE_BAND, HOME_FLOOR_BAND_M). In the home pose no self-collision refuses (`build_body_model`
    checks only the pairs apart there), so the torque and the floor decide, in check_pose's order.

    Torque: joint j holds z_j . sum_i (c_i - o_j) x (0, 0, m_i g) over the masses after it (the payload a point
    mass at the tool), PyBullet's inverse dynamics at rest plus the payload's J^T (0, 0, m g). Floor: the
    lowest point of every shape not fixed to the world (a box's lowest corner, a cylinder's lowest rim).
    """
    if task.obstacles:
        return None
    world = frames(arrangement)  # each module's input frame (its URDF link), then the tool frame
    modules, slots = arrangement.modules, arrangement.slots
    parts = list(zip(modules, slots, strict=True))
    # the point masses: each module's at its centre of mass, then the payload's at the tool
    points = np.array([(world[i] @ [*m.com_for(s.values), 1.0])[:3] for i, (m, s) in enumerate(parts)]
                      + [world[-1][:3, 3]])
    masses = np.array([m.mass_for(s.values) for m, s in parts] + [task.payload_kg])
    undecided = False
    actuators = [a for a, m in enumerate(modules) if m.is_actuator]
    for a in actuators:
        joint = world[a + 1]  # the actuator's output frame: its joint at zero angle
        arm = points[a + 1:] - joint[:3, 3]
        z = joint[:3, 2]
        torque = GRAVITY_M_S2 * float(masses[a + 1:] @ (z[0] * arm[:, 1] - z[1] * arm[:, 0]))
        ratio = abs(torque) * task.safety_factor / rating_nm(modules[a])
        if ratio > 1.0 + HOME_TORQUE_BAND:
            return False
        undecided = undecided or ratio >= 1.0 - HOME_TORQUE_BAND
    if undecided:
        return None
    if not task.floor or not actuators:
        return True
    lowest = math.inf
    for i in range(actuators[0] + 1, len(modules)):  # the modules after the first joint
        for kind, size, xyz, rpy in module_shapes(modules[i], slots[i].values):
            frame = world[i] @ pose(xyz, rpy)
            r = frame[:3, :3]
            if kind == "box":
                depth = float(np.abs(r[2]) @ np.asarray(size)) / 2
            else:
                radius, length = size
                tilt = abs(float(r[2, 2]))
                depth = tilt * length / 2 + radius * math.sqrt(max(0.0, 1.0 - tilt * tilt))
            lowest = min(lowest, float(frame[2, 3]) - depth)
    if lowest < -CONTACT_SLACK_M - HOME_FLOOR_BAND_M:
        return False
    return True if lowest > -CONTACT_SLACK_M + HOME_FLOOR_BAND_M else None


def _box_gap(a: Any, b: Any) -> float:
    """The distance (m) between two axis-aligned boxes ((low xyz), (high xyz)): 0 when they overlap."""
    gaps = [max(0.0, b[0][k] - a[1][k], a[0][k] - b[1][k]) for k in range(3)]
    return math.sqrt(gaps[0] ** 2 + gaps[1] ** 2 + gaps[2] ** 2)


ObstacleBody = tuple[int, Any, Any]
"""(PyBullet body id, AABB low xyz, AABB high xyz) of one of the task's obstacles, in task order."""


def check_pose(p: Any, body_id: int, model: BodyModel, q: np.ndarray, joint_names: Sequence[str],
               ratings_nm: np.ndarray, task: Task, tool_link: int, floor_id: int | None, *,
               complete: bool = True, obstacles: Sequence[ObstacleBody] = ()) -> Feasibility:
    """The feasibility of joint angles `q` (rad, one per revolute joint) of a body already set to them.

    `ratings_nm`: the continuous rating per joint (`joint_ratings_nm`); `floor_id`: the plane body
    (None: no floor test); `obstacles`: the task's obstacle bodies (task order). The body must be in
    pose `q` (the caller's resetJointState).
    Checks run cheap to expensive (torque, floor, obstacles, self-collision); `complete=False` stops at the first
    failure, leaving the later checks out of `clearance_m` (the reach checker's quick test of a
    candidate pose; the pose it reports is judged completely).
    """
    n = len(q)
    zeros = [0.0] * n
    angles = [float(v) for v in q]
    torque = np.asarray(p.calculateInverseDynamics(body_id, angles, zeros, zeros), dtype=float) if n else np.zeros(0)
    if task.payload_kg > 0.0 and n:
        linear = np.asarray(p.calculateJacobian(body_id, tool_link, list(model.tool_local), angles, zeros,
                                                zeros)[0], dtype=float)
        torque = torque + linear[2] * (task.payload_kg * GRAVITY_M_S2)  # J^T (0, 0, m g)
    ratio = np.abs(torque) * task.safety_factor / ratings_nm
    reason = None
    worst = int(np.argmax(ratio)) if n else -1
    if n and ratio[worst] > 1.0:
        factor = f" x {task.safety_factor:g}" if task.safety_factor != 1.0 else ""
        reason = (f"torque: {joint_names[worst]} must hold {abs(torque[worst]):.3g} N m{factor}, "
                  f"{ratio[worst]:.2f} times its {ratings_nm[worst]:.3g} N m continuous rating")
    clearance = model.constant_clearance_m
    if reason is None or complete:
        clearance, reason = _clearance(p, body_id, model, task.floor, floor_id, clearance, reason, complete,
                                       obstacles)
    return Feasibility(
        feasible=reason is None,
        reason=reason,
        torque_nm={name: float(t) for name, t in zip(joint_names, torque, strict=True)},
        torque_ratio={name: float(r) for name, r in zip(joint_names, ratio, strict=True)},
        clearance_m=float(clearance),
    )


def _clearance(p: Any, body_id: int, model: BodyModel, floor: bool, floor_id: int | None, clearance: float,
               reason: str | None, complete: bool, obstacles: Sequence[ObstacleBody] = ()) -> tuple[float, str | None]:
    """(smallest clearance m, first failure) after the floor, obstacle and self-collision checks (see check_pose)."""
    if not len(model.shaped):
        return clearance, reason
    closest = p.getClosestPoints  # looked up once: the client's attribute access costs a few us a call
    boxes = [p.getAABB(body_id, int(model.links[i])) for i in model.shaped]
    low = np.full((len(model.links), 3), np.inf)
    high = np.full((len(model.links), 3), -np.inf)
    low[model.shaped] = [b[0] for b in boxes]
    high[model.shaped] = [b[1] for b in boxes]
    if floor and floor_id is not None:
        below = (math.inf, -1)
        for i in model.above:  # box bottoms are lower bounds: query only the modules that come near the floor
            if low[i, 2] < CLEARANCE_RANGE_M:
                points = closest(body_id, floor_id, CLEARANCE_RANGE_M, linkIndexA=int(model.links[i]))
                if points:
                    below = min(below, (min(float(pt[8]) for pt in points), int(i)))
        clearance = min(clearance, below[0])
        if below[0] < -CONTACT_SLACK_M and reason is None:
            reason = f"floor: {model.link_names[below[1]]} reaches {-below[0] * 1000:.1f} mm below z = 0"
            if not complete:
                return clearance, reason
    for k, (obstacle_id, o_low, o_high) in enumerate(obstacles):
        worst = (0.0, -1)
        for i in model.shaped:  # box gaps are lower bounds: query only the modules whose boxes come near
            gap = np.maximum(0.0, np.maximum(np.asarray(o_low) - high[i], low[i] - np.asarray(o_high)))
            if float(gap @ gap) >= CLEARANCE_RANGE_M ** 2:
                continue
            points = closest(body_id, obstacle_id, CLEARANCE_RANGE_M, linkIndexA=int(model.links[i]))
            if not points:
                continue
            distance = min(float(pt[8]) for pt in points)
            clearance = min(clearance, distance)
            if distance < -CONTACT_SLACK_M and distance < worst[0]:
                worst = (distance, int(i))
        if worst[1] >= 0 and reason is None:
            reason = (f"obstacle: {model.link_names[worst[1]]} overlaps obstacles[{k}] by "
                      f"{-worst[0] * 1000:.1f} mm")
            if not complete:
                return clearance, reason
    if len(model.pairs):
        a, b = model.pairs[:, 0], model.pairs[:, 1]
        gap = np.maximum(0.0, np.maximum(low[b] - high[a], low[a] - high[b]))
        near = np.flatnonzero(np.einsum("ij,ij->i", gap, gap) < CLEARANCE_RANGE_M ** 2)
        overlap = (0.0, -1, -1)
        for k in near:
            i, j = int(a[k]), int(b[k])
            points = closest(body_id, body_id, CLEARANCE_RANGE_M, linkIndexA=int(model.links[i]),
                             linkIndexB=int(model.links[j]))
            if not points:
                continue
            distance = min(float(pt[8]) for pt in points)
            clearance = min(clearance, distance)
            if distance < -CONTACT_SLACK_M and distance < overlap[0]:
                overlap = (distance, i, j)
                if not complete:
                    break
        if overlap[1] >= 0 and reason is None:
            reason = (f"{SELF_COLLISION}: {model.link_names[overlap[1]]} and {model.link_names[overlap[2]]} "
                      f"overlap by {-overlap[0] * 1000:.1f} mm")
    return clearance, reason
