"""`armforge reproduce`: the curve statistics, the strips' labels, and a tiny end-to-end run."""

from __future__ import annotations

import gzip
import json
import shlex
from pathlib import Path

import numpy as np
import pytest

from armforge.commands.cli import build_parser, main
from armforge.errors import ConfigError
from armforge.experiments.reproduce import (
    HYBRID_VALIDATION,
    Run,
    Settings,
    command,
    first_positive_episode,
    moving_average,
    read_run,
    reproduce,
    settings_from_args,
    short_name,
)


def _run(returns: list[float]) -> Run:
    return Run("dqn", 0, 0, np.asarray(returns), [], 1.0)


def test_moving_average_is_trailing() -> None:
    np.testing.assert_allclose(moving_average(np.array([1.0, 3.0, 5.0, 7.0]), 2), [1.0, 2.0, 4.0, 6.0])


def test_first_positive_episode_needs_the_mean_to_stay_positive() -> None:
    dip = [-1.0] * 100 + [1.0] * 5 + [-1.0] * 50 + [1.0] * 200
    runs = [_run(dip), _run(dip)]
    episode = first_positive_episode(runs, window=10)
    assert episode is not None and episode > 155  # the short early bump does not count
    assert first_positive_episode([_run([-1.0] * 50)], window=10) is None


def test_short_names_fit_a_block() -> None:
    assert short_name("X5-heavy-right-inside") == "HRin"
    assert short_name("X5-light-left") == "LL"
    assert short_name("X5-link-0.25-twist") == "0.25 m\ntwist"
    assert short_name("X5-link-0.5") == "0.5 m"
    assert short_name("gripper") == "grip"
    assert short_name("X8-16") == "X8-16"


