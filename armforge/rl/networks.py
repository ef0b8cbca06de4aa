"""The parts of a conditioned learner's networks that read the weights and the task (armforge.rl.tasks).

- `SetEncoder`: DeepSets over a task's goals: one MLP phi applied to every goal's features, a masked
  mean and a masked max over the goals, then a linear layer rho. The output does not depend on the
  order of the goals, and a task of one goal is a set of one.
- `Conditioner`: (weight features, goals, task features) -> one vector: the weight and task features as
  they are, beside the set encoding.
- `mlp`: the fully connected layers every network here and in armforge.rl.sac is made of.
- `ConditionedQNet`: the DQN's Q-network on (arrangement, condition): a linear layer on the flattened
  one-hot arrangement plus a linear layer on the condition, then ReLU layers.

Everything here is batch-first: weights (B, WEIGHT_FEATURES), goals (B, MAX_GOALS, GOAL_FEATURES),
task (B, TASK_FEATURES), arrangements one-hot (B, slots * n_modules).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from armforge.rl.tasks import GOAL_FEATURES, TASK_FEATURES, WEIGHT_FEATURES

GOAL_WIDTH = 32
"""Width of the set encoder's per-goal features."""


def mlp(sizes: Sequence[int]) -> nn.Sequential:
    """Fully connected layers with ReLU between them (none after the last)."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class SetEncoder(nn.Module):
    """DeepSets over goals (B, G, F) whose column 0 marks the goals present -> (B, out).

    Dense over the goal slots (padding rows are computed and masked out): on small batches a few large
    tensor operations cost less than gathering the goals present (measured: per-operation overhead, not
    arithmetic, dominates these networks on a CPU); only the first slots up to the largest task of the
    batch are computed (goals fill the slots in order).
    """

    def __init__(self, features: int = GOAL_FEATURES, width: int = GOAL_WIDTH, out: int = GOAL_WIDTH) -> None:
        super().__init__()
        self.width = width
        self.phi = mlp([features, width, width])
        self.rho = nn.Linear(2 * width, out)
        self.out_dim = out

    def forward(self, goals: torch.Tensor) -> torch.Tensor:
        used = max(1, int(goals[:, :, 0].sum(dim=1).max()))       # no task in the batch has more goals
        goals = goals[:, :used]
        present = goals[..., :1]                                   # (B, G, 1): 1 for a goal, 0 for padding
        h = torch.relu(self.phi(goals)) * present                  # (B, G, width), >= 0, padding rows 0
        mean = h.sum(dim=1) / present.sum(dim=1).clamp(min=1.0)
        return torch.relu(self.rho(torch.cat([mean, h.amax(dim=1)], dim=1)))  # type: ignore[no-any-return]


class Conditioner(nn.Module):
    """(weights (B, W), goals (B, G, F), task (B, T)) -> (B, out_dim): the features beside the set encoding."""

    def __init__(self, width: int = GOAL_WIDTH) -> None:
        super().__init__()
        self.goals = SetEncoder(GOAL_FEATURES, width, width)
        self.out_dim = WEIGHT_FEATURES + width + TASK_FEATURES

    def forward(self, weights: torch.Tensor, goals: torch.Tensor, task: torch.Tensor) -> torch.Tensor:
        return torch.cat([weights, self.goals(goals), task], dim=1)


class ConditionedQNet(nn.Module):
    """Q-values (B, n_actions) of (arrangement, condition) for the discrete DQN.

    arrangement: the flattened one-hot arrangement (B, slots * n_modules); the first layer is a linear
    layer on it plus one on the condition (`condition`, computed once per batch: a state and its
    successor share their condition).
    """

    def __init__(self, slots: int, n_modules: int, hidden: Sequence[int], n_actions: int,
                 goal_width: int = GOAL_WIDTH) -> None:
        super().__init__()
        self.slots, self.n_modules = slots, n_modules
        self.conditioner = Conditioner(goal_width)
        self.condition_in = nn.Linear(self.conditioner.out_dim, hidden[0])
        self.arm = nn.Linear(slots * n_modules, hidden[0], bias=False)
        self.trunk = mlp([*hidden, n_actions])

    def condition(self, weights: torch.Tensor, goals: torch.Tensor, task: torch.Tensor) -> torch.Tensor:
        """The first layer's input from the condition (B, hidden[0]), bias included."""
        return self.condition_in(self.conditioner(weights, goals, task))  # type: ignore[no-any-return]

    def from_condition(self, arrangement: torch.Tensor, condition: torch.Tensor) -> torch.Tensor:
        """Q-values (B, n_actions) of one-hot arrangements (B, slots * n_modules) under a computed `condition`."""
        return self.trunk(torch.relu(self.arm(arrangement) + condition))  # type: ignore[no-any-return]

    def forward(self, arrangement: torch.Tensor, weights: torch.Tensor, goals: torch.Tensor,
                task: torch.Tensor) -> torch.Tensor:
        return self.from_condition(arrangement, self.condition(weights, goals, task))
