"""ModularArm-v0: the paper's discrete design MDP (section III-B, eq. 8-9).

Each step appends one catalog module. Only discrete modules (no continuous design variables) may be
chosen, and `allowed_next` is the only source of the connection rules. Rewards:

- every step: r(m) = -w_J * N_J(m) - w_M * M(m)                                   (eq. 8)
- terminal:   -1 when the arm is full without an end-effector; reach(A', T) when an end-effector
              is added                                                              (eq. 9)

reach(A', T) is the designers' reach check: a pose within tolerance that is also feasible (torque
within the continuous ratings with the task's payload, default 0 kg; no self-collision; nothing below
the floor). For hindsight relabelling, `info["achieved_feasible"]` says whether the pose the check
ended at is feasible: only then does its tool position count as reached for a relabelled goal
(`relabelled_rewards`), and `achieved_goal_m` is NaN otherwise (so HER, which skips non-finite
positions, never relabels with a pose the arm cannot hold).

so an episode's return is the objective F(A, T) of the finished arm (or -1 - cost when it is full).
`allowed_next` lets the last free slot take only an end-effector, so under the action mask every arm
finishes; the -1 branch is reached only by a forbidden action (which ends the episode the same way).

Observation: the flattened (max_modules, n_modules) one-hot arrangement followed by the goal (m);
the goal-conditioned variant gives {"observation", "achieved_goal", "desired_goal"} instead, with a
vectorised `compute_reward` for HER. The reach check is real (PyBullet IK); one ReachChecker per
environment behind the shared `armforge.reach.ReachCache` (results per (arrangement, goal)), and
goals beyond `max_reach_m` are refused without IK (a sound bound: no pose of the arm gets further
from the base).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from armforge.arrangement import Arrangement, Slot, allowed_next
from armforge.catalog import Catalog, load_catalog
from armforge.goal import GOAL_BOUND_M, GOAL_HIGH_M, GOAL_LOW_M, Goal, in_goal_box
from armforge.kinematics import end_effector_position
from armforge.objective import DEFAULT_WEIGHTS, Weights
from armforge.reach import DEFAULT_TOLERANCE_M, ReachCache, ReachChecker, ReachResult
from armforge.rl.envs.conditioning import (
    ScreenedReach,
    TaskReachSource,
    condition_observation,
    condition_spaces,
    conditioned_rewards,
    start_conditioned,
    task_outcome,
)
from armforge.rl.tasks import Condition, cost_bound, no_poses
from armforge.task import Task

VALIDATION_GOALS_M = tuple((v, v, v) for v in (0.1, 0.2, 0.3, 0.4, 0.5))
"""The paper's five validation goals (m)."""


def discrete_mask(catalog: Catalog) -> np.ndarray:
    """Boolean mask of the modules this environment may place: those with no design variables."""
    return np.array([not m.variables for m in catalog.modules], dtype=bool)


def valid_actions(catalog: Catalog, indices: Sequence[int], max_modules: int) -> np.ndarray:
    """The action mask after placing `indices`: the connection rules AND discrete modules only."""
    return allowed_next(catalog, indices, max_modules) & discrete_mask(catalog)


def encode(indices: Sequence[int], n_modules: int, max_modules: int) -> np.ndarray:
    """The flattened one-hot arrangement, float32 of shape (max_modules * n_modules,)."""
    out = np.zeros(max_modules * n_modules, dtype=np.float32)
    for row, index in enumerate(indices[:max_modules]):
        out[row * n_modules + index] = 1.0
    return out


