"""The designer benchmark: gap arithmetic on hand-made rows, the docs writer, the CLI and a tiny DQN."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from armforge.commands.cli import main
from armforge.errors import ConfigError
from armforge.experiments.harness import (
    Outcome,
    build_designers,
    default_policy_paths,
    gap_to_exact,
    parse_designers,
    run_benchmark,
    summarize,
    write_section,
)
from armforge.experiments.streams import TEST
from armforge.objective import Weights
from armforge.rl.dqn import train_dqn

KEYS = {"designer", "success_rate", "verified_rate", "mean_objective", "mean_gap_to_exact", "ik_calls_per_design",
        "median_seconds_per_design", "mean_mass_kg", "mean_joints"}


def outcome(name: str, f: float, reached: bool, ik: int = 10, seconds: float = 1.0) -> Outcome:
    return Outcome(name, (0.3, 0.2, 0.2), reached, f, ik, seconds, 2.0, 2, verified=reached)


def test_gap_arithmetic_on_hand_made_rows() -> None:
    exact = [outcome("exact", 0.8, True), outcome("exact", 0.5, True), outcome("exact", -0.1, False)]
    other = [outcome("dqn", 0.72, True, ik=4, seconds=0.1), outcome("dqn", 0.5, True, ik=8, seconds=0.3),
             outcome("dqn", 0.3, True, ik=30, seconds=0.2)]
    row = summarize("dqn", other, exact)
    # Goal 3 is left out: exact did not reach it. Gaps 0.1 and 0.0.
    assert row.mean_gap_to_exact == pytest.approx(0.05)
    assert row.success_rate == pytest.approx(1.0)
    assert row.mean_objective == pytest.approx((0.72 + 0.5 + 0.3) / 3)
    assert row.ik_calls_per_design == pytest.approx(14.0)
    assert row.median_seconds_per_design == pytest.approx(0.2)
    assert summarize("exact", exact, exact).mean_gap_to_exact == 0.0
    assert gap_to_exact(-0.5, -0.6) == pytest.approx(0.2)  # |F_exact| in the denominator
    assert summarize("ga", other, None).mean_gap_to_exact is None
    with pytest.raises(ConfigError):
        summarize("ga", other[:2], exact)


def test_write_section_replaces_only_its_catalog(tmp_path: Path) -> None:
    path = tmp_path / "BENCHMARKS.md"
    path.write_text("# Benchmarks\n\n## Reach\n\nkeep me\n", encoding="utf-8")
    write_section(path, "### paper-mini\n\nold run\n", "paper-mini")
    write_section(path, "### hebi-x\n\nother\n", "hebi-x")
    write_section(path, "### paper-mini\n\nsecond\n", "paper-mini")
    text = path.read_text(encoding="utf-8")
    assert "keep me" in text and "other" in text and "second" in text and "old run" not in text
    assert text.count("## Designers") == 1 and text.count("### paper-mini") == 1


def test_parse_designers_names_unknown_ones() -> None:
    assert parse_designers("ga, exact,ga") == ["ga", "exact"]
    assert parse_designers("dqn-same-budget,policy-search-same-budget") == ["dqn-same-budget",
                                                                           "policy-search-same-budget"]
    with pytest.raises(ConfigError, match="unknown designer.*nope"):
        parse_designers("exact,nope")


@pytest.mark.parametrize(("argv", "message"), [
    (["--catalog", "nope"], "unknown catalog"),
    (["--goals", "0"], "--goals must be at least 1"),
    (["--budget", "-5"], "--budget must not be negative"),
    (["--designers", "exact,magic"], "unknown designer"),
    (["--stream", "training"], "--stream must be one of validation, test"),
])
def test_bad_arguments_give_one_line(argv: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "designers", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_cli_json_rows_from_one_run(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                    monkeypatch: pytest.MonkeyPatch) -> None:
    docs = tmp_path / "docs" / "BENCHMARKS.md"
    docs.parent.mkdir()
    docs.write_text("# Benchmarks\n", encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    code = main(["bench", "designers", "--catalog", "paper-mini", "--goals", "2", "--seed", "4",
                 "--budget", "25", "--designers", "exact,random,dqn", "--json"])
    assert code == 0
    out = capsys.readouterr().out.strip().splitlines()
    rows = json.loads(out[-1])
    assert out[0].startswith("| designer | success | independently verified |")
    assert docs.read_text(encoding="utf-8") == "# Benchmarks\n"  # printed, not written, without --write-docs
    assert [r["designer"] for r in rows] == ["exact", "random", "dqn"]
    assert all(set(r) >= KEYS for r in rows)
    exact, rand, dqn = rows
    assert exact["mean_gap_to_exact"] == 0.0 and exact["success_rate"] == 1.0 and exact["verified_rate"] == 1.0
    assert rand["mean_gap_to_exact"] >= -1e-9  # nothing beats the proven optimum
    assert rand["mean_objective"] <= exact["mean_objective"] + 1e-9
    # the shipped paper-mini DQN is a package file: its row has numbers
    assert dqn["available"] is True and dqn["mean_objective"] is not None
    assert dqn["verified_rate"] == dqn["success_rate"]


def test_write_docs_updates_only_its_subsection(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    argv = ["bench", "designers", "--catalog", "paper-mini", "--goals", "1", "--designers", "exact", "--write-docs"]
    assert main(argv) == 2
    assert "--write-docs: no docs/BENCHMARKS.md" in capsys.readouterr().err
    docs = tmp_path / "docs" / "BENCHMARKS.md"
    docs.parent.mkdir()
    docs.write_text("# Benchmarks\n\n## Reach check\n\nkeep me\n", encoding="utf-8")
    assert main([*argv, "--stream", "validation"]) == 0
    text = docs.read_text(encoding="utf-8")
    assert "keep me" in text and "### paper-mini" in text
    assert "--stream validation --goals 1" in text and "the first 1 goals of the validation stream" in text


def test_a_missing_policy_is_reported_unavailable(tmp_path: Path) -> None:
    missing = tmp_path / "nope.pt"
    run = run_benchmark("paper-mini", goals=1, seed=0, budget=5, designers=["exact", "dqn"],
                        policies={"dqn": missing})
    exact, dqn = run.rows
    assert exact.available and not dqn.available
    assert dqn.mean_objective is None and f"no policy file {missing.name}" in dqn.note
    assert np.array_equal(run.goals[0], TEST.goals(1)[0])  # the default stream is test


@pytest.mark.slow
def test_learned_rows_with_a_tiny_trained_dqn(tmp_path: Path) -> None:
    goal = [0.3, 0.2, 0.25]
    trained = train_dqn(catalog="paper-mini", episodes=120, seed=1, weights=Weights(), out_dir=tmp_path,
                        hyperparameters={"goal_m": goal, "random_episodes": 30, "temperature_decay": 30.0,
                                         "learning_starts": 64, "validate_every": 1000,
                                         "target_update_every": 50, "hidden": [64, 64]})
    run = run_benchmark("paper-mini", goals=2, seed=0, budget=20, designers=["exact", "dqn", "policy-search"],
                        policies={"dqn": trained.policy_path})
    rows = {r.designer: r for r in run.rows}
    assert all(r.available for r in rows.values())
    for name in ("dqn", "policy-search"):
        assert rows[name].mean_gap_to_exact is not None and rows[name].mean_gap_to_exact >= -1e-9
    # The beam contains the greedy rollout's path, verified with IK: never worse than greedy.
    for greedy, beam in zip(run.outcomes["dqn"], run.outcomes["policy-search"], strict=True):
        assert beam.objective >= greedy.objective - 1e-9


def test_the_independent_check_agrees_with_numpy_kinematics_and_can_fail() -> None:
    from armforge.arrangement import Arrangement
    from armforge.catalog import load_catalog
    from armforge.experiments.bench import BENCH_ARM
    from armforge.experiments.verify import independently_reached, tip_error_m
    from armforge.kinematics import end_effector_position
    from armforge.urdf import joint_names

    arm = Arrangement.from_names(load_catalog("hebi-x"), BENCH_ARM)
    names = joint_names(arm)
    rng = np.random.default_rng(5)
    for _ in range(5):
        q = rng.uniform(-np.pi, np.pi, len(names))
        tip = end_effector_position(arm, q)  # numpy FK from the model, not from the URDF
        angles = dict(zip(names, q.tolist(), strict=True))
        assert tip_error_m(arm, angles, tip) < 1e-6  # the URDF writes 9 significant digits
        assert independently_reached(arm, angles, tip, 0.02)
        moved = {**angles, names[0]: angles[names[0]] + np.pi}
        assert not independently_reached(arm, moved, tip, 0.02)  # the base joint swings the tool half a turn
    with pytest.raises(ConfigError, match="joint angles name"):
        tip_error_m(arm, {names[0]: 0.0}, (0.3, 0.2, 0.2))


def test_a_suite_run_reports_tasks_and_takes_gaps_over_proven_optima_only(capsys: pytest.CaptureFixture[str],
                                                                          tmp_path: Path,
                                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    docs = tmp_path / "docs" / "BENCHMARKS.md"
    docs.parent.mkdir()
    docs.write_text("# Benchmarks\n\n## Designers\n\nkeep me\n", encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    code = main(["bench", "designers", "--suite", "a", "--stream", "validation", "--goals", "1", "--budget", "10",
                 "--designers", "random,policy-search", "--json", "--write-docs"])
    assert code == 0
    out = capsys.readouterr().out.strip().splitlines()
    rows = json.loads(out[-1])
    assert "goals reached" in out[0] and [r["designer"] for r in rows] == ["random", "policy-search"]
    assert all(r["goal_rate"] is not None and r["median_cpu_seconds_per_design"] is not None for r in rows)
    text = docs.read_text(encoding="utf-8")
    assert "keep me" in text and "## Task suites" in text and "### tool-down" in text
    assert "--suite tool-down --catalog hebi-x --stream validation --goals 1" in text
    # gaps over proven optima only: an unproven exact outcome leaves the gap undefined
    exact = [dataclasses.replace(outcome("exact", 0.8, True), proven=False)]
    assert summarize("ga", [outcome("ga", 0.7, True)], exact, proven_only=True).mean_gap_to_exact is None
    assert summarize("ga", [outcome("ga", 0.7, True)], exact).mean_gap_to_exact == pytest.approx(0.125)


def test_a_bad_suite_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "designers", "--suite", "nope", "--goals", "1", "--designers", "random"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--suite must be one of tool-down, pick-place, obstacle" in err[0]


def test_policy_search_guides_as_the_default_designer_does(monkeypatch: pytest.MonkeyPatch) -> None:
    """The bench's policy-search row is the default designer: on hebi-x the hybrid guides the search for a plain
    goal, the DQN for any other task (armforge.designers.default_designer)."""
    import armforge.designers.policy_search as search
    from armforge.catalog import load_catalog
    from armforge.goal import Goal
    from armforge.reach import ReachCache
    from armforge.rl.dqn import BoundDQNPolicy
    from armforge.rl.hybrid import HybridPolicy
    from armforge.task import Task

    guides: list[type] = []
    real = search.policy_search
    monkeypatch.setattr(search, "policy_search", lambda guide, *a, **k: (guides.append(type(guide)), real(guide, *a,
                                                                                                       **k))[1])
    catalog = load_catalog("hebi-x")
    fns, missing = build_designers(catalog, Weights(), 20, ["policy-search"], default_policy_paths(catalog))
    assert not missing
    cache = ReachCache(rng=np.random.default_rng(0))
    fns["policy-search"](Goal((0.3, 0.2, 0.2)), cache, np.random.default_rng(0))
    fns["policy-search"](Task.single(Goal((0.3, 0.2, 0.2), tool_axis=(0, 0, -1))), cache, np.random.default_rng(0))
    assert guides == [HybridPolicy, BoundDQNPolicy]
