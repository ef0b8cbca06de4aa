import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from armforge.arrangement import Arrangement, Slot, allowed_next
from armforge.catalog import load_catalog
from armforge.kinematics import end_effector_position, max_reach_m
from armforge.reach import ReachChecker
from armforge.task import Task
from armforge.urdf import END_EFFECTOR_LINK, joint_names, link_name, to_urdf, urdf_file

HEBI = load_catalog("hebi-x")


# Positions worked out by hand from the module frames in ARCHITECTURE.md (X5 output 0.03105 m, X8 0.0451 m).
@pytest.mark.parametrize("names, angles, expected", [
    # actuator output at z = 0.0451, gripper tool point 0.08 further along z
    (["X8-9", "gripper"], [0.0], (0.0, 0.0, 0.1251)),
    # a 0.5 m link: output at (0.5, 0, 0.04) from the actuator output
    (["X8-9", "X5-link-0.5", "gripper"], [0.0], (0.5, 0.0, 0.1651)),
    # the same arm turned by 90 degrees about the vertical joint
    (["X8-9", "X5-link-0.5", "gripper"], [math.pi / 2], (0.0, 0.5, 0.1651)),
    # twisted link (pi/2): output at (0.25, -0.02, 0.02), its z axis along -y, so the gripper points -y
    (["X8-9", "X5-link-0.25-twist", "gripper"], [0.0], (0.25, -0.10, 0.0651)),
    # continuous link twisted by pi: output at (0.3, 0, 0), z flipped down
    (["X8-9", ("X5-link", (0.3, math.pi)), "gripper"], [0.0], (0.3, 0.0, -0.0349)),
    # light right bracket: output (0, -0.043, 0.04), next axis along -y; X5 offset 0.03105 then gripper 0.08
    (["X8-9", "X5-light-right", "X5-9", "gripper"], [0.0, 0.0], (0.0, -0.15405, 0.0851)),
    # ... and the second joint turns the gripper (which points along -y) about the -y axis: no change
    (["X8-9", "X5-light-right", "X5-9", "gripper"], [0.0, 1.0], (0.0, -0.15405, 0.0851)),
    # first joint by pi rotates the whole arm about z: y flips sign
    (["X8-9", "X5-light-right", "X5-9", "gripper"], [math.pi, 0.0], (0.0, 0.15405, 0.0851)),
    # heavy right-inside bracket (HEBI's): output (0, +0.0225, 0.055), next axis along -y
    (["X5-9", "X5-heavy-right-inside", "X5-4", "gripper"], [0.0, 0.0], (0.0, 0.0225 - 0.11105, 0.08605)),
    # heavy left-outside: output (0, +0.0375, 0.055), next axis along +y
    (["X5-9", "X5-heavy-left-outside", "X5-4", "gripper"], [0.0, 0.0], (0.0, 0.0375 + 0.11105, 0.08605)),
])
def test_forward_kinematics_by_hand(names, angles, expected):
    arm = Arrangement.from_names(HEBI, names)
    assert end_effector_position(arm, angles) == pytest.approx(expected, abs=1e-9)


def random_arrangement(rng: np.random.Generator, length: int) -> Arrangement:
    arm = Arrangement(HEBI, ())
    while len(arm) < length:
        choices = np.flatnonzero(allowed_next(HEBI, arm))
        choices = [c for c in choices if not HEBI.modules[c].is_end_effector] or list(choices)
        index = int(rng.choice(choices))
        module = HEBI.modules[index]
        values = tuple(float(rng.uniform(lo, hi)) for lo, hi in module.variable_bounds)
        arm = arm.append(Slot(index, values))
    return arm.append(Slot(HEBI.index("gripper")))


def test_pybullet_agrees_with_numpy_fk_including_twisted_links():
    rng = np.random.default_rng(3)
    with ReachChecker() as checker:
        for _ in range(25):
            arm = random_arrangement(rng, int(rng.integers(2, 9)))
            angles = rng.uniform(-math.pi, math.pi, arm.n_joints)
            named = dict(zip(joint_names(arm), angles, strict=True))
            assert checker.measure(arm, named) == pytest.approx(end_effector_position(arm, angles), abs=1e-5)