class DesignOutcome:
    """What both design environments do once a module is appended (ModularArm-v0 here, HybridArm-v0 in
    hybrid.py): the step's outcome, and what the finished arm achieved for hindsight (the tool position of a
    one-goal episode, the poses per goal of a conditioned one)."""

    conditioned: bool
    arrangement: Arrangement
    task: Task
    screened: TaskReachSource
    reach: ReachCache
    max_modules: int
    _poses: np.ndarray
    _achieved: np.ndarray | None
    """The tool position the last step achieved (3,) m; None: the zero pose of the arm, not computed yet."""
    _achieved_feasible: bool

    def _outcome(self, info: dict[str, Any]) -> tuple[float, bool]:
        """(terminal reward, terminated) of the arrangement just appended to (`conditioned_outcome` or
        `terminal_outcome`, which fill `info`); keeps what it achieved."""
        if self.conditioned:
            terminal, terminated = conditioned_outcome(self.arrangement, self.task, self.screened,
                                                       self.max_modules, info)
            self._poses = info.get("achieved_poses", self._poses)
        else:
            terminal, terminated, self._achieved = terminal_outcome(self.arrangement, self.task, self.reach,
                                                                    self.max_modules, info)
            self._achieved_feasible = bool(info.get("achieved_feasible", True))
        return terminal, terminated

    @property
    def achieved_goal_m(self) -> np.ndarray:
        """The tool position (3,) in m: the IK result once an end-effector ends the arm, else the zero pose.

        NaN (3,) once the arm is finished in a pose that is not feasible: no goal counts as reached there.
        """
        return hindsight_position(self._achieved_m(), self._achieved_feasible)

    def _achieved_m(self) -> np.ndarray:
        """The tool position the last step achieved (3,) m: the reach check's once an end-effector ends the arm,
        else the zero pose of the arm so far, computed when first asked (a trainer that reads only the state
        asks once per episode, for hindsight)."""
        if self._achieved is None:
            self._achieved = end_effector_position(self.arrangement)
        return self._achieved

    @property
    def achieved_poses(self) -> np.ndarray:
        """Conditioned episodes: the achieved pose per goal (MAX_GOALS, POSE_FEATURES), a row of zeros where
        none is feasible (or before the arm is finished)."""
        return self._poses.copy()


class ModularArmEnv(DesignOutcome, gym.Env[Any, np.int64]):
    """The discrete modular-arm design MDP. Action = catalog module index (masked)."""

    metadata = {"render_modes": []}  # noqa: RUF012 - gymnasium's convention

    def __init__(self, catalog: str | Catalog = "hebi-x", *, weights: Weights | None = None,
                 goal: Sequence[float] | None = None, max_modules: int | None = None,
                 goal_conditioned: bool = False, reach: ReachCache | None = None,
                 tolerance_m: float = DEFAULT_TOLERANCE_M, payload_kg: float = 0.0,
                 safety_factor: float = 1.0, conditioned: bool = False,
                 screened: TaskReachSource | None = None) -> None:
        self.catalog = load_catalog(catalog) if isinstance(catalog, str) else catalog
        self.weights = weights or DEFAULT_WEIGHTS
        self.fixed_weights = weights
        self.max_modules = max_modules or self.catalog.max_modules
        self.fixed_goal = None if goal is None else Goal.parse(goal)
        self.goal_conditioned = goal_conditioned
        self.tolerance_m = tolerance_m
        self.task = Task.single(self.fixed_goal or Goal((0.0, 0.0, 0.0)), tolerance_m=tolerance_m,
                                payload_kg=payload_kg, safety_factor=safety_factor)
        """The episode's task: its goal and what a reaching pose must meet (validated here, TaskError)."""
        if isinstance(screened, ScreenedReach):
            reach = screened.cache
        self.reach = reach if reach is not None else ReachCache(ReachChecker(), tolerance_m=tolerance_m,
                                                                skip_beyond_reach=True)
        """The reach check of unconditioned episodes (a conditioned one's lives behind `screened`; its
        checker opens no PyBullet client until it is used)."""
        self.screened: TaskReachSource = screened if screened is not None else ScreenedReach(self.reach)
        """The conditioned episodes' reach check: the sound bound first, then the shared cache (in this
        process, or in a second one: armforge.rl.reach_process)."""
        self.conditioned = conditioned
        self.bound = cost_bound(self.catalog, self.max_modules)
        self.scale = 1.0
        """s(w) of the episode (1 when not conditioned: rewards are F)."""
        self.condition = Condition.of(self.task, self.weights)
        self.n_modules = len(self.catalog)
        self.action_space = spaces.Discrete(self.n_modules)
        width = self.max_modules * self.n_modules
        goal_space = spaces.Box(-GOAL_BOUND_M, GOAL_BOUND_M, shape=(3,), dtype=np.float32)
        if conditioned:
            self.observation_space = condition_spaces(spaces.Box(0.0, 1.0, shape=(width,), dtype=np.float32),
                                                      goal_conditioned)
        elif goal_conditioned:
            self.observation_space = spaces.Dict({
                "observation": spaces.Box(0.0, 1.0, shape=(width,), dtype=np.float32),
                "achieved_goal": goal_space,
                "desired_goal": goal_space,
            })
        else:
            low = np.concatenate([np.zeros(width), np.full(3, -GOAL_BOUND_M)]).astype(np.float32)
            high = np.concatenate([np.ones(width), np.full(3, GOAL_BOUND_M)]).astype(np.float32)
            self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.goal = np.zeros(3)
        """The episode's goal (3,) in m (the observation's copy; `task_goal` is the validated Goal)."""
        self.task_goal = self.task.goal
        self.indices: list[int] = []
        self.arrangement = Arrangement(self.catalog, ())
        self._achieved = np.zeros(3)
        self._achieved_feasible = True
        self._poses = no_poses()

    # --- gymnasium API -------------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        super().reset(seed=seed)
        if self.conditioned:
            self.scale = start_conditioned(self, options)
        else:
            self.task_goal = episode_goal(options, self.fixed_goal, self.np_random)
            self.task = self.task.with_goal(self.task_goal)
        self.goal = self.task_goal.array
        self._poses = no_poses()
        self.indices = []
        self.arrangement = Arrangement(self.catalog, ())
        self._achieved = np.zeros(3)
        self._achieved_feasible = True
        return self._observation(), {"action_mask": self.action_masks()}

    def step(self, action: np.int64 | int) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        index = int(action)
        if forbidden(index, self.action_masks()):
            return self._observation(), -1.0, True, False, refused_info(self.n_modules)
        self.indices.append(index)
        self.arrangement, info = append_slot(self.arrangement, Slot(index), self.weights, self.scale)
        terminal, terminated = self._outcome(info)
        return self._observation(), step_reward(info, terminal, self.action_masks()), terminated, False, info

    def action_masks(self) -> np.ndarray:
        """Boolean (n_modules,) mask of the actions allowed now (sb3-contrib's maskable convention)."""
        return valid_actions(self.catalog, self.indices, self.max_modules)

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray,
                       info: Mapping[str, Any] | Sequence[Mapping[str, Any]] | np.ndarray) -> np.ndarray:
        """Rewards (batch,) the steps would have given with `desired_goal`; vectorised, as SB3's HER calls it.

        Conditioned: encoded goals and achieved poses (`conditioned_rewards`); else positions in m.
        """
        if self.conditioned:
            return conditioned_rewards(achieved_goal, desired_goal, info, self.tolerance_m)
        return relabelled_rewards(achieved_goal, desired_goal, info, self.tolerance_m)

    # --- helpers ---------------------------------------------------------------------------------------

    def _observation(self) -> Any:
        onehot = encode(self.indices, self.n_modules, self.max_modules)
        if self.conditioned:
            return condition_observation(onehot, self.condition, self._poses, self.goal_conditioned)
        goal = self.goal.astype(np.float32)
        if self.goal_conditioned:
            return {"observation": onehot, "achieved_goal": self._achieved_m().astype(np.float32),
                    "desired_goal": goal}
        return np.concatenate([onehot, goal])


