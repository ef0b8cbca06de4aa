"""Choose the screened uniform-cost search's settings on the VALIDATION stream (never on test goals).

    .venv/bin/python scripts/tune_screen.py --catalog paper-mini --goals 20 \
        --thresholds none,0.1,0.3,0.5 --max-checks 60 --estimate 1,0

On a catalog without a continuous link, policy-search reach-checks only the arms the shipped DQN
predicts reach (`BeamConfig.screen_threshold`; none: every arm the sound bounds keep), within the cost of
its cheapest own arm that passes (`screen_estimate`), and settles after `screen_max_checks` reach checks.
For each combination of settings this runs policy-search on the first N goals of the validation stream
(armforge/experiments/streams.py), with the reach check and restart seeds of `armforge bench
designers`, and reports its mean gap to the exact optimum (same goals), success, IK calls and median CPU
seconds per design beside exact search's. Prints one JSON line; the shipped settings are marked.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from typing import Any

import numpy as np

from armforge.catalog import load_catalog
from armforge.designers import shipped_policy_path
from armforge.designers.exact_search import ExactConfig, exact_search
from armforge.designers.facade import load_designer
from armforge.designers.policy_search import BeamConfig, policy_search
from armforge.experiments.harness import gap_to_exact
from armforge.experiments.streams import VALIDATION
from armforge.goal import Goal
from armforge.objective import DEFAULT_WEIGHTS
from armforge.reach import ReachCache, ReachChecker


def thresholds(text: str) -> list[float | None]:
    return [None if v.strip().lower() == "none" else float(v) for v in text.split(",")]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--catalog", default="paper-mini")
    p.add_argument("--goals", type=int, default=20)
    p.add_argument("--seed", type=int, default=0, help="IK restart seed, as in bench designers")
    p.add_argument("--thresholds", type=thresholds, default=[None, 0.1, 0.3, 0.5])
    p.add_argument("--max-checks", type=lambda t: [int(v) for v in t.split(",")], default=[60])
    p.add_argument("--estimate", type=lambda t: [bool(int(v)) for v in t.split(",")], default=[True, False])
    args = p.parse_args()
    catalog = load_catalog(args.catalog)
    designer: Any = load_designer(shipped_policy_path(f"{args.catalog}-dqn"), catalog)[0]
    goals = [Goal.parse(g) for g in VALIDATION.goals(args.goals)]
    shipped = BeamConfig()
    rows = []
    with ReachChecker() as checker:
        exact, exact_cpu = [], []
        for i, g in enumerate(goals):
            c0 = time.process_time()
            exact.append(exact_search(catalog, g, DEFAULT_WEIGHTS, config=ExactConfig(),
                                      cache=ReachCache(checker, rng=np.random.default_rng([args.seed, i]))))
            exact_cpu.append(time.process_time() - c0)
        for threshold in args.thresholds:
            for max_checks in args.max_checks:
                for estimate in args.estimate:
                    config = BeamConfig(screen_threshold=threshold, screen_max_checks=max_checks,
                                        screen_estimate=estimate)
                    results, cpu = [], []
                    for i, g in enumerate(goals):
                        cache = ReachCache(checker, rng=np.random.default_rng([args.seed, i]))
                        c0 = time.process_time()
                        results.append(policy_search(designer, g, DEFAULT_WEIGHTS, cache=cache, config=config))
                        cpu.append(time.process_time() - c0)
                    gaps = [gap_to_exact(e.evaluation.objective, r.evaluation.objective)
                            for e, r in zip(exact, results, strict=True)
                            if e.evaluation.reach.reached and e.evaluation.objective != 0]
                    rows.append({
                        "screen_threshold": threshold, "screen_max_checks": max_checks, "screen_estimate": estimate,
                        "shipped": (threshold, max_checks, estimate) == (
                            shipped.screen_threshold, shipped.screen_max_checks, shipped.screen_estimate),
                        "success": statistics.fmean(float(r.evaluation.reach.reached) for r in results),
                        "mean_gap_to_exact": statistics.fmean(gaps) if gaps else None,
                        "worse_than_exact": sum(gap > 1e-9 for gap in gaps),
                        "ik_calls_per_design": statistics.fmean(r.ik_calls for r in results),
                        "median_cpu_s": statistics.median(cpu)})
    print(json.dumps({"catalog": args.catalog, "stream": VALIDATION.name, "goals": args.goals,
                      "exact_success": statistics.fmean(float(e.evaluation.reach.reached) for e in exact),
                      "exact_ik_calls_per_design": statistics.fmean(e.ik_calls for e in exact),
                      "exact_median_cpu_s": statistics.median(exact_cpu),
                      "load_average": os.getloadavg(), "rows": rows}))


if __name__ == "__main__":
    main()
