"""Sound geometric bounds on reach: each proves, without IK, that an arm cannot reach a goal.

"Sound" means never True for a goal the arm can reach, for any joint angles:

- `beyond_reach`: the goal is further from the base than the arm's length (plus the tolerance).
- `reach_excluded`: the first joint's axis is fixed in the world, so the next joint origin (or the
  tool) moves on a circle about it, and everything after that point is a chain of rigid segments of
  fixed length between joint origins, whose end lies in the annulus [max(0, 2 l_max - sum l), sum l]
  around that point (triangle inequality). With one joint this test is exact.
- `excluded_by_chain` / `annulus_excluded`: the same test on given points, which the exact search
  also applies to prefixes (every still-free slot allowed the longest module offset).
- `wrist_excluded`: for a goal with a tool axis (or an orientation, whose z axis it bounds), the last
  joint's origin is rigid in the tool frame (at v there), so in any pose that meets the goal it lies
  within t + |v_z| 2 sin(theta / 2) + |v_perp| of the point g + v_z a (g the goal, a its axis, theta
  the angular tolerance, t the position tolerance); the chain up to that joint must reach that ball,
  by the same annulus test. This prunes arms that can put the tool on the goal but cannot point it.
- `cone_excluded`: directions alone. The first joint's axis w_1 is fixed in the world; each later
  joint's axis makes a fixed angle with the one before (rotating about an axis keeps angles to it), and
  the tool axis a fixed angle with the last joint's. So the angle from w_1 of each axis in turn lies in
  an interval that grows by that fixed angle each way (the triangle inequality on the sphere, clipped to
  [0, pi]); the required axis must come within its tolerance of the tool axis's interval. Exact for one
  joint; it prunes, e.g., arms whose joints are all parallel and whose tool cannot point down.

Goals here are already-validated (3,) arrays in m (`armforge.goal.Goal.array`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from armforge.arrangement import Arrangement
from armforge.catalog import LINK_OFFSET_M, Catalog
from armforge.goal import Goal
from armforge.kinematics import end_effector_position, frames, max_reach_m, output_origin
from armforge.reach.checker import DEFAULT_TOLERANCE_M, ReachResult
from armforge.task import Task

EPS_M = 1e-9
"""Slack on every bound comparison so that rounding can only keep an arrangement, never drop one."""
ANGLE_EPS_RAD = 1e-7
"""The same slack on angles (acos near 0 or pi loses precision: 1e-7 rad covers it)."""


def beyond_reach(arrangement: Arrangement, goal: np.ndarray, tolerance_m: float = DEFAULT_TOLERANCE_M
                 ) -> ReachResult | None:
    """A not-reached result, without IK, when the goal (3,) m is provably beyond the arm's length; else None.

    The reported pose is the zero pose and its real distance to the goal, so the answer stays honest.
    """
    if float(np.linalg.norm(goal)) <= max_reach_m(arrangement) + tolerance_m:
        return None
    tip = end_effector_position(arrangement)
    return ReachResult(False, float(np.linalg.norm(tip - goal)), {}, (float(tip[0]), float(tip[1]), float(tip[2])),
                       0, 0, tolerance_m)


def annulus_excluded(goal_rz: tuple[float, float], anchor_rz: tuple[float, float], outer_m: float,
                     inner_m: float, tolerance_m: float) -> bool:
    """True when no point of the anchor's circle lies within [inner - tol, outer + tol] m of the goal.

    Coordinates are (distance from the first joint's axis, height along it), in m. The anchor (the
    joint origin after the first, or the tool) sweeps a circle about that axis; the chain's end lies
    within [inner, outer] of the anchor. Distances from the goal to the circle fill [d_min, d_max].
    """
    dz = goal_rz[1] - anchor_rz[1]
    d_min = math.hypot(goal_rz[0] - anchor_rz[0], dz)
    d_max = math.hypot(goal_rz[0] + anchor_rz[0], dz)
    return d_min >= outer_m + tolerance_m + EPS_M or d_max <= inner_m - tolerance_m - EPS_M


def axial(first_joint: np.ndarray, point: np.ndarray) -> tuple[float, float]:
    """(radius from, height along) the first joint's axis of a world point, in m."""
    local = first_joint[:3, :3].T @ (point - first_joint[:3, 3])
    return math.hypot(local[0], local[1]), float(local[2])


def excluded_by_chain(points: Sequence[np.ndarray], first_joint: np.ndarray, goal: np.ndarray,
                      tolerance_m: float, free_reach_m: float = 0.0) -> bool:
    """True when no joint angles bring the chain's end within `tolerance_m` of `goal` (a proof).

    points: world positions (3,) in m at zero joint angles of every joint origin after the first,
    then of the chain's end. first_joint: the first joint's 4x4 world frame (its z is the axis).
    free_reach_m: extra length the end may still move by (unplaced modules of a prefix).
    """
    lengths = [float(np.linalg.norm(b - a)) for a, b in zip(points[:-1], points[1:], strict=True)]
    total = sum(lengths)
    inner = max(0.0, 2.0 * max(lengths) - total - free_reach_m) if lengths else 0.0
    return annulus_excluded(axial(first_joint, goal), axial(first_joint, points[0]), total + free_reach_m,
                            inner, tolerance_m)


