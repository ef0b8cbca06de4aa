"""Time the environment's outcome work of a finished training run: its episodes' arms replayed through the
code a training step runs after appending a module (`terminal_outcome`: the terminal reach check and, for a
miss, the feasibility of its closest pose for hindsight; before 2026-12-18 also the zero pose of every prefix).

    .venv/bin/python scripts/bench_outcomes.py RUN/metrics.jsonl [--max-bodies 8]

RUN: a `armforge train hybrid` (or dqn, plain mode) output folder; each episode's final arm and goal come from
its metrics.jsonl, and each of the arm's prefixes is replayed in order, as the episode built it. One ReachCache
and checker for the whole replay, as a training run's environment has. Prints one JSON line: wall and CPU
seconds, PyBullet loads, and a digest of every outcome (reward, terminated, hindsight's feasibility verdict), so
two versions of the code can be compared for speed and for giving the same answers.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import time
from pathlib import Path
from typing import Any

from armforge.arrangement import Arrangement
from armforge.catalog import load_catalog
from armforge.reach import DEFAULT_TOLERANCE_M, ReachCache, ReachChecker
from armforge.rl.envs.modular import terminal_outcome
from armforge.rl.training import LOADED_ARMS
from armforge.task import Task


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("metrics", type=Path, help="a training run's metrics.jsonl")
    p.add_argument("--catalog", default="hebi-x", help="the run's catalog (default hebi-x)")
    p.add_argument("--max-bodies", type=int, default=LOADED_ARMS,
                   help=f"arms the checker keeps loaded (default {LOADED_ARMS}, as the trainers')")
    args = p.parse_args()
    catalog = load_catalog(args.catalog)
    records = [json.loads(line) for line in args.metrics.read_text().splitlines() if '"return"' in line]
    episodes = [(Arrangement.from_json(catalog, r["arrangement"]),
                 Task.single(tuple(r["goal_m"]), tolerance_m=DEFAULT_TOLERANCE_M)) for r in records]
    outcomes = []
    with ReachChecker(max_bodies=args.max_bodies) as checker:
        reach = ReachCache(checker, tolerance_m=DEFAULT_TOLERANCE_M, skip_beyond_reach=True)
        wall, cpu = time.perf_counter(), time.process_time()
        for arm, task in episodes:
            for k in range(1, len(arm) + 1):
                info: dict[str, Any] = {}
                reward, done, _ = terminal_outcome(Arrangement(catalog, arm.slots[:k]), task, reach,
                                                   catalog.max_modules, info)
                outcomes.append((reward, done, info.get("achieved_feasible")))
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        loads = checker.loads
    print(json.dumps({"episodes": len(episodes), "wall_s": round(wall, 3), "cpu_s": round(cpu, 3), "loads": loads,
                      "max_bodies": args.max_bodies,
                      "digest": hashlib.sha256(repr(outcomes).encode()).hexdigest()[:16]}))


if __name__ == "__main__":
    main()
