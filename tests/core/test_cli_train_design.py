"""`armforge train` and `armforge design` end to end through the CLI, including every bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from armforge.commands.cli import main

HP = '{"random_episodes": 5, "learning_starts": 16, "batch_size": 16, "hidden": [16], "validate_every": 5}'


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("cli-train")
    assert main(["train", "dqn", "--catalog", "paper-mini", "--episodes", "12", "--seed", "2", "--out",
                 str(out), "--hyperparameters", HP, "--no-progress"]) == 0
    return out


def test_train_writes_artifact_metrics_checkpoint(trained: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for name in ("policy.pt", "metrics.jsonl", "checkpoint.pt"):
        assert (trained / name).is_file()
    from armforge.rl.artifacts import load_policy

    meta = load_policy(trained / "policy.pt").metadata
    assert meta["command"].startswith("armforge train dqn --catalog paper-mini --episodes 12")
    assert meta["hyperparameters"]["random_episodes"] == 5 and meta["episodes"] == 12
    assert main(["train", "dqn", "--catalog", "paper-mini", "--episodes", "15", "--seed", "2", "--out",
                 str(trained), "--hyperparameters", HP, "--resume", "--no-progress"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["episodes"] == 15 and result["stopped"] is False


def test_train_shows_progress_bar_on_stderr(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["train", "dqn", "--catalog", "paper-mini", "--episodes", "3", "--out", str(tmp_path),
                 "--hyperparameters", HP]) == 0
    captured = capsys.readouterr()
    assert "success=" in captured.err and "reward=" in captured.err and "eps=" in captured.err
    assert json.loads(captured.out)["episodes"] == 3


def test_design_one_goal_and_goals_file(trained: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    policy = str(trained / "policy.pt")
    assert main(["design", "--goal", "0.3", "0.2", "0.25", "--policy", policy, "--w-mass", "0.2"]) == 0
    one = json.loads(capsys.readouterr().out)
    assert {"arrangement", "reached", "position_error_m", "joints", "mass_kg", "objective", "ik_solution",
            "urdf", "policy"} <= set(one)
    assert one["weights"]["mass"] == 0.2
    assert one["policy"]["mode"] == "greedy" and one["policy"]["name"] == "policy"  # a plain path: greedy
    goals = tmp_path / "goals.json"
    goals.write_text(json.dumps([[0.3, 0.2, 0.25], [0.1, -0.2, 0.3], [2.5, 2.5, 2.5]]))
    assert main(["design", "--goals", str(goals), "--policy", policy]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.strip().splitlines()]
    assert [line["goal_m"] for line in lines] == [[0.3, 0.2, 0.25], [0.1, -0.2, 0.3], [2.5, 2.5, 2.5]]
    assert lines[2]["reached"] is False


def test_policy_spellings_name_the_mode(capsys: pytest.CaptureFixture[str]) -> None:
    from armforge.commands.design import parse_policy
    from armforge.designers import PolicySpec

    assert parse_policy(None) is None
    assert parse_policy("hebi-x-dqn") == PolicySpec("hebi-x-dqn", "greedy")
    assert parse_policy("hebi-x-dqn+search") == PolicySpec("hebi-x-dqn", "search")
    assert parse_policy("runs/p.pt+search") == PolicySpec("runs/p.pt", "search")
    goal = ["--goal", "0.3", "0.2", "0.25", "--catalog", "paper-mini"]
    assert main(["design", *goal, "--policy", "paper-mini-dqn+search"]) == 0
    searched = json.loads(capsys.readouterr().out)["policy"]
    assert (searched["name"], searched["algorithm"], searched["mode"]) == ("paper-mini-dqn", "dqn", "search")
    assert main(["design", *goal]) == 0  # no --policy: the catalog's default designer
    default = json.loads(capsys.readouterr().out)["policy"]
    assert (default["name"], default["mode"]) == ("paper-mini-dqn", "search")


def test_the_default_designer_and_its_greedy_rollout_follow_the_task(tmp_path: Path,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    """On hebi-x the default designer's guide is the hybrid for a plain goal and the DQN for any other task; without
    --policy, --greedy rolls out the policy the default designer would use for each task of a file."""
    tasks = tmp_path / "tasks.json"
    tasks.write_text(json.dumps([{"goals": [{"position": [0.3, 0.2, 0.2]}]},
                                 {"goals": [{"position": [0.3, 0.2, 0.2], "tool_axis": [0, 0, -1]}]}]))
    for extra, mode in (([], "search"), (["--greedy"], "greedy")):
        assert main(["design", "--task", str(tasks), *extra]) == 0
        used = [json.loads(line)["policy"] for line in capsys.readouterr().out.strip().splitlines()]
        assert [(p["name"], p["mode"]) for p in used] == [("hebi-x-hybrid", mode), ("hebi-x-dqn", mode)]


BAD_DESIGN = [
    (["--goal", "nan", "0", "0"], "not a finite number"),
    (["--goal", "9", "0", "0"], "workspace bound"),
    (["--goal", "0.1", "0.1", "0.1", "--w-mass", "-1"], "must not be negative"),
    (["--goal", "0.1", "0.1", "0.1", "--policy", "no-such-policy"], "unknown policy"),
    (["--goal", "0.1", "0.1", "0.1", "--policy", "/missing/p.pt"], "does not exist"),
    (["--goal", "0.1", "0.1", "0.1", "--catalog", "nope"], "unknown catalog"),
    (["--goal", "0.1", "0.1", "0.1", "--policy", "paper-mini-dqn", "--catalog", "hebi-x"],
     "trained for catalog 'paper-mini'"),
    (["--goals", "/missing/goals.json"], "No such file"),
    (["--goal", "0.1", "0.1", "0.1", "--payload-kg", "-0.5"], "--payload-kg must not be negative"),
    (["--goal", "0.1", "0.1", "0.1", "--payload-kg", "50"], "--payload-kg = 50.0 kg is absurd"),
    (["--goal", "0.1", "0.1", "0.1", "--payload-kg", "nan"], "argument --payload-kg: 'nan' is not a finite"),
    (["--goal", "0.1", "0.1", "0.1", "--safety-factor", "0.5"], "--safety-factor must lie in [1, 10]"),
    (["--goal", "0.1", "0.1", "0.1", "--safety-factor", "inf"], "argument --safety-factor: 'inf' is not a finite"),
]


@pytest.mark.parametrize(("argv", "message"), BAD_DESIGN)
def test_bad_design_input_one_line(argv: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    code = _exit_code(["design", *argv])
    err = capsys.readouterr().err
    assert code != 0 and message in err and "Traceback" not in err
    assert message in err.strip().splitlines()[-1]  # argparse prints usage first; the last line names it


@pytest.mark.parametrize(("content", "message"), [
    ("{not json", "malformed JSON"),
    ('{"x": 1}', "non-empty JSON list"),
    ("[]", "non-empty JSON list"),
    ('[[0.1, 0.1]]', "goal 1"),
    ('[[0.1, 0.1, 0.1], ["a", 0, 0]]', "goal 2"),
    ('[[0.1, 0.1, 0.1], [0, 0, 1e9]]', "goal 2"),
])
def test_bad_goals_file(content: str, message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "goals.json"
    path.write_text(content)
    code = _exit_code(["design", "--goals", str(path)])
    err = capsys.readouterr().err
    assert code == 2 and message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_design_with_a_payload_reports_feasibility(trained: Path, capsys: pytest.CaptureFixture[str]) -> None:
    policy = str(trained / "policy.pt")
    assert main(["design", "--goal", "0.3", "0.2", "0.25", "--policy", policy, "--payload-kg", "0.25",
                 "--safety-factor", "1.5"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["task"]["payload_kg"] == 0.25 and data["task"]["safety_factor"] == 1.5
    assert data["reached"] == (data["position_reached"] and data["feasible"] is True)
    if data["position_reached"]:
        assert set(data["torque_ratio"]) == set(data["ik_solution"]) and data["clearance_m"] is not None


@pytest.mark.slow
def test_console_script_design_writes_only_json_lines_to_a_pipe(trained: Path, tmp_path: Path) -> None:
    # With stdout a pipe and Python buffered, PyBullet's C-level banner used to land after the JSON.
    script = Path(sys.executable).with_name("armforge")
    goals = tmp_path / "goals.json"
    goals.write_text(json.dumps([[0.3, 0.2, 0.25], [0.1, -0.2, 0.3]]))
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    proc = subprocess.run([str(script), "design", "--goals", str(goals), "--policy", str(trained / "policy.pt")],
                          capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert len(lines) == 2 and all(json.loads(line)["goal_m"] for line in lines)


def test_tampered_policy_refused_on_cli(trained: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.pt"
    data = bytearray((trained / "policy.pt").read_bytes())
    bad.write_bytes(bytes(data[: len(data) // 2]))
    assert _exit_code(["design", "--goal", "0.1", "0.1", "0.1", "--policy", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "not a readable policy artifact" in err and len(err.strip().splitlines()) == 1


BAD_TRAIN = [
    (["ppo", "--episodes", "1", "--out", "{tmp}"], "invalid choice"),
    (["dqn", "--episodes", "0", "--out", "{tmp}"], "must be at least 1"),
    (["dqn", "--episodes", "1", "--seed", "-3", "--out", "{tmp}"], "must not be negative"),
    (["dqn", "--episodes", "1", "--out", "{tmp}", "--hyperparameters", "{{bad"], "not valid JSON"),
    (["dqn", "--episodes", "1", "--out", "{tmp}", "--hyperparameters", "[1]"], "JSON object"),
    (["dqn", "--episodes", "1", "--out", "{tmp}", "--hyperparameters", '{{"lr": 1}}'], "unknown hyperparameter"),
    (["dqn", "--episodes", "1", "--out", "{tmp}", "--hyperparameters", '{{"gamma": 2}}'], "gamma"),
    (["dqn", "--episodes", "1", "--out", "{tmp}", "--catalog", "nope"], "unknown catalog"),
    (["dqn", "--episodes", "1", "--out", "{tmp}", "--w-joints", "inf"], "not a finite number"),
    (["dqn", "--episodes", "1", "--out", "{tmp}/fresh", "--resume"], "no checkpoint"),
    (["dqn", "--episodes", "1"], "required"),
]


@pytest.mark.parametrize(("argv", "message"), BAD_TRAIN)
def test_bad_train_input_one_line(argv: list[str], message: str, tmp_path: Path,
                                  capsys: pytest.CaptureFixture[str]) -> None:
    code = _exit_code(["train", *[a.format(tmp=tmp_path) for a in argv], "--no-progress"])
    err = capsys.readouterr().err
    assert code != 0 and message in err and "Traceback" not in err


def test_out_that_is_a_file_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "file"
    out.write_text("x")
    assert _exit_code(["train", "dqn", "--episodes", "1", "--out", str(out), "--no-progress"]) == 2
    assert "not a folder" in capsys.readouterr().err


def _exit_code(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exc:  # argparse errors
        return int(exc.code or 0)
