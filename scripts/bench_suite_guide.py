"""Policy-guided search (or a policy's greedy rollout) on a task suite: tasks met, mean F, median design time.

`python scripts/bench_suite_guide.py --suite tool-down --policy FILE_OR_NAME [--count 50] [--stream validation]
[--mode search|greedy]`

For comparing guides (a shipped name such as hebi-x-dqn, or a .pt file such as a conditioned DQN not
shipped) on the suites of `armforge tasks generate` (armforge/experiments/suites.py) at the default
weights; each met task is checked again by yourdfpy's forward kinematics over the design's URDF at the
reported angles (`armforge.experiments.verify.task_verified`). Use the validation stream to choose;
`armforge bench designers --suite` reports the default designer on the test stream. `--mode greedy`
measures the learned designer alone (no search): a policy that reads tasks rolls out once for the whole
task, any other once per goal (`armforge.designers.facade.greedy_design`).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

from armforge.designers.facade import design
from armforge.designers.spec import PolicySpec
from armforge.experiments.suites import generate, stream_seed
from armforge.experiments.verify import task_verified
from armforge.objective import Weights


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suite", required=True, choices=["tool-down", "pick-place", "obstacle"])
    parser.add_argument("--policy", required=True, help="shipped policy name or .pt path")
    parser.add_argument("--mode", default="search", choices=["search", "greedy"])
    parser.add_argument("--count", type=int, default=50)
    parser.add_argument("--stream", default="validation", choices=["validation", "test"])
    args = parser.parse_args()
    tasks = generate(args.suite, stream_seed(args.stream), args.count)
    met, verified, objectives, seconds = 0, 0, [], []
    for suite_task in tasks:
        start = time.perf_counter()
        result = design(suite_task.task, Weights(), policy=PolicySpec(args.policy, args.mode))
        seconds.append(time.perf_counter() - start)
        met += bool(result.reached)
        verified += task_verified(result.evaluation)  # yourdfpy's kinematics over the URDF, not the reach check's
        objectives.append(result.evaluation.objective)
    print(json.dumps({"suite": args.suite, "stream": args.stream, "policy": args.policy, "mode": args.mode,
                      "tasks": len(tasks),
                      "met": met, "independently_verified": verified,
                      "mean_objective": round(statistics.mean(objectives), 4),
                      "median_design_s": round(statistics.median(seconds), 4)}))


if __name__ == "__main__":
    main()
