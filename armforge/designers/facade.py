"""The designer: a trained policy proposes an arrangement for a task; the reach check verifies it.

`design(task, weights, policy=PolicySpec(name_or_path, mode))` runs the policy the way its spec says
(`mode`: "search", the default, is policy-guided search under the user's weights; "greedy" is the
policy's greedy rollout), then reports the reach check's evaluation of the arm: what it prints is
measured, never the policy's own belief. The task is one goal plus its requirements (payload, safety
factor, floor: `armforge.task.Task`); a bare goal is the one-goal task. Reaching means a pose within
tolerance that is also feasible. If the arm does not reach, the design says so (reached false, the
real error and the reason). With no policy, the catalog's default designer for the task runs
(`default_designer`: on hebi-x the hybrid guides the search for a plain goal, the DQN for any other task).

A task may hold several goals, each with an optional tool axis or orientation, and obstacles. A policy
conditioned on the weights and the task (a DQN artifact whose metadata lists its "inputs", issue 14) is
bound to the design's task and weights first (`bind_designer`): its one greedy rollout, and every
Q-value the search asks for, are for the whole task under the user's weights. Older policies know goal
positions only, so: the greedy mode rolls the policy out once per goal and verifies each arm on the
whole task, keeping the best (`objective.preference`: every goal met first, then F); the search mode
asks the policy per goal (armforge/designers/policy_search.py).

Policies are artifact files (armforge.rl.artifacts.save_policy). Which class runs one is chosen by its
metadata["algorithm"] through `POLICY_TYPES`; another learner adds its own with
`register_policy_type("hybrid", factory)`. A factory takes (artifact, catalog or None) and returns an
object with `.catalog` and `.greedy(goal, weights, excluded=None) -> Arrangement` (and `q_values` for
search); `excluded` is the greedy mode's sound reach screen (`armforge.reach.bounds.prefix_screen`), which a
policy type may pass to `armforge.rl.rollout.greedy_rollout` or ignore.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from armforge.arrangement import Arrangement
from armforge.catalog import Catalog, load_catalog
from armforge.designers.shipped import resolve_policy
from armforge.designers.spec import DesignMode, PolicySpec, default_designer
from armforge.errors import PolicyError
from armforge.goal import Goal
from armforge.objective import DEFAULT_WEIGHTS, Weights
from armforge.reach import Evaluation, ReachCache, ReachChecker, evaluate
from armforge.reach.bounds import prefix_screen
from armforge.rl.artifacts import PolicyArtifact, load_policy
from armforge.rl.rollout import QPolicy, Screen
from armforge.task import Task


class Designer(Protocol):
    """What a policy type provides to the designer."""

    catalog: Catalog

    def greedy(self, goal: Sequence[float], weights: Weights | None = None,
               excluded: Screen | None = None) -> Arrangement: ...


PolicyFactory = Callable[[PolicyArtifact, Catalog | None], Designer]


def _dqn_factory(artifact: PolicyArtifact, catalog: Catalog | None) -> Designer:
    from armforge.rl.dqn import DQNPolicy

    return DQNPolicy.from_artifact(artifact, catalog)


def _hybrid_factory(artifact: PolicyArtifact, catalog: Catalog | None) -> Designer:
    from armforge.rl.hybrid import HybridPolicy

    return HybridPolicy.from_artifact(artifact, catalog)


POLICY_TYPES: dict[str, PolicyFactory] = {"dqn": _dqn_factory, "hybrid": _hybrid_factory}
"""metadata["algorithm"] -> factory building a Designer from a verified artifact."""


def register_policy_type(algorithm: str, factory: PolicyFactory) -> None:
    """Let `design` run artifacts whose metadata["algorithm"] is `algorithm`."""
    POLICY_TYPES[algorithm] = factory


@dataclass(frozen=True)
class PolicyInfo:
    """Which policy produced a design and how: its name, algorithm, design mode, file sha256 and command, and
    whether its networks read the design's weights (`reads_weights`; artifact metadata "inputs" lists
    "weights"). A policy that does not designs its arms for the weights it was trained with: in greedy mode the
    user's weights then change only the F reported, in search mode also which verified arm is returned."""

    name: str
    algorithm: str
    mode: DesignMode
    sha256: str
    path: str
    catalog: str
    command: str | None
    reads_weights: bool = True

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "algorithm": self.algorithm, "mode": self.mode, "sha256": self.sha256,
                "path": self.path, "catalog": self.catalog, "command": self.command,
                "reads_weights": self.reads_weights}


@dataclass(frozen=True)
class Design:
    """A verified design: the evaluation of the proposed arrangement plus the policy that proposed it."""

    evaluation: Evaluation
    policy: PolicyInfo

    @property
    def reached(self) -> bool:
        return self.evaluation.reach.reached

    def to_json(self) -> dict[str, Any]:
        """`evaluate`'s fields plus "policy"."""
        data = self.evaluation.to_json()
        data["policy"] = self.policy.to_json()
        return data


