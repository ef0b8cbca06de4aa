"""The learned peers (SB3 DQN, sb3-contrib MaskablePPO) and the bootstrap intervals of the designer benchmark."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np
import pytest

from armforge.arrangement import Arrangement, Slot, allowed_next
from armforge.catalog import load_catalog
from armforge.commands.cli import main
from armforge.errors import ConfigError
from armforge.experiments.bootstrap import bootstrap_ci, paired_difference_ci
from armforge.experiments.harness import BenchmarkRun, Outcome, parse_designers, run_benchmark, summarize, table
from armforge.experiments.peers import (
    PEER_SEARCH,
    PEERS,
    SAME_BUDGET,
    SAME_BUDGET_SEARCH,
    SB3_DQN,
    SUBSECTION,
    UNTRAINED_SEARCH,
    MaskablePPOConfig,
    Peer,
    PeerGuide,
    SB3DQNConfig,
    cache_path,
    check_peer,
    comparison_lines,
    distinct_arms,
    load_or_train,
    make_model,
    report,
    same_budget_dir,
    success_ceiling,
    train_peer,
    training_env,
    untrained_guide,
)
from armforge.goal import Goal
from armforge.objective import DEFAULT_WEIGHTS
from armforge.reach import ReachCache, ReachChecker
from armforge.rl.dqn import train_dqn
from armforge.rl.envs.modular import discrete_mask, encode, valid_actions

GOALS = ([0.3, 0.2, 0.2], [0.1, -0.35, 0.3], [-0.25, 0.25, 0.1])


# ------------------------------------------------------------------------------------------- bootstrap
def test_the_interval_covers_the_sample_mean_and_repeats_with_its_seed() -> None:
    rng = np.random.default_rng(3)
    for values in (rng.random(40) < 0.7, rng.normal(0.4, 0.2, 60), np.full(10, 0.25)):
        low, high = bootstrap_ci(values)
        assert low <= float(np.mean(values)) <= high
        assert bootstrap_ci(values) == (low, high)
    low, high = bootstrap_ci(np.full(10, 0.25))
    assert low == pytest.approx(0.25) and high == pytest.approx(0.25)  # no spread, no width


def test_the_interval_shrinks_with_more_goals() -> None:
    rng = np.random.default_rng(5)
    widths = []
    for n in (25, 100, 400, 1600):
        low, high = bootstrap_ci((rng.random(n) < 0.8).astype(float))
        widths.append(high - low)
    assert all(a > b for a, b in zip(widths, widths[1:], strict=False))
    assert widths[0] / widths[-1] == pytest.approx(8.0, rel=0.35)  # ~ 1 / sqrt(n)


def test_paired_difference_sees_a_consistent_edge_that_unpaired_intervals_blur() -> None:
    rng = np.random.default_rng(7)
    base = rng.normal(0.5, 0.3, 200)
    better = base + 0.02  # a small, consistent per-goal edge
    diff, low, high = paired_difference_ci(better, base)
    assert diff == pytest.approx(0.02) and 0 < low <= diff <= high
    overlap = bootstrap_ci(better)[0] < bootstrap_ci(base)[1]
    assert overlap  # the two one-sample intervals overlap: only the paired one resolves the edge
    with pytest.raises(ConfigError, match="same goals"):
        paired_difference_ci(better, base[:10])
    with pytest.raises(ConfigError, match="no values"):
        bootstrap_ci([])


def test_every_row_carries_its_intervals() -> None:
    outcomes = [Outcome("dqn", (0.3, 0.2, 0.2), reached, f, 1, 0.1, 2.0, 3, verified=reached)
                for reached, f in ((True, 0.6), (False, -0.3), (True, 0.5), (True, 0.55))]
    row = summarize("dqn", outcomes, None)
    assert row.success_ci is not None and row.objective_ci is not None
    assert row.success_ci[0] <= 0.75 <= row.success_ci[1]
    assert row.objective_ci[0] <= row.mean_objective <= row.objective_ci[1]  # type: ignore[operator]
    line = table([row]).splitlines()[-1]
    assert f"75.0% [{row.success_ci[0]:.1%}, {row.success_ci[1]:.1%}]" in line
    assert row.to_json()["success_ci"] == row.success_ci


# ---------------------------------------------------------------------------------------------- peers
def test_peer_names_are_checked() -> None:
    assert parse_designers("dqn,sb3-dqn,maskable-ppo") == ["dqn", SB3_DQN, "maskable-ppo"]
    with pytest.raises(ConfigError, match="--peers: unknown peer"):
        check_peer("a2c")
    with pytest.raises(ConfigError, match="not for a task suite"):
        run_benchmark("hebi-x", goals=1, seed=0, designers=["sb3-dqn"], suite="tool-down")


def test_the_untrained_control_designs_a_suite_s_tasks(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # its guide is trained (one episode, no gradient step) into var/peers here
    run = run_benchmark("hebi-x", goals=1, seed=0, designers=[UNTRAINED_SEARCH], suite="pick-place")
    (row,) = run.rows
    assert row.designer == UNTRAINED_SEARCH and row.available and row.success_rate == 1.0
    assert run.outcomes[UNTRAINED_SEARCH][0].n_goals > 1


@pytest.mark.parametrize("name", PEERS)
def test_a_peer_trains_for_its_episodes_and_designs_valid_arms(name: str, tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    catalog = load_catalog("hebi-x")
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))  # where SB3's default logger would make its folder
    monkeypatch.delenv("SB3_LOGDIR", raising=False)
    model, summary = train_peer(name, catalog, episodes=12, seed=0)
    # no folder of SB3's default logger is left in the temporary directory (torch may keep its own caches there)
    assert [p.name for p in scratch.iterdir() if p.name.startswith("SB3-")] == []
    assert summary["episodes"] == 12  # the budget counts episodes, not steps
    assert summary["steps"] >= 12 and summary["wall_s"] >= 0
    if name != SB3_DQN:
        assert summary["invalid_actions"] == 0  # MaskablePPO samples under the env's masks
    peer = Peer(name, model, catalog, catalog.max_modules, summary)
    with ReachChecker() as checker:
        for goal in GOALS:
            arm = peer.greedy(goal)
            assert arm.is_complete and len(arm) <= catalog.max_modules
            for k, slot in enumerate(arm.slots):  # every module allowed where it stands, none continuous
                assert allowed_next(catalog, [s.index for s in arm.slots[:k]], catalog.max_modules)[slot.index]
                assert discrete_mask(catalog)[slot.index]
        # judged by the designers' reach check (one goal: an untrained arm's misses spend every IK restart)
        evaluation = peer.design(Goal(tuple(GOALS[0])), DEFAULT_WEIGHTS, ReachCache(checker))
        assert evaluation.arrangement == peer.greedy(GOALS[0])
        assert np.isfinite(evaluation.objective) and evaluation.objective <= 1.0


def test_sb3_dqn_guides_the_search_with_its_q_values_of_the_valid_modules() -> None:
    from armforge.designers.policy_search import policy_search

    catalog = load_catalog("hebi-x")
    model, summary = train_peer(SB3_DQN, catalog, episodes=10, seed=0)
    peer = Peer(SB3_DQN, model, catalog, catalog.max_modules, summary)
    guide = PeerGuide(peer)
    first = guide.catalog.modules.index(next(m for m in catalog.modules if m.group == "actuator"))
    for indices in ([], [first]):
        arm = Arrangement(catalog, tuple(Slot(i) for i in indices))
        q = guide.q_values(arm, GOALS[0])
        valid = valid_actions(catalog, indices, catalog.max_modules)
        assert q.shape == (len(catalog),) and np.isfinite(q[valid]).all() and np.isneginf(q[~valid]).all()
    assert int(np.argmax(guide.q_values(Arrangement(catalog, ()), GOALS[0]))) == peer.action(
        np.concatenate([encode([], len(catalog), catalog.max_modules), np.float32(GOALS[0])]),
        valid_actions(catalog, [], catalog.max_modules))  # the peer's own greedy choice
    with ReachChecker() as checker:
        result = policy_search(guide, Goal(tuple(GOALS[0])), DEFAULT_WEIGHTS, cache=ReachCache(checker))
    assert result.evaluation.arrangement.is_complete and result.checks >= 1
    with pytest.raises(ConfigError, match="only sb3-dqn has Q-values"):
        PeerGuide(Peer("maskable-ppo", None, catalog, catalog.max_modules, {}))


def test_a_trained_peer_is_cached_and_loads_to_the_same_designs(tmp_path: Path) -> None:
    catalog = load_catalog("hebi-x")
    first = load_or_train("maskable-ppo", catalog, episodes=10, seed=1, cache_dir=tmp_path)
    path = cache_path("maskable-ppo", catalog, 10, 1, tmp_path)
    assert path.is_file() and path.with_suffix(".json").is_file()
    again = load_or_train("maskable-ppo", catalog, episodes=10, seed=1, cache_dir=tmp_path)
    assert again.summary == first.summary | {"config": again.summary["config"]}
    assert [again.greedy(g).names for g in GOALS] == [first.greedy(g).names for g in GOALS]


def run_of(rows: dict[str, list[tuple[bool, float, str]]]) -> BenchmarkRun:
    outcomes = {name: [Outcome(name, (0.3, 0.2, 0.2), reached, f, 1, 0.1, 2.0, 3, [arm], verified=reached)
                       for reached, f, arm in values] for name, values in rows.items()}
    summaries = [summarize(name, o, None) for name, o in outcomes.items()]
    return BenchmarkRun("hebi-x", "test", 0, 1, [np.zeros(3)] * len(next(iter(rows.values()))), summaries,
                        outcomes, 1.0)


def test_the_report_says_whether_ours_beats_the_peers(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # no cached peers' training summaries here: their cells read n/a
    n = 60
    ours = [(True, 0.6 + 0.001 * g, f"arm{g}") for g in range(n)]
    peer = [(g % 3 != 0, 0.5 if g % 3 else -0.2, "one-arm") for g in range(n)]
    won = run_of({SAME_BUDGET: ours, "sb3-dqn": peer, "maskable-ppo": peer})
    text = report(won, "armforge bench designers --peers", table(won.rows))
    assert text.startswith(f"### {SUBSECTION}\n") and "**met**" in text
    assert comparison_lines(won)[0].startswith(f"{SAME_BUDGET} beats sb3-dqn: success +33.3 points")
    assert distinct_arms(won) == [(SAME_BUDGET, n, 1), ("sb3-dqn", 1, n), ("maskable-ppo", 1, n)]
    lost = run_of({SAME_BUDGET: peer, "sb3-dqn": ours, "maskable-ppo": ours})
    assert "**not met**" in report(lost, "cmd", table(lost.rows))
    assert comparison_lines(lost)[1].startswith(f"{SAME_BUDGET} loses to maskable-ppo")
    tie = run_of({SAME_BUDGET: ours, "sb3-dqn": ours, "maskable-ppo": peer})
    assert comparison_lines(tie)[0].startswith(f"{SAME_BUDGET} does not clearly beat sb3-dqn") and "not resolved" in \
        comparison_lines(tie)[0]
    rival = report(run_of({SAME_BUDGET_SEARCH: ours, PEER_SEARCH: peer}), "cmd", "")
    assert f"Our guide against theirs in the same search (`{SAME_BUDGET_SEARCH}` against `{PEER_SEARCH}`" in rival
    assert "**ours better** in this run; success +33.3 points" in rival
    level = report(run_of({SAME_BUDGET_SEARCH: ours, PEER_SEARCH: ours}), "cmd", "")
    assert "**ours not clearly better** in this run" in level
    searched = run_of({SAME_BUDGET: peer, SAME_BUDGET_SEARCH: ours, "sb3-dqn": peer, "maskable-ppo": peer})
    both = report(searched, "cmd", table(searched.rows))  # the greedy row loses, the search it guides wins
    assert "judged on `dqn-same-budget`" in both and "**not met** in this run." in both
    assert f"Target 3 read for the designer a user runs (`{SAME_BUDGET_SEARCH}`" in both
    assert both.count("**met** in this run") == 1
    assert "spends 1.0 IK calls per design against the peers' 1.0, 1.0" in both
    assert "What its guide's training adds" not in both  # no untrained control in that run
    control = report(run_of({SAME_BUDGET_SEARCH: ours, UNTRAINED_SEARCH: peer, "sb3-dqn": peer}), "cmd", "")
    assert (f"What its guide's training adds (`{SAME_BUDGET_SEARCH}` against `{UNTRAINED_SEARCH}`" in control
            and "success +33.3 points" in control and "F higher on 60 goals, equal on 0, lower on 0." in control)
    guided = run_of({SAME_BUDGET_SEARCH: ours, "sb3-dqn": peer})
    assert "\n| dqn-same-budget | ours | n/a |" in report(guided, "cmd", "")  # its guide's row (none cached here)
    shipped_only = run_of({"dqn": ours, "sb3-dqn": peer, "maskable-ppo": peer})  # the shipped DQN trained 6,000
    assert "Target 3" not in report(shipped_only, "cmd", table(shipped_only.rows))
    assert "cannot be met" not in text


def test_the_report_names_the_peers_training_seed_and_a_peer_seed_needs_the_peers() -> None:
    import dataclasses

    from armforge.experiments.harness import run_benchmark

    n = 10
    run = dataclasses.replace(run_of({SAME_BUDGET: [(True, 0.6, "a")] * n, "sb3-dqn": [(True, 0.5, "b")] * n}),
                              peer_seed=2)
    text = report(run, "cmd", table(run.rows))
    assert "training-stream goals (seed 2)" in text and "episodes and seed 2," in text
    with pytest.raises(ConfigError, match="--peer-seed is the peers' training seed"):
        run_benchmark("hebi-x", goals=1, seed=0, designers=["exact"], peer_seed=1)
    with pytest.raises(ConfigError, match="--peer-seed must not be negative"):
        run_benchmark("hebi-x", goals=1, seed=0, designers=["sb3-dqn"], peer_seed=-1)


def test_the_report_says_when_no_designer_could_beat_a_peer_on_success() -> None:
    """A peer that misses 1 of 60 goals cannot be beaten on success by paired intervals above 0: even reaching
    every goal gives +1.7 points with a low end of 0. One that misses 20 can be."""
    n = 60
    ours = [(True, 0.6, f"arm{g}") for g in range(n)]
    near = [(g != 0, 0.5, "one-arm") for g in range(n)]
    far = [(g % 3 != 0, 0.5, "one-arm") for g in range(n)]
    run = run_of({SAME_BUDGET: ours, "sb3-dqn": far, "maskable-ppo": near})
    d, low, _ = success_ceiling(run, "maskable-ppo")
    assert d == pytest.approx(1 / 60) and low == 0.0 and success_ceiling(run, "sb3-dqn")[1] > 0
    text = report(run, "cmd", table(run.rows))
    assert "**not met**" in text
    assert "cannot be met against maskable-ppo on these goals: it misses 1 of 60" in text
    assert "against sb3-dqn on these" not in text


@pytest.mark.parametrize("name", PEERS)
def test_a_peer_trained_twice_with_one_seed_is_the_same(name: str) -> None:
    import torch

    # small warm-ups, so that a few episodes already take gradient steps
    config = SB3DQNConfig(learning_starts=8, batch_size=8) if name == SB3_DQN else MaskablePPOConfig(n_steps=16,
                                                                                                        batch_size=8)
    env = training_env(load_catalog("hebi-x"))
    try:
        untrained = make_model(name, env, 3, config).policy.state_dict()
    finally:
        env.reach.checker.close()
    first, summary = train_peer(name, "hebi-x", episodes=12, seed=3, config=config)
    again, repeat = train_peer(name, "hebi-x", episodes=12, seed=3, config=config)
    a, b = first.policy.state_dict(), again.policy.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], untrained[k]) for k in a)  # it did learn something
    assert summary["config"]["batch_size"] == 8
    assert (summary["steps"], summary["invalid_actions"]) == (repeat["steps"], repeat["invalid_actions"])


@pytest.mark.slow  # ~10 s: two short trainings and five designers on two goals
def test_the_cli_runs_the_peers_beside_ours_from_the_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    # Plumbing only: tiny real peers (10 episodes) put where `--peers` looks for the 3,500-episode ones.
    monkeypatch.chdir(tmp_path)
    catalog = load_catalog("hebi-x")
    for name in PEERS:
        model, summary = train_peer(name, catalog, episodes=10, seed=0)
        path = cache_path(name, catalog, 3500, 0, Path("var") / "peers")
        path.parent.mkdir(parents=True, exist_ok=True)
        model.save(path)
        path.with_suffix(".json").write_text(json.dumps(summary), encoding="utf-8")
    train_dqn(catalog="hebi-x", episodes=10, seed=0, weights=DEFAULT_WEIGHTS, hyperparameters={"random_episodes": 5},
              out_dir=same_budget_dir(catalog))  # where `--peers` looks for our 3,500-episode DQN
    docs = tmp_path / "docs" / "BENCHMARKS.md"
    docs.parent.mkdir()
    docs.write_text("# Benchmarks\n\n## Designers\n\nintro\n\n### hebi-x\n\nkeep me\n", encoding="utf-8")
    assert main(["bench", "designers", "--peers", "--goals", "2", "--per-goal", "goals.jsonl", "--json",
                 "--write-docs"]) == 0
    rows = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert [r["designer"] for r in rows] == ["dqn", SAME_BUDGET, "hybrid", "policy-search", SAME_BUDGET_SEARCH,
                                             UNTRAINED_SEARCH, *PEERS, PEER_SEARCH]
    assert all(r["available"] and r["success_ci"][0] <= r["success_rate"] <= r["success_ci"][1] for r in rows)
    lines = [json.loads(line) for line in (tmp_path / "goals.jsonl").read_text(encoding="utf-8").splitlines()]
    assert len(lines) == 2 * len(rows) and {line["goal_index"] for line in lines} == {0, 1}
    text = docs.read_text(encoding="utf-8")
    assert "keep me" in text and f"### {SUBSECTION}\n" in text and "--catalog hebi-x" in text
    assert "| sb3-dqn | SB3 DQN | 10 |" in text  # the cached summary's real episode count


def test_the_untrained_guide_took_no_gradient_step_and_is_cached(tmp_path: Path) -> None:
    from armforge.rl.artifacts import CHECKPOINT_NAME, load_checkpoint, load_policy

    path = untrained_guide("hebi-x", seed=0, cache_dir=tmp_path)
    assert load_checkpoint(path.parent / CHECKPOINT_NAME)["gradient_steps"] == 0
    assert load_policy(path).metadata["episodes"] == 1
    stamp = path.stat().st_mtime_ns
    assert untrained_guide("hebi-x", seed=0, cache_dir=tmp_path) == path and path.stat().st_mtime_ns == stamp
    trained = same_budget_dir(load_catalog("hebi-x"), 1, 0, tmp_path / "other")  # a folder holding a trained net
    train_dqn(catalog="hebi-x", episodes=40, seed=0, weights=DEFAULT_WEIGHTS,
              hyperparameters={"random_episodes": 1, "learning_starts": 16}, out_dir=trained)
    with pytest.raises(ConfigError, match="took [1-9][0-9]* gradient steps"):
        untrained_guide("hebi-x", seed=0, cache_dir=tmp_path / "other")
