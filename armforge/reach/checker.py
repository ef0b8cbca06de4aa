"""reach(A, T): does an arrangement's tool frame get within eps_p of a goal, in a feasible pose? (paper eq. 5)

PyBullet in DIRECT mode behind one owned client. The solver is damped least squares (`IK_DLS`; never
`IK_SDLS`, which segfaults), repeated as IK + `resetJointState` rounds from seeded random restarts,
and the answer is always the forward kinematics of `end_effector` measured afterwards: PyBullet's
IK fails silently, so its output is never trusted on its own.

Feasibility is part of reaching: a pose within tolerance is judged by `feasibility.check_pose`
(static torque with the task's payload and safety factor, the floor, the task's obstacles,
self-collision), and the restarts go on until a pose is within tolerance AND feasible.

A goal with a tool axis or an orientation is solved position first, then orientation: each start's
PyBullet IK rounds reach for the position, and `orientation.solve_orientation` (weighted damped least
squares on the numpy chain's analytic Jacobian) turns the tool from there; PyBullet's forward
kinematics of the resulting pose then measures both errors, and only a pose within both tolerances
is judged for feasibility. Obstacles are static collision bodies in the checker's world, one per
distinct box or sphere, made when a task first names it. `reached` means both; the result also
says whether any pose was within tolerance (`position_reached`) and, for the pose it reports, the
torques, ratios, clearance and the first failure. Feasibility is checked only on poses that reach.

Traps avoided (shared/REFERENCE.md): URDF files are content-addressed (`armforge.urdf.urdf_file`;
PyBullet caches by path), written into the checker's own scratch folder and removed once loaded; bodies
are reused per URDF and cleared with `resetSimulation` (removeBody leaks); the client is created lazily
in the process that uses it (never inherited across fork).
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import hashlib
import math
import os
import shutil
import sys
import tempfile
import weakref
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from armforge.arrangement import Arrangement, Slot
from armforge.catalog import Catalog
from armforge.goal import Goal, quaternion_from_rotation
from armforge.reach.chain import Chain
from armforge.reach.feasibility import (
    GRAVITY_M_S2,
    SELF_COLLISION,
    BodyModel,
    Feasibility,
    ObstacleBody,
    build_body_model,
    check_pose,
    home_verdict,
    joint_ratings_nm,
)
from armforge.reach.orientation import angle_error_deg, pose_errors, solve_orientation
from armforge.task import DEFAULT_TOLERANCE_M, Box, Obstacle, Task, as_task
from armforge.urdf import END_EFFECTOR_LINK, joint_names, link_name, to_urdf, urdf_file

__all__ = ["DEFAULT_TOLERANCE_M", "IKSettings", "ReachChecker", "ReachResult", "default_checker",
           "stdout_to_stderr"]


@dataclass(frozen=True)
class ReachResult:
    """The outcome of one reach check. Unreachable goals are results too, with reached=False.

    reached: a pose within `tolerance_m` of the goal (and within the goal's tool-axis or orientation
    tolerance, when it has one) that is also feasible was found (what F counts).
    position_reached: some pose met the goal's pose requirement (position, and orientation where asked),
    feasible or not. The pose reported (`joint_angles`, `end_effector_m`, `position_error_m`, the angular
    errors) is the feasible reaching one; else the first reaching one found (infeasible); else the
    closest (by the larger of its errors, each in units of its tolerance). `feasibility`: the verdict on
    the reported pose, None when no pose reached (feasibility is checked only on poses that reach).
    axis_error_deg / orientation_error_deg: the reported pose's angle from the required tool axis /
    orientation (None when the goal asks for none); tool_axis / orientation: the reported pose's
    `end_effector` z axis and quaternion [x, y, z, w] in the world (None when no pose was measured).
    """

    reached: bool
    position_error_m: float
    joint_angles: dict[str, float]
    end_effector_m: tuple[float, float, float]
    ik_calls: int
    restarts: int
    tolerance_m: float = DEFAULT_TOLERANCE_M
    position_reached: bool = False
    feasibility: Feasibility | None = None
    axis_error_deg: float | None = None
    orientation_error_deg: float | None = None
    axis_tolerance_deg: float | None = None
    orientation_tolerance_deg: float | None = None
    tool_axis: tuple[float, float, float] | None = None
    orientation: tuple[float, float, float, float] | None = None

    def __post_init__(self) -> None:
        if self.feasibility is not None and not self.position_reached:
            raise ValueError("feasibility is judged only for a pose that reaches")
        if self.reached != (self.position_reached and self.feasibility is not None and self.feasibility.feasible):
            raise ValueError("reached means position_reached and feasible")

    @property
    def feasible(self) -> bool | None:
        """Whether the reported pose is feasible; None when no pose reached (not checked)."""
        return None if self.feasibility is None else self.feasibility.feasible

    @property
    def reason(self) -> str | None:
        """Why the goal counts as not reached (readable), or None when it is reached."""
        if self.reached:
            return None
        if self.feasibility is None:
            text = f"not reached: the closest pose found is {self.position_error_m * 1000:.1f} mm from the goal"
            for what, error, tolerance in (("orientation", self.orientation_error_deg, self.orientation_tolerance_deg),
                                           ("tool axis", self.axis_error_deg, self.axis_tolerance_deg)):
                if error is not None and tolerance is not None:
                    return (f"{text} with its {what} {error:.1f} degrees off (tolerances "
                            f"{self.tolerance_m * 1000:g} mm, {tolerance:g} degrees)")
            return f"{text} (tolerance {self.tolerance_m * 1000:g} mm)"
        return self.feasibility.reason

    def to_json(self) -> dict[str, Any]:
        f = self.feasibility
        return {
            "reached": self.reached,
            "position_reached": self.position_reached,
            "feasible": self.feasible,
            "reason": self.reason,
            "position_error_m": self.position_error_m,
            "ik_solution": dict(self.joint_angles),
            "end_effector_m": list(self.end_effector_m),
            "torque_nm": None if f is None else dict(f.torque_nm),
            "torque_ratio": None if f is None else dict(f.torque_ratio),
            "clearance_m": None if f is None else f.clearance_m,
            "ik_calls": self.ik_calls,
            "restarts": self.restarts,
            "tolerance_m": self.tolerance_m,
            "axis_error_deg": self.axis_error_deg,
            "orientation_error_deg": self.orientation_error_deg,
            "tool_axis": None if self.tool_axis is None else list(self.tool_axis),
            "orientation": None if self.orientation is None else list(self.orientation),
        }


@dataclass
class _Body:
    body_id: int
    joint_indices: list[int]
    joint_names: list[str]
    ee_link: int
    model: BodyModel | None = None
    """Built on the first feasibility check of this body (arms that never reach never pay for it)."""
    rough: BodyModel | None = None
    """The model without the home-pose exclusions (`build_body_model(exclusions=False)`), for `is_feasible`."""
    chain: Chain | None = None
    """The numpy chain of the orientation stage, built on the first goal with an orientation requirement."""


@dataclass
class IKSettings:
    """Solver budget: rounds of IK + reset per start, random restarts, iterations per IK call."""

    rounds: int = 6
    restarts: int = 6
    iterations: int = 60
    residual_threshold: float = 1e-6
    damping: float = 0.05
    pose_restarts: int = 10
    """Random restarts for a goal with a tool axis or an orientation (position-only goals: `restarts`)."""


class ReachChecker:
    """Owns one PyBullet DIRECT client; checks reach for many arrangements and goals.

    Use as a context manager (or call `close`). Not thread-safe: one checker per thread or process.
    """

    def __init__(self, *, settings: IKSettings | None = None, max_bodies: int = 64,
                 urdf_dir: str | Path | None = None) -> None:
        self.settings = settings or IKSettings()
        self.max_bodies = max_bodies
        self._urdf_dir = Path(urdf_dir) if urdf_dir else None
        self._scratch: tuple[int, Path] | None = None  # (pid, folder) of the files loads read, without urdf_dir
        self._client: Any = None
        self._pid = -1
        self._bodies: dict[str, _Body] = {}
        self._urdf_keys: dict[tuple[int, tuple[Slot, ...]], tuple[Catalog, str]] = {}
        self._floor = -1
        self._obstacles: dict[Obstacle, ObstacleBody] = {}
        self.loads = 0
        _open_checkers.add(self)

    def __enter__(self) -> ReachChecker:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        """Disconnect the PyBullet client and remove the scratch folder (safe to call twice)."""
        if self._client is not None and self._pid == os.getpid():
            with contextlib.suppress(Exception):  # already disconnected is fine at close
                self._client.disconnect()
        self._client = None
        self._bodies.clear()
        if self._scratch is not None:
            _remove_scratch(*self._scratch)
        self._scratch = None

    def _urdf_path(self, urdf: str) -> Path:
        """A file holding `urdf` for loadURDF: in `urdf_dir`, kept there, or else in this process's own
        scratch folder, removed once loaded (`_body`; a training run loads thousands of arms, and a shared
        folder kept them all)."""
        if self._urdf_dir is not None:
            return urdf_file(urdf, self._urdf_dir)
        if self._scratch is None or self._scratch[0] != os.getpid():  # never a folder of the parent's
            self._scratch = (os.getpid(), Path(tempfile.mkdtemp(prefix="armforge-urdf-")))
            weakref.finalize(self, _remove_scratch, *self._scratch)  # a checker collected without close
        return urdf_file(urdf, self._scratch[1])

    def _p(self) -> Any:
        if self._client is None or self._pid != os.getpid():
            with stdout_to_stderr():
                import pybullet

                self._client = _bullet_client(pybullet.DIRECT)
            self._pid = os.getpid()
            self._bodies = {}
            self._prepare_world()
        return self._client

    def _prepare_world(self) -> None:
        """Gravity and the floor plane: resetSimulation clears both, so this runs after every reset."""
        p = self._client
        p.setGravity(0.0, 0.0, -GRAVITY_M_S2)
        self._floor = p.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=p.createCollisionShape(p.GEOM_PLANE))
        self._obstacles = {}

    def _obstacle_bodies(self, task: Task) -> list[ObstacleBody]:
        """The task's obstacles as static collision bodies (task order), made once per distinct obstacle.

        Call after the arm's body is loaded: a load may reset the world, which removes them."""
        p = self._p()
        out = []
        for obstacle in task.obstacles:
            made = self._obstacles.get(obstacle)
            if made is None:
                if isinstance(obstacle, Box):
                    shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[v / 2 for v in obstacle.size_m])
                else:
                    shape = p.createCollisionShape(p.GEOM_SPHERE, radius=obstacle.radius_m)
                body_id = p.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=shape,
                                            basePosition=list(obstacle.center_m))
                low, high = p.getAABB(body_id)
                made = (body_id, tuple(low), tuple(high))
                self._obstacles[obstacle] = made
            out.append(made)
        return out

    def _arm_body(self, arrangement: Arrangement) -> _Body:
        """The loaded body of an arrangement: its URDF without the visual elements (`to_urdf(visuals=False)`:
        the same links, joints, inertials and collision shapes, parsed faster), made once per arrangement:
        the memo is keyed by the catalog object's identity and the slots, and holds the catalog so that
        identity cannot be reused while the entry lives."""
        memo_key = (id(arrangement.catalog), arrangement.slots)
        memo = self._urdf_keys.get(memo_key)
        if memo is not None and memo[1] in self._bodies:
            return self._bodies[memo[1]]
        urdf = to_urdf(arrangement, visuals=False)
        body = self._body(urdf)
        if len(self._urdf_keys) >= _URDF_MEMO_ENTRIES:
            self._urdf_keys.clear()
        self._urdf_keys[memo_key] = (arrangement.catalog, _urdf_key(urdf))
        return body

    def _body(self, urdf: str) -> _Body:
        key = _urdf_key(urdf)
        body = self._bodies.get(key)
        if body is not None:
            return body
        p = self._p()
        if len(self._bodies) >= self.max_bodies:
            p.resetSimulation()
            self._bodies.clear()
            self._prepare_world()
        # Inertials from the file: the torque check needs the URDF's masses and centres of mass as written.
        # Implicit cylinders: true cylinders for the distance queries (the default is a faceted hull,
        # slower and up to 2 mm off). Neither flag changes the kinematics the IK sees.
        path = self._urdf_path(urdf)
        try:
            body_id = p.loadURDF(str(path), useFixedBase=True,
                                 flags=p.URDF_USE_INERTIA_FROM_FILE | p.URDF_USE_IMPLICIT_CYLINDER)
        finally:
            if self._urdf_dir is None:  # a scratch file
                path.unlink(missing_ok=True)
        self.loads += 1
        joints, names, ee = [], [], -1
        for j in range(p.getNumJoints(body_id)):
            info = p.getJointInfo(body_id, j)
            if info[2] == p.JOINT_REVOLUTE:
                joints.append(j)
                names.append(info[1].decode())
            if info[12].decode() == END_EFFECTOR_LINK:
                ee = j
        body = _Body(body_id, joints, names, ee)
        self._bodies[key] = body
        return body

    def check(self, arrangement: Arrangement, task: Task | Goal, *, rng: np.random.Generator | None = None,
              urdf: str | None = None, seeds: Sequence[np.ndarray] = ()) -> ReachResult:
        """reach(A, T) with the best joint angles found; deterministic for a given rng seed (None: seed 0).

        `task`: a Task with one goal (a bare Goal is the one-goal task with the defaults). Each start
        (zero angles, then random restarts) runs IK rounds; the start's best pose, when within
        tolerance, is judged for feasibility, and the search stops at the first feasible one. `seeds`:
        joint angles (rad, the arm's joint order) to start from before those, e.g. the pose a numerical
        fit found; the random restarts after them are the same as without seeds.
        """
        task = as_task(task)
        goal = task.goal
        if not goal.position_only:
            return self._check_oriented(arrangement, task, rng if rng is not None else np.random.default_rng(0), urdf,
                                        seeds)
        target = goal.array
        tolerance_m = task.tolerance_m
        rng = rng if rng is not None else np.random.default_rng(0)
        body = self._body(urdf) if urdf is not None else self._arm_body(arrangement)
        obstacles = self._obstacle_bodies(task)
        n = len(body.joint_indices)
        ratings = joint_ratings_nm(arrangement)
        best_q = np.zeros(n)
        best_pos = self._set_and_measure(body, best_q)
        best_err = float(np.linalg.norm(best_pos - target))
        reaching: tuple[np.ndarray, np.ndarray, float, Feasibility] | None = None  # first infeasible reaching pose
        found: tuple[np.ndarray, np.ndarray, float, Feasibility] | None = None
        if best_err < tolerance_m:
            verdict = self._judge(body, arrangement, best_q, ratings, task, complete=False, obstacles=obstacles)
            if verdict.feasible:
                found = (best_q, best_pos, best_err, verdict)
            else:
                reaching = (best_q, best_pos, best_err, verdict)
        calls = 0
        restarts_used = 0
        s = self.settings
        if n > 0 and found is None:
            for restart in range(len(seeds) + s.restarts + 1):
                start_err, start_q, start_pos, used = self._ik_rounds(body, _start(seeds, restart, n, rng), target,
                                                                      tolerance_m)
                calls += used
                restarts_used = restart
                if start_pos is None:  # no round gave finite angles
                    continue
                if start_err < best_err:
                    best_err, best_q, best_pos = start_err, start_q, start_pos
                if start_err < tolerance_m:
                    verdict = self._judge(body, arrangement, start_q, ratings, task, complete=False,
                                          obstacles=obstacles)
                    if verdict.feasible:
                        found = (start_q, start_pos, start_err, verdict)
                        break
                    if reaching is None:
                        reaching = (start_q, start_pos, start_err, verdict)
        chosen = found or reaching
        if chosen is not None:
            best_q, best_pos, best_err, _ = chosen
        _, rotation = self._set_and_measure_frame(body, best_q)
        return self._result(body, arrangement, task, ratings, obstacles, best_q, best_pos, rotation, best_err,
                            None if chosen is None else chosen[3], found is not None, calls, restarts_used)

    def _check_oriented(self, arrangement: Arrangement, task: Task, rng: np.random.Generator,
                        urdf: str | None, seeds: Sequence[np.ndarray] = ()) -> ReachResult:
        """`check` for a goal with a tool axis or an orientation: position first, then orientation, from
        each start; PyBullet's FK measures both errors; the first pose within both tolerances that is
        also feasible ends the search."""
        goal = task.goal
        target = goal.array
        tolerance_m = task.tolerance_m
        body = self._body(urdf) if urdf is not None else self._arm_body(arrangement)
        obstacles = self._obstacle_bodies(task)
        n = len(body.joint_indices)
        ratings = joint_ratings_nm(arrangement)
        if body.chain is None:
            body.chain = Chain(arrangement)
            body.chain.fix_links()
        chain = body.chain

        def measure(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
            """(tool position, rotation, position error m, normalised error: the larger of the errors in
            units of their tolerances)."""
            pos, rot = self._set_and_measure_frame(body, q)
            err = float(np.linalg.norm(pos - target))
            angle, tolerance_deg = angle_error_deg(goal, rot)
            return pos, rot, err, max(err / tolerance_m, angle / tolerance_deg)

        Pose = tuple[np.ndarray, np.ndarray, np.ndarray, float, Feasibility | None]  # q, pos, rot, err, verdict
        best_q = np.zeros(n)
        pos, rot, err, score = measure(best_q)
        best: Pose = (best_q, pos, rot, err, None)
        best_score = score
        reaching: Pose | None = None
        found: Pose | None = None

        def consider(q: np.ndarray) -> None:
            nonlocal best, best_score, reaching, found
            pos, rot, err, score = measure(q)
            if score < best_score:
                best, best_score = (q, pos, rot, err, None), score
            if score <= 1.0 and err < tolerance_m:
                verdict = self._judge(body, arrangement, q, ratings, task, complete=False, obstacles=obstacles)
                if verdict.feasible:
                    found = (q, pos, rot, err, verdict)
                elif reaching is None:
                    reaching = (q, pos, rot, err, verdict)

        consider(best_q)
        calls = 0
        restarts_used = 0
        s = self.settings
        if n > 0 and found is None:
            for restart in range(len(seeds) + s.pose_restarts + 1):
                _, start_q, _, used = self._ik_rounds(body, _start(seeds, restart, n, rng), target, tolerance_m)
                calls += used
                restarts_used = restart
                calls += 1  # the orientation solve counts as one more IK call
                consider(_wrap(solve_orientation(chain, start_q, goal, tolerance_m)))
                if found is not None:
                    break
        chosen = found or reaching
        q, pos, rot, err, verdict = chosen or best
        return self._result(body, arrangement, task, ratings, obstacles, q, pos, rot, err, verdict,
                            found is not None, calls, restarts_used)

    def _ik_rounds(self, body: _Body, q: np.ndarray, target: np.ndarray, tolerance_m: float
                   ) -> tuple[float, np.ndarray, np.ndarray | None, int]:
        """IK_DLS rounds toward the tool position `target` from the joint angles `q` (one start of a check):
        each round from where the last one ended, until within 5 % of the tolerance, no longer improving, or
        `rounds` are spent. Returns (the start's smallest position error m, its angles, its tool position by
        PyBullet's FK (None when no round gave finite angles), IK calls)."""
        p = self._p()
        s = self.settings
        n = len(body.joint_indices)
        goal_list = target.tolist()
        self._set_and_measure(body, q)
        previous = math.inf
        start_err, start_q, start_pos = math.inf, q, None
        calls = 0
        for _ in range(s.rounds):
            solution = p.calculateInverseKinematics(
                body.body_id, body.ee_link, goal_list, solver=p.IK_DLS,
                maxNumIterations=s.iterations, residualThreshold=s.residual_threshold,
                jointDamping=[s.damping] * n)
            calls += 1
            q = _wrap(np.asarray(solution[:n], dtype=float))
            if not np.all(np.isfinite(q)):
                break
            pos = self._set_and_measure(body, q)
            err = float(np.linalg.norm(pos - target))
            if err < start_err:
                start_err, start_q, start_pos = err, q, pos
            if err < tolerance_m * 0.05 or previous - err < 1e-6:
                break
            previous = err
        return start_err, start_q, start_pos, calls

    def _result(self, body: _Body, arrangement: Arrangement, task: Task, ratings: np.ndarray,
                obstacles: list[ObstacleBody], q: np.ndarray, pos: np.ndarray, rot: np.ndarray, err: float,
                verdict: Feasibility | None, feasible: bool, calls: int, restarts: int) -> ReachResult:
        """The one ReachResult of a check, for both kinds of goal: the reported pose (joint angles `q`, tool
        position `pos` and rotation `rot` by PyBullet's FK, position error `err` m) and `verdict`, its
        quick feasibility verdict (None when no pose reached). `feasible`: that pose is the feasible one
        found; when it is not, the quick verdict stopped at the first failure, so the whole is judged."""
        goal = task.goal
        feasibility = verdict
        if verdict is not None and not feasible:
            feasibility = self._judge(body, arrangement, q, ratings, task, obstacles=obstacles)
        _, axis_error, orientation_error = pose_errors(goal, pos, rot)
        return ReachResult(
            reached=feasible,
            position_error_m=err,
            joint_angles={name: float(v) for name, v in zip(body.joint_names, q, strict=True)},
            end_effector_m=(float(pos[0]), float(pos[1]), float(pos[2])),
            ik_calls=calls,
            restarts=restarts,
            tolerance_m=task.tolerance_m,
            position_reached=verdict is not None,
            feasibility=feasibility,
            axis_error_deg=axis_error,
            orientation_error_deg=orientation_error,
            axis_tolerance_deg=goal.axis_tolerance_deg if goal.tool_axis is not None else
            (goal.orientation_tolerance_deg if goal.orientation is not None else None),
            orientation_tolerance_deg=goal.orientation_tolerance_deg,
            tool_axis=_axis(rot),
            orientation=quaternion_from_rotation(rot),
        )

    def feasibility(self, arrangement: Arrangement, joint_angles: dict[str, float] | None,
                    task: Task | Goal) -> Feasibility:
        """The feasibility of the arm at the named joint angles (rad; None or {}: the home pose) for `task`."""
        task = as_task(task)
        body = self._arm_body(arrangement)
        obstacles = self._obstacle_bodies(task)
        return self._judge(body, arrangement, _angles(body, joint_angles), joint_ratings_nm(arrangement), task,
                           obstacles=obstacles)

    def is_feasible(self, arrangement: Arrangement, joint_angles: dict[str, float] | None,
                    task: Task | Goal) -> bool:
        """`feasibility(arrangement, joint_angles, task).feasible`, the same answer, judged more cheaply for a
        body whose full model is not built yet: first with the model that keeps every pair (no home-pose
        distance queries, `build_body_model(exclusions=False)`), which can only refuse more poses. A pose it
        passes is feasible. One it refuses for torque, the floor or an obstacle is not (those checks do not
        depend on the pairs). One it refuses for a self-collision is feasible if it is the home pose (the full
        model's pairs are exactly those not touching there) and is judged again in full otherwise. (The
        terminal reach check of a training episode that misses judges its closest pose this way, for
        hindsight: in 1,500 hybrid episodes, 876 of 894 without the full model.) The home pose is first judged
        in numpy (`feasibility.home_verdict`), which loads nothing: the closest pose of an arm the length bound
        refused without IK is its home pose, and 403 of those 1,500 episodes' 1,381 loads were for it."""
        task = as_task(task)
        at_home = not any((joint_angles or {}).get(name, 0.0) for name in joint_names(arrangement))
        if at_home:
            home = home_verdict(arrangement, task)  # numpy decides, bar near a limit
            if home is not None:
                return home
        body = self._arm_body(arrangement)
        obstacles = self._obstacle_bodies(task)
        q, ratings = _angles(body, joint_angles), joint_ratings_nm(arrangement)
        if body.model is None:
            if body.rough is None:
                body.rough = self._body_model(body, arrangement, exclusions=False)
            self._set_pose(body, q)
            verdict = check_pose(self._p(), body.body_id, body.rough, q, body.joint_names, ratings, task,
                                 body.ee_link, self._floor, complete=False, obstacles=obstacles)
            if verdict.reason is None or not verdict.reason.startswith(SELF_COLLISION):
                return verdict.feasible
            if at_home:
                return True
        # complete=False: the same answer, stopping at the first failure
        return self._judge(body, arrangement, q, ratings, task, complete=False, obstacles=obstacles).feasible

    def _body_model(self, body: _Body, arrangement: Arrangement, *, exclusions: bool = True) -> BodyModel:
        """`build_body_model` for a loaded arrangement (its slots' URDF link names)."""
        names = [link_name(i, m) for i, m in enumerate(arrangement.modules)]
        return build_body_model(self._p(), body.body_id, names, body.joint_indices, body.ee_link,
                                exclusions=exclusions)

    def _judge(self, body: _Body, arrangement: Arrangement, q: np.ndarray, ratings: np.ndarray,
               task: Task, *, complete: bool = True, obstacles: list[ObstacleBody] | None = None) -> Feasibility:
        """`feasibility.check_pose` at `q`, building the body's model on first use."""
        p = self._p()
        if body.model is None:
            body.model = self._body_model(body, arrangement)
        self._set_pose(body, q)
        return check_pose(p, body.body_id, body.model, q, body.joint_names, ratings, task, body.ee_link,
                          self._floor, complete=complete, obstacles=obstacles or ())

    def measure(self, arrangement: Arrangement, joint_angles: dict[str, float]) -> np.ndarray:
        """Tool-frame world position (3,) in m after setting the named joint angles (rad) in PyBullet."""
        body = self._arm_body(arrangement)
        q = np.array([joint_angles[name] for name in body.joint_names], dtype=float)
        return self._set_and_measure(body, q)

    def _set_pose(self, body: _Body, q: np.ndarray) -> None:
        if body.joint_indices:  # one batched call, not a resetJointState per joint
            self._p().resetJointStatesMultiDof(body.body_id, body.joint_indices, [[float(v)] for v in q])

    def _set_and_measure(self, body: _Body, q: np.ndarray) -> np.ndarray:
        self._set_pose(body, q)
        state = self._p().getLinkState(body.body_id, body.ee_link, computeForwardKinematics=True)
        return np.asarray(state[4], dtype=float)

    def _set_and_measure_frame(self, body: _Body, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tool-frame world position (3,) m and rotation (3, 3) by PyBullet's FK at joint angles q (rad)."""
        self._set_pose(body, q)
        p = self._p()
        state = p.getLinkState(body.body_id, body.ee_link, computeForwardKinematics=True)
        rotation = np.asarray(p.getMatrixFromQuaternion(state[5]), dtype=float).reshape(3, 3)
        return np.asarray(state[4], dtype=float), rotation


_URDF_MEMO_ENTRIES = 4096


def _angles(body: _Body, joint_angles: dict[str, float] | None) -> np.ndarray:
    """The body's joint angles (rad, its joint order) from named ones; a joint not named (or None) is at zero."""
    angles = joint_angles or {}
    return np.array([angles.get(name, 0.0) for name in body.joint_names], dtype=float)


def _bullet_client(mode: int) -> Any:
    """A pybullet_utils BulletClient whose functions, each bound to its client id, are made once: the stock
    client makes a new `functools.partial` on every attribute access (~1 us; a design makes thousands)."""
    from pybullet_utils.bullet_client import BulletClient

    class _Client(BulletClient):  # type: ignore[misc]
        def __getattr__(self, name: str) -> Any:
            attribute = super().__getattr__(name)
            if name != "disconnect":  # the stock client marks itself disconnected on that access
                self.__dict__[name] = attribute
            return attribute

    return _Client(connection_mode=mode)


def _remove_scratch(pid: int, folder: Path) -> None:
    """Remove a checker's scratch folder, only in the process that made it (a forked child never does)."""
    if os.getpid() == pid:
        shutil.rmtree(folder, ignore_errors=True)


def _urdf_key(urdf: str) -> str:
    return hashlib.sha256(urdf.encode()).hexdigest()[:24]


_open_checkers: weakref.WeakSet[ReachChecker] = weakref.WeakSet()


@atexit.register
def _close_open_checkers() -> None:
    # Disconnect before interpreter teardown: BulletClient.__del__ fails noisily once modules are gone.
    for checker in list(_open_checkers):
        checker.close()


@contextlib.contextmanager
def stdout_to_stderr() -> Iterator[None]:
    """Send C-level stdout to stderr: pybullet prints banners there, and our stdout is JSON.

    Both buffers are flushed on the way in and out: Python's, and the C library's (fflush(NULL)), whose
    stdout is fully buffered when it is a pipe, so a banner printed inside would otherwise be written
    to the real stdout at exit, after the JSON.
    """
    sys.stdout.flush()
    _c_fflush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        _c_fflush()
        os.dup2(saved, 1)
        os.close(saved)


def _c_fflush() -> None:
    """fflush(NULL): write out every C stdio buffer (no-op where the C library cannot be loaded)."""
    with contextlib.suppress(OSError, AttributeError, TypeError):
        ctypes.CDLL(None).fflush(None)


def _axis(rotation: np.ndarray) -> tuple[float, float, float]:
    """The tool frame's z axis (3 floats) from its rotation matrix."""
    return float(rotation[0, 2]), float(rotation[1, 2]), float(rotation[2, 2])


def _start(seeds: Sequence[np.ndarray], restart: int, n: int, rng: np.random.Generator) -> np.ndarray:
    """Start `restart` of a check: the seeds first, then the zero pose, then random angles from `rng`."""
    if restart < len(seeds):
        return _wrap(np.asarray(seeds[restart], dtype=float))
    return np.zeros(n) if restart == len(seeds) else rng.uniform(-math.pi, math.pi, n)


def _wrap(q: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi): HEBI joints are continuous, so wrapping changes no pose."""
    return (q + math.pi) % (2 * math.pi) - math.pi


@dataclass
class _Shared:
    checker: ReachChecker | None = None
    pid: int = -1


_shared = _Shared()


def default_checker() -> ReachChecker:
    """A per-process ReachChecker, created on first use in the calling process."""
    if _shared.checker is None or _shared.pid != os.getpid():
        _shared.checker = ReachChecker()
        _shared.pid = os.getpid()
    return _shared.checker
