"""A training run's reach checks in a second process, so that its two cores both work.

The gradient steps of a DQN run (a thread of the training process, `armforge.rl.dqn.Updates`) and the
PyBullet checks of the arms its environments finish contend for one GIL: in one process they use one
core. `ReachProcess` runs the run's `ScreenedReach` (its reach cache and its PyBullet checker) in a child
Python process fed over two pipes; a call blocks on the pipe, which releases the GIL, so the gradient
steps go on meanwhile. The child is started with `subprocess.Popen` (a Celery prefork child is daemonic
and may not start `multiprocessing` children) and runs `python -m armforge.rl.reach_process`.

Same results wherever the checks run: every check of the run (the finished arms, the hindsight
feasibility of their missed poses, validation) goes to the one child in the order the run makes it, so
its checker meets exactly the history the in-process checker would (the cache's checks are seeded per
check, `ReachCache(rng=None)`); arrangements and tasks travel pickled (floats bit for bit) and are not
re-validated. `reach_source` picks the child when this process may use two or more CPUs, unless
ARMFORGE_REACH_PROCESS=0 (in-process; =1 forces the child); the child is closed at the end of the run,
on a stop and on errors (`close`), and exits by itself when its parent's pipe closes.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import struct
import subprocess
import sys
import traceback
from pathlib import Path
from typing import IO, Any

import numpy as np

import armforge
from armforge.arrangement import Arrangement
from armforge.catalog import Catalog
from armforge.errors import ArmforgeError
from armforge.goal import Goal
from armforge.reach.task_result import TaskReach
from armforge.task import Task

ENV_SWITCH = "ARMFORGE_REACH_PROCESS"
"""Environment variable: "0" checks in the training process, "1" always in a child, unset: a child when
two or more CPUs are available."""

_HEADER = struct.Struct("!Q")


class ReachProcessError(ArmforgeError):
    """The reach process failed or exited (its traceback, or why it could not be reached)."""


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
    return pickle.loads(data)


def _available_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def use_process() -> bool:
    """Whether a run's reach checks go to a second process (ARMFORGE_REACH_PROCESS, else CPUs >= 2)."""
    value = os.environ.get(ENV_SWITCH, "").strip()
    if value in ("0", "1"):
        return value == "1"
    return _available_cpus() >= 2


class ReachProcess:
    """`ScreenedReach` (ReachCache(ReachChecker(IKSettings(rounds, restarts)), tolerance_m,
    skip_beyond_reach=True)) in a child process: `outcome`, `reached`, `counters`, `close`.

    Not thread-safe (one caller at a time, like the checker it stands for). `child_cpu_s`: the child's
    CPU seconds (user + system), known once closed.
    """

    def __init__(self, catalog: Catalog, *, ik_rounds: int, ik_restarts: int, tolerance_m: float) -> None:
        self.catalog = catalog
        self.child_cpu_s: float | None = None
        self._final: dict[str, int] | None = None
        to_child_r, to_child_w = os.pipe()
        from_child_r, from_child_w = os.pipe()
        env = dict(os.environ)
        # the child imports the armforge this process runs, wherever it was imported from
        root = str(Path(armforge.__file__).resolve().parent.parent)
        env["PYTHONPATH"] = os.pathsep.join([root, *filter(None, [env.get("PYTHONPATH")])])
        try:
            self._child: subprocess.Popen[bytes] | None = subprocess.Popen(
                [sys.executable, "-m", "armforge.rl.reach_process", str(to_child_r), str(from_child_w)],
                pass_fds=(to_child_r, from_child_w), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                env=env)
        finally:
            os.close(to_child_r)
            os.close(from_child_w)
        self.pid = self._child.pid
        """The child's process id."""
        self._requests: IO[bytes] = os.fdopen(to_child_w, "wb")
        self._answers: IO[bytes] = os.fdopen(from_child_r, "rb")
        self._call("init", catalog, ik_rounds, ik_restarts, tolerance_m)

    def _call(self, *message: Any) -> Any:
        if self._child is None:
            raise ReachProcessError("the reach process is closed")
        try:
            _send(self._requests, message)
            kind, value = _receive(self._answers)
        except (EOFError, BrokenPipeError, OSError):
            code = self._child.poll()
            self._shutdown()
            raise ReachProcessError(f"the reach process exited (code {code}) during {message[0]!r}") from None
        if kind == "error":
            self._shutdown()
            raise ReachProcessError(f"the reach process failed during {message[0]!r}:\n{value}")
        return value

    def outcome(self, arrangement: Arrangement, task: Task) -> tuple[TaskReach, np.ndarray]:
        """`ScreenedReach.outcome` in the child."""
        return self._call("outcome", arrangement.slots, task)  # type: ignore[no-any-return]

    def reached(self, arrangement: Arrangement, goal: Goal) -> bool:
        """`ScreenedReach.reached` in the child."""
        return bool(self._call("reached", arrangement.slots, goal))

    def counters(self) -> dict[str, int]:
        """The child's `ScreenedReach.counters` (the last ones once closed)."""
        if self._final is not None:
            return dict(self._final)
        return self._call("counters")  # type: ignore[no-any-return]

    def close(self) -> None:
        """Stop the child (its counters and CPU time are kept); safe to call twice."""
        if self._child is None:
            return
        with contextlib.suppress(ReachProcessError):
            self._final, self.child_cpu_s = self._call("close")
        self._shutdown()

    def _shutdown(self) -> None:
        child, self._child = self._child, None
        for stream in (self._requests, self._answers):
            with contextlib.suppress(OSError):
                stream.close()
        if child is None:
            return
        try:
            child.wait(timeout=10)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()

    def __enter__(self) -> ReachProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):
            self.close()


