"""Reach for a task: orientation requirements, obstacles, several goals, and what the designs report."""

import math

import numpy as np
import pytest

from armforge.arrangement import Arrangement
from armforge.catalog import load_catalog
from armforge.experiments.verify import goal_independently_met, task_verified
from armforge.goal import Goal, axis_angle_deg, quaternion_from_rotation
from armforge.kinematics import frames
from armforge.objective import Weights
from armforge.reach import ReachCache, ReachChecker, evaluate
from armforge.reach.chain import Chain, spd_solve
from armforge.task import Box, Task
from armforge.urdf import joint_names, to_urdf

HEBI = load_catalog("hebi-x")
WRIST = Arrangement.from_names(HEBI, ["X8-9", "X5-light-right", "X8-9", "X5-link-0.25", "X5-9", "X5-link-0.25",
                                      "X5-4", "X5-light-right", "gripper"])
"""A turntable, three parallel pitch joints and a bracket turning the gripper: it can point the tool down."""
NO_WRIST = Arrangement.from_names(HEBI, ["X8-9", "X5-light-right", "X8-9", "X5-link-0.25", "X5-9", "X5-link-0.25",
                                         "X5-4", "gripper"])
"""The same without the last bracket: the gripper lies along the last pitch axis, always horizontal."""
DOWN = (0.0, 0.0, -1.0)


@pytest.fixture(scope="module")
def checker():
    with ReachChecker() as c:
        yield c


def down_task(position, **options) -> Task:
    return Task((Goal(position, tool_axis=DOWN, axis_tolerance_deg=10.0),), **options)


def test_a_tool_axis_is_met_by_an_arm_with_a_wrist_and_refused_without(checker):
    for position in [(0.3, 0.1, 0.1), (0.25, -0.2, 0.15), (-0.2, 0.3, 0.2)]:
        task = down_task(position)
        good = checker.check(WRIST, task)
        assert good.reached and good.axis_error_deg is not None and good.axis_error_deg <= 10.0
        assert good.position_error_m < 0.02 and good.orientation_error_deg is None
        assert good.tool_axis is not None and axis_angle_deg(good.tool_axis, DOWN) == pytest.approx(good.axis_error_deg)
        # the second implementation agrees on position and axis at the reported angles
        assert goal_independently_met(to_urdf(WRIST), good.joint_angles, task.goal, 0.02)
        # numpy FK at the reported angles: the tool frame's z is the reported axis
        z = frames(WRIST, [good.joint_angles[n] for n in joint_names(WRIST)])[-1][:3, 2]
        assert z == pytest.approx(good.tool_axis, abs=1e-6)
        bad = checker.check(NO_WRIST, task)
        assert not bad.reached and not bad.position_reached and bad.feasible is None
        assert bad.axis_error_deg is not None and bad.axis_error_deg > 80.0  # horizontal, whatever the pose
        assert "tool axis" in (bad.reason or "") and "10 degrees" in (bad.reason or "")
        # position alone is easy for it
        assert checker.check(NO_WRIST, Task.single(position)).reached


def test_a_full_orientation_taken_from_a_real_pose_is_reached(checker):
    rng = np.random.default_rng(3)
    reached = 0
    for _ in range(6):
        q = rng.uniform(-math.pi, math.pi, WRIST.n_joints)
        tool = frames(WRIST, q)[-1]
        if tool[2, 3] < 0.15:
            continue  # keep the arm off the floor
        goal = Goal(tuple(tool[:3, 3]), orientation=quaternion_from_rotation(tool[:3, :3]),
                    orientation_tolerance_deg=5.0)
        result = checker.check(WRIST, Task((goal,), floor=False), rng=np.random.default_rng(0))
        if result.position_reached:
            reached += 1
            assert result.orientation_error_deg is not None and result.orientation_error_deg <= 5.0
            assert result.axis_error_deg is not None and result.axis_error_deg <= result.orientation_error_deg + 1e-6
            assert goal_independently_met(to_urdf(WRIST), result.joint_angles, goal, 0.02)
    assert reached >= 2


