"""`armforge bench reach|designers`: measured benchmarks, printed (`designers --write-docs` updates the docs)."""

from __future__ import annotations

import argparse
from typing import Any

from armforge.commands.common import add_weight_args, non_negative_int, positive_int


def add_parser(sub: Any) -> None:
    p = sub.add_parser("bench", help="run a benchmark")
    bench = p.add_subparsers(dest="bench", required=True, metavar="BENCHMARK")

    reach = bench.add_parser("reach", help="reach checks per second: ours against a naive load-per-check loop")
    reach.add_argument("--checks", type=positive_int, default=2000, help="checks per method (default 2000)")
    reach.add_argument("--seed", type=non_negative_int, default=0)
    reach.add_argument("--json", action="store_true", help="print one JSON line")
    reach.set_defaults(run=_run_reach)

    render = bench.add_parser("render", help="first and warm frame times of the renderer (ARMFORGE_RENDERER)")
    render.add_argument("--frames", type=positive_int, default=10, help="warm frames to time (default 10)")
    render.set_defaults(run=_run_render)

    designers = bench.add_parser("designers", help="every designer on the same goals or tasks (table and JSON)")
    designers.add_argument("--catalog", default=None, help="catalog (default: paper-mini; hebi-x with --suite)")
    designers.add_argument("--suite", default=None, metavar="NAME",
                           help="run on a task suite instead of goals: tool-down (a), pick-place (b), obstacle (c)")
    designers.add_argument("--goals", type=int, default=20, help="number of goals, or tasks with --suite (at least 1)")
    designers.add_argument("--seed", type=non_negative_int, default=0)
    designers.add_argument("--budget", type=int, default=2000,
                           help="evaluations for the GA and random search (default 2000)")
    designers.add_argument("--designers", default=None,
                           help="comma-separated subset (default: all available)")
    designers.add_argument("--stream", default="test", metavar="validation|test",
                           help="goal stream (armforge/experiments/streams.py) or task stream (suites.py): test for "
                                "reported figures (default), validation for choosing settings")
    designers.add_argument("--peers", action="store_true",
                           help="add the learned peers (SB3 DQN, sb3-contrib MaskablePPO; trained on first use, cached "
                                "under var/peers) beside dqn, dqn-same-budget, hybrid, policy-search and "
                                "policy-search-same-budget (or --designers)")
    designers.add_argument("--peer-seed", type=non_negative_int, default=0, metavar="N",
                           help="with --peers: the training seed of the peers and of dqn-same-budget, which also "
                                "guides policy-search-same-budget (default 0; each seed is trained once and cached)")
    designers.add_argument("--per-goal", default=None, metavar="FILE",
                           help="write every designer's outcome on every goal as JSON lines")
    add_weight_args(designers)
    designers.add_argument("--json", action="store_true", help="end with one JSON line of rows")
    designers.add_argument("--write-docs", action="store_true",
                           help="also write the catalog's subsection of docs/BENCHMARKS.md (run from a checkout)")
    designers.set_defaults(run=_run_designers)


def _run_reach(args: argparse.Namespace) -> int:
    from armforge.experiments.bench import run_reach_benchmark

    return run_reach_benchmark(checks=args.checks, seed=args.seed, as_json=args.json)


def _run_render(args: argparse.Namespace) -> int:
    from armforge.experiments.render_bench import run_from_cli

    return run_from_cli(args.frames)


def _run_designers(args: argparse.Namespace) -> int:
    from armforge.experiments.harness import run_from_cli

    return run_from_cli(args)
