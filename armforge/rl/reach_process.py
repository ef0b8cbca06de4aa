"""A training run's PyBullet checks in child processes, so that its two cores both work.

The gradient steps of a DQN run (a thread of the training process, `armforge.rl.dqn.Updates`) and the
PyBullet checks of the arms its environments finish contend for one GIL: in one process they use one
core. `ReachPool` keeps the run's `ScreenedReach` (the sound bound, the reach cache and its counters) in
the training process and hands its checker's work, each real check of an (arm, one-goal task) and each
feasibility judgement of a missed pose for hindsight, to a child Python process (or several) fed over
pipes. Waiting on a pipe releases the GIL, so the gradient steps go on meanwhile; `prefetch` sends the
checks of every arm a vector step will finish before the environments step (with several children,
they check several arms at once).
The children are started with `subprocess.Popen` (a Celery prefork child is daemonic and may not start
`multiprocessing` children) and run `python -m armforge.rl.reach_process`.

Same results wherever the checks run: a check's restarts are seeded per check (`ReachCache(rng=None)`:
every check starts from seed 0), and a checker's answer does not depend on what it checked before
(bodies reused or reloaded, worlds reset: the same tensors with a world reset at every second body);
arrangements and tasks travel pickled (floats bit for bit) and are not re-validated; a message is read
by `_MessageUnpickler`, which builds only the value classes of `MESSAGE_CLASSES` (the catalog, slots,
tasks and goals, reach results and numpy scalars and arrays) and refuses any other global. The cache, its
counters and the order in which the environments read results are the training process's, so a run's
tensors, metrics and summary are those of the in-process run. `reach_source` picks the pool when this
process may use two or more CPUs, unless ARMFORGE_REACH_PROCESS=0 (in-process; =1 forces the pool).
The children are closed at the end of the run, on a stop and on errors (`close`), and each exits by
itself when its parent's pipe closes.
"""

from __future__ import annotations

import contextlib
import io
import os
import pickle
import struct
import subprocess
import sys
import traceback
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

import armforge
from armforge.arrangement import Arrangement
from armforge.catalog import Catalog
from armforge.errors import ArmforgeError
from armforge.goal import Goal, in_goal_box
from armforge.reach import IKSettings, ReachCache, ReachResult, reach_excluded
from armforge.reach.bounds import beyond_reach
from armforge.reach.cache import CacheKey
from armforge.reach.feasibility import Feasibility
from armforge.reach.task_result import TaskReach
from armforge.rl.envs.conditioning import ScreenedReach, zero_pose_miss
from armforge.rl.training import LOADED_ARMS
from armforge.task import Task, as_task

ENV_SWITCH = "ARMFORGE_REACH_PROCESS"
"""Environment variable: "0" checks in the training process, "1" always in children, unset: children
when two or more CPUs are available."""

CHILDREN = 1
"""Child processes of a run's pool. One: on two cores the gradient steps are the longer half of a vector
step (CPU per vector step over 1,500 hebi-x episodes, in-process: gradient steps 30.2 s, checks 24.3 s,
the rest 6.2 s), so a second child would shorten the longest step by ~7 % at best (a model of those
figures: sum over steps of max(updates + rest, checks) 44.0 s with one child, 41.1 s with two) while its
start and the bodies both children load cost ~14 % more CPU (measured, 1,000 episodes)."""

_HEADER = struct.Struct("!Q")

MESSAGE_CLASSES = frozenset({
    ("armforge.arrangement", "Slot"), ("armforge.catalog", "Catalog"), ("armforge.catalog", "Module"),
    ("armforge.goal", "Goal"), ("armforge.task", "Task"), ("armforge.task", "Box"), ("armforge.task", "Sphere"),
    ("armforge.reach.checker", "ReachResult"), ("armforge.reach.checker", "IKSettings"),
    ("armforge.reach.feasibility", "Feasibility"),
    ("armforge.reach.task_result", "TaskReach"), ("numpy", "dtype"), ("numpy", "ndarray"),
    *((core, name) for core in ("numpy.core.multiarray", "numpy._core.multiarray")
      for name in ("scalar", "_reconstruct")),
    *((core, "_frombuffer") for core in ("numpy.core.numeric", "numpy._core.numeric"))})
"""The only globals a message may name: plain value classes (and numpy's array builders)."""


class _MessageUnpickler(pickle.Unpickler):
    """Reads one message of this module's protocol (between a run and its own child, never data from
    elsewhere), refusing every global outside MESSAGE_CLASSES, so a message cannot run code of its choosing."""

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) not in MESSAGE_CLASSES:
            raise pickle.UnpicklingError(f"a reach-process message may not name {module}.{name}")
        return super().find_class(module, name)


