import math
import os
import subprocess
import sys

import numpy as np
import pytest

from armforge.arrangement import Arrangement
from armforge.catalog import load_catalog
from armforge.goal import Goal
from armforge.kinematics import end_effector_position
from armforge.objective import Weights
from armforge.reach import ReachCache, ReachChecker, ReachResult, evaluate
from armforge.task import Task
from armforge.urdf import joint_names

HEBI = load_catalog("hebi-x")
ARM = Arrangement.from_names(HEBI, ["X8-9", "X5-heavy-right-outside", "X8-9", ("X5-link", (0.3, 0.0)), "X5-9",
                                    "X5-link-0.25", "X5-9", "gripper"])


@pytest.fixture(scope="module")
def checker():
    with ReachChecker() as c:
        yield c


def feasible_angles(checker: ReachChecker, arm: Arrangement, rng: np.random.Generator) -> np.ndarray:
    """Random joint angles (rad) at which `arm` is feasible (redrawn until it is)."""
    while True:
        q = rng.uniform(-math.pi, math.pi, arm.n_joints)
        if checker.feasibility(arm, dict(zip(joint_names(arm), q.tolist(), strict=True)), Goal((0, 0, 0))).feasible:
            return q


def test_goals_made_by_forward_kinematics_of_feasible_poses_are_reached(checker):
    rng = np.random.default_rng(0)
    for i in range(30):
        goal = end_effector_position(ARM, feasible_angles(checker, ARM, rng))
        result = checker.check(ARM, Goal.parse(goal), rng=np.random.default_rng(i))
        assert result.reached, (goal, result)
        assert result.position_reached and result.feasible and result.reason is None
        assert result.position_error_m < 0.02
        # the reported angles really put the tool there (no trusting the IK)
        assert end_effector_position(ARM, list(result.joint_angles.values())) == pytest.approx(
            result.end_effector_m, abs=1e-5)
        assert np.linalg.norm(np.asarray(result.end_effector_m) - goal) == pytest.approx(result.position_error_m)


def test_out_of_reach_goal_is_a_result_not_an_exception(checker):
    result = checker.check(ARM, Goal((2.5, 0.0, 0.5)))
    assert not result.reached and not result.position_reached
    assert result.feasible is None and result.feasibility is None  # judged only on poses that reach
    assert result.reason.startswith("not reached: the closest pose found is")
    assert result.position_error_m > 1.0
    assert result.restarts > 0 and result.ik_calls > 0


# --- feasibility is part of reaching ---------------------------------------------------------------
LOW_GOAL = Goal((-0.414, -0.263, 0.24))
"""A goal ARM's first IK solution reaches with its elbow 27 mm through the floor (seed 0)."""


def test_the_search_goes_on_until_a_reaching_pose_is_also_feasible(checker):
    anywhere = checker.check(ARM, Task.single(LOW_GOAL, floor=False))
    assert anywhere.reached
    first = checker.feasibility(ARM, anywhere.joint_angles, Task.single(LOW_GOAL))
    assert not first.feasible and first.reason.startswith("floor: ")
    result = checker.check(ARM, Task.single(LOW_GOAL))
    assert result.reached and result.feasible and result.position_error_m < 0.02
    assert result.ik_calls > anywhere.ik_calls and result.restarts > anywhere.restarts
    assert checker.feasibility(ARM, result.joint_angles, Task.single(LOW_GOAL)).feasible
    assert end_effector_position(ARM, list(result.joint_angles.values())) == pytest.approx(
        result.end_effector_m, abs=1e-5)


