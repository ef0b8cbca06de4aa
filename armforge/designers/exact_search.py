"""Exact best-first search: the cheapest arrangement that reaches a task's goals in feasible poses, with its proof.

Because F = reach - cost with reach in {0, 1}, the best arrangement for a goal is the cheapest one
that reaches it, provided that its cost is below 1 + c_min (c_min: the cheapest complete arrangement,
which scores -c_min when it misses). Cost is a sum over modules (w_J per actuator + w_M * mass), so a
uniform-cost search over prefixes pops complete arrangements in non-decreasing cost. Each is checked
with the shared `ReachChecker` in that order; the first that reaches is optimal, and its proof is the
count of every earlier complete arrangement that was checked (and missed) or ruled out by a sound
geometric bound.

Sound reductions (each removes only arrangements that provably cannot beat the answer):

- `armforge.reach.bounds.reach_excluded`: the tool cannot come within the tolerance of the goal for any
  joint angles (the annulus about the first joint's fixed axis; exact with one joint).
- Prefix bound: the same test with every still-free slot allowed the longest module offset.
- Swept bound (`swept_excluded`, complete arms with two joints or more): the first two
  joints fix a surface. The third joint's origin (with two joints: the prefix's end or the tool) turns
  on a circle about the second joint's axis, and that circle about the first axis; for each angle of
  the second joint the closest and farthest the point comes to the goal over the first joint's angle are
  distances in the (radius, height) half-plane. They change by at most the circle's radius per radian,
  so sampling the circle and refining only the intervals that could still come close proves a miss
  (exact for two joints up to the sampling slack; the annulus test of the chain after the third joint
  then bounds the rest as above). On paper-mini most reach checks had been two-joint arms that miss.
- Budget (only with `max_cost`, the cost of an arm known or expected to reach): a prefix may add only
  modules within the remaining budget, so its free reach is at most the end-effector's offset plus the
  budget times the best offset per unit of cost of the other modules (`_budget_reach_m`).
- Axis bounds (complete arrangements, goals with a tool axis or an orientation): `bounds.cone_excluded`,
  the tool axis cannot turn within the tolerance of the required axis at all (each joint axis keeps a
  fixed angle to the one before); `bounds.wrist_excluded`, the last joint's origin is rigid in the tool
  frame, so in a pose that meets the goal it lies in a ball about a point behind the goal along the
  required axis, which the chain before it must reach (the same annulus test). They remove arms that
  put the tool on the goal but cannot point it, before any IK.
- Twins searched lazily: a discrete module with the same group, output frame, geometry and interfaces
  as a strictly cheaper one (or an equally cheap one earlier in the catalog) is a twin of it. Whether
  any pose comes within tolerance depends on the kinematics alone, so the search runs over the
  cheapest twins; but feasibility does not (a dearer twin is heavier and may be stronger: X5-9 against
  X5-1), so when a complete arrangement comes within tolerance in no feasible pose, its twin variants
  (each slot replaced by its twins) enter the queue at their own cost, which is never below the
  arrangement's. Uniform-cost order, and with it the proof, is unchanged; only twins that can matter
  are checked.

Tasks: an arrangement answers a task when it reaches every goal (each in its own feasible pose); the
bounds above are applied to every goal's position, and a prefix or an arm is excluded when any goal is
excluded (so the arm must reach the farthest goal). An orientation requirement prunes complete arms by
the axis bound; an obstacle only removes poses, so it prunes nothing before IK: arms that pass the
bounds are checked goal by goal, the goal missed most often so far first, stopping at the first goal
missed (`_first_miss`). With several goals, the optimum is the cheapest arm meeting them all
(`objective.preference`); below the cost cap it is also the one of highest F among them.

Feasibility only removes poses, so the geometric bounds stay sound. "Proof" means: relative to the
reach check used (FK-verified IK with seeded restarts, then the feasibility of the pose; it never
reports a false reach but may miss a reachable goal), and within `max_checks` / `max_expansions`
(when a limit stops the search first, `proven` is False and the result says so).

Catalogs with a continuous link: the discrete search runs over the discrete modules (the presets), and
`refine_continuous` then optimises (extension, twist) of every link with CMA-ES per topology, on the
optimum's topology and the nearest cheaper misses: a strong reference, not a proof.
"""