class ReachProcessError(ArmforgeError):
    """A reach process failed or exited (its traceback, or why it could not be reached)."""


def _send(stream: IO[bytes], message: Any) -> None:
    data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(_HEADER.pack(len(data)) + data)
    stream.flush()


def _receive(stream: IO[bytes]) -> Any:
    """The next message, or EOFError when the other end closed its pipe."""
    header = stream.read(_HEADER.size)
    if len(header) < _HEADER.size:
        raise EOFError
    (size,) = _HEADER.unpack(header)
    data = stream.read(size)
    if len(data) < size:
        raise EOFError
    return _MessageUnpickler(io.BytesIO(data)).load()


def _available_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def use_process() -> bool:
    """Whether a run's reach checks go to child processes (ARMFORGE_REACH_PROCESS, else CPUs >= 2)."""
    value = os.environ.get(ENV_SWITCH, "").strip()
    if value in ("0", "1"):
        return value == "1"
    return _available_cpus() >= 2


def needs_judging(result: ReachResult) -> bool:
    """Whether hindsight judges the feasibility of a result's pose (`conditioning.pose_feasible` asks the
    checker exactly then: a measured pose, no verdict yet, inside the goal box)."""
    return result.orientation is not None and result.feasibility is None and in_goal_box(result.end_effector_m)


def _angles_key(joint_angles: dict[str, float] | None) -> tuple[tuple[str, float], ...]:
    return tuple((joint_angles or {}).items())


class _Child:
    """One child process and its two pipes; answers come back in the order of the requests."""

    def __init__(self, catalog: Catalog, settings: IKSettings) -> None:
        to_child_r, to_child_w = os.pipe()
        from_child_r, from_child_w = os.pipe()
        env = dict(os.environ)
        # the child imports the armforge this process runs, wherever it was imported from
        root = str(Path(armforge.__file__).resolve().parent.parent)
        env["PYTHONPATH"] = os.pathsep.join([root, *filter(None, [env.get("PYTHONPATH")])])
        try:
            self.process: subprocess.Popen[bytes] | None = subprocess.Popen(
                [sys.executable, "-m", "armforge.rl.reach_process", str(to_child_r), str(from_child_w)],
                pass_fds=(to_child_r, from_child_w), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                env=env)
        finally:
            os.close(to_child_r)
            os.close(from_child_w)
        self.pid = self.process.pid
        self.requests: IO[bytes] = os.fdopen(to_child_w, "wb")
        self.answers: IO[bytes] = os.fdopen(from_child_r, "rb")
        self.sent = 0
        self.received = 0
        self.ready: dict[int, Any] = {}
        self.cpu_s: float | None = None
        self.submit("init", catalog, settings)

    @property
    def outstanding(self) -> int:
        return self.sent - self.received

    def submit(self, *message: Any) -> int:
        """Send a request; its ticket (for `wait`)."""
        if self.process is None:
            raise ReachProcessError("the reach process is closed")
        try:
            _send(self.requests, message)
        except (BrokenPipeError, OSError):
            raise self._failure(message[0]) from None
        self.sent += 1
        return self.sent - 1

    def wait(self, ticket: int) -> Any:
        """The answer to request `ticket` (earlier answers are kept for their own waits)."""
        while ticket not in self.ready:
            if self.process is None:
                raise ReachProcessError("the reach process is closed")
            try:
                kind, what, value = _receive(self.answers)
            except (EOFError, OSError):
                raise self._failure("a request") from None
            if kind == "error":
                self.shutdown()
                raise ReachProcessError(f"a reach process failed during {what!r}:\n{value}")
            self.ready[self.received] = value
            self.received += 1
        return self.ready.pop(ticket)

    def _failure(self, what: str) -> ReachProcessError:
        code = None if self.process is None else self.process.poll()
        self.shutdown()
        return ReachProcessError(f"a reach process exited (code {code}) during {what!r}")

    def close(self) -> None:
        """Ask the child to stop (keeping its CPU seconds), then reap it; safe to call twice."""
        if self.process is None:
            return
        with contextlib.suppress(ReachProcessError):
            self.cpu_s = self.wait(self.submit("close"))
        self.shutdown()

    def shutdown(self) -> None:
        process, self.process = self.process, None
        for stream in (self.requests, self.answers):
            with contextlib.suppress(OSError):
                stream.close()
        if process is None:
            return
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


class _PeekCache(ReachCache):
    def holds(self, key: CacheKey) -> ReachResult | None:
        """The cached result of a key, without counting a hit."""
        return self._results.get(key)


