"""Why a task-conditioned hybrid misses multi-goal tasks greedily: are its links the problem, and can they be learned?

    .venv/bin/python scripts/probe_task_links.py search-arms --policy FILE --suite pick-place [--count 30]
    .venv/bin/python scripts/probe_task_links.py demos --run DIR --goals 2 [--epochs 1500]
    .venv/bin/python scripts/probe_task_links.py greedy-fit --policy FILE --suite pick-place [--count 50]
    .venv/bin/python scripts/probe_task_links.py demo-starts --policy FILE [--tasks 2000] [--seed 21] [--twist 0]
        [--reach-check]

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

`demo-starts`: would consistent demonstrations be learnable? Two-goal tasks with a tool axis from the training
task sampler (pick-place's kind, `--seed`); for each, the default search's arm, and the same modules with every
link fitted to the task again from one start (`--extension`, `--twist`: the same for every task and link;
`fit_task`, one start, numpy kinematics only). The offline MLP of `demos` is then fitted, with a fifth of the
tasks held out, to the searched links and to the refitted ones, reading what the actor reads (the arm so far
and the task) or also the whole arm's modules (what the search knew when it chose the link); and, to see how
the error falls with data, to the refitted links from about half the training tasks. With `--reach-check`,
each held-out task's refitted arm is reach-checked (PyBullet) as refitted, with its links' predicted extension
and twist, and with either alone, to see which error makes the arm miss. `--policy` gives only the state layout.

Validation stream only (`demo-starts`: the training task stream), seeded (torch 0), one process (one torch
thread): these diagnose; they are not reported designer figures.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from armforge.arrangement import Arrangement, Slot
from armforge.designers.facade import design, greedy_design, load_designer
from armforge.designers.link_fit import FitConfig, fit_task
from armforge.designers.policy_search import BeamConfig, stronger_twins
from armforge.designers.spec import default_designer
from armforge.errors import ArmforgeError
from armforge.experiments.suites import SUITES, generate, stream_seed
from armforge.objective import Weights
from armforge.reach.cache import ReachCache
from armforge.reach.evaluation import evaluate
from armforge.rl.artifacts import load_checkpoint
from armforge.rl.envs.hybrid import clip_link_values
from armforge.rl.envs.modular import encode
from armforge.rl.hybrid import HybridPolicy, state_vector
from armforge.rl.sac import to_bounds
from armforge.rl.tasks import TaskMix, TrainingTasks
from armforge.task import Task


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
    if len(extension_m) == 0:
        return f"{tag}: no rows"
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
    keys = torch.unique(goals.sum(dim=1))
    held = torch.isin(goals.sum(dim=1), keys[torch.randperm(len(keys))][: len(keys) // 5])
    offline_fit("offline MLP", features, extension, twist, held, args.epochs)


def offline_fit(tag: str, features: torch.Tensor, extension: torch.Tensor, twist: torch.Tensor, held: torch.Tensor,
                epochs: int, unused: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """A fresh three-layer MLP (512 wide) fitted to (extension m, twist rad) from `features` on the rows neither
    `held` nor `unused`; prints its errors on those training rows and on the held-out rows and returns its
    (extension m, twist rad) for every row."""
    target = torch.stack([4 * extension, torch.cos(twist), torch.sin(twist)], dim=1).float()
    net = torch.nn.Sequential(torch.nn.Linear(features.shape[1], 512), torch.nn.ReLU(), torch.nn.Linear(512, 512),
                              torch.nn.ReLU(), torch.nn.Linear(512, 512), torch.nn.ReLU(), torch.nn.Linear(512, 3))
    optimiser = torch.optim.Adam(net.parameters(), lr=1e-3)
    training = ~held if unused is None else ~held & ~unused
    train = torch.nonzero(training).squeeze(1)
    for _ in range(epochs):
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
    for part, rows in (("training rows", training), ("held-out rows", held)):
        print(summary(f"{tag}, {int(rows.sum())} {part}", extension_error[rows], twist_error[rows]))
    return predicted[:, 0] / 4, torch.atan2(predicted[:, 2], predicted[:, 1])


class LinkRow(NamedTuple):
    """One demonstrated link of `demo-starts`: what the actor would read when setting it, and its values."""

    task: int
    """Index of its task among those the search met."""
    state: np.ndarray
    """The arm before the link (`state_vector`)."""
    modules: np.ndarray
    """The whole arm's modules, one-hot (what the search knew)."""
    values: np.ndarray
    """(extension m, twist rad)."""
    position: int
    """Its slot in the arm."""


