"""The designer benchmark: every designer on the same goals, with the same reach check, in one run.

Goals come from a named evaluation stream (armforge/experiments/streams.py): `test` for the figures we
report, `validation` for choosing settings; neither shares a goal with a training run. One
`ReachChecker` (default IK settings) serves every designer; each designer gets a fresh reach cache per
goal whose restart Generator is seeded from (seed, goal number), so no designer profits from another's
checks. Every reported F is that of an FK-verified reach result, and every reached design is checked
again by a second implementation (yourdfpy's forward kinematics over the emitted URDF, verify.py).

Rows (one per designer): success_rate, verified_rate, mean_objective, mean_gap_to_exact (mean over the
goals exact reaches of (F_exact - F) / |F_exact|), ik_calls_per_design, median_seconds_per_design,
median_cpu_seconds_per_design, mean_mass_kg, mean_joints. Designers whose policy file does not exist are
reported as unavailable, never faked.

With `suite` (`armforge bench designers --suite NAME`), the designers run on the first N tasks of a
task suite (armforge/experiments/suites.py) instead: the `test` stream's seed by default, `validation`
for choosing settings. Success means every goal of the task reached in a feasible pose; the
independent check verifies every goal (position and orientation requirement); exact search runs
within `SUITE_EXACT_CHECKS` reach checks per task, and the gap is taken only over the tasks whose
optimum it proved.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from armforge.catalog import Catalog, load_catalog
from armforge.designers import PLAIN_GOAL_DESIGNERS, plain_goal, shipped_policy_path
from armforge.designers.baselines import DEFAULT_BUDGET, genetic_algorithm, random_search
from armforge.designers.exact_search import ExactConfig, exact_search
from armforge.errors import ArmforgeError, ConfigError
from armforge.experiments.bootstrap import BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, bootstrap_ci
from armforge.experiments.peers import (
    BESIDE_PEERS,
    PEER_SEARCH,
    PEERS,
    RIVALS,
    SAME_BUDGET,
    SAME_BUDGET_SEARCH,
    UNTRAINED_SEARCH,
)
from armforge.experiments.streams import DEFAULT_STREAM, stream
from armforge.experiments.verify import task_verified
from armforge.goal import Goal
from armforge.objective import DEFAULT_WEIGHTS, Weights
from armforge.reach import Evaluation, ReachCache, ReachChecker, evaluate
from armforge.task import Task

DESIGNERS = ("exact", "ga", "random", "dqn", "hybrid", "policy-search")
BENCHMARKS_MD = Path("docs") / "BENCHMARKS.md"
"""Where --write-docs writes, relative to the checkout it runs in."""
SECTION = "## Designers"
SUITE_SECTION = "## Task suites"
SUITE_EXACT_CHECKS = 1500
"""Reach checks exact search may spend on one suite task (a task's checks cost more than a goal's:
orientation stages and several goals); it proves the optimum where it finishes within them. 400 until
2026-12-16; with the axis bounds a validation pick-place task needed 920 (about 40 s of CPU)."""


@dataclass(frozen=True)
class Outcome:
    """One designer's verified design for one goal, and what it cost."""

    designer: str
    goal_m: tuple[float, float, float]
    reached: bool
    objective: float
    ik_calls: int
    seconds: float
    mass_kg: float
    joints: int
    arrangement: list[str] = field(default_factory=list)
    proven: bool | None = None
    """For exact search: whether optimality was proven within its limits (None for other designers)."""
    verified: bool = False
    """Reached, and the independent FK (yourdfpy over the URDF, verify.py) agrees at the reported angles
    (every goal's, with its orientation requirement)."""
    cpu_seconds: float = 0.0
    """CPU time of the design (this process), beside the wall time: the machine is shared."""
    task: str | None = None
    """The suite task's name (None for a bare goal)."""
    goals_reached: int = 0
    n_goals: int = 1

    @classmethod
    def of(cls, designer: str, evaluation: Evaluation, ik_calls: int, seconds: float, cpu_seconds: float = 0.0
           ) -> Outcome:
        """The outcome of a verified evaluation; the independent check runs here, outside the timed design."""
        a, reach = evaluation.arrangement, evaluation.reach
        return cls(designer, evaluation.goal_m, reach.reached, evaluation.objective, ik_calls,
                   seconds, a.mass_kg, a.n_joints, a.names, verified=task_verified(evaluation),
                   cpu_seconds=cpu_seconds, task=evaluation.task.name, goals_reached=reach.goals_reached,
                   n_goals=len(evaluation.task.goals))