class _Job:
    """A request in flight (its child and ticket), or an answer already read (`child` None)."""

    def __init__(self, child: _Child | None, ticket: int = -1, value: Any = None) -> None:
        self.child = child
        self.ticket = ticket
        self.value = value

    def result(self) -> Any:
        if self.child is not None:
            self.value, self.child = self.child.wait(self.ticket), None
        return self.value


def _take(jobs: dict[Any, deque[_Job]], key: Any, ask: Callable[[], None]) -> Any:
    """The answer of the oldest job queued under `key` (asked now by `ask` when none is queued)."""
    if not jobs.get(key):
        ask()
    queue = jobs[key]
    job = queue.popleft()
    if not queue:
        del jobs[key]
    return job.result()


class _RemoteChecker:
    """The checker of the pool's ReachCache: each check and each feasibility judgement is answered by a
    child (prefetched, or asked now). Not thread-safe, like the checker it stands for."""

    def __init__(self, children: list[_Child]) -> None:
        self.children = children
        self.checks: dict[CacheKey, deque[_Job]] = {}
        self.verdicts: dict[tuple[CacheKey, tuple[tuple[str, float], ...]], deque[_Job]] = {}

    def _child(self) -> _Child:
        """The child with the fewest requests in flight (the first of those)."""
        return min(self.children, key=lambda c: c.outstanding)

    def ask_check(self, arrangement: Arrangement, task: Task, *, judge: bool) -> None:
        """Queue a check (judge: the child also judges the pose where hindsight will ask it to)."""
        child = self._child()
        job = _Job(child, child.submit("check", arrangement.slots, task, judge))
        self.checks.setdefault(ReachCache.key(arrangement, task), deque()).append(job)

    def ask_feasibility(self, arrangement: Arrangement, joint_angles: dict[str, float] | None, task: Task) -> None:
        child = self._child()
        job = _Job(child, child.submit("feasibility", arrangement.slots, joint_angles, task))
        self.verdicts.setdefault((ReachCache.key(arrangement, task), _angles_key(joint_angles)), deque()).append(job)

    def check(self, arrangement: Arrangement, task: Task | Goal, *, rng: np.random.Generator | None = None,
              urdf: str | None = None, seeds: Sequence[np.ndarray] = ()) -> ReachResult:
        """`ReachChecker.check` (seed 0: the cache never passes a generator, nor seeds) by a child."""
        if rng is not None or urdf is not None or len(seeds):
            raise ValueError("a pool's checks start from seed 0, without seed poses, and build their own URDF")
        task = as_task(task)
        key = ReachCache.key(arrangement, task)
        result, verdict = _take(self.checks, key, lambda: self.ask_check(arrangement, task, judge=False))
        if verdict is not None:  # judged by the child right after its check, for hindsight to read
            self.verdicts.setdefault((key, _angles_key(result.joint_angles)), deque()).append(_Job(None, value=verdict))
        return result  # type: ignore[no-any-return]

    def feasibility(self, arrangement: Arrangement, joint_angles: dict[str, float] | None,
                    task: Task | Goal) -> Feasibility:
        """`ReachChecker.feasibility` by a child."""
        task = as_task(task)
        key = (ReachCache.key(arrangement, task), _angles_key(joint_angles))
        verdict: Feasibility = _take(self.verdicts, key, lambda: self.ask_feasibility(arrangement, joint_angles, task))
        return verdict

    def is_feasible(self, arrangement: Arrangement, joint_angles: dict[str, float] | None, task: Task | Goal) -> bool:
        """`ReachChecker.is_feasible`: the child's verdict (judged in full, often already with the check)."""
        return self.feasibility(arrangement, joint_angles, task).feasible

    def close(self) -> None:
        for child in self.children:
            child.close()


