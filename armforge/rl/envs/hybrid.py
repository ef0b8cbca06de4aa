"""`armforge/HybridArm-v0`: discrete modules plus continuous link variables (parameterised actions).

Each step chooses a catalog module and a vector of link variables (extension m, twist rad); the
variables are used only when the chosen module is the continuous link (one with `variables`).
Link presets (discrete links) are masked out: here a link's shape is always chosen continuously.
The connection rules come from `allowed_next`, the reach check is the real PyBullet IK with the
feasibility of the pose (`ReachChecker`, behind the shared `ReachCache`, keyed by module indices,
link values and the task; payload 0 kg unless given), and rewards are the paper's eq. 8 (every step,
with the link's mass depending on its extension) and eq. 9 (terminal), so an episode's return is
F(A, T) of the finished arm. Hindsight relabelling counts a pose only when it is feasible, as in
ModularArm-v0 (`info["achieved_feasible"]`, NaN `achieved_goal_m`).

Observation (Box): [one-hot arrangement (max_modules * n_modules), per-slot design variables
(max_modules * 3: extension fraction, cos twist, sin twist; zeros for discrete modules and empty
slots), goal (3, m)]. The goal-conditioned variant gives {"observation": the first two parts,
"achieved_goal": tool position (m), "desired_goal": goal (m)} and a vectorised `compute_reward`.

`conditioned=True` gives the episode a task and weights, as ModularArm-v0's conditioned variant
(armforge.rl.envs.conditioning: tasks of several goals with tool axes or orientations and a payload, the
reward the fraction of goals reached, achieved poses per goal for hindsight): the observation is then
that Dict, its "arrangement" the first two parts above.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from armforge.arrangement import Arrangement, Slot, allowed_next
from armforge.catalog import Catalog, load_catalog
from armforge.goal import GOAL_BOUND_M, Goal
from armforge.objective import DEFAULT_WEIGHTS, Weights
from armforge.reach import DEFAULT_TOLERANCE_M, ReachCache, ReachChecker
from armforge.rl.envs.conditioning import (
    ScreenedReach,
    TaskReachSource,
    condition_observation,
    condition_spaces,
    conditioned_rewards,
    start_conditioned,
)
from armforge.rl.envs.link_design import continuous_link
from armforge.rl.envs.modular import (
    DesignOutcome,
    append_slot,
    encode,
    episode_goal,
    forbidden,
    refused_info,
    relabelled_rewards,
    step_reward,
)
from armforge.rl.tasks import Condition, cost_bound, no_poses
from armforge.task import Task

SLOT_VARIABLES = 3
"""Width of each slot's design-variable encoding: (extension / max extension, cos twist, sin twist)."""


def hybrid_mask(catalog: Catalog, indices: Sequence[int], max_modules: int) -> np.ndarray:
    """Modules allowed next here: the connection rules, minus link presets (links are continuous)."""
    presets = np.array([m.group == "link" and not m.variables for m in catalog.modules], dtype=bool)
    return allowed_next(catalog, indices, max_modules) & ~presets


def encode_variables(arrangement: Arrangement, max_modules: int) -> np.ndarray:
    """(max_modules * 3,) float32: each continuous link's (extension fraction, cos twist, sin twist)."""
    out = np.zeros((max_modules, SLOT_VARIABLES), dtype=np.float32)
    for row, (module, slot) in enumerate(zip(arrangement.modules, arrangement.slots, strict=True)):
        if module.variables and row < max_modules:
            extension, twist = slot.values
            out[row] = (extension / module.variable_bounds[0][1], math.cos(twist), math.sin(twist))
    return out.reshape(-1)


def clip_link_values(catalog: Catalog, values: Any) -> tuple[float, float]:
    """(extension m, twist rad) clipped into the continuous link's bounds, twist strictly below its top."""
    _, link = continuous_link(catalog)
    (e_lo, e_hi), (t_lo, t_hi) = link.variable_bounds
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    extension = float(np.clip(v[0], e_lo, e_hi)) if np.isfinite(v[0]) else e_lo
    twist = float(np.clip(v[1], t_lo, t_hi)) if np.isfinite(v[1]) else t_lo
    if twist >= t_hi and t_hi - t_lo >= 2 * math.pi - 1e-9:
        twist = t_lo  # the twist range is a full turn: 2*pi is the same link as 0
    return extension, twist


