"""The conditioned episode both design environments share: a task and weights per episode, the screened
reach check of a finished arm, and the one reward function (`compute_reward`) HER relabels with.

An environment built with `conditioned=True` draws (or is given, `reset(options={"task": ..., "weights":
...})`) a task (armforge.task.Task: 1-8 goals, each optionally with a tool axis or orientation, a payload)
and weights per episode. Its rewards are armforge.rl.tasks' form of F that prefers reaching under any
weights: every step -(w_J N_J(m) + w_M M(m)) / s(w), and when an end-effector ends the arm the fraction of
the task's goals reached (each in a feasible pose), s(w) = `reward_scale`.

The reach check of a finished arm (`ScreenedReach`) first applies the sound bound
`armforge.reach.reach_excluded` to each goal (numpy forward kinematics of the arm at zero angles and the
annulus about its first joint: a proof that no joint angles bring the tool within tolerance, 0.07 ms);
a goal it excludes is a miss without PyBullet, reported at the zero pose. The others go to the shared
`ReachCache` (its own beyond-reach shortcut, then PyBullet IK and feasibility). A screened miss is the
same answer the IK would give (not reached), so rewards are unchanged; only the reported pose differs.

The achieved pose for each goal (`info["achieved_poses"]`, armforge.rl.tasks.POSE_FEATURES per goal) is the
checked pose when it is feasible, else a row of zeros (not valid): hindsight never relabels with a pose
the arm cannot hold.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Protocol

import numpy as np
from gymnasium import spaces

from armforge.arrangement import Arrangement
from armforge.goal import GOAL_BOUND_M, Goal, in_goal_box, quaternion_from_rotation, rotation_from_quaternion
from armforge.kinematics import frames
from armforge.objective import Weights
from armforge.reach import ReachCache, ReachResult, reach_excluded
from armforge.reach.task_result import TaskReach
from armforge.rl.tasks import (
    GOAL_FEATURES,
    POSE_FEATURES,
    TASK_FEATURES,
    WEIGHT_FEATURES,
    Condition,
    TaskMix,
    WeightMix,
    draw_task,
    no_poses,
    pose_row,
    reward_scale,
    task_reach,
)
from armforge.task import MAX_GOALS, Task


class TaskReachSource(Protocol):
    """What a conditioned environment asks of the reach check of its finished arms (`ScreenedReach` in
    this process, or `armforge.rl.reach_process.ReachPool`, its checks in child processes)."""

    def prefetch(self, arrangement: Arrangement, task: Task) -> None: ...

    def outcome(self, arrangement: Arrangement, task: Task) -> tuple[TaskReach, np.ndarray]: ...

    def reached(self, arrangement: Arrangement, goal: Goal) -> bool: ...

    def counters(self) -> dict[str, int]: ...

    def close(self) -> None: ...


class ScreenedReach:
    """reach(A, T) of finished arms for tasks: the sound bound first, then the shared ReachCache.

    Counters: `screened` (goals excluded by the bound, no PyBullet), and the cache's own (`counters`).
    A training run uses it directly or through `armforge.rl.reach_process.ReachPool` (this object, its
    checker's work done in child processes): `prefetch`, `outcome`, `reached`, `counters` and `close`
    are what both offer.
    """

    def __init__(self, cache: ReachCache) -> None:
        self.cache = cache
        self.screened = 0

    @property
    def checker(self) -> Any:
        return self.cache.checker

    def check_task(self, arrangement: Arrangement, task: Task) -> TaskReach:
        results = []
        for sub in self.cache.subtasks(task):
            goal = sub.goal
            if reach_excluded(arrangement, goal.array, sub.tolerance_m):
                self.screened += 1
                results.append(zero_pose_miss(arrangement, goal, sub.tolerance_m))
            else:
                results.append(self.cache.check(arrangement, sub))
        return TaskReach(tuple(results), len(task.goals))

    def prefetch(self, arrangement: Arrangement, task: Task) -> None:
        """Nothing: checks here run when `outcome` asks (a `ReachPool` starts them in its children)."""

    def outcome(self, arrangement: Arrangement, task: Task) -> tuple[TaskReach, np.ndarray]:
        """(every goal's result, the achieved poses (MAX_GOALS, POSE_FEATURES) for hindsight: the checked
        pose per goal where it is feasible, else a row of zeros) of a finished arm."""
        outcome = self.check_task(arrangement, task)
        poses = no_poses()
        for k, (result, sub) in enumerate(zip(outcome.results, self.cache.subtasks(task), strict=True)):
            if result.orientation is not None and pose_feasible(self, arrangement, result, sub):
                poses[k] = pose_row(result.end_effector_m, rotation_from_quaternion(result.orientation))
        return outcome, poses

    def reached(self, arrangement: Arrangement, goal: Goal) -> bool:
        """Whether a complete arm reaches a bare goal (the cache's one-goal task; validation's check)."""
        return self.cache.check(arrangement, goal).reached

    def counters(self) -> dict[str, int]:
        """What the checks cost: real checks, cache hits, goals beyond reach, goals excluded by the bound."""
        cache = self.cache
        return {"reach_checks": cache.checks, "reach_cache_hits": cache.hits, "reach_skipped_far": cache.skipped_far,
                "reach_screened": self.screened}

    def close(self) -> None:
        """Disconnect the checker's PyBullet client."""
        self.cache.checker.close()


def zero_pose_miss(arrangement: Arrangement, goal: Goal, tolerance_m: float) -> ReachResult:
    """A not-reached result at the zero pose (numpy forward kinematics), for a goal proved out of reach."""
    tool = frames(arrangement)[-1]
    tip = tool[:3, 3]
    rotation = tool[:3, :3]
    return ReachResult(False, float(np.linalg.norm(tip - goal.array)), {},
                       (float(tip[0]), float(tip[1]), float(tip[2])), 0, 0, tolerance_m,
                       tool_axis=(float(rotation[0, 2]), float(rotation[1, 2]), float(rotation[2, 2])),
                       orientation=quaternion_from_rotation(rotation))


def pose_feasible(reach: ScreenedReach, arrangement: Arrangement, result: ReachResult, task: Task) -> bool:
    """Whether a checked pose is feasible (known when it met its goal; judged here otherwise, unless its
    position lies outside the goal box, where hindsight never relabels: False, not judged)."""
    if result.feasibility is not None:
        return result.feasibility.feasible
    if not in_goal_box(result.end_effector_m):
        return False
    return bool(reach.checker.is_feasible(arrangement, result.joint_angles, task))


def task_outcome(arrangement: Arrangement, task: Task, reach: TaskReachSource, info: dict[str, Any]) -> float:
    """The terminal reward (fraction of goals reached) of a finished arm; fills `info` (terminal kind,
    is_success, reach_fraction, errors, achieved_poses (MAX_GOALS, POSE_FEATURES), 0 where not feasible)."""
    outcome, poses = reach.outcome(arrangement, task)
    info.update(terminal="end_effector", is_success=outcome.reached, reach_fraction=outcome.reach_fraction,
                position_reached=outcome.position_reached, position_error_m=outcome.position_error_m,
                end_effector_m=list(outcome.end_effector_m), achieved_poses=poses, reason=outcome.reason)
    return float(outcome.reach_fraction)


def episode_condition(options: Mapping[str, Any] | None, rng: np.random.Generator, *,
                      fixed_task: Task | None, fixed_weights: Weights | None) -> tuple[Task, Weights]:
    """A conditioned episode's (task, weights): from `options` ("task": a Task or task JSON, "weights": a
    Weights or {"joints", "mass"}), else the fixed ones, else drawn from the training mixes with `rng`."""
    options = options or {}
    raw_task = options.get("task")
    if raw_task is not None:
        task = Task.parse(raw_task)
    elif options.get("goal") is not None:
        task = Task.single(Goal.parse(options["goal"]))
    elif fixed_task is not None:
        task = fixed_task
    else:
        task = draw_task(rng, TaskMix())
    raw_weights = options.get("weights")
    if isinstance(raw_weights, Weights):
        weights = raw_weights
    elif isinstance(raw_weights, Mapping):
        weights = Weights(float(raw_weights["joints"]), float(raw_weights["mass"]))
    elif fixed_weights is not None:
        weights = fixed_weights
    else:
        weights = WeightMix().draw(rng)
    return task, weights


def start_conditioned(env: Any, options: Mapping[str, Any] | None) -> float:
    """Begin a conditioned episode of a design environment (ModularArm-v0, HybridArm-v0): sets its `task` and
    `weights` (`episode_condition`; its fixed goal and weights, if any, when `options` names none), its first goal
    `task_goal` and the encoded `condition`; returns s(w), what its step penalties are divided by."""
    fixed = None if env.fixed_goal is None else env.task.with_goal(env.fixed_goal)
    env.task, env.weights = episode_condition(options, env.np_random, fixed_task=fixed,
                                              fixed_weights=env.fixed_weights)
    env.task_goal = env.task.goals[0]
    env.condition = Condition.of(env.task, env.weights)
    return reward_scale(env.weights, env.bound)


def condition_spaces(arrangement_space: spaces.Box, goal_conditioned: bool) -> spaces.Dict:
    """The Dict observation space of a conditioned environment."""
    parts: dict[str, spaces.Space[Any]] = {
        "arrangement": arrangement_space,
        "weights": spaces.Box(-1.0, 2.0, shape=(WEIGHT_FEATURES,), dtype=np.float32),
        "goals": spaces.Box(-GOAL_BOUND_M, GOAL_BOUND_M, shape=(MAX_GOALS, GOAL_FEATURES), dtype=np.float32),
        "task": spaces.Box(0.0, 100.0, shape=(TASK_FEATURES,), dtype=np.float32),
    }
    if goal_conditioned:
        parts["achieved_goal"] = spaces.Box(-GOAL_BOUND_M, GOAL_BOUND_M, shape=(MAX_GOALS * POSE_FEATURES,),
                                            dtype=np.float32)
        parts["desired_goal"] = spaces.Box(-GOAL_BOUND_M, GOAL_BOUND_M, shape=(MAX_GOALS * GOAL_FEATURES,),
                                           dtype=np.float32)
    return spaces.Dict(parts)


def condition_observation(arrangement: np.ndarray, condition: Condition, poses: np.ndarray,
                          goal_conditioned: bool) -> dict[str, np.ndarray]:
    obs = {"arrangement": arrangement, "weights": condition.weights.copy(), "goals": condition.goals.copy(),
           "task": condition.task.copy()}
    if goal_conditioned:
        obs["achieved_goal"] = poses.astype(np.float32).reshape(-1)
        obs["desired_goal"] = condition.goals.reshape(-1).copy()
    return obs


def conditioned_rewards(achieved_goal: np.ndarray, desired_goal: np.ndarray,
                        info: Mapping[str, Any] | Sequence[Mapping[str, Any]] | np.ndarray,
                        tolerance_m: float) -> np.ndarray:
    """Rewards (batch,) of conditioned steps for `desired_goal` (encoded goals, (batch, MAX_GOALS *
    GOAL_FEATURES) or (batch, MAX_GOALS, GOAL_FEATURES)) given the achieved poses (batch, MAX_GOALS *
    POSE_FEATURES or MAX_GOALS, POSE_FEATURES; rows not marked valid meet nothing).

    `info` is one info dict (for every row) or one per row, with the step's `step_penalty` (already divided
    by s(w)) and `terminal` kind; the terminal reach term is `armforge.rl.tasks.task_reach`. A single row
    (1-d goals) gives a 0-d array.
    """
    single = np.ndim(desired_goal) == 1
    achieved = np.asarray(achieved_goal, dtype=float).reshape(-1, MAX_GOALS, POSE_FEATURES)
    desired = np.asarray(desired_goal, dtype=float).reshape(-1, MAX_GOALS, GOAL_FEATURES)
    infos = [info] * len(desired) if isinstance(info, Mapping) else list(info)
    penalty = np.array([float(i["step_penalty"]) for i in infos])
    kind = np.array([i["terminal"] for i in infos])
    reach = task_reach(achieved, desired, tolerance_m)
    reward = penalty + np.where(kind == "end_effector", reach, 0.0) - np.where(kind == "full", 1.0, 0.0)
    if single:
        return np.asarray(reward[0], dtype=np.float64)
    return reward.astype(np.float64)
