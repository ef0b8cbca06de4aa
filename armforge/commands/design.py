"""`armforge design`: a trained policy proposes an arm for each goal or task; the reach check verifies it
(every goal within tolerance, its tool axis or orientation where asked, and feasible with the task's
payload, safety factor, floor and obstacles). One JSON line per design, with per-goal results."""

from __future__ import annotations

import argparse
from typing import Any

from armforge.catalog import load_catalog
from armforge.commands.common import (
    add_task_args,
    add_weight_args,
    finite_float,
    print_json,
    read_json_file,
    read_tasks,
    refuse_task_options,
    task_from_args,
)
from armforge.designers import PolicySpec, default_designer
from armforge.designers.facade import design
from armforge.errors import GoalError
from armforge.goal import Goal
from armforge.objective import Weights
from armforge.task import Task

SEARCH_SUFFIX = "+search"
"""`--policy NAME+search` asks for policy-guided search; a plain `--policy NAME` (or path) for the greedy
rollout. The spelling is the CLI's only: the library takes a PolicySpec."""


def add_parser(sub: Any) -> None:
    p = sub.add_parser("design", help="design an arm for a goal or a task with a trained policy (JSON)")
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--goal", nargs=3, type=finite_float, metavar=("X", "Y", "Z"), help="goal in metres")
    where.add_argument("--goals", metavar="FILE.json", help="JSON list of [x, y, z] goals; one JSON line each")
    where.add_argument("--task", metavar="FILE.json", help="task file (docs/TASKS.md): a task, a list of tasks or "
                       "a suite from `armforge tasks generate`; one JSON line per task")
    p.add_argument("--policy", default=None, metavar="PATH|NAME[+search]", help="policy file or shipped name, "
                   "greedy rollout; add +search for policy-guided search (default: the catalog's default "
                   "designer, a shipped policy guiding the search: on hebi-x the hybrid for a plain goal, the DQN "
                   "for any other task)")
    p.add_argument("--greedy", action="store_true", help="the policy's greedy rollout alone, whatever the mode "
                   "--policy names (without --policy: the policy of the default designer for each task): one "
                   "rollout, no search, skipping "
                   "modules after which a sound bound proves the goals out of reach; a policy conditioned on "
                   "the weights and the task rolls out for the given ones")
    p.add_argument("--catalog", default=None, help="catalog the policy must be trained for (name or path)")
    add_weight_args(p)
    add_task_args(p)
    p.set_defaults(run=run)


def parse_policy(text: str | None) -> PolicySpec | None:
    """The PolicySpec a `--policy` value names (None: the default designer)."""
    if text is None:
        return None
    if text.endswith(SEARCH_SUFFIX):
        return PolicySpec(text.removesuffix(SEARCH_SUFFIX), "search")
    return PolicySpec(text, "greedy")


def greedy_spec(policy: PolicySpec | None, catalog: str | None, task: Task | None = None) -> PolicySpec:
    """`--greedy`: the named policy (or the policy of the catalog's default designer for `task`) in greedy mode."""
    if policy is None:
        policy = default_designer(catalog, task)
    return PolicySpec(policy.policy, "greedy")


def run(args: argparse.Namespace) -> int:
    weights = Weights(joints=args.w_joints, mass=args.w_mass)
    policy = parse_policy(args.policy)
    catalog = load_catalog(args.catalog).name if args.greedy and args.catalog is not None else None
    if args.greedy:
        greedy_spec(policy, catalog)  # refuses a catalog without a default designer before any design
    if args.task is not None:
        refuse_task_options(args)
        tasks = read_tasks(args.task)
    else:
        goals = [Goal.parse(args.goal)] if args.goal is not None else _read_goals(args.goals)
        tasks = [task_from_args(args, goal) for goal in goals]  # every option checked before the first design
    for task in tasks:
        spec = greedy_spec(policy, catalog, task) if args.greedy else policy
        print_json(design(task, weights, policy=spec, catalog=args.catalog).to_json())
    return 0


def _read_goals(path: str) -> list[Goal]:
    data = read_json_file(path)
    if not isinstance(data, list) or not data:
        raise GoalError(f"{path}: must be a non-empty JSON list of [x, y, z] goals")
    goals = []
    for i, item in enumerate(data):
        if not isinstance(item, list):
            raise GoalError(f"{path}: goal {i + 1} must be a list of three numbers [x, y, z]")
        try:
            goals.append(Goal.parse(item))
        except GoalError as exc:
            raise GoalError(f"{path}: goal {i + 1}: {exc}") from None
    return goals
