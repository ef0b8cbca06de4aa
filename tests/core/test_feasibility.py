"""Feasibility of a pose: static torque (against a numpy implementation and HEBI's own model), the
continuous ratings with payload and safety factor, self-collision between non-neighbours, the floor."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Iterator

import hebi
import numpy as np
import pytest

from armforge.arrangement import Arrangement, Slot, allowed_next
from armforge.catalog import Catalog, load_catalog
from armforge.hrdf import to_hrdf
from armforge.kinematics import pose
from armforge.reach import CLEARANCE_RANGE_M, CONTACT_SLACK_M, ReachChecker, rating_nm
from armforge.reach.feasibility import GRAVITY_M_S2, home_verdict
from armforge.task import Sphere, Task
from armforge.urdf import joint_names, to_urdf

HEBI = load_catalog("hebi-x")
ANYWHERE = Task.single((0.0, 0.0, 0.0))
"""Feasibility does not depend on the goal: any one-goal task with the default requirements."""


@pytest.fixture(scope="module")
def checker() -> Iterator[ReachChecker]:
    with ReachChecker() as c:
        yield c


def random_arm(catalog: Catalog, rng: np.random.Generator) -> Arrangement:
    """A random valid arrangement (continuous links drawn over their ranges), with at least one joint."""
    while True:
        indices: list[int] = []
        while not indices or not catalog.modules[indices[-1]].is_end_effector:
            indices.append(int(rng.choice(np.flatnonzero(allowed_next(catalog, indices)))))
        slots = [Slot(i, tuple(float(rng.uniform(lo, hi)) for lo, hi in catalog.modules[i].variable_bounds))
                 for i in indices]
        arm = Arrangement.make(catalog, slots)
        if arm.n_joints:
            return arm


def angles(arm: Arrangement, q: np.ndarray) -> dict[str, float]:
    return dict(zip(joint_names(arm), q.tolist(), strict=True))


def numpy_holding_torques(urdf: str, q: np.ndarray, payload_kg: float = 0.0) -> np.ndarray:
    """Static holding torque per revolute joint (N m), from the URDF text by plain numpy.

    tau_j = z_j . sum over bodies i after joint j of (c_i - o_j) x (0, 0, m_i g), the payload a point
    mass at the end_effector frame's origin: the torque that balances gravity, independent of PyBullet.
    """
    root = ET.fromstring(urdf)
    inertial = {}
    for link in root.findall("link"):
        node = link.find("inertial")
        mass = float(node.find("mass").get("value")) if node is not None else 0.0
        xyz = [float(v) for v in node.find("origin").get("xyz").split()] if node is not None else [0.0] * 3
        inertial[link.get("name")] = (mass, np.array(xyz))
    by_parent = {j.find("parent").get("link"): j for j in root.findall("joint")}
    frame, name, k = np.eye(4), "base_link", 0
    bodies: list[tuple[int, float, np.ndarray]] = []  # (joints before it, mass, world centre of mass)
    axes: list[tuple[np.ndarray, np.ndarray]] = []
    while True:
        mass, com = inertial[name]
        bodies.append((len(axes), mass, frame[:3, :3] @ com + frame[:3, 3]))
        if name not in by_parent:
            break
        joint = by_parent[name]
        origin = joint.find("origin")
        frame = frame @ pose([float(v) for v in origin.get("xyz").split()],
                             [float(v) for v in origin.get("rpy").split()])
        if joint.get("type") == "revolute":
            axes.append((frame[:3, 3].copy(), frame[:3, 2].copy()))
            c, s = math.cos(q[k]), math.sin(q[k])
            frame = frame @ np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
            k += 1
        name = joint.find("child").get("link")
    bodies.append((len(axes), payload_kg, frame[:3, 3]))
    torque = np.zeros(len(axes))
    for j, (origin, axis) in enumerate(axes):
        for before, mass, com in bodies:
            if before > j:
                torque[j] += axis @ np.cross(com - origin, np.array([0.0, 0.0, mass * GRAVITY_M_S2]))
    return torque


def test_gravity_torques_equal_a_numpy_implementation_with_and_without_payload(checker):
    rng = np.random.default_rng(7)
    for _ in range(60):
        arm = random_arm(HEBI, rng)
        q = rng.uniform(-math.pi, math.pi, arm.n_joints)
        for payload in (0.0, 0.5, 2.0):
            task = Task.single((0.0, 0.0, 0.0), payload_kg=payload)
            ours = np.array(list(checker.feasibility(arm, angles(arm, q), task).torque_nm.values()))
            expected = numpy_holding_torques(to_urdf(arm), q, payload)
            np.testing.assert_allclose(ours, expected, rtol=1e-6, atol=1e-6, err_msg=str(arm.names))


def test_gravity_torques_equal_hebis_model_on_random_arms(checker):
    # HEBI's get_grav_comp_efforts takes the gravity vector itself (pointing down, m/s^2): with
    # (0, 0, 1) it returns -1/9.81 of the holding torque, as its C++ grav_comp helper shows.
    rng = np.random.default_rng(11)
    compared = 0
    for _ in range(150):
        arm = random_arm(HEBI, rng)
        model = hebi.robot_model.import_from_hrdf_string(to_hrdf(arm))
        assert model.dof_count == arm.n_joints
        q = rng.uniform(-math.pi, math.pi, arm.n_joints)
        expected = model.get_grav_comp_efforts(q, np.array([0.0, 0.0, -GRAVITY_M_S2]))
        ours = np.array(list(checker.feasibility(arm, angles(arm, q), ANYWHERE).torque_nm.values()))
        error = np.abs(ours - expected)
        assert np.all((error <= 1e-3) | (error <= 0.01 * np.abs(expected))), (arm.names, ours, expected)
        compared += arm.n_joints
    assert compared > 300


def test_ratio_is_torque_times_safety_factor_over_the_continuous_rating(checker):
    arm = Arrangement.from_names(HEBI, ["X5-1", "X5-light-right", "X5-4", ("X5-link", (0.4, 0.0)), "X5-1", "gripper"])
    q = np.array([0.0, 0.0, 0.0])
    plain = checker.feasibility(arm, angles(arm, q), ANYWHERE)
    careful = checker.feasibility(arm, angles(arm, q), Task.single((0, 0, 0), safety_factor=2.0))
    ratings = [rating_nm(m) for m in arm.modules if m.is_actuator]
    for (name, torque), rating in zip(plain.torque_nm.items(), ratings, strict=True):
        assert plain.torque_ratio[name] == pytest.approx(abs(torque) / rating)
        assert careful.torque_ratio[name] == pytest.approx(2.0 * abs(torque) / rating)
    assert ratings[1] == HEBI.module("X5-4").continuous_torque_nm == 4.0
    # the shoulder holds a 0.4 m link level: well within an X5-4's rating, until the payload grows
    shoulder = "slot2_X5-4_joint"
    assert plain.feasible and 0.1 < plain.torque_ratio[shoulder] < 1.0
    heavy = checker.feasibility(arm, angles(arm, q), Task.single((0, 0, 0), payload_kg=3.0))
    assert not heavy.feasible and heavy.reason.startswith(f"torque: {shoulder} must hold")
    assert heavy.torque_ratio[shoulder] > 1.0


def test_home_pose_pairs_are_neighbours_so_the_home_pose_never_self_collides(checker):
    rng = np.random.default_rng(3)
    for _ in range(150):
        arm = random_arm(HEBI, rng)
        result = checker.feasibility(arm, None, Task.single((0, 0, 0), floor=False))
        assert result.reason is None or not result.reason.startswith("self-collision"), (arm.names, result)


def _raw_distance(checker: ReachChecker, arm: Arrangement, a: int, b: int) -> float:
    """PyBullet's own signed distance between module slots a and b of the loaded body (links = slots)."""
    body = checker._arm_body(arm)
    points = checker._p().getClosestPoints(body.body_id, body.body_id, 10.0, linkIndexA=int(body.model.links[a]),
                                           linkIndexB=int(body.model.links[b]))
    return min(float(p[8]) for p in points)