@pytest.mark.slow
def test_reproduce_writes_every_figure_and_a_report_with_measured_numbers(tmp_path: Path) -> None:
    settings = Settings(trials=2, dqn_episodes=30, sac_episodes=30, out_dir=tmp_path / "results",
                        runs_dir=tmp_path / "runs", results_md=tmp_path / "RESULTS.md",
                        dqn_hyperparameters={"random_episodes": 5, "validate_every": 10, "learning_starts": 32},
                        sac_hyperparameters={"random_steps": 20, "validate_every": 10, "batch_size": 32})
    summary = reproduce(settings, log=lambda _line: None)
    names = ["fig2_dqn_rewards.png", "fig3_sac_relaxed_rewards.png"] + [
        f"fig{f}_validation_goal{i + 1}.png" for i, f in enumerate(range(4, 9))]
    for name in names:
        data = (tmp_path / "results" / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000, name
    text = (tmp_path / "RESULTS.md").read_text()
    assert all(f"results/{name}" in text for name in names)
    assert "What differs from the paper" in text
    for value in summary["sac-relaxed"]["wall_s"]:
        assert f"{value:.0f} s" in text
    # each strip shows the first and the last validation of trial 1 (every 10 episodes up to 30)
    assert [row["episode"] for row in summary["strips"][4]] == [10, 20, 30]
    assert summary["dqn"]["final_validation_success"] == pytest.approx(
        [np.mean([r["reached"] for r in json.loads(line)["validation"]])
         for seed in (0, 1)
         for line in (tmp_path / "runs" / f"dqn-seed{seed}" / "metrics.jsonl").read_text().splitlines()
         if '"validation"' in line and json.loads(line)["episode"] == 30])


    # --plot-only redraws from the recorded runs, with their settings, without training again
    (tmp_path / "RESULTS.md").unlink()
    again = reproduce(Settings(trials=7, out_dir=tmp_path / "results", runs_dir=tmp_path / "runs",
                               results_md=tmp_path / "RESULTS.md"), log=lambda _line: None, plot_only=True)
    assert again["dqn"]["final_validation_success"] == summary["dqn"]["final_validation_success"]
    assert again["settings"]["trials"] == 2 and (tmp_path / "RESULTS.md").exists()


@pytest.mark.slow
def test_hybrid_strips_are_drawn_from_a_finished_run(tmp_path: Path) -> None:
    from armforge.rl.training import train

    run = train("hybrid", catalog="hebi-x", episodes=6, seed=0, out_dir=tmp_path / "hybrid",
                hyperparameters={"validate_every": 3, "learning_starts": 16, "batch_size": 16})
    # the committed Figure 9 input is made this way: the validation lines of metrics.jsonl, gzipped
    lines = [line for line in run.metrics_path.read_text().splitlines(keepends=True) if '"validation"' in line]
    kept = tmp_path / "hybrid-validation.jsonl.gz"
    kept.write_bytes(gzip.compress("".join(lines).encode(), mtime=0))
    assert read_run("hybrid", 0, 0, kept, 0.0, {}).validation == read_run("hybrid", 0, 0, run.metrics_path, 0.0,
                                                                           {}).validation
    settings = Settings(trials=1, dqn_episodes=4, sac_episodes=4, out_dir=tmp_path / "results",
                        runs_dir=tmp_path / "runs", results_md=tmp_path / "RESULTS.md", hybrid_metrics=kept)
    reproduce(settings, log=lambda _line: None)
    for i in range(1, 6):
        assert (tmp_path / "results" / f"fig9_hybrid_goal{i}.png").read_bytes()[:4] == b"\x89PNG"
    text = (tmp_path / "RESULTS.md").read_text()
    assert "Figure 9 (ours" in text and f"--hybrid-metrics {kept}" in text  # the quoted command redraws it


def test_the_quoted_command_parses_back_to_the_same_settings(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "docs").mkdir()
    monkeypatch.chdir(tmp_path)
    for argv in (["reproduce", "--trials", "2", "--episodes", "300", "--sac-episodes", "200", "--write-docs"],
                 ["reproduce", "--dqn-hyperparameters", '{"hidden": [64, 64]}', "--out", "x/figs",
                  "--hybrid-metrics", "m.jsonl"]):
        args = build_parser().parse_args(argv)
        settings = settings_from_args(args, dqn_hyperparameters=json.loads(args.dqn_hyperparameters or "{}"),
                                      sac_hyperparameters={})
        again = build_parser().parse_args(shlex.split(command(settings))[1:])
        assert settings_from_args(again, dqn_hyperparameters=json.loads(again.dqn_hyperparameters or "{}"),
                                  sac_hyperparameters={}) == settings
    docs = settings_from_args(build_parser().parse_args(["reproduce", "--write-docs"]), dqn_hyperparameters={},
                              sac_hyperparameters={})
    assert docs.out_dir == Path("docs/results") and docs.results_md == Path("docs/RESULTS.md")
    assert docs.hybrid_metrics == HYBRID_VALIDATION
    plain = settings_from_args(build_parser().parse_args(["reproduce"]), dqn_hyperparameters={},
                               sac_hyperparameters={})
    assert "docs" not in str(plain.out_dir) and "docs" not in str(plain.results_md)  # docs/ only when asked


def test_plot_only_without_runs_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no earlier runs"):
        reproduce(Settings(runs_dir=tmp_path), plot_only=True)


def test_bad_options_give_one_line_errors(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reproduce", "--episodes", "10", "--dqn-hyperparameters", "{nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not valid JSON" in err[0]
    assert main(["reproduce", "--write-docs", "--out", "elsewhere"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--write-docs writes docs/results" in err[0]
    with pytest.raises(SystemExit):
        main(["reproduce", "--trials", "0"])


def test_the_committed_figure9_records_are_those_of_the_shipped_hybrid_run() -> None:
    """The committed records are the shipped hybrid's run: a validation every validate_every episodes to the
    run's end, and the shipped networks' own record in them (the greedy score they were selected by, for a
    best-greedy file; the final validation for a run's policy.pt)."""
    import gzip

    import torch

    root = Path(__file__).resolve().parents[2]
    run = read_run("hybrid", 0, 0, root / HYBRID_VALIDATION, 0.0, {})
    artifact = torch.load(root / "armforge" / "policies" / "hebi-x-hybrid.pt", weights_only=True, map_location="cpu")
    meta = json.loads(artifact["metadata"])
    every = meta["hyperparameters"]["validate_every"]
    episodes = [episode for episode, _ in run.validation]
    assert episodes == list(range(every, episodes[-1] + 1, every))
    chosen = meta["metrics"].get("greedy_selection")
    if chosen is None:
        assert episodes[-1] == meta["episodes"]
        assert run.validation[-1][1] == meta["metrics"]["validation"]  # the policy's own final validation
    else:
        lines = gzip.decompress((root / HYBRID_VALIDATION).read_bytes()).decode().splitlines()
        scores = {r["episode"]: r["greedy_selection"] for r in map(json.loads, lines) if "greedy_selection" in r}
        assert meta["episodes"] == chosen["episode"] < episodes[-1]
        assert scores[chosen["episode"]] == {k: chosen[k] for k in ("success", "objective")}
        assert f"{episodes[-1]} episodes of the run" in meta["selected_from"]
