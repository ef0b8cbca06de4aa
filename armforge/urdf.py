"""URDF text for an arrangement: a pure, deterministic function (same arrangement, byte-identical text).

Layout: `base_link` (massless mount) -> one URDF link per module, named `slot{i}_{module}` with its
frame at the module's input -> `end_effector` (massless tool frame). An actuator's output is a
revolute joint `slot{i}_{module}_joint` about z; every other connection is a fixed joint. Inertials
carry the catalog's mass and centre of mass of each module (in its input frame, as HEBI's model has
them: an actuator's housing sits before its joint), so the URDF's masses add up to M(A) exactly and
static gravity torques computed from it equal HEBI's. Inertia tensors are estimates (a solid box around
the module's shapes): they do not enter static torques.

`urdf_file` is the one place a URDF is written to disk (content-addressed, for PyBullet's `loadURDF`,
which takes file names only and caches them by path).
"""

from __future__ import annotations

import hashlib
import math
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from xml.sax.saxutils import quoteattr

from armforge.arrangement import Arrangement
from armforge.catalog import LINK_OFFSET_M, Module
from armforge.kinematics import output_origin

COLOURS: dict[str, tuple[float, float, float, float]] = {
    "actuator": (0.80, 0.15, 0.15, 1.0),
    "bracket": (0.55, 0.57, 0.60, 1.0),
    "link": (0.20, 0.45, 0.80, 1.0),
    "end_effector": (0.95, 0.70, 0.10, 1.0),
}
"""RGBA per module group; the renderer and the frontend (through GET /meta) use the same colours."""
GOAL_RGBA = (0.10, 0.72, 0.30, 1.0)
"""The goal marker's colour in pictures and in the frontend's legend (green: no module group uses it)."""

END_EFFECTOR_LINK = "end_effector"
BASE_LINK = "base_link"


def number_text(x: float) -> str:
    """A number as URDF and HRDF write it: rounded to 1e-9, at most 9 significant digits, "0" for zero."""
    value = round(float(x), 9)
    return "0" if value == 0 else f"{value:.9g}"


def vector_text(values: Sequence[float]) -> str:
    """Numbers separated by spaces, each as `number_text` writes it."""
    return " ".join(number_text(v) for v in values)


def link_name(position: int, module: Module) -> str:
    """URDF link name of the module at a slot."""
    return f"slot{position}_{module.name}"


def joint_name(position: int, module: Module) -> str:
    """URDF joint name of the actuator at a slot (the joint at its output)."""
    return f"slot{position}_{module.name}_joint"


def joint_names(arrangement: Arrangement) -> list[str]:
    """Names of the revolute joints, in arrangement order."""
    return [joint_name(i, m) for i, m in enumerate(arrangement.modules) if m.is_actuator]


Shape = tuple[str, tuple[float, ...], tuple[float, float, float], tuple[float, float, float]]
"""(kind 'box' | 'cylinder', size or (radius, length), xyz, rpy) of one visual/collision primitive."""


def module_shapes(module: Module, values: Sequence[float]) -> list[Shape]:
    """Primitive geometry of a module in its input frame: its URDF visual and collision shapes."""
    if module.group == "actuator":
        h = max(module.output_offset_m, 0.01)
        return [("cylinder", (module.radius_m, h), (0.0, 0.0, h / 2), (0.0, 0.0, 0.0))]
    if module.group == "link":
        (ext, _, _), _ = output_origin(module, values)
        tube = max(ext, 0.005)
        return [
            ("box", (0.04, 0.04, 0.04), (0.0, 0.0, LINK_OFFSET_M), (0.0, 0.0, 0.0)),
            ("cylinder", (0.0125, tube), (ext / 2, 0.0, LINK_OFFSET_M), (0.0, math.pi / 2, 0.0)),
            ("box", (0.04, 0.04, 0.04), (ext, 0.0, LINK_OFFSET_M), (0.0, 0.0, 0.0)),
        ]
    if module.group == "bracket":
        dx, dy, dz = module.output_xyz_m
        return [
            ("box", (abs(dx) + 0.06, abs(dy) + 0.02, 0.008), (dx / 2, dy / 2, 0.004), (0.0, 0.0, 0.0)),
            ("box", (0.06, 0.008, abs(dz) + 0.03), (dx, dy, dz / 2 + 0.004), (0.0, 0.0, 0.0)),
        ]
    # end-effector: a palm and two fingers reaching to the tool point
    tip = module.output_xyz_m[2] or 0.08
    return [
        ("box", (0.06, 0.05, tip * 0.45), (0.0, 0.0, tip * 0.225), (0.0, 0.0, 0.0)),
        ("box", (0.012, 0.03, tip * 0.55), (0.018, 0.0, tip * 0.725), (0.0, 0.0, 0.0)),
        ("box", (0.012, 0.03, tip * 0.55), (-0.018, 0.0, tip * 0.725), (0.0, 0.0, 0.0)),
    ]


def _geometry(shape: Shape) -> str:
    kind, size, _, _ = shape
    if kind == "box":
        return f'<box size="{vector_text(size)}"/>'
    return f'<cylinder radius="{number_text(size[0])}" length="{number_text(size[1])}"/>'


