"""The link fit's analytic Jacobians against central differences of its own forward kinematics, its frame
heights against armforge.kinematics, and the floor lift of a task fit."""

from __future__ import annotations

import numpy as np
import pytest

from armforge.arrangement import Arrangement
from armforge.catalog import load_catalog
from armforge.designers.link_fit import FitConfig, fit_task
from armforge.errors import ConfigError
from armforge.goal import Goal
from armforge.kinematics import end_effector_position, frames
from armforge.reach.chain import Chain
from armforge.task import Task

HEBI = load_catalog("hebi-x")
ARMS = [
    ["X5-1", ("X5-link", (0.3, 1.0)), "X5-9", "X5-light-right", "X5-4", ("X5-link", (0.2, 2.5)), "gripper"],
    ["X8-9", "X5-heavy-left-outside", "X5-1", "X5-link-0.25-twist", "X5-1", "gripper"],
]


@pytest.mark.parametrize("names", ARMS)
def test_analytic_jacobian_matches_differences(names: list) -> None:
    chain = Chain(Arrangement.from_names(HEBI, names))
    rng = np.random.default_rng(0)
    n = chain.n_joints + 2 * chain.n_links
    for _ in range(5):
        links = np.column_stack([rng.uniform(0, 0.7, chain.n_links), rng.uniform(0, 6, chain.n_links)]).ravel()
        x = np.concatenate([rng.uniform(-3, 3, chain.n_joints), links])
        tip, jac = chain.tip_and_jacobian(x)
        assert tip == pytest.approx(chain.tip(x), abs=1e-12)
        numeric = np.column_stack([(chain.tip(x + d) - chain.tip(x - d)) / 2e-7 for d in np.eye(n) * 1e-7])
        assert np.abs(jac - numeric).max() < 1e-6


def test_chain_tip_is_the_kinematics_tool_point() -> None:
    arm = Arrangement.from_names(HEBI, ARMS[0])
    chain = Chain(arm)
    angles = np.array([0.4, -1.0, 2.0])
    links = np.array([v for s in arm.slots if s.values for v in s.values])
    assert chain.tip(np.concatenate([angles, links])) == pytest.approx(end_effector_position(arm, angles), abs=1e-9)


@pytest.mark.parametrize("names", ARMS)
def test_heights_are_the_moving_frames_and_their_gradients_derivatives(names: list) -> None:
    arm = Arrangement.from_names(HEBI, names)
    chain = Chain(arm)
    rng = np.random.default_rng(1)
    n = chain.n_joints + 2 * chain.n_links
    links = np.array(chain.start_links).ravel()  # every link's (extension, twist), presets' included
    for _ in range(4):
        angles = rng.uniform(-3, 3, chain.n_joints)
        x = np.concatenate([angles, links])
        heights, rows = chain.heights(x)
        # Every height is the z of a module frame's origin (armforge.kinematics, a second implementation), the
        # last one the tool's; every module frame after the first joint's is among them.
        zs = [float(f[2, 3]) for f in frames(arm, angles)]
        assert all(min(abs(h - z) for z in zs) < 1e-9 for h in heights)
        assert heights[-1] == pytest.approx(end_effector_position(arm, angles)[2], abs=1e-9)
        assert len(heights) >= chain.n_joints
        numeric = np.column_stack([(np.array(chain.heights(x + d)[0]) - np.array(chain.heights(x - d)[0])) / 2e-7
                                   for d in np.eye(n) * 1e-7])
        assert np.array(rows).shape == (len(heights), n)
        assert np.abs(np.array(rows) - numeric).max() < 1e-6


def test_a_fit_below_the_floor_margin_is_lifted_and_still_meets_its_goals() -> None:
    arm = Arrangement.from_names(HEBI, ["X5-1", ("X5-link", (0.25, 0.0)), "X5-1", ("X5-link", (0.25, 0.0)), "gripper"])
    task = Task((Goal((0.082, -0.396, 0.127)), Goal((-0.11, 0.207, 0.049))))

    def lowest(fit) -> float:
        """The lowest module frame after the base's output (which no joint moves) over the fit's poses, by
        armforge.kinematics (frames: each module's input frame, the first the world, then the tool)."""
        return min(float(f[2, 3]) for q in fit.joint_angles for f in frames(fit.arrangement, q)[2:])

    plain = fit_task(arm, task, rng=np.random.default_rng(0), config=FitConfig(starts=4, max_evaluations=40))
    lifted = fit_task(arm, task, rng=np.random.default_rng(0),
                      config=FitConfig(starts=4, max_evaluations=40, floor_margin_m=0.05))
    assert plain.arrangement is not None and lifted.arrangement is not None
    assert lowest(plain) < 0.02
    assert lowest(lifted) > 0.045
    for fit in (plain, lifted):
        assert len(fit.joint_angles) == 2
        for goal, q in zip(task.goals, fit.joint_angles, strict=True):
            assert np.linalg.norm(end_effector_position(fit.arrangement, q) - goal.array) < 0.5 * task.tolerance_m


def test_floor_margin_must_not_be_negative() -> None:
    with pytest.raises(ConfigError, match="floor_margin_m"):
        FitConfig(floor_margin_m=-0.01)
