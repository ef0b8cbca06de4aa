"""The swept bound of exact search (armforge/designers/exact_search.py): sound, tight for two joints, and
what it saves on paper-mini."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest

from armforge.arrangement import Arrangement, Slot, allowed_next
from armforge.catalog import Catalog, load_catalog
from armforge.designers.exact_search import ExactConfig, SearchResult, exact_search, node_of
from armforge.goal import Goal
from armforge.kinematics import end_effector_position, frames
from armforge.objective import Weights
from armforge.reach import ReachCache, ReachChecker

TOLERANCE_M = 0.02


@pytest.fixture(scope="module")
def checker() -> Iterator[ReachChecker]:
    with ReachChecker() as c:
        yield c


def _random_arm(catalog: Catalog, rng: np.random.Generator, joints: int | None = None) -> Arrangement:
    """A random complete arm of the catalog's discrete modules (with `joints` joints when given)."""
    discrete = [i for i, m in enumerate(catalog.modules) if not m.variables]
    while True:
        indices: list[int] = []
        while not indices or not catalog.modules[indices[-1]].is_end_effector:
            options = [j for j in np.flatnonzero(allowed_next(catalog, indices)) if j in discrete]
            indices.append(int(rng.choice(options)))
        arm = Arrangement.make(catalog, [Slot(i) for i in indices])
        if (joints is None and arm.n_joints >= 2) or arm.n_joints == joints:
            return arm


def _grid_distance(arm: Arrangement, goal: np.ndarray, steps: int) -> tuple[float, float]:
    """(smallest tool-to-goal distance over a steps x steps grid of a two-joint arm's angles, the grid's slack):
    forward kinematics composed per joint, independent of the bound's geometry."""
    zero = frames(arm)
    slots = [i for i, m in enumerate(arm.modules) if m.is_actuator]
    first, second, tool = zero[slots[0] + 1], zero[slots[1] + 1], zero[-1][:3, 3]
    between = np.linalg.inv(first) @ second  # joint 2's frame in joint 1's
    local = np.linalg.inv(second) @ np.append(tool, 1.0)  # the tool in joint 2's frame
    q = np.linspace(-math.pi, math.pi, steps, endpoint=False)
    c, s = np.cos(q), np.sin(q)
    # The tool in joint 2's frame turned by q2, then carried into joint 1's frame and turned by q1.
    p2 = np.stack([c * local[0] - s * local[1], s * local[0] + c * local[1], np.full(steps, local[2])])
    p1 = between[:3, :3] @ p2 + between[:3, 3:4]  # (3, steps): one column per q2
    x = c[:, None] * p1[0][None, :] - s[:, None] * p1[1][None, :]
    y = s[:, None] * p1[0][None, :] + c[:, None] * p1[1][None, :]
    world = first[:3, :3] @ np.stack([x.ravel(), y.ravel(), np.repeat(p1[2][None, :], steps, 0).ravel()]) \
        + first[:3, 3:4]
    distance = float(np.min(np.linalg.norm(world - goal[:, None], axis=0)))
    r1 = float(np.max(np.hypot(p1[0], p1[1])))
    r2 = float(np.hypot(local[0], local[1]))
    return distance, (r1 + r2) * math.pi / steps


@pytest.mark.parametrize("name", ["paper-mini", "hebi-x"])
def test_swept_bound_never_excludes_a_pose_within_tolerance(name: str) -> None:
    catalog = load_catalog(name)
    rng = np.random.default_rng(3)
    for _ in range(300):
        arm = _random_arm(catalog, rng)
        q = rng.uniform(-math.pi, math.pi, arm.n_joints)
        direction = rng.normal(size=3)
        goal = end_effector_position(arm, q) + direction / np.linalg.norm(direction) * rng.uniform(0, 0.0199)
        assert not node_of(arm, [goal]).swept_excluded(TOLERANCE_M), (arm.names, q.tolist())


def test_swept_bound_is_tight_for_two_joints() -> None:
    """For two-joint arms the bound excludes every goal an angle grid keeps further than the tolerance plus the
    grid's slack, and none that the grid brings within the tolerance."""
    catalog = load_catalog("paper-mini")
    rng = np.random.default_rng(4)
    kept = excluded = 0
    for _ in range(30):
        arm = _random_arm(catalog, rng, joints=2)
        # Near the arm's surface: a pose's tool point moved by up to 6 cm.
        point = end_effector_position(arm, rng.uniform(-math.pi, math.pi, 2))
        goal = point + rng.normal(size=3) * 0.03
        distance, slack = _grid_distance(arm, goal, 900)
        out = node_of(arm, [goal]).swept_excluded(TOLERANCE_M)
        if distance < TOLERANCE_M:
            assert not out, arm.names
            kept += 1
        elif distance > TOLERANCE_M + slack:
            assert out, (arm.names, distance)
            excluded += 1
    assert kept >= 3 and excluded >= 10, (kept, excluded)


def test_the_swept_bound_saves_paper_minis_misses(checker: ReachChecker) -> None:
    """A goal whose optimum has two joints: the search without the swept bound checks many cheaper two-joint arms
    that miss; with it, the same answer with (almost) none."""
    catalog = load_catalog("paper-mini")
    goal = Goal((0.09614405478133403, 0.33942587094233645, 0.30692818897248647))  # test goal 0
    result = exact_search(catalog, goal, cache=ReachCache(checker, rng=np.random.default_rng([0, 0])),
                          config=ExactConfig(refine=False))
    assert result.proven and result.evaluation.reach.reached
    assert result.evaluation.arrangement.n_joints == 2
    assert result.checked <= 2
    assert result.ik_calls < 40  # 1,171 before the swept bound (80 cheaper arms checked)


def test_a_cost_limit_keeps_the_answer_and_its_proof_and_expands_less(checker: ReachChecker) -> None:
    catalog = load_catalog("paper-mini")
    goal = Goal((0.09614405478133403, 0.33942587094233645, 0.30692818897248647))
    config = ExactConfig(refine=False)

    def run(max_cost: float | None) -> SearchResult:
        return exact_search(catalog, goal, cache=ReachCache(checker, rng=np.random.default_rng(0)), config=config,
                            max_cost=max_cost)

    free = run(None)
    optimum = Weights().cost(free.evaluation.arrangement)
    limited = run(optimum)
    assert limited.proven and limited.evaluation.arrangement.names == free.evaluation.arrangement.names
    assert limited.expansions < free.expansions / 3
    below = run(optimum - 1e-3)  # nothing that cheap reaches: the cheapest arm (a miss), and no proof
    assert not below.proven and not below.evaluation.reach.reached
