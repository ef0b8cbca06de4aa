"""DQN: config validation, masked double-DQN target, learning, determinism, exact resume, stopping."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from armforge.arrangement import Arrangement
from armforge.catalog import load_catalog
from armforge.errors import ConfigError
from armforge.goal import Goal
from armforge.objective import Weights
from armforge.reach import ReachCache, ReachChecker, evaluate
from armforge.rl import dqn
from armforge.rl.artifacts import CHECKPOINT_NAME, load_checkpoint, load_policy, save_checkpoint
from armforge.rl.configs import FIELDS_ADDED, DQNConfig
from armforge.rl.dqn import DQNPolicy, td_target, train_dqn
from armforge.rl.training import Progress

GOAL = [0.3, 0.2, 0.25]
FAST = {"random_episodes": 10, "temperature_decay": 20.0, "learning_starts": 32, "batch_size": 32,
        "hidden": [32, 32], "validate_every": 1000, "checkpoint_every": 1000, "target_update_every": 20}


def _train(out: Path, episodes: int, *, seed: int = 0, resume: bool = False, **overrides: object):
    return train_dqn(catalog="paper-mini", episodes=episodes, seed=seed, weights=Weights(),
                     hyperparameters={**FAST, **overrides}, out_dir=out, resume=resume)


def _weights(path: Path) -> dict[str, torch.Tensor]:
    return load_policy(path).state_dicts["q_net"]


def test_config_validation_names_the_problem() -> None:
    with pytest.raises(ConfigError, match="temperature"):
        DQNConfig(temperature_min=0.9, temperature_start=0.5)
    with pytest.raises(ConfigError, match="batch_size"):
        DQNConfig(batch_size=0)
    with pytest.raises(ConfigError, match="unknown hyperparameter.*learning_rat\\b"):
        _train(Path("/nonexistent"), 1, learning_rat=0.1)
    with pytest.raises(ConfigError, match="gamma"):
        _train(Path("/nonexistent"), 1, gamma="high")


def test_temperature_schedule() -> None:
    cfg = DQNConfig()
    assert cfg.temperature(0) == pytest.approx(0.5)
    assert cfg.temperature(1000) == pytest.approx(0.01 + 0.49 * math.exp(-1))
    assert cfg.temperature(10**6) == pytest.approx(0.01)


class _Fixed(nn.Module):
    """A 'network' returning fixed Q-values whatever the input."""

    def __init__(self, values: list[float]) -> None:
        super().__init__()
        self.values = torch.tensor(values)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.values.expand(x.shape[0], -1)


@pytest.mark.parametrize("double", [True, False])
def test_bootstrap_target_ignores_invalid_actions(double: bool) -> None:
    online = _Fixed([100.0, 1.0, 2.0])   # action 0 looks best but is invalid
    target = _Fixed([50.0, 3.0, 7.0])
    mask = torch.tensor([[False, True, True], [False, False, False]])
    reward = torch.tensor([0.5, 0.25])
    done = torch.tensor([0.0, 1.0])
    out = td_target(online, target, reward, torch.zeros(2, 4), done, mask, gamma=1.0, double=double)
    # double: online picks action 2 among valid {1, 2}; target values it 7. plain: max over valid = 7.
    assert out[0].item() == pytest.approx(0.5 + 7.0)
    assert out[1].item() == pytest.approx(0.25), "a terminal next state adds nothing"
    online_prefers_1 = _Fixed([100.0, 9.0, 2.0])
    out = td_target(online_prefers_1, target, reward, torch.zeros(2, 4), done, mask, gamma=0.5, double=double)
    assert out[0].item() == pytest.approx(0.5 + 0.5 * (3.0 if double else 7.0))


@pytest.mark.slow
def test_dqn_learns_a_one_goal_task(tmp_path: Path) -> None:
    # 250 episodes were marginal once feasibility joined the reach check (seed 1: success 0.16 over the
    # last 50, greedy arm missing); 400 reach 1.0 there (seeds 0-2 measured, 2026-12-16).
    result = _train(tmp_path, 400, seed=1, goal_m=GOAL, random_episodes=30, temperature_decay=30.0,
                    hidden=[128, 128], learning_starts=64, batch_size=128, target_update_every=50)
    episodes = [json.loads(line) for line in result.metrics_path.read_text().splitlines()]
    episodes = [e for e in episodes if "return" in e]
    random_phase = np.mean([e["success"] for e in episodes[:30]])
    learned = np.mean([e["success"] for e in episodes[-50:]])
    assert learned > random_phase + 0.1, (random_phase, learned)
    policy = DQNPolicy.from_artifact(load_policy(result.policy_path))
    arm = policy.greedy(GOAL)
    with ReachChecker() as checker:
        assert evaluate(arm, Goal(GOAL), cache=ReachCache(checker)).reach.reached, arm.names


def test_same_seed_gives_identical_weights(tmp_path: Path) -> None:
    a = _weights(_train(tmp_path / "a", 40, seed=3).policy_path)
    b = _weights(_train(tmp_path / "b", 40, seed=3).policy_path)
    c = _weights(_train(tmp_path / "c", 40, seed=4).policy_path)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)


def test_gradient_steps_beside_the_environment_steps_change_nothing(tmp_path: Path,
                                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """The gradient steps run in a second thread while the environments step (dqn.Updates); run in line
    after the actions are chosen instead, they give the same tensors and the same episodes."""

    threaded = _train(tmp_path / "threaded", 40, seed=3)

    def inline(self: dqn.Updates, count: int) -> None:
        for _ in range(count):
            self.learner.update()

    monkeypatch.setattr(dqn.Updates, "start", inline)
    in_line = _train(tmp_path / "inline", 40, seed=3)
    a, b = _weights(threaded.policy_path), _weights(in_line.policy_path)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert threaded.metrics_path.read_text() == in_line.metrics_path.read_text()


def test_validation_during_training_designs_with_the_current_net(tmp_path: Path) -> None:
    """The last validation is of the network the run saved (it once read weights copied at the start)."""
    from armforge.rl.envs.modular import VALIDATION_GOALS_M

    result = _train(tmp_path, 60, seed=1, validate_every=60)
    validation = [json.loads(x)["validation"] for x in result.metrics_path.read_text().splitlines()
                  if '"validation"' in x][-1]
    policy = DQNPolicy.from_artifact(load_policy(result.policy_path))
    assert [v["arrangement"] for v in validation] == [policy.greedy(g).names for g in VALIDATION_GOALS_M]


def test_resume_continues_exactly(tmp_path: Path) -> None:
    straight = _train(tmp_path / "straight", 50, seed=5)
    _train(tmp_path / "split", 25, seed=5)
    resumed = _train(tmp_path / "split", 50, seed=5, resume=True)
    assert resumed.episodes == 50
    a, b = _weights(straight.policy_path), _weights(resumed.policy_path)
    assert all(torch.equal(a[k], b[k]) for k in a)
    lines = [json.loads(x) for x in resumed.metrics_path.read_text().splitlines() if '"return"' in x]
    assert [e["episode"] for e in lines] == list(range(1, 51))
    straight_lines = [json.loads(x) for x in straight.metrics_path.read_text().splitlines() if '"return"' in x]
    assert [e["return"] for e in lines] == [e["return"] for e in straight_lines]


def test_overlapped_checks_are_deterministic_and_resume_exactly(tmp_path: Path,
                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    """overlap_checks (an environment whose action finishes its arm steps at the next vector step, its check
    running meanwhile): the same tensors and episodes with the checks in the reach process or in this one, a
    run stopped with arms waiting resumes exactly, and the flag does change the run."""
    straight = _train(tmp_path / "straight", 50, seed=5, overlap_checks=True)
    _train(tmp_path / "split", 24, seed=5, overlap_checks=True)
    assert load_checkpoint(tmp_path / "split" / CHECKPOINT_NAME)["waiting"]  # two arms wait for their checks
    resumed = _train(tmp_path / "split", 50, seed=5, resume=True, overlap_checks=True)
    monkeypatch.setenv("ARMFORGE_REACH_PROCESS", "0")
    here = _train(tmp_path / "here", 50, seed=5, overlap_checks=True)
    plain = _train(tmp_path / "plain", 50, seed=5, overlap_checks=False)
    a = _weights(straight.policy_path)
    for other in (resumed, here):
        b = _weights(other.policy_path)
        assert all(torch.equal(a[k], b[k]) for k in a)
    returns = [[json.loads(x)["return"] for x in r.metrics_path.read_text().splitlines() if '"return"' in x]
               for r in (straight, resumed, here, plain)]
    assert returns[0] == returns[1] == returns[2] and len(returns[0]) == 50
    assert returns[3] != returns[0]


def test_replay_keeps_codes_as_booleans_and_resumes_from_float_checkpoints(tmp_path: Path) -> None:
    """The one-hot codes are stored as booleans (a quarter of the checkpoint's bytes); a checkpoint written
    before, with float32 codes and without the fields added since, resumes to the same weights."""
    before = FIELDS_ADDED[DQNConfig]  # how runs went before those fields
    straight = _train(tmp_path / "straight", 50, seed=5, **before)
    _train(tmp_path / "split", 25, seed=5, **before)
    path = tmp_path / "split" / CHECKPOINT_NAME
    state = load_checkpoint(path)
    data = state["buffer"]["data"]
    assert data["codes"].dtype == np.bool_ and data["next_codes"].dtype == np.bool_
    assert data["next_codes"].any(axis=1).all()  # a state after a step holds at least one module
    for key in ("codes", "next_codes"):
        data[key] = data[key].astype(np.float32)  # what an older trainer wrote
    config = json.loads(state["config"])
    del config["select_goals"], config["select_every"]  # fields it did not have yet (their defaults: off)
    del config["ik_pose_restarts"], config["overlap_checks"]  # added later: FIELDS_ADDED says how it ran
    state["config"] = json.dumps(config)
    save_checkpoint(path, state)
    resumed = _train(tmp_path / "split", 50, seed=5, resume=True, **before)
    a, b = _weights(straight.policy_path), _weights(resumed.policy_path)
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_resume_refuses_a_different_run(tmp_path: Path) -> None:
    _train(tmp_path, 5, seed=5)
    with pytest.raises(ConfigError, match="different run"):
        _train(tmp_path, 10, seed=6, resume=True)
    with pytest.raises(ConfigError, match="no checkpoint"):
        _train(tmp_path / "empty", 10, resume=True)


def test_resume_reads_the_config_as_a_value_not_as_text(tmp_path: Path) -> None:
    """A checkpoint written before the task-mix fields became one group lists them in another order: the
    same config, so it resumes; a changed value is still refused."""
    from armforge.rl.artifacts import save_checkpoint

    _train(tmp_path, 5, seed=5)
    path = tmp_path / "checkpoint.pt"
    state = load_checkpoint(path)
    saved = json.loads(state["config"])
    save_checkpoint(path, {**state, "config": json.dumps(dict(reversed(saved.items())))})
    assert _train(tmp_path, 8, seed=5, resume=True).episodes == 8
    state = load_checkpoint(path)
    save_checkpoint(path, {**state, "config": json.dumps({**json.loads(state["config"]), "envs": 3})})
    with pytest.raises(ConfigError, match="different run"):
        _train(tmp_path, 10, seed=5, resume=True)


def test_callback_false_stops_cleanly_with_checkpoint(tmp_path: Path) -> None:
    seen: list[Progress] = []

    def callback(progress: Progress) -> bool:
        seen.append(progress)
        return progress.episode < 7

    result = train_dqn(catalog="paper-mini", episodes=100, seed=0, weights=Weights(), hyperparameters=FAST,
                       out_dir=tmp_path, callback=callback)
    assert result.stopped and result.episodes == 7 and len(seen) == 7
    assert seen[-1].total_episodes == 100 and seen[-1].episodes_per_s > 0
    assert load_checkpoint(result.checkpoint_path)["episode"] == 7
    assert load_policy(result.policy_path).metadata["episodes"] == 7


def test_q_values_mask_invalid_actions_with_minus_inf(tmp_path: Path) -> None:
    result = _train(tmp_path, 5)
    cat = load_catalog("paper-mini")
    policy = DQNPolicy.from_artifact(load_policy(result.policy_path))
    first = policy.q_values([], GOAL)
    assert np.isfinite(first[cat.index("X8-9")]) and np.isneginf(first[cat.index("gripper")])
    after = policy.q_values(Arrangement.from_names(cat, ["X8-9"]), GOAL)
    assert np.isneginf(after[cat.index("X8-9")]) and np.isfinite(after[cat.index("gripper")])
    arm = policy.greedy(GOAL)
    assert arm.is_complete and len(arm) <= cat.max_modules


# --- conditioning (issue 14): weights and task as inputs, bound policies, legacy artifacts ------------


def test_set_encoder_does_not_depend_on_goal_order() -> None:
    from armforge.rl.networks import ConditionedQNet
    from armforge.rl.tasks import Condition
    from armforge.task import Task

    torch.manual_seed(0)
    net = ConditionedQNet(4, 6, (32, 32), 6)
    goals = [{"position": [0.3, 0.1, 0.2]}, {"position": [-0.2, 0.3, 0.1], "tool_axis": [0, 0, -1]},
             {"position": [0.1, -0.3, 0.4]}]
    a = Condition.of(Task.parse({"goals": goals}), Weights())
    b = Condition.of(Task.parse({"goals": goals[::-1]}), Weights())
    one = Condition.of(Task.parse({"goals": goals[:1]}), Weights())
    arm = torch.zeros(3, 24)
    arm[1, 0] = arm[2, 6] = 1.0

    def q(c: object) -> torch.Tensor:
        t = {k: torch.from_numpy(getattr(c, k)).unsqueeze(0).expand(3, *getattr(c, k).shape) for k in
             ("weights", "goals", "task")}
        with torch.no_grad():
            return net(arm, t["weights"], t["goals"], t["task"])

    assert not np.array_equal(a.goals, b.goals)
    torch.testing.assert_close(q(a), q(b), rtol=1e-5, atol=1e-6)
    assert not torch.allclose(q(a), q(one))


def test_conditioned_policy_reads_the_weights_and_the_facade_binds_it(tmp_path: Path) -> None:
    from armforge.designers import PolicySpec
    from armforge.designers.facade import design
    from armforge.reach.bounds import prefix_screen
    from armforge.rl.dqn import BoundDQNPolicy
    from armforge.rl.tasks import reward_scale
    from armforge.task import Task

    result = _train(tmp_path, 40, seed=2)
    artifact = load_policy(result.policy_path)
    assert artifact.metadata["inputs"] == ["arrangement", "weights", "task"]
    lines = [json.loads(x) for x in result.metrics_path.read_text().splitlines() if '"return"' in x]
    assert len({tuple(e["weights"]) for e in lines}) > 5  # the weights are drawn per episode
    policy = DQNPolicy.from_artifact(artifact)
    task = Task.single(Goal(GOAL))
    cheap, heavy = Weights(0.0, 0.0), Weights(1.0, 1.0)
    bound = policy.conditioned_on(task, heavy)
    assert isinstance(bound, BoundDQNPolicy)
    scale = reward_scale(heavy, policy.bound)
    assert scale > 1 and bound.weights == Weights(1.0 / scale, 1.0 / scale)
    assert not np.allclose(policy.conditioned_on(task, cheap).q_values([]), bound.q_values([]))
    for weights in (cheap, heavy):
        made = design(GOAL, weights, policy=PolicySpec(result.policy_path, "greedy"))
        # the greedy mode's rollout skips modules the sound reach bound excludes (prefix_screen)
        expected = policy.conditioned_on(task, weights).greedy(
            excluded=prefix_screen(task, policy.catalog, policy.max_modules))
        assert made.evaluation.arrangement.slots == expected.slots
        assert made.to_json()["policy"]["mode"] == "greedy"


def test_artifacts_from_before_conditioning_load_and_design_as_before() -> None:
    from armforge.designers import PolicySpec, shipped_policy_path
    from armforge.designers.facade import design
    from armforge.rl.dqn import LegacyDQNPolicy

    # the paper-mini-dqn shipped until 2026-12-16 (c5be06e's `armforge train dqn --catalog paper-mini --episodes 4000
    # --seed 0`), trained before conditioning; kept as test data since the shipped one is conditioned
    before = Path(__file__).parent / "data" / "paper-mini-dqn-before-conditioning.pt"
    artifact = load_policy(before)
    assert "inputs" not in artifact.metadata
    policy = DQNPolicy.from_artifact(artifact)
    assert isinstance(policy, LegacyDQNPolicy)
    arm = policy.greedy(GOAL)
    assert arm.is_complete
    assert policy.greedy(GOAL, Weights(1.0, 1.0)).slots == arm.slots  # one weight setting: ignored
    made = design(GOAL, Weights(), policy=PolicySpec(str(before), "greedy"), catalog="paper-mini")
    assert made.evaluation.arrangement.slots == arm.slots
    shipped = load_policy(shipped_policy_path("paper-mini-dqn"))  # retrained with today's trainer: conditioned
    assert shipped.metadata["inputs"] == ["arrangement", "weights", "task"]


def test_design_greedy_flag_rolls_out_whatever_mode_is_named(tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    from armforge.commands.cli import main
    from armforge.reach.bounds import prefix_screen
    from armforge.task import Task

    result = _train(tmp_path, 12, seed=2)
    goal = [str(v) for v in GOAL]
    weights = ["--w-joints", "0.2", "--w-mass", "0.05"]
    assert main(["design", "--goal", *goal, "--policy", f"{result.policy_path}+search", "--greedy", *weights]) == 0
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert line["policy"]["mode"] == "greedy"
    task = Task.single(Goal(GOAL))
    policy = DQNPolicy.from_artifact(load_policy(result.policy_path))
    expected = policy.conditioned_on(task, Weights(0.2, 0.05)).greedy(
        excluded=prefix_screen(task, policy.catalog, policy.max_modules))
    assert [m["name"] for m in line["arrangement"]["modules"]] == list(expected.names)
    assert main(["design", "--goal", *goal, "--greedy", "--catalog", "paper-mini"]) == 0  # the default designer's
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert line["policy"]["name"] == "paper-mini-dqn" and line["policy"]["mode"] == "greedy"


def test_screened_greedy_never_finishes_an_arm_the_bound_proves_short() -> None:
    """On a validation goal where the shipped policy's plain greedy arm is provably short, the screened
    rollout (greedy mode's) builds one the bound keeps; a screen that excludes nothing changes nothing."""
    from armforge.designers import shipped_policy_path
    from armforge.experiments.streams import stream
    from armforge.reach import reach_excluded
    from armforge.reach.bounds import prefix_screen
    from armforge.task import Task

    catalog = load_catalog("hebi-x")
    policy = DQNPolicy.from_artifact(load_policy(shipped_policy_path("hebi-x-dqn")), catalog)
    goal = stream("validation").goals(55)[54]
    task = Task.single(Goal.parse(goal))
    bound = policy.conditioned_on(task, Weights())
    plain = bound.greedy()
    assert reach_excluded(plain, goal), plain.names  # the shipped policy's short arm (0.274 m away)
    assert bound.greedy(excluded=lambda a: False).slots == plain.slots
    screened = bound.greedy(excluded=prefix_screen(task, catalog, policy.max_modules))
    assert screened.is_complete and not reach_excluded(screened, goal), screened.names


def test_a_run_that_selects_a_greedy_policy_writes_the_best_net_and_the_same_policy(tmp_path: Path) -> None:
    """select_goals scores the greedy designs every select_every episodes (logged), writes the best net as
    best-greedy.pt with the episode it comes from, and leaves policy.pt as the run without it."""
    from armforge.rl.dqn import BEST_GREEDY_NAME, SELECTION_WEIGHTS, selection_key

    plain = _train(tmp_path / "plain", 30, seed=3)
    chosen = _train(tmp_path / "select", 30, seed=3, select_goals=3, select_every=10)
    a, b = _weights(plain.policy_path), _weights(chosen.policy_path)
    assert all(torch.equal(a[k], b[k]) for k in a)
    scores = [json.loads(x) for x in chosen.metrics_path.read_text().splitlines() if "greedy_selection" in x]
    assert [s["episode"] for s in scores] == [10, 20, 30]
    assert all(len(s["greedy_selection"]["per_weights"]) == len(SELECTION_WEIGHTS) for s in scores)
    best = max(scores, key=lambda s: selection_key(s["greedy_selection"]))
    artifact = load_policy(chosen.policy_path.with_name(BEST_GREEDY_NAME))
    assert artifact.metadata["episodes"] == best["episode"] == chosen.summary["greedy_selection"]["episode"]
    assert isinstance(DQNPolicy.from_artifact(artifact), DQNPolicy)
    assert not (tmp_path / "plain" / BEST_GREEDY_NAME).exists()
    # the success targets first, then F: a long arm that reaches everything at a poor F loses
    good = {"success": 0.96, "per_weights": [0.95, 0.96, 0.95, 0.92, 0.91], "objective_default": 0.60}
    long_arm = {"success": 0.99, "per_weights": [0.99] * 5, "objective_default": 0.52}
    short = {"success": 0.90, "per_weights": [0.95, 0.97, 0.9, 0.85, 0.83], "objective_default": 0.70}
    assert selection_key(long_arm) < selection_key(good) and selection_key(short) < selection_key(long_arm)


def test_a_shortlisted_net_is_chosen_on_the_further_goals_too(tmp_path: Path) -> None:
    """select_shortlist + select_more_goals: the kept nets are scored on the next validation goals at the end;
    best-greedy.pt is the best pooled over both sets (the metrics log each), policy.pt is unchanged."""
    from armforge.rl.dqn import BEST_GREEDY_NAME, selection_key

    plain = _train(tmp_path / "plain", 30, seed=3)
    chosen = _train(tmp_path / "select", 30, seed=3, select_goals=3, select_every=10, select_shortlist=2,
                    select_more_goals=2)
    a, b = _weights(plain.policy_path), _weights(chosen.policy_path)
    assert all(torch.equal(a[k], b[k]) for k in a)
    lines = [json.loads(x) for x in chosen.metrics_path.read_text().splitlines()]
    rescored = [x["greedy_rescored"] for x in lines if "greedy_rescored" in x]
    assert len(rescored) == 2 and all(x["goals"] == 5 for x in lines if "greedy_rescored" in x)
    artifact = load_policy(chosen.policy_path.with_name(BEST_GREEDY_NAME))
    picked = artifact.metadata["metrics"]["greedy_selection"]
    assert artifact.metadata["metrics"]["selection_goals"] == 5 and artifact.metadata["episodes"] == picked["episode"]
    assert selection_key(picked) == max(selection_key(s) for s in rescored)
    assert len(picked["per_weights"]) == len(picked["first_goals"]["per_weights"])
    assert isinstance(DQNPolicy.from_artifact(artifact), DQNPolicy)


def test_a_checkpoint_from_before_the_shortlist_resumes_with_its_best_net(tmp_path: Path) -> None:
    """A checkpoint written before the shortlist kept one "best_greedy" (with its "q_net"); resuming takes it as
    the shortlist's one entry, so the run's best-greedy.pt can still be that net."""
    from armforge.rl.artifacts import load_checkpoint, save_checkpoint
    from armforge.rl.dqn import BEST_GREEDY_NAME

    first = _train(tmp_path / "run", 20, seed=3, select_goals=3, select_every=10, checkpoint_every=10)
    state = load_checkpoint(first.checkpoint_path)
    (entry,) = state.pop("shortlist")
    state["best_greedy"] = {**{k: v for k, v in entry.items() if k != "networks"}, "q_net": entry["networks"]["q_net"]}
    save_checkpoint(first.checkpoint_path, state)
    resumed = _train(tmp_path / "run", 20, seed=3, select_goals=3, select_every=10, checkpoint_every=10, resume=True)
    artifact = load_policy(resumed.policy_path.with_name(BEST_GREEDY_NAME))
    assert artifact.metadata["episodes"] == entry["episode"]
    got = artifact.state_dicts["q_net"]
    assert all(torch.equal(got[k], entry["networks"]["q_net"][k]) for k in got)
