"""Exact search: against brute force on a tiny catalog, the soundness of its bounds, CMA-ES refinement."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

import armforge
from armforge.arrangement import Arrangement, Slot, allowed_next
from armforge.catalog import Catalog, load_catalog, parse_catalog
from armforge.designers.exact_search import ExactConfig, dominated_modules, exact_search, refine_continuous
from armforge.experiments.streams import stream
from armforge.goal import GOAL_BOUND_M, Goal, quaternion_from_rotation
from armforge.kinematics import end_effector_position, frames
from armforge.objective import Weights
from armforge.reach import ReachCache, ReachChecker, reach_excluded
from armforge.reach.bounds import cone_excluded, prefix_screen, slot_reach_m, wrist_excluded
from armforge.task import Task

ACTUATOR = {"group": "actuator", "inputs": ["base", "mount"], "output": "flange", "output_offset_m": 0.05,
            "peak_torque_nm": 10.0, "continuous_torque_nm": 5.0}
PASSIVE = {"inputs": ["flange", "mount"], "output": "mount"}  # the paper's rule: non-actuators may connect
TINY = {
    "name": "tiny", "max_modules": 5, "interfaces": ["base", "flange", "mount"], "base_output": "base",
    "module": [
        {"name": "A", **ACTUATOR, "mass_kg": 0.4},
        {"name": "A-heavy", **ACTUATOR, "mass_kg": 0.6},
        {"name": "B", "group": "bracket", **PASSIVE, "mass_kg": 0.2, "output_xyz_m": [0.0, -0.05, 0.05],
         "output_rpy_rad": [math.pi / 2, 0.0, 0.0]},
        {"name": "L", "group": "link", **PASSIVE, "extension_m": 0.2, "twist_rad": 0.0},
        {"name": "E", "group": "end_effector", "inputs": ["flange", "mount"], "mass_kg": 0.1,
         "output_xyz_m": [0.0, 0.0, 0.05]},
    ],
}


@pytest.fixture(scope="module")
def tiny() -> Catalog:
    return parse_catalog(TINY, where="tiny")


@pytest.fixture(scope="module")
def checker() -> Iterator[ReachChecker]:
    with ReachChecker() as c:
        yield c


def complete_arrangements(catalog: Catalog) -> list[Arrangement]:
    """Every valid complete arrangement, by recursion over allowed_next (brute force)."""
    out: list[Arrangement] = []

    def walk(indices: list[int]) -> None:
        for j in np.flatnonzero(allowed_next(catalog, indices)):
            nxt = [*indices, int(j)]
            if catalog.modules[int(j)].is_end_effector:
                out.append(Arrangement.make(catalog, [Slot(i) for i in nxt]))
            else:
                walk(nxt)

    walk([])
    return out


@pytest.mark.slow
def test_exact_matches_brute_force_on_a_tiny_catalog(tiny: Catalog, checker: ReachChecker) -> None:
    arms = complete_arrangements(tiny)
    assert len(arms) > 50
    rng = np.random.default_rng(5)
    weights = Weights()
    # Goals reachable by construction (FK of random arms and angles), plus one far beyond every arm.
    goals = [Goal.parse(end_effector_position(arms[k], rng.uniform(-math.pi, math.pi, arms[k].n_joints)))
             for k in rng.choice(len(arms), 4, replace=False)] + [Goal((1.5, 0.0, 0.3))]
    for goal in goals:
        cache = ReachCache(checker, rng=np.random.default_rng(0))
        result = exact_search(tiny, goal, weights, cache=cache)
        reaching = [a for a in arms if cache.check(a, goal).reached]
        assert result.proven
        if reaching:
            best = min(weights.cost(a) for a in reaching)
            assert result.evaluation.reach.reached
            assert weights.cost(result.evaluation.arrangement) == pytest.approx(best)
            assert result.objective == pytest.approx(1.0 - best)
            # Its proof: every strictly cheaper arm misses (brute force agrees).
            cheaper = [a for a in arms if weights.cost(a) < best - 1e-12]
            assert not any(cache.check(a, goal).reached for a in cheaper)
            assert result.checked + result.excluded + result.prefixes_excluded > 0 or not cheaper
        else:
            assert not result.evaluation.reach.reached
            assert result.objective == pytest.approx(-min(weights.cost(a) for a in arms))
        # The dearer, kinematically identical actuator is never needed.
        assert "A-heavy" not in result.evaluation.arrangement.names


def test_dominated_modules_are_kinematic_twins(tiny: Catalog) -> None:
    assert dominated_modules(tiny, Weights()) == {1: 0}
    hebi = load_catalog("hebi-x")
    names = {hebi.modules[i].name for i in dominated_modules(hebi, Weights())}
    assert names == {"X5-4", "X5-9", "X8-9", "X8-16"}


def test_reach_bound_never_excludes_a_reachable_goal() -> None:
    catalog = load_catalog("hebi-x")
    rng = np.random.default_rng(0)
    discrete = [i for i, m in enumerate(catalog.modules) if not m.variables]
    tested = 0
    while tested < 300:
        indices: list[int] = []
        while not indices or not catalog.modules[indices[-1]].is_end_effector:
            options = [j for j in np.flatnonzero(allowed_next(catalog, indices)) if j in discrete]
            indices.append(int(rng.choice(options)))
        arm = Arrangement.make(catalog, [Slot(i) for i in indices])
        q = rng.uniform(-math.pi, math.pi, arm.n_joints)
        goal = end_effector_position(arm, q)
        if np.any(np.abs(goal) > 3):
            continue
        assert not reach_excluded(arm, goal + rng.normal(0, 0.005, 3) * 0.5), arm.names
        tested += 1


def test_prefix_bound_never_excludes_a_prefix_of_a_reaching_arm() -> None:
    """Every prefix of an arm that reaches a goal (its tool point at random joint angles) is kept by the
    screen greedy rollouts use (hebi-x's continuous link included); a short complete arm is excluded from a
    far goal that its one-joint prefix, with nine free slots, may still reach."""
    rng = np.random.default_rng(5)
    for name in ("hebi-x", "paper-mini"):
        catalog = load_catalog(name)
        tested = 0
        while tested < 150:
            arm = _random_arm(catalog, rng)
            goal = end_effector_position(arm, rng.uniform(-math.pi, math.pi, arm.n_joints))
            if len(arm.slots) > catalog.max_modules or np.any(np.abs(goal) > 3):
                continue
            screen = prefix_screen(Task.single(Goal(tuple(float(v) for v in goal))), catalog, catalog.max_modules)
            for k in range(1, len(arm.slots) + 1):
                assert not screen(Arrangement(catalog, arm.slots[:k])), (name, arm.names, k)
            tested += 1
    catalog = load_catalog("hebi-x")
    assert slot_reach_m(catalog) == pytest.approx(0.75 + 0.04)  # the continuous link at its longest
    far = prefix_screen(Task.single(Goal((0.0, 0.0, 1.5))), catalog, catalog.max_modules)
    assert far(Arrangement.from_names(catalog, ["X5-1", "gripper"]))
    assert not far(Arrangement.from_names(catalog, ["X5-1"]))


def test_reach_bound_is_exact_for_one_joint() -> None:
    catalog = load_catalog("paper-mini")
    arm = Arrangement.from_names(catalog, ["X8-9", "X5-link-0.325", "gripper"])
    on_circle = end_effector_position(arm, [1.0])
    assert not reach_excluded(arm, on_circle)
    assert reach_excluded(arm, on_circle + np.array([0.0, 0.0, 0.021]))
    assert not reach_excluded(arm, on_circle + np.array([0.0, 0.0, 0.019]))


def test_exact_on_paper_mini_is_fast_and_proven(checker: ReachChecker) -> None:
    goal = Goal((0.3, 0.2, 0.25))
    result = exact_search(load_catalog("paper-mini"), goal, cache=ReachCache(checker))
    assert result.proven and result.evaluation.reach.reached
    assert result.ik_calls > 0 and result.proof()["cheaper_checked"] == result.checked


def test_limits_end_the_proof_honestly(checker: ReachChecker) -> None:
    result = exact_search(load_catalog("paper-mini"), Goal((0.4, -0.4, 0.3)), cache=ReachCache(checker),
                          config=ExactConfig(max_expansions=5))
    assert not result.proven


def test_cma_refinement_keeps_reach_and_lowers_cost(checker: ReachChecker) -> None:
    catalog = load_catalog("hebi-x")
    arm = Arrangement.from_names(catalog, ["X5-1", "X5-link-0.5", "X5-1", "X5-link-0.5", "gripper"])
    # A planar arm (both axes vertical): a goal at the same height but closer in needs shorter links.
    goal = Goal.parse(end_effector_position(arm, [0.3, 0.8]) * np.array([0.8, 0.8, 1.0]))
    weights = Weights()
    cache = ReachCache(checker)
    assert cache.check(arm, goal).reached
    refined = refine_continuous(arm, goal, weights, cache=cache, link_index=catalog.index("X5-link"),
                                evaluations=60)
    assert refined is not None and refined.reach.reached
    assert refined.arrangement.names.count("X5-link") == 2
    refined.arrangement.validate()
    assert refined.objective > 1.0 - weights.cost(arm)


@pytest.mark.slow
def test_a_screen_skips_checks_and_ends_the_proof(checker: ReachChecker) -> None:
    mini = load_catalog("paper-mini")
    goal = Goal((0.25, -0.3, 0.2))
    full = exact_search(mini, goal, cache=ReachCache(checker))
    everything = exact_search(mini, goal, cache=ReachCache(checker), screen=lambda a: True)
    assert everything.evaluation.arrangement.slots == full.evaluation.arrangement.slots
    assert everything.proven == full.proven
    seen: list[Arrangement] = []

    def refuse(arrangement: Arrangement) -> bool:
        seen.append(arrangement)
        return False

    none = exact_search(mini, goal, cache=ReachCache(checker), screen=refuse)
    assert seen and none.checked == 0 and not none.proven


WEAK_AND_STRONG = {
    "name": "weak-and-strong", "max_modules": 5, "interfaces": ["base", "flange", "mount"], "base_output": "base",
    "module": [
        {"name": "A", **{**ACTUATOR, "peak_torque_nm": 0.2, "continuous_torque_nm": 0.1}, "mass_kg": 0.3},
        {"name": "A-strong", **ACTUATOR, "mass_kg": 0.5},
        {"name": "B", "group": "bracket", **PASSIVE, "mass_kg": 0.2, "output_xyz_m": [0.0, -0.05, 0.05],
         "output_rpy_rad": [math.pi / 2, 0.0, 0.0]},
        {"name": "L", "group": "link", **PASSIVE, "extension_m": 0.2, "twist_rad": 0.0},
        {"name": "E", "group": "end_effector", "inputs": ["flange", "mount"], "mass_kg": 0.1,
         "output_xyz_m": [0.0, 0.0, 0.05]},
    ],
}
"""A is a twin of A-strong (same kinematics and geometry) that cannot hold a link level (0.1 N m)."""


def test_a_twin_too_weak_to_hold_the_pose_brings_in_its_stronger_twin(checker: ReachChecker) -> None:
    catalog = parse_catalog(WEAK_AND_STRONG, where="weak-and-strong")
    assert dominated_modules(catalog, Weights()) == {1: 0}
    strong = Arrangement.from_names(catalog, ["A", "B", "A-strong", "L", "E"])
    weak = Arrangement.from_names(catalog, ["A", "B", "A", "L", "E"])
    goal = Goal.parse(end_effector_position(strong, [0.4, 0.3]))
    cache = ReachCache(checker, rng=np.random.default_rng(0))
    missed = cache.check(weak, goal)
    assert missed.position_reached and not missed.reached and missed.reason.startswith("torque: slot2_A_joint")
    result = exact_search(catalog, goal, cache=ReachCache(checker, rng=np.random.default_rng(0)))
    assert result.proven and result.evaluation.reach.reached and result.twin_variants > 0
    assert result.evaluation.arrangement.names == strong.names
    assert result.objective == pytest.approx(1.0 - Weights().cost(strong))
    # Brute force over every arrangement of the catalog agrees: nothing cheaper reaches feasibly.
    arms = complete_arrangements(catalog)
    assert not any(Weights().cost(a) < Weights().cost(strong) - 1e-12 and cache.check(a, goal).reached for a in arms)


def _random_arm(catalog: Catalog, rng: np.random.Generator) -> Arrangement:
    """A random complete arm by the connection rules, a continuous module's values drawn within bounds."""
    indices: list[int] = []
    while not indices or not catalog.modules[indices[-1]].is_end_effector:
        indices.append(int(rng.choice(np.flatnonzero(allowed_next(catalog, indices)))))
    return Arrangement(catalog, tuple(Slot(i, tuple(float(rng.uniform(lo, hi)) for lo, hi in
                                                    catalog.modules[i].variable_bounds)) for i in indices))


def _tilted(axis: np.ndarray, angle: float, rng: np.random.Generator) -> np.ndarray:
    """`axis` turned by `angle` rad about a random direction perpendicular to it."""
    side = np.cross(axis, rng.normal(size=3))
    side /= np.linalg.norm(side)
    return math.cos(angle) * axis + math.sin(angle) * side


def test_axis_bound_never_excludes_a_pose_that_meets_the_goal() -> None:
    """Goals met by construction (a random pose's tool point and axis, moved within both tolerances, or
    its rotation as an orientation) are never excluded; random axes at the same points sometimes are."""
    catalog = load_catalog("hebi-x")
    rng = np.random.default_rng(3)
    tested = excluded = cones = 0
    while tested < 400:
        arm = _random_arm(catalog, rng)
        tool = frames(arm, rng.uniform(-math.pi, math.pi, arm.n_joints))[-1]
        tolerance_m, tolerance_deg = float(rng.uniform(0.005, 0.03)), float(rng.uniform(1.0, 30.0))
        offset = rng.normal(size=3)
        position = tool[:3, 3] + offset / np.linalg.norm(offset) * tolerance_m * rng.uniform(0.0, 0.99)
        if np.any(np.abs(position) > GOAL_BOUND_M):
            continue
        axis = _tilted(tool[:3, 2], math.radians(tolerance_deg) * rng.uniform(0.0, 0.99), rng)
        world = frames(arm)
        joints = [i for i, m in enumerate(arm.modules) if m.is_actuator]
        met = [Goal(tuple(position), tool_axis=tuple(axis / np.linalg.norm(axis)), axis_tolerance_deg=tolerance_deg),
               Goal(tuple(position), orientation=quaternion_from_rotation(tool[:3, :3]),
                    orientation_tolerance_deg=tolerance_deg)]
        for goal in met:
            assert not wrist_excluded(world, joints, goal, tolerance_m), (arm.names, goal)
            assert not cone_excluded(world, joints, goal), (arm.names, goal)
        other = rng.normal(size=3)
        other_goal = Goal(tuple(position), tool_axis=tuple(other / np.linalg.norm(other)),
                          axis_tolerance_deg=tolerance_deg)
        excluded += wrist_excluded(world, joints, other_goal, tolerance_m)
        cones += cone_excluded(world, joints, other_goal)
        tested += 1
    assert excluded > 40 and cones > 10  # not vacuous: they prove many random axes unreachable


def test_axis_bound_on_one_joint_arms() -> None:
    """A one-joint hebi-x arm with the gripper on the flange points along its joint axis: up at the base,
    so it meets a tool-up goal on its axis and provably no tool-down goal (its position bound keeps both)."""
    catalog = load_catalog("hebi-x")
    arm = Arrangement.from_names(catalog, ["X5-1", "gripper"])
    tip = end_effector_position(arm)
    world, joints = frames(arm), [0]
    assert not reach_excluded(arm, tip)
    assert not wrist_excluded(world, joints, Goal(tuple(tip), tool_axis=(0.0, 0.0, 1.0)), 0.02)
    assert wrist_excluded(world, joints, Goal(tuple(tip), tool_axis=(0.0, 0.0, -1.0)), 0.02)
    for angle_deg, excluded in ((9.9, False), (10.1, True)):  # the cone about +z is exact for one joint
        axis = (math.sin(math.radians(angle_deg)), 0.0, math.cos(math.radians(angle_deg)))
        assert cone_excluded(world, joints, Goal(tuple(tip), tool_axis=axis, axis_tolerance_deg=10.0)) == excluded
    assert not wrist_excluded(world, joints, Goal(tuple(tip)), 0.02)  # no axis asked: no verdict


@pytest.fixture(scope="module")
def mini5() -> Catalog:
    """paper-mini's modules and rules with at most 5 modules an arm (121 arms), so brute force stays cheap."""
    data = tomllib.loads(Path(armforge.__file__).with_name("catalogs").joinpath("paper-mini.toml").read_text())
    return parse_catalog({**data, "max_modules": 5}, where="paper-mini (5 modules)")


def _posed_goals(catalog: Catalog, kind: str, count: int) -> list[Goal]:
    """Goals of `kind`: validation positions ("position"), or the tool frame of random arms at random
    angles ("axis": its point and z axis; "orientation": its point and rotation), reachable by construction."""
    if kind == "position":
        return [Goal(tuple(p)) for p in stream("validation").goals(count)]
    rng = np.random.default_rng(11)
    arms = [a for a in complete_arrangements(catalog) if a.n_joints >= 2]
    goals = []
    for k in rng.choice(len(arms), count, replace=False):
        tool = frames(arms[k], rng.uniform(-math.pi, math.pi, arms[k].n_joints))[-1]
        point = tuple(float(v) for v in tool[:3, 3])
        goals.append(Goal(point, tool_axis=tuple(float(v) for v in tool[:3, 2])) if kind == "axis" else
                     Goal(point, orientation=quaternion_from_rotation(tool[:3, :3])))
    return goals


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["position", "axis", "orientation"])
def test_bounded_search_finds_the_brute_force_optimum_on_paper_mini(kind: str, mini5: Catalog,
                                                                     checker: ReachChecker) -> None:
    """On paper-mini goals (validation positions; tool axes and orientations of random poses), the search with
    every bound returns the same answer as the same uniform-cost search with none (which checks every
    cheaper arm). Each check seeds its own IK (rng None), so a result depends on the arm and goal alone:
    the two agree unless a bound excluded an arm that reaches."""
    assert len(complete_arrangements(mini5)) == 121
    config = ExactConfig(refine=False, max_checks=200)
    pruned = by_axis = reached = 0
    for goal in _posed_goals(mini5, kind, 3):
        cache = ReachCache(checker)
        bounded = exact_search(mini5, goal, cache=cache, config=config)
        brute = exact_search(mini5, goal, cache=cache, config=dataclasses.replace(config, prune=False))
        assert bounded.proven and brute.proven
        assert bounded.evaluation.arrangement.names == brute.evaluation.arrangement.names
        assert bounded.evaluation.reach.reached == brute.evaluation.reach.reached
        assert brute.excluded == brute.prefixes_excluded == 0 and brute.checked >= bounded.checked
        pruned += bounded.excluded + bounded.prefixes_excluded
        by_axis += bounded.excluded_by_axis
        reached += bounded.evaluation.reach.reached
    assert pruned > 0 and reached > 0
    assert (by_axis > 0) == (kind != "position")
