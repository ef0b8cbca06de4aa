"""design(): a policy designs as its PolicySpec says, verified by the reach check; the default designer,
policy resolution and the registry of policy types."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from armforge.arrangement import Arrangement
from armforge.catalog import load_catalog
from armforge.designers import (
    DEFAULT_DESIGNERS,
    PLAIN_GOAL_DESIGNERS,
    PolicySpec,
    default_designer,
    plain_goal,
    resolve_policy,
    shipped_policies,
    shipped_policy_path,
)
from armforge.designers import facade as design_module
from armforge.designers.facade import design, register_policy_type
from armforge.errors import GoalError, PolicyError
from armforge.goal import Goal
from armforge.kinematics import end_effector_position
from armforge.objective import Weights
from armforge.reach import ReachChecker
from armforge.rl.dqn import train_dqn
from armforge.task import Task
from armforge.urdf import joint_names

GOAL = [0.3, 0.2, 0.25]
EVALUATE_FIELDS = {"arrangement", "reached", "position_error_m", "joints", "mass_kg", "objective",
                   "ik_solution", "urdf"}


@pytest.fixture(scope="module")
def policy_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("mini-dqn")
    result = train_dqn(catalog="paper-mini", episodes=120, seed=1, weights=Weights(), out_dir=out,
                       hyperparameters={"goal_m": GOAL, "random_episodes": 30, "temperature_decay": 30.0,
                                        "learning_starts": 64, "validate_every": 1000, "target_update_every": 50})
    return result.policy_path


def test_design_is_verified_and_honest(policy_path: Path) -> None:
    result = design(GOAL, Weights(0.05, 0.2), policy=PolicySpec(policy_path, "greedy"))
    data = result.to_json()
    assert set(data) >= EVALUATE_FIELDS
    assert data["policy"]["algorithm"] == "dqn" and data["policy"]["catalog"] == "paper-mini"
    assert data["policy"]["mode"] == "greedy" and data["policy"]["name"] == policy_path.stem
    assert len(data["policy"]["sha256"]) == 64
    assert data["weights"] == {"joints": 0.05, "mass": 0.2}
    # Anyone loading the printed arm and applying the printed angles measures the same error.
    with ReachChecker() as checker:
        tip = checker.measure(result.evaluation.arrangement, data["ik_solution"])
    error = float(np.linalg.norm(tip - np.array(GOAL)))
    assert error == pytest.approx(data["position_error_m"], abs=1e-6)
    assert data["reached"] == (error < data["tolerance_m"])
    arm = result.evaluation.arrangement
    assert data["objective"] == pytest.approx(data["reached"] - 0.05 * arm.n_joints - 0.2 * arm.mass_kg)


def test_unreachable_goal_is_a_result_not_an_error(policy_path: Path) -> None:
    result = design([2.9, 2.9, 2.9], policy=PolicySpec(policy_path, "greedy"))
    assert result.reached is False and result.to_json()["position_error_m"] > 1.0


REACHABLE_GOALS_M = [(-0.3104, -0.1781, 0.474), (0.4999, -0.205, 0.471), (0.0867, 0.4231, 0.0805),
                     (0.3351, -0.3527, 0.3782), (-0.3875, -0.0327, 0.3902), (0.4363, -0.4409, 0.3631)]
"""Goals in the paper's box, 0.15-0.8 m from the base, that hebi-x arms can reach (the default designer
reached each when this test was written: 28 of the 30 seeded goals they were drawn from)."""


def test_every_catalog_default_designer_is_shipped_and_searches() -> None:
    assert set(DEFAULT_DESIGNERS) == {"hebi-x", "paper-mini"}
    for catalog, spec in DEFAULT_DESIGNERS.items():
        assert spec.mode == "search" and spec.policy in shipped_policies(), catalog
        assert shipped_policy_path(str(spec.policy)).is_file()
    assert default_designer() == DEFAULT_DESIGNERS["hebi-x"]
    for catalog, spec in PLAIN_GOAL_DESIGNERS.items():
        assert catalog in DEFAULT_DESIGNERS and spec.mode == "search" and spec.policy in shipped_policies()


def test_the_default_designer_chooses_its_guide_by_the_task() -> None:
    """The hybrid guides the search for a plain goal on hebi-x (where it was measured to beat the DQN), the DQN for
    every other task; a catalog without a plain-goal entry keeps its one default."""
    plain = Task.single((0.3, 0.2, 0.2))
    assert plain_goal(Task.single((0.3, 0.2, 0.2), safety_factor=2.0))  # the hybrid won at safety factors 1-10 too
    others = [Task.single(Goal((0.3, 0.2, 0.2), tool_axis=(0, 0, -1))),
              Task.single((0.3, 0.2, 0.2), payload_kg=0.5),
              Task.parse({"goals": [{"position": [0.3, 0.2, 0.2]}, {"position": [0.2, -0.2, 0.3]}]}),
              Task.parse({"goals": [{"position": [0.3, 0.2, 0.2]}],
                          "obstacles": [{"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.05}}]})]
    assert plain_goal(plain) and not any(plain_goal(t) for t in others)
    assert default_designer("hebi-x", plain) == PolicySpec("hebi-x-hybrid") == PLAIN_GOAL_DESIGNERS["hebi-x"]
    assert all(default_designer("hebi-x", t) == DEFAULT_DESIGNERS["hebi-x"] for t in others)
    assert default_designer("paper-mini", plain) == DEFAULT_DESIGNERS["paper-mini"]
    assert design(plain).policy.name == "hebi-x-hybrid"
    assert design(others[1]).policy.name == "hebi-x-dqn"


def test_default_designer_reaches_checked_by_numpy_kinematics() -> None:
    # The second implementation: armforge.kinematics' numpy forward kinematics at the reported angles,
    # not the PyBullet path the designer verified with.
    for goal in REACHABLE_GOALS_M:
        data = design(goal).to_json()
        assert data["policy"]["name"] == "hebi-x-hybrid" and data["policy"]["mode"] == "search"  # a plain goal
        assert data["arrangement"]["catalog"] == "hebi-x"
        assert data["reached"], (goal, data["position_error_m"])
        arm = Arrangement.from_json(load_catalog("hebi-x"), data["arrangement"])
        angles = [data["ik_solution"][name] for name in joint_names(arm)]
        tip = end_effector_position(arm, angles)
        assert float(np.linalg.norm(tip - np.array(goal))) < data["tolerance_m"], goal
        assert tip == pytest.approx(data["end_effector_m"], abs=1e-6)
    assert "armforge train hybrid" in (data["policy"]["command"] or "")
    assert data["policy"]["reads_weights"] is False  # the hybrid guide is weight-blind; the search is not
    axis = design(Goal(REACHABLE_GOALS_M[0], tool_axis=(1, 0, 0))).to_json()
    assert axis["policy"]["name"] == "hebi-x-dqn" and "armforge train dqn" in (axis["policy"]["command"] or "")
    assert axis["policy"]["reads_weights"] is True  # the conditioned DQN designs for the user's weights


def test_a_design_says_when_its_policy_ignores_the_weights() -> None:
    """The shipped hybrid is not conditioned on the weights: its greedy arm is the same under other weights, only
    F changes, and the design says so (policy.reads_weights false)."""
    spec = PolicySpec("hebi-x-hybrid", "greedy")
    light = design((0.3, 0.2, 0.2), Weights(0.025, 0.1), policy=spec).to_json()
    heavy = design((0.3, 0.2, 0.2), Weights(1.0, 1.0), policy=spec).to_json()
    assert light["policy"]["reads_weights"] is False and heavy["policy"]["reads_weights"] is False
    assert light["arrangement"] == heavy["arrangement"] and light["objective"] > heavy["objective"]


def test_bad_policy_inputs_are_refused(policy_path: Path, tmp_path: Path) -> None:
    with pytest.raises(PolicyError, match="unknown policy 'nope'"):
        design(GOAL, policy=PolicySpec("nope"))
    with pytest.raises(PolicyError, match="does not exist"):
        design(GOAL, policy=PolicySpec(tmp_path / "missing.pt"))
    with pytest.raises(PolicyError, match="trained for catalog 'paper-mini'"):
        design(GOAL, policy=PolicySpec(policy_path, "greedy"), catalog="hebi-x")
    with pytest.raises(PolicyError, match="must be a PolicySpec"):
        design(GOAL, policy=str(policy_path))  # type: ignore[arg-type]
    with pytest.raises(PolicyError, match="mode must be one of greedy, search"):
        PolicySpec("hebi-x-dqn", "fast")  # type: ignore[arg-type]
    with pytest.raises(PolicyError, match="no default designer for catalog 'no-such'"):
        default_designer("no-such")
    with pytest.raises(PolicyError, match="unknown policy"):
        resolve_policy("no-such-policy")
    with pytest.raises(GoalError):
        design([float("nan"), 0, 0], policy=PolicySpec(policy_path, "greedy"))


def test_designer_specs_import_no_learner() -> None:
    # The service validates a registry version's mode with armforge.designers: it must stay torch-free.
    code = "import sys, armforge.designers; print('torch' in sys.modules, 'pybullet' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]


def test_registry_dispatches_on_algorithm(policy_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import json

    import torch

    raw = torch.load(policy_path, weights_only=True)
    meta = json.loads(raw["metadata"])
    meta["algorithm"] = "toy"
    raw["metadata"] = json.dumps(meta)
    toy_path = policy_path.with_name("toy.pt")
    torch.save(raw, toy_path)
    with pytest.raises(PolicyError, match="no designer for algorithm 'toy'"):
        design(GOAL, policy=PolicySpec(toy_path, "greedy"))

    class Toy:
        catalog = load_catalog("paper-mini")

        def greedy(self, goal, weights=None, excluded=None):  # noqa: ANN001, ANN202 - protocol shape
            from armforge.arrangement import Arrangement

            return Arrangement.from_names(self.catalog, ["X8-9", "X5-link-0.325", "gripper"])

    monkeypatch.setattr(design_module, "POLICY_TYPES", dict(design_module.POLICY_TYPES))
    register_policy_type("toy", lambda artifact, catalog: Toy())
    design_module._loaded.clear()
    result = design(GOAL, policy=PolicySpec(toy_path, "greedy"))
    assert result.evaluation.arrangement.names == ["X8-9", "X5-link-0.325", "gripper"]
    assert result.policy.algorithm == "toy"
    with pytest.raises(PolicyError, match="cannot search"):
        design(GOAL, policy=PolicySpec(toy_path))  # the toy gives no Q-values