def test_an_obstacle_in_the_pose_makes_it_infeasible_and_is_named(checker):
    task = Task.single((0.35, 0.0, 0.2), floor=False)
    free = checker.check(WRIST, task)
    assert free.reached
    # A slab under the whole reachable region but the goal: no pose that reaches avoids it.
    slab = Box((0.0, 0.0, 0.12), (2.0, 2.0, 0.1))
    blocked = checker.check(WRIST, Task(task.goals, floor=False, obstacles=(slab,)))
    assert not blocked.reached and blocked.position_reached and blocked.feasible is False
    assert blocked.reason is not None and blocked.reason.startswith("obstacle: ") and "obstacles[0]" in blocked.reason
    assert blocked.feasibility is not None and blocked.feasibility.clearance_m < 0
    # a small box beside the first pose: restarts find a pose clear of it, or the pose already is
    aside = Box((0.0, 0.3, 0.3), (0.1, 0.1, 0.1))
    around = checker.check(WRIST, Task(task.goals, floor=False, obstacles=(aside,)))
    assert around.reached and around.feasibility is not None and around.feasibility.clearance_m > -0.002


def test_a_task_of_several_goals_counts_each_and_reports_each(checker):
    near, far = (0.3, 0.1, 0.15), (2.0, 0.0, 0.5)
    task = Task((Goal(near, tool_axis=DOWN), Goal((0.1, -0.3, 0.2)), Goal(far)),
                payload_kg=0.1)
    cache = ReachCache(checker)
    evaluation = evaluate(WRIST, task, Weights(), cache=cache)
    reach = evaluation.reach
    assert [r.reached for r in reach.results] == [True, True, False]
    assert reach.goals_reached == 2 and reach.reach_fraction == pytest.approx(2 / 3) and not reach.reached
    assert evaluation.objective == pytest.approx(2 / 3 - Weights().cost(WRIST))
    assert reach.reason is not None and reach.reason.startswith("goals[2]: not reached")
    data = evaluation.to_json()
    assert data["reached"] is False and data["goals_reached"] == 2 and data["reach_fraction"] == pytest.approx(2 / 3)
    assert [g["position"] for g in data["goals"]] == [list(near), [0.1, -0.3, 0.2], list(far)]
    assert data["goals"][0]["axis_error_deg"] <= 10.0 and data["goals"][1]["axis_error_deg"] is None
    assert data["ik_solution"] == data["goals"][0]["ik_solution"] and data["task"]["payload_kg"] == 0.1
    assert data["position_error_m"] == max(g["position_error_m"] for g in data["goals"])
    assert not task_verified(evaluation)
    # each goal is cached as its own one-goal task: another task sharing a goal pays for it once
    checks = cache.checks
    evaluate(WRIST, Task((task.goals[1],), payload_kg=0.1), Weights(), cache=cache)
    assert cache.checks == checks
    # stopping at the first miss checks no further goals
    partial = ReachCache(checker).check_task(WRIST, Task((Goal(far), Goal(near))), until_miss=True)
    assert len(partial.results) == 1 and not partial.complete and not partial.reached


def test_a_one_goal_task_reads_as_its_single_result(checker):
    task = Task.single((0.3, 0.1, 0.15))
    evaluation = evaluate(WRIST, task, Weights(), cache=ReachCache(checker))
    single = ReachCache(checker).check(WRIST, task)
    assert evaluation.reach.reached == single.reached and evaluation.reach.joint_angles == single.joint_angles
    assert evaluation.reach.position_error_m == single.position_error_m and evaluation.reach.reason is None
    assert evaluation.objective == pytest.approx(1.0 - Weights().cost(WRIST)) and task_verified(evaluation)