def test_urdf_is_deterministic_and_masses_add_up():
    rng = np.random.default_rng(7)
    for _ in range(10):
        arm = random_arrangement(rng, 6)
        text = to_urdf(arm)
        assert text == to_urdf(Arrangement.from_json(HEBI, arm.to_json()))
        assert text == to_urdf(arm)
        root = ET.fromstring(text)
        masses = [float(m.get("value")) for m in root.iter("mass")]
        assert sum(masses) == pytest.approx(arm.mass_kg, abs=1e-6)
        inertials = {link.get("name"): link.find("inertial") for link in root.iter("link")}
        for position, (module, slot) in enumerate(zip(arm.modules, arm.slots, strict=True)):
            inertial = inertials[link_name(position, module)]
            assert float(inertial.find("mass").get("value")) == pytest.approx(module.mass_for(slot.values))
            com = [float(v) for v in inertial.find("origin").get("xyz").split()]
            assert com == pytest.approx(module.com_for(slot.values), abs=1e-9)  # the catalog's, input frame
        links = [link.get("name") for link in root.iter("link")]
        assert links[0] == "base_link" and links[-1] == END_EFFECTOR_LINK
        revolute = [j.get("name") for j in root.iter("joint") if j.get("type") == "revolute"]
        assert revolute == joint_names(arm)


def test_urdf_parses_in_yourdfpy_with_the_same_kinematics(tmp_path: Path):
    yourdfpy = pytest.importorskip("yourdfpy")
    arm = Arrangement.from_names(HEBI, ["X8-9", "X5-light-right", "X5-9", ("X5-link", (0.4, 2.0)), "X5-1",
                                        "X5-link-0.25-twist", "gripper"])
    path = tmp_path / "arm.urdf"
    path.write_text(to_urdf(arm))
    robot = yourdfpy.URDF.load(str(path))
    assert robot.robot.name == "armforge_arm"
    assert [j.name for j in robot.robot.joints if j.type == "revolute"] == joint_names(arm)
    angles = [0.3, -1.2, 2.0]
    robot.update_cfg(dict(zip(joint_names(arm), angles, strict=True)))
    tool = robot.get_transform(END_EFFECTOR_LINK, "base_link")[:3, 3]
    assert tool == pytest.approx(end_effector_position(arm, angles), abs=1e-6)
    total = sum(link.inertial.mass for link in robot.robot.links if link.inertial is not None)
    assert total == pytest.approx(arm.mass_kg)


def test_max_reach_bounds_every_pose():
    rng = np.random.default_rng(11)
    for _ in range(20):
        arm = random_arrangement(rng, 5)
        bound = max_reach_m(arm)
        for _ in range(20):
            assert np.linalg.norm(end_effector_position(arm, rng.uniform(-4, 4, arm.n_joints))) <= bound + 1e-9


def test_urdf_file_is_content_addressed_and_written_once(tmp_path: Path):
    # PyBullet caches URDF files by path: two arms must never share a file name.
    short = to_urdf(Arrangement.from_names(HEBI, ["X8-9", "X5-link-0.25", "gripper"]))
    long = to_urdf(Arrangement.from_names(HEBI, ["X8-9", "X5-link-0.5", "gripper"]))
    a, b = urdf_file(short, tmp_path), urdf_file(long, tmp_path)
    assert a != b and a.read_text(encoding="utf-8") == short and b.read_text(encoding="utf-8") == long
    mtime = a.stat().st_mtime_ns
    assert urdf_file(short, tmp_path) == a and a.stat().st_mtime_ns == mtime  # not rewritten
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([a.name, b.name])  # no temporary left


def test_urdf_without_visuals_is_the_same_robot_and_checks_the_same():
    # The reach check loads the URDF without visuals: the same text but for the <visual> elements and the
    # materials, and the same reach result as a check of the full URDF.
    arm = Arrangement.from_names(HEBI, ["X5-4", "X5-light-left", "X5-9", ("X5-link", (0.31, 0.4)), "X5-1",
                                        "X5-heavy-right-inside", "X5-1", "gripper"])
    full, bare = to_urdf(arm), to_urdf(arm, visuals=False)
    root, stripped = ET.fromstring(full), ET.fromstring(bare)
    assert stripped.findall(".//visual") == [] and stripped.findall("material") == []
    for element in [*root.findall("material"), *root.findall(".//visual")]:
        for parent in root.iter():
            if element in list(parent):
                parent.remove(element)
    assert ET.tostring(root) == ET.tostring(stripped)
    with ReachChecker() as checker:
        for goal in (Task.parse([0.25, 0.1, 0.3]), Task.parse({"goals": [{"position": [0.1, -0.3, 0.2],
                                                                          "tool_axis": [0, 0, -1]}]})):
            assert checker.check(arm, goal) == checker.check(arm, goal, urdf=full)