@dataclass(frozen=True)
class Row:
    """One designer's figures over all goals (None where unavailable or undefined)."""

    designer: str
    success_rate: float | None
    verified_rate: float | None
    mean_objective: float | None
    mean_gap_to_exact: float | None
    ik_calls_per_design: float | None
    median_seconds_per_design: float | None
    mean_mass_kg: float | None
    mean_joints: float | None
    available: bool = True
    note: str = ""
    median_cpu_seconds_per_design: float | None = None
    goal_rate: float | None = None
    """The fraction of all goals reached (every goal of every task counted once)."""
    success_ci: tuple[float, float] | None = None
    """Bootstrap 95 % interval of success_rate over the goals (armforge/experiments/bootstrap.py)."""
    objective_ci: tuple[float, float] | None = None
    """Bootstrap 95 % interval of mean_objective over the goals."""

    def to_json(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def gap_to_exact(f_exact: float, f: float) -> float:
    """(F_exact - F) / |F_exact|: 0 when as good as exact, positive when worse."""
    if f_exact == 0:
        raise ConfigError("gap to exact is undefined when F_exact = 0")
    return (f_exact - f) / abs(f_exact)


def summarize(designer: str, outcomes: Sequence[Outcome], exact: Sequence[Outcome] | None, *,
              proven_only: bool = False) -> Row:
    """The row of `designer` from its outcomes; gaps use the exact outcomes on the same goals (same order),
    over the goals exact reached (with `proven_only`, only those whose optimum it proved)."""
    if not outcomes:
        raise ConfigError(f"no outcomes for designer {designer!r}")
    gap: float | None = None
    if exact is not None:
        if len(exact) != len(outcomes):
            raise ConfigError("exact and designer outcomes must cover the same goals")
        gaps = [gap_to_exact(e.objective, o.objective) for e, o in zip(exact, outcomes, strict=True)
                if e.reached and e.objective != 0 and (e.proven or not proven_only)]
        gap = statistics.fmean(gaps) if gaps else None
    successes = [1.0 if o.reached else 0.0 for o in outcomes]
    return Row(
        designer=designer,
        success_rate=statistics.fmean(1.0 if o.reached else 0.0 for o in outcomes),
        verified_rate=statistics.fmean(1.0 if o.verified else 0.0 for o in outcomes),
        mean_objective=statistics.fmean(o.objective for o in outcomes),
        mean_gap_to_exact=gap,
        ik_calls_per_design=statistics.fmean(o.ik_calls for o in outcomes),
        median_seconds_per_design=statistics.median(o.seconds for o in outcomes),
        mean_mass_kg=statistics.fmean(o.mass_kg for o in outcomes),
        mean_joints=statistics.fmean(o.joints for o in outcomes),
        median_cpu_seconds_per_design=statistics.median(o.cpu_seconds for o in outcomes),
        goal_rate=sum(o.goals_reached for o in outcomes) / sum(o.n_goals for o in outcomes),
        success_ci=bootstrap_ci(successes), objective_ci=bootstrap_ci([o.objective for o in outcomes]))


def unavailable(designer: str, note: str) -> Row:
    return Row(designer, None, None, None, None, None, None, None, None, available=False, note=note)


# --------------------------------------------------------------------------------------- designers
DesignFn = Callable[[Task | Goal, ReachCache, np.random.Generator], tuple[Evaluation, int]]
"""(goal or task, cache, rng) -> (verified evaluation, IK calls spent)."""


def default_policy_paths(catalog: Catalog) -> dict[str, Path]:
    """The shipped `<catalog>-dqn` and `<catalog>-hybrid` policy files (present or not)."""
    return {kind: shipped_policy_path(f"{catalog.name}-{kind}") for kind in ("dqn", "hybrid")}


def build_designers(catalog: Catalog, weights: Weights, budget: int, names: Sequence[str],
                    policies: Mapping[str, Path], proofs: list[bool] | None = None,
                    exact_config: ExactConfig | None = None, progress: Callable[[str], None] | None = None,
                    peer_seed: int = 0) -> tuple[dict[str, DesignFn], dict[str, str]]:
    """({name: design function} for the available designers, {name: why unavailable} for the rest).

    `proofs` collects, per exact-search call, whether it proved optimality; `peer_seed` is the training seed of
    the peers and of dqn-same-budget.
    """
    proofs = proofs if proofs is not None else []
    fns: dict[str, DesignFn] = {}
    missing: dict[str, str] = {}
    loaded: dict[str, Any] = {}

    def policy(kind: str) -> Any:
        if kind not in loaded:
            from armforge.designers.facade import load_designer

            path = policies.get(kind)
            if path is None or not Path(path).exists():
                raise FileNotFoundError(str(path))
            loaded[kind] = load_designer(Path(path), catalog)[0]
        return loaded[kind]

    for name in names:
        if name == "exact":
            fns[name] = _exact_fn(catalog, weights, proofs, exact_config or ExactConfig())
        elif name == "ga":
            fns[name] = _baseline_fn(genetic_algorithm, catalog, weights, budget)
        elif name == "random":
            fns[name] = _baseline_fn(random_search, catalog, weights, budget)
        elif name in PEERS:  # SB3 / sb3-contrib, trained on first use and cached (armforge/experiments/peers.py)
            from armforge.experiments.peers import load_or_train

            fns[name] = _peer_fn(load_or_train(name, catalog, seed=peer_seed, progress=progress), weights)
        elif name in (SAME_BUDGET, SAME_BUDGET_SEARCH):  # our DQN at the peers' budget (trained on first use and
            # cached beside them): its greedy rollout, or the default designer's search with it as the only guide
            from armforge.designers.facade import load_designer
            from armforge.experiments.peers import ours_same_budget

            same = load_designer(ours_same_budget(catalog, seed=peer_seed, progress=progress), catalog)[0]
            fns[name] = _greedy_fn(same, weights) if name == SAME_BUDGET else _beam_fn(same, weights)
        elif name == PEER_SEARCH:  # the same search guided by SB3 DQN's Q-values
            from armforge.experiments.peers import SB3_DQN, PeerGuide, load_or_train

            fns[name] = _beam_fn(PeerGuide(load_or_train(SB3_DQN, catalog, seed=peer_seed, progress=progress)),
                                 weights)
        elif name == UNTRAINED_SEARCH:  # the control: the same search guided by our DQN as initialised
            from armforge.designers.facade import load_designer
            from armforge.experiments.peers import untrained_guide

            fns[name] = _beam_fn(load_designer(untrained_guide(catalog, seed=peer_seed), catalog)[0], weights)
        elif name in ("dqn", "hybrid", "policy-search"):
            # policy-search is the shipped default designer (armforge.designers.default_designer): the DQN guiding
            # the search, and for a plain goal the hybrid where the catalog has PLAIN_GOAL_DESIGNERS
            kinds = [name] if name != "policy-search" else ["dqn", "hybrid"]
            chosen = None
            for kind in kinds:
                try:
                    chosen = (kind, policy(kind))
                    break
                except FileNotFoundError:
                    continue
                except ArmforgeError as exc:
                    missing[name] = f"policy {policies.get(kind)} unusable: {exc}"
            if chosen is None:
                missing.setdefault(name, "no policy file " + " or ".join(
                    Path(str(policies.get(k))).name for k in kinds))  # the name: a report holds no local paths
                continue
            if name != "policy-search":
                fns[name] = _greedy_fn(chosen[1], weights)
            else:
                fns[name] = _beam_fn(chosen[1], weights, _plain_goal_guide(catalog, policy))
    return fns, missing


def _exact_fn(catalog: Catalog, weights: Weights, proofs: list[bool], config: ExactConfig) -> DesignFn:
    def run(goal: Task | Goal, cache: ReachCache, rng: np.random.Generator) -> tuple[Evaluation, int]:
        result = exact_search(catalog, goal, weights, cache=cache, config=config)
        proofs.append(result.proven)
        return result.evaluation, result.ik_calls
    return run


def _baseline_fn(fn: Callable[..., Any], catalog: Catalog, weights: Weights, budget: int) -> DesignFn:
    def run(goal: Task | Goal, cache: ReachCache, rng: np.random.Generator) -> tuple[Evaluation, int]:
        result = fn(catalog, goal, weights, budget=budget, cache=cache, rng=rng)
        return result.evaluation, result.ik_calls
    return run


def _greedy_fn(designer: Any, weights: Weights) -> DesignFn:
    from armforge.designers.facade import bind_designer, greedy_design, greedy_screen

    def run(goal: Task | Goal, cache: ReachCache, rng: np.random.Generator) -> tuple[Evaluation, int]:
        before = cache.ik_calls
        # A policy conditioned on the weights and the task is bound to them, as armforge.designers.facade does.
        task = cache.task(goal)
        bound = bind_designer(designer, task, weights)
        if isinstance(goal, Goal):  # one goal: its rollout (screened as greedy_design's), verified
            arrangement = bound.greedy(list(goal.position_m), weights, greedy_screen(bound, task))
            if not arrangement.is_complete:
                raise ConfigError("the policy's greedy arm is unfinished")
            return evaluate(arrangement, goal, weights, cache=cache), cache.ik_calls - before
        return greedy_design(bound, goal, weights, cache=cache), cache.ik_calls - before
    return run


def _peer_fn(peer: Any, weights: Weights) -> DesignFn:
    def run(goal: Task | Goal, cache: ReachCache, rng: np.random.Generator) -> tuple[Evaluation, int]:
        before = cache.ik_calls
        return peer.design(goal, weights, cache), cache.ik_calls - before
    return run


def _plain_goal_guide(catalog: Catalog, policy: Callable[[str], Any]) -> Any:
    """The hybrid, standing for the catalog's `PLAIN_GOAL_DESIGNERS` entry, or None (no entry, or no usable file)."""
    if catalog.name not in PLAIN_GOAL_DESIGNERS:
        return None
    try:
        return policy("hybrid")
    except (FileNotFoundError, ArmforgeError):
        return None


def _beam_fn(designer: Any, weights: Weights, plain: Any = None) -> DesignFn:
    """Policy-guided search with `designer` as the guide, or `plain` (if given) for a plain goal, as the default
    designer chooses (`armforge.designers.default_designer`)."""
    from armforge.designers.facade import bind_designer
    from armforge.designers.policy_search import policy_search

    def run(goal: Task | Goal, cache: ReachCache, rng: np.random.Generator) -> tuple[Evaluation, int]:
        task = cache.task(goal)
        guide = plain if plain is not None and plain_goal(task) else designer
        bound: Any = bind_designer(guide, task, weights)  # as armforge.designers.facade does
        result = policy_search(bound, goal, weights, cache=cache)
        return result.evaluation, result.ik_calls
    return run


# ------------------------------------------------------------------------------------------- runner
@dataclass
class BenchmarkRun:
    """Everything one run measured."""

    catalog: str
    stream: str
    seed: int
    budget: int
    goals: list[np.ndarray]
    rows: list[Row]
    outcomes: dict[str, list[Outcome]]
    seconds: float
    suite: str | None = None
    """The task suite run (None: goals of a goal stream)."""
    tasks: list[Task] = field(default_factory=list)
    peer_seed: int = 0
    """The training seed of the peers and of dqn-same-budget (`--peer-seed`)."""


def parse_designers(text: str | None) -> list[str]:
    """The designer names of a comma-separated list (all when None); ConfigError naming unknown ones."""
    if text is None:
        return list(DESIGNERS)
    names = [n.strip() for n in text.split(",") if n.strip()]
    known = DESIGNERS + RIVALS + BESIDE_PEERS
    unknown = [n for n in names if n not in known]
    if unknown or not names:
        raise ConfigError(f"unknown designer(s) {', '.join(unknown) or '(none given)'} (known: {', '.join(known)})")
    return list(dict.fromkeys(names))


def run_benchmark(catalog: str | Catalog, *, goals: int, seed: int, budget: int = DEFAULT_BUDGET,
                  stream_name: str = DEFAULT_STREAM, designers: Sequence[str] | None = None,
                  policies: Mapping[str, Path] | None = None, weights: Weights | None = None,
                  progress: Callable[[str], None] | None = None, suite: str | None = None,
                  peer_seed: int = 0) -> BenchmarkRun:
    """Run the designers on the first `goals` goals of the stream `stream_name` (with `suite`: the first
    `goals` tasks of that suite in the stream); rows in DESIGNERS order.

    `seed` seeds the IK restarts and the GA / random search, not the goals or tasks; `peer_seed` is the
    training seed of the peers and of dqn-same-budget.
    """
    if isinstance(goals, bool) or not isinstance(goals, int) or goals < 1:
        raise ConfigError(f"--goals must be at least 1 (got {goals})")
    if isinstance(budget, bool) or not isinstance(budget, int) or budget < 1:
        raise ConfigError(f"--budget must be a positive number of evaluations (got {budget})")
    if seed < 0:
        raise ConfigError(f"--seed must not be negative (got {seed})")
    cat = catalog if isinstance(catalog, Catalog) else load_catalog(catalog)
    names = list(designers) if designers is not None else list(DESIGNERS)
    parse_designers(",".join(names))
    weights = weights or DEFAULT_WEIGHTS
    if peer_seed < 0:
        raise ConfigError(f"--peer-seed must not be negative (got {peer_seed})")
    if peer_seed and not set(names) & {*RIVALS, *BESIDE_PEERS}:
        raise ConfigError("--peer-seed is the peers' training seed: use it with --peers")
    if suite is not None and set(names) & set(RIVALS):  # our rows beside them read tasks, as our policies do
        raise ConfigError("--peers: the peers design for one goal, not for a task suite (leave out --suite)")
    proofs: list[bool] = []
    exact_config = ExactConfig(max_checks=SUITE_EXACT_CHECKS) if suite is not None else None
    fns, missing = build_designers(cat, weights, budget, names, policies or default_policy_paths(cat), proofs,
                                   exact_config, progress, peer_seed)
    tasks: list[Task] = []
    if suite is not None:
        from armforge.experiments.suites import generate, stream_seed
        from armforge.experiments.suites import suite as find_suite

        suite = find_suite(suite).name
        tasks = [t.task for t in generate(suite, stream_seed(stream_name), goals)]
        items: list[Task | Goal] = list(tasks)
        goal_list = [t.goals[0].array for t in tasks]
        what = "task"
    else:
        goal_list = stream(stream_name).goals(goals)
        items = [Goal.parse(g) for g in goal_list]
        what = "goal"
    outcomes: dict[str, list[Outcome]] = {name: [] for name in fns}
    start = time.perf_counter()
    with ReachChecker() as checker:
        for g, item in enumerate(items):
            for name, fn in fns.items():
                cache = ReachCache(checker, rng=np.random.default_rng([seed, g]))
                t0, c0 = time.perf_counter(), time.process_time()
                evaluation, ik_calls = fn(item, cache, np.random.default_rng([seed, g, 1]))
                outcome = Outcome.of(name, evaluation, ik_calls, time.perf_counter() - t0, time.process_time() - c0)
                if name == "exact":
                    outcome = dataclasses.replace(outcome, proven=proofs[-1])
                outcomes[name].append(outcome)
                if progress is not None:
                    progress(f"{what} {g + 1}/{goals} {name}: F={outcome.objective:.4f} "
                             f"reached={outcome.reached} verified={outcome.verified} ik={ik_calls} "
                             f"{outcome.seconds:.2f}s")
    exact = outcomes.get("exact")
    rows = []
    for name in names:
        if name in outcomes:
            row = summarize(name, outcomes[name], exact, proven_only=suite is not None)
            if name == "exact":
                row = dataclasses.replace(row, note=f"optimality proven on {sum(proofs)}/{len(proofs)} {what}s")
            rows.append(row)
        else:
            rows.append(unavailable(name, missing.get(name, "not run")))
    return BenchmarkRun(cat.name, stream_name, seed, budget, goal_list, rows, outcomes,
                        time.perf_counter() - start, suite, tasks, peer_seed)


# ------------------------------------------------------------------------------------------- output
def _fmt(value: float | None, spec: str) -> str:
    return "n/a" if value is None else format(value, spec)


CI_NOTE = (f"Brackets: percentile-bootstrap 95 % intervals over the goals ({BOOTSTRAP_RESAMPLES:,} resamples, "
           f"seed {BOOTSTRAP_SEED}).")


def _with_ci(value: float | None, ci: tuple[float, float] | None, spec: str) -> str:
    """The value, with its bootstrap 95 % interval in brackets when there is one."""
    return _fmt(value, spec) + ("" if ci is None or value is None else f" [{ci[0]:{spec}}, {ci[1]:{spec}}]")


def table(rows: Sequence[Row], *, tasks: bool = False) -> str:
    """A markdown table of the rows (with `tasks`, a column of the goals reached over all tasks)."""
    goals_head, goals_rule = ("| goals reached ", "---|") if tasks else ("", "")
    lines = [f"| designer | success | independently verified {goals_head}| mean F | mean gap to exact "
             "| IK calls / design | median s / design | median CPU s / design | mean mass kg | mean joints |",
             f"|---|---|---|{goals_rule}---|---|---|---|---|---|---|"]
    for r in rows:
        if not r.available:
            lines.append(f"| {r.designer} | unavailable: {r.note} | | {'| ' if tasks else ''}| | | | | | |")
            continue
        name = f"{r.designer} ({r.note})" if r.note else r.designer
        goals = f"| {_fmt(r.goal_rate, '.0%')} " if tasks else ""
        lines.append(f"| {name} | {_with_ci(r.success_rate, r.success_ci, '.1%')} "
                     f"| {_fmt(r.verified_rate, '.0%')} {goals}"
                     f"| {_with_ci(r.mean_objective, r.objective_ci, '.4f')} "
                     f"| {_fmt(None if r.mean_gap_to_exact is None else 100 * r.mean_gap_to_exact, '.2f')}% "
                     f"| {_fmt(r.ik_calls_per_design, '.1f')} | {_fmt(r.median_seconds_per_design, '.3f')} "
                     f"| {_fmt(r.median_cpu_seconds_per_design, '.3f')} "
                     f"| {_fmt(r.mean_mass_kg, '.3f')} | {_fmt(r.mean_joints, '.2f')} |")
    return "\n".join(lines)


def ratios(rows: Sequence[Row]) -> list[str]:
    """Lines comparing each learned designer with the GA (same run)."""
    by = {r.designer: r for r in rows if r.available}
    ga = by.get("ga")
    out = []
    for name in ("dqn", "hybrid", "policy-search"):
        r = by.get(name)
        if ga is None or r is None:
            continue
        parts = [f"{name} vs ga: mean F {r.mean_objective:+.4f} vs {ga.mean_objective:+.4f}"]
        if r.ik_calls_per_design and ga.ik_calls_per_design is not None:
            parts.append(f"{ga.ik_calls_per_design / r.ik_calls_per_design:.0f}x fewer IK calls per design")
        if r.median_seconds_per_design and ga.median_seconds_per_design is not None:
            parts.append(f"{ga.median_seconds_per_design / r.median_seconds_per_design:.0f}x less median "
                         "wall time per design")
        if r.median_cpu_seconds_per_design and ga.median_cpu_seconds_per_design is not None:
            parts.append(f"{ga.median_cpu_seconds_per_design / r.median_cpu_seconds_per_design:.0f}x less median "
                         "CPU time")
        out.append("; ".join(parts))
    return out


def report(run: BenchmarkRun, command: str) -> str:
    """The markdown subsection for this catalog (or, for a task suite, for this suite)."""
    if run.suite is not None:
        from armforge.experiments.suites import suite as find_suite

        recipe = find_suite(run.suite)
        lines = [f"### {run.suite}", "",
                 f"`{command}`: suite ({recipe.issue_label}) {recipe.description}; the first {len(run.tasks)} tasks "
                 f"of its {run.stream} stream, catalog {run.catalog}, seed {run.seed} (IK restarts, GA/random), "
                 f"GA/random budget {run.budget} evaluations, exact search within {SUITE_EXACT_CHECKS} reach "
                 f"checks per task; {run.seconds:.0f} s in all on {platform.machine()} with {os.cpu_count()} CPUs "
                 f"({time.strftime('%Y-%m-%d')}). {CI_NOTE}", "", table(run.rows, tasks=True), ""]
        extra = ratios(run.rows)
        if extra:
            lines += [f"- {line}" for line in extra] + [""]
        return "\n".join(lines)
    lines = [f"### {run.catalog}", "",
             f"`{command}`: the first {len(run.goals)} goals of the {run.stream} stream, seed {run.seed} "
             f"(IK restarts, GA/random), GA/random budget {run.budget} evaluations; "
             f"{run.seconds:.0f} s in all on {platform.machine()} with {os.cpu_count()} CPUs "
             f"({time.strftime('%Y-%m-%d')}). {CI_NOTE}", "", table(run.rows), ""]
    extra = ratios(run.rows)
    if extra:
        lines += [f"- {line}" for line in extra] + [""]
    return "\n".join(lines)


INTRO = f"""Written by `armforge bench designers --write-docs` (armforge/experiments/harness.py); each catalog's
subsection is replaced by its latest run. Every designer sees the same goals (the first N of a named evaluation
stream, armforge/experiments/streams.py: uniform in the paper's box with 0.15 <= |goal| <= 0.8 m and z >= 0.05 m,
never a training goal) and the same reach check; F = reach - {DEFAULT_WEIGHTS.joints} N_J - {DEFAULT_WEIGHTS.mass} M.
"Independently verified": reached, and yourdfpy's forward kinematics over the emitted URDF agrees at the
reported joint angles (armforge/experiments/verify.py).
`exact` is the proven-cheapest reaching arrangement (armforge/designers/exact_search.py; on catalogs with a continuous
link, its topology is then refined with CMA-ES); `ga` is PyGAD's GA and `random` random search, both with
the stated evaluation budget; `dqn`/`hybrid` are greedy rollouts of the shipped policies, `policy-search`
the default designer: a verified search (armforge/designers/policy_search.py) guided by the shipped DQN, on hebi-x
by the shipped hybrid for a plain goal (armforge.designers.default_designer). Gap: mean over goals exact reaches of
(F_exact - F) / |F_exact|. Timings are on a shared 2-core machine."""

SUITE_INTRO = f"""Written by `armforge bench designers --suite NAME --write-docs` (armforge/experiments/harness.py);
each
suite's subsection is replaced by its latest run. The tasks are those of `armforge tasks generate` (docs/TASKS.md,
armforge/experiments/suites.py; every task reached by a reference arm, so it can be done); the test stream is
reported, nothing is tuned on it. Success: every goal of the task reached in a feasible pose (tool axis within its
tolerance where asked, torque with the payload, floor, obstacles, self-collision); "independently verified":
yourdfpy's forward kinematics agrees for every goal at its reported angles, position and tool axis; "goals
reached": over all goals of all tasks. F = the fraction of goals reached - {DEFAULT_WEIGHTS.joints} N_J -
{DEFAULT_WEIGHTS.mass} M. Gap to exact: over the tasks whose optimum exact search proved within its reach-check cap.
Timings are on a shared 2-core machine: CPU seconds beside wall seconds."""


def write_section(path: Path, subsection: str, catalog: str, *, section: str = SECTION, intro: str = INTRO) -> None:
    """Put `subsection` (starting '### catalog') into `section` of `path` ('## Designers' by default),
    replacing its old one; the section is made (with `intro`) when missing."""
    text = path.read_text(encoding="utf-8") if path.exists() else "# Benchmarks\n"
    start = text.find(f"\n{section}\n")
    if start < 0:
        text = text.rstrip("\n") + f"\n\n{section}\n\n{intro}\n"
        start = text.find(f"\n{section}\n")
    body_start = start + len(section) + 2
    nxt = text.find("\n## ", body_start)
    end = len(text) if nxt < 0 else nxt + 1
    body = text[body_start:end]
    marker = f"### {catalog}\n"
    i = body.find(marker)
    if i >= 0:
        j = body.find("\n### ", i + len(marker))
        body = body[:i] + subsection.rstrip("\n") + "\n" + ("\n" + body[j + 1:] if j >= 0 else "")
    else:
        body = body.rstrip("\n") + "\n\n" + subsection.rstrip("\n") + "\n"
    rest = text[end:]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text[:body_start] + body + ("\n" + rest if rest else ""), encoding="utf-8")


