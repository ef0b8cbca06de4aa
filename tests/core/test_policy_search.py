"""Policy-guided search: link fitting, derived proposals, and the search designer (mode "search")."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from armforge.arrangement import Arrangement
from armforge.catalog import load_catalog
from armforge.designers import PolicySpec
from armforge.designers.facade import design
from armforge.designers.link_fit import fit_links
from armforge.designers.policy_search import _same_arm, proposals
from armforge.goal import Goal
from armforge.kinematics import end_effector_position
from armforge.objective import Weights
from armforge.reach import ReachChecker

HEBI = load_catalog("hebi-x")
TWO_JOINTS = ["X5-1", "X5-light-right", "X5-4", "X5-link-0.5", "gripper"]
"""Two joints; the shoulder is an X5-4 (4 N m continuous): an X5-1 there cannot hold a 0.5 m link level."""


@pytest.mark.parametrize("goal", [[0.33, -0.09, 0.27], [-0.22, -0.34, 0.48], [0.46, 0.22, 0.27]])
def test_fitted_links_reach_and_are_lighter_than_the_preset(goal: list[float]) -> None:
    preset = Arrangement.from_names(HEBI, TWO_JOINTS)
    fit = fit_links(preset, np.array(goal), tolerance_m=0.02, rng=np.random.default_rng(0))
    assert fit.arrangement is not None and fit.starts >= 1
    link = fit.arrangement.slots[3]
    assert HEBI.modules[link.index].variables and 0.0 <= link.values[0] <= 0.75
    fit.arrangement.validate()
    # The fit is only a proposal: the real reach check (its own IK starts) must confirm it.
    with ReachChecker() as checker:
        result = checker.check(fit.arrangement, Goal(goal))
        assert result.reached
        tip = checker.measure(fit.arrangement, result.joint_angles)
    assert float(np.linalg.norm(tip - np.array(goal))) < 0.02
    assert fit.arrangement.mass_kg < preset.mass_kg + 0.4 * 0.25


def test_a_fit_that_cannot_reach_proposes_nothing() -> None:
    one_joint = Arrangement.from_names(HEBI, ["X5-1", "X5-link-0.5", "gripper"])
    fit = fit_links(one_joint, np.array([0.1, 0.1, 0.5]), tolerance_m=0.02, rng=np.random.default_rng(0))
    assert fit.arrangement is None and fit.error_m > 0.02


def test_joint_only_screen_keeps_the_arm() -> None:
    arm = Arrangement.from_names(HEBI, TWO_JOINTS)
    reachable = end_effector_position(arm, [0.7, -0.4])
    fit = fit_links(arm, reachable, tolerance_m=0.02, rng=np.random.default_rng(0), free_links=False)
    assert fit.arrangement is arm


def test_proposals_are_valid_shorter_and_cheapest_equivalent() -> None:
    long_arm = Arrangement.from_names(HEBI, ["X5-9", "X5-light-right", "X8-16", "X5-link-0.5", "X5-4",
                                            "X5-link-0.25", "gripper"])
    derived = proposals([long_arm], Weights(), shorten=True, cheapest_equivalents=True, max_modules=10)
    for arm in derived:
        arm.validate()
        assert arm.is_complete
    names = [a.names for a in derived]
    # X5-9 and X5-1 share kinematics (X8-16 and X8-3 too): the cheaper one is always proposed instead.
    assert all("X5-9" not in n and "X8-16" not in n for n in names)
    assert ["X5-1", "X5-light-right", "X8-3", "X5-link-0.5", "gripper"] in names
    assert any(len(n) < len(long_arm) for n in names)


def test_bracket_links_propose_actuator_link_actuator_arms() -> None:
    arm = Arrangement.from_names(HEBI, ["X5-1", "X5-light-left", "X5-1", "X5-link-0.25", "gripper"])
    plain = [a.names for a in proposals([arm], Weights(), shorten=False, cheapest_equivalents=True,
                                        max_modules=10, lighter_variants=True)]
    derived = proposals([arm], Weights(), shorten=False, cheapest_equivalents=True, max_modules=10,
                        lighter_variants=True, bracket_links=True)
    for a in derived:
        a.validate()
    names = [a.names for a in derived]
    swapped = ["X5-1", "X5-link-0.25", "X5-1", "X5-link-0.25", "gripper"]
    assert swapped in names and swapped not in plain
    assert all(n in names for n in plain)


def test_search_mode_is_data_and_never_worse_than_greedy() -> None:
    goal = [-0.38, 0.17, 0.32]
    greedy = design(goal, policy=PolicySpec("hebi-x-dqn", "greedy"))
    searched = design(goal, policy=PolicySpec("hebi-x-dqn", "search"))
    assert (greedy.policy.name, greedy.policy.algorithm, greedy.policy.mode) == ("hebi-x-dqn", "dqn", "greedy")
    assert (searched.policy.name, searched.policy.algorithm, searched.policy.mode) == ("hebi-x-dqn", "dqn", "search")
    assert searched.evaluation.objective >= greedy.evaluation.objective
    data = searched.to_json()
    arm = searched.evaluation.arrangement
    assert data["objective"] == pytest.approx(data["reached"] - 0.025 * arm.n_joints - 0.1 * arm.mass_kg)
    assert searched.reached
    tip = ReachChecker().measure(arm, searched.evaluation.reach.joint_angles)
    assert float(np.linalg.norm(tip - np.array(goal))) < 0.02


def test_user_weights_move_the_search_in_the_expected_direction() -> None:
    # The guide is conditioned on the weights, and the search ranks and verifies under the user's. The
    # goal is validation goal 23 (armforge.experiments.streams), where the default weights buy mass.
    search = PolicySpec("hebi-x-dqn", "search")
    goal = [-0.4303, -0.3371, 0.452]
    default = design(goal, Weights(), policy=search)
    light = design(goal, Weights(joints=0.0, mass=1.0), policy=search)  # mass is expensive
    free = design(goal, Weights(joints=0.0, mass=0.0), policy=search)  # nothing is
    assert default.reached and light.reached and free.reached
    assert light.evaluation.weights == Weights(joints=0.0, mass=1.0)
    assert light.evaluation.arrangement.mass_kg < default.evaluation.arrangement.mass_kg
    assert default.evaluation.arrangement.mass_kg < free.evaluation.arrangement.mass_kg
    goal = [0.3, 0.3, 0.5]  # the default weights buy a third joint here (HEBI's rules, feasibility)
    default = design(goal, Weights(), policy=search)
    few_joints = design(goal, Weights(joints=0.3, mass=0.0), policy=search)  # joints are expensive
    assert default.reached and few_joints.reached
    assert few_joints.evaluation.arrangement.n_joints < default.evaluation.arrangement.n_joints


def test_screened_uniform_cost_on_a_discrete_catalog_is_near_the_optimum() -> None:
    from armforge.designers import resolve_policy
    from armforge.designers.exact_search import exact_search
    from armforge.designers.facade import load_designer
    from armforge.designers.policy_search import policy_search
    from armforge.reach import ReachCache

    mini = load_catalog("paper-mini")
    policy, _ = load_designer(resolve_policy("paper-mini-dqn")[1], mini)
    for goal in [Goal((0.3, 0.3, 0.1)), Goal((-0.2, 0.35, 0.25))]:
        exact = exact_search(mini, goal, cache=ReachCache(rng=np.random.default_rng(0)))
        found = policy_search(policy, goal, cache=ReachCache(rng=np.random.default_rng(0)))
        assert found.evaluation.reach.reached
        assert found.objective <= exact.objective + 1e-9  # exact is the optimum
        assert found.objective >= exact.objective - 0.06  # and the screened search comes close


def test_batched_reach_predictions_equal_one_call_per_arm() -> None:
    from armforge.designers import resolve_policy
    from armforge.designers.facade import load_designer
    from armforge.designers.policy_search import beam_candidates, predicted_reach, predicted_reaches

    designer, _ = load_designer(resolve_policy("hebi-x-dqn")[1])
    goal = [0.31, -0.12, 0.24]
    arms = [a for _, a in beam_candidates(designer, goal, Weights(), 4)]
    derived = proposals(arms, Weights(), shorten=True, cheapest_equivalents=True, max_modules=designer.max_modules)
    assert len(derived) > 20  # more than two of the forward pass's 8-row blocks, and a ragged last one
    batched = predicted_reaches(designer, derived, goal)
    single = [predicted_reach(designer, a, goal) for a in derived]
    assert batched == pytest.approx(single, abs=1e-9)
    assert len(set(np.round(batched, 6))) > 1  # the predictions differ between arms


def test_an_actuator_too_weak_for_the_pose_is_replaced_by_its_cheapest_strong_enough_twin() -> None:
    from armforge.designers.policy_search import stronger_twins
    from armforge.reach import ReachCache
    from armforge.task import Task

    weak = Arrangement.from_names(HEBI, ["X5-1", "X5-light-right", "X5-1", "X5-link-0.5", "gripper"])
    task = Task.single(Goal.parse(end_effector_position(weak, [0.5, 0.0])))  # the link held level
    with ReachChecker() as checker:
        cache = ReachCache(checker)
        result = cache.check(weak, task)
        assert result.position_reached and not result.reached
        assert result.reason.startswith("torque: slot2_X5-1_joint")
        held = abs(result.feasibility.torque_nm["slot2_X5-1_joint"])
        stronger = stronger_twins(weak, result, task, Weights())
        assert stronger is not None
        # X5-4 (4 N m) is the cheapest X5 twin rated for the ~2 N m it holds; the base joint holds nothing
        assert 1.0 < held < 4.0 and stronger.names == ["X5-1", "X5-light-right", "X5-4", "X5-link-0.5", "gripper"]
        assert cache.check(stronger, task).reached
        assert stronger_twins(stronger, cache.check(stronger, task), task, Weights()) is None


def test_a_task_bound_guide_is_asked_once_and_expects_one_joint_fewer_for_a_tool_axis() -> None:
    from armforge.designers import resolve_policy
    from armforge.designers.facade import bind_designer, load_designer
    from armforge.designers.policy_search import BeamConfig, _bound_to_task
    from armforge.errors import ConfigError
    from armforge.task import Task

    task = Task.parse({"goals": [{"position": [0.3, 0.1, 0.1], "tool_axis": [0, 0, -1], "axis_tolerance_deg": 10}]})
    shipped, _ = load_designer(resolve_policy("hebi-x-dqn")[1])
    legacy, _ = load_designer(Path(__file__).parent / "data" / "paper-mini-dqn-before-conditioning.pt")
    assert _bound_to_task(bind_designer(shipped, task, Weights()))  # the conditioned hebi-x guide
    assert not _bound_to_task(shipped) and not _bound_to_task(bind_designer(legacy, task, Weights()))
    with pytest.raises(ConfigError, match="bound_fewer_joints"):
        BeamConfig(bound_fewer_joints=-1)
    # Tool down on a table: the search with the bound guide returns a verified three-joint arm (the
    # proven optima of the suites' tool-down tasks have three joints; four were tried first before).
    found = design(task, Weights())
    assert found.reached and found.evaluation.arrangement.n_joints == 3


def test_more_bracket_swaps_are_fitted_after_a_first_success_on_a_multi_goal_task() -> None:
    # Validation obstacle task 3: with 14 fits after the first verified arm (the tool-axis tasks' setting)
    # the search kept a 5-joint arm (F 0.577); the bracket-to-link swaps fitted with 20 find a 3-joint one.
    from armforge.designers.policy_search import BeamConfig
    from armforge.errors import ConfigError
    from armforge.experiments.suites import generate, stream_seed

    task = generate("obstacle", stream_seed("validation"), 4)[3].task
    found = design(task, Weights())
    assert found.reached and found.evaluation.arrangement.n_joints <= 3 and found.evaluation.objective > 0.7
    with pytest.raises(ConfigError, match="fits after success"):
        BeamConfig(bracket_fits_after_success=-1)


def test_the_screened_search_within_its_own_arms_cost_finds_exacts_optimum(monkeypatch: pytest.MonkeyPatch) -> None:
    """On paper-mini the search runs within the cost of the policy's cheapest arm that the sound bounds keep
    (screen_estimate); on validation goals it returns exact search's proven optimum, and when that estimate is
    too low (every proposal kept, so the cheapest is a miss) the unbounded search behind it still does."""
    import armforge.designers.exact_search as exact_module
    from armforge.designers import resolve_policy
    from armforge.designers.facade import load_designer
    from armforge.designers.policy_search import BeamConfig, policy_search
    from armforge.experiments.streams import stream
    from armforge.reach import ReachCache

    mini = load_catalog("paper-mini")
    policy, _ = load_designer(resolve_policy("paper-mini-dqn")[1], mini)
    for g in stream("validation").goals(3):
        goal = Goal.parse(g)
        exact = exact_module.exact_search(mini, goal, cache=ReachCache(rng=np.random.default_rng(0)))
        estimated = policy_search(policy, goal, cache=ReachCache(rng=np.random.default_rng(0)))
        unbounded = policy_search(policy, goal, cache=ReachCache(rng=np.random.default_rng(0)),
                                  config=BeamConfig(screen_estimate=False))
        assert exact.proven
        assert estimated.objective == pytest.approx(exact.objective) == unbounded.objective
        with monkeypatch.context() as patch:
            patch.setattr(exact_module, "bounds_exclude", lambda arrangement, task: False)
            too_low = policy_search(policy, goal, cache=ReachCache(rng=np.random.default_rng(0)))
        assert too_low.objective == pytest.approx(exact.objective)


def test_a_repeated_fit_is_the_same_arm_within_a_millimetre_and_a_wrapped_hundredth_of_a_radian() -> None:
    hebi = load_catalog("hebi-x")

    def arm(extension: float, twist: float, first: str = "X5-1") -> Arrangement:
        return Arrangement.from_names(hebi, [first, ("X5-link", (0.3, 1.0)), "X5-1", ("X5-link", (extension, twist)),
                                             "gripper"])

    base = arm(0.25, 0.001)
    assert _same_arm(base, arm(0.2505, 0.004))
    assert _same_arm(base, arm(0.25, 2 * np.pi - 0.003))  # a twist just below 2 pi is one just above 0
    assert not _same_arm(base, arm(0.252, 0.001))  # 2 mm longer
    assert not _same_arm(base, arm(0.25, 0.05))
    assert not _same_arm(base, arm(0.25, 0.001, first="X5-4"))  # another module
