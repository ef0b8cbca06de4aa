"""The same scene drawn by PyBullet's TinyRenderer: pure CPU, no GL at all (the last fallback backend).

Colours, the floor grid, the goals, obstacles and tool axes match the MuJoCo scene (`scene.py`); the view
is chosen and framed by the same maths (`camera.py`) on the links' frames and bounding boxes over every
pose, taking the best candidate without the MuJoCo backend's visibility pick. TinyRenderer has no
transparency, so translucency is composited here, at the MuJoCo scene's opacities: where a picture has
translucent things (ghost poses, required axes, obstacles), a first pass draws it without them, a
second with them drawn opaque, and wherever the second pass's segmentation shows one of them in front,
its colour is blended over the first pass. Only the nearest translucent layer is blended (two ghosts
overlapping look like one) and translucent things cast no shadow. Goal balls stay opaque, as before,
so a one-goal picture is still one full pass (plus the small picking passes).
"""

from __future__ import annotations

import atexit
import math
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from armforge.render.backends import close, here
from armforge.render.camera import Camera, frame_camera, pick_view, view_azimuth_deg, view_candidates
from armforge.render.marks import BoxMark, Marks
from armforge.render.scene import (
    ACHIEVED_AXIS_LENGTH_M,
    ACHIEVED_AXIS_WIDTH_M,
    AXIS_LENGTH_M,
    AXIS_RGBA,
    GHOST_ALPHA,
    GOAL_RGBA,
    GRID_CELL_M,
    OBSTACLE_RGBA,
    PICK_SIZE,
    REQUIRED_AXIS_ALPHA,
    REQUIRED_AXIS_WIDTH_M,
    RenderInputError,
    framing,
    geom_groups,
)
from armforge.urdf import END_EFFECTOR_LINK, urdf_file


