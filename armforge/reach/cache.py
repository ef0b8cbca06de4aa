"""One reach cache: reach(A, T) per (full arrangement, one-goal task), checked once with a shared ReachChecker.

The key is every slot's module index AND design-variable values, plus the task (its goal with its
orientation requirement, tolerance, payload, safety factor, floor and obstacles), so two arms that
differ only in a link's extension or twist, or one arm under two payloads, are never confused. A task
with several goals is checked goal by goal (`check_task`), each goal as the one-goal task with the
same requirements, so an arm met again for another task with a goal in common pays for that goal once.
The environments (training), the designers and the benchmarks all use this cache; its counters are
what they report.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from armforge.arrangement import Arrangement
from armforge.goal import Goal
from armforge.reach.bounds import beyond_reach
from armforge.reach.checker import DEFAULT_TOLERANCE_M, ReachChecker, ReachResult, default_checker
from armforge.reach.task_result import TaskReach
from armforge.task import Task, TaskKey

CacheKey = tuple[tuple[tuple[int, tuple[float, ...]], ...], TaskKey]
"""((module index, rounded design variables) per slot, the task's key)."""


class ReachCache:
    """Reach results per (arrangement, one-goal task); only uncached checks spend IK.

    rng: one Generator shared by the checks in the order they happen (a designer's run, seeded by its
    caller); None: every check starts from seed 0, so a result depends on its key alone (what an
    environment needs). tolerance_m: the tolerance of the one-goal task a bare `Goal` stands for (a
    `Task` brings its own). skip_beyond_reach: answer goals provably beyond the arm's length without IK
    (`bounds.beyond_reach`: the zero pose and its distance); designers leave it off and report the
    IK's closest approach instead. Counters: `checks` (real checks, one per goal), `hits`,
    `skipped_far`, `ik_calls` (of the real checks).
    """

    def __init__(self, checker: ReachChecker | None = None, *, rng: np.random.Generator | None = None,
                 tolerance_m: float = DEFAULT_TOLERANCE_M, skip_beyond_reach: bool = False,
                 max_entries: int = 200_000) -> None:
        self.checker = checker if checker is not None else default_checker()
        self.rng = rng
        self.tolerance_m = tolerance_m
        self.skip_beyond_reach = skip_beyond_reach
        self.max_entries = max_entries
        self._results: dict[CacheKey, ReachResult] = {}
        self._subtasks: dict[TaskKey, tuple[Task, ...]] = {}
        self.checks = 0
        self.hits = 0
        self.skipped_far = 0
        self.ik_calls = 0

    def task(self, task: Task | Goal) -> Task:
        """`task` as a Task: a bare Goal becomes the one-goal task with this cache's tolerance."""
        return Task.single(task, tolerance_m=self.tolerance_m) if isinstance(task, Goal) else task

    @staticmethod
    def key(arrangement: Arrangement, task: Task | Goal) -> CacheKey:
        slots = tuple((s.index, tuple(round(v, 12) for v in s.values)) for s in arrangement.slots)
        return slots, (Task.single(task) if isinstance(task, Goal) else task).key()

    def check(self, arrangement: Arrangement, task: Task | Goal, *, seeds: Sequence[np.ndarray] = ()) -> ReachResult:
        """The (possibly cached) reach result of `arrangement` for a one-goal `task`; an uncached check starts
        from `seeds` (joint angles, `ReachChecker.check`) first."""
        task = self.task(task)
        key = self.key(arrangement, task)
        cached = self._results.get(key)
        if cached is not None:
            self.hits += 1
            return cached
        far = beyond_reach(arrangement, task.goal.array, task.tolerance_m) if self.skip_beyond_reach else None
        if far is not None:
            self.skipped_far += 1
            result = far
        else:
            result = self.checker.check(arrangement, task, rng=self.rng, seeds=seeds)
            self.checks += 1
            self.ik_calls += result.ik_calls
        if len(self._results) >= self.max_entries:
            self._results.clear()
        self._results[key] = result
        return result

    def subtasks(self, task: Task) -> tuple[Task, ...]:
        """The one-goal tasks of `task` (each goal with the task's requirements), in task order."""
        if len(task.goals) == 1:
            return (task,)
        key = task.key()
        found = self._subtasks.get(key)
        if found is None:
            found = tuple(task.with_goal(g) for g in task.goals)
            self._subtasks[key] = found
        return found

    def check_task(self, arrangement: Arrangement, task: Task | Goal, *, until_miss: bool = False,
                   seeds: Sequence[np.ndarray] = ()) -> TaskReach:
        """Every goal of `task` checked for `arrangement` (each cached as its one-goal task), in task order.

        until_miss: stop at the first goal not reached (a search that only asks "does it reach them
        all?"); the result is then incomplete and not reached. seeds: per goal, joint angles its check
        starts from first (a fit's poses, `link_fit.FitResult.joint_angles`); empty: none.
        """
        task = self.task(task)
        results = []
        for k, sub in enumerate(self.subtasks(task)):
            result = self.check(arrangement, sub, seeds=seeds[k:k + 1])
            results.append(result)
            if until_miss and not result.reached:
                break
        return TaskReach(tuple(results), len(task.goals))