def test_a_pose_that_reaches_but_cannot_hold_the_payload_does_not_count(checker):
    goal = Goal((0.3, 0.2, 0.2))
    light = checker.check(ARM, Task.single(goal))
    assert light.reached
    heavy = checker.check(ARM, Task.single(goal, payload_kg=8.0))
    assert heavy.position_reached and not heavy.reached and heavy.feasible is False
    assert heavy.reason.startswith("torque: ") and max(heavy.feasibility.torque_ratio.values()) > 1.0
    assert heavy.restarts == checker.settings.restarts  # every start was tried
    data = heavy.to_json()
    assert data["reached"] is False and data["position_reached"] is True and data["feasible"] is False
    assert set(data["torque_nm"]) == set(data["ik_solution"]) == set(joint_names(ARM))
    # F counts reach only for a feasible pose
    weights = Weights()
    with_payload = evaluate(ARM, Task.single(goal, payload_kg=8.0), weights, cache=ReachCache(checker))
    assert with_payload.objective == pytest.approx(-weights.cost(ARM))
    assert with_payload.to_json()["reason"] == heavy.reason


def test_reached_means_within_tolerance_and_feasible():
    with pytest.raises(ValueError, match="reached means"):
        ReachResult(True, 0.001, {}, (0.0, 0.0, 0.0), 1, 0, 0.02, position_reached=True, feasibility=None)
    with pytest.raises(ValueError, match="only for a pose that reaches"):
        ReachResult(False, 0.5, {}, (0.0, 0.0, 0.0), 1, 0, 0.02, position_reached=False,
                    feasibility=ReachChecker().feasibility(ARM, None, Goal((0, 0, 0))))


def test_a_short_arm_cannot_reach_far(checker):
    short = Arrangement.from_names(HEBI, ["X8-9", "X5-link-0.25", "gripper"])
    result = checker.check(short, Goal((0.6, 0.0, 0.1)))
    assert not result.reached and result.position_error_m > 0.2


def test_same_seed_same_answer():
    goal = Goal((0.2, -0.3, 0.35))
    with ReachChecker() as a, ReachChecker() as b:
        ra = a.check(ARM, goal, rng=np.random.default_rng(5))
        rb = b.check(ARM, goal, rng=np.random.default_rng(5))
    assert ra == rb


def test_no_stale_model_when_the_arrangement_changes(checker):
    # PyBullet caches URDF files by path; content-addressed names must give each arm its own body.
    short = Arrangement.from_names(HEBI, ["X8-9", "X5-link-0.25", "gripper"])
    long = Arrangement.from_names(HEBI, ["X8-9", "X5-link-0.5", "gripper"])
    assert checker.measure(short, {"slot0_X8-9_joint": 0.0}) == pytest.approx((0.25, 0, 0.1651), abs=1e-6)
    assert checker.measure(long, {"slot0_X8-9_joint": 0.0}) == pytest.approx((0.5, 0, 0.1651), abs=1e-6)


def test_body_cache_is_bounded_by_reset_not_remove():
    rng = np.random.default_rng(1)
    with ReachChecker(max_bodies=4) as checker:
        for _ in range(12):
            arm = Arrangement.from_names(HEBI, ["X8-9", ("X5-link", (float(rng.uniform(0.1, 0.7)), 0.0)), "gripper"])
            checker.check(arm, Goal((0.3, 0.0, 0.1)))
        assert checker.loads == 12
        assert len(checker._bodies) <= 4


def test_loaded_urdf_files_are_removed_and_the_scratch_folder_goes_with_the_checker(tmp_path):
    """Without urdf_dir, each arm's URDF is written into the checker's own folder and removed once loaded;
    closing removes the folder. With urdf_dir the files stay there (content-addressed)."""
    arms = [Arrangement.from_names(HEBI, ["X8-9", ("X5-link", (extension, 0.0)), "gripper"])
            for extension in (0.2, 0.3, 0.4)]
    with ReachChecker() as checker:
        for arm in arms:
            checker.check(arm, Goal((0.3, 0.0, 0.1)))
        assert checker.loads == 3
        folder = checker._scratch[1]
        assert folder.is_dir() and not any(folder.iterdir())
        pid = os.fork()
        if pid == 0:  # a forked child closing its copy of the checker leaves the parent's folder alone
            checker.close()
            os._exit(0)
        os.waitpid(pid, 0)
        assert folder.is_dir()
    assert not folder.exists()
    with ReachChecker(urdf_dir=tmp_path) as kept:
        for arm in arms:
            kept.check(arm, Goal((0.3, 0.0, 0.1)))
    assert len(list(tmp_path.glob("*.urdf"))) == 3


