"""A topology as a numpy kinematic chain: tool frame and analytic Jacobians for numerical IK and fits.

The chain uses the same transforms as `armforge.kinematics` (a link is Trans(e, 0, 0.02) Rx(t)
Trans(0, 0, 0.02); an actuator is Trans(0, 0, offset) Rz(q)), compiled once per topology so that a
tool position costs a few matrix-vector products. Its variables are x = (joint angles rad..., then
(extension m, twist rad) per free link); `fix_links` freezes the links at their own values, leaving
the joint angles. Used by the link fit (armforge/designers/link_fit.py) and by the reach check's
orientation stage (armforge/reach/orientation.py); never the judge of a reach (PyBullet's FK is).
`levenberg_marquardt` is the bounded solver both use. Their hot path is `Chain.compiled`: `pose_floats` and
`jacobian_floats` as generated straight-line Python, the same numbers (`CompiledPose`).
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from armforge.arrangement import Arrangement
from armforge.catalog import LINK_OFFSET_M
from armforge.kinematics import output_origin, pose


def link_matrix(extension_m: float, twist_rad: float) -> np.ndarray:
    """4x4 output frame of an X5 link in its input frame."""
    c, s = math.cos(twist_rad), math.sin(twist_rad)
    return np.array([[1.0, 0.0, 0.0, extension_m],
                     [0.0, c, -s, -s * LINK_OFFSET_M],
                     [0.0, s, c, LINK_OFFSET_M * (1.0 + c)],
                     [0.0, 0.0, 0.0, 1.0]])


_LINK, _JOINT, _FIXED = 0, 1, 2


def _turn(rot: np.ndarray, i: int, j: int, c: float, s: float) -> None:
    """Rotate frame `rot` in place about its third axis: columns (i, j) = (0, 1) is Rz, (1, 2) is Rx.

    Column-wise, because `rot[:, i:j+1] @ [[c, -s], [s, c]]` builds two small arrays per call.
    """
    a, b = rot[:, i].copy(), rot[:, j]
    rot[:, i] = c * a + s * b
    rot[:, j] = c * b - s * a


class Chain:
    """The topology as fixed transforms, joints and free links, for fast tool frames.

    `ops` lists each module as ("link", None) | ("joint", output pose) | ("fixed", output pose);
    `_steps` is what `tip` runs: the same chain with each fixed transform folded into the step after
    it (a joint's pose, or the next fixed one), as (kind, rotation, translation) with no slicing left.
    """

    def __init__(self, topology: Arrangement) -> None:
        self.ops: list[tuple[str, np.ndarray | None]] = []
        self.start_links: list[tuple[float, float]] = []
        for module, slot in zip(topology.modules, topology.slots, strict=True):
            if module.group == "link":
                values = slot.values if module.variables else (module.extension_m, module.twist_rad)
                self.start_links.append((float(values[0]), float(values[1])))
                self.ops.append(("link", None))
            elif module.is_actuator:
                self.ops.append(("joint", pose(*output_origin(module))))
            else:
                self.ops.append(("fixed", pose(*output_origin(module))))
        self.n_joints = sum(1 for kind, _ in self.ops if kind == "joint")
        self.n_links = len(self.start_links)
        self._compile()

    def fix_links(self) -> None:
        """Freeze every link at its own values: only the joint angles stay free."""
        links = iter(self.start_links)
        self.ops = [("fixed", link_matrix(*next(links))) if kind == "link" else (kind, m) for kind, m in self.ops]
        self.start_links, self.n_links = [], 0
        self._compile()

    def _compile(self) -> None:
        steps: list[tuple[int, np.ndarray, np.ndarray]] = []
        pending: np.ndarray | None = None  # fixed transforms not yet folded into a step
        for kind, matrix in self.ops:
            if kind == "link":
                if pending is not None:
                    steps.append((_FIXED, pending[:3, :3].copy(), pending[:3, 3].copy()))
                    pending = None
                steps.append((_LINK, np.eye(3), np.zeros(3)))
                continue
            assert matrix is not None
            matrix = matrix if pending is None else pending @ matrix
            if kind == "fixed":
                pending = matrix
            else:
                steps.append((_JOINT, matrix[:3, :3].copy(), matrix[:3, 3].copy()))
                pending = None
        if pending is not None:
            steps.append((_FIXED, pending[:3, :3].copy(), pending[:3, 3].copy()))
        self._steps = steps
        self._fast_steps = [(kind, tuple(float(v) for v in r.ravel()), tuple(float(v) for v in p))
                            for kind, r, p in steps]
        self._compiled: dict[tuple[int, ...], CompiledPose] = {}
        self._rows: dict[tuple[object, ...], Callable[[Sequence[float]], Any]] = {}  # generated per goal or layout

    def compiled(self, columns: tuple[int, ...] = ()) -> CompiledPose:
        """`pose_floats` and `jacobian_floats` of this chain as generated straight-line Python (`CompiledPose`),
        with the Jacobian's axis rows for the tool-frame `columns`; made once per chain and columns."""
        found = self._compiled.get(columns)
        if found is None:
            found = self._compiled[columns] = CompiledPose(self.n_joints, self._fast_steps, columns)
        return found

    def goal_residual(self, target: Sequence[float], columns: tuple[int, ...], wanted: Sequence[Sequence[float]],
                      scale: float, divisors: tuple[float, float] | None = None
                      ) -> Callable[[Sequence[float]], list[float]]:
        """A generated function of x giving one goal's residual rows: the tool position minus `target` (3, m),
        then for each tool-frame column c in `columns` (that column of the rotation minus its `wanted`
        direction) times `scale` (the task fit's rows); with `divisors` (m, rad) the position rows divided by
        the first and the axis rows by the second instead (the orientation stage's). The numbers of `pose`
        followed by those operations."""
        key = ("residual", tuple(target), columns, tuple(tuple(w) for w in wanted), scale, divisors)
        found = self._rows.get(key)
        if found is None:
            shape, constants = _shape(self._fast_steps)
            last = divisors if divisors is not None else (scale,)
            found = _factory(self.n_joints, shape, columns, False, None, True, divisors is not None)(
                *constants, *target, *(v for w in wanted for v in w), *last)
            self._rows[key] = found
        return found

    def jacobian_rows(self, columns: tuple[int, ...], before: int, after: int, scale: float,
                      divisors: tuple[float, float] | None = None) -> Callable[[Sequence[float]], list[list[float]]]:
        """A generated function of x (as `CompiledPose.pose_jacobian`) giving only the Jacobian's rows, each as a
        wider row: `before` zeros, the joint angles' columns, `after` zeros, the links' columns; the axis rows
        (those after the first 3) multiplied by `scale`. The rows of one goal in the task fit's Jacobian, whose
        joint angles are one goal's among several (the same numbers as laying out `pose_jacobian`'s rows). With
        `divisors` (m, rad) the position rows are divided by the first and the axis rows by the second instead
        (the orientation stage's rows)."""
        key = (columns, before, after, scale, divisors)
        found = self._rows.get(key)
        if found is None:
            shape, constants = _shape(self._fast_steps)
            last = divisors if divisors is not None else (scale,)
            found = _factory(self.n_joints, shape, columns, True, (before, after), False, divisors is not None)(
                *constants, *last)
            self._rows[key] = found
        return found

    def tip(self, x: np.ndarray) -> np.ndarray:
        """Tool position (3,) in m for x = (joint angles rad..., then (extension m, twist rad) per link)."""
        return self.frame(x)[0]

    def frame(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tool position (3,) m and rotation (3, 3) (columns: the tool frame's axes in the world) for x."""
        rot = np.eye(3)
        pos = np.zeros(3)
        joint, column = 0, self.n_joints
        for kind, r, p in self._steps:
            if kind == _LINK:
                e, t = x[column], x[column + 1]
                column += 2
                c, s = math.cos(t), math.sin(t)
                pos = pos + rot @ np.array([e, -s * LINK_OFFSET_M, LINK_OFFSET_M * (1.0 + c)])
                _turn(rot, 1, 2, c, s)  # Rx(t)
                continue
            pos = pos + rot @ p
            rot = rot @ r
            if kind == _JOINT:
                c, s = math.cos(x[joint]), math.sin(x[joint])
                joint += 1
                _turn(rot, 0, 1, c, s)  # Rz(q)
        return pos, rot

    def pose_floats(self, x: np.ndarray | list[float], *, jacobian: bool = False) -> tuple[
            list[float], list[float], list[tuple[int, list[float], list[float]]]]:
        """(tool position [x, y, z] m, rotation as 9 floats row-major, the chain's turns) in plain Python floats.

        The same chain as `frame`, computed without numpy (a 3 x 3 product in numpy costs more in call
        overhead than in arithmetic): the fast path of the task fit and the orientation stage, which call
        it thousands of times per design, and of the single-goal link fit (since 2026-12-16: its last digits
        differ from `frame`'s, another summation order, which moved fitted links by under 1 um and F by
        under 1e-9 on 60 validation goals, the same arms and IK calls, for ~30 % less CPU per design). With
        `jacobian`, the turns are (column of x, unit axis, pivot point) of every rotation and, for a link's
        extension, (column, its direction, None); `jacobian_floats` turns them into Jacobians.
        """
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
        px = py = pz = 0.0
        joint, column = 0, self.n_joints
        turns: list[tuple[int, list[float], list[float]]] = []
        offset = LINK_OFFSET_M
        for kind, r, p in self._fast_steps:
            if kind == _LINK:
                e, t = float(x[column]), float(x[column + 1])
                c, s = math.cos(t), math.sin(t)
                ly, lz = -s * offset, offset * (1.0 + c)
                if jacobian:
                    turns.append((-column - 1, [r00, r10, r20], []))  # extension: along the link's x axis
                    dy, dz = -c * offset, -s * offset
                    turns.append((-column - 2, [r01 * dy + r02 * dz, r11 * dy + r12 * dz, r21 * dy + r22 * dz], []))
                px += r00 * e + r01 * ly + r02 * lz
                py += r10 * e + r11 * ly + r12 * lz
                pz += r20 * e + r21 * ly + r22 * lz
                if jacobian:
                    turns.append((column + 1, [r00, r10, r20], [px, py, pz]))
                column += 2
                # Rx(t): columns 1 and 2 turn
                r01, r02 = c * r01 + s * r02, c * r02 - s * r01
                r11, r12 = c * r11 + s * r12, c * r12 - s * r11
                r21, r22 = c * r21 + s * r22, c * r22 - s * r21
                continue
            a00, a01, a02, a10, a11, a12, a20, a21, a22 = r
            px += r00 * p[0] + r01 * p[1] + r02 * p[2]
            py += r10 * p[0] + r11 * p[1] + r12 * p[2]
            pz += r20 * p[0] + r21 * p[1] + r22 * p[2]
            r00, r01, r02 = r00 * a00 + r01 * a10 + r02 * a20, r00 * a01 + r01 * a11 + r02 * a21, \
                r00 * a02 + r01 * a12 + r02 * a22
            r10, r11, r12 = r10 * a00 + r11 * a10 + r12 * a20, r10 * a01 + r11 * a11 + r12 * a21, \
                r10 * a02 + r11 * a12 + r12 * a22
            r20, r21, r22 = r20 * a00 + r21 * a10 + r22 * a20, r20 * a01 + r21 * a11 + r22 * a21, \
                r20 * a02 + r21 * a12 + r22 * a22
            if kind == _JOINT:
                if jacobian:
                    turns.append((joint, [r02, r12, r22], [px, py, pz]))
                q = float(x[joint])
                c, s = math.cos(q), math.sin(q)
                joint += 1
                # Rz(q): columns 0 and 1 turn
                r00, r01 = c * r00 + s * r01, c * r01 - s * r00
                r10, r11 = c * r10 + s * r11, c * r11 - s * r10
                r20, r21 = c * r20 + s * r21, c * r21 - s * r20
        return [px, py, pz], [r00, r01, r02, r10, r11, r12, r20, r21, r22], turns

    @staticmethod
    def jacobian_floats(width: int, position: list[float], rotation: list[float],
                        turns: list[tuple[int, list[float], list[float]]], columns: tuple[int, ...] = ()
                        ) -> list[list[float]]:
        """Rows of d(tool position) / dx (3 rows) and, for each tool-frame column c in `columns`, of
        d(that axis) / dx (3 rows each): a rotation about axis w turns a point about its pivot
        (w x (point - pivot)) and a direction v to w x v; a link's extension and twist also move the
        point along the directions `pose_floats` recorded."""
        rows = [[0.0] * width for _ in range(3 + 3 * len(columns))]
        vectors = [[rotation[c], rotation[3 + c], rotation[6 + c]] for c in columns]
        for column, w, pivot in turns:
            if not pivot:  # a straight move of the point: (-column - 1) encodes the column
                k = -column - 1
                rows[0][k] += w[0]
                rows[1][k] += w[1]
                rows[2][k] += w[2]
                continue
            ax, ay, az = position[0] - pivot[0], position[1] - pivot[1], position[2] - pivot[2]
            rows[0][column] += w[1] * az - w[2] * ay
            rows[1][column] += w[2] * ax - w[0] * az
            rows[2][column] += w[0] * ay - w[1] * ax
            for i, v in enumerate(vectors):
                base = 3 + 3 * i
                rows[base][column] += w[1] * v[2] - w[2] * v[1]
                rows[base + 1][column] += w[2] * v[0] - w[0] * v[2]
                rows[base + 2][column] += w[0] * v[1] - w[1] * v[0]
        return rows

    def heights(self, x: np.ndarray) -> tuple[list[float], list[list[float]]]:
        """(z m of every frame origin the joints or links move, each one's gradient over x) for x (as `tip`).

        The frames after each step, from the first that moves, to the tool: where the arm meets the floor
        first (a module's geometry lies around them). The poses as in `frame`; the gradients are the z rows of
        the origins' Jacobians (as `frame_and_jacobian`'s), in plain floats."""
        rot = np.eye(3)
        pos = np.zeros(3)
        joint, column = 0, self.n_joints
        width = len(x)
        moves: list[tuple[int, float]] = []  # (column, dz) of each straight move of the links so far
        turns: list[tuple[int, list[float], list[float]]] = []  # (column, axis, pivot) of each rotation so far
        heights: list[float] = []
        rows: list[list[float]] = []
        for kind, r, p in self._steps:
            if kind == _LINK:
                e, t = x[column], x[column + 1]
                c, s = math.cos(t), math.sin(t)
                moves.append((column, float(rot[2, 0])))
                moves.append((column + 1, float((rot @ np.array([0.0, -c * LINK_OFFSET_M, -s * LINK_OFFSET_M]))[2])))
                pos = pos + rot @ np.array([e, -s * LINK_OFFSET_M, LINK_OFFSET_M * (1.0 + c)])
                turns.append((column + 1, rot[:, 0].tolist(), pos.tolist()))
                column += 2
                _turn(rot, 1, 2, c, s)
            else:
                pos = pos + rot @ p
                rot = rot @ r
                if kind == _JOINT:
                    turns.append((joint, rot[:, 2].tolist(), pos.tolist()))
                    c, s = math.cos(x[joint]), math.sin(x[joint])
                    joint += 1
                    _turn(rot, 0, 1, c, s)
            px, py, pz = pos.tolist()
            row = [0.0] * width
            for col, dz in moves:
                row[col] += dz
            moved = bool(moves)  # a link's extension moves every origin after it
            for col, (ax, ay, az), (ox, oy, oz) in turns:
                dx, dy, dzz = px - ox, py - oy, pz - oz
                row[col] += ax * dy - ay * dx
                moved = moved or ay * dzz - az * dy != 0.0 or az * dx - ax * dzz != 0.0 or ax * dy - ay * dx != 0.0
            if moved:
                heights.append(pz)
                rows.append(row)
        return heights, rows

    def tip_and_jacobian(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tool position (3,) m and its analytic Jacobian (3, len(x)) with respect to x (same layout as `tip`)."""
        pos, _, jac, _ = self.frame_and_jacobian(x, angular=False)
        return pos, jac

    def frame_and_jacobian(self, x: np.ndarray, *, angular: bool = True
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(tool position (3,) m, rotation (3, 3), position Jacobian (3, len(x)), angular Jacobian (3, len(x))).

        A joint turns everything after it about its z axis through its origin: d tip / dq = z x (tip - o),
        and the tool frame turns at unit rate about z (the angular Jacobian's column is z). A link's
        extension moves it along the x axis before the link (no turn); its twist moves the link's output
        (d/dt of (e, -0.02 sin t, 0.02 (1 + cos t))) and turns everything after it about that x axis.
        With `angular=False` the angular Jacobian is left zero.
        """
        rot = np.eye(3)
        pos = np.zeros(3)
        joint, column = 0, self.n_joints
        turns: list[tuple[int, np.ndarray, np.ndarray]] = []  # (column, axis, pivot) of each rotation
        jac = np.zeros((3, len(x)))
        ang = np.zeros((3, len(x)))
        for kind, r, p in self._steps:
            if kind == _LINK:
                e, t = x[column], x[column + 1]
                c, s = math.cos(t), math.sin(t)
                jac[:, column] = rot[:, 0]
                jac[:, column + 1] = rot @ np.array([0.0, -c * LINK_OFFSET_M, -s * LINK_OFFSET_M])
                pos = pos + rot @ np.array([e, -s * LINK_OFFSET_M, LINK_OFFSET_M * (1.0 + c)])
                turns.append((column + 1, rot[:, 0].copy(), pos))
                column += 2
                _turn(rot, 1, 2, c, s)  # Rx(t)
                continue
            pos = pos + rot @ p
            rot = rot @ r
            if kind == _JOINT:
                turns.append((joint, rot[:, 2].copy(), pos))
                c, s = math.cos(x[joint]), math.sin(x[joint])
                joint += 1
                _turn(rot, 0, 1, c, s)  # Rz(q)
        for column, axis, pivot in turns:
            arm = pos - pivot  # axis x arm, written out: np.cross costs ~40 us a call here
            jac[0, column] += axis[1] * arm[2] - axis[2] * arm[1]
            jac[1, column] += axis[2] * arm[0] - axis[0] * arm[2]
            jac[2, column] += axis[0] * arm[1] - axis[1] * arm[0]
            if angular:
                ang[:, column] += axis
        return pos, rot, jac, ang


_FACTORY_ENTRIES = 4096
_FACTORIES: dict[tuple[object, ...], Callable[..., Any]] = {}

Steps = list[tuple[int, tuple[float, ...], tuple[float, ...]]]
"""A chain's `_fast_steps`: (kind, rotation as 9 floats row-major, translation as 3 floats) per step."""


class CompiledPose:
    """A chain's `pose_floats` (and `jacobian_floats` for fixed tool-frame `columns`) as generated
    straight-line Python: the same floating-point operations in the same order, with every product with a
    zero of the chain's frames, or sum with such a zero, left out, a product with 1 or -1 written as the
    number itself, and products of the chain's own constants computed once per chain. The numbers are
    those of `pose_floats` / `jacobian_floats` bit for bit, except that a result that is exactly zero may
    differ in its sign (tests/core/test_reach_chain.py).

    Why generated code: the fits and the orientation stage evaluate one chain thousands of times per
    design, and in plain Python most of a pass was the loop, the unpacking of each step's 9 + 3 numbers and
    the products with the zeros and ones of the brackets' and actuators' frames. The code is generated and
    compiled once per chain shape (which constants are 0, 1, -1 or other: `exec`, as the standard library's
    dataclasses and namedtuple make functions) and given each chain's constants as closure variables.

    `pose(x)`: ([x, y, z] m, rotation as 9 floats row-major) for x = a list of floats laid out as the
    chain's variables. `pose_jacobian(x)`: the same and the Jacobian rows of `jacobian_floats` (lists).
    """

    def __init__(self, n_joints: int, steps: Steps, columns: tuple[int, ...]) -> None:
        self.columns = columns
        shape, constants = _shape(steps)
        self.pose: Callable[[Sequence[float]], tuple[list[float], list[float]]] = \
            _factory(n_joints, shape, (), False)(*constants)
        self.pose_jacobian: Callable[[Sequence[float]], tuple[list[float], list[float], list[list[float]]]] = \
            _factory(n_joints, shape, columns, True)(*constants)


def _shape(steps: Steps) -> tuple[tuple[tuple[int, str], ...], list[float]]:
    """(per step: its kind and each of its 12 constants as 'z' (zero), '1', 'm' (-1) or 'k' (other); the
    'k' constants in order)."""
    shape = []
    constants = []
    for kind, rotation, translation in steps:
        code = []
        for v in (*rotation, *translation):
            if v == 0.0:
                code.append("z")
            elif v == 1.0:
                code.append("1")
            elif v == -1.0:
                code.append("m")
            else:
                code.append("k")
                constants.append(v)
        shape.append((kind, "".join(code)))
    return tuple(shape), constants


def _factory(n_joints: int, shape: tuple[tuple[int, str], ...], columns: tuple[int, ...],
             jacobian: bool, layout: tuple[int, int] | None = None, residual: bool = False,
             divide: bool = False) -> Callable[..., Any]:
    key = (n_joints, shape, columns, jacobian, layout, residual, divide)
    found = _FACTORIES.get(key)
    if found is None:
        namespace: dict[str, Any] = {"_cos": math.cos, "_sin": math.sin}
        source = _factory_source(n_joints, shape, columns, jacobian=jacobian, layout=layout, residual=residual,
                                 divide=divide)
        exec(source, namespace)  # noqa: S102
        if len(_FACTORIES) >= _FACTORY_ENTRIES:
            _FACTORIES.clear()
        found = _FACTORIES[key] = namespace["factory"]
    return found


class _Const(str):
    """An expression of the chain's constants only: computed once per chain, in the factory."""


_Value = float | str | None
"""A value while generating code: None is a zero (of either sign), a float a literal (1, -1 or a fixed number
of the geometry), a `_Const` an expression of the chain's constants, any other str an expression of the
generated function's variables."""


def _text(v: _Value) -> str:
    if v is None:
        return "0.0"
    if isinstance(v, float):
        return f"({v!r})"
    return v


def _neg(a: _Value) -> _Value:
    if a is None:
        return None
    if isinstance(a, float):
        return -a
    return _Const(f"(-{a})") if isinstance(a, _Const) else f"(-{a})"


def _binary(a: _Value, op: str, b: _Value) -> _Value:
    if isinstance(a, float) and isinstance(b, float):
        v = a * b if op == "*" else a + b if op == "+" else a - b
        return None if v == 0.0 else v
    text = f"({_text(a)} {op} {_text(b)})"
    constant = not isinstance(a, str) or isinstance(a, _Const)
    constant = constant and (not isinstance(b, str) or isinstance(b, _Const))
    return _Const(text) if constant else text


def _mul(a: _Value, b: _Value) -> _Value:
    if a is None or b is None:
        return None
    if b == 1.0 or b == -1.0:  # IEEE products commute exactly; x * 1 is x and x * -1 is -x
        a, b = b, a
    if a == 1.0:
        return b
    if a == -1.0:
        return _neg(b)
    return _binary(a, "*", b)


def _add(a: _Value, b: _Value) -> _Value:
    if a is None:
        return b
    if b is None:
        return a
    return _binary(a, "+", b)


def _sub(a: _Value, b: _Value) -> _Value:
    if b is None:
        return a
    if a is None:
        return _neg(b)
    return _binary(a, "-", b)


def _factory_source(n_joints: int, shape: tuple[tuple[int, str], ...], columns: tuple[int, ...], *,
                    jacobian: bool, layout: tuple[int, int] | None = None, residual: bool = False,
                    divide: bool = False) -> str:
    """The source of `factory(*constants)`, which returns the generated function for one chain (see
    `CompiledPose`): statement by statement what `pose_floats` and, with `jacobian`, `jacobian_floats` compute.
    With `layout` (zeros before, after the joint angles' columns; `Chain.jacobian_rows`) the function returns
    the Jacobian's rows only, laid out so and the axis rows multiplied by `factory`'s last parameter, `scale`.
    With `residual` (no Jacobian; `Chain.goal_residual`) it returns one goal's residual rows instead of the pose.
    `divide`: the position rows divided by the parameter `dm` and the axis rows by `da`, in place of `scale`."""
    prelude: list[str] = []
    lines: list[str] = []
    count = 0

    def bind(value: _Value) -> _Value:
        nonlocal count
        if isinstance(value, str) and not value.isidentifier():
            name = f"v{count}"
            count += 1
            if isinstance(value, _Const):
                prelude.append(f"    {name} = {value}")
                return _Const(name)
            lines.append(f"        {name} = {value}")
            return name
        return value

    n_links = sum(1 for kind, _ in shape if kind == _LINK)
    width = n_joints + 2 * n_links
    variables = [f"x{i}" for i in range(width)]
    parameters: list[str] = []

    def constant(code: str) -> _Value:
        if code == "z":
            return None
        if code in "1m":
            return 1.0 if code == "1" else -1.0
        name = _Const(f"k{len(parameters)}")
        parameters.append(name)
        return name

    r: list[_Value] = [1.0, None, None, None, 1.0, None, None, None, 1.0]
    p: list[_Value] = [None, None, None]
    turns: list[tuple[int, list[_Value], list[_Value] | None]] = []
    joint, column = 0, n_joints
    offset = LINK_OFFSET_M
    for kind, codes in shape:
        if kind == _LINK:
            e, twist = variables[column], variables[column + 1]
            c, s = f"c{column}", f"s{column}"
            lines.append(f"        {c} = _cos({twist})")
            lines.append(f"        {s} = _sin({twist})")
            ly, lz = bind(_mul(_neg(s), offset)), bind(_mul(offset, _add(1.0, c)))
            if jacobian:
                turns.append((column, [r[0], r[3], r[6]], None))  # the extension moves the point along x
                dy, dz = bind(_mul(_neg(c), offset)), bind(_mul(_neg(s), offset))
                turns.append((column + 1, [bind(_add(_mul(r[3 * i + 1], dy), _mul(r[3 * i + 2], dz)))
                                           for i in range(3)], None))
            p = [bind(_add(p[i], _add(_add(_mul(r[3 * i], e), _mul(r[3 * i + 1], ly)), _mul(r[3 * i + 2], lz))))
                 for i in range(3)]
            if jacobian:
                turns.append((column + 1, [r[0], r[3], r[6]], list(p)))
            column += 2
            for i in range(3):  # Rx(t)
                r1, r2 = r[3 * i + 1], r[3 * i + 2]
                r[3 * i + 1] = bind(_add(_mul(c, r1), _mul(s, r2)))
                r[3 * i + 2] = bind(_sub(_mul(c, r2), _mul(s, r1)))
            continue
        values = [constant(code) for code in codes]
        a, t = values[:9], values[9:]
        p = [bind(_add(p[i], _add(_add(_mul(r[3 * i], t[0]), _mul(r[3 * i + 1], t[1])), _mul(r[3 * i + 2], t[2]))))
             for i in range(3)]
        r = [bind(_add(_add(_mul(r[3 * i], a[j]), _mul(r[3 * i + 1], a[3 + j])), _mul(r[3 * i + 2], a[6 + j])))
             for i in range(3) for j in range(3)]
        if kind == _JOINT:
            if jacobian:
                turns.append((joint, [r[2], r[5], r[8]], list(p)))
            c, s = f"cq{joint}", f"sq{joint}"
            lines.append(f"        {c} = _cos({variables[joint]})")
            lines.append(f"        {s} = _sin({variables[joint]})")
            joint += 1
            for i in range(3):  # Rz(q)
                r0, r1 = r[3 * i], r[3 * i + 1]
                r[3 * i] = bind(_add(_mul(c, r0), _mul(s, r1)))
                r[3 * i + 1] = bind(_sub(_mul(c, r1), _mul(s, r0)))
    result = f"[{', '.join(_text(v) for v in p)}], [{', '.join(_text(v) for v in r)}]"
    if residual:  # one goal's residual rows: position error, then axis errors (times scale, or both divided)
        parameters += ["t0", "t1", "t2"] + [f"w{k}{i}" for k in range(len(columns)) for i in range(3)]
        parameters += ["dm", "da"] if divide else ["scale"]
        position = " / dm)" if divide else ")"
        axis = " / da)" if divide else " * scale)"
        entries = [f"(({_text(p[i])} - t{i}){position}" for i in range(3)]
        entries += [f"(({_text(r[3 * i + c])} - w{k}{i}){axis}" for k, c in enumerate(columns) for i in range(3)]
        result = "[" + ", ".join(entries) + "]"
    if jacobian:
        rows: list[list[_Value]] = [[None] * width for _ in range(3 + 3 * len(columns))]
        vectors = [[r[c], r[3 + c], r[6 + c]] for c in columns]
        for col, w, pivot in turns:
            if pivot is None:  # a straight move of the point
                for i in range(3):
                    rows[i][col] = bind(_add(rows[i][col], w[i]))
                continue
            ax, ay, az = (bind(_sub(p[i], pivot[i])) for i in range(3))
            rows[0][col] = bind(_add(rows[0][col], _sub(_mul(w[1], az), _mul(w[2], ay))))
            rows[1][col] = bind(_add(rows[1][col], _sub(_mul(w[2], ax), _mul(w[0], az))))
            rows[2][col] = bind(_add(rows[2][col], _sub(_mul(w[0], ay), _mul(w[1], ax))))
            for k, v in enumerate(vectors):
                base = 3 + 3 * k
                rows[base][col] = bind(_add(rows[base][col], _sub(_mul(w[1], v[2]), _mul(w[2], v[1]))))
                rows[base + 1][col] = bind(_add(rows[base + 1][col], _sub(_mul(w[2], v[0]), _mul(w[0], v[2]))))
                rows[base + 2][col] = bind(_add(rows[base + 2][col], _sub(_mul(w[0], v[1]), _mul(w[1], v[0]))))
        if layout is None:
            result += ", [" + ", ".join(f"[{', '.join(_text(v) for v in row)}]" for row in rows) + "]"
        else:
            parameters += ["dm", "da"] if divide else ["scale"]
            before, after = ["0.0"] * layout[0], ["0.0"] * layout[1]
            laid = []
            for i, row in enumerate(rows):
                if divide:
                    texts = [_text(v) if v is None else f"({_text(v)} / {'dm' if i < 3 else 'da'})" for v in row]
                else:
                    texts = [_text(v) if i < 3 or v is None else f"({_text(v)} * scale)" for v in row]
                laid.append(f"[{', '.join([*before, *texts[:n_joints], *after, *texts[n_joints:]])}]")
            result = "[" + ", ".join(laid) + "]"
    unpack = [f"        {', '.join(variables)}, = x"] if variables else []
    return "\n".join([f"def factory({', '.join(parameters)}):", *prelude, "    def chain(x):", *unpack, *lines,
                      f"        return {result}", "    return chain"]) + "\n"


SMALL_SYSTEM = 64
"""`spd_solve` substitutes in plain Python up to this size and hands larger systems to LAPACK's LU."""


def _lapack_cholesky() -> Callable[[np.ndarray], np.ndarray]:
    """`np.linalg.cholesky` for a float64 (n, n) array: numpy's own LAPACK gufunc called without the wrapper's
    Python checks (about half of its ~5 us on the fits' 12 x 12 systems), where this numpy has it (1.x: the
    error hook passed as `extobj`), checked once against `np.linalg.cholesky`; else that function itself."""
    try:
        linalg = importlib.import_module("numpy.linalg.linalg")
        extobj = linalg.get_linalg_error_extobj(linalg._raise_linalgerror_nonposdef)
        gufunc = importlib.import_module("numpy.linalg._umath_linalg").cholesky_lo

        def cholesky(a: np.ndarray) -> np.ndarray:
            return gufunc(a, signature="d->d", extobj=extobj)  # type: ignore[no-any-return]

        probe = np.array([[4.0, 2.0, 0.4], [2.0, 3.0, 0.1], [0.4, 0.1, 2.0]])
        if not np.array_equal(cholesky(probe), np.linalg.cholesky(probe)):
            return np.linalg.cholesky
        try:
            cholesky(np.array([[1.0, 2.0], [2.0, 1.0]]))
        except np.linalg.LinAlgError:
            return cholesky  # it refuses what is not positive definite, as np.linalg.cholesky does
    except (ImportError, AttributeError, TypeError, ValueError):
        pass
    return np.linalg.cholesky


_cholesky = _lapack_cholesky()


def spd_solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x with a x = b for a symmetric positive definite `a` (n, n): numpy's Cholesky factor, then forward and
    back substitution in plain Python.

    Why not `np.linalg.solve`: OpenBLAS threads its LU even for small systems, and in a process that also
    runs torch that costs up to 1000x (measured, 13 unknowns: 3.3 ms against 3.4 us for the Cholesky
    factor), while the damped normal equations of the task fit and the orientation stage are 4 to 40
    unknowns, solved thousands of times per design.
    """
    n = len(b)
    if n > SMALL_SYSTEM:
        return np.linalg.solve(a, b)
    try:
        lower = _cholesky(a).tolist()
    except np.linalg.LinAlgError:
        return np.linalg.solve(a, b)  # not positive definite after all: let LAPACK decide
    rhs = b.tolist()
    y = [0.0] * n
    for i in range(n):
        row = lower[i]
        total = rhs[i]
        for k in range(i):
            total -= row[k] * y[k]
        y[i] = total / row[i]
    x = [0.0] * n
    for i in range(n - 1, -1, -1):
        total = y[i]
        for k in range(i + 1, n):
            total -= lower[k][i] * x[k]
        x[i] = total / lower[i][i]
    return np.array(x)


def levenberg_marquardt(residual: Callable[[np.ndarray], np.ndarray], x0: np.ndarray, low: np.ndarray,
                        high: np.ndarray, max_evaluations: int, stop: float,
                        jacobian: Callable[[np.ndarray], np.ndarray] | None = None,
                        solve: Callable[[np.ndarray, np.ndarray], np.ndarray] = np.linalg.solve) -> np.ndarray:
    """x within [low, high] that (locally) minimises |residual(x)|^2; stops at `max_evaluations` calls
    or once |residual| <= `stop`.

    `jacobian(x)`: the analytic Jacobian of the residual (one evaluation); forward differences
    (len(x) evaluations) when omitted. `solve`: the linear solver of the damped normal equations
    (the fits and the orientation stage pass `spd_solve`; numpy's LU is the default).
    """
    x = x0.copy()
    r = residual(x)
    cost = float(r @ r)
    damping = 1e-3
    used = 1
    step = 1e-6
    n = len(x)
    jac_cost = 1 if jacobian is not None else n
    while used + jac_cost + 1 <= max_evaluations and math.sqrt(cost) > stop:
        if jacobian is not None:
            jac = jacobian(x)
        else:
            jac = np.empty((len(r), n))
            for i in range(n):
                xi = x.copy()
                xi[i] += step
                jac[:, i] = (residual(xi) - r) / step
        used += jac_cost
        jtj, jtr = jac.T @ jac, jac.T @ r
        scale = np.zeros((n, n))  # the diagonal of jtj (+ 1e-9), as np.diag(np.diag(jtj) + 1e-9) but cheaper
        scale.flat[::n + 1] = jtj.flat[::n + 1] + 1e-9
        while used < max_evaluations:
            trial = np.minimum(np.maximum(x - solve(jtj + damping * scale, jtr), low), high)
            r_trial = residual(trial)
            used += 1
            trial_cost = float(r_trial @ r_trial)
            if trial_cost < cost:
                x, r, cost = trial, r_trial, trial_cost
                damping = max(damping / 3.0, 1e-7)
                break
            damping *= 4.0
            if damping > 1e6:
                return x
    return x
