"""The orientation stage of the reach check: from a pose that reaches the position, turn the tool.

Position first (the reach check's PyBullet IK rounds), then the orientation requirement: bounded
Levenberg-Marquardt (weighted, damped least squares) on the analytic Jacobian of the numpy chain
(armforge/reach/chain.py), over the joint angles, on one residual in which position and orientation
are each measured in units of their tolerance:

    r = [(tool - goal) / tolerance_m ; (z - a) / tolerance_rad]                      (a tool axis a)
    r = [(tool - goal) / tolerance_m ; (x - x_g) / tolerance_rad ; (z - z_g) / tolerance_rad]  (orientation)

(z, x: the tool frame's z and x axes; a vector's derivative under a joint is that joint's axis
crossed with it). Weighting each requirement by its own tolerance makes the compromise the one most
likely to meet both where a short arm cannot meet both exactly; PyBullet's own orientation IK is not
used, because on arms with fewer than six joints its 6 x n least-squares step pushes the position
out of tolerance (shared/REFERENCE.md). The answer is only a candidate: the reach check measures the
pose it gives with PyBullet's forward kinematics and checks both errors itself.
"""

from __future__ import annotations

import math

import numpy as np

from armforge.goal import (
    DEFAULT_ANGLE_TOLERANCE_DEG,
    Goal,
    axis_angle_deg,
    rotation_angle_deg,
    rotation_from_quaternion,
)
from armforge.reach.chain import Chain, levenberg_marquardt, spd_solve

MAX_EVALUATIONS = 60
"""Residual and Jacobian evaluations per orientation solve (each one numpy chain pass)."""
STOP = 0.3
"""The solve stops once |r| (tolerance units) is below this: both errors well inside their tolerance."""


def pose_errors(goal: Goal, position: np.ndarray, rotation: np.ndarray) -> tuple[float, float | None, float | None]:
    """(position error m, tool-axis error deg or None, orientation error deg or None) of a tool frame.

    The axis error is reported for a goal with a tool axis or an orientation (the orientation's z axis),
    the orientation error only for an orientation.
    """
    error = float(np.linalg.norm(np.asarray(position, dtype=float) - goal.array))
    axis = goal.required_axis
    axis_error = None if axis is None else axis_angle_deg(rotation[:, 2], axis)
    orientation_error = None if goal.orientation is None else \
        rotation_angle_deg(rotation_from_quaternion(goal.orientation), rotation)
    return error, axis_error, orientation_error


def angle_error_deg(goal: Goal, rotation: np.ndarray) -> tuple[float, float]:
    """(the goal's governing angular error deg, its tolerance deg) for a tool rotation (3, 3): the
    orientation's if the goal has one, else the tool axis's; (0, inf) for a position-only goal."""
    if goal.orientation is not None and goal.orientation_tolerance_deg is not None:
        return rotation_angle_deg(rotation_from_quaternion(goal.orientation), rotation), goal.orientation_tolerance_deg
    if goal.tool_axis is not None and goal.axis_tolerance_deg is not None:
        return axis_angle_deg(rotation[:, 2], goal.tool_axis), goal.axis_tolerance_deg
    return 0.0, math.inf


def solve_orientation(chain: Chain, q0: np.ndarray, goal: Goal, tolerance_m: float,
                      max_evaluations: int = MAX_EVALUATIONS) -> np.ndarray:
    """Joint angles (rad, not wrapped) near `q0` that meet `goal`'s position and orientation requirement
    as well as the weighted least squares finds (see the module docstring). `chain`: joint angles only
    (links fixed)."""
    target = goal.array
    n = chain.n_joints
    if n == 0 or goal.position_only:
        return np.asarray(q0, dtype=float).copy()
    columns: tuple[int, ...]
    if goal.orientation is not None:
        wanted = rotation_from_quaternion(goal.orientation)
        columns, targets = (0, 2), [wanted[:, 0].tolist(), wanted[:, 2].tolist()]
        tol = math.radians(goal.orientation_tolerance_deg or DEFAULT_ANGLE_TOLERANCE_DEG)
    else:
        columns, targets = (2,), [list(goal.tool_axis or (0.0, 0.0, 1.0))]
        tol = math.radians(goal.axis_tolerance_deg or DEFAULT_ANGLE_TOLERANCE_DEG)
    gx, gy, gz = (float(v) for v in target)

    # r and its Jacobian as generated code (`Chain.goal_residual`, `Chain.jacobian_rows`): the position rows
    # divided by tolerance_m, the axis rows by tol.
    rows = chain.goal_residual([gx, gy, gz], columns, targets, 0.0, (tolerance_m, tol))
    jacobian_rows = chain.jacobian_rows(columns, 0, 0, 0.0, (tolerance_m, tol))

    def residual(q: np.ndarray) -> np.ndarray:
        return np.array(rows(q.tolist()))

    def jacobian(q: np.ndarray) -> np.ndarray:
        return np.array(jacobian_rows(q.tolist()))

    low, high = np.full(n, -2 * math.pi), np.full(n, 2 * math.pi)
    x0 = np.clip(np.asarray(q0, dtype=float), low, high)
    return levenberg_marquardt(residual, x0, low, high, max_evaluations, STOP, jacobian=jacobian, solve=spd_solve)
