"""The default designer's CPU per design in several code trees (or setting variants) run in lockstep.

`python scripts/bench_lockstep.py --suite pick-place --count 50 --stream validation LABEL=TREE[:VARIANT] ...`

Each LABEL=TREE starts one worker process that imports armforge from TREE (a clone's root, through
PYTHONPATH) and designs the same items (`--suite tool-down | pick-place | obstacle`, or `goals`: single goals
of `armforge.experiments.streams`) with `armforge.designers.facade.design` at the default weights, one item at
a time: every worker designs item i before any designs i + 1, and who goes first rotates, so a busy machine
slows all of them alike. Prints one JSON line per worker: tasks met, mean F, median and mean CPU ms per design
(`time.process_time`), median wall ms, how many designs are identical to the first worker's (sha256 of the
evaluation's repr: arm, every goal's result, F) and the load average while it ran. VARIANT (optional) changes
one setting, for measuring speed-ups that change designs: fits8 (`task_fits_after_success` 8,
`bracket_fits_after_success` 12), starts3 (`task_fit` with 3 starts), ori40 (40 evaluations per orientation
solve), restarts6 (6 pose restarts per oriented reach check).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import subprocess
import sys
import time
from typing import Any

VARIANTS = ("none", "fits8", "starts3", "ori40", "restarts6")


def _items(kind: str, count: int, stream: str) -> list[Any]:
    from armforge.experiments import streams
    from armforge.experiments.suites import generate, stream_seed

    if kind == "goals":
        return list(streams.goals(stream, count))
    return [t.task for t in generate(kind, stream_seed(stream), count)]


def _apply(variant: str) -> None:
    import functools

    import armforge.designers.policy_search as ps
    import armforge.reach.orientation as orientation
    from armforge.designers.link_fit import FitConfig
    from armforge.reach.checker import default_checker

    beam = ps.BeamConfig
    if variant == "fits8":
        ps.BeamConfig = functools.partial(beam, task_fits_after_success=8, bracket_fits_after_success=12)  # type: ignore[misc,assignment]
    elif variant == "starts3":
        ps.BeamConfig = functools.partial(beam, task_fit=FitConfig(starts=3, max_evaluations=40))  # type: ignore[misc,assignment]
    elif variant == "ori40":
        orientation.solve_orientation.__defaults__ = (40,)
    elif variant == "restarts6":
        default_checker().settings.pose_restarts = 6


def worker(kind: str, count: int, stream: str, variant: str) -> None:
    """Design item i for each index i read from stdin; one JSON line per design on stdout."""
    import armforge
    from armforge.designers.facade import design
    from armforge.objective import Weights

    _apply(variant)
    items = _items(kind, count, stream)
    design([0.3, 0.1, 0.2], Weights())  # warm: the policy file, the PyBullet client
    print(json.dumps({"ready": armforge.__file__}), flush=True)
    for line in sys.stdin:
        i = int(line)
        cpu, wall = time.process_time(), time.perf_counter()
        result = design(items[i], Weights())
        cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
        print(json.dumps({"cpu": cpu, "wall": wall, "met": bool(result.reached), "F": result.evaluation.objective,
                          "h": hashlib.sha256(repr(result.evaluation).encode()).hexdigest()}), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suite", required=True, choices=["tool-down", "pick-place", "obstacle", "goals"])
    parser.add_argument("--count", type=int, default=50)
    parser.add_argument("--stream", default="validation", choices=["validation", "test"])
    parser.add_argument("--worker", choices=VARIANTS, help=argparse.SUPPRESS)
    parser.add_argument("trees", nargs="*", help="LABEL=TREE[:VARIANT]")
    args = parser.parse_args()
    if args.worker is not None:
        worker(args.suite, args.count, args.stream, args.worker)
        return
    if not args.trees:
        parser.error("name at least one LABEL=TREE")
    procs: dict[str, subprocess.Popen[str]] = {}
    for spec in args.trees:
        label, _, rest = spec.partition("=")
        tree, _, variant = rest.partition(":")
        variant = variant or "none"
        if not label or not tree or variant not in VARIANTS:
            parser.error(f"bad worker {spec!r}: LABEL=TREE[:VARIANT], VARIANT one of {', '.join(VARIANTS)}")
        tree = os.path.abspath(tree)
        env = {**os.environ, "PYTHONPATH": tree}
        procs[label] = subprocess.Popen(
            [sys.executable, os.path.abspath(__file__), "--suite", args.suite, "--count", str(args.count),
             "--stream", args.stream, "--worker", variant], cwd=tree, env=env, text=True,
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
        ready = json.loads(procs[label].stdout.readline())  # type: ignore[union-attr]
        if not ready["ready"].startswith(tree + os.sep):
            parser.error(f"{label}: armforge came from {ready['ready']}, not from {tree}")
    labels = list(procs)
    rows: dict[str, list[dict[str, Any]]] = {label: [] for label in labels}
    loads = []
    for i in range(args.count):
        loads.append(os.getloadavg()[0])
        for label in labels[i % len(labels):] + labels[:i % len(labels)]:
            proc = procs[label]
            proc.stdin.write(f"{i}\n")  # type: ignore[union-attr]
            proc.stdin.flush()  # type: ignore[union-attr]
            rows[label].append(json.loads(proc.stdout.readline()))  # type: ignore[union-attr]
    for proc in procs.values():
        proc.stdin.close()  # type: ignore[union-attr]
        proc.wait()
    first = rows[labels[0]]
    for label, row in rows.items():
        print(json.dumps({
            "suite": args.suite, "stream": args.stream, "count": args.count, "worker": label,
            "met": sum(r["met"] for r in row), "mean_F": round(statistics.mean(r["F"] for r in row), 4),
            "median_cpu_ms": round(statistics.median(r["cpu"] for r in row) * 1000, 1),
            "mean_cpu_ms": round(statistics.mean(r["cpu"] for r in row) * 1000, 1),
            "median_wall_ms": round(statistics.median(r["wall"] for r in row) * 1000, 1),
            f"same_designs_as_{labels[0]}": sum(a["h"] == b["h"] for a, b in zip(row, first, strict=True)),
            "load": f"{min(loads):.2f}-{max(loads):.2f}"}), flush=True)


if __name__ == "__main__":
    main()
