"""How a policy designs, as data: a `PolicySpec` (which policy, which mode) and the default designers.

Torch-free, so the service can validate a registry version's mode without loading a learner.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Literal

from armforge.errors import PolicyError
from armforge.task import Task

DesignMode = Literal["greedy", "search"]
DESIGN_MODES: tuple[DesignMode, ...] = ("greedy", "search")
"""greedy: the policy's greedy rollout, verified by one reach check (fast; a DQN ignores the user's
weights). search: the policy guides a verified search under the user's weights
(armforge.designers.policy_search; never worse than the greedy rollout, which it verifies first)."""


@dataclass(frozen=True)
class PolicySpec:
    """Which trained policy designs and how: a shipped name or an artifact path, and the design mode."""

    policy: str | Path
    """A shipped policy name (`hebi-x-dqn`, see `shipped_policies`) or the path of a policy file (.pt)."""
    mode: DesignMode = "search"
    """How the policy designs: "search" (the default) or "greedy"."""

    def __post_init__(self) -> None:
        if not isinstance(self.policy, str | Path) or not str(self.policy):
            raise PolicyError(f"policy must be a shipped policy name or a file path (got {self.policy!r})")
        if self.mode not in DESIGN_MODES:
            raise PolicyError(f"mode must be one of {', '.join(DESIGN_MODES)} (got {self.mode!r})")


DEFAULT_DESIGNERS: Mapping[str, PolicySpec] = MappingProxyType({
    "hebi-x": PolicySpec("hebi-x-dqn"),
    "paper-mini": PolicySpec("paper-mini-dqn"),
})
"""The designer used when none is named, per catalog name: the shipped DQN guiding a verified search
(docs/BENCHMARKS.md: on hebi-x it reaches far more held-out goals than the greedy rollout); for a plain goal
`PLAIN_GOAL_DESIGNERS` takes over."""

PLAIN_GOAL_DESIGNERS: Mapping[str, PolicySpec] = MappingProxyType({
    "hebi-x": PolicySpec("hebi-x-hybrid"),
})
"""The designer for a plain goal (`plain_goal`), per catalog name, where it differs from `DEFAULT_DESIGNERS`: the
shipped hybrid guiding the same verified search. On hebi-x it finds cheaper arms than the DQN's guidance at every
weight setting of issue 14's grid (validation, docs/BENCHMARKS.md "The hybrid as the search's guide"); it does not
read tool axes, obstacles or payloads, and with any of them, or several goals, the DQN guides better."""

DEFAULT_CATALOG = "hebi-x"


def plain_goal(task: Task) -> bool:
    """One position goal (no tool axis, no orientation), no obstacles and no payload (any safety factor): where
    `PLAIN_GOAL_DESIGNERS` was measured to beat the default guide."""
    return len(task.goals) == 1 and task.position_only and not task.obstacles and task.payload_kg == 0


def default_designer(catalog: str | None = None, task: Task | None = None) -> PolicySpec:
    """The default designer of a catalog (by name; None: hebi-x) for `task` (None: for any task): the catalog's
    `PLAIN_GOAL_DESIGNERS` entry for a plain goal, else its `DEFAULT_DESIGNERS` entry. PolicyError when it has
    none."""
    name = DEFAULT_CATALOG if catalog is None else catalog
    spec = DEFAULT_DESIGNERS.get(name)
    if spec is None:
        raise PolicyError(f"no default designer for catalog {name!r} (defaults exist for "
                          f"{', '.join(DEFAULT_DESIGNERS)}); name a policy file")
    if task is not None and plain_goal(task):
        return PLAIN_GOAL_DESIGNERS.get(name, spec)
    return spec