def test_a_folded_arm_collides_with_itself_and_neighbours_do_not_count(checker):
    # the second link is twisted half a turn, so folding the elbow brings it back onto the first
    arm = Arrangement.from_names(HEBI, ["X5-9", "X5-light-right", "X5-9", ("X5-link", (0.3, 0.0)), "X5-9",
                                        ("X5-link", (0.3, math.pi)), "X5-1", "gripper"])
    rng = np.random.default_rng(0)
    folded = None
    for _ in range(400):
        q = rng.uniform(-math.pi, math.pi, arm.n_joints)
        result = checker.feasibility(arm, angles(arm, q), Task.single((0, 0, 0), floor=False))
        if result.reason and result.reason.startswith("self-collision"):
            folded = (q, result)
            break
    assert folded is not None, "no self-colliding pose among 400 random ones"
    q, result = folded
    assert not result.feasible and result.clearance_m < -CONTACT_SLACK_M
    model = checker._arm_body(arm).model
    assert model is not None
    names = result.reason.removeprefix("self-collision: ").split(" overlap")[0].split(" and ")
    a, b = (list(model.link_names).index(n) for n in names)
    assert b - a >= 2 and (a, b) in {tuple(p) for p in model.pairs.tolist()}
    assert _raw_distance(checker, arm, a, b) < -CONTACT_SLACK_M
    # chain neighbours touch (getClosestPoints ignores collision filters), yet never count
    assert _raw_distance(checker, arm, 0, 1) <= CONTACT_SLACK_M
    assert checker.feasibility(arm, None, Task.single((0, 0, 0), floor=False)).feasible