# --- the step both design environments take (ModularArm-v0 here, HybridArm-v0 in hybrid.py) ------------


def forbidden(index: int, mask: np.ndarray) -> bool:
    """Whether module `index` may not be placed now (out of range, or masked out by `mask`)."""
    return not 0 <= index < len(mask) or not mask[index]


def refused_info(n_modules: int) -> dict[str, Any]:
    """The info of a forbidden module: it ends the episode as a failed design (-1), like a full arm (the
    masked agents never choose one, but gymnasium's checker and unmasked agents may)."""
    return {"step_penalty": 0.0, "terminal": "full", "is_success": False, "invalid_action": True,
            "action_mask": np.zeros(n_modules, dtype=bool)}


def append_slot(arrangement: Arrangement, slot: Slot, weights: Weights,
                scale: float = 1.0) -> tuple[Arrangement, dict[str, Any]]:
    """(The arrangement with `slot` appended, the step's info): eq. 8's penalty -(w_J N_J(m) + w_M M(m)) / scale
    as "step_penalty" (scale: s(w) of a conditioned episode, else 1), the module's "joints" and "mass_kg"
    (of the slot's design variables), and "terminal" "none" until an outcome says otherwise."""
    module = arrangement.catalog.modules[slot.index]
    joints = 1 if module.is_actuator else 0
    mass_kg = module.mass_for(slot.values)
    penalty = -(weights.joints * joints + weights.mass * mass_kg) / scale
    info: dict[str, Any] = {"step_penalty": penalty, "terminal": "none", "joints": joints, "mass_kg": mass_kg}
    return Arrangement(arrangement.catalog, (*arrangement.slots, slot)), info


def step_reward(info: dict[str, Any], terminal: float, mask: np.ndarray) -> float:
    """The step's reward, its penalty plus the terminal reward of its outcome; records the next action mask
    in `info`."""
    info["action_mask"] = mask
    return float(info["step_penalty"] + terminal)