from __future__ import annotations

import heapq
import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import cma
import numpy as np

from armforge.arrangement import Arrangement, Slot, allowed_next, follows_rules
from armforge.catalog import Catalog, Module
from armforge.errors import ConfigError
from armforge.goal import Goal
from armforge.kinematics import frames, output_origin, pose
from armforge.objective import DEFAULT_WEIGHTS, Weights
from armforge.reach import Evaluation, ReachCache, ReachResult, evaluate
from armforge.reach.bounds import EPS_M, annulus_excluded, axial, cone_excluded, wrist_excluded
from armforge.task import Task


def module_cost(module: Module, weights: Weights, values: Sequence[float] = ()) -> float:
    """This module's share of w_J * N_J + w_M * M (a continuous module without values: its lightest)."""
    if module.variables and not values:
        values = tuple(low for low, _ in module.variable_bounds)
    return (weights.joints if module.is_actuator else 0.0) + weights.mass * module.mass_for(values)


def twins(a: Module, b: Module) -> bool:
    """True when two discrete modules have identical kinematics, geometry and interfaces (mass and
    torque rating may differ): the same group, output frame (so the same joint, for actuators),
    housing radius and connection interfaces."""
    return (not a.variables and not b.variables and a.group == b.group and output_origin(a) == output_origin(b)
            and a.radius_m == b.radius_m and a.inputs == b.inputs and a.output == b.output)


def dominated_modules(catalog: Catalog, weights: Weights) -> dict[int, int]:
    """{dominated index: dominating index}: each discrete module with a cheaper twin (`twins`).

    The dearer twin reaches exactly the positions the cheaper one does; it can matter only for
    feasibility (its mass and torque rating differ), which is why exact search tries it lazily.
    """
    out: dict[int, int] = {}
    for i, a in enumerate(catalog.modules):
        if a.variables:
            continue
        for j, b in enumerate(catalog.modules):
            if j == i or not twins(a, b):
                continue
            ca, cb = module_cost(a, weights), module_cost(b, weights)
            if cb < ca or (cb == ca and j < i):
                out[i] = j
                break
    return out


def cheapest_twins(catalog: Catalog, weights: Weights) -> dict[int, int]:
    """{dominated index: the cheapest index of its twin class} (following dominance chains)."""
    dominated = dominated_modules(catalog, weights)
    out = {}
    for i in dominated:
        j = i
        while j in dominated:
            j = dominated[j]
        out[i] = j
    return out


def twin_variants(indices: Sequence[int], dearer: dict[int, list[int]]) -> list[tuple[int, ...]]:
    """Every arrangement (module indices) made from `indices` by replacing slots with dearer twins."""
    options = [[i, *dearer.get(i, [])] for i in indices]
    return [v for v in itertools.product(*options) if v != tuple(indices)]