_loaded: dict[tuple[str, int, int, str | None], tuple[Designer, PolicyArtifact]] = {}


def load_designer(path: Path, catalog: Catalog | None = None) -> tuple[Designer, PolicyArtifact]:
    """The Designer for an artifact file (verified; cached per file identity in this process)."""
    try:
        stat = path.stat()
    except OSError:
        raise PolicyError(f"policy file {path} does not exist") from None
    key = (str(path.resolve()), stat.st_mtime_ns, stat.st_size, catalog.sha256 if catalog else None)
    cached = _loaded.get(key)
    if cached is not None:
        return cached
    artifact = load_policy(path, catalog=catalog)
    factory = POLICY_TYPES.get(artifact.algorithm)
    if factory is None:
        raise PolicyError(f"{path}: no designer for algorithm {artifact.algorithm!r} "
                          f"(known: {', '.join(sorted(POLICY_TYPES))})")
    designer = factory(artifact, catalog)
    _loaded[key] = (designer, artifact)
    return designer, artifact


def greedy_design(designer: Designer, task: Task, weights: Weights, *, cache: ReachCache,
                  name: str = "the policy", screened: bool = True) -> Evaluation:
    """The policy's greedy rollout for each goal's position, each verified on the whole task; the best
    by `Evaluation.preference` (the first rollout on ties). One goal: its one rollout, verified.

    `screened`: the rollouts skip modules after which the sound reach bound (`prefix_screen`) proves that
    no arm reaches every goal's position: no IK, no search, the policy's own order otherwise."""
    best: Evaluation | None = None
    seen: set[tuple[Any, ...]] = set()
    excluded = greedy_screen(designer, task) if screened else None
    for goal in task.goals:
        arrangement = designer.greedy(list(goal.position_m), weights, excluded)
        if not arrangement.slots:
            raise PolicyError(f"policy {name!r} proposed no module at all for goal {goal.to_json()}")
        if arrangement.slots in seen:
            continue
        seen.add(arrangement.slots)
        evaluation = evaluate(arrangement, task, weights, cache=cache)
        if best is None or evaluation.preference > best.preference:
            best = evaluation
    assert best is not None  # a task has at least one goal
    return best


def greedy_screen(designer: Designer, task: Task) -> Screen:
    """The greedy mode's screen for `task`: `prefix_screen` over at most the designer's number of modules."""
    catalog = designer.catalog
    return prefix_screen(task, catalog, getattr(designer, "max_modules", catalog.max_modules))


def bind_designer(designer: Designer, task: Task, weights: Weights) -> Designer:
    """A policy conditioned on the weights and the task (it has `conditioned_on`) bound to this design's
    `task` and `weights`, so that its greedy rollout and its Q-values (what policy_search reads) are for
    them; any other policy as it is."""
    bind = getattr(designer, "conditioned_on", None)
    return designer if bind is None else bind(task, weights)  # type: ignore[no-any-return]


def design(goal: Task | Goal | Sequence[float] | Mapping[str, Any], weights: Weights = DEFAULT_WEIGHTS, *,
           policy: PolicySpec | None = None, checker: ReachChecker | None = None,
           catalog: str | None = None) -> Design:
    """Design an arm for a task with a trained policy.

    `goal`: a Task, task JSON, a Goal or x, y, z in m (the one-goal task): validated here
    (`Task.parse`). `policy`: which policy and how it
    designs; None: the default designer of `catalog` (hebi-x when None). `catalog` (a name or path)
    must be the catalog the policy was trained for (PolicyError otherwise). The reported evaluation is
    the reach check's (within tolerance and feasible), under `weights`.
    """
    task = Task.parse(goal)
    expected = load_catalog(catalog) if catalog is not None else None
    if policy is None:
        policy = default_designer(None if expected is None else expected.name, task)
    elif not isinstance(policy, PolicySpec):
        raise PolicyError(f"policy must be a PolicySpec(name or path, mode), got {policy!r}")
    name, path = resolve_policy(policy.policy)
    designer, artifact = load_designer(path, expected)
    designer = bind_designer(designer, task, weights)
    if policy.mode == "search":
        if not isinstance(designer, QPolicy):
            raise PolicyError(f"policy {name!r} ({artifact.algorithm}) cannot search: it gives no Q-values")
        from armforge.designers.policy_search import policy_search

        cache = ReachCache(checker, rng=np.random.default_rng(0))
        evaluation = policy_search(designer, task, weights, cache=cache).evaluation
    else:
        evaluation = greedy_design(designer, task, weights, cache=ReachCache(checker), name=name)
    info = PolicyInfo(name, artifact.algorithm, policy.mode, artifact.sha256, str(path), designer.catalog.name,
                      artifact.metadata.get("command"), artifact.reads_weights)
    return Design(evaluation, info)
