"""Why a task-conditioned hybrid misses multi-goal tasks greedily: are its links the problem, and can they be learned?

    .venv/bin/python scripts/probe_task_links.py search-arms --policy FILE --suite pick-place [--count 30]
    .venv/bin/python scripts/probe_task_links.py demos --run DIR --goals 2 [--epochs 1500]
    .venv/bin/python scripts/probe_task_links.py greedy-fit --policy FILE --suite pick-place [--count 50]

`search-arms`: for each task of a suite (validation stream), the default search's arm with every link
replaced by the one the policy's actor sets, bound to the task: how many of those arms still meet the task
(the reach check), and how far the actor's links are from the search's fitted ones. The modules are the
search's, so this measures the links alone.

`demos`: the demonstrated links of a training run (`demo_share`, its checkpoint.pt) for tasks of `--goals`
goals. First the run's own actor on them (how well it fits its training data); then a fresh three-layer MLP
(512 wide) trained on them offline, with a fifth of the tasks held out (a task's rows stay together): if
even that regressor does not predict held-out tasks' links, the demonstrations are not a function of the
task the data can teach. Errors: extension in mm, twist by its angle in degrees (medians, and the 90th
percentile of the extension).

`greedy-fit`: the policy's greedy arm for each task; where it misses, its links fitted to the whole task
(`link_fit.fit_task`, the default search's task fit, from the actor's links) and checked again, with the
search's stronger twins for an overloaded actuator: one arm, no search over modules. Tasks met greedily and
after the fit, mean F, median seconds per task.

Validation stream only, seeded (torch 0), one process (one torch thread): these diagnose; they are not
reported designer figures.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from armforge.arrangement import Arrangement, Slot
from armforge.designers.facade import design, greedy_design, load_designer
from armforge.designers.link_fit import fit_task
from armforge.designers.policy_search import BeamConfig, stronger_twins
from armforge.designers.spec import default_designer
from armforge.errors import ArmforgeError
from armforge.experiments.suites import SUITES, generate, stream_seed
from armforge.objective import Weights
from armforge.reach.cache import ReachCache
from armforge.reach.evaluation import evaluate
from armforge.rl.artifacts import load_checkpoint
from armforge.rl.hybrid import HybridPolicy
from armforge.rl.sac import to_bounds


def hybrid(path: Path) -> HybridPolicy:
    designer, _ = load_designer(path)
    if not isinstance(designer, HybridPolicy):
        raise SystemExit(f"{path} is not a hybrid policy")
    return designer


def angle_between(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """|a - b| as angles (rad), in [0, pi]."""
    d = torch.remainder(a - b, 2 * math.pi)
    return torch.minimum(d, 2 * math.pi - d)


def summary(tag: str, extension_m: torch.Tensor, twist_rad: torch.Tensor) -> str:
    mm = 1000 * extension_m.abs()
    return (f"{tag}: extension error median {mm.median():.1f} mm (p90 {mm.quantile(0.9):.1f}), "
            f"twist error median {math.degrees(float(twist_rad.median())):.1f} deg")


def search_arms(args: argparse.Namespace) -> None:
    designer = hybrid(args.policy)
    met, extension, twist = 0, [], []
    tasks = generate(args.suite, stream_seed("validation"), args.count)
    for suite_task in tasks:
        task = suite_task.task
        searched = design(task, Weights(), policy=default_designer()).evaluation.arrangement
        bound = designer.conditioned_on(task, Weights())
        arm = Arrangement.make(searched.catalog, [])
        for slot in searched.slots:
            if slot.values:
                _, (e, t) = bound.q_values(arm, list(task.goals[0].position_m))
                extension.append(e - slot.values[0])
                twist.append(float(angle_between(torch.tensor(t), torch.tensor(slot.values[1]))))
                slot = Slot(slot.index, (float(e), float(t)))
            arm = arm.append(slot)
        met += evaluate(arm, task, Weights(), cache=ReachCache(rng=np.random.default_rng(0))).reach.reached
    print(f"{args.suite}, first {len(tasks)} validation tasks: the search's arms with the actor's links meet {met}")
    print(summary(f"{len(extension)} links", torch.tensor(extension), torch.tensor(twist)))


def demos(args: argparse.Namespace) -> None:
    torch.manual_seed(0)
    torch.set_num_threads(1)  # small matrices: one thread is faster, and the run repeats exactly
    policy = hybrid(args.run / "policy.pt")
    if not policy.layout.task_conditioned:
        raise SystemExit(f"{args.run} was not trained with sample_tasks: its networks read no task")
    buffer = load_checkpoint(args.run / "checkpoint.pt")["learner"].get("demos")
    if buffer is None:
        raise SystemExit(f"{args.run} holds no demonstrations (trained without demo_imitation)")
    data = {k: torch.from_numpy(v) for k, v in buffer["data"].items()}
    rows = data["goals"][:, :, 0].sum(dim=1) == args.goals
    x = policy.layout.inputs(data["state"][rows], {k: v[rows] for k, v in data.items()})
    shown = torch.from_numpy(to_bounds(data["u"][rows].numpy(), policy.low, policy.high))  # (extension m, twist rad)
    extension, twist = shown[:, 0], shown[:, 1]
    with torch.no_grad():
        own = torch.from_numpy(to_bounds(policy.actor.greedy(x).numpy(), policy.low, policy.high))
    print(f"{len(shown)} demonstrated links of {args.goals}-goal tasks in {args.run}")
    print(summary("the run's actor", own[:, 0] - extension, angle_between(own[:, 1], twist)))

    assert x.goals is not None  # a task-conditioned layout's inputs
    goals = x.goals.reshape(len(shown), -1)
    features = torch.cat([x.context, x.variables.reshape(len(shown), -1), goals], dim=1)
    target = torch.stack([4 * extension, torch.cos(twist), torch.sin(twist)], dim=1).float()
    keys = torch.unique(goals.sum(dim=1))
    held = torch.isin(goals.sum(dim=1), keys[torch.randperm(len(keys))][: len(keys) // 5])
    net = torch.nn.Sequential(torch.nn.Linear(features.shape[1], 512), torch.nn.ReLU(), torch.nn.Linear(512, 512),
                              torch.nn.ReLU(), torch.nn.Linear(512, 512), torch.nn.ReLU(), torch.nn.Linear(512, 3))
    optimiser = torch.optim.Adam(net.parameters(), lr=1e-3)
    train = torch.nonzero(~held).squeeze(1)
    for _ in range(args.epochs):
        order = train[torch.randperm(len(train))]
        for start in range(0, len(order), 256):
            batch = order[start:start + 256]
            loss = ((net(features[batch]) - target[batch]) ** 2).mean()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
    with torch.no_grad():
        predicted = net(features)
    extension_error = (predicted[:, 0] - target[:, 0]) / 4
    twist_error = angle_between(torch.atan2(predicted[:, 2], predicted[:, 1]), torch.atan2(target[:, 2], target[:, 1]))
    for tag, part in ((f"offline MLP, {int((~held).sum())} training rows", ~held),
                      (f"offline MLP, {int(held.sum())} held-out rows", held)):
        print(summary(tag, extension_error[part], twist_error[part]))


def greedy_fit(args: argparse.Namespace) -> None:
    designer = hybrid(args.policy)
    weights, fit = Weights(), BeamConfig().task_fit
    greedy_met, met, objectives, seconds = 0, 0, [], []
    tasks = generate(args.suite, stream_seed("validation"), args.count)
    for suite_task in tasks:
        task = suite_task.task
        start = time.perf_counter()
        cache = ReachCache(rng=np.random.default_rng(0))
        evaluation = greedy_design(designer.conditioned_on(task, weights), task, weights, cache=cache)
        greedy_met += evaluation.reach.reached
        if not evaluation.reach.reached:
            fitted = fit_task(evaluation.arrangement, task, rng=np.random.default_rng(0), config=fit)
            arm = fitted.arrangement
            for _ in range(3):  # the fitted arm, then up to two stronger twins (as the search's `strengthen`)
                if arm is None:
                    break
                reach = cache.check_task(arm, task, until_miss=True, seeds=fitted.joint_angles)
                if reach.reached:
                    evaluation = evaluate(arm, task, weights, cache=cache)
                    break
                miss = next((r for r in reach.results if not r.reached), None)
                arm = None if miss is None else stronger_twins(arm, miss, task, weights)
        seconds.append(time.perf_counter() - start)
        met += evaluation.reach.reached
        objectives.append(evaluation.objective)
    print(f"{args.suite}, first {len(tasks)} validation tasks: met greedily {greedy_met}, after the fit {met}, "
          f"mean F {statistics.mean(objectives):.3f}, median {statistics.median(seconds):.3f} s per task")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    arms = commands.add_parser("search-arms", help="the search's arms with the actor's links")
    arms.add_argument("--policy", required=True, type=Path, help="a task-conditioned hybrid's .pt file")
    arms.add_argument("--suite", required=True, choices=list(SUITES))
    arms.add_argument("--count", type=int, default=30)
    shown = commands.add_parser("demos", help="how well the demonstrated links can be fitted")
    shown.add_argument("--run", required=True, type=Path, help="a training run's folder (policy.pt, checkpoint.pt)")
    shown.add_argument("--goals", type=int, default=2, choices=[1, 2, 3])
    shown.add_argument("--epochs", type=int, default=1500)
    fitted = commands.add_parser("greedy-fit", help="the greedy arm with its links fitted where it misses")
    fitted.add_argument("--policy", required=True, type=Path, help="a task-conditioned hybrid's .pt file")
    fitted.add_argument("--suite", required=True, choices=list(SUITES))
    fitted.add_argument("--count", type=int, default=50)
    args = parser.parse_args()
    if getattr(args, "count", 1) < 1 or getattr(args, "epochs", 1) < 1:
        parser.error("--count and --epochs must be at least 1")
    try:
        {"search-arms": search_arms, "demos": demos, "greedy-fit": greedy_fit}[args.command](args)
    except (ArmforgeError, OSError) as exc:  # e.g. a missing or unreadable file
        raise SystemExit(f"probe_task_links: {exc}") from None


if __name__ == "__main__":
    main()