def render_tiny(urdf: str, poses: Sequence[dict[str, float]], marks: Marks, width: int, height: int, *,
                selected: int = 0) -> tuple[np.ndarray, Camera]:
    """RGB (H, W, 3) uint8 of the arm at `poses` (rad; `selected` solid, others ghosted) and the task, and its camera.

    Drawn by TinyRenderer.
    """
    import pybullet
    from pybullet_utils.bullet_client import BulletClient

    state = here()
    if state.bullet is None:
        state.bullet = BulletClient(connection_mode=pybullet.DIRECT)
        atexit.register(close)
    p = state.bullet
    p.resetSimulation()
    directory = Path(tempfile.gettempdir()) / "armforge-render"  # the floor's texture, written once
    directory.mkdir(parents=True, exist_ok=True)
    grippers = {link for link, group in geom_groups(urdf).items() if group == "end_effector"}
    order = [selected] + [i for i in range(len(poses)) if i != selected]
    # The arm's URDF lives only while PyBullet loads it, in a folder of this call's own: a service renders
    # thousands of arms, and a file shared between processes could go while another is about to load it.
    with tempfile.TemporaryDirectory(prefix="armforge-render-") as scratch:
        path = str(urdf_file(urdf, scratch))
        arms = [_load_posed(p, path, poses[i]) for i in order]
    extents = [_link_extent(p, arm) for arm in arms]
    tools = [_tool_frame(p, arm) for arm in arms]
    wanted = {(arm, link) for arm in arms for link in _links_named(p, arm, grippers)}
    # Floor: one box textured with a drawn grid image, GRID_CELL_M per cell.
    half = 2.0
    floor = p.createVisualShape(pybullet.GEOM_BOX, halfExtents=[half, half, 0.001], rgbaColor=[1, 1, 1, 1])
    floor_body = p.createMultiBody(baseVisualShapeIndex=floor, basePosition=[0, 0, -0.001])
    p.changeVisualShape(floor_body, -1, textureUniqueId=p.loadTexture(str(_grid_texture(directory, half))))
    radius = marks.tolerance_m
    translucent: dict[int, float] = {arm: GHOST_ALPHA for arm in arms[1:]}
    for goal in marks.goals:
        gx, gy, gz = goal.position_m
        stem_m = max(gz - radius, 0.002)
        stem = p.createVisualShape(pybullet.GEOM_CYLINDER, radius=0.003, length=stem_m, rgbaColor=list(GOAL_RGBA))
        spot = p.createVisualShape(pybullet.GEOM_CYLINDER, radius=0.03, length=0.002, rgbaColor=list(GOAL_RGBA))
        ball = p.createVisualShape(pybullet.GEOM_SPHERE, radius=radius, rgbaColor=list(GOAL_RGBA))
        wanted |= {(p.createMultiBody(baseVisualShapeIndex=stem, basePosition=[gx, gy, stem_m / 2]), -1),
                   (p.createMultiBody(baseVisualShapeIndex=spot, basePosition=[gx, gy, 0.002]), -1)}
        # Opaque here (a translucent ball would cost the single-goal picture a second full pass).
        wanted.add((p.createMultiBody(baseVisualShapeIndex=ball, basePosition=[gx, gy, gz]), -1))
        if goal.tool_axis is not None:
            for body in _arrow(p, np.asarray(goal.position_m), np.asarray(goal.tool_axis), AXIS_LENGTH_M,
                               REQUIRED_AXIS_WIDTH_M, GOAL_RGBA):
                translucent[body] = REQUIRED_AXIS_ALPHA
                wanted.add((body, -1))
    if marks.has_axes:
        for origin, axis in tools:
            arrow = _arrow(p, origin, axis, ACHIEVED_AXIS_LENGTH_M, ACHIEVED_AXIS_WIDTH_M, AXIS_RGBA)
            wanted |= {(body, -1) for body in arrow}
    for obstacle in marks.obstacles:
        if isinstance(obstacle, BoxMark):
            shape = p.createVisualShape(pybullet.GEOM_BOX, halfExtents=[s / 2 for s in obstacle.size_m],
                                        rgbaColor=list(OBSTACLE_RGBA[:3]) + [1.0])
        else:
            shape = p.createVisualShape(pybullet.GEOM_SPHERE, radius=obstacle.radius_m,
                                        rgbaColor=list(OBSTACLE_RGBA[:3]) + [1.0])
        translucent[p.createMultiBody(baseVisualShapeIndex=shape, basePosition=list(obstacle.center_m))] = \
            OBSTACLE_RGBA[3]

    centres, radii, points = framing(np.vstack([c for c, _, _ in extents]),
                                     np.concatenate([r for _, r, _ in extents]),
                                     np.vstack([f for _, _, f in extents]), tools, marks)
    first_goal = marks.goals[min(selected, len(marks.goals) - 1)].position_m if marks.goals else None
    cameras = [frame_camera(centres, radii, azimuth_deg=az, elevation_deg=el, aspect=width / height)
               for az, el in view_candidates(points, preferred_azimuth_deg=view_azimuth_deg(first_goal))]
    cam = cameras[0]
    if len(cameras) > 1:
        # As the MuJoCo scene does: the view that shows most grippers and goals, on small id renders.
        scores = []
        for candidate in cameras:
            seg = _draw(p, PICK_SIZE[0], PICK_SIZE[1], candidate, segmentation=True)[1]
            owners, links = seg & ((1 << 24) - 1), (seg >> 24) - 1
            scores.append(sum(int(((owners == b) & (links == k)).sum()) for b, k in wanted))
        cam = cameras[pick_view(scores)]
    if not translucent:
        return _draw(p, width, height, cam)[0], cam
    # Pass one without the translucent things (moved far below the floor: no picture, no shadow) ...
    placed = {body: p.getBasePositionAndOrientation(body) for body in translucent}
    for body, (_, turn) in placed.items():
        p.resetBasePositionAndOrientation(body, [0.0, 0.0, -100.0], turn)
    behind = _draw(p, width, height, cam)[0]
    # ... pass two with them, blended in wherever one of them is in front.
    for body, (where, turn) in placed.items():
        p.resetBasePositionAndOrientation(body, where, turn)
    covered, seg = _draw(p, width, height, cam)
    alpha = np.zeros(seg.shape, dtype=np.float32)
    owner = seg & ((1 << 24) - 1)
    for body, opacity in translucent.items():
        alpha[(owner == body) & (seg >= 0)] = opacity
    mixed = behind.astype(np.float32) * (1 - alpha[..., None]) + covered.astype(np.float32) * alpha[..., None]
    return np.clip(mixed + 0.5, 0, 255).astype(np.uint8), cam


