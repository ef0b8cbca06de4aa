"""Two guides of the verified search, paired goal by goal: tasks met, mean F, its paired difference, design CPU.

    .venv/bin/python scripts/bench_guides.py [--guides hebi-x-dqn,hebi-x-hybrid] [--stream validation]
        [--goals 200] [--skip 0] [--suite tool-down|pick-place|obstacle] [--payload-kg 0] [--safety-factor 1]
        [--w-joints 0.025 --w-mass 0.1]

Each goal (the first --goals of the stream after --skip, as one-goal tasks with the payload and safety factor) or
suite task
(`armforge tasks generate`'s, on the stream's seed) is designed by `armforge.designers.facade.design` in search
mode with each guide in turn, so both see the same goals on the same warm process (which goes first alternates
from goal to goal: the second design of a goal is the cheaper one, by ~10 % of its CPU). Each met design is checked
again by yourdfpy's forward kinematics over its URDF (`armforge.experiments.verify.task_verified`), not the
reach check's PyBullet path. The difference of mean F (second guide minus first) carries a percentile-bootstrap
95 % interval over the goals (2,000 resamples, seed 0). Use `validation` to choose (this is how the default
designer's guide per kind of task was chosen: `armforge.designers.default_designer`); `test` to report. Prints
one JSON line.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from armforge.commands.common import add_weight_args, finite_float, non_negative_int, positive_int
from armforge.designers.facade import design
from armforge.designers.spec import PolicySpec
from armforge.errors import ArmforgeError
from armforge.experiments.streams import STREAMS, goals
from armforge.experiments.suites import SUITES, generate, stream_seed
from armforge.experiments.verify import task_verified
from armforge.objective import Weights
from armforge.task import Task, check_payload_kg, check_safety_factor


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--guides", default="hebi-x-dqn,hebi-x-hybrid",
                   help="two shipped policy names or .pt paths, comma-separated (default hebi-x-dqn,hebi-x-hybrid)")
    p.add_argument("--stream", choices=tuple(STREAMS), default="validation", help="goal stream (default validation)")
    p.add_argument("--goals", type=positive_int, default=200, help="goals or suite tasks (default 200)")
    p.add_argument("--skip", type=non_negative_int, default=0, help="leave out the first K (default 0)")
    p.add_argument("--suite", choices=tuple(SUITES), default=None, help="a task suite instead of one-goal tasks")
    p.add_argument("--payload-kg", type=finite_float, default=0.0, help="payload of the one-goal tasks, kg (default 0)")
    p.add_argument("--safety-factor", type=finite_float, default=1.0,
                   help="torque safety factor of the one-goal tasks (default 1)")
    add_weight_args(p)
    return p


def main() -> None:
    p = parser()
    args = p.parse_args()
    names = [n.strip() for n in args.guides.split(",")]
    if len(names) != 2 or not all(names):
        p.error(f"--guides must name two policies, comma-separated (got {args.guides!r})")
    if args.suite is not None and (args.payload_kg or args.safety_factor != 1):
        p.error("--payload-kg and --safety-factor are for one-goal tasks; a suite's tasks carry their own")
    try:
        weights = Weights(joints=args.w_joints, mass=args.w_mass)
        payload = check_payload_kg(args.payload_kg, "--payload-kg")
        factor = check_safety_factor(args.safety_factor, "--safety-factor")
    except ArmforgeError as exc:
        p.error(str(exc))
    if args.suite is not None:
        tasks = [t.task for t in generate(args.suite, stream_seed(args.stream), args.skip + args.goals)[args.skip:]]
    else:
        positions = goals(args.stream, args.skip + args.goals)[args.skip:]
        tasks = [Task.single(g.tolist(), payload_kg=payload, safety_factor=factor) for g in positions]
    specs = [PolicySpec(n, "search") for n in names]
    for spec in specs:  # warm: the policy file, the PyBullet client
        try:
            design(tasks[0], weights, policy=spec)
        except ArmforgeError as exc:
            p.error(f"--guides: {exc}")
    objective: list[list[float]] = [[], []]
    met, verified = [0, 0], [0, 0]
    cpu: list[list[float]] = [[], []]
    for n, task in enumerate(tasks):
        for i in (0, 1) if n % 2 == 0 else (1, 0):  # alternated: the second design of a goal runs on warmer caches
            spec = specs[i]
            start = time.process_time()
            made = design(task, weights, policy=spec)
            cpu[i].append(time.process_time() - start)
            objective[i].append(made.evaluation.objective)
            met[i] += bool(made.reached)
            verified[i] += bool(made.reached) and task_verified(made.evaluation)
    diff = np.array(objective[1]) - np.array(objective[0])
    means = diff[np.random.default_rng(0).integers(0, len(diff), (2000, len(diff)))].mean(axis=1)
    low, high = np.percentile(means, [2.5, 97.5])
    print(json.dumps({
        "stream": args.stream, "skip": args.skip, "tasks": len(tasks), "suite": args.suite,
        "payload_kg": args.payload_kg, "safety_factor": args.safety_factor, "weights": [weights.joints, weights.mass],
        "guides": [{"policy": n, "met": met[i], "independently_verified": verified[i],
                    "mean_objective": round(float(np.mean(objective[i])), 4),
                    "median_cpu_ms": round(1000 * float(np.median(cpu[i])), 1)} for i, n in enumerate(names)],
        "difference": {"mean_objective": round(float(diff.mean()), 4), "ci95": [round(float(low), 4),
                                                                              round(float(high), 4)],
                       "higher": int((diff > 1e-9).sum()), "lower": int((diff < -1e-9).sum())},
        "load_average_1min": os.getloadavg()[0]}))


if __name__ == "__main__":
    main()
