"""A training run's reach checks in child processes (armforge.rl.reach_process): the same results as in
the training process, and children that never outlive their run."""

from __future__ import annotations

import multiprocessing
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from armforge.arrangement import Arrangement
from armforge.catalog import load_catalog
from armforge.goal import Goal
from armforge.objective import Weights
from armforge.reach import IKSettings
from armforge.rl import reach_process
from armforge.rl.artifacts import load_policy
from armforge.rl.dqn import train_dqn
from armforge.rl.reach_process import ReachPool, ReachProcessError, local_source
from armforge.rl.training import Progress
from armforge.task import Task

FAST = {"random_episodes": 10, "temperature_decay": 20.0, "learning_starts": 32, "batch_size": 32,
        "hidden": [32, 32], "validate_every": 20, "checkpoint_every": 1000, "target_update_every": 20}
SETTINGS: dict[str, Any] = {"settings": IKSettings(rounds=6, restarts=6), "tolerance_m": 0.01}


def _train(out: Path, episodes: int, **kwargs: Any) -> Any:
    return train_dqn(catalog="paper-mini", episodes=episodes, seed=3, weights=Weights(), hyperparameters=FAST,
                     out_dir=out, **kwargs)


class _Spy:
    """Every ReachPool a run makes, and how many arms were prefetched."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.made: list[ReachPool] = []
        self.prefetched = 0
        original_init, original_prefetch = ReachPool.__init__, ReachPool.prefetch

        def init(pool: ReachPool, *args: Any, **kwargs: Any) -> None:
            original_init(pool, *args, **kwargs)
            self.made.append(pool)

        def prefetch(pool: ReachPool, *args: Any) -> None:
            self.prefetched += 1
            original_prefetch(pool, *args)

        monkeypatch.setattr(ReachPool, "__init__", init)
        monkeypatch.setattr(ReachPool, "prefetch", prefetch)


def _closed(pool: ReachPool) -> bool:
    """Every child of the pool has exited and been reaped."""
    for child, pid in zip(pool.children, pool.pids, strict=True):
        if child.process is not None:
            return False
        try:
            os.waitpid(pid, os.WNOHANG)
        except ChildProcessError:  # reaped: it is gone
            continue
        return False
    return True


@pytest.mark.parametrize("children", [1, 2])
def test_a_run_checks_in_child_processes_with_the_same_results(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                               children: int) -> None:
    monkeypatch.setenv(reach_process.ENV_SWITCH, "0")
    here = _train(tmp_path / "here", 40)
    monkeypatch.setenv(reach_process.ENV_SWITCH, "1")
    monkeypatch.setattr(reach_process, "CHILDREN", children)
    spy = _Spy(monkeypatch)
    there = _train(tmp_path / "there", 40)
    assert len(spy.made) == 1 and len(spy.made[0].children) == children and spy.prefetched > 0
    a, b = load_policy(here.policy_path), load_policy(there.policy_path)
    assert all(torch.equal(a.state_dicts["q_net"][k], b.state_dicts["q_net"][k]) for k in a.state_dicts["q_net"])
    assert a.metadata["tensor_sha256"] == b.metadata["tensor_sha256"]
    assert here.metrics_path.read_text() == there.metrics_path.read_text()  # episodes, validations
    del here.summary["episodes_per_s"], there.summary["episodes_per_s"]
    assert here.summary == there.summary and there.summary["reach_checks"] > 0  # the same cache counters
    assert spy.made[0].child_cpu_s is not None and spy.made[0].child_cpu_s > 0
    assert _closed(spy.made[0])


def test_the_child_ends_with_its_run_on_a_stop_and_on_an_error(tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(reach_process.ENV_SWITCH, "1")
    spy = _Spy(monkeypatch)
    stopped = _train(tmp_path / "stop", 100, callback=lambda p: p.episode < 5)
    assert stopped.stopped and len(spy.made) == 1

    def fail(progress: Progress) -> bool:
        if progress.episode == 3:
            raise RuntimeError("the callback failed")
        return True

    with pytest.raises(RuntimeError, match="the callback failed"):
        _train(tmp_path / "error", 100, callback=fail)
    assert len(spy.made) == 2
    assert all(_closed(pool) for pool in spy.made)


def test_the_pool_answers_as_the_checker_here_does() -> None:
    """Bit-identical results and counters for position goals, one far beyond reach, a tool axis (the
    orientation stage and the hindsight feasibility of a missed pose) and a two-goal task, prefetched or
    asked as they come, the same arm twice in one step (one check, then a cache hit)."""
    catalog = load_catalog("hebi-x")
    arm = Arrangement.from_names(catalog, ["X8-9", "X5-heavy-right-inside", "X8-9", "X5-link-0.25", "X5-4",
                                           "X5-link-0.25", "X5-1", "gripper"])
    tasks = [Task.single(Goal.parse([0.3, 0.1, 0.2])), Task.single(Goal.parse([2.5, 2.5, 2.5])),
             Task.parse({"goals": [{"position": [0.25, 0.0, 0.15], "tool_axis": [0.0, 0.0, -1.0]}]}),
             Task.parse({"goals": [{"position": [0.3, 0.1, 0.2]}, {"position": [0.1, 0.3, 0.2]}]}),
             Task.single(Goal.parse([0.1, 0.35, 0.3]))]
    here = local_source(**SETTINGS)
    with ReachPool(catalog, children=2, **SETTINGS) as there:
        for k, task in enumerate(tasks):
            if k % 2 == 0:
                there.prefetch(arm, task)
            if k == 4:
                there.prefetch(arm, task)  # a second environment finishing the same arm for the same task
            (a, poses_a), (b, poses_b) = here.outcome(arm, task), there.outcome(arm, task)
            assert a == b and np.array_equal(poses_a, poses_b)
        (a, poses_a), (b, poses_b) = here.outcome(arm, tasks[4]), there.outcome(arm, tasks[4])
        assert a == b and np.array_equal(poses_a, poses_b)
        assert here.reached(arm, Goal((0.3, 0.1, 0.2))) == there.reached(arm, Goal((0.3, 0.1, 0.2)))
        assert here.counters() == there.counters()
        assert here.counters()["reach_checks"] > 0 and here.counters()["reach_cache_hits"] > 0
        assert not there._checker.checks and not there._checker.verdicts  # every answer was read
    here.close()


def test_a_failure_in_a_child_is_raised_here_and_a_dead_child_is_reported() -> None:
    catalog = load_catalog("paper-mini")
    arm = Arrangement.from_names(catalog, ["X8-9", "X5-link-0.325", "gripper"])
    pool = ReachPool(catalog, **SETTINGS)
    child = pool.children[0]
    with pytest.raises(ReachProcessError, match="failed during 'check'"):
        child.wait(child.submit("check", "not slots", None, True))
    assert child.process is None  # closed after a failure
    pool.close()
    pool = ReachPool(catalog, **SETTINGS)
    process = pool.children[0].process
    assert process is not None
    process.kill()
    process.wait()
    with pytest.raises(ReachProcessError, match="exited"):
        pool.outcome(arm, Task.single(Goal.parse([0.3, 0.1, 0.2])))
    pool.close()


def test_a_child_exits_when_its_parent_closes_the_pipe() -> None:
    pool = ReachPool(load_catalog("paper-mini"), **SETTINGS)
    child = pool.children[0]
    process = child.process
    assert process is not None
    child.requests.close()  # what the kernel does when the training process dies
    assert process.wait(timeout=30) == 0
    child.process = None


def _train_in_daemon(out: str, answers: Any) -> None:
    os.environ[reach_process.ENV_SWITCH] = "1"
    result = train_dqn(catalog="paper-mini", episodes=15, seed=3, weights=Weights(), hyperparameters=FAST,
                       out_dir=Path(out))
    answers.put(load_policy(result.policy_path).metadata["tensor_sha256"])


def test_a_daemonic_process_such_as_a_celery_child_can_start_the_child(tmp_path: Path,
                                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    """Celery's prefork children are daemonic and may not start multiprocessing children; Popen works."""
    context = multiprocessing.get_context("spawn")
    answers = context.Queue()
    worker = context.Process(target=_train_in_daemon, args=(str(tmp_path / "daemon"), answers), daemon=True)
    worker.start()
    sha = answers.get(timeout=240)
    worker.join(timeout=60)
    assert worker.exitcode == 0
    monkeypatch.setenv(reach_process.ENV_SWITCH, "0")
    here = train_dqn(catalog="paper-mini", episodes=15, seed=3, weights=Weights(), hyperparameters=FAST,
                     out_dir=tmp_path / "here")
    assert load_policy(here.policy_path).metadata["tensor_sha256"] == sha


def test_the_children_spend_the_runs_restarts_on_a_goal_with_a_tool_axis() -> None:
    """The settings' `pose_restarts` (DQNConfig's `ik_pose_restarts`) reach the child: a tool-axis goal this arm
    misses uses exactly that many restarts, there as here."""
    catalog = load_catalog("hebi-x")
    arm = Arrangement.from_names(catalog, ["X8-9", "X5-heavy-right-inside", "X8-9", "X5-link-0.25", "X5-4",
                                           "X5-link-0.25", "X5-1", "gripper"])
    task = Task.parse({"goals": [{"position": [0.05, 0.0, 0.1], "tool_axis": [0.0, 0.0, 1.0]}]})
    for restarts in (1, 3):
        settings = IKSettings(rounds=6, restarts=6, pose_restarts=restarts)
        here = local_source(settings=settings, tolerance_m=0.01)
        with ReachPool(catalog, settings=settings, tolerance_m=0.01) as there:
            (a, _), (b, _) = here.outcome(arm, task), there.outcome(arm, task)
        here.close()
        assert a == b and not a.reached
        assert [r.restarts for r in a.results] == [restarts]
