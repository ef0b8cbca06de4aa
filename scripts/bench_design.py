"""Success and design latency of one designer on a goal stream, each reached design checked independently.

    .venv/bin/python scripts/bench_design.py --policy hebi-x-dqn --mode search --goals 500 [--stream test]
        [--skip 200] [--payload-kg 0.25] [--safety-factor 1.0] [--w-joints 0.025 --w-mass 0.1]

Goals: the first N of a named evaluation stream after its first --skip (armforge/experiments/streams.py):
`test` (default) for reported figures, `validation` for choosing settings; neither shares a goal with a
training run.
Independent check: yourdfpy's forward kinematics over the emitted URDF at the reported joint angles
(armforge/experiments/verify.py), not the PyBullet path the reach check used; and HEBI's own robot model
(hebi-py: the design's HRDF loads, HEBI's forward kinematics at the reported angles lands within the
tolerance, HEBI's mass equals ours, HEBI's gravity torques with the payload stay within the ratings).
Timing: wall and CPU
(this process) per design, reach check included, policy loaded and PyBullet client warm (one design
before the timed ones, as in a running service), with the load average at the end: on a shared
machine both wall and CPU time grow with its load. Prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from armforge.designers import DESIGN_MODES, PolicySpec
from armforge.designers.facade import design
from armforge.experiments.streams import DEFAULT_STREAM, STREAMS, goals
from armforge.experiments.verify import hebi_check, independently_reached
from armforge.objective import DEFAULT_WEIGHTS, Weights
from armforge.task import Task


def measure(spec: PolicySpec, targets: list[np.ndarray], *, payload_kg: float = 0.0,
            safety_factor: float = 1.0, weights: Weights = DEFAULT_WEIGHTS) -> dict[str, object]:
    """Per-goal outcomes and timings of `spec` on `targets` (the first design is a warm-up, not timed)."""
    def task(g: np.ndarray) -> Task:
        return Task.single(g.tolist(), payload_kg=payload_kg, safety_factor=safety_factor)

    design(task(targets[0]), weights, policy=spec)
    wall, cpu, reached, verified, hebi, masses, joints, objectives = [], [], [], [], [], [], [], []
    for g in targets:
        w0, c0 = time.perf_counter(), time.process_time()
        d = design(task(g), weights, policy=spec)
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
        e = d.evaluation
        reached.append(bool(d.reached))
        verified.append(bool(d.reached) and independently_reached(e.arrangement, e.reach.joint_angles, g,
                                                                  e.reach.tolerance_m))
        hebi.append(bool(d.reached) and bool(hebi_check(e.arrangement, e.reach.joint_angles, g, e.reach.tolerance_m,
                                                        payload_kg=payload_kg, safety_factor=safety_factor)["ok"]))
        masses.append(e.arrangement.mass_kg)
        joints.append(e.arrangement.n_joints)
        objectives.append(e.objective)
    return {"wall_s": wall, "cpu_s": cpu, "reached": reached, "verified": verified, "hebi": hebi,
            "masses": masses, "joints": joints, "objectives": objectives}


def summary(spec: PolicySpec, m: dict[str, list]) -> dict[str, object]:
    """The figures of one designer's measurements."""
    hit = [i for i, r in enumerate(m["reached"]) if r]
    return {"policy": str(spec.policy), "mode": spec.mode, "success": float(np.mean(m["reached"])),
            "independently_verified": float(np.mean(m["verified"])),
            "hebi_verified": float(np.mean(m["hebi"])),
            "median_ms": 1000 * float(np.median(m["wall_s"])), "p90_ms": 1000 * float(np.percentile(m["wall_s"], 90)),
            "median_cpu_ms": 1000 * float(np.median(m["cpu_s"])),
            "mean_mass_kg_reached": float(np.mean([m["masses"][i] for i in hit])) if hit else None,
            "mean_objective": float(np.mean(m["objectives"])), "mean_joints": float(np.mean(m["joints"]))}


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", default="hebi-x-dqn", help="shipped policy name or .pt path (default hebi-x-dqn)")
    p.add_argument("--mode", choices=DESIGN_MODES, default="search", help="how the policy designs (default search)")
    p.add_argument("--goals", type=int, default=500, help="number of goals (default 500)")
    p.add_argument("--stream", choices=tuple(STREAMS), default=DEFAULT_STREAM, help="goal stream (default test)")
    p.add_argument("--skip", type=int, default=0,
                   help="leave out the stream's first K goals, e.g. those a run selected its net on (default 0)")
    p.add_argument("--payload-kg", type=float, default=0.0, help="payload at the tool point, kg (default 0)")
    p.add_argument("--safety-factor", type=float, default=1.0, help="torque safety factor (default 1)")
    p.add_argument("--w-joints", type=float, default=DEFAULT_WEIGHTS.joints, help="w_J of F (default 0.025)")
    p.add_argument("--w-mass", type=float, default=DEFAULT_WEIGHTS.mass, help="w_M of F, per kg (default 0.1)")
    return p


def main() -> None:
    args = parser().parse_args()
    spec = PolicySpec(args.policy, args.mode)
    if args.goals < 1 or args.skip < 0:
        raise SystemExit("--goals must be at least 1 and --skip at least 0")
    targets = goals(args.stream, args.skip + args.goals)[args.skip:]
    weights = Weights(joints=args.w_joints, mass=args.w_mass)
    result = summary(spec, measure(spec, targets, payload_kg=args.payload_kg, safety_factor=args.safety_factor,
                                   weights=weights))
    print(json.dumps({**result, "stream": args.stream, "goals": args.goals, "skip": args.skip,
                      "payload_kg": args.payload_kg,
                      "weights": [weights.joints, weights.mass],
                      "safety_factor": args.safety_factor,
                      "load_average_1min": os.getloadavg()[0]}))


if __name__ == "__main__":
    main()
