"""Replay buffer and hindsight relabelling (HER), shared by the DQN, SAC and hybrid learners.

HER as in the paper (III-C): a failed episode is stored a second time with its goal replaced by the
end-effector position the finished arm actually achieved, skipped when that position lies outside
the goal box (a goal the agent is never asked for would only teach it about other places).
The goal-free part of each reward (eq. 8) is kept; the terminal reach term (eq. 9) is recomputed by
the environment's own `compute_reward` (as SB3's HER calls it): the one reward function.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from armforge.rl.envs.modular import GOAL_HIGH_M, GOAL_LOW_M


class ReplayBuffer:
    """A ring buffer of named numpy arrays; uniform sampling with a Generator passed in.

    `fields` maps a name to (shape per transition, dtype), e.g. {"obs": ((183,), np.float32)}.
    """

    def __init__(self, capacity: int, fields: Mapping[str, tuple[tuple[int, ...], Any]],
                 rng: np.random.Generator) -> None:
        if capacity < 1:
            raise ValueError("replay capacity must be at least 1")
        self.capacity = capacity
        self.rng = rng
        self.data = {name: np.zeros((capacity, *shape), dtype=dtype) for name, (shape, dtype) in fields.items()}
        self.position = 0
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(self, **values: Any) -> None:
        """Store one transition; every field must be given."""
        missing = set(self.data) - set(values)
        if missing:
            raise ValueError(f"transition lacks field(s) {', '.join(sorted(missing))}")
        for name, array in self.data.items():
            array[self.position] = values[name]
        self.position = (self.position + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int) -> dict[str, np.ndarray]:
        """A batch (drawn with replacement) as {name: (batch_size, *shape) array}."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        index = self.rng.integers(0, self.size, size=batch_size)
        return {name: array[index] for name, array in self.data.items()}

    def state(self) -> dict[str, Any]:
        """Everything a checkpoint needs to restore this buffer exactly (the rng is saved by its owner).

        The arrays are views of the buffer, valid until the next `add` (a checkpoint writes them at once).
        """
        return {"position": self.position, "size": self.size,
                "data": {name: array[: self.size] for name, array in self.data.items()}}

    def load_state(self, state: Mapping[str, Any]) -> None:
        self.position = int(state["position"])
        self.size = int(state["size"])
        for name, array in self.data.items():
            array[: self.size] = state["data"][name]  # before the zeros: the state may view this buffer
            array[self.size:] = 0


@dataclass(frozen=True)
class Step:
    """One step of an episode, without its goal, so that it can be relabelled.

    `terminal` is "none", "end_effector" (the reach term applies) or "full" (the -1 term applies);
    `penalty` is eq. 8's goal-free reward -w_J N_J(m) - w_M M(m).
    """

    state: np.ndarray
    action: Any
    penalty: float
    next_state: np.ndarray
    done: bool
    terminal: str
    next_mask: np.ndarray | None = None


def hindsight_goal(steps: Sequence[Step], achieved_m: np.ndarray | Sequence[float] | None, reached: bool, *,
                   low: np.ndarray = GOAL_LOW_M, high: np.ndarray = GOAL_HIGH_M) -> np.ndarray | None:
    """The goal (3,) to relabel a failed episode with, or None when HER should skip it.

    Skipped: successful episodes, episodes that did not end with an end-effector (no tool position
    to reach), and achieved positions outside the goal box [low, high] (m).
    """
    if reached or achieved_m is None or not steps or steps[-1].terminal != "end_effector":
        return None
    achieved = np.asarray(achieved_m, dtype=float)
    if not np.all(np.isfinite(achieved)) or np.any(achieved < low) or np.any(achieved > high):
        return None
    return achieved