class HybridArmEnv(DesignOutcome, gym.Env[Any, Any]):
    """Parameterised-action design MDP. Action = (module index, (extension m, twist rad))."""

    metadata = {"render_modes": []}  # noqa: RUF012 - gymnasium's convention

    def __init__(self, catalog: str | Catalog = "hebi-x", *, weights: Weights | None = None,
                 goal: Sequence[float] | None = None, max_modules: int | None = None,
                 goal_conditioned: bool = False, checker: ReachChecker | None = None,
                 tolerance_m: float = DEFAULT_TOLERANCE_M, payload_kg: float = 0.0,
                 safety_factor: float = 1.0, conditioned: bool = False,
                 screened: TaskReachSource | None = None) -> None:
        self.catalog = load_catalog(catalog) if isinstance(catalog, str) else catalog
        self.link_index, self.link = continuous_link(self.catalog)
        self.weights = weights or DEFAULT_WEIGHTS
        self.fixed_weights = weights
        """The weights of the step penalties (a trainer conditioned on the weights sets them per episode)."""
        self.reward_scale = 1.0
        """s(w) the penalties are divided by (armforge.rl.tasks.reward_scale; 1 unless a trainer sets it)."""
        self.max_modules = max_modules or self.catalog.max_modules
        self.fixed_goal = None if goal is None else Goal.parse(goal)
        self.goal_conditioned = goal_conditioned
        self.tolerance_m = tolerance_m
        self.task = Task.single(self.fixed_goal or Goal((0.0, 0.0, 0.0)), tolerance_m=tolerance_m,
                                payload_kg=payload_kg, safety_factor=safety_factor)
        """The episode's task: its goal and what a reaching pose must meet (validated here, TaskError)."""
        self.reach = ReachCache(checker if checker is not None else ReachChecker(), tolerance_m=tolerance_m,
                                skip_beyond_reach=True)
        """reach(A, T) by PyBullet IK, cached; goals provably beyond the arm's length skip IK."""
        self.screened: TaskReachSource = screened if screened is not None else ScreenedReach(self.reach)
        """The conditioned episodes' reach check: the sound bound first, then the cache."""
        self.conditioned = conditioned
        self.bound = cost_bound(self.catalog, self.max_modules)
        self.condition = Condition.of(self.task, self.weights)
        """A conditioned episode's task and weights as the networks read them."""
        self._poses = no_poses()
        self.n_modules = len(self.catalog)
        bounds = np.array(self.link.variable_bounds, dtype=np.float32)
        self.variable_low, self.variable_high = bounds[:, 0], bounds[:, 1]
        self.action_space = spaces.Tuple((spaces.Discrete(self.n_modules),
                                          spaces.Box(self.variable_low, self.variable_high, dtype=np.float32)))
        width = self.max_modules * (self.n_modules + SLOT_VARIABLES)
        goal_space = spaces.Box(-GOAL_BOUND_M, GOAL_BOUND_M, shape=(3,), dtype=np.float32)
        if conditioned:
            self.observation_space = condition_spaces(spaces.Box(-1.0, 1.0, shape=(width,), dtype=np.float32),
                                                      goal_conditioned)
        elif goal_conditioned:
            self.observation_space: spaces.Space[Any] = spaces.Dict({
                "observation": spaces.Box(-1.0, 1.0, shape=(width,), dtype=np.float32),
                "achieved_goal": goal_space, "desired_goal": goal_space})
        else:
            low = np.concatenate([np.full(width, -1.0), np.full(3, -GOAL_BOUND_M)]).astype(np.float32)
            high = np.concatenate([np.ones(width), np.full(3, GOAL_BOUND_M)]).astype(np.float32)
            self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.goal = np.zeros(3)
        """The episode's goal (3,) in m (the observation's copy; `task_goal` is the validated Goal)."""
        self.task_goal = self.task.goal
        self.arrangement = Arrangement(self.catalog, ())
        self._achieved = np.zeros(3)
        self._achieved_feasible = True

    @property
    def indices(self) -> list[int]:
        return [s.index for s in self.arrangement.slots]

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        super().reset(seed=seed)
        if self.conditioned:
            self.reward_scale = start_conditioned(self, options)
        else:
            self.task_goal = episode_goal(options, self.fixed_goal, self.np_random)
            self.task = self.task.with_goal(self.task_goal)
        self.goal = self.task_goal.array
        self.arrangement = Arrangement(self.catalog, ())
        self._achieved = np.zeros(3)
        self._achieved_feasible = True
        self._poses = no_poses()
        return self._observation(), {"action_mask": self.action_masks()}

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        index, values = int(action[0]), action[1]
        if forbidden(index, self.action_masks()):
            return self._observation(), -1.0, True, False, refused_info(self.n_modules)
        slot = Slot(index, clip_link_values(self.catalog, values)) if self.catalog.modules[index].variables \
            else Slot(index)
        self.arrangement, info = append_slot(self.arrangement, slot, self.weights, self.reward_scale)
        info["slot_values"] = list(slot.values)
        terminal, terminated = self._outcome(info)
        return self._observation(), step_reward(info, terminal, self.action_masks()), terminated, False, info

    def action_masks(self) -> np.ndarray:
        """Boolean (n_modules,) mask of the modules allowed now."""
        return hybrid_mask(self.catalog, self.indices, self.max_modules)

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray,
                       info: Mapping[str, Any] | Sequence[Mapping[str, Any]] | np.ndarray) -> np.ndarray:
        """Rewards (batch,) the steps would have given with `desired_goal`; vectorised for HER.

        Conditioned: encoded goals and achieved poses (`conditioned_rewards`); else positions in m."""
        if self.conditioned:
            return conditioned_rewards(achieved_goal, desired_goal, info, self.tolerance_m)
        return relabelled_rewards(achieved_goal, desired_goal, info, self.tolerance_m)

    def state_vector(self) -> np.ndarray:
        """The goal-free observation: one-hot arrangement then per-slot design variables (float32)."""
        return np.concatenate([encode(self.indices, self.n_modules, self.max_modules),
                               encode_variables(self.arrangement, self.max_modules)])

    def _observation(self) -> Any:
        state = self.state_vector()
        if self.conditioned:
            return condition_observation(state, self.condition, self._poses, self.goal_conditioned)
        goal = self.goal.astype(np.float32)
        if self.goal_conditioned:
            return {"observation": state, "achieved_goal": self._achieved_m().astype(np.float32), "desired_goal": goal}
        return np.concatenate([state, goal])