def _inertial(mass: float, com: Sequence[float], shapes: list[Shape]) -> list[str]:
    # Mass at the catalog's centre of mass; inertia of a solid box spanning the shapes around it (an estimate).
    span = [max(0.02, max(abs(s[2][k] - c) for s in shapes) * 2 + 0.04) for k, c in enumerate(com)]
    ixx = mass * (span[1] ** 2 + span[2] ** 2) / 12
    iyy = mass * (span[0] ** 2 + span[2] ** 2) / 12
    izz = mass * (span[0] ** 2 + span[1] ** 2) / 12
    return [
        "    <inertial>",
        f'      <origin xyz="{vector_text(com)}" rpy="0 0 0"/>',
        f'      <mass value="{number_text(mass)}"/>',
        f'      <inertia ixx="{number_text(ixx)}" ixy="0" ixz="0" iyy="{number_text(iyy)}" iyz="0" '
        f'izz="{number_text(izz)}"/>',
        "    </inertial>",
    ]


def _massless_link(name: str) -> list[str]:
    return [
        f"  <link name={quoteattr(name)}>",
        "    <inertial>",
        '      <origin xyz="0 0 0" rpy="0 0 0"/>',
        '      <mass value="0"/>',
        '      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>',
        "    </inertial>",
        "  </link>",
    ]


def to_urdf(arrangement: Arrangement, robot_name: str = "armforge_arm", *, visuals: bool = True) -> str:
    """The URDF text of an arrangement. Deterministic: names and numbers come from the model only.

    `visuals=False` leaves out the materials and `<visual>` elements: the same links, joints, inertials and
    collision shapes, which is all a physics engine uses (the reach check loads this text: PyBullet parses
    it in about 60 % of the time).
    """
    lines = ['<?xml version="1.0"?>', f"<robot name={quoteattr(robot_name)}>"]
    if visuals:
        for group, rgba in COLOURS.items():
            lines.append(f'  <material name="{group}"><color rgba="{vector_text(rgba)}"/></material>')
    lines += _massless_link(BASE_LINK)
    parent = BASE_LINK
    parent_origin: tuple[Sequence[float], Sequence[float]] = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    parent_joint: tuple[str, Module] | None = None
    for position, (module, slot) in enumerate(zip(arrangement.modules, arrangement.slots, strict=True)):
        child = link_name(position, module)
        lines += _joint(parent, child, parent_origin, parent_joint)
        shapes = module_shapes(module, slot.values)
        lines.append(f"  <link name={quoteattr(child)}>")
        lines += _inertial(module.mass_for(slot.values), module.com_for(slot.values), shapes)
        for tag in ("visual", "collision") if visuals else ("collision",):
            for shape in shapes:
                lines.append(f"    <{tag}>")
                lines.append(f'      <origin xyz="{vector_text(shape[2])}" rpy="{vector_text(shape[3])}"/>')
                lines.append(f"      <geometry>{_geometry(shape)}</geometry>")
                if tag == "visual":
                    lines.append(f'      <material name="{module.group}"/>')
                lines.append(f"    </{tag}>")
        lines.append("  </link>")
        parent = child
        parent_origin = output_origin(module, slot.values)
        parent_joint = (joint_name(position, module), module) if module.is_actuator else None
    lines += _joint(parent, END_EFFECTOR_LINK, parent_origin, parent_joint)
    lines += _massless_link(END_EFFECTOR_LINK)
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def _joint(parent: str, child: str, origin: tuple[Sequence[float], Sequence[float]],
           revolute: tuple[str, Module] | None) -> list[str]:
    xyz, rpy = origin
    if revolute is None:
        head = f'  <joint name={quoteattr(f"{parent}_to_{child}")} type="fixed">'
        extra: list[str] = []
    else:
        name, actuator = revolute
        head = f'  <joint name={quoteattr(name)} type="revolute">'
        effort = number_text(actuator.peak_torque_nm or 1.0)
        limits = f'lower="{number_text(-math.pi)}" upper="{number_text(math.pi)}" effort="{effort}" velocity="3"'
        extra = ['    <axis xyz="0 0 1"/>', f"    <limit {limits}/>"]
    return [
        head,
        f"    <parent link={quoteattr(parent)}/>",
        f"    <child link={quoteattr(child)}/>",
        f'    <origin xyz="{vector_text(xyz)}" rpy="{vector_text(rpy)}"/>',
        *extra,
        "  </joint>",
    ]


def urdf_file(urdf: str, directory: str | Path | None = None) -> Path:
    """The path of a file holding `urdf`, named by its content's sha256 and written once (atomically).

    PyBullet caches URDF files by path, so rewriting one path with another arm would load the old
    model; a content-addressed name cannot go stale. `directory` defaults to <tmp>/armforge-urdf.
    """
    folder = Path(directory) if directory is not None else Path(tempfile.gettempdir()) / "armforge-urdf"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{hashlib.sha256(urdf.encode()).hexdigest()[:24]}.urdf"
    if not path.exists():
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(urdf, encoding="utf-8")
        os.replace(tmp, path)
    return path