PEER_BASELINE = ("dqn", SAME_BUDGET, "hybrid", "policy-search", SAME_BUDGET_SEARCH, UNTRAINED_SEARCH)
"""Our designers that `--peers` measures beside the peers when --designers is not given."""


def write_per_goal(path: Path, run: BenchmarkRun) -> None:
    """One JSON line per (designer, goal): the goal's number and position, and the designer's outcome."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", encoding="utf-8") as out:
        for name, outcomes in run.outcomes.items():
            for g, outcome in enumerate(outcomes):
                out.write(json.dumps({"goal_index": g, **dataclasses.asdict(outcome), "designer": name}) + "\n")


def run_from_cli(args: argparse.Namespace) -> int:
    """`armforge bench designers`: run, print the table (and the JSON rows last); --write-docs updates
    docs/BENCHMARKS.md in the current checkout."""
    names = parse_designers(args.designers)
    with_peers = bool(getattr(args, "peers", False))
    if with_peers:
        names = list(dict.fromkeys([*(names if args.designers else PEER_BASELINE), *RIVALS]))
    budget = int(args.budget)
    if budget < 0:
        raise ConfigError(f"--budget must not be negative (got {budget})")
    if budget == 0:
        raise ConfigError("--budget must be at least 1 evaluation")

    def progress(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    write_docs = bool(args.write_docs)
    if write_docs and not BENCHMARKS_MD.is_file():
        raise ConfigError(f"--write-docs: no {BENCHMARKS_MD} in the current directory (run it from a checkout)")
    weights = Weights(getattr(args, "w_joints", DEFAULT_WEIGHTS.joints), getattr(args, "w_mass", DEFAULT_WEIGHTS.mass))
    if write_docs and weights != DEFAULT_WEIGHTS:
        raise ConfigError("--write-docs writes the figures at the default weights: leave out --w-joints and --w-mass")
    suite = getattr(args, "suite", None)
    catalog = args.catalog or ("hebi-x" if suite is not None or with_peers else "paper-mini")
    run = run_benchmark(catalog, goals=int(args.goals), seed=int(args.seed), budget=budget,
                        stream_name=args.stream, designers=names, progress=progress, suite=suite, weights=weights,
                        peer_seed=int(getattr(args, "peer_seed", 0)))
    command = (f"armforge bench designers {f'--suite {run.suite} ' if run.suite else ''}--catalog {catalog} "
               f"--stream {run.stream} --goals {args.goals} --seed {args.seed} --budget {budget}"
               + (f" --designers {args.designers}" if args.designers else "") + (" --peers" if with_peers else "")
               + (f" --peer-seed {run.peer_seed}" if run.peer_seed else "")
               + (f" --w-joints {weights.joints:g} --w-mass {weights.mass:g}" if weights != DEFAULT_WEIGHTS else ""))
    if weights != DEFAULT_WEIGHTS:
        print(f"weights: w_J = {weights.joints:g} per joint, w_M = {weights.mass:g} per kg")
    print(table(run.rows, tasks=run.suite is not None))
    for line in ratios(run.rows):
        print(line)
    per_goal = getattr(args, "per_goal", None)
    if per_goal:
        write_per_goal(Path(per_goal), run)
        print(f"wrote the per-goal results to {per_goal}", file=sys.stderr)
    if with_peers:
        from armforge.experiments import peers

        subsection = peers.report(run, command + " --write-docs", table(run.rows))
        for line in peers.comparison_lines(run):
            print(line)
        if write_docs:
            write_section(BENCHMARKS_MD, subsection, peers.SUBSECTION)
            print(f"wrote the {peers.SUBSECTION} subsection of {BENCHMARKS_MD}", file=sys.stderr)
    elif write_docs:
        if run.suite is not None:
            write_section(BENCHMARKS_MD, report(run, command + " --write-docs"), run.suite, section=SUITE_SECTION,
                          intro=SUITE_INTRO)
        else:
            write_section(BENCHMARKS_MD, report(run, command + " --write-docs"), run.catalog)
        print(f"wrote the {run.suite or run.catalog} subsection of {BENCHMARKS_MD}", file=sys.stderr)
    if args.json:
        rows = [r.to_json() for r in run.rows]
        print(json.dumps([{k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                           for k, v in row.items()} for row in rows], allow_nan=False))
    return 0
