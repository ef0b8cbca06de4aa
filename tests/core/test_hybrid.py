"""The hybrid DQN + SAC designer: learning on a fixed goal, determinism, resume, artifacts and `design`."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from armforge.designers import PolicySpec
from armforge.designers.facade import design
from armforge.errors import ConfigError, PolicyError
from armforge.objective import Weights
from armforge.rl.artifacts import load_policy
from armforge.rl.configs import HybridConfig
from armforge.rl.hybrid import HybridPolicy, train_hybrid
from armforge.rl.training import train

TINY = {"random_episodes": 10, "learning_starts": 32, "batch_size": 32, "validate_every": 10,
        "checkpoint_every": 10, "hidden": [32, 32]}
GOAL = (0.25, 0.15, 0.2)


DEMOS = {"demo_share": 0.5, "demo_imitation": 10.0, "azimuth_invariant": True}


def _run(tmp: Path, episodes: int, seed: int = 0, resume: bool = False,
         extra: dict[str, object] | None = None) -> dict[str, dict[str, torch.Tensor]]:
    result = train("hybrid", catalog="hebi-x", episodes=episodes, seed=seed, weights=Weights(),
                   hyperparameters={**TINY, **(extra or {})}, out_dir=tmp, resume=resume)
    return load_policy(result.policy_path).state_dicts


def test_config_refuses_bad_values() -> None:
    with pytest.raises(ConfigError, match="temperature"):
        HybridConfig(temperature_min=0.0)
    with pytest.raises(ConfigError, match="tau"):
        HybridConfig(tau=2.0)  # checked by the SAC part


@pytest.mark.slow
def test_hybrid_improves_on_a_fixed_goal(tmp_path: Path) -> None:
    """A short joint training reaches the goal far more often than the random phase, and its policy
    guides a search to a light reaching arm.

    Since the last free slot takes only an end-effector (allowed_next, issue 11), random arms always
    finish (23 % reach here, against 7 % when a full arm scored -1), and the learner needs about 600
    episodes, not 300, to pull ahead (measured, seeds 0 / 1: success 0.23 -> 0.83 / 0.33 -> 0.85 over
    the first / last 60 episodes). Its greedy rollout then fills all ten slots and missed by 5.5 cm
    on seed 0 (reached on seed 1), so the design asserted here is the policy-guided search's.
    """
    result = train_hybrid(catalog="hebi-x", episodes=600, seed=0, weights=Weights(), goal=GOAL,
                          hyperparameters={"random_episodes": 60, "temperature_decay": 60.0,
                                           "validate_every": 1000, "checkpoint_every": 1000},
                          out_dir=tmp_path)
    lines = [line for line in (tmp_path / "metrics.jsonl").read_text().splitlines() if '"return"' in line]
    import json

    episodes = [json.loads(line) for line in lines]
    returns = np.array([e["return"] for e in episodes])
    success = np.array([e["success"] for e in episodes], dtype=float)
    assert returns[-60:].mean() > returns[:60].mean() + 0.3
    assert success[-60:].mean() > success[:60].mean() + 0.3
    policy = HybridPolicy.from_artifact(load_policy(result.policy_path))
    assert policy.greedy(GOAL).is_complete
    evaluation = design(GOAL, policy=PolicySpec(result.policy_path, "search"))
    assert evaluation.reached, evaluation.evaluation.arrangement.names
    assert evaluation.evaluation.objective > 0.5


@pytest.mark.slow
def test_training_is_deterministic_under_a_seed(tmp_path: Path) -> None:
    a = _run(tmp_path / "a", 20)
    b = _run(tmp_path / "b", 20)
    c = _run(tmp_path / "c", 20, seed=1)
    for net in a:
        for name in a[net]:
            torch.testing.assert_close(a[net][name], b[net][name], rtol=0, atol=0)
    assert any(not torch.equal(a["q_net"][n], c["q_net"][n]) for n in a["q_net"])


TASKS = {"sample_tasks": True, "multi_goal_share": 0.6, "axis_share": 0.5}
"""A task-conditioned run whose short runs still see tasks of several goals and tool axes."""


@pytest.mark.parametrize("extra", [None, pytest.param({**DEMOS, "demo_margin": 0.05}, marks=pytest.mark.slow),
                                   pytest.param({**TASKS, "sample_weights": True}, marks=pytest.mark.slow)],
                         ids=["plain", "demonstrated-choices", "tasks-and-weights"])
def test_the_update_s_halves_on_two_threads_give_the_sequential_tensors(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, extra: dict[str, object] | None) -> None:
    """The SAC's half of each update on a second thread (the default on more than one core) trains the same
    networks bit for bit as running the halves one after the other, demonstration batches included."""
    import armforge.rl.hybrid as hybrid

    monkeypatch.setattr(hybrid, "PARALLEL", True)
    parallel = _run(tmp_path / "parallel", 30, extra=extra)
    monkeypatch.setattr(hybrid, "PARALLEL", False)
    sequential = _run(tmp_path / "sequential", 30, extra=extra)
    for net in sequential:
        for name in sequential[net]:
            torch.testing.assert_close(parallel[net][name], sequential[net][name], rtol=0, atol=0)


def test_a_failing_half_of_a_parallel_update_raises_and_the_other_half_stops() -> None:
    """Either half raising ends the update with its error (no half left waiting for the other), and the learner
    still updates afterwards."""
    import threading

    from armforge.catalog import load_catalog
    from armforge.rl.envs.hybrid import hybrid_mask
    from armforge.rl.envs.link_design import continuous_link
    from armforge.rl.hybrid import Layout, _Learner

    cat = load_catalog("hebi-x")
    cfg = HybridConfig(**{**TINY, "hidden": (32, 32)})
    layout = Layout(cat.max_modules, len(cat), continuous_link(cat)[0])
    learner = _Learner(cfg, layout, 0, np.random.default_rng(0))
    learner.parallel = True
    state, goal = np.zeros(layout.state_dim, np.float32), np.array([0.3, 0.1, 0.2], np.float32)
    mask = hybrid_mask(cat, [], cat.max_modules)
    for k in (layout.link_index, int(next(k for k in np.flatnonzero(mask) if k != layout.link_index))):
        for _ in range(cfg.batch_size):
            learner.buffer.add(state=state, goal=goal, action=k, u=np.zeros(2), reward=0.0, next_state=state,
                               done=1.0, mask=mask, next_mask=mask)

    def broken(*_: object) -> None:
        raise RuntimeError("broken on purpose")

    def step(outcome: list[BaseException]) -> None:
        try:
            learner.update(torch.Generator().manual_seed(0))
        except RuntimeError as exc:
            outcome.append(exc)

    for network, method in ((learner.q_target, "forward"), (learner.sac.actor, "greedy"),
                            (learner.sac, "update_critic")):
        outcome: list[BaseException] = []
        setattr(network, method, broken)
        thread = threading.Thread(target=step, args=(outcome,), daemon=True)
        thread.start()
        thread.join(timeout=30)
        assert not thread.is_alive(), f"the update hung with {method} of {type(network).__name__} failing"
        assert [str(e) for e in outcome] == ["broken on purpose"]
        delattr(network, method)
    steps = learner.gradient_steps
    learner.update(torch.Generator().manual_seed(0))
    assert learner.gradient_steps == steps + 1
    learner.close()


def test_gradient_steps_thin_out_from_later_from(tmp_path: Path) -> None:
    """Before episode `later_from` a gradient step follows every `train_every` environment steps, from it on
    every `later_train_every`; 0, the default, keeps `train_every` throughout, as runs went before the field, so
    a checkpoint written before it resumes."""
    import json

    from armforge.rl.artifacts import CHECKPOINT_NAME, load_checkpoint, save_checkpoint

    assert [HybridConfig().steps_per_update(e) for e in (0, 1499, 1500, 9000)] == [2, 2, 2, 2]
    assert [HybridConfig(later_train_every=4).steps_per_update(e) for e in (0, 1499, 1500, 9000)] == [2, 2, 4, 4]
    for later, every in ((3, (2, 3)), (0, (2, 2))):
        out = tmp_path / str(later)
        hp = {**TINY, "learning_starts": 1, "later_from": 10, "later_train_every": later}
        train("hybrid", catalog="hebi-x", episodes=20, seed=0, hyperparameters=hp, out_dir=out)
        lengths = [json.loads(x)["length"] for x in (out / "metrics.jsonl").read_text().splitlines()
                   if '"return"' in x]
        expected, steps = 0, 0
        for episode, length in enumerate(lengths):
            k = every[episode >= 10]
            expected += (steps + length) // k - steps // k
            steps += length
        state = load_checkpoint(out / CHECKPOINT_NAME)
        assert len(lengths) == 20 and state["total_steps"] == steps
        assert state["learner"]["gradient_steps"] == expected
    for name in ("later_train_every", "later_from"):  # the 0 run's checkpoint, as a run before the fields wrote it
        del state["config"][name]
    save_checkpoint(out / CHECKPOINT_NAME, state)
    with pytest.raises(ConfigError, match="other hyperparameters"):
        train("hybrid", catalog="hebi-x", episodes=22, seed=0, out_dir=out, resume=True,
              hyperparameters={**hp, "later_train_every": 4})
    train("hybrid", catalog="hebi-x", episodes=22, seed=0, out_dir=out, resume=True,
          hyperparameters={**TINY, "learning_starts": 1})
    assert load_checkpoint(out / CHECKPOINT_NAME)["episode"] == 22


@pytest.mark.slow
@pytest.mark.parametrize("extra", [None, DEMOS, {**DEMOS, "demo_margin": 0.05}, {**TASKS, **DEMOS}],
                         ids=["plain", "demonstrations", "demonstrated-choices", "tasks"])
def test_resume_continues_exactly(tmp_path: Path, extra: dict[str, object] | None) -> None:
    straight = _run(tmp_path / "straight", 30, extra=extra)
    _run(tmp_path / "split", 20, extra=extra)
    resumed = _run(tmp_path / "split", 30, resume=True, extra=extra)
    for net in straight:
        for name in straight[net]:
            torch.testing.assert_close(straight[net][name], resumed[net][name], rtol=0, atol=0)


def test_artifact_round_trip_and_tampering(tmp_path: Path) -> None:
    result = train("hybrid", catalog="hebi-x", episodes=3, seed=0, hyperparameters=TINY, out_dir=tmp_path)
    artifact = load_policy(result.policy_path)
    assert artifact.metadata["algorithm"] == "hybrid"
    policy = HybridPolicy.from_artifact(artifact)
    arm = policy.greedy((0.2, 0.2, 0.2))
    assert arm.is_complete and len(arm) <= 10
    assert all(not (m.group == "link" and not m.variables) for m in arm.modules)  # presets never chosen
    data = bytearray(result.policy_path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    bad = tmp_path / "bad.pt"
    bad.write_bytes(bytes(data))
    with pytest.raises(PolicyError):
        load_policy(bad)


def test_design_runs_a_hybrid_policy_and_reports_the_measured_reach(tmp_path: Path) -> None:
    result = train("hybrid", catalog="hebi-x", episodes=3, seed=0, hyperparameters=TINY, out_dir=tmp_path)
    d = design((0.3, 0.1, 0.2), policy=PolicySpec(result.policy_path, "greedy"))
    data = d.to_json()
    assert data["policy"]["algorithm"] == "hybrid"
    assert data["reached"] == (data["position_error_m"] < data["tolerance_m"])


def test_a_hybrid_conditioned_on_the_weights_reads_them_and_older_ones_do_not(tmp_path: Path) -> None:
    """With sample_weights each episode draws its weights and the networks read them; the artifact says so,
    and the user's weights change the Q-values. By default (sample_weights false) the run and its policy are
    those of before (no weight inputs; the trained-for weights whatever a design asks)."""
    import json

    from armforge.arrangement import Arrangement
    from armforge.rl.tasks import WEIGHT_FEATURES

    result = train("hybrid", catalog="hebi-x", episodes=30, seed=1, hyperparameters={**TINY, "sample_weights": True},
                   out_dir=tmp_path / "c")
    artifact = load_policy(result.policy_path)
    assert artifact.metadata["inputs"] == ["arrangement", "goal", "weights"]
    lines = [json.loads(x) for x in result.metrics_path.read_text().splitlines() if '"return"' in x]
    assert len({tuple(e["weights"]) for e in lines}) > 5  # drawn per episode
    policy = HybridPolicy.from_artifact(artifact)
    assert policy.conditioned and policy.layout.weight_dim == WEIGHT_FEATURES
    empty = Arrangement(policy.catalog, ())
    cheap, heavy = policy.for_weights(Weights(0.0, 0.0)), policy.for_weights(Weights(1.0, 1.0))
    assert not np.allclose(cheap.q_values(empty, GOAL)[0], heavy.q_values(empty, GOAL)[0])
    assert policy.greedy(GOAL, Weights(1.0, 1.0)).slots == heavy.greedy(GOAL).slots
    assert design(GOAL, policy=PolicySpec(result.policy_path, "greedy")).policy.reads_weights

    plain = train("hybrid", catalog="hebi-x", episodes=3, seed=1, hyperparameters=TINY, out_dir=tmp_path / "p")
    old = HybridPolicy.from_artifact(load_policy(plain.policy_path))
    assert "inputs" not in load_policy(plain.policy_path).metadata and not old.conditioned
    assert old.for_weights(Weights(1.0, 1.0)) is old
    assert not design(GOAL, policy=PolicySpec(plain.policy_path, "greedy")).policy.reads_weights


def test_an_azimuth_invariant_hybrid_designs_the_same_arm_for_a_goal_turned_about_the_base(tmp_path: Path) -> None:
    """With azimuth_invariant the networks read (horizontal distance, 0, height): a goal and the same goal turned
    about the base's vertical axis get the same Q-values and links, and the artifact loads with the flag set.
    Without it (the default) they differ."""
    import math

    from armforge.arrangement import Arrangement
    from armforge.rl.hybrid import canonical_goals

    turned = (0.25 * math.cos(2.0) - 0.15 * math.sin(2.0), 0.25 * math.sin(2.0) + 0.15 * math.cos(2.0), 0.2)
    assert canonical_goals(torch.tensor([GOAL, turned])).numpy() == pytest.approx(
        np.array([[math.hypot(0.25, 0.15), 0.0, 0.2]] * 2), abs=1e-6)
    for flag in (True, False):
        result = train("hybrid", catalog="hebi-x", episodes=3, seed=0, out_dir=tmp_path / str(flag),
                       hyperparameters={**TINY, "azimuth_invariant": flag})
        policy = HybridPolicy.from_artifact(load_policy(result.policy_path))
        assert policy.layout.azimuth_invariant is flag
        empty = Arrangement(policy.catalog, ())
        (q, link), (q_turned, link_turned) = policy.q_values(empty, GOAL), policy.q_values(empty, turned)
        same = np.allclose(q, q_turned, atol=1e-6) and np.allclose(link, link_turned, atol=1e-6)
        assert same is flag


def test_a_hybrid_conditioned_on_tasks_reads_the_whole_task_in_any_goal_order(tmp_path: Path) -> None:
    """With sample_tasks the episodes draw tasks of several goals and tool axes, and the networks read the whole
    task through set encoders: the artifact says so, a bound task's Q-values and link do not depend on the order
    of its goals but do on its goals, and the greedy mode designs for the task. With azimuth_invariant a task
    turned about the base as a whole gets the same values."""
    import json
    import math

    from armforge.arrangement import Arrangement
    from armforge.designers.facade import greedy_screen
    from armforge.rl.tasks import MAX_GOALS
    from armforge.task import Task

    result = train("hybrid", catalog="hebi-x", episodes=30, seed=0, out_dir=tmp_path,
                   hyperparameters={**TINY, **TASKS, "azimuth_invariant": True})
    artifact = load_policy(result.policy_path)
    assert artifact.metadata["inputs"] == ["arrangement", "task"] and not artifact.reads_weights
    lines = [json.loads(x) for x in result.metrics_path.read_text().splitlines() if '"return"' in x]
    goals = [len(e["task"]["goals"]) if "task" in e else 1 for e in lines]
    assert max(goals) > 1 and min(goals) == 1 and max(goals) <= MAX_GOALS
    assert all(0.0 <= e["reach_fraction"] <= 1.0 for e in lines)

    policy = HybridPolicy.from_artifact(artifact)
    assert policy.layout.task_conditioned and policy.q_net.goals is not None
    two = {"goals": [{"position": [0.3, 0.1, 0.2]}, {"position": [0.1, -0.3, 0.1], "tool_axis": [0.6, 0.0, -0.8]}]}
    task = Task.parse(two)
    reordered = Task.parse({"goals": two["goals"][::-1]})

    def turned(v: list[float], angle: float = 2.0) -> list[float]:
        return [v[0] * math.cos(angle) - v[1] * math.sin(angle), v[0] * math.sin(angle) + v[1] * math.cos(angle), v[2]]

    rotated = Task.parse({"goals": [{"position": turned([0.3, 0.1, 0.2])},
                                    {"position": turned([0.1, -0.3, 0.1]), "tool_axis": turned([0.6, 0.0, -0.8])}]})
    empty = Arrangement(policy.catalog, ())
    q, link = policy.conditioned_on(task, Weights()).q_values(empty, [0.0, 0.0, 0.0])
    for other in (reordered, rotated):
        q_other, link_other = policy.conditioned_on(other, Weights()).q_values(empty, [0.0, 0.0, 0.0])
        assert q_other == pytest.approx(q, abs=1e-5) and link_other == pytest.approx(link, abs=1e-5)
    q_first, _ = policy.q_values(empty, [0.3, 0.1, 0.2])  # unbound: the one-goal task at the goal named
    assert not np.allclose(q_first[np.isfinite(q_first)], q[np.isfinite(q)], atol=1e-5)

    bound = policy.conditioned_on(task, Weights())
    arm = bound.greedy([9.0, 9.0, 9.0])
    prefixes = [Arrangement(policy.catalog, arm.slots[:k]) for k in range(len(arm.slots))]
    for row, prefix in zip(bound.q_values_batch(prefixes, [9.0, 9.0, 9.0]), prefixes, strict=True):
        assert row == pytest.approx(bound.q_values(prefix, [9.0, 9.0, 9.0])[0], abs=1e-5)  # the bound task's

    made = design(two, policy=PolicySpec(result.policy_path, "greedy"))
    # one rollout for the whole task (whichever goal the greedy mode names), screened as the greedy mode screens
    assert made.evaluation.arrangement.slots == bound.greedy([9.0, 9.0, 9.0], excluded=greedy_screen(bound, task)).slots
    assert len(made.to_json()["goals"]) == 2


def test_the_hybrid_environment_conditioned_on_tasks_rewards_the_share_of_goals_and_relabels_with_its_poses(
        ) -> None:
    """HybridArm-v0 with conditioned=True: the terminal reward is the share of the task's goals reached, what
    compute_reward gives for the episode's own achieved poses; a failed episode's hindsight copy asks for the
    poses the arm achieved, and the same arm then reaches all of them."""
    from armforge.rl.envs.hybrid import HybridArmEnv
    from armforge.rl.hybrid import Layout, _hindsight
    from armforge.rl.tasks import goal_features
    from armforge.rl.vector import Step
    from armforge.task import Task

    env = HybridArmEnv("hebi-x", conditioned=True)
    task = Task.parse({"goals": [{"position": [0.25, 0.1, 0.15]}, {"position": [-0.6, -0.6, 0.6]}]})
    obs, info = env.reset(options={"task": task, "weights": {"joints": 0.025, "mass": 0.1}})
    assert obs["goals"][:2, 0].tolist() == [1.0, 1.0] and obs["goals"][2:, 0].sum() == 0
    names = [m.name for m in env.catalog.modules]
    played, done = [], False
    for name, values in (("X5-1", (0, 0)), ("X5-light-right", (0, 0)), ("X5-4", (0, 0)), ("X5-link", (0.25, 0.0)),
                         ("gripper", (0, 0))):
        state = obs["arrangement"]
        obs, reward, done, _, step_info = env.step((names.index(name), np.array(values, dtype=np.float32)))
        played.append(Step(state, names.index(name), np.zeros(2), float(reward), obs["arrangement"], done,
                           info["action_mask"], step_info["action_mask"], step_info))
        info = step_info
    assert done and info["terminal"] == "end_effector"
    assert not info["is_success"] and info["reach_fraction"] in (0.0, 0.5)  # the far goal is out of reach
    own = env.compute_reward(env.achieved_poses.reshape(-1), goal_features(env.task, np.float64).reshape(-1), info)
    assert float(own) == pytest.approx(played[-1].reward)
    layout = Layout(env.max_modules, env.n_modules, env.link_index, goal_width=32)
    copies = _hindsight(env, layout, played, 0)
    assert len(copies) == 1
    relabelled, rewards = copies[0]
    assert relabelled["goals"][:, 0].sum() >= 1  # the goals with a feasible achieved pose
    assert rewards[-1] == pytest.approx(info["step_penalty"] + 1.0)  # each relabelled goal is met by its own pose
    assert rewards[:-1] == pytest.approx([s.info["step_penalty"] for s in played[:-1]])


def test_demonstrations_play_the_default_designer_s_arm_for_the_episode_s_goal(tmp_path: Path) -> None:
    """With demo_share 1 every episode after the random ones builds the arm the default designer for any task (the
    verified search guided by hebi-x-dqn, never the hybrid guide of plain goals) designs for its goal, links as
    fitted; the artifact records which designer taught it."""
    import json

    from armforge.designers import default_designer
    from armforge.designers.facade import design

    result = train("hybrid", catalog="hebi-x", episodes=4, seed=0, out_dir=tmp_path,
                   hyperparameters={**TINY, "random_episodes": 2, "demo_share": 1.0})
    meta = load_policy(result.policy_path).metadata
    assert meta["demonstrations"]["designer"] == "hebi-x-dqn" and meta["demonstrations"]["designs"] == 2
    episodes = [json.loads(x) for x in result.metrics_path.read_text().splitlines() if '"return"' in x]
    for e in episodes[2:]:
        taught = design(e["goal_m"], policy=default_designer("hebi-x")).evaluation.arrangement
        # a link preset is played as the continuous link at the preset's values
        assert [m["name"] for m in e["arrangement"]] == [
            "X5-link" if m.group == "link" else m.name for m in taught.modules]
        for built, module, slot in zip(e["arrangement"], taught.modules, taught.slots, strict=True):
            if module.group == "link":
                assert (built["extension_m"], built["twist_rad"]) == pytest.approx(
                    module.link_extension_twist(slot.values), abs=1e-5)


def test_link_imitation_measures_the_twist_by_its_angle() -> None:
    """The behaviour-cloning term: zero at the demonstration, the extension's squared distance in u, and a twist
    near 2 pi counted as close to one near 0 (the same link at the two ends of u's range)."""
    import math

    from armforge.rl.hybrid import link_imitation
    from armforge.rl.sac import Inputs

    class Fixed:  # an actor whose greedy link is given
        def __init__(self, u: list[list[float]]) -> None:
            self.u = torch.tensor(u)

        def greedy(self, states: Inputs) -> torch.Tensor:
            return self.u

    states = Inputs(torch.zeros(1, 1), torch.zeros(1, 1, 1), torch.zeros(1, 1, 1))
    term = link_imitation(states, torch.tensor([[0.2, 0.98]]), 10.0, 2 * math.pi)
    assert float(term(Fixed([[0.2, 0.98]]))) == pytest.approx(0.0, abs=1e-9)
    assert float(term(Fixed([[0.5, 0.98]]))) == pytest.approx(10 * 0.3 ** 2, rel=1e-5)
    wrapped = float(term(Fixed([[0.2, -0.98]])))  # twist 0.02 pi against 1.98 pi: 0.04 pi apart
    assert wrapped == pytest.approx(10 * 0.04 ** 2, rel=1e-2) and wrapped < float(term(Fixed([[0.2, 0.5]])))


def test_choice_margin_is_zero_only_when_the_demonstrated_module_leads_by_the_margin() -> None:
    """DQfD's large-margin term: max over valid k of (Q(s, k) + margin [k != a]) - Q(s, a), invalid modules
    left out, averaged over the batch."""
    from armforge.rl.hybrid import choice_margin

    q = torch.tensor([[1.0, 0.9, 5.0], [0.2, 0.5, 0.0]])
    mask = torch.tensor([[True, True, False], [True, True, True]])
    action = torch.tensor([0, 0])
    # row 0: the demonstrated module leads the valid one by 0.1 >= 0.05 (module 2 is invalid): 0;
    # row 1: module 1 leads it: 0.5 + 0.05 - 0.2
    assert float(choice_margin(q, mask, action, 0.05)) == pytest.approx(0.35 / 2, rel=1e-6)
    assert float(choice_margin(q[:1], mask[:1], action[:1], 0.2)) == pytest.approx(0.1, rel=1e-6)


def test_the_margin_term_teaches_the_dqn_the_demonstrated_choice() -> None:
    """With only the large-margin term's gradient mattering (one demonstrated step, a reward of 0 elsewhere),
    the DQN's greedy module at the demonstrated state becomes the demonstrated one, which it was not at first."""
    from armforge.catalog import load_catalog
    from armforge.rl.envs.hybrid import hybrid_mask
    from armforge.rl.envs.link_design import continuous_link
    from armforge.rl.hybrid import Layout, _Learner

    cat = load_catalog("hebi-x")
    cfg = HybridConfig(**{**TINY, "hidden": (32, 32), "demo_share": 0.5, "demo_margin": 0.1,
                          "demo_margin_weight": 10.0})
    layout = Layout(cat.max_modules, len(cat), continuous_link(cat)[0])
    learner = _Learner(cfg, layout, 0, np.random.default_rng(0))
    state, goal = np.zeros(layout.state_dim, np.float32), np.array([0.3, 0.1, 0.2], np.float32)
    mask = hybrid_mask(cat, [], cat.max_modules)
    x = layout.inputs(state, {"goal": goal})
    with torch.no_grad():
        first = torch.where(torch.from_numpy(mask), learner.q_net(x)[0], -torch.inf).argmax().item()
    shown = int(next(k for k in np.flatnonzero(mask) if k != first and k != layout.link_index))
    for _ in range(cfg.learning_starts):
        learner.buffer.add(state=state, goal=goal, action=first, u=np.zeros(2), reward=0.0, next_state=state,
                           done=1.0, mask=mask, next_mask=mask)
    learner.demo_choices.add(state=state, goal=goal, action=shown, mask=mask)
    for _ in range(200):
        learner.update(torch.Generator().manual_seed(0))
    with torch.no_grad():
        q = learner.q_net(x)[0]
    assert torch.where(torch.from_numpy(mask), q, -torch.inf).argmax().item() == shown


@pytest.mark.slow
def test_a_checkpoint_written_before_the_demonstration_fields_resumes(tmp_path: Path) -> None:
    """A checkpoint whose config lacks fields added later with default-off values (azimuth_invariant and the
    demonstration fields) resumes, and continues exactly; one with another value of such a field is refused."""
    from armforge.rl.artifacts import CHECKPOINT_NAME, load_checkpoint, save_checkpoint

    straight = _run(tmp_path / "straight", 30)
    _run(tmp_path / "split", 20)
    path = tmp_path / "split" / CHECKPOINT_NAME
    state = load_checkpoint(path)
    for name in ("azimuth_invariant", "demo_share", "demo_imitation", "demo_batch", "demo_margin",
                 "demo_margin_weight"):
        del state["config"][name]
    save_checkpoint(path, state)
    resumed = _run(tmp_path / "split", 30, resume=True)
    for net in straight:
        for name in straight[net]:
            torch.testing.assert_close(straight[net][name], resumed[net][name], rtol=0, atol=0)
    state["config"]["demo_share"] = 0.5
    save_checkpoint(path, state)
    with pytest.raises(ConfigError, match="other hyperparameters"):
        _run(tmp_path / "split", 40, resume=True)


@pytest.mark.slow
def test_greedy_selection_writes_the_best_scoring_networks_and_leaves_the_run_alone(tmp_path: Path) -> None:
    """With select_goals the run scores its greedy designs on validation goals every select_every episodes and
    writes the best networks as best-greedy.pt (which loads and designs); policy.pt is the one the run without
    selection writes, tensor for tensor."""
    import json

    from armforge.rl.dqn import BEST_GREEDY_NAME
    from armforge.rl.hybrid import selection_key

    plain = _run(tmp_path / "plain", 30)
    result = train("hybrid", catalog="hebi-x", episodes=30, seed=0, out_dir=tmp_path / "sel",
                   hyperparameters={**TINY, "select_goals": 5, "select_every": 10})
    selecting = load_policy(result.policy_path).state_dicts
    for net in plain:
        for name in plain[net]:
            torch.testing.assert_close(plain[net][name], selecting[net][name], rtol=0, atol=0)
    scores = [json.loads(x) for x in result.metrics_path.read_text().splitlines() if "greedy_selection" in x]
    assert [s["episode"] for s in scores] == [10, 20, 30]
    best = load_policy(tmp_path / "sel" / BEST_GREEDY_NAME)
    chosen = best.metadata["metrics"]["greedy_selection"]
    assert chosen == result.summary["greedy_selection"] and chosen["episode"] in (10, 20, 30)
    assert selection_key(chosen) == max(selection_key(s["greedy_selection"]) for s in scores)
    assert "episode" in best.metadata["selected_from"]
    design((0.3, 0.1, 0.2), policy=PolicySpec(tmp_path / "sel" / BEST_GREEDY_NAME, "greedy"))


@pytest.mark.slow
def test_a_shortlist_is_scored_again_on_further_validation_goals_and_the_best_there_is_written(
        tmp_path: Path) -> None:
    """select_shortlist keeps the best-scoring copies; at the end each is scored on the next select_more_goals
    validation goals and best-greedy.pt holds the best over all of them: its networks are the chosen episode's
    (the run's last copy is policy.pt's), and policy.pt is still the run's without selection."""
    import json

    from armforge.rl.dqn import BEST_GREEDY_NAME
    from armforge.rl.hybrid import selection_key

    plain = _run(tmp_path / "plain", 30)
    result = train("hybrid", catalog="hebi-x", episodes=30, seed=0, out_dir=tmp_path / "sel",
                   hyperparameters={**TINY, "select_goals": 4, "select_every": 10, "select_shortlist": 3,
                                    "select_more_goals": 4})
    final = load_policy(result.policy_path).state_dicts
    assert all(torch.equal(plain[n][k], final[n][k]) for n in plain for k in plain[n])
    lines = [json.loads(x) for x in result.metrics_path.read_text().splitlines()]
    rescored = [x["greedy_rescored"] for x in lines if "greedy_rescored" in x]
    assert sorted(s["episode"] for s in rescored) == [10, 20, 30] and all(x["goals"] == 8 for x in lines
                                                                         if "greedy_rescored" in x)
    best = load_policy(tmp_path / "sel" / BEST_GREEDY_NAME)
    chosen = best.metadata["metrics"]["greedy_selection"]
    assert best.metadata["metrics"]["selection_goals"] == 8
    assert selection_key(chosen) == max(selection_key(s) for s in rescored)
    first = {x["episode"]: x["greedy_selection"] for x in lines if "greedy_selection" in x}
    assert chosen["first_goals"] == first[chosen["episode"]]
    if chosen["episode"] == 30:
        assert all(torch.equal(final[n][k], best.state_dicts[n][k]) for n in final for k in final[n])
    else:
        assert any(not torch.equal(final[n][k], best.state_dicts[n][k]) for n in final for k in final[n])
    assert "the best on goals 0-8" in best.metadata["selected_from"]


def test_q_values_run_on_one_torch_thread_and_leave_the_setting_alone(tmp_path: Path, monkeypatch) -> None:
    """The search asks a hybrid for Q-values thousands of times per design: each call runs on one torch thread
    (the pool made these tiny products ~50x slower on a loaded machine) and restores the caller's setting."""
    from armforge.arrangement import Arrangement

    result = train("hybrid", catalog="hebi-x", episodes=3, seed=0, hyperparameters=TINY, out_dir=tmp_path)
    policy = HybridPolicy.from_artifact(load_policy(result.policy_path))
    seen: list[int] = []
    forward = policy.q_net.forward
    monkeypatch.setattr(policy.q_net, "forward", lambda x: (seen.append(torch.get_num_threads()), forward(x))[1])
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        policy.q_values(Arrangement(policy.catalog, ()), GOAL)
        assert seen == [1] and torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def test_batched_q_values_are_the_single_calls_and_the_search_s_reach_estimates_use_them() -> None:
    """`q_values_batch` (one forward pass, what policy_search's reach estimates use) and `q_and_links_batch` (what
    its beam uses) give each arm's `q_values`, invalid modules at -inf, to float32 rounding; an empty batch is
    empty."""
    from armforge.arrangement import Arrangement
    from armforge.designers import shipped_policy_path
    from armforge.designers.policy_search import predicted_reach, predicted_reaches
    from armforge.rl.rollout import q_and_links

    policy = HybridPolicy.from_artifact(load_policy(shipped_policy_path("hebi-x-hybrid")))
    finished = [policy.greedy(goal) for goal in ((0.3, 0.2, 0.2), (-0.1, 0.4, 0.3), (0.05, -0.2, 0.5))]
    prefixes = [Arrangement(policy.catalog, arm.slots[:k]) for arm in finished for k in range(len(arm.slots))]
    batch = policy.q_values_batch(prefixes, GOAL)
    assert batch.shape == (len(prefixes), len(policy.catalog))
    for row, prefix in zip(batch, prefixes, strict=True):
        single, _ = policy.q_values(prefix, GOAL)
        assert np.array_equal(np.isinf(row), np.isinf(single))
        assert row[np.isfinite(row)] == pytest.approx(single[np.isfinite(single)], abs=1e-5)
    assert predicted_reaches(policy, finished, list(GOAL)) == pytest.approx(
        [predicted_reach(policy, arm, list(GOAL)) for arm in finished], abs=1e-5)
    assert policy.q_values_batch([], GOAL).shape == (0, len(policy.catalog))
    # the beam's batched Q-values and links (armforge.rl.rollout.q_and_links) are the single calls' too
    for (q, link), prefix in zip(q_and_links(policy, prefixes, GOAL), prefixes, strict=True):
        single, single_link = policy.q_values(prefix, GOAL)
        assert q[np.isfinite(q)] == pytest.approx(single[np.isfinite(single)], abs=1e-5)
        assert np.array_equal(np.isinf(q), np.isinf(single)) and link == pytest.approx(single_link, abs=1e-5)
    assert q_and_links(policy, [], GOAL) == []