def test_a_check_starts_from_its_seeds_and_keeps_its_own_starts_after_them(checker):
    names = joint_names(WRIST)
    rng = np.random.default_rng(5)
    poses: list[np.ndarray] = []
    while len(poses) < 2:  # feasible poses (above the floor, no collision), each the seed of its goal
        q = rng.uniform(-1.5, 1.5, WRIST.n_joints)
        if checker.feasibility(WRIST, dict(zip(names, q.tolist(), strict=True)), Task.single((0.3, 0.0, 0.2))).feasible:
            poses.append(q)
    tips = [frames(WRIST, q)[-1] for q in poses]
    task = Task(tuple(Goal(tuple(float(v) for v in t[:3, 3]), tool_axis=tuple(float(v) for v in t[:3, 2]),
                           axis_tolerance_deg=5.0) for t in tips))
    for goal, q in zip(task.goals, poses, strict=True):
        sub = task.with_goal(goal)
        seeded = checker.check(WRIST, sub, rng=np.random.default_rng(0), seeds=[q])
        assert seeded.reached and seeded.restarts == 0  # the first start, the seed, meets the goal
        assert seeded.position_error_m < 0.05 * task.tolerance_m
        # a seed far from any solution costs its own start, then the same starts as without seeds
        plain = checker.check(WRIST, sub, rng=np.random.default_rng(0))
        useless = checker.check(WRIST, sub, rng=np.random.default_rng(0), seeds=[np.full(WRIST.n_joints, 3.0)])
        if useless.restarts > 0:
            assert useless.reached == plain.reached and useless.restarts == plain.restarts + 1
            if plain.reached:  # the same start found the same pose (a miss reports the closest of all starts)
                assert useless.joint_angles == plain.joint_angles
    # the cache hands each goal its own seed
    reach = ReachCache(checker).check_task(WRIST, task, seeds=poses)
    assert [r.restarts for r in reach.results] == [0, 0] and reach.reached


def test_the_float_chain_equals_the_numpy_chain_and_its_jacobians_are_derivatives():
    arm = Arrangement.from_names(HEBI, ["X8-9", "X5-light-left", "X8-9", ("X5-link", (0.3, 0.7)), "X5-9",
                                        ("X5-link", (0.2, 2.0)), "X5-4", "X5-light-right", "gripper"])
    chain = Chain(arm)
    rng = np.random.default_rng(0)
    for _ in range(5):
        x = np.concatenate([rng.uniform(-3, 3, chain.n_joints), [0.3, 0.7, 0.2, 2.0]])
        pos, rot = chain.frame(x)
        fast_pos, fast_rot, turns = chain.pose_floats(x, jacobian=True)
        assert fast_pos == pytest.approx(pos.tolist(), abs=1e-12)
        assert fast_rot == pytest.approx(rot.ravel().tolist(), abs=1e-12)
        rows = np.array(Chain.jacobian_floats(len(x), fast_pos, fast_rot, turns, (0, 2)))
        for i in range(len(x)):
            step = np.zeros(len(x))
            step[i] = 1e-7
            p2, r2, _ = chain.pose_floats(x + step)
            r2m, r1m = np.array(r2).reshape(3, 3), np.array(fast_rot).reshape(3, 3)
            numeric = np.concatenate([(np.array(p2) - fast_pos), r2m[:, 0] - r1m[:, 0], r2m[:, 2] - r1m[:, 2]]) / 1e-7
            assert rows[:, i] == pytest.approx(numeric, abs=1e-5)


def test_spd_solve_agrees_with_numpy():
    rng = np.random.default_rng(1)
    for n in (1, 3, 8, 20, 40):
        j = rng.normal(size=(n + 4, n))
        a, b = j.T @ j + 0.1 * np.eye(n), rng.normal(size=n)
        assert spd_solve(a, b) == pytest.approx(np.linalg.solve(a, b), rel=1e-8, abs=1e-10)
