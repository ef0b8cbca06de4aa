"""The design objective (paper eq. 6): F(A, T) = reach(A, T) - w_J * N_J(A) - w_M * M(A)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from armforge.arrangement import Arrangement
from armforge.errors import WeightsError
from armforge.reach import DEFAULT_TOLERANCE_M, ReachChecker, ReachResult, default_checker
from armforge.types import Floats
from armforge.urdf import to_urdf

MAX_WEIGHT = 10.0
"""Weights above this would make every arm worse than no arm; they are refused as absurd."""


@dataclass(frozen=True)
class Weights:
    """Penalty weights: w_J per actuated joint, w_M per kg of mass (the paper's defaults)."""

    joints: float = 0.025
    mass: float = 0.1

    def __post_init__(self) -> None:
        for name, value in (("joints", self.joints), ("mass", self.mass)):
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise WeightsError(f"weight {name!r} must be a finite number")
            if value < 0:
                raise WeightsError(f"weight {name!r} must not be negative (got {value})")
            if value > MAX_WEIGHT:
                raise WeightsError(f"weight {name!r} = {value} is absurd (at most {MAX_WEIGHT})")

    def cost(self, arrangement: Arrangement) -> float:
        """w_J * N_J(A) + w_M * M(A)."""
        return self.joints * arrangement.n_joints + self.mass * arrangement.mass_kg


def objective(reached: bool, arrangement: Arrangement, weights: Weights) -> float:
    """F(A, T) given the reach outcome."""
    return (1.0 if reached else 0.0) - weights.cost(arrangement)


@dataclass(frozen=True)
class Evaluation:
    """An arrangement judged against one goal: the reach result plus N_J, M and F."""

    arrangement: Arrangement
    goal_m: tuple[float, float, float]
    weights: Weights
    reach: ReachResult
    urdf: str

    @property
    def objective(self) -> float:
        return objective(self.reach.reached, self.arrangement, self.weights)

    def to_json(self) -> dict[str, Any]:
        """The fields `armforge evaluate` and `armforge design` print."""
        return {
            "arrangement": self.arrangement.to_json(),
            "goal_m": list(self.goal_m),
            "reached": self.reach.reached,
            "position_error_m": self.reach.position_error_m,
            "tolerance_m": self.reach.tolerance_m,
            "joints": self.arrangement.n_joints,
            "mass_kg": self.arrangement.mass_kg,
            "weights": {"joints": self.weights.joints, "mass": self.weights.mass},
            "objective": self.objective,
            "ik_solution": dict(self.reach.joint_angles),
            "end_effector_m": list(self.reach.end_effector_m),
            "urdf": self.urdf,
        }


def evaluate(arrangement: Arrangement, goal: Floats, weights: Weights | None = None, *,
             checker: ReachChecker | None = None, tolerance_m: float = DEFAULT_TOLERANCE_M,
             rng: np.random.Generator | None = None) -> Evaluation:
    """Check reach and score an arrangement against a goal (m)."""
    weights = weights or Weights()
    checker = checker or default_checker()
    urdf = to_urdf(arrangement)
    result = checker.check(arrangement, goal, tolerance_m=tolerance_m, rng=rng, urdf=urdf)
    g = tuple(float(v) for v in goal)
    return Evaluation(arrangement, (g[0], g[1], g[2]), weights, result, urdf)
