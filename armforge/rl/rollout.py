"""The greedy rollout of a learned designer: from the empty arm, always append the best valid module.

Shared by every policy type (the DQN, the hybrid) and by policy-guided search. A policy only has to
give Q-values over the catalog's modules for an arrangement and a goal (`QPolicy`), -inf where a
module is not allowed (the masks come from `armforge.arrangement.allowed_next`, whose last free slot
takes only an end-effector, so the rollout ends finished whenever the policy has a valid module).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from armforge.arrangement import Arrangement, Slot
from armforge.catalog import Catalog
from armforge.objective import Weights, objective

Screen = Callable[[Arrangement], bool]
"""A sound test that an arrangement (complete or a prefix) can no longer reach its task."""

QValues = np.ndarray | tuple[np.ndarray, tuple[float, ...]]
"""Q-values (n_modules,) with -inf on invalid modules, or (those, the continuous link's values
(extension m, twist rad) the policy would give it)."""


@runtime_checkable
class QPolicy(Protocol):
    """What a rollout needs of a policy."""

    catalog: Catalog
    max_modules: int

    def q_values(self, arrangement: Arrangement, goal: Sequence[float]) -> QValues: ...


def q_and_link(policy: QPolicy, arrangement: Arrangement,
               goal: Sequence[float]) -> tuple[np.ndarray, tuple[float, ...]]:
    """(Q-values (n_modules,) float64, the link values the policy proposes, () when it proposes none)."""
    out = policy.q_values(arrangement, goal)
    if isinstance(out, tuple):
        return np.asarray(out[0], dtype=float), tuple(float(v) for v in out[1])
    return np.asarray(out, dtype=float), ()


def q_and_links(policy: QPolicy, arrangements: Sequence[Arrangement],
                goal: Sequence[float]) -> list[tuple[np.ndarray, tuple[float, ...]]]:
    """`q_and_link` of each arrangement: one batched forward pass where the policy has `q_and_links_batch` (the
    hybrid), one call per arrangement otherwise."""
    batch = getattr(policy, "q_and_links_batch", None)
    if batch is None or not arrangements:
        return [q_and_link(policy, a, goal) for a in arrangements]
    q, links = batch(arrangements, goal)
    return [(np.asarray(row, dtype=float), tuple(float(v) for v in link)) for row, link in zip(q, links, strict=True)]


def greedy_rollout(policy: QPolicy, goal: Sequence[float],
                   excluded: Screen | None = None) -> Arrangement:
    """The arrangement built by always taking the highest Q-value; it stops at an end-effector, or
    unfinished when no module is valid. A continuous module takes the values the policy proposes.

    `excluded` (e.g. `armforge.reach.bounds.prefix_screen`): a sound test that an arrangement can no
    longer reach the task. The rollout then takes the best module whose arrangement it does not exclude
    (the best one when it excludes every valid module), so the greedy designer never finishes an arm the
    bound proves short. Without it (or when it excludes nothing) the rollout is the plain argmax.
    """
    arrangement = Arrangement(policy.catalog, ())
    for _ in range(policy.max_modules):
        q, link = q_and_link(policy, arrangement, goal)
        if not np.any(np.isfinite(q)):
            break
        order = [int(k) for k in np.argsort(-q, kind="stable") if np.isfinite(q[k])]  # ties: argmax's order
        candidates = (_appended(policy.catalog, arrangement, k, link) for k in order)
        best = next(candidates)
        if excluded is not None and excluded(best):  # the argmax stays when the bound excludes every module
            best = next((c for c in candidates if not excluded(c)), best)
        arrangement = best
        if arrangement.modules[-1].is_end_effector:
            break
    return arrangement


def _appended(catalog: Catalog, arrangement: Arrangement, k: int, link: tuple[float, ...]) -> Arrangement:
    """`arrangement` with module `k` appended (a continuous module with the link values the policy proposes)."""
    return Arrangement(catalog, (*arrangement.slots, Slot(k, link if catalog.modules[k].variables else ())))


def rollout_objective(reached: bool, arrangement: Arrangement, weights: Weights) -> float:
    """F of a rollout's arm as the trainers' validations score it: `objective`, 1 less when the arm is unfinished
    (no end-effector: the environments' rule for an arm that filled up)."""
    return objective(reached, arrangement, weights) - (0.0 if arrangement.is_complete else 1.0)