def relabelled_rewards(achieved_goal: np.ndarray, desired_goal: np.ndarray,
                       info: Mapping[str, Any] | Sequence[Mapping[str, Any]] | np.ndarray,
                       tolerance_m: float) -> np.ndarray:
    """Rewards (batch,) of eq. 8-9 for steps relabelled with `desired_goal` (m), shared by the goal envs.

    `info` is one info dict (applied to every row) or one per row, each with the step's `step_penalty`
    and `terminal` kind ("end_effector", "full" or none), and for an end-effector `achieved_feasible`
    (whether the achieved pose is feasible; reach counts only then). A single (3,) goal gives a 0-d array.
    """
    achieved = np.atleast_2d(np.asarray(achieved_goal, dtype=float))
    desired = np.atleast_2d(np.asarray(desired_goal, dtype=float))
    infos = [info] * len(achieved) if isinstance(info, Mapping) else list(info)
    penalty = np.array([float(i["step_penalty"]) for i in infos])
    kind = np.array([i["terminal"] for i in infos])
    feasible = np.array([bool(i.get("achieved_feasible", True)) for i in infos])
    reached = (np.linalg.norm(achieved - desired, axis=-1) < tolerance_m) & feasible
    reward = penalty + np.where(kind == "end_effector", reached.astype(float), 0.0) \
        - np.where(kind == "full", 1.0, 0.0)
    if np.ndim(achieved_goal) == 1:
        return np.asarray(reward[0], dtype=np.float64)
    return reward.astype(np.float64)


def achieved_pose_feasible(checker: ReachChecker, arrangement: Arrangement, result: ReachResult, task: Task) -> bool:
    """Whether the pose a reach check ended at is feasible (its tool position may then be a relabelled goal).

    Known for a pose within tolerance; for a miss it is judged here, unless the position lies outside
    the goal box, where hindsight never relabels (False, not judged).
    """
    if result.feasibility is not None:
        return result.feasibility.feasible
    if not in_goal_box(result.end_effector_m):
        return False
    return checker.is_feasible(arrangement, result.joint_angles, task)


def hindsight_position(achieved_m: np.ndarray, feasible: bool) -> np.ndarray:
    """The achieved tool position (3,) m as a hindsight goal: a copy, or NaN when its pose is infeasible."""
    return achieved_m.copy() if feasible else np.full(3, np.nan)


def episode_goal(options: Mapping[str, Any] | None, fixed: Goal | None, rng: np.random.Generator) -> Goal:
    """The goal of a new episode: `options["goal"]` (validated), else the fixed goal, else uniform in the box."""
    if options and options.get("goal") is not None:
        return Goal.parse(options["goal"])
    if fixed is not None:
        return fixed
    return Goal(tuple(rng.uniform(GOAL_LOW_M, GOAL_HIGH_M).tolist()))


def terminal_outcome(arrangement: Arrangement, task: Task, reach: ReachCache, max_modules: int,
                     info: dict[str, Any]) -> tuple[float, bool, np.ndarray | None]:
    """(terminal reward of eq. 9, terminated, achieved tool position m) after a module was appended; the
    position is None where it is the arm's zero pose (`end_effector_position`, left to whoever asks for it).

    reach(A', T) (within tolerance and feasible) when the last module is an end-effector; -1 when the
    arm is full without one; else 0. Records the terminal kind, the reach figures and whether the
    achieved pose is feasible in `info`, as `relabelled_rewards` expects.
    """
    if arrangement.is_complete:
        result = reach.check(arrangement, task)
        achieved = np.asarray(result.end_effector_m, dtype=float)
        info.update(terminal="end_effector", is_success=result.reached, position_reached=result.position_reached,
                    position_error_m=result.position_error_m, end_effector_m=achieved.tolist(),
                    achieved_feasible=achieved_pose_feasible(reach.checker, arrangement, result, task),
                    reason=result.reason)
        return (1.0 if result.reached else 0.0), True, achieved
    if len(arrangement) >= max_modules:
        info.update(terminal="full", is_success=False)
        return -1.0, True, None
    return 0.0, False, None


def conditioned_outcome(arrangement: Arrangement, task: Task, screened: TaskReachSource, max_modules: int,
                        info: dict[str, Any]) -> tuple[float, bool]:
    """(terminal reward, terminated) of a conditioned step: the fraction of the task's goals reached when an
    end-effector ends the arm (`conditioning.task_outcome`, which fills `info`), -1 when the arm is full
    without one, else 0."""
    if arrangement.is_complete:
        return task_outcome(arrangement, task, screened, info), True
    if len(arrangement) >= max_modules:
        info.update(terminal="full", is_success=False)
        return -1.0, True
    return 0.0, False