def _draw(p: Any, width: int, height: int, cam: Camera, *, segmentation: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """RGB (H, W, 3) uint8 and the (body | (link + 1) << 24) id per pixel (H, W; -1 none) of one TinyRenderer pass."""
    import pybullet

    view = p.computeViewMatrix(cam.eye.tolist(), list(cam.lookat), [0, 0, 1])
    projection = p.computeProjectionMatrixFOV(cam.fovy_deg, width / height, 0.01, 50.0)
    flags = pybullet.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX
    _, _, rgba, _, seg = p.getCameraImage(width, height, view, projection, renderer=pybullet.ER_TINY_RENDERER,
                                          lightDirection=[0.5, -0.8, 2.0], shadow=int(not segmentation),
                                          flags=flags)
    pixels = np.reshape(np.asarray(rgba, dtype=np.uint8), (height, width, 4))[:, :, :3].copy()
    return pixels, np.reshape(np.asarray(seg, dtype=np.int64), (height, width))


def _links_named(p: Any, body: int, names: set[str]) -> list[int]:
    """Link indices of a loaded arm whose URDF link names are in `names` (-1 for the base link)."""
    links = [-1] if p.getBodyInfo(body)[0].decode() in names else []
    return links + [j for j in range(p.getNumJoints(body)) if p.getJointInfo(body, j)[12].decode() in names]


def _load_posed(p: Any, path: str, angles: dict[str, float]) -> int:
    import pybullet

    try:
        body = int(p.loadURDF(path, useFixedBase=True))
    except pybullet.error:
        raise RenderInputError("URDF does not load in PyBullet") from None
    by_name = {p.getJointInfo(body, j)[1].decode(): j for j in range(p.getNumJoints(body))}
    for name, value in angles.items():
        if name not in by_name:
            raise RenderInputError(f"joint angle names {name!r}, which is not a joint of this URDF")
        p.resetJointState(body, by_name[name], value)
    return body


def _link_extent(p: Any, body: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bounding spheres of a body's links (centres (N, 3) m, radii (N,) m) and the links' frame origins (N, 3) m."""
    centres, radii = [], []
    origins = [np.asarray(p.getBasePositionAndOrientation(body)[0])]
    for link in range(-1, p.getNumJoints(body)):
        lo, hi = (np.asarray(v) for v in p.getAABB(body, link))
        centres.append((lo + hi) / 2)
        radii.append(float(np.linalg.norm(hi - lo) / 2))
        if link >= 0:
            origins.append(np.asarray(p.getLinkState(body, link)[4]))
    return np.asarray(centres), np.asarray(radii), np.asarray(origins)


def _tool_frame(p: Any, body: int) -> tuple[np.ndarray, np.ndarray]:
    """The end_effector frame's origin (m) and z axis (unit) in the world, at the body's pose."""
    for j in range(p.getNumJoints(body)):
        if p.getJointInfo(body, j)[12].decode() == END_EFFECTOR_LINK:
            state = p.getLinkState(body, j)
            rotation = np.asarray(p.getMatrixFromQuaternion(state[5])).reshape(3, 3)
            return np.asarray(state[4]), rotation[:, 2]
    raise RenderInputError(f"the URDF has no {END_EFFECTOR_LINK!r} link")


def _arrow(p: Any, origin: np.ndarray, axis: np.ndarray, length_m: float, width_m: float,
           rgba: Sequence[float]) -> tuple[int, int]:
    """An arrow of `length_m` from `origin` (m) along the unit `axis`: a shaft and a cone head; the two body ids."""
    import pybullet

    head_m = min(0.3 * length_m, 4 * width_m)
    shaft_m = length_m - head_m
    turn = _z_to(axis)
    colour = list(rgba[:3]) + [1.0]
    shaft = p.createVisualShape(pybullet.GEOM_CYLINDER, radius=width_m / 2, length=shaft_m, rgbaColor=colour)
    shaft_body = p.createMultiBody(baseVisualShapeIndex=shaft, basePosition=list(origin + axis * shaft_m / 2),
                                   baseOrientation=turn)
    ring = [(1.0 * width_m * math.cos(a), 1.0 * width_m * math.sin(a), 0.0)
            for a in np.linspace(0, 2 * math.pi, 16, endpoint=False)]
    vertices = [*ring, (0.0, 0.0, head_m), (0.0, 0.0, 0.0)]
    apex, centre = len(ring), len(ring) + 1
    indices: list[int] = []
    for k in range(len(ring)):
        nxt = (k + 1) % len(ring)
        indices += [k, nxt, apex, nxt, k, centre]
    head = p.createVisualShape(pybullet.GEOM_MESH, vertices=vertices, indices=indices, rgbaColor=colour)
    head_body = p.createMultiBody(baseVisualShapeIndex=head, basePosition=list(origin + axis * shaft_m),
                                  baseOrientation=turn)
    return int(shaft_body), int(head_body)


def _z_to(axis: np.ndarray) -> list[float]:
    """The quaternion [x, y, z, w] turning +z onto the unit `axis`."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    cross = np.cross([0.0, 0.0, 1.0], a)
    dot = float(a[2])
    if dot < -1 + 1e-9:
        return [1.0, 0.0, 0.0, 0.0]
    q = np.array([cross[0], cross[1], cross[2], 1.0 + dot])
    return (q / np.linalg.norm(q)).tolist()


def _grid_texture(directory: Path, half_m: float) -> Path:
    """A PNG of the floor grid spanning 2 * half_m metres, for TinyRenderer (written once per directory)."""
    from PIL import Image

    # PyBullet maps a quarter of the texture across a box face (measured: cells came out 4x too big).
    cells = 4 * int(round(2 * half_m / GRID_CELL_M))
    px = 8
    path = directory / f"grid-{cells}x{px}.png"
    if not path.exists():
        grid = np.full((cells * px, cells * px, 3), (242, 243, 245), dtype=np.uint8)
        grid[::px, :] = (184, 194, 209)
        grid[:, ::px] = (184, 194, 209)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        Image.fromarray(grid, "RGB").save(tmp, format="PNG")
        os.replace(tmp, path)
    return path