def reach_excluded(arrangement: Arrangement, goal: np.ndarray,
                   tolerance_m: float = DEFAULT_TOLERANCE_M, free_reach_m: float = 0.0) -> bool:
    """True when `arrangement` provably cannot reach `goal` (3,) m within `tolerance_m`, for any joint angles.

    Sound (never True for a reachable goal) and exact for one-joint arms; see the module docstring.
    `free_reach_m` > 0 makes it a bound on a prefix: True when no completion whose further modules add at
    most that much length can reach (`slot_reach_m` per free slot).
    """
    target = np.asarray(goal, dtype=float)
    world = frames(arrangement)
    joints = [world[i + 1] for i, m in enumerate(arrangement.modules) if m.is_actuator]
    tool = world[-1][:3, 3]
    if not joints:
        return free_reach_m <= 0.0 and float(np.linalg.norm(tool - target)) >= tolerance_m + EPS_M
    points = [j[:3, 3] for j in joints[1:]] + [tool]
    return excluded_by_chain(points, joints[0], target, tolerance_m, free_reach_m)


def slot_reach_m(catalog: Catalog) -> float:
    """The most length one module of `catalog` can add to an arm: its output's distance from its input
    (a continuous link at its longest extension, plus its two offsets), in m."""
    longest = 0.0
    for module in catalog.modules:
        if module.variables and module.extension_range_m is not None:
            longest = max(longest, module.extension_range_m[1] + 2.0 * LINK_OFFSET_M)
        else:
            longest = max(longest, float(np.linalg.norm(output_origin(module)[0])))
    return longest


def prefix_screen(task: Task, catalog: Catalog, max_modules: int) -> Callable[[Arrangement], bool]:
    """A test of `catalog`'s arrangements, complete or not, for `task`: True when the bound above proves that
    no arm starting with it (at most `max_modules` modules) reaches one of the task's goal positions."""
    goals = [g.array for g in task.goals]
    per_slot = slot_reach_m(catalog)

    def excluded(arrangement: Arrangement) -> bool:
        free = 0.0 if arrangement.is_complete else max(0, max_modules - len(arrangement.slots)) * per_slot
        return any(reach_excluded(arrangement, g, task.tolerance_m, free) for g in goals)

    return excluded


def axis_tolerance_rad(goal: Goal) -> float | None:
    """The largest angle (rad) the tool axis may make with `goal.required_axis` in a pose that meets the
    goal (an orientation's tolerance bounds the angle of its z axis too), or None for a position goal."""
    if goal.tool_axis is not None and goal.axis_tolerance_deg is not None:
        return math.radians(goal.axis_tolerance_deg)
    if goal.orientation is not None and goal.orientation_tolerance_deg is not None:
        return math.radians(goal.orientation_tolerance_deg)
    return None


def wrist_excluded(world: Sequence[np.ndarray], joint_slots: Sequence[int], goal: Goal, tolerance_m: float) -> bool:
    """True when no joint angles meet both the position and the tool-axis requirement of `goal` (a proof).

    world: `kinematics.frames` of a complete arrangement at zero joint angles (module input frames,
    then the tool frame); joint_slots: the slot of every actuator, in order. False for a goal without
    an axis requirement or an arm without a joint. See the module docstring.
    """
    axis, theta = goal.required_axis, axis_tolerance_rad(goal)
    if axis is None or theta is None or not joint_slots:
        return False
    tool = world[-1]
    joints = [world[i + 1] for i in joint_slots]
    last = joints[-1][:3, 3]
    v = tool[:3, :3].T @ (last - tool[:3, 3])  # the last joint's origin in the tool frame (rigid there)
    v_z = float(v[2])
    radius = tolerance_m + abs(v_z) * 2.0 * math.sin(min(theta, math.pi) / 2.0) + math.hypot(v[0], v[1])
    centre = goal.array + v_z * axis
    points = [j[:3, 3] for j in joints[1:]] or [joints[0][:3, 3]]
    return excluded_by_chain(points, joints[0], centre, radius)


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    """The angle (rad) between two unit vectors."""
    return math.acos(max(-1.0, min(1.0, float(np.dot(a, b)))))


def cone_excluded(world: Sequence[np.ndarray], joint_slots: Sequence[int], goal: Goal) -> bool:
    """True when no joint angles turn the tool axis within the goal's angular tolerance of its required
    axis (a proof; positions play no part). Arguments as `wrist_excluded`; see the module docstring."""
    axis, theta = goal.required_axis, axis_tolerance_rad(goal)
    if axis is None or theta is None or not joint_slots:
        return False
    axes = [world[i + 1][:3, 2] for i in joint_slots] + [world[-1][:3, 2]]
    low = high = 0.0  # the angle from the first axis of the axis in turn
    for before, after in zip(axes[:-1], axes[1:], strict=True):
        step = _angle(before, after)
        low, high = (0.0 if low <= step <= high else min(abs(low - step), abs(high - step))), min(math.pi, high + step)
    wanted = _angle(axes[0], axis)
    return wanted < low - theta - ANGLE_EPS_RAD or wanted > high + theta + ANGLE_EPS_RAD