def test_nothing_but_the_base_below_the_floor(checker):
    arm = Arrangement.from_names(HEBI, ["X8-9", "X5-heavy-right-outside", "X8-9", ("X5-link", (0.3, 0.0)), "X5-9",
                                        "X5-link-0.25", "X5-9", "gripper"])
    down = angles(arm, np.array([0.0, -math.pi / 2, 0.0, 0.0]))  # the second joint turns the rest of the arm down
    below = checker.feasibility(arm, down, ANYWHERE)
    assert not below.feasible and below.reason.startswith("floor: ") and "below z = 0" in below.reason
    assert below.clearance_m < -CONTACT_SLACK_M
    assert checker.feasibility(arm, down, Task.single((0, 0, 0), floor=False)).reason is None
    # the base actuator stands on the floor (its housing touches z = 0) and is exempt
    home = checker.feasibility(arm, None, ANYWHERE)
    assert home.feasible and home.clearance_m > 0


def test_clearance_is_the_smallest_distance_among_checked_pairs_and_to_the_floor(checker):
    rng = np.random.default_rng(5)
    checked = 0
    while checked < 25:
        arm = random_arm(HEBI, rng)
        q = rng.uniform(-math.pi, math.pi, arm.n_joints)
        result = checker.feasibility(arm, angles(arm, q), ANYWHERE)
        model = checker._arm_body(arm).model
        assert model is not None
        p = checker._p()
        body = checker._arm_body(arm)
        distances = [_raw_distance(checker, arm, int(a), int(b)) for a, b in model.pairs]
        for i in model.above:
            points = p.getClosestPoints(body.body_id, checker._floor, 10.0, linkIndexA=int(model.links[i]))
            distances += [float(pt[8]) for pt in points]
        expected = min([*distances, model.constant_clearance_m, CLEARANCE_RANGE_M])
        if result.reason is None or not result.reason.startswith("torque"):  # complete verdicts only
            assert result.clearance_m == pytest.approx(expected, abs=1e-9), arm.names
            checked += 1