# --- the one reach cache --------------------------------------------------------------------------
def _one_link(extension_m: float) -> Arrangement:
    return Arrangement.from_names(HEBI, ["X8-9", ("X5-link", (extension_m, 0.0)), "gripper"])


def test_cache_key_holds_the_link_values(checker):
    # Two arms that differ only in a continuous link's extension: the old environment cache keyed
    # by module indices alone would have answered the second with the first one's result.
    goal = Goal((0.55, 0.0, 0.165))
    cache = ReachCache(checker)
    short, long = _one_link(0.1), _one_link(0.55)
    assert ReachCache.key(short, goal) != ReachCache.key(long, goal)
    assert not cache.check(short, goal).reached
    assert cache.check(long, goal).reached
    assert cache.checks == 2 and cache.hits == 0
    assert cache.check(long, goal) is cache.check(long, goal)
    assert cache.checks == 2 and cache.hits == 2


def test_cache_counts_ik_and_answers_far_goals_without_it_only_when_asked(checker):
    far = Goal((2.5, 0.0, 0.5))  # beyond any 3-module arm
    arm = _one_link(0.3)
    skipping = ReachCache(checker, skip_beyond_reach=True)
    result = skipping.check(arm, far)
    assert not result.reached and result.ik_calls == 0
    assert skipping.skipped_far == 1 and skipping.checks == 0 and skipping.ik_calls == 0
    checking = ReachCache(checker)
    result = checking.check(arm, far)
    assert not result.reached and result.ik_calls > 0
    assert checking.skipped_far == 0 and checking.checks == 1 and checking.ik_calls == result.ik_calls


def test_cache_key_holds_the_task(checker):
    goal = Goal((0.3, 0.2, 0.2))
    cache = ReachCache(checker)
    keys = {ReachCache.key(ARM, t) for t in (Task.single(goal), Task.single(goal, payload_kg=8.0),
                                              Task.single(goal, safety_factor=2.0), Task.single(goal, floor=False))}
    assert len(keys) == 4
    assert ReachCache.key(ARM, goal) == ReachCache.key(ARM, Task.single(goal))
    assert cache.check(ARM, goal).reached and not cache.check(ARM, Task.single(goal, payload_kg=8.0)).reached
    assert cache.checks == 2 and cache.hits == 0
    assert cache.check(ARM, Task.single(goal)) is cache.check(ARM, goal)
    assert cache.hits == 2


def test_cache_without_rng_answers_by_key_alone(checker):
    # rng=None: each check starts from seed 0, so the order of checks cannot change an answer.
    goals = [Goal((0.3, 0.1, 0.2)), Goal((0.1, -0.3, 0.25))]
    forward, backward = ReachCache(checker), ReachCache(checker)
    a = [forward.check(ARM, g) for g in goals]
    b = [backward.check(ARM, g) for g in reversed(goals)][::-1]
    assert a == b


def test_stdout_to_stderr_flushes_the_c_library_buffer():
    # With stdout a pipe, C stdio is fully buffered: a banner printed inside the redirect used to stay
    # in the buffer and reach the real stdout at exit, after the JSON. Python unbuffered or not.
    script = ("import ctypes, json\n"
              "from armforge.reach import stdout_to_stderr\n"
              "with stdout_to_stderr():\n"
              "    ctypes.CDLL(None).printf(b'argv[0]=\\n')\n"
              "print(json.dumps({'ok': 1}))\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == '{"ok": 1}\n'
    assert "argv[0]=" in proc.stderr


def test_checker_client_binds_each_function_once_and_still_disconnects():
    checker = ReachChecker()
    p = checker._p()
    assert p.getNumBodies is p.getNumBodies  # made once, not a new partial per access
    assert p.getNumBodies() >= 1  # the floor
    checker.close()
    assert p._client == -1  # disconnect still reaches the stock client
