"""Policy-guided search: beam search over a learned Q-function, verified by the reach check.

The prior work [1] (Whitman et al., AAAI 2020) used its learned design value function as a search
heuristic. Here a trained policy's Q(s, a) (gamma = 1, per-step reward = minus the module's cost, +1 at
a reaching end-effector) scores a prefix s extended by module a as -cost(s) + Q(s, a): a prediction of
the finished arm's F. The beam keeps the `width` best-scored prefixes per depth; every finished arm met
on the way is a candidate. Candidates are then verified in order of predicted F with the shared reach
check, skipping those that `search.reach_excluded` proves cannot reach (no IK spent) and those no
cheaper than the best verified arm (they cannot beat it), up to `max_checks` reach checks. The greedy
rollout is verified first, so the result is never worse than the greedy designer's.

Works with any policy exposing `catalog`, `max_modules` and `q_values(arrangement, goal)` returning
either Q-values (n_modules,) with -inf on invalid modules (`armforge.dqn.DQNPolicy`) or a pair
(Q-values, link (extension m, twist rad)) for the continuous link (`armforge.hybrid.HybridPolicy`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from armforge.arrangement import Arrangement, Slot
from armforge.errors import ConfigError
from armforge.objective import Evaluation, Weights
from armforge.reach import validate_goal
from armforge.search import GoalLike, ReachCache, reach_excluded


@dataclass(frozen=True)
class BeamConfig:
    """Beam width and verification budget."""

    width: int = 4
    """Prefixes kept per depth (and children tried per prefix)."""
    max_checks: int = 6
    """Reach checks spent verifying candidates."""

    def __post_init__(self) -> None:
        if self.width < 1 or self.max_checks < 1:
            raise ConfigError("beam width and max_checks must be at least 1")


@dataclass
class PolicySearchResult:
    """The best verified design, with the search's effort."""

    evaluation: Evaluation
    candidates: int
    """Finished arms the beam produced."""
    checks: int
    """Reach checks run (each verified one candidate)."""
    ik_calls: int
    seconds: float

    @property
    def objective(self) -> float:
        return self.evaluation.objective


def _q_and_link(policy: Any, arrangement: Arrangement, goal: list[float]) -> tuple[np.ndarray, tuple[float, ...]]:
    out = policy.q_values(arrangement, goal)
    if isinstance(out, tuple):
        return np.asarray(out[0], dtype=float), tuple(float(v) for v in out[1])
    return np.asarray(out, dtype=float), ()


def _greedy(policy: Any, goal: list[float], max_modules: int, ends: np.ndarray) -> Arrangement | None:
    """The greedy rollout (highest Q each step, the last slot finishing the arm), or None if unfinished."""
    arrangement = Arrangement(policy.catalog, ())
    for _ in range(max_modules):
        q, link = _q_and_link(policy, arrangement, goal)
        if len(arrangement) == max_modules - 1 and np.any(np.isfinite(q) & ends):
            q = np.where(ends, q, -np.inf)
        if not np.any(np.isfinite(q)):
            return None
        k = int(np.argmax(q))
        module = policy.catalog.modules[k]
        arrangement = Arrangement(policy.catalog, (*arrangement.slots, Slot(k, link if module.variables else ())))
        if module.is_end_effector:
            return arrangement
    return None


def policy_search(policy: Any, goal: GoalLike, weights: Weights | None = None, *, cache: ReachCache,
                  config: BeamConfig | None = None) -> PolicySearchResult:
    """The best reach-verified arm a beam search over `policy`'s Q-values finds for `goal` (m)."""
    start = time.perf_counter()
    target = validate_goal(goal)
    goal_list = target.tolist()
    weights = weights or Weights()
    config = config or BeamConfig()
    catalog = policy.catalog
    max_modules = int(getattr(policy, "max_modules", catalog.max_modules))
    ends = np.array([m.is_end_effector for m in catalog.modules])
    ik_before = cache.ik_calls

    beam: list[tuple[float, Arrangement]] = [(0.0, Arrangement(catalog, ()))]
    candidates: dict[tuple[Slot, ...], tuple[float, Arrangement]] = {}
    for _ in range(max_modules):
        children: list[tuple[float, Arrangement]] = []
        for _, prefix in beam:
            q, link = _q_and_link(policy, prefix, goal_list)
            if len(prefix) == max_modules - 1 and np.any(np.isfinite(q) & ends):
                q = np.where(ends, q, -np.inf)  # the last slot must finish the arm
            prefix_cost = weights.cost(prefix)
            for k in np.argsort(-q)[: config.width]:
                if not np.isfinite(q[k]):
                    break
                module = catalog.modules[int(k)]
                slot = Slot(int(k), link if module.variables else ())
                child = Arrangement(catalog, (*prefix.slots, slot))
                score = float(q[k]) - prefix_cost
                if module.is_end_effector:
                    candidates.setdefault(child.slots, (score, child))
                else:
                    children.append((score, child))
        if not children:
            break
        children.sort(key=lambda t: -t[0])
        beam = children[: config.width]

    ranked = sorted(candidates.values(), key=lambda t: -t[0])
    greedy = _greedy(policy, goal_list, max_modules, ends)
    if greedy is not None:  # verified first, so the search is never worse than the greedy rollout
        ranked = [(math.inf, greedy), *(t for t in ranked if t[1].slots != greedy.slots)]
    if not ranked:
        raise ConfigError("the policy proposed no finished arm")
    best: tuple[float, Arrangement] | None = None
    checks = 0
    for _, arrangement in ranked:
        cost = weights.cost(arrangement)
        if best is not None and 1.0 - cost <= best[0]:
            continue
        if reach_excluded(arrangement, target, cache.tolerance_m):
            continue
        if checks >= config.max_checks:
            break
        checks += 1
        if cache.check(arrangement, target).reached:
            best = (1.0 - cost, arrangement)
    # Nothing verified: the cheapest candidate scores best (F = -cost for a miss).
    chosen = min((a for _, a in ranked), key=weights.cost) if best is None else best[1]
    evaluation = cache.evaluation(chosen, target, weights)
    return PolicySearchResult(evaluation, len(ranked), checks, cache.ik_calls - ik_before,
                              time.perf_counter() - start)