def test_an_infeasible_pose_is_a_value_and_json_ready(checker):
    arm = Arrangement.from_names(HEBI, ["X5-1", ("X5-link", (0.75, 0.0)), "gripper"])
    result = checker.feasibility(arm, None, Task.single((0, 0, 0), payload_kg=10.0))
    data = result.to_json()
    assert data["feasible"] is True  # the X5-1's axis is vertical: it holds no gravity torque at all
    sideways = Arrangement.from_names(HEBI, ["X5-1", "X5-light-right", "X5-1", ("X5-link", (0.75, 0.0)), "gripper"])
    result = checker.feasibility(sideways, None, Task.single((0, 0, 0), payload_kg=10.0))
    assert not result.feasible and result.reason.startswith("torque: slot2_X5-1_joint")
    assert set(result.to_json()) == {"feasible", "reason", "torque_nm", "torque_ratio", "clearance_m"}


def test_is_feasible_gives_feasibility_s_answer_whether_or_not_it_builds_the_full_model():
    """`is_feasible` first judges with every pair kept (no home-pose exclusions) and judges in full only a pose
    other than the home pose that this check refuses for a self-collision: its answer must be
    `feasibility(...).feasible` for every arm and pose, home or not, with and without the floor, and each of its
    ways must occur (passed, refused without the full model, judged in full)."""
    rng = np.random.default_rng(11)
    decided = {"passed": 0, "refused": 0, "in full": 0}
    with ReachChecker() as quick, ReachChecker() as full:
        for k in range(300):
            arm = random_arm(HEBI, rng)  # a new body each time, so the quick checker has no full model yet
            home = k % 3 == 0
            q = None if home else angles(arm, rng.uniform(-math.pi, math.pi, arm.n_joints))
            task = Task.single((0, 0, 0), floor=bool(k % 2))
            expected = full.feasibility(arm, q, task).feasible
            assert quick.is_feasible(arm, q, task) == expected, (arm.names, q, task.floor)
            way = "in full" if quick._arm_body(arm).model is not None else "passed" if expected else "refused"
            decided[way] += 1
    assert min(decided.values()) > 0, decided


def test_home_verdict_gives_pybullet_s_answer_wherever_it_decides():
    """`home_verdict` judges the home pose in numpy (torque from the catalog's masses, the floor from the
    URDF's shapes) without loading the arm: wherever it answers, the answer must be PyBullet's
    `feasibility(...).feasible`, on random arms of both catalogs with payloads, safety factors, with and
    without the floor. It must answer nearly always, each of its answers must occur (feasible, refused for
    torque, refused for the floor), and `is_feasible` must then load nothing."""
    rng = np.random.default_rng(5)
    catalogs = (HEBI, load_catalog("paper-mini"))
    answered: dict[str, int] = {"feasible": 0, "torque": 0, "floor": 0, "left to PyBullet": 0}
    with ReachChecker() as full, ReachChecker() as quick:
        for k in range(600):
            arm = random_arm(catalogs[k % 2], rng)
            task = Task.single((0, 0, 0), floor=bool(rng.random() < 0.8),
                               payload_kg=float(rng.choice([0.0, 0.0, 0.25, 1.0, 3.0])),
                               safety_factor=float(rng.choice([1.0, 1.0, 1.5, 2.0])))
            verdict = home_verdict(arm, task)
            expected = full.feasibility(arm, None, task)
            if verdict is None:
                answered["left to PyBullet"] += 1
                continue
            assert verdict == expected.feasible, (arm.names, task, expected.reason)
            answered["feasible" if verdict else expected.reason.split(":")[0]] += 1
            loads = quick.loads
            assert quick.is_feasible(arm, None, task) == verdict and quick.loads == loads
    assert min(answered["feasible"], answered["torque"], answered["floor"]) > 0, answered
    assert answered["left to PyBullet"] <= 0.05 * 600, answered
    arm = random_arm(HEBI, rng)
    assert home_verdict(arm, Task(Task.single((0, 0, 0)).goals, obstacles=(Sphere((1.0, 1.0, 1.0), 0.1),))) is None