def reach_source(catalog: Catalog, *, ik_rounds: int, ik_restarts: int, tolerance_m: float) -> Any:
    """A training run's reach check of finished arms: a `ReachProcess` when `use_process()`, else the
    `ScreenedReach` it would run, here (the same results either way)."""
    if use_process():
        try:
            return ReachProcess(catalog, ik_rounds=ik_rounds, ik_restarts=ik_restarts, tolerance_m=tolerance_m)
        except (OSError, ReachProcessError) as exc:
            print(f"armforge: reach checks stay in this process ({exc})", file=sys.stderr)
    return local_source(ik_rounds=ik_rounds, ik_restarts=ik_restarts, tolerance_m=tolerance_m)


def local_source(*, ik_rounds: int, ik_restarts: int, tolerance_m: float) -> Any:
    """The `ScreenedReach` of a training run, in this process."""
    from armforge.reach import IKSettings, ReachCache, ReachChecker
    from armforge.rl.envs.conditioning import ScreenedReach

    checker = ReachChecker(settings=IKSettings(rounds=ik_rounds, restarts=ik_restarts))
    return ScreenedReach(ReachCache(checker, tolerance_m=tolerance_m, skip_beyond_reach=True))


def _serve(requests: IO[bytes], answers: IO[bytes]) -> None:
    """The child's loop: answer each request until "close" or the parent's pipe closes."""
    import resource

    source: Any = None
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
                source = local_source(ik_rounds=message[2], ik_restarts=message[3], tolerance_m=message[4])
                value: Any = None
            elif kind == "outcome":
                value = source.outcome(Arrangement(catalog, message[1]), message[2])
            elif kind == "reached":
                value = source.reached(Arrangement(catalog, message[1]), message[2])
            elif kind == "counters":
                value = source.counters()
            elif kind == "close":
                usage = resource.getrusage(resource.RUSAGE_SELF)
                value = (source.counters() if source is not None else {}, usage.ru_utime + usage.ru_stime)
            else:
                raise ValueError(f"unknown request {kind!r}")
        except Exception:  # noqa: BLE001 - the parent raises it with this traceback
            _send(answers, ("error", traceback.format_exc()))
            continue
        _send(answers, ("ok", value))
        if kind == "close":
            break
    if source is not None:
        source.close()


if __name__ == "__main__":
    with os.fdopen(int(sys.argv[1]), "rb") as _requests, os.fdopen(int(sys.argv[2]), "wb") as _answers:
        _serve(_requests, _answers)