class ReachPool:
    """The run's `ScreenedReach`, its checker's work done by `children` child processes: `outcome`,
    `reached`, `counters`, `close` as ScreenedReach gives them, and `prefetch` (start an arm's checks).

    Not thread-safe (one caller at a time). `child_cpu_s`: the children's CPU seconds (user + system),
    known once closed.
    """

    def __init__(self, catalog: Catalog, *, settings: IKSettings, tolerance_m: float,
                 children: int = CHILDREN) -> None:
        made: list[_Child] = []
        try:
            for _ in range(children):
                made.append(_Child(catalog, settings))
        except BaseException:
            for child in made:
                child.shutdown()
            raise
        self.children = made
        self._checker = _RemoteChecker(made)
        checker: Any = self._checker  # the ReachChecker calls the cache makes, answered by the children
        self.cache = _PeekCache(checker, tolerance_m=tolerance_m, skip_beyond_reach=True)
        self.screened = ScreenedReach(self.cache)
        self.closed = False

    @property
    def pids(self) -> list[int]:
        return [c.pid for c in self.children]

    @property
    def child_cpu_s(self) -> float | None:
        if any(c.cpu_s is None for c in self.children):
            return None
        return float(sum(c.cpu_s or 0.0 for c in self.children))

    def prefetch(self, arrangement: Arrangement, task: Task) -> None:
        """Start, in the children, the checker work that `outcome(arrangement, task)` will ask for: the real
        check of each goal the bound, the cache and the beyond-reach shortcut leave (each followed in its
        child by the judgement of its pose where hindsight needs it), and the judgement of the known
        results' poses. Only work: every answer is read back in the order `outcome` reads it."""
        cache = self.cache
        checker = self._checker
        for sub in cache.subtasks(task):
            goal = sub.goal
            known: ReachResult | None
            if reach_excluded(arrangement, goal.array, sub.tolerance_m):
                known = zero_pose_miss(arrangement, goal, sub.tolerance_m)
            else:
                key = cache.key(arrangement, sub)
                known = cache.holds(key) or beyond_reach(arrangement, goal.array, sub.tolerance_m)
                if known is None:
                    if key not in checker.checks:  # the same arm and goal twice in one step: checked once
                        checker.ask_check(arrangement, sub, judge=True)
                    continue
            if needs_judging(known):
                checker.ask_feasibility(arrangement, known.joint_angles, sub)

    def outcome(self, arrangement: Arrangement, task: Task) -> tuple[TaskReach, np.ndarray]:
        """`ScreenedReach.outcome`, its checks by the children."""
        return self.screened.outcome(arrangement, task)

    def reached(self, arrangement: Arrangement, goal: Goal) -> bool:
        """`ScreenedReach.reached`, its check by a child."""
        return self.screened.reached(arrangement, goal)

    def counters(self) -> dict[str, int]:
        """`ScreenedReach.counters` (kept in this process)."""
        return self.screened.counters()

    def close(self) -> None:
        """Stop the children (their CPU times are kept); safe to call twice."""
        self.closed = True
        self._checker.close()

    def __enter__(self) -> ReachPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):
            self.close()


def reach_source(catalog: Catalog, *, settings: IKSettings, tolerance_m: float) -> Any:
    """A training run's reach check of finished arms, with the solver budget `settings`: a `ReachPool` when
    `use_process()`, else the `ScreenedReach` it keeps, here (the same results either way)."""
    if use_process():
        try:
            return ReachPool(catalog, settings=settings, tolerance_m=tolerance_m, children=CHILDREN)
        except (OSError, ReachProcessError) as exc:
            print(f"armforge: reach checks stay in this process ({exc})", file=sys.stderr)
    return local_source(settings=settings, tolerance_m=tolerance_m)


def local_source(*, settings: IKSettings, tolerance_m: float) -> ScreenedReach:
    """The `ScreenedReach` of a training run, in this process."""
    from armforge.reach import ReachChecker

    checker = ReachChecker(settings=settings, max_bodies=LOADED_ARMS)
    return ScreenedReach(ReachCache(checker, tolerance_m=tolerance_m, skip_beyond_reach=True))


def _serve(requests: IO[bytes], answers: IO[bytes]) -> None:
    """The child's loop: answer each request, in order, until "close" or the parent's pipe closes."""
    import resource

    from armforge.reach import ReachChecker

    checker: Any = None
    catalog: Any = None
    while True:
        try:
            message = _receive(requests)
        except EOFError:
            break
        kind = message[0]
        try:
            if kind == "init":
                catalog = message[1]
                checker = ReachChecker(settings=message[2], max_bodies=LOADED_ARMS)
                value: Any = None
            elif kind == "check":
                arrangement, task = Arrangement(catalog, message[1]), message[2]
                result = checker.check(arrangement, task)
                verdict = checker.feasibility(arrangement, result.joint_angles, task) \
                    if message[3] and needs_judging(result) else None
                value = (result, verdict)
            elif kind == "feasibility":
                value = checker.feasibility(Arrangement(catalog, message[1]), message[2], message[3])
            elif kind == "close":
                usage = resource.getrusage(resource.RUSAGE_SELF)
                value = usage.ru_utime + usage.ru_stime
            else:
                raise ValueError(f"unknown request {kind!r}")
        except Exception:  # noqa: BLE001 - the parent raises it with this traceback
            _send(answers, ("error", kind, traceback.format_exc()))
            continue
        _send(answers, ("ok", kind, value))
        if kind == "close":
            break
    if checker is not None:
        checker.close()


if __name__ == "__main__":
    with os.fdopen(int(sys.argv[1]), "rb") as _requests, os.fdopen(int(sys.argv[2]), "wb") as _answers:
        _serve(_requests, _answers)
