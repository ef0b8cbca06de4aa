"""Policy-guided search: a learned Q-function proposes arms, the reach check verifies the cheapest first.

The prior work [1] (Whitman et al., AAAI 2020) used its learned design value function as a search
heuristic. Here a trained policy's Q(s, a) (gamma = 1, per-step reward = minus the module's cost, +1 at
a reaching end-effector) scores a prefix s extended by module a as -cost(s) + Q(s, a): a prediction of
the finished arm's F. The beam keeps the `width` best-scored prefixes per depth; every finished arm met
on the way is a candidate, and so is the greedy rollout.

Each candidate then proposes the arms derived from it (`proposals`):

- itself, and (with `shorten`) every shorter arm made of one of its prefixes and an end-effector,
  optionally after one more link: the learned arms are long, and a cheaper prefix often reaches;
- every module replaced by the cheapest module of identical kinematics under the USER's weights
  (`exact_search.cheapest_twins`: the same poses come within tolerance, at a lower cost).

A lighter twin may be too weak to hold the pose: when a verified proposal comes within tolerance but an
actuator's torque exceeds its rating, the same arm with each over-rated actuator replaced by the
cheapest twin rated for that torque is verified next (`stronger_twins`, up to `strengthen` times).

Proposals are verified cheapest first (by their cost under the user's weights, a continuous link
counted at its lightest). On a catalog with a continuous link, a proposal with links is first fitted
(`armforge.designers.link_fit`: the lightest link extensions and twists that numpy forward kinematics says
reach), and only a fit that reaches is verified. A proposal is skipped without IK when
`armforge.reach.bounds.reach_excluded` proves it cannot reach, and the loop stops as soon as no remaining proposal can
beat the best verified F (F <= 1 - cost), or when the IK, check or fit budget is spent. The greedy
rollout is verified first, so the result is never worse than the greedy designer's. Every reported
design is the reach check's evaluation of the returned arm, under the user's weights.

Tasks (several goals, a tool axis or an orientation, obstacles): a policy conditioned on the weights and
the task (`armforge.rl.dqn.BoundDQNPolicy`, bound by `armforge.designers.facade.bind_designer`; the
shipped hebi-x-dqn since issue 14) is asked once, for the whole task, and its reach estimate is the
task's. A policy that knows goal positions only is asked per goal: every goal's greedy rollout and beam
are candidates (and, for a goal with a tool axis, those for the wrist point behind it), and a proposal's
reach estimate is its smallest over the goals. With an orientation requirement every prefix is also
finished by a wrist (a bracket, then the end-effector: the tool turned across the last joint's axis).
Proposals with the joints the task is expected to need (`min_joints`) come first, then the likely ones,
each group cheapest first; links are fitted for every goal at once (`link_fit.fit_task`, the orientation
in the residual, the poses lifted above the floor) with more starts (`task_fit`) and a larger IK budget
(`task_max_ik_calls`), a fitted arm's check starts from the fit's poses (`fit_seeds`), a fit that repeats an
arm already checked is not checked again (`skip_repeated_fits`), checks stop at the first goal missed, and
once an arm meeting every goal is verified at most `task_fits_after_success` more fits look for a cheaper one.
An arm meeting every goal beats any that does not; with none, the arm of highest F (some goals met)
is the design. A one-goal, position-only task runs exactly as before.

Works with any policy exposing `catalog`, `max_modules` and `q_values(arrangement, goal)`
(`armforge.rl.rollout.QPolicy`): either Q-values (n_modules,) with -inf on invalid modules
(`armforge.rl.dqn.DQNPolicy`) or a pair (Q-values, link (extension m, twist rad)) for the continuous
link (`armforge.rl.hybrid.HybridPolicy`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from armforge.arrangement import Arrangement, Slot, allowed_next, follows_rules
from armforge.catalog import Catalog, link_mass_kg
from armforge.designers.exact_search import (
    ExactConfig,
    bounds_exclude,
    cheapest_twins,
    exact_search,
    module_cost,
    twins,
)
from armforge.designers.link_fit import FitConfig, fit_task
from armforge.errors import ConfigError
from armforge.goal import Goal
from armforge.kinematics import output_origin
from armforge.objective import DEFAULT_WEIGHTS, Weights, objective
from armforge.reach import Evaluation, ReachCache, ReachResult, evaluate, rating_nm, reach_excluded
from armforge.reach.blas import one_thread
from armforge.reach.task_result import TaskReach
from armforge.rl.rollout import QPolicy, greedy_rollout, q_and_link, q_and_links
from armforge.task import Task


@dataclass(frozen=True)
class BeamConfig:
    """Beam width, derived proposals and verification budget."""

    width: int = 4
    """Prefixes kept per depth (and children tried per prefix)."""
    max_checks: int = 8
    """Reach checks spent verifying proposals (the greedy rollout's included)."""
    max_ik_calls: int = 60
    """No new reach check starts once this many IK calls were spent (a miss costs up to ~40)."""
    shorten: bool = True
    """Also propose each candidate's prefixes finished by an end-effector (optionally after a link)."""
    cheapest_equivalents: bool = True
    """Replace modules by the cheapest module of identical kinematics under the user's weights."""
    fit_links: bool = True
    """On catalogs with a continuous link, fit link extensions/twists before verifying (link_fit)."""
    max_fits: int = 14
    """Numerical fits/screens per design (link fits, or joint-angle IK screens of discrete arms; each
    a few ms of numpy, its starts counted as IK calls)."""
    min_predicted_reach: float = 0.5
    """Discrete proposals whose learned reach prediction Q(prefix, end) + cost(end) is below this go
    after all the others (cheapest first among the predicted-to-reach ones)."""
    min_predicted_reach_fitted: float = 0.3
    """The same threshold for proposals whose links will be fitted (a fitted link reaches more than
    the preset the policy was trained on, so a lower estimate is enough)."""
    strengthen: int = 2
    """Times an arm that came within tolerance but over-loaded an actuator is retried with stronger twins."""
    fit: FitConfig = field(default_factory=lambda: FitConfig(starts=2, max_evaluations=40))
    """Effort of each link fit."""
    screened_uniform_cost: bool = True
    """On catalogs without a continuous link, replace the beam proposals by exact search's uniform-cost search
    (`_screened_uniform_cost`): within the cost of the policy's cheapest own arm the sound bounds keep
    (`screen_estimate`), optionally reach-checking only arms the policy predicts reach (`screen_threshold`).
    Measured on paper-mini (60 validation goals, 6935f58): 0 % below exact's optimum, 2.15 IK calls per
    design as exact, median CPU 0.036 s against exact's 0.27 s; the beam proposals were 11 % below."""
    screen_threshold: float | None = None
    """Predicted reach an arm needs to be reach-checked by the screened uniform-cost search (None: every arm
    the sound bounds keep is checked). Chosen on 60 validation goals (scripts/tune_screen.py, with
    screen_estimate): None 0 % gap to exact, 2.15 IK calls per design (exact's 2.15); 0.05 / 0.1 / 0.2 /
    0.5 lost the optimum on 1 / 4 / 9 / 11 of them and spent 2.35-5.4 IK calls: with exact search's
    swept bound, an arm the bounds keep nearly always reaches, and the screen skipped optima."""
    screen_max_checks: int = 60
    """Reach checks the screened uniform-cost search may spend before it settles."""
    screen_estimate: bool = True
    """Bound the screened uniform-cost search by the cost of the cheapest of the policy's own arms (greedy,
    beams, shortened) that the sound bounds keep and the screen passes; the search runs without the bound
    only when nothing within it reaches. On 60 validation goals: the same designs, median CPU per design
    0.211 -> 0.036 s (exact search 0.266 s; load 2.5-3.0)."""
    task_fit: FitConfig = field(default_factory=lambda: FitConfig(starts=4, max_evaluations=40, floor_margin_m=0.05))
    """Effort of each fit for a task with several goals or an orientation requirement (more starts: the
    fit with shared links and turned tools has more local minima; measured on the validation suites), and the
    floor margin its poses are lifted to (`FitConfig.floor_margin_m`): fitted arms were refused by the reach
    check for a link below the floor, directly or after a stronger twin. Measured on the validation suites
    (tool-down / pick-place 50 tasks, obstacle 100, alternated in one process, with `fit_seeds`): margin 0 /
    0.03 / 0.04 / 0.05 / 0.06 / 0.07 / 0.10 m gave obstacle mean F 0.7590 / 0.7579 / 0.7714 / **0.7742** / 0.7707
    / 0.7696 / 0.7598 (all 100 met but 0.03's 99; 4-5-joint arms 7 -> 1 at 0.05), median CPU +10 % at 0.05;
    tool-down 0.7468 either way, pick-place 0.7119 -> 0.7114. Tried and not kept: the same lift away from the
    obstacles (frame origins and link middles kept 0.03 / 0.05 / 0.08 m clear): F 0.7745 / 0.7750 / 0.7683."""
    task_max_fits: int = 24
    """`max_fits` for such a task."""
    wrist_offset_m: float = 0.12
    """For a goal with a tool axis (or an orientation), the policy is also asked for arms reaching this far
    back from the goal along the axis, where a wrist bracket and the gripper put the last joint (0: not
    asked). Measured on the validation suites (50 tasks each), this and the greedy arms' screen took the
    tasks met from 0.80 / 0.90 / 1.00 to 0.90 / 1.00 / 1.00 (tool-down / pick-place / obstacle)."""
    task_fits_after_success: int = 14
    """For such a task, fits still tried once an arm meeting every goal is verified (cheaper ones only)."""
    bracket_fits_after_success: int = 20
    """`task_fits_after_success` for a task whose proposals include the bracket-to-link swaps of `bracket_links`
    (several position goals): more of those swaps are fitted once an arm is verified. Measured on the
    validation obstacle suite (100 tasks, alternated in one process): 100 met either way, mean F 0.7449 (14)
    -> 0.7590 (20) -> 0.7602 (24), median CPU per design 200 -> 205 -> 222 ms; the other suites never use it."""
    bound_fewer_joints: int = 1
    """With a guide conditioned on the task (bound to it), a task with a tool axis or an orientation puts
    arms with this many joints fewer than `min_joints` first (its reach estimate knows the axis). Measured
    on the validation suites (50 tasks each): tool-down and pick-place both 50 met either way, mean F 0.681
    -> 0.747 and 0.673 -> 0.711, median CPU 142 -> 106 ms and 259 -> 216 ms; with the unconditioned guide
    one joint fewer had lost tasks (0.90 -> 0.70 and 1.00 -> 0.82 met), so it stays 0 for other policies."""
    task_max_ik_calls: int = 100
    """`max_ik_calls` (per goal) for a task with several goals or an orientation requirement. Measured on
    the validation suites (50 tasks each) with the conditioned guide: 60 met 50 / 50 / 48 tasks (tool-down /
    pick-place / obstacle), mean F 0.677 / 0.669 / 0.721; 100 met 50 / 50 / 49, F 0.681 / 0.673 / 0.727, at
    the same median CPU time per design."""
    bracket_links: bool = True
    """For a task of several position goals on a catalog with a continuous link, also propose every derived arm
    with one bracket replaced by a link to be fitted (`proposals`): on the obstacle suite the proven
    optima are often actuator-link-actuator arms that no shortened proposal has. Measured on the validation
    suites (50 tasks each, alternated in one process): obstacle 49 -> 50 met, mean F 0.727 -> 0.750,
    median CPU +8 %; for tool-axis tasks it lowered pick-place's F (0.711 -> 0.708), so those keep the
    brackets only."""

    skip_repeated_fits: bool = True
    """For a task with several goals or an orientation requirement, a fitted arm that repeats one already checked
    (the same modules, every link within 1 mm and 0.01 rad) is not checked again: fits of different proposals
    often converge to one arm, and its check would spend IK and a check to repeat the same refusal. Measured on
    the validation suites (tool-down / pick-place 50 tasks, obstacle 100, alternated in one process): obstacle
    mean F 0.7742 -> 0.7760 (100 met either way; `max_checks` 12 without the skip gave the same 0.7760), the
    other two the same designs."""
    fit_seeds: bool = True
    """For a task with several goals or an orientation requirement, a fitted (or screened) arm's reach check
    starts from the fit's pose for each goal, before its own starts (`ReachChecker.check`'s seeds). Measured on
    the validation suites (50 / 50 / 100 tasks, alternated in one process): tasks met the same, mean F 0.7469 ->
    0.7468 / 0.7108 -> 0.7119 / 0.7590 -> 0.7590 (tool-down / pick-place / obstacle), median CPU per design
    -10 % / -7 % / +2 %. One-goal position tasks keep their own starts."""

    def __post_init__(self) -> None:
        if self.width < 1 or self.max_checks < 1 or self.max_ik_calls < 1 or self.task_max_ik_calls < 1:
            raise ConfigError("beam width, max_checks, max_ik_calls and task_max_ik_calls must be at least 1")
        if self.max_fits < 0 or self.bound_fewer_joints < 0 or self.task_fits_after_success < 0 \
                or self.bracket_fits_after_success < 0:
            raise ConfigError("max_fits, bound_fewer_joints and the fits after success must not be negative")


@dataclass
class PolicySearchResult:
    """The best verified design, with the search's effort."""

    evaluation: Evaluation
    candidates: int
    """Finished arms the beam produced."""
    checks: int
    """Reach checks run (each verified one proposal)."""
    ik_calls: int
    """PyBullet IK calls of the reach checks plus the numerical IK starts of the fits and screens."""
    seconds: float
    proposals: int = 0
    """Arms derived from the candidates (shortened, cheapest equivalents)."""
    fits: int = 0
    """Link fits run."""

    @property
    def objective(self) -> float:
        return self.evaluation.objective


def beam_candidates(policy: Any, goal: list[float], weights: Weights, width: int) -> list[tuple[float, Arrangement]]:
    """Finished arms (predicted F, arm) met by a beam of `width` over the policy's Q-values, best first."""
    catalog = policy.catalog
    max_modules = int(getattr(policy, "max_modules", catalog.max_modules))
    beam: list[tuple[float, Arrangement]] = [(0.0, Arrangement(catalog, ()))]
    candidates: dict[tuple[Slot, ...], tuple[float, Arrangement]] = {}
    for _ in range(max_modules):
        children: list[tuple[float, Arrangement]] = []
        for (_, prefix), (q, link) in zip(beam, q_and_links(policy, [p for _, p in beam], goal), strict=True):
            prefix_cost = weights.cost(prefix)
            for k in np.argsort(-q)[:width]:
                if not np.isfinite(q[k]):
                    break
                module = catalog.modules[int(k)]
                child = Arrangement(catalog, (*prefix.slots, Slot(int(k), link if module.variables else ())))
                score = float(q[k]) - prefix_cost
                if module.is_end_effector:
                    candidates.setdefault(child.slots, (score, child))
                else:
                    children.append((score, child))
        if not children:
            break
        children.sort(key=lambda t: -t[0])
        beam = children[:width]
    return sorted(candidates.values(), key=lambda t: -t[0])


def stronger_twins(arrangement: Arrangement, result: ReachResult, task: Task, weights: Weights) -> Arrangement | None:
    """The arm with each actuator whose torque exceeded its rating replaced by a stronger twin, or None.

    Only for a result that came within tolerance and failed on torque: a twin has the same kinematics
    and geometry, so the same poses reach; each over-rated actuator becomes the cheapest twin rated for
    the torque it had to hold (times the safety factor), or the strongest twin when none is.
    """
    feasibility = result.feasibility
    if feasibility is None or feasibility.feasible or not (feasibility.reason or "").startswith("torque"):
        return None
    catalog = arrangement.catalog
    held = iter(zip(feasibility.torque_nm.values(), feasibility.torque_ratio.values(), strict=True))
    slots = list(arrangement.slots)
    changed = False
    for k, module in enumerate(arrangement.modules):
        if not module.is_actuator:
            continue
        torque, ratio = next(held)
        if ratio <= 1.0:
            continue
        stronger = [i for i, b in enumerate(catalog.modules) if twins(module, b) and rating_nm(b) > rating_nm(module)]
        if not stronger:
            continue
        need = abs(torque) * task.safety_factor
        enough = [i for i in stronger if rating_nm(catalog.modules[i]) >= need]
        pick = (min(enough, key=lambda i: (module_cost(catalog.modules[i], weights), i)) if enough
                else max(stronger, key=lambda i: (rating_nm(catalog.modules[i]), -i)))
        slots[k] = Slot(pick)
        changed = True
    return Arrangement(catalog, tuple(slots)) if changed else None


def _lighter_same_turn(catalog: Catalog, weights: Weights) -> dict[int, int]:
    """{index: the cheapest discrete module of the same group whose output frame turns the same way}.

    Not kinematically identical (offsets differ), so only for arms whose links are refitted and then
    verified: e.g. a heavy right bracket becomes the light right one, an X8 actuator an X5.
    """
    out = {}
    for i, a in enumerate(catalog.modules):
        if a.variables or a.group not in ("actuator", "bracket"):
            continue
        same = [j for j, b in enumerate(catalog.modules) if not b.variables and b.group == a.group
                and output_origin(b)[1] == output_origin(a)[1]]
        j = min(same, key=lambda k: (module_cost(catalog.modules[k], weights), k))
        if j != i:
            out[i] = j
    return out


def _wrist_brackets(catalog: Catalog, weights: Weights) -> list[int]:
    """The cheapest discrete bracket for each way a bracket turns its output (light right and left on hebi-x)."""
    by_turn: dict[tuple[float, ...], int] = {}
    for i in catalog.in_group("bracket"):
        module = catalog.modules[i]
        turn = tuple(output_origin(module)[1])
        if turn not in by_turn or (module_cost(module, weights), i) < (module_cost(catalog.modules[by_turn[turn]],
                                                                                   weights), by_turn[turn]):
            by_turn[turn] = i
    return sorted(by_turn.values())


def proposals(candidates: list[Arrangement], weights: Weights, *, shorten: bool,
              cheapest_equivalents: bool, max_modules: int, lighter_variants: bool = False,
              wrists: bool = False, bracket_links: bool = False) -> list[Arrangement]:
    """The arms derived from `candidates` (see the module docstring), deduplicated, in first-met order.

    wrists: also finish every prefix (and the whole arm before its end-effector) with a bracket and the
    end-effector, one per way a bracket turns (`_wrist_brackets`): a tool axis across the last joint's
    axis, which a goal with a tool axis or an orientation often needs and a position-trained policy
    rarely proposes.

    bracket_links (with lighter_variants, on a catalog with a continuous link): also every derived arm with
    one of its brackets replaced by a link (the cheapest preset, refitted): a fitted link's twist turns
    the next joint's axis where a bracket would, often lighter."""
    if not candidates:
        return []
    catalog = candidates[0].catalog
    swap = cheapest_twins(catalog, weights) if cheapest_equivalents else {}
    ends = [i for i in catalog.in_group("end_effector")]
    links = [i for i in catalog.in_group("link")]
    out: dict[tuple[Slot, ...], Arrangement] = {}

    def add(slots: list[Slot]) -> None:
        if cheapest_equivalents:  # a slot is a new Slot only where its module changes (Slots are values)
            slots = [s if s.index not in swap else Slot(swap[s.index], s.values) for s in slots]
        key = tuple(slots)
        if key not in out:
            out[key] = Arrangement(catalog, key)

    lighter = _lighter_same_turn(catalog, weights) if lighter_variants else {}
    brackets = _wrist_brackets(catalog, weights) if wrists else []

    presets = [k for k in links if not catalog.modules[k].variables]
    link_for_bracket = min(presets, key=lambda k: (module_cost(catalog.modules[k], weights), k)) \
        if lighter and presets and bracket_links else None

    def add_all(slots: list[Slot]) -> None:
        add(slots)
        if lighter:
            add([s if s.index not in lighter else Slot(lighter[s.index], s.values) for s in slots])
        if link_for_bracket is not None:  # a bracket's turn replaced by a fitted link's twist
            for k, slot in enumerate(slots):
                if catalog.modules[slot.index].group == "bracket":
                    swapped = [*slots[:k], Slot(link_for_bracket), *slots[k + 1:]]
                    if follows_rules(catalog, [s.index for s in swapped], max_modules):
                        add(swapped)

    for arm in candidates:
        add_all(list(arm.slots))
        if not shorten:
            continue
        body = list(arm.slots[:-1]) if arm.is_complete else list(arm.slots)
        for cut in range(1, len(body) + (1 if brackets else 0)):
            prefix = body[:cut]
            indices = [s.index for s in prefix]
            allowed = allowed_next(catalog, indices, max_modules)
            for b in brackets:
                if allowed[b] and len(prefix) + 2 <= max_modules:
                    after = allowed_next(catalog, [*indices, b], max_modules)
                    for e in ends:
                        if after[e]:
                            add_all([*prefix, Slot(b), Slot(e)])
            if cut == len(body):
                continue
            for e in ends:
                if allowed[e]:
                    add_all([*prefix, Slot(e)])
            if len(prefix) + 2 > max_modules:
                continue
            for k in links:
                if allowed[k] and not catalog.modules[k].variables:
                    after = allowed_next(catalog, [*indices, k], max_modules)
                    for e in ends:
                        if after[e]:
                            add_all([*prefix, Slot(k), Slot(e)])
    return list(out.values())


def lower_bound_cost(arrangement: Arrangement, weights: Weights, continuous_links: bool) -> float:
    """Cost under `weights`; with `continuous_links`, every link counted at its lightest extension."""
    if not continuous_links:
        return weights.cost(arrangement)
    lightest = weights.mass * link_mass_kg(0.0)
    return sum(lightest if m.group == "link" else module_cost(m, weights, s.values)
               for m, s in zip(arrangement.modules, arrangement.slots, strict=True))


def predicted_reach(policy: Any, arrangement: Arrangement, goal: list[float]) -> float:
    """The policy's estimate of reach (about 0..1) for a finished arm: Q(prefix, end) + the end's step cost.

    With gamma = 1 the end-effector's Q-value is its step reward (minus its cost under the weights the
    policy was trained for) plus the terminal reach reward.
    """
    q, _ = q_and_link(policy, Arrangement(arrangement.catalog, arrangement.slots[:-1]), goal)
    return _reach_from_q(policy, q, arrangement)


def _reach_from_q(policy: Any, q: np.ndarray, arrangement: Arrangement) -> float:
    """The reach estimate of a finished arm from the Q-values of its prefix (see `predicted_reach`)."""
    value = float(q[arrangement.slots[-1].index])
    if not np.isfinite(value):
        return 0.0
    trained = getattr(policy, "weights", None) or DEFAULT_WEIGHTS
    return value + module_cost(arrangement.modules[-1], trained)


def predicted_reaches(policy: Any, arrangements: list[Arrangement], goal: list[float]) -> list[float]:
    """`predicted_reach` of each finished arm: one batched forward pass where the policy has
    `q_values_batch` (the DQN), one call per arm otherwise."""
    batch = getattr(policy, "q_values_batch", None)
    if batch is None:
        return [predicted_reach(policy, a, goal) for a in arrangements]
    q = batch([Arrangement(a.catalog, a.slots[:-1]) for a in arrangements], goal)
    return [_reach_from_q(policy, row, a) for row, a in zip(q, arrangements, strict=True)]


def min_joints(task: Task) -> int:
    """The joints an arm is first expected to need for a task (a search order, not a bound): one fewer
    than the constraints of its most demanding goal (3 for a position, 5 with a tool axis, 6 with an
    orientation), as a structured arm (a turntable and parallel pitch joints) meets a tool axis with
    one joint fewer than it constrains."""
    constraints = max(3 + (3 if g.orientation is not None else 2 if g.tool_axis is not None else 0)
                      for g in task.goals)
    return constraints - 1


def task_predicted_reach(policy: Any, arrangements: list[Arrangement], goals: list[list[float]]) -> list[float]:
    """The policy's reach estimate of each finished arm for a task: the smallest over its goals (the
    policy knows positions only, so it scores each goal's position; `predicted_reaches`)."""
    per_goal = [predicted_reaches(policy, arrangements, g) for g in goals]
    return [min(values) for values in zip(*per_goal, strict=True)] if arrangements else []


def _bound_to_task(policy: Any) -> bool:
    """True for a conditioned policy bound to one design's task and weights (`armforge.rl.dqn.BoundDQNPolicy`:
    it has `user_weights`; its `weights` are the units of its Q-values)."""
    return getattr(policy, "user_weights", None) is not None


def _first_miss(reach: TaskReach) -> ReachResult | None:
    return next((r for r in reach.results if not r.reached), None)


def policy_search(policy: QPolicy, goal: Task | Goal, weights: Weights = DEFAULT_WEIGHTS, *, cache: ReachCache,
                  config: BeamConfig | None = None, rng: np.random.Generator | None = None) -> PolicySearchResult:
    """The best arm, verified to reach the task's goals in feasible poses, among the policy's proposals.

    `goal`: a Task (a bare Goal: the one-goal task with the cache's tolerance). With several goals the
    policy, which knows positions only, is asked per goal: every goal's greedy rollout and beam are
    candidates, a proposal's predicted reach is its smallest over the goals, links are fitted for all
    goals at once (`link_fit.fit_task`), and an arm meeting every goal is preferred to any that does
    not (`objective.preference`). The IK budget scales with the number of goals. OpenBLAS runs on one
    thread meanwhile (`armforge.reach.blas.one_thread`: its small systems cost ~1000x more on its pool).
    """
    with one_thread():
        return _policy_search(policy, goal, weights, cache=cache, config=config, rng=rng)


def _policy_search(policy: QPolicy, goal: Task | Goal, weights: Weights, *, cache: ReachCache,
                   config: BeamConfig | None, rng: np.random.Generator | None) -> PolicySearchResult:
    start = time.perf_counter()
    task = cache.task(goal)
    targets = [g.array for g in task.goals]
    goal_lists = [t.tolist() for t in targets]
    n_goals = len(task.goals)
    config = config or BeamConfig()
    rng = rng if rng is not None else np.random.default_rng(0)
    catalog = policy.catalog
    max_modules = int(getattr(policy, "max_modules", catalog.max_modules))
    ik_before = cache.ik_calls
    tolerance = task.tolerance_m

    greedy_arms: list[Arrangement] = []
    beams: list[Arrangement] = []
    bound_to_task = _bound_to_task(policy)
    if bound_to_task:
        # A policy bound to the task and the weights (it reads neither the goal argument nor a wrist
        # point): one beam and one greedy rollout for the whole task; its greedy arm is the greedy designer's.
        bound: Any = policy
        beams += [a for _, a in beam_candidates(bound, goal_lists[0], bound.weights, config.width)]
        rollout = greedy_rollout(bound, goal_lists[0])
        if rollout.is_complete:
            greedy_arms.append(rollout)
    else:
        for goal_list in goal_lists:
            beams += [a for _, a in beam_candidates(policy, goal_list, weights, config.width)]
            rollout = greedy_rollout(policy, goal_list)
            if rollout.is_complete and all(rollout.slots != g.slots for g in greedy_arms):
                greedy_arms.append(rollout)
    goal_beams = list(beams)  # the beams for the goals themselves, before the wrist points'
    if not bound_to_task:
        for goal in task.goals:  # where the wrist must be: back from the goal along the required tool axis
            axis = goal.required_axis
            if axis is not None and config.wrist_offset_m > 0:
                wrist = (goal.array - config.wrist_offset_m * axis).tolist()
                beams += [a for _, a in beam_candidates(policy, wrist, weights, config.width)]
                beams.append(greedy_rollout(policy, wrist))
    ranked = list(greedy_arms)
    for a in beams:
        if all(a.slots != r.slots for r in ranked):
            ranked.append(a)
    if not ranked:
        raise ConfigError("the policy proposed no finished arm")
    continuous = config.fit_links and catalog.continuous_link is not None
    if config.screened_uniform_cost and catalog.continuous_link is None:
        return _screened_uniform_cost(policy, task, weights, cache=cache, config=config, greedy_arms=greedy_arms,
                                      goal_beams=goal_beams, candidates=len(ranked), start=start)
    bracket_links = config.bracket_links and task.position_only and n_goals > 1
    derived = proposals(ranked, weights, shorten=config.shorten, cheapest_equivalents=config.cheapest_equivalents,
                        max_modules=max_modules, lighter_variants=continuous, wrists=not task.position_only,
                        bracket_links=bracket_links)
    estimates = dict(zip((a.slots for a in derived), task_predicted_reach(policy, derived, goal_lists), strict=True))

    def reach_estimate(a: Arrangement) -> float:
        return estimates[a.slots]

    simple = n_goals == 1 and task.position_only
    needed = min_joints(task)
    if bound_to_task and not task.position_only:
        needed -= config.bound_fewer_joints

    def rank(a: Arrangement) -> tuple[float, ...]:
        # Fitted proposals are screened by their fit (no IK); discrete ones by the learned reach estimate.
        fitted = continuous and any(m.group == "link" for m in a.modules)
        threshold = config.min_predicted_reach_fitted if fitted else config.min_predicted_reach
        likely = reach_estimate(a) >= threshold
        if simple:
            return (0 if likely else 1, lower_bound_cost(a, weights, continuous))
        return (0 if a.n_joints >= needed else 1, 0 if likely else 1, lower_bound_cost(a, weights, continuous))

    order = sorted(derived, key=rank)
    first = set(id(g) for g in greedy_arms)
    # The greedy rollouts are verified first, so the search is never worse than the greedy designer.
    order = greedy_arms + [a for a in order if all(a.slots != g.slots for g in greedy_arms)]

    def excluded(a: Arrangement) -> bool:
        return any(reach_excluded(a, t, tolerance) for t in targets)

    best: tuple[float, Arrangement] | None = None  # the best arm meeting every goal: (F, arm)
    partial: tuple[float, Arrangement] | None = None  # with several goals: the best other arm by (a lower bound on) F
    checks = fits = screen_ik = fits_at_success = 0
    max_ik = (config.max_ik_calls if simple else config.task_max_ik_calls) * n_goals
    fit_config, max_fits = (config.fit, config.max_fits) if simple else (config.task_fit, config.task_max_fits)
    fits_after_success = config.bracket_fits_after_success if bracket_links and continuous \
        else config.task_fits_after_success
    checked: list[Arrangement] = []  # fitted arms checked (a task's), for `skip_repeated_fits`
    for arrangement in order:
        if best is not None and 1.0 - lower_bound_cost(arrangement, weights, continuous) <= best[0] + 1e-12:
            continue  # cannot beat the best verified arm
        if checks >= config.max_checks or cache.ik_calls - ik_before + screen_ik >= max_ik:
            break
        proposal = arrangement
        seeds: tuple[np.ndarray, ...] = ()
        if id(arrangement) in first and not simple:
            # A greedy arm's oriented or multi-goal miss costs the reach check every restart (~90 IK
            # calls): a numerical screen of its joint angles (its links kept) comes first, which leaves
            # that budget to the fitted proposals.
            screened = fit_task(arrangement, task, rng=rng, config=fit_config, free_links=False)
            screen_ik += screened.starts
            if screened.arrangement is None:
                continue
            seeds = screened.joint_angles
        elif id(arrangement) not in first:
            if not continuous and excluded(arrangement):  # a fitted arm meets the bound after its fit
                continue
            if fits >= max_fits:
                continue
            if not simple and best is not None and fits - fits_at_success >= fits_after_success:
                break
            free = continuous and any(m.group == "link" for m in arrangement.modules)
            fits += 1
            fitted = fit_task(arrangement, task, rng=rng, config=fit_config, free_links=free)
            screen_ik += fitted.starts
            if fitted.arrangement is None:
                continue
            proposal = fitted.arrangement
            seeds = fitted.joint_angles
            if best is not None and 1.0 - weights.cost(proposal) <= best[0]:
                continue
            if not simple and config.skip_repeated_fits:
                if any(_same_arm(proposal, c) for c in checked):
                    continue
                checked.append(proposal)
        if excluded(proposal):
            continue
        if simple or not config.fit_seeds:
            seeds = ()
        checks += 1
        result = cache.check_task(proposal, task, until_miss=True, seeds=seeds)
        for _ in range(config.strengthen):  # within tolerance, but an actuator too weak: a stronger twin
            miss = _first_miss(result)
            stronger = None if miss is None else stronger_twins(proposal, miss, task, weights)
            if stronger is None or (best is not None and 1.0 - weights.cost(stronger) <= best[0]) \
                    or checks >= config.max_checks:
                break
            proposal = stronger  # the same kinematics: the fit's poses still reach
            checks += 1
            result = cache.check_task(proposal, task, until_miss=True, seeds=seeds)
        if result.reached:
            f = 1.0 - weights.cost(proposal)
            if best is None:
                fits_at_success = fits
            if best is None or f > best[0]:
                best = (f, proposal)
        elif n_goals > 1 and result.goals_reached:
            f = objective(result.reach_fraction, proposal, weights)
            if partial is None or f > partial[0]:
                partial = (f, proposal)
    if best is not None:
        chosen = best[1]
    else:
        # Nothing verified: the cheapest candidate scores best (F = -cost for a miss), unless an arm
        # met some of the goals and scores better.
        chosen = min(ranked, key=weights.cost)
        if partial is not None and partial[0] > -weights.cost(chosen):
            chosen = partial[1]
    evaluation = evaluate(chosen, task, weights, cache=cache)
    return PolicySearchResult(evaluation, len(ranked), checks, cache.ik_calls - ik_before + screen_ik,
                              time.perf_counter() - start, len(derived), fits)


def _same_arm(a: Arrangement, b: Arrangement, extension_m: float = 1e-3, twist_rad: float = 1e-2) -> bool:
    """The same modules, and every design variable within `extension_m` (extensions) or `twist_rad` (twists,
    wrapped)."""
    if [s.index for s in a.slots] != [s.index for s in b.slots]:
        return False
    for sa, sb in zip(a.slots, b.slots, strict=True):
        for k, (u, v) in enumerate(zip(sa.values, sb.values, strict=True)):
            diff = abs(u - v) if k == 0 else abs((u - v + np.pi) % (2 * np.pi) - np.pi)
            if diff > (extension_m if k == 0 else twist_rad):
                return False
    return True


def _screened_uniform_cost(policy: QPolicy, task: Task, weights: Weights, *, cache: ReachCache,
                           config: BeamConfig, greedy_arms: list[Arrangement], goal_beams: list[Arrangement],
                           candidates: int, start: float) -> PolicySearchResult:
    """The cheapest arm the reach check confirms among those the policy predicts to reach, found by a
    uniform-cost search (exact_search with the policy as a screen) bounded by the policy's own proposals.

    The policy's arms (its greedy rollouts and beams, shortened, with cheapest twins) that the sound
    bounds keep and the screen passes give an estimate of the optimum's cost; the search first runs within
    that cost (its prefixes limited to the reach the remaining budget can buy, `exact_search`'s
    `max_cost`), and only when nothing there reaches, without it. The greedy arms are verified last, when
    neither search found an arm, so the result is never worse than the greedy designer's.
    """
    ik_before = cache.ik_calls
    goal_lists = [list(g.position_m) for g in task.goals]
    threshold = config.screen_threshold

    def predicted(a: Arrangement) -> float:
        return min(predicted_reach(policy, a, g) for g in goal_lists)

    screen = None if threshold is None else (lambda a: predicted(a) > threshold)
    search = ExactConfig(max_checks=config.screen_max_checks, refine=False)
    limit: float | None = None
    if config.screen_estimate:
        max_modules = int(getattr(policy, "max_modules", policy.catalog.max_modules))
        derived = proposals(greedy_arms + goal_beams, weights, shorten=True, cheapest_equivalents=True,
                            max_modules=max_modules)
        for a in sorted(derived, key=weights.cost):
            if not bounds_exclude(a, task) and (screen is None or screen(a)):
                limit = weights.cost(a)
                break
    found = exact_search(policy.catalog, task, weights, cache=cache, config=search, screen=screen, max_cost=limit)
    checks = found.checked + 1
    if not found.evaluation.reach.reached and limit is not None:
        found = exact_search(policy.catalog, task, weights, cache=cache, config=search, screen=screen)
        checks += found.checked + 1
    best = found.evaluation.arrangement if found.evaluation.reach.reached else None
    if best is None:
        for greedy in greedy_arms:
            checks += 1
            result = cache.check_task(greedy, task, until_miss=True)
            for _ in range(config.strengthen):
                miss = _first_miss(result)
                stronger = None if miss is None else stronger_twins(greedy, miss, task, weights)
                if stronger is None:
                    break
                greedy = stronger
                checks += 1
                result = cache.check_task(greedy, task, until_miss=True)
            if result.reached and (best is None or weights.cost(greedy) < weights.cost(best)):
                best = greedy
    chosen = best if best is not None else (greedy_arms[0] if greedy_arms else found.evaluation.arrangement)
    evaluation = evaluate(chosen, task, weights, cache=cache)
    return PolicySearchResult(evaluation, candidates, checks, cache.ik_calls - ik_before,
                              time.perf_counter() - start)