def demo_starts(args: argparse.Namespace) -> None:
    torch.manual_seed(0)
    torch.set_num_threads(1)
    layout = hybrid(args.policy).layout
    if not layout.task_conditioned:
        raise SystemExit(f"{args.policy} was not trained with sample_tasks: its networks read no task")
    tasks = TrainingTasks(args.seed, TaskMix(multi_goal=1.0, max_goals=2, axis=1.0, payload=0.0))
    start_values = (args.extension, math.radians(args.twist))
    rows: dict[str, list[LinkRow]] = {"searched": [], "refitted": []}
    conditions: list[dict[str, np.ndarray]] = []
    kept: list[tuple[Task, Arrangement | None]] = []  # per task with rows: the task and its refitted arm
    met = refitted = 0
    for _ in range(args.tasks):
        task, _ = tasks.draw()
        made = design(task, Weights(), policy=default_designer()).evaluation
        if not made.reach.reached:
            continue
        met += 1
        arm = made.arrangement
        catalog, link = arm.catalog, arm.catalog.continuous_link
        if link is None:
            raise SystemExit(f"catalog {catalog.name} has no continuous link to fit")
        arms = {"searched": arm}
        canonical = Arrangement.make(catalog, [Slot(link, start_values) if catalog.modules[s.index].group == "link"
                                               else s for s in arm.slots])
        fit = fit_task(canonical, task, rng=np.random.default_rng(0), config=FitConfig(starts=1, max_evaluations=400))
        if fit.arrangement is not None:
            refitted += 1
            arms["refitted"] = fit.arrangement
        conditions.append(layout.condition(task, Weights()))
        kept.append((task, fit.arrangement))
        for name, built in arms.items():
            whole = encode([s.index for s in built.slots], len(catalog), layout.max_modules)
            prefix = Arrangement.make(catalog, [])
            for position, slot in enumerate(built.slots):
                module = catalog.modules[slot.index]
                if module.group == "link":
                    rows[name].append(LinkRow(len(conditions) - 1, state_vector(catalog, prefix, layout.max_modules),
                                              whole, np.array(module.link_extension_twist(slot.values)), position))
                prefix = prefix.append(slot)
    print(f"{args.tasks} training-stream two-goal tasks with a tool axis (seed {args.seed}): the search met {met}, "
          f"a fit from (extension {args.extension} m, twist {args.twist} deg) met {refitted} (numpy kinematics)")
    held_tasks = np.random.default_rng(0).permutation(len(conditions))[: len(conditions) // 5]
    with_refit = {r.task for r in rows["refitted"]}
    cases = (("searched links", "searched", None), ("refitted links", "refitted", None),
             ("searched links, refitted tasks", "searched", with_refit))
    for tag, name, only in cases:
        picked = [r for r in rows[name] if only is None or r.task in only]
        task_of = np.array([r.task for r in picked])
        condition = {k: np.stack([conditions[t][k] for t in task_of]) for k in conditions[0]}
        x = layout.inputs(np.stack([r.state for r in picked]), condition)
        assert x.goals is not None
        n = len(picked)
        values = torch.from_numpy(np.stack([r.values for r in picked]))
        held = torch.from_numpy(np.isin(task_of, held_tasks))
        base = [x.context, x.variables.reshape(n, -1), x.goals.reshape(n, -1)]
        modules = torch.from_numpy(np.stack([r.modules for r in picked])).float()
        for features, what in ((base, "the prefix"), (base + [modules], "the whole arm's modules")):
            torch.manual_seed(0)
            predicted = offline_fit(f"{tag}, reading {what}", torch.cat(features, dim=1), values[:, 0], values[:, 1],
                                    held, args.epochs)
            if name == "refitted" and what == "the prefix" and args.reach_check:
                reach_check(kept, picked, predicted, held)
        if name == "refitted":  # how the held-out error falls with the data: half the training tasks
            torch.manual_seed(0)
            unused = torch.from_numpy(np.isin(task_of, np.random.default_rng(1).permutation(len(conditions))
                                              [: len(conditions) // 2]))
            offline_fit(f"{tag}, reading the prefix, about half the training tasks", torch.cat(base, dim=1),
                        values[:, 0], values[:, 1], held, args.epochs, unused)


def reach_check(kept: list[tuple[Task, Arrangement | None]], picked: list[LinkRow],
                predicted: tuple[torch.Tensor, torch.Tensor], held: torch.Tensor) -> None:
    """Which error makes an arm miss: each held-out task's refitted arm with its links' predicted extension and
    twist, the predicted extension alone (the refitted twist) or the predicted twist alone, reach-checked against
    the task (PyBullet, as designs are), beside the refitted arm itself."""
    by_task: dict[int, list[tuple[int, float, float]]] = {}
    for row in torch.nonzero(held).squeeze(1).tolist():
        by_task.setdefault(picked[row].task, []).append(
            (picked[row].position, float(predicted[0][row]), float(predicted[1][row])))
    variants = ("the refitted arm", "predicted extension and twist", "predicted extension only",
                "predicted twist only")
    met = dict.fromkeys(variants, 0)
    for task_index, links in by_task.items():
        task, arm = kept[task_index]
        assert arm is not None  # a task with refitted rows has its refitted arm
        for variant in variants:
            slots = list(arm.slots)
            for position, extension, twist in links:
                e, t = clip_link_values(arm.catalog, (extension, twist % (2 * math.pi)))
                refitted_e, refitted_t = slots[position].values
                slots[position] = Slot(slots[position].index, (e if "extension" in variant else refitted_e,
                                                               t if "twist" in variant else refitted_t))
            checked = Arrangement.make(arm.catalog, slots)
            met[variant] += evaluate(checked, task, Weights(), cache=ReachCache(rng=np.random.default_rng(0))
                                     ).reach.reached
    print(f"held-out tasks met (reach check), of {len(by_task)}: " + ", ".join(f"{k} {v}" for k, v in met.items()))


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


def bounded(kind: Callable[[str], float], low: float, high: float = math.inf) -> Callable[[str], float]:
    """An argparse type: a finite `kind` (int or float) in [low, high], or an error naming the range."""
    def parse(text: str) -> float:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not (math.isfinite(value) and low <= value <= high):
            wanted = f"at least {low}" if high == math.inf else f"in [{low}, {high}]"
            raise argparse.ArgumentTypeError(f"{text} must be {wanted}")
        return value
    return parse


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    count = bounded(int, 1)

    def suite_probe(name: str, text: str, tasks: int) -> None:
        probe = commands.add_parser(name, help=text)
        probe.add_argument("--policy", required=True, type=Path, help="a task-conditioned hybrid's .pt file")
        probe.add_argument("--suite", required=True, choices=list(SUITES))
        probe.add_argument("--count", type=count, default=tasks)

    suite_probe("search-arms", "the search's arms with the actor's links", 30)
    shown = commands.add_parser("demos", help="how well the demonstrated links can be fitted")
    shown.add_argument("--run", required=True, type=Path, help="a training run's folder (policy.pt, checkpoint.pt)")
    shown.add_argument("--goals", type=int, default=2, choices=[1, 2, 3])
    shown.add_argument("--epochs", type=count, default=1500)
    suite_probe("greedy-fit", "the greedy arm with its links fitted where it misses", 50)
    starts = commands.add_parser("demo-starts", help="the search's two-goal links against links fitted from one start")
    starts.add_argument("--policy", required=True, type=Path, help="a task-conditioned hybrid's .pt file (its layout)")
    starts.add_argument("--tasks", type=bounded(int, 5), default=2000)
    starts.add_argument("--seed", type=bounded(int, 0), default=21, help="the training task stream's seed")
    starts.add_argument("--extension", type=bounded(float, 0.0, 0.75), default=0.15,
                        help="every link's start extension (m)")
    starts.add_argument("--twist", type=bounded(float, 0.0, 360.0), default=0.0, help="every link's start twist (deg)")
    starts.add_argument("--epochs", type=count, default=600)
    starts.add_argument("--reach-check", action="store_true",
                        help="also reach-check held-out tasks' refitted arms with predicted links")
    args = parser.parse_args()
    try:
        {"search-arms": search_arms, "demos": demos, "greedy-fit": greedy_fit,
         "demo-starts": demo_starts}[args.command](args)
    except (ArmforgeError, OSError) as exc:  # e.g. a missing or unreadable file
        raise SystemExit(f"probe_task_links: {exc}") from None


if __name__ == "__main__":
    main()
