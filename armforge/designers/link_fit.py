"""Continuous link fitting: the lightest (extension, twist) of every link that brings a topology to a goal.

Given a topology (a complete arrangement whose links may be presets), every link becomes the catalog's
continuous link and (joint angles rad, extensions m, twists rad) are fitted together by bounded least
squares (projected Levenberg-Marquardt, analytic Jacobian) on the tool position computed with the same
transforms as `armforge.kinematics` (a link is Trans(e, 0, 0.02) Rx(t) Trans(0, 0, 0.02); an actuator
is Trans(0, 0, offset) Rz(q)). A small penalty on each extension prefers short (light) links among the
poses that reach. The fit is only a proposal: callers verify it with the real reach check (PyBullet IK
from its own starts), so a fit never makes a design report a reach it does not have.

For a task (`fit_task`) the links are shared and every goal has its own joint angles; a goal's tool axis
or orientation enters the residual beside its position. With the floor on and a floor margin set, a reaching
fit whose poses bring a moving frame origin below the margin is fitted once more from there with those
depths in the residual (`_lift`); the lifted fit is kept when it still meets every goal and lies less deep.
The fit's poses are returned (`FitResult.joint_angles`) so the reach check can start from them.

The fit spends no PyBullet IK calls; its cost is numpy forward kinematics (`FitResult.evaluations`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from armforge.arrangement import Arrangement, Slot
from armforge.errors import ConfigError
from armforge.goal import DEFAULT_ANGLE_TOLERANCE_DEG, Goal, rotation_from_quaternion
from armforge.reach.chain import Chain, levenberg_marquardt, spd_solve
from armforge.reach.orientation import angle_error_deg
from armforge.task import Task

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class FitConfig:
    """Starts and effort of one fit."""

    starts: int = 3
    """Least-squares starts (the first from the topology's own link values and zero joint angles)."""
    max_evaluations: int = 150
    """Residual evaluations per start (each one numpy forward kinematics)."""
    extension_penalty: float = 0.03
    """Residual weight on each extension (m per m): small, so reach always dominates."""
    accept_fraction: float = 0.5
    """A fit is proposed only when its numpy tool error is below this fraction of the tolerance."""
    floor_margin_m: float = 0.0
    """For a task with the floor (`fit_task`): a reaching fit whose poses put a moving frame origin lower than
    this (m) is fitted again from there with those depths in the residual (0: never)."""

    def __post_init__(self) -> None:
        if self.starts < 1 or self.max_evaluations < 4:
            raise ConfigError("fit starts must be at least 1 and max_evaluations at least 4")
        if self.extension_penalty < 0 or not 0 < self.accept_fraction <= 1 or not self.floor_margin_m >= 0:
            raise ConfigError("extension_penalty and floor_margin_m must be >= 0 and accept_fraction in (0, 1]")


@dataclass(frozen=True)
class FitResult:
    """A fitted design (links continuous) and its numpy tool error, or no design."""

    arrangement: Arrangement | None
    error_m: float
    evaluations: int
    """Forward-kinematics evaluations spent (no PyBullet IK)."""
    starts: int = 0
    """Least-squares starts run: each is one numerical IK solve, counted by callers as an IK call."""
    joint_angles: tuple[np.ndarray, ...] = ()
    """A reaching fit's joint angles (rad, the chain's joint order), one array per goal: the pose the fit found,
    which the reach check may try first (`ReachChecker.check`'s `seeds`); empty without a fit."""


def fit_links(topology: Arrangement, goal: np.ndarray, *, tolerance_m: float, rng: np.random.Generator,
              config: FitConfig | None = None, free_links: bool = True) -> FitResult:
    """The lightest-found continuous-link version of `topology` whose numpy tool error is within tolerance.

    With `free_links=False` only the joint angles are solved for (the arm is returned unchanged when
    it reaches): a numerical IK screen, cheaper than the reach check's restarts on a miss.

    Returns FitResult(None, best error, evaluations) when no start gets within
    `accept_fraction * tolerance_m` of `goal` (m), or when the catalog has no continuous link or the
    topology no link.
    """
    config = config or FitConfig()
    catalog = topology.catalog
    link_index = catalog.continuous_link if free_links else None
    chain = Chain(topology)
    if free_links and (link_index is None or chain.n_links == 0):
        return FitResult(None, math.inf, 0)
    if link_index is None:  # joint angles only: a numerical IK screen of a discrete arm
        chain.fix_links()
        (e_low, e_high), (t_low, t_high) = (0.0, 0.0), (0.0, 0.0)
    else:
        (e_low, e_high), (t_low, t_high) = catalog.modules[link_index].variable_bounds
    nj, nl = chain.n_joints, chain.n_links
    if nj == 0:
        return FitResult(None, math.inf, 0)
    low = np.array([-math.pi] * nj + [e_low, t_low] * nl)
    high = np.array([math.pi] * nj + [e_high, t_high] * nl)
    target = np.asarray(goal, dtype=float)
    penalty = config.extension_penalty
    evaluations = 0

    tx, ty, tz = (float(v) for v in target)
    compiled = chain.compiled()
    pose, pose_jacobian = compiled.pose, compiled.pose_jacobian

    def residual(x: np.ndarray) -> np.ndarray:
        nonlocal evaluations
        evaluations += 1
        values = x.tolist()
        pos = pose(values)[0]
        return np.array([pos[0] - tx, pos[1] - ty, pos[2] - tz, *[penalty * e for e in values[nj::2]]])

    width = nj + 2 * nl
    penalty_rows = [[penalty if c == nj + 2 * k else 0.0 for c in range(width)] for k in range(nl)]

    def jacobian(x: np.ndarray) -> np.ndarray:
        nonlocal evaluations
        evaluations += 1
        return np.array(pose_jacobian(x.tolist())[2] + penalty_rows)

    best: tuple[float, float, np.ndarray] | None = None  # (total extension m, error m, x)
    best_error = math.inf
    starts = 0
    for start in range(config.starts):
        starts += 1
        if start == 0:
            x0 = np.concatenate([np.zeros(nj), np.array(chain.start_links).ravel()])
        else:
            x0 = np.concatenate([rng.uniform(-math.pi, math.pi, nj),
                                 np.column_stack([rng.uniform(e_low, e_high, nl),
                                                  rng.uniform(t_low, t_high, nl)]).ravel()])
        x0 = np.clip(x0, low, high)
        x = levenberg_marquardt(residual, x0, low, high, config.max_evaluations, tolerance_m * 1e-3,
                                 jacobian=jacobian, solve=spd_solve)
        error = float(np.linalg.norm(chain.tip(x) - target))
        best_error = min(best_error, error)
        if error < config.accept_fraction * tolerance_m:
            total = float(np.sum(x[nj::2][:nl]))
            if best is None or total < best[0]:
                best = (total, error, x)
            break  # a reaching fit: the penalty already made it short; more starts rarely pay
    if best is None:
        return FitResult(None, best_error, evaluations, starts)
    return _fitted(topology, link_index, best[2][nj:], best[1], evaluations, starts, (best[2][:nj].copy(),))


def fit_task(topology: Arrangement, task: Task, *, rng: np.random.Generator, config: FitConfig | None = None,
             free_links: bool = True) -> FitResult:
    """`fit_links` for a whole task: shared links, one set of joint angles per goal, orientation included.

    The variables are every goal's joint angles, then (extension, twist) per link; the residual stacks,
    per goal, the tool's position error and, for a goal with a tool axis or an orientation, the error of
    the tool frame's z axis (and x axis, for an orientation) scaled by tolerance_m / angular tolerance
    (so one tolerance of angle weighs as one tolerance of position), then the small extension penalty.
    A fit is proposed when every goal's position is within `accept_fraction` of the tolerance and its
    angle within `accept_fraction` of its angular tolerance. A one-goal, position-only task is exactly
    `fit_links`. `FitResult.error_m` is the largest position error over the goals.
    """
    if len(task.goals) == 1 and task.goals[0].position_only:
        return fit_links(topology, task.goals[0].array, tolerance_m=task.tolerance_m, rng=rng, config=config,
                         free_links=free_links)
    config = config or FitConfig()
    catalog = topology.catalog
    link_index = catalog.continuous_link if free_links else None
    chain = Chain(topology)
    if free_links and (link_index is None or chain.n_links == 0):
        return FitResult(None, math.inf, 0)
    if link_index is None:
        chain.fix_links()
        (e_low, e_high), (t_low, t_high) = (0.0, 0.0), (0.0, 0.0)
    else:
        (e_low, e_high), (t_low, t_high) = catalog.modules[link_index].variable_bounds
    nj, nl, ng = chain.n_joints, chain.n_links, len(task.goals)
    if nj == 0:
        return FitResult(None, math.inf, 0)
    tol_m = task.tolerance_m
    specs = [_goal_spec(g, tol_m) for g in task.goals]
    width = ng * nj + 2 * nl
    low = np.array([-math.pi] * (ng * nj) + [e_low, t_low] * nl)
    high = np.array([math.pi] * (ng * nj) + [e_high, t_high] * nl)
    penalty = config.extension_penalty
    evaluations = 0

    def goal_x(x: np.ndarray, k: int) -> list[float]:
        return x[k * nj:(k + 1) * nj].tolist() + x[ng * nj:].tolist()

    # Per goal: the slice of x holding its joint angles and its residual rows as generated code: the
    # position error, then each constrained tool-frame axis's error times the goal's scale.
    slices = [(k * nj, (k + 1) * nj) for k in range(ng)]
    goal_rows = [chain.goal_residual(*spec) for spec in specs]

    def residual(x: np.ndarray) -> np.ndarray:
        nonlocal evaluations
        evaluations += 1
        values = x.tolist()
        links = values[ng * nj:]
        out: list[float] = []
        for (start, stop), rows in zip(slices, goal_rows, strict=True):
            out += rows(values[start:stop] + links)
        out += [penalty * e for e in links[::2]]
        return np.array(out)

    penalty_rows = [[penalty if c == ng * nj + 2 * k else 0.0 for c in range(width)] for k in range(nl)]

    # Each goal's Jacobian rows: zeros but for its own joint angles' columns and the shared links' (the axis
    # rows scaled as in the residual); then the penalty rows.
    row_makers = [chain.jacobian_rows(spec[1], start, ng * nj - stop, spec[3])
                  for (start, stop), spec in zip(slices, specs, strict=True)]

    def jacobian(x: np.ndarray) -> np.ndarray:
        nonlocal evaluations
        evaluations += 1
        values = x.tolist()
        links = values[ng * nj:]
        rows: list[list[float]] = []
        for (start, stop), make_rows in zip(slices, row_makers, strict=True):
            rows += make_rows(values[start:stop] + links)
        return np.array(rows + penalty_rows)

    def errors(x: np.ndarray) -> tuple[float, bool]:
        """(largest position error m, every goal within accept_fraction of its tolerances)."""
        worst, ok = 0.0, True
        for k, goal in enumerate(task.goals):
            pos, rot = chain.frame(np.array(goal_x(x, k)))
            error = float(np.linalg.norm(pos - goal.array))
            angle, tolerance_deg = angle_error_deg(goal, rot)
            worst = max(worst, error)
            ok = ok and error < config.accept_fraction * tol_m and angle < config.accept_fraction * tolerance_deg
        return worst, ok

    best: tuple[float, float, np.ndarray] | None = None
    best_error = math.inf
    starts = 0
    for start in range(config.starts):
        starts += 1
        if start == 0:
            x0 = np.concatenate([np.zeros(ng * nj), np.array(chain.start_links).ravel()])
        else:
            x0 = np.concatenate([rng.uniform(-math.pi, math.pi, ng * nj),
                                 np.column_stack([rng.uniform(e_low, e_high, nl),
                                                  rng.uniform(t_low, t_high, nl)]).ravel()])
        x0 = np.clip(x0, low, high)
        x = levenberg_marquardt(residual, x0, low, high, config.max_evaluations, tol_m * 1e-3, jacobian=jacobian,
                                solve=spd_solve)
        error, ok = errors(x)
        best_error = min(best_error, error)
        if ok:
            lifted = _lift(chain, x, residual, jacobian, errors, low, high, ng, config, tol_m) \
                if task.floor and config.floor_margin_m > 0 else None
            if lifted is not None:
                x, error = lifted
            best = (float(np.sum(x[ng * nj::2][:nl])), error, x)
            break
    if best is None:
        return FitResult(None, best_error, evaluations, starts)
    angles = tuple(best[2][k * nj:(k + 1) * nj].copy() for k in range(ng))
    return _fitted(topology, link_index, best[2][ng * nj:], best[1], evaluations, starts, angles)


def _lift(chain: Chain, x: np.ndarray, residual: Any, jacobian: Any, errors: Any, low: np.ndarray,
          high: np.ndarray, ng: int, config: FitConfig, tol_m: float) -> tuple[np.ndarray, float] | None:
    """A reaching task fit `x` with its moving frames above `config.floor_margin_m`, where a second least-squares
    run from `x`, each frame origin's depth below the margin (m, `Chain.heights`) added to the residual, finds
    poses that still meet every goal and lie less deep: (the lifted x, its largest position error m); None when
    `x` lies above the margin already or nothing better was found."""
    nj = chain.n_joints
    margin = config.floor_margin_m
    width = len(x)
    columns = [list(range(k * nj, (k + 1) * nj)) + list(range(ng * nj, width)) for k in range(ng)]
    last: list[Any] = [None, None]  # the latest (x bytes, depths): the LM asks the Jacobian where it just evaluated

    def depths(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(max(0, margin - z) of every moving frame of every goal's pose, their gradients over v)."""
        key = v.tobytes()
        if last[0] == key:
            return last[1]  # type: ignore[no-any-return]
        values: list[float] = []
        grads: list[list[float]] = []
        for cols in columns:
            heights, rows = chain.heights(v[cols])
            for z, row in zip(heights, rows, strict=True):
                full = [0.0] * width
                if z < margin:
                    for c, g in zip(cols, row, strict=True):
                        full[c] = -g
                values.append(margin - z if z < margin else 0.0)
                grads.append(full)
        found = np.array(values), np.array(grads).reshape(len(values), width)
        last[0], last[1] = key, found
        return found

    before = float(depths(x)[0].sum())
    if before == 0.0:
        return None
    lifted = levenberg_marquardt(lambda v: np.concatenate([residual(v), depths(v)[0]]), x, low, high,
                                 config.max_evaluations, tol_m * 1e-3,
                                 jacobian=lambda v: np.vstack([jacobian(v), depths(v)[1]]), solve=spd_solve)
    error, ok = errors(lifted)
    return (lifted, error) if ok and float(depths(lifted)[0].sum()) < before else None


def _fitted(topology: Arrangement, link_index: int | None, links: np.ndarray, error_m: float, evaluations: int,
            starts: int, joint_angles: tuple[np.ndarray, ...]) -> FitResult:
    """The FitResult of a reaching fit: `topology` itself when only joint angles were solved for
    (`link_index` None), else `topology` with each link slot set to its fitted (extension, twist) from
    `links` (the fit's variables after the joint angles, a pair per link in order), clipped to the link's
    bounds and the twist wrapped to [0, 2 pi)."""
    if link_index is None:
        return FitResult(topology, error_m, evaluations, starts, joint_angles)
    catalog = topology.catalog
    (e_low, e_high), (t_low, t_high) = catalog.modules[link_index].variable_bounds
    slots: list[Slot] = []
    link = 0
    for module, slot in zip(topology.modules, topology.slots, strict=True):
        if module.group == "link":
            e = float(np.clip(links[2 * link], e_low, e_high))
            t = float(np.clip(links[2 * link + 1], t_low, t_high)) % _TWO_PI
            slots.append(Slot(link_index, (e, t)))
            link += 1
        else:
            slots.append(slot)
    return FitResult(Arrangement(catalog, tuple(slots)), error_m, evaluations, starts, joint_angles)


GoalSpec = tuple[list[float], tuple[int, ...], list[list[float]], float]


def _goal_spec(goal: Goal, tolerance_m: float) -> GoalSpec:
    """(target position m, tool-frame columns constrained, their wanted directions, the angular residual's
    scale m per unit) of one goal, as plain floats."""
    position = list(goal.position_m)
    if goal.orientation is not None:
        wanted = rotation_from_quaternion(goal.orientation)
        tolerance_deg = goal.orientation_tolerance_deg or DEFAULT_ANGLE_TOLERANCE_DEG
        return position, (0, 2), [wanted[:, 0].tolist(), wanted[:, 2].tolist()], \
            tolerance_m / math.radians(tolerance_deg)
    if goal.tool_axis is not None:
        tolerance_deg = goal.axis_tolerance_deg or DEFAULT_ANGLE_TOLERANCE_DEG
        return position, (2,), [list(goal.tool_axis)], tolerance_m / math.radians(tolerance_deg)
    return position, (), [], 0.0