# ------------------------------------------------------------------------------------------- search
@dataclass(frozen=True)
class ExactConfig:
    """Limits and options of the exact search."""

    max_checks: int = 20_000
    """Reach checks before the search stops without a proof."""
    max_expansions: int = 60_000
    """Prefixes popped from the queue before the search stops without a proof. On hebi-x (13 usable
    modules, cheap light brackets) a proof can need 50k-400k expansions (5-15 s, and ~10 nodes queued
    per expansion, about 0.5 KB each); 60k keeps one goal near 5 s and 300 MB."""
    max_seconds: float | None = None
    """Wall time the discrete search may take before it stops without a proof (None: no limit). A time
    limit makes a proof depend on the machine's speed and load: report it with the load average."""
    prune: bool = True
    """Apply the geometric bounds (False: check every arrangement in cost order, a brute force that tests
    use to show the bounds sound)."""
    refine: bool = True
    """Optimise continuous link variables with CMA-ES when the catalog has a continuous link."""
    refine_topologies: int = 3
    """Topologies refined: the discrete optimum's and the cheaper misses nearest the goal."""
    refine_evaluations: int = 120
    """CMA-ES objective evaluations (each one reach check) per topology."""

    def __post_init__(self) -> None:
        for name in ("max_checks", "max_expansions", "refine_evaluations"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be at least 1")
        if self.refine_topologies < 0:
            raise ConfigError("refine_topologies must not be negative")
        if self.max_seconds is not None and not self.max_seconds > 0:
            raise ConfigError("max_seconds must be positive (or None: no limit)")


@dataclass
class SearchResult:
    """The best design found and how it was proven. `evaluation` is FK-verified by the reach check."""

    evaluation: Evaluation
    proven: bool
    """True when every complete arrangement cheaper than the discrete answer was checked or excluded."""
    discrete_objective: float
    """F of the best discrete (preset-only) arrangement; `evaluation.objective` adds the refinement."""
    checked: int
    """Complete arrangements whose reach was checked before the answer (all missed)."""
    excluded: int
    """Complete arrangements cheaper than the answer ruled out by a bound (reach or axis)."""
    prefixes_excluded: int
    """Prefixes dropped by the prefix bound (each stands for every completion of it)."""
    expansions: int
    ik_calls: int
    """IK calls spent, search and refinement together."""
    seconds: float
    dominated: list[str] = field(default_factory=list)
    """Modules searched only as twins of a cheaper one (see the module docstring)."""
    twin_variants: int = 0
    """Twin variants queued because their cheaper sibling came within tolerance in no feasible pose."""
    refined: bool = False
    """True when CMA-ES found a continuous design better than the discrete answer."""
    excluded_by_axis: int = 0
    """Of `excluded`, those ruled out by the axis bound alone (goals with a tool axis or orientation)."""

    @property
    def objective(self) -> float:
        return self.evaluation.objective

    def proof(self) -> dict[str, Any]:
        """The proof as JSON-ready counts."""
        return {"proven": self.proven, "cheaper_checked": self.checked, "cheaper_excluded": self.excluded,
                "cheaper_excluded_by_axis": self.excluded_by_axis,
                "prefixes_excluded": self.prefixes_excluded, "expansions": self.expansions,
                "dominated_modules": list(self.dominated), "twin_variants": self.twin_variants}


class _Node:
    """A prefix with what the bounds need of its geometry at zero joint angles (built incrementally).

    Before the first joint, `end` is the output's world frame; from the first joint on, every frame and
    point is expressed in the first joint's frame (its z is the fixed first axis).
    """

    __slots__ = ("indices", "end", "has_joint", "goal_rz", "anchor_rz", "last_joint", "segments_sum_m",
                 "segments_max_m", "second", "third", "tail_sum_m", "tail_max_m")

    def __init__(self, indices: tuple[int, ...], end: np.ndarray, has_joint: bool = False,
                 goal_rz: tuple[tuple[float, float], ...] = (), anchor_rz: tuple[float, float] | None = None,
                 last_joint: np.ndarray | None = None, segments_sum_m: float = 0.0,
                 segments_max_m: float = 0.0, second: np.ndarray | None = None, third: np.ndarray | None = None,
                 tail_sum_m: float = 0.0, tail_max_m: float = 0.0) -> None:
        self.indices = indices
        self.end = end
        self.has_joint = has_joint
        self.goal_rz = goal_rz
        """Every goal's (radius, height) about the first joint's axis, m."""
        self.anchor_rz = anchor_rz
        """(radius, height) of the second joint's origin about the first axis (None before it)."""
        self.last_joint = last_joint
        """Origin (3,) of the latest joint after the first."""
        self.segments_sum_m = segments_sum_m
        self.segments_max_m = segments_max_m
        """Sum and longest of the rigid joint-to-joint segments from the second joint on."""
        self.second = second
        """The second joint's frame (4x4; its z is the axis) at zero angles (None before it)."""
        self.third = third
        """The third joint's origin (3,) (None before it)."""
        self.tail_sum_m = tail_sum_m
        self.tail_max_m = tail_max_m
        """Sum and longest of the joint-to-joint segments from the third joint on."""

    def renamed(self, indices: tuple[int, ...]) -> _Node:
        """This node with other module indices of identical kinematics (a twin variant)."""
        return self._with(indices, self.end)

    def _with(self, indices: tuple[int, ...], end: np.ndarray) -> _Node:
        return _Node(indices, end, self.has_joint, self.goal_rz, self.anchor_rz, self.last_joint,
                     self.segments_sum_m, self.segments_max_m, self.second, self.third, self.tail_sum_m,
                     self.tail_max_m)

    def excluded(self, tolerance_m: float, free_reach_m: float = 0.0) -> bool:
        """True when no completion with at most `free_reach_m` more length can reach some goal."""
        if not self.has_joint:
            return False
        if self.anchor_rz is None or self.last_joint is None:
            anchor = (math.hypot(self.end[0, 3], self.end[1, 3]), float(self.end[2, 3]))
            return any(annulus_excluded(g, anchor, free_reach_m, 0.0, tolerance_m) for g in self.goal_rz)
        tail = float(np.linalg.norm(self.end[:3, 3] - self.last_joint))
        total, longest = self.segments_sum_m + tail, max(self.segments_max_m, tail)
        inner = max(0.0, 2.0 * longest - total - free_reach_m)
        return any(annulus_excluded(g, self.anchor_rz, total + free_reach_m, inner, tolerance_m)
                   for g in self.goal_rz)

    def swept_excluded(self, tolerance_m: float, free_reach_m: float = 0.0) -> bool:
        """True when the swept bound (module docstring) proves that no completion with at most
        `free_reach_m` more length reaches some goal. False before the second joint."""
        if self.second is None or self.last_joint is None:
            return False
        end = self.end[:3, 3]
        if self.third is None:
            point, outer, inner = end, free_reach_m, 0.0
        else:
            tail = float(np.linalg.norm(end - self.last_joint))
            total, longest = self.tail_sum_m + tail, max(self.tail_max_m, tail)
            point, outer, inner = self.third, total + free_reach_m, max(0.0, 2.0 * longest - total - free_reach_m)
        return any(swept_excluded(self.second, point, g, outer, inner, tolerance_m) for g in self.goal_rz)

    def extend(self, index: int, module: Module, transform: np.ndarray, goals: Sequence[np.ndarray]) -> _Node:
        """This prefix with one more module (`transform`: its output frame in its input frame)."""
        end = self.end @ transform  # a revolute joint at zero angle adds no rotation
        indices = (*self.indices, index)
        if not module.is_actuator:
            return self._with(indices, end)
        if not self.has_joint:
            return _Node(indices, np.eye(4), True, tuple(axial(end, g) for g in goals))
        origin = end[:3, 3]
        if self.anchor_rz is None or self.last_joint is None:
            return _Node(indices, end, True, self.goal_rz, (math.hypot(origin[0], origin[1]), float(origin[2])),
                         origin, second=end)
        segment = float(np.linalg.norm(origin - self.last_joint))
        if self.third is None:
            third, tail_sum, tail_max = origin, 0.0, 0.0
        else:
            third, tail_sum, tail_max = self.third, self.tail_sum_m + segment, max(self.tail_max_m, segment)
        return _Node(indices, end, True, self.goal_rz, self.anchor_rz, origin, self.segments_sum_m + segment,
                     max(self.segments_max_m, segment), self.second, third, tail_sum, tail_max)


def node_of(arrangement: Arrangement, goals: Sequence[np.ndarray]) -> _Node:
    """The search's node for `arrangement` (module by module, as the search builds it), for goals (3,) m."""
    node = _Node((), np.eye(4))
    for slot, module in zip(arrangement.slots, arrangement.modules, strict=True):
        node = node.extend(slot.index, module, pose(*output_origin(module, slot.values)), goals)
    return node


def bounds_exclude(arrangement: Arrangement, task: Task) -> bool:
    """True when one of exact search's sound bounds proves that the complete `arrangement` misses a goal of
    `task` (its position: the annulus and swept bounds; its tool axis: the axis bounds), without IK."""
    tolerance = task.tolerance_m
    node = node_of(arrangement, [g.array for g in task.goals])
    if node.excluded(tolerance) or node.swept_excluded(tolerance):
        return True
    axis_goals = [g for g in task.goals if g.required_axis is not None]
    return bool(axis_goals) and _axis_excluded(arrangement, axis_goals, tolerance)


SWEPT_SAMPLES = 64
"""Samples of the second joint's angle at the swept bound's first level."""
SWEPT_SPLIT = 8
"""Each interval that could still come close is split this many times per level."""
SWEPT_LEVELS = 5
"""Levels of refinement (64 * 8^4 intervals at most, a final slack of radius * 1.2e-5 m)."""
SWEPT_MAX_INTERVALS = 4096
"""Intervals refined at once before the bound gives up (keeps the arm: sound, only less tight)."""


def swept_excluded(second: np.ndarray, point: np.ndarray, goal_rz: tuple[float, float], outer_m: float,
                   inner_m: float, tolerance_m: float) -> bool:
    """True when `point` (3,), turned by any angle about the second joint's axis and then about the first
    (z), stays more than `outer_m + tolerance_m` from the goal, or always within `inner_m - tolerance_m` of
    it (a proof). Frames and points in the first joint's frame at zero angles; goal as (radius, height), m.

    For one angle of the second joint, the closest and farthest the point comes to the goal over the first
    joint's angle are hypot(r -/+ r_goal, z - z_goal); both change by at most the circle's radius per
    radian of the second joint, so a sample's value bounds its whole interval.
    """
    origin, axis = second[:3, 3], second[:3, 2]
    offset = point - origin
    centre = origin + axis * float(axis @ offset)
    u = point - centre
    v = np.cross(axis, u)
    radius = float(np.linalg.norm(u))
    r_goal, z_goal = goal_rz
    far = outer_m + tolerance_m + EPS_M
    near = inner_m - tolerance_m - EPS_M

    def closest(angles: np.ndarray) -> np.ndarray:
        p = centre[:, None] + np.cos(angles) * u[:, None] + np.sin(angles) * v[:, None]
        return np.hypot(np.hypot(p[0], p[1]) - r_goal, p[2] - z_goal)

    def negated_farthest(angles: np.ndarray) -> np.ndarray:
        p = centre[:, None] + np.cos(angles) * u[:, None] + np.sin(angles) * v[:, None]
        return -np.hypot(np.hypot(p[0], p[1]) + r_goal, p[2] - z_goal)

    if _lipschitz_min_at_least(closest, far, radius):
        return True
    return near > 0.0 and _lipschitz_min_at_least(negated_farthest, -near, radius)


def _lipschitz_min_at_least(values: Callable[[np.ndarray], np.ndarray], bound: float, lipschitz: float) -> bool:
    """True when `values` (a function of an angle in rad, at most `lipschitz` per rad) is provably at least
    `bound` on the whole circle, by sampling and refining the intervals whose sample does not decide."""
    half = math.pi / SWEPT_SAMPLES
    centres = (np.arange(SWEPT_SAMPLES) + 0.5) * (2.0 * half)
    steps = (2.0 * np.arange(SWEPT_SPLIT) + 1.0) / SWEPT_SPLIT - 1.0
    for level in range(SWEPT_LEVELS):
        f = values(centres)
        if bool((f < bound).any()):
            return False  # a sample itself comes close: no proof
        undecided = f - lipschitz * half < bound
        if not bool(undecided.any()):
            return True
        if level == SWEPT_LEVELS - 1 or int(undecided.sum()) * SWEPT_SPLIT > SWEPT_MAX_INTERVALS:
            return False
        centres = (centres[undecided][:, None] + half * steps[None, :]).ravel()
        half /= SWEPT_SPLIT
    return False


def exact_search(catalog: Catalog, goal: Task | Goal, weights: Weights = DEFAULT_WEIGHTS, *,
                 cache: ReachCache | None = None, config: ExactConfig | None = None,
                 rng: np.random.Generator | None = None,
                 screen: Callable[[Arrangement], bool] | None = None,
                 max_cost: float | None = None) -> SearchResult:
    """The cheapest arrangement of `catalog` that reaches every goal of the task feasibly, with its proof
    and IK calls.

    `goal`: a Task (a bare Goal: the one-goal task with the cache's tolerance). `cache`:
    default, a fresh one on the process's checker whose IK restarts draw from `rng` (seed 0 when
    None). `screen`: when given, a complete arrangement is reach-checked only if
    `screen(arrangement)` is True (a learned filter, armforge.designers.policy_search); the others are
    skipped without IK and the result is then no longer a proof (`proven` is False once anything was
    screened out). `max_cost`: only arms costing at most this are searched (e.g. the cost of an arm known to
    reach): a prefix is then also dropped when the reach its remaining budget can buy (`_budget_reach_m`)
    cannot bring it to some goal; when no arm within it reaches, the answer is the cheapest arm (a miss)
    and `proven` is False.
    """
    start = time.perf_counter()
    config = config or ExactConfig()
    deadline = None if config.max_seconds is None else start + config.max_seconds
    cache = cache or ReachCache(rng=rng if rng is not None else np.random.default_rng(0))
    task = cache.task(goal)
    targets = [g.array for g in task.goals]
    tolerance = task.tolerance_m
    ik_before = cache.ik_calls
    dominated = dominated_modules(catalog, weights)
    dearer: dict[int, list[int]] = {}
    for i, rep in sorted(cheapest_twins(catalog, weights).items()):
        dearer.setdefault(rep, []).append(i)
    queued_variants: set[tuple[int, ...]] = set()
    usable = np.array([not m.variables and i not in dominated for i, m in enumerate(catalog.modules)])
    costs = [module_cost(m, weights) for m in catalog.modules]
    transforms = [pose(*output_origin(m)) if usable[i] else np.eye(4) for i, m in enumerate(catalog.modules)]
    reach_per_slot = max(float(np.linalg.norm(transforms[i][:3, 3])) for i in np.flatnonzero(usable))
    actuators = [costs[i] for i in catalog.in_group("actuator") if usable[i]]
    ends = [costs[i] for i in catalog.in_group("end_effector") if usable[i]]
    cost_cap = 1.0 + min(actuators) + min(ends)
    budget_reach = None if max_cost is None else _budget_reach_m(catalog, costs, transforms, usable)

    root = _Node((), np.eye(4))
    queue: list[tuple[float, tuple[int, ...], _Node]] = [(0.0, (), root)]
    checked = excluded = by_axis = prefixes_excluded = expansions = screened = 0
    subtasks = cache.subtasks(task)
    goal_misses = [0] * len(subtasks)
    axis_goals = [g for g in task.goals if g.required_axis is not None]
    cheapest_miss: tuple[float, Arrangement] | None = None
    misses: list[tuple[float, float, Arrangement]] = []
    answer: Arrangement | None = None
    proven = True
    while queue:
        cost, _, node = heapq.heappop(queue)
        if cost >= cost_cap:
            break
        if max_cost is not None and cost > max_cost + 1e-12:
            proven = False
            break
        if node.indices and catalog.modules[node.indices[-1]].is_end_effector:
            arrangement = Arrangement(catalog, tuple(Slot(i) for i in node.indices))
            if cheapest_miss is None:
                cheapest_miss = (cost, arrangement)
            if config.prune and (node.excluded(tolerance) or node.swept_excluded(tolerance)):
                excluded += 1
                continue
            if config.prune and axis_goals and _axis_excluded(arrangement, axis_goals, tolerance):
                excluded += 1
                by_axis += 1
                continue
            if screen is not None and not screen(arrangement):
                screened += 1
                continue
            if checked >= config.max_checks or (deadline is not None and time.perf_counter() > deadline):
                proven = False
                break
            missed = _first_miss(cache, arrangement, subtasks, goal_misses)
            if missed is None:
                answer = arrangement
                break
            checked += 1
            misses.append((missed.position_error_m, cost, arrangement))
            if missed.position_reached and node.indices not in queued_variants:
                # Within tolerance but in no feasible pose: a heavier, stronger twin may hold it.
                for variant in twin_variants(node.indices, dearer):
                    if variant in queued_variants or not follows_rules(catalog, variant):
                        continue
                    queued_variants.add(variant)
                    heapq.heappush(queue, (sum(costs[i] for i in variant), variant, node.renamed(variant)))
            continue
        if expansions >= config.max_expansions or (
                deadline is not None and expansions % 64 == 0 and time.perf_counter() > deadline):
            proven = False
            break
        expansions += 1
        free = catalog.max_modules - len(node.indices) - 1
        for j in np.flatnonzero(allowed_next(catalog, node.indices) & usable):
            if max_cost is not None and cost + costs[j] > max_cost + 1e-12:
                continue
            child = node.extend(int(j), catalog.modules[j], transforms[j], targets)
            if config.prune and not catalog.modules[j].is_end_effector:
                free_reach = free * reach_per_slot
                if budget_reach is not None and max_cost is not None:
                    free_reach = min(free_reach, budget_reach(max_cost - cost - costs[j], free))
                if free_reach < 0.0 or child.excluded(tolerance, free_reach):
                    prefixes_excluded += 1
                    continue
            heapq.heappush(queue, (cost + costs[j], child.indices, child))

    if answer is None and max_cost is not None and max_cost < cost_cap:
        proven = False  # arms dearer than max_cost (and below the cap) were never searched
    if answer is None:
        # Nothing below the cap reaches (or a limit stopped us): the cheapest arrangement scores best.
        answer = cheapest_miss[1] if cheapest_miss is not None else _cheapest(catalog, costs, usable)
    best = evaluate(answer, task, weights, cache=cache)
    result_obj = SearchResult(
        evaluation=best, proven=proven and screened == 0, discrete_objective=best.objective, checked=checked,
        excluded=excluded, prefixes_excluded=prefixes_excluded, expansions=expansions, ik_calls=0, seconds=0.0,
        dominated=[catalog.modules[i].name for i in sorted(dominated)], twin_variants=len(queued_variants),
        excluded_by_axis=by_axis)
    link_index = catalog.continuous_link
    if config.refine and link_index is not None and config.refine_topologies > 0:
        nearest = [a for _, c, a in sorted(misses, key=lambda t: t[0]) if c < weights.cost(answer)
                   and any(m.group == "link" for m in a.modules)]
        topologies = [answer, *nearest][: config.refine_topologies]
        for topology in topologies:
            refined = refine_continuous(topology, task, weights, cache=cache, link_index=link_index,
                                        evaluations=config.refine_evaluations)
            if refined is not None and refined.objective > result_obj.evaluation.objective + 1e-12:
                result_obj.evaluation = refined
                result_obj.refined = True
    result_obj.ik_calls = cache.ik_calls - ik_before
    result_obj.seconds = time.perf_counter() - start
    return result_obj


def _budget_reach_m(catalog: Catalog, costs: Sequence[float], transforms: Sequence[np.ndarray],
                    usable: np.ndarray) -> Callable[[float, int], float]:
    """(budget, free slots) -> an upper bound (m) on how far modules costing at most `budget` in all, in at most
    that many slots and ending with an end-effector, can carry the tool beyond a prefix's end (-1: none fits).

    Each module adds at most its offset, and a non-end-effector at most offset / cost per unit of cost."""
    offsets = [float(np.linalg.norm(t[:3, 3])) for t in transforms]
    ends = [i for i in catalog.in_group("end_effector") if usable[i]]
    others = [i for i in np.flatnonzero(usable) if not catalog.modules[i].is_end_effector]
    min_end_cost, end_offset = min(costs[i] for i in ends), max(offsets[i] for i in ends)
    longest = max((offsets[i] for i in others), default=0.0)
    ratio = max((offsets[i] / costs[i] if costs[i] > 0 else math.inf for i in others), default=0.0)

    def reach(budget: float, slots: int) -> float:
        left = budget - min_end_cost
        if left < -1e-12 or slots < 1:
            return -1.0
        extra = max(0, slots - 1) * longest
        if math.isfinite(ratio):
            extra = min(extra, max(0.0, left) * ratio)
        return end_offset + extra

    return reach


def _first_miss(cache: ReachCache, arrangement: Arrangement, subtasks: Sequence[Task],
                goal_misses: list[int]) -> ReachResult | None:
    """The reach result of the first goal `arrangement` misses, or None when it meets every goal.

    The goals are checked one by one, those missed most often so far in this search first (ties in task
    order), and the count of the goal missed goes up: a miss is then found with fewer IK calls. Only the
    order of the checks changes, not which arm is the answer (it must meet every goal).
    """
    for k in sorted(range(len(subtasks)), key=lambda k: -goal_misses[k]):
        result = cache.check(arrangement, subtasks[k])
        if not result.reached:
            goal_misses[k] += 1
            return result
    return None


def _axis_excluded(arrangement: Arrangement, goals: Sequence[Goal], tolerance_m: float) -> bool:
    """True when the axis bound proves that `arrangement` meets some goal's tool axis in no pose at it."""
    world = frames(arrangement)
    joint_slots = [i for i, m in enumerate(arrangement.modules) if m.is_actuator]
    return any(cone_excluded(world, joint_slots, g) or wrist_excluded(world, joint_slots, g, tolerance_m)
               for g in goals)


def _cheapest(catalog: Catalog, costs: list[float], usable: np.ndarray) -> Arrangement:
    act = min((i for i in catalog.in_group("actuator") if usable[i]), key=lambda i: costs[i])
    end = min((i for i in catalog.in_group("end_effector") if usable[i]), key=lambda i: costs[i])
    return Arrangement.make(catalog, [Slot(act), Slot(end)])


# -------------------------------------------------------------------------------------- refinement
def refine_continuous(topology: Arrangement, goal: Task | Goal, weights: Weights, *, cache: ReachCache,
                      link_index: int, evaluations: int = 120, seed: int = 1) -> Evaluation | None:
    """The best design reaching every goal that CMA-ES finds with every link of `topology` made continuous,
    or None.

    Each link becomes catalog module `link_index` with its (extension m, twist rad) free within bounds,
    starting from the preset's values. CMA-ES minimises cost + (0 if reached else 1 + 10 * error_m), so
    any reaching design beats any miss. `evaluations` reach checks at most (cached repeats are free).
    """
    catalog = topology.catalog
    task = cache.task(goal)
    link = catalog.modules[link_index]
    positions = [i for i, m in enumerate(topology.modules) if m.group == "link"]
    if not positions:
        return None
    bounds = np.array(link.variable_bounds * len(positions))  # (2 * n_links, 2)
    low, span = bounds[:, 0], bounds[:, 1] - bounds[:, 0]
    start: list[float] = []
    for i in positions:
        m, s = topology.modules[i], topology.slots[i]
        start.extend(s.values if m.variables else (m.extension_m, m.twist_rad))
    x0 = np.clip((np.array(start) - low) / span, 0.0, 1.0)

    def build(x: np.ndarray) -> Arrangement:
        values = low + np.clip(x, 0.0, 1.0) * span
        slots = list(topology.slots)
        for k, i in enumerate(positions):
            slots[i] = Slot(link_index, (float(values[2 * k]), float(values[2 * k + 1])))
        return Arrangement(catalog, tuple(slots))

    def loss(x: np.ndarray) -> float:
        arrangement = build(x)
        result = cache.check_task(arrangement, task)
        return weights.cost(arrangement) + (0.0 if result.reached else 1.0 + 10.0 * result.position_error_m)

    best_x, best_loss = x0, loss(x0)
    options = {"bounds": [0.0, 1.0], "maxfevals": max(evaluations - 1, 1), "seed": seed, "verbose": -9,
               "popsize": 8}
    strategy = cma.CMAEvolutionStrategy(x0.tolist(), 0.15, options)
    while not strategy.stop():
        xs = strategy.ask()
        losses = [loss(np.asarray(x)) for x in xs]
        strategy.tell(xs, losses)
        k = int(np.argmin(losses))
        if losses[k] < best_loss:
            best_x, best_loss = np.asarray(xs[k]), losses[k]
    if best_loss >= 1.0:
        return None
    arrangement = build(best_x)
    arrangement.validate()
    return evaluate(arrangement, task, weights, cache=cache)
