"""The renderer draws the posed arm, the goal and the floor, framed, on OSMesa (and its fallbacks); a task's
poses (one solid, the others ghosted), goal frames, tool axes and obstacles; a camera that sees the arm's length."""

from __future__ import annotations

import io
import json
import multiprocessing
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from armforge import render
from armforge.arrangement import Arrangement
from armforge.catalog import load_catalog
from armforge.errors import GoalError, TaskError
from armforge.goal import Goal
from armforge.reach import ReachChecker
from armforge.render import backends, camera, scene
from armforge.render.marks import BoxMark, GoalMark, Marks, SphereMark, marks_of, quaternion_z_axis
from armforge.urdf import COLOURS, END_EFFECTOR_LINK, to_urdf, urdf_file

ROOT = Path(__file__).resolve().parents[2]
GOAL = (0.3, 0.2, 0.2)
TASK_GOALS = ((0.3, 0.2, 0.2), (0.45, -0.15, 0.25), (0.1, -0.4, 0.15))
LONG_ARM = ["X8-16", "X5-heavy-right-outside", "X8-16", "X5-link-0.5", "X5-9", "X5-link-0.5", "gripper"]
LONG_GOAL = (0.5, -0.4, 0.2)
"""The camera before issue 13 looked 4 degrees off along this arm's length (its principal axis)."""
SOLID = ("actuator", "link", "end_effector")
ARTIFACTS = ROOT / "test-artifacts" / "render"

# Hue (deg) of each colour that must show up in the picture; floor, sky and shadows are unsaturated.
HUES = {"actuator": 0.0, "link": 214.0, "end_effector": 41.0, "goal": 136.0}


@pytest.fixture(scope="module", autouse=True)
def _osmesa() -> None:
    """Render with OSMesa in this process (MuJoCo fixes its GL platform at first import)."""
    os.environ.setdefault("ARMFORGE_RENDERER", "osmesa")
    backends.here().backend = None


@pytest.fixture(scope="module")
def posed() -> tuple[str, dict[str, float], np.ndarray]:
    catalog = load_catalog("hebi-x")
    arrangement = Arrangement.from_json(catalog, json.loads((ROOT / "examples" / "arrangement.json").read_text()))
    with ReachChecker() as checker:
        result = checker.check(arrangement, Goal(GOAL))
    assert result.reached
    return to_urdf(arrangement), result.joint_angles, np.asarray(result.end_effector_m)


@pytest.fixture(scope="module")
def picture(posed: tuple[str, dict[str, float], np.ndarray]) -> render.Rendering:
    urdf, angles, _ = posed
    rendering = render.render_images(urdf, angles, GOAL)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    (ARTIFACTS / "example.png").write_bytes(rendering.png)
    (ARTIFACTS / "example-thumb.png").write_bytes(rendering.thumbnail_png)
    return rendering


def _rgb(png: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


def _hue_masks(rgb: np.ndarray) -> dict[str, np.ndarray]:
    """Per named colour, the pixels that are saturated and within 14 degrees of its hue."""
    hsv = np.asarray(Image.fromarray(rgb).convert("HSV")).astype(float)
    hue, sat, val = hsv[..., 0] * 360 / 255, hsv[..., 1] / 255, hsv[..., 2] / 255
    strong = (sat > 0.45) & (val > 0.2)
    masks = {}
    for name, target in HUES.items():
        distance = np.abs((hue - target + 180) % 360 - 180)
        masks[name] = strong & (distance < 14)
    return masks


def test_image_is_800x600_and_not_blank(picture: render.Rendering) -> None:
    rgb = _rgb(picture.png)
    assert rgb.shape == (600, 800, 3)
    assert picture.backend == "osmesa"
    assert rgb.reshape(-1, 3).std(axis=0).min() > 20, "image is nearly one colour"


def test_every_group_colour_and_the_goal_are_visible(picture: render.Rendering) -> None:
    masks = _hue_masks(_rgb(picture.png))
    for name, mask in masks.items():
        assert mask.sum() > 400, f"too few {name} pixels ({int(mask.sum())}): hidden, out of frame or washed out"


def test_nothing_coloured_touches_the_border(picture: render.Rendering) -> None:
    masks = _hue_masks(_rgb(picture.png))
    coloured = np.any(np.stack(list(masks.values())), axis=0)
    border = np.ones_like(coloured)
    border[4:-4, 4:-4] = False
    assert not (coloured & border).any(), "the arm or the goal runs off the edge of the picture"


def test_arm_fills_a_fair_part_of_the_frame(picture: render.Rendering) -> None:
    masks = _hue_masks(_rgb(picture.png))
    ys, xs = np.nonzero(np.any(np.stack(list(masks.values())), axis=0))
    assert xs.max() - xs.min() > 0.6 * 800 or ys.max() - ys.min() > 0.6 * 600, "arm drawn too small"


def test_segmentation_sees_every_module_group_inside_the_frame(
        posed: tuple[str, dict[str, float], np.ndarray]) -> None:
    urdf, angles, _ = posed
    labels, names = render.segment(urdf, angles, GOAL)
    counts = {name: int((labels == i).sum()) for i, name in enumerate(names)}
    for group in COLOURS:
        assert counts[group] > 150, f"{group} is not visible: {counts}"
    assert counts["goal"] > 150 and counts["floor"] > 0.2 * labels.size
    edge = np.concatenate([labels[:2].ravel(), labels[-2:].ravel(), labels[:, :2].ravel(), labels[:, -2:].ravel()])
    solid = {names.index(g) for g in (*COLOURS, "goal")}
    assert not set(np.unique(edge).tolist()) & solid, "an arm module or the goal touches the image border"


def test_rendered_pose_is_the_pose_pybullet_verified(posed: tuple[str, dict[str, float], np.ndarray]) -> None:
    import mujoco

    urdf, angles, tool_m = posed
    model = scene.build_model(urdf, GOAL, 800, 600)
    data = mujoco.MjData(model)
    scene.pose(model, data, angles)
    tool = data.xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, END_EFFECTOR_LINK)]
    assert np.linalg.norm(tool - tool_m) < 1e-4


def test_thumbnail_is_200x150_and_shows_the_arm(picture: render.Rendering) -> None:
    rgb = _rgb(picture.thumbnail_png)
    assert rgb.shape == (150, 200, 3)
    masks = _hue_masks(rgb)
    assert masks["actuator"].sum() > 20 and masks["goal"].sum() > 10


def test_warm_frame_is_fast(posed: tuple[str, dict[str, float], np.ndarray], picture: render.Rendering) -> None:
    urdf, angles, _ = posed
    warm = min(render.render_images(urdf, angles, GOAL).elapsed_ms for _ in range(2))
    assert warm < 1500, f"warm 800x600 frame took {warm:.0f} ms"


def test_no_goal_still_renders(posed: tuple[str, dict[str, float], np.ndarray]) -> None:
    urdf, angles, _ = posed
    masks = _hue_masks(_rgb(render.render_png(urdf, angles, None, width=320, height=240)))
    assert masks["actuator"].sum() > 50 and masks["goal"].sum() == 0


@pytest.mark.parametrize(("urdf", "angles", "goal", "error", "words"), [
    ("<robot", {}, GOAL, render.RenderInputError, "not well-formed"),
    ("<notrobot/>", {}, GOAL, render.RenderInputError, "<robot>"),
    (None, {"no_such_joint": 0.1}, GOAL, render.RenderInputError, "no_such_joint"),
    (None, {"slot0_X8-9_joint": float("nan")}, GOAL, render.RenderInputError, "not finite"),
    (None, {}, (0.1, float("nan"), 0.2), GoalError, "finite"),
    (None, {}, (9.0, 0.0, 0.0), GoalError, "workspace bound"),
])
def test_bad_input_is_a_clear_error(posed: tuple[str, dict[str, float], np.ndarray], urdf: str | None,
                                    angles: dict[str, float], goal: tuple[float, float, float],
                                    error: type[Exception], words: str) -> None:
    with pytest.raises(error, match=words):
        render.render_png(urdf if urdf is not None else posed[0], angles, goal)


def _render_in_child(args: tuple[str, dict[str, float]]) -> tuple[int, int]:
    urdf, angles = args
    png = render.render_png(urdf, angles, GOAL, width=320, height=240)
    masks = _hue_masks(_rgb(png))
    return os.getpid(), int(masks["goal"].sum() + masks["actuator"].sum())


def test_forked_child_makes_its_own_context(posed: tuple[str, dict[str, float], np.ndarray],
                                            picture: render.Rendering) -> None:
    """The Celery case: the parent has rendered (holds a GL context), then forks; the child renders."""
    urdf, angles, _ = posed
    assert backends.here().gl is not None
    with multiprocessing.get_context("fork").Pool(1) as pool:
        pid, coloured = pool.map_async(_render_in_child, [(urdf, angles)]).get(timeout=60)[0]
    assert pid != os.getpid() and coloured > 100


def test_frame_camera_keeps_every_sphere_in_view() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        centres = rng.uniform(-1, 1, (12, 3))
        radii = rng.uniform(0.01, 0.2, 12)
        azimuth = float(rng.uniform(0, 360))
        cam = camera.frame_camera(centres, radii, azimuth_deg=azimuth, aspect=4 / 3)
        f, right, up = camera.camera_axes(azimuth, cam.elevation_deg)
        d = centres - cam.eye
        depth = d @ f
        tan_v = np.tan(np.radians(cam.fovy_deg) / 2)
        x = (np.abs(d @ right) + radii) / depth / (tan_v * 4 / 3)
        y = (np.abs(d @ up) + radii) / depth / tan_v
        assert np.all(depth > radii)
        assert x.max() <= camera.MARGIN + 1e-6 and y.max() <= camera.MARGIN + 1e-6
        assert max(x.max(), y.max()) > 0.95 * camera.MARGIN, "framing is looser than it needs to be"


@pytest.mark.slow
def test_self_test_activates_osmesa_here() -> None:
    status = render.self_test()
    assert status.ok and status.backend == "osmesa", status
    assert "first" in status.detail and "warm" in status.detail


def test_self_test_falls_back_in_order(monkeypatch: pytest.MonkeyPatch) -> None:
    tried: list[str] = []

    def probe(backend: str, timeout_s: float = 0) -> render.RendererStatus:
        tried.append(backend)
        if backend == "tiny":
            return render.RendererStatus("tiny", True, "tiny: drew it")
        return render.RendererStatus(backend, False, f"{backend}: library not found")

    monkeypatch.setenv("ARMFORGE_RENDERER", "osmesa,egl,tiny")
    monkeypatch.setattr(backends, "probe", probe)
    monkeypatch.setattr(backends.here(), "backend", "osmesa")
    status = render.self_test()
    assert tried == ["osmesa", "egl", "tiny"]
    assert status.ok and status.backend == "tiny" and render.active_backend() == "tiny"
    assert "osmesa: library not found" in status.detail


def test_unknown_backend_name_is_reported(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ARMFORGE_RENDERER", "vulkan")
    status = render.self_test()
    assert not status.ok and "vulkan" in status.detail


@pytest.mark.parametrize("backend", ["egl", "tiny"])
def test_fallback_backends_really_draw(backend: str) -> None:
    status = render.probe(backend)
    assert status.ok, status.detail


def test_tiny_renderer_shows_groups_and_goal(posed: tuple[str, dict[str, float], np.ndarray],
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    urdf, angles, _ = posed
    monkeypatch.setattr(backends.here(), "backend", "tiny")
    rendering = render.render_images(urdf, angles, GOAL, width=400, height=300)
    assert rendering.backend == "tiny"
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    (ARTIFACTS / "example-tiny.png").write_bytes(rendering.png)
    masks = _hue_masks(_rgb(rendering.png))
    for name, mask in masks.items():
        assert mask.sum() > 100, f"tiny renderer: too few {name} pixels"


def test_the_tiny_renderer_leaves_no_urdf_behind(posed: tuple[str, dict[str, float], np.ndarray],
                                                 monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """Each arm's URDF lives in a folder of the render's own and goes with it: only the floor's texture stays."""
    import tempfile

    urdf, angles, _ = posed
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    monkeypatch.setattr(backends.here(), "backend", "tiny")
    for _ in range(2):
        assert render.render_images(urdf, angles, GOAL, width=160, height=120).backend == "tiny"
    assert sorted(str(f.relative_to(tmp_path)) for f in tmp_path.rglob("*")) == [
        "armforge-render", "armforge-render/grid-160x8.png"]


def test_importing_the_renderer_loads_no_gl_library() -> None:
    """MuJoCo fixes its GL platform at first import, so importing armforge.render (as a Celery parent does
    before it forks) must not import it; the camera maths needs neither mujoco nor pybullet."""
    code = ("import sys, armforge.render, armforge.render.camera, armforge.experiments.render_bench; "
            "print(sorted(m for m in ('mujoco', 'pybullet', 'OpenGL') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stderr


def test_view_azimuth_looks_at_the_reach_from_60_degrees_round() -> None:
    assert camera.view_azimuth_deg((0.4, 0.0, 0.2)) == pytest.approx(120.0)
    assert camera.view_azimuth_deg((0.0, 0.4, 0.2)) == pytest.approx(210.0)
    assert camera.view_azimuth_deg(None) == camera.view_azimuth_deg((0.0, 0.0, 0.3)) == pytest.approx(165.0)
    cam = camera.Camera((0.1, 0.2, 0.3), 2.0, 90.0, 0.0)
    assert np.allclose(cam.forward, [0.0, 1.0, 0.0]) and np.allclose(cam.eye, [0.1, -1.8, 0.3])


@pytest.mark.slow
def test_bench_render_prints_first_warm_and_task_frame_times() -> None:
    env = dict(os.environ, ARMFORGE_RENDERER="osmesa")
    out = subprocess.run([sys.executable, "-m", "armforge.commands.cli", "bench", "render", "--frames", "2"],
                         capture_output=True, text=True, env=env, timeout=300, check=False)
    assert out.returncode == 0, out.stderr
    one, task = out.stdout.strip().splitlines()
    assert re.fullmatch(r"osmesa: first \d+ ms .*warm median \d+ ms \(\d+-\d+\) over 2; png \d+ KiB, "
                        r"thumbnail \d+ KiB", one), out.stdout
    assert re.fullmatch(r"osmesa task \(3 poses, 2 tool axes, 2 obstacles\): warm median \d+ ms \(\d+-\d+\) over 2, "
                        r"\d+\.\d\dx the one-pose frame; png \d+ KiB", task), out.stdout


# --- pictures of a task (issue 13) --------------------------------------------------------------------

def _pybullet_tool_axis(urdf: str, angles: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """The end_effector frame's origin and z axis at `angles`, by PyBullet (a second implementation)."""
    import pybullet
    from pybullet_utils.bullet_client import BulletClient

    client = BulletClient(connection_mode=pybullet.DIRECT)
    try:
        body = client.loadURDF(str(urdf_file(urdf)), useFixedBase=True)
        joints = {client.getJointInfo(body, j)[1].decode(): j for j in range(client.getNumJoints(body))}
        for name, value in angles.items():
            client.resetJointState(body, joints[name], value)
        link = next(j for j in range(client.getNumJoints(body))
                    if client.getJointInfo(body, j)[12].decode() == END_EFFECTOR_LINK)
        state = client.getLinkState(body, link, computeForwardKinematics=True)
        rotation = np.asarray(client.getMatrixFromQuaternion(state[5])).reshape(3, 3)
        return np.asarray(state[4]), rotation[:, 2]
    finally:
        client.disconnect()


@pytest.fixture(scope="module")
def task_posed(posed: tuple[str, dict[str, float], np.ndarray]) -> tuple[str, list[dict[str, float]], Marks]:
    """The example arm at three goals (one IK solution each); goal 0 asks for the axis its pose has, goal 2
    for the tool pointing down (its position-only solution does not), with a box and a sphere in the scene."""
    urdf = posed[0]
    catalog = load_catalog("hebi-x")
    arrangement = Arrangement.from_json(catalog, json.loads((ROOT / "examples" / "arrangement.json").read_text()))
    with ReachChecker() as checker:
        results = [checker.check(arrangement, Goal(g)) for g in TASK_GOALS]
    assert all(r.reached for r in results)
    poses = [r.joint_angles for r in results]
    _, axis0 = _pybullet_tool_axis(urdf, poses[0])
    marks = Marks((GoalMark(TASK_GOALS[0], (float(axis0[0]), float(axis0[1]), float(axis0[2]))),
                   GoalMark(TASK_GOALS[1]), GoalMark(TASK_GOALS[2], (0.0, 0.0, -1.0))),
                  (BoxMark((0.45, 0.1, 0.05), (0.1, 0.1, 0.1)), SphereMark((0.3, -0.35, 0.08), 0.05)))
    return urdf, poses, marks


@pytest.fixture(scope="module")
def task_picture(task_posed: tuple[str, list[dict[str, float]], Marks]) -> render.Rendering:
    urdf, poses, marks = task_posed
    rendering = render.render_images(urdf, poses, marks)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    (ARTIFACTS / "task.png").write_bytes(rendering.png)
    return rendering


@pytest.fixture(scope="module")
def task_labels(task_posed: tuple[str, list[dict[str, float]], Marks]) -> tuple[np.ndarray, list[str]]:
    urdf, poses, marks = task_posed
    return render.segment(urdf, poses, marks)


def _counts(labels: np.ndarray, names: list[str]) -> dict[str, int]:
    return {name: int((labels == i).sum()) for i, name in enumerate(names)}


def test_task_picture_shows_the_solid_pose_ghosts_axes_goals_and_obstacles(
        task_labels: tuple[np.ndarray, list[str]]) -> None:
    labels, names = task_labels
    counts = _counts(labels, names)
    for label in (*SOLID, "ghost", "goal", "obstacle", "tool_axis"):
        assert counts[label] > 300, f"{label} is barely visible: {counts}"
    edge = np.concatenate([labels[:2].ravel(), labels[-2:].ravel(), labels[:, :2].ravel(), labels[:, -2:].ravel()])
    inside = {names.index(n) for n in (*COLOURS, "goal", "ghost", "tool_axis")}
    assert not set(np.unique(edge).tolist()) & inside, "a pose, a goal or an axis runs off the picture"


def test_ghosts_are_translucent_and_the_solid_pose_is_not(task_picture: render.Rendering,
                                                         task_labels: tuple[np.ndarray, list[str]]) -> None:
    """Where a ghost is drawn the floor shows through (paler than the solid modules); the solid pose is opaque."""
    labels, names = task_labels
    hsv = np.asarray(Image.fromarray(_rgb(task_picture.png)).convert("HSV")).astype(float) / 255
    solid = np.isin(labels, [names.index(n) for n in ("actuator", "link")])
    ghost = labels == names.index("ghost")
    assert hsv[..., 1][ghost].mean() < 0.75 * hsv[..., 1][solid].mean(), "ghosts are as saturated as the solid arm"
    assert hsv[..., 2][ghost].mean() > hsv[..., 2][solid].mean(), "ghosts are not paler than the solid arm"


def test_the_selected_pose_is_the_solid_one(task_posed: tuple[str, list[dict[str, float]], Marks]) -> None:
    urdf, poses, marks = task_posed
    masks = []
    for selected in (0, 2):
        labels, names = render.segment(urdf, poses, marks, selected=selected, width=400, height=300)
        masks.append(labels == names.index("end_effector"))
    # The solid gripper is elsewhere (the camera may move too, but not the gripper onto itself).
    overlap = (masks[0] & masks[1]).sum() / max(1, min(masks[0].sum(), masks[1].sum()))
    assert masks[0].sum() > 50 and masks[1].sum() > 50 and overlap < 0.3


def test_achieved_tool_axes_are_the_end_effector_z_axis_pybullet_computes(
        task_posed: tuple[str, list[dict[str, float]], Marks]) -> None:
    """Each pose's violet arrow starts at the end_effector frame and points along its z axis, as PyBullet says."""
    import mujoco

    urdf, poses, marks = task_posed
    model = scene.build_model(urdf, marks, 800, 600)
    composed, *_ = scene._compose(model, mujoco.MjData(model), urdf, poses, 0, marks)
    arrows = [composed.scene.geoms[i] for i in range(composed.scene.ngeom)
              if composed.labels[i] == scene.LABELS.index("tool_axis")]
    assert len(arrows) == len(poses)
    for arrow, angles in zip(arrows, poses, strict=True):
        origin, axis = _pybullet_tool_axis(urdf, angles)
        assert np.linalg.norm(np.asarray(arrow.pos) - origin) < 1e-4
        assert np.degrees(np.arccos(np.clip(np.asarray(arrow.mat).reshape(3, 3)[:, 2] @ axis, -1, 1))) < 0.05
    required = [composed.scene.geoms[i] for i in range(composed.scene.ngeom)
                if composed.labels[i] == scene.LABELS.index("goal")
                and composed.scene.geoms[i].type == mujoco.mjtGeom.mjGEOM_ARROW]
    assert len(required) == 2  # goals 0 and 2 ask for an axis


def test_an_arrow_is_drawn_as_long_as_asked() -> None:
    """Seen from straight above, a goal's required-axis arrow along +x spans AXIS_LENGTH_M on screen (+-15 %)."""
    import mujoco

    urdf, angles, _ = backends.probe_scene()
    goal = (0.2, -0.3, 0.1)
    marks = Marks((GoalMark(goal, (1.0, 0.0, 0.0)),))
    model = scene.build_model(urdf, marks, 800, 600)
    composed, *_ = scene._compose(model, mujoco.MjData(model), urdf, [angles], 0, marks)
    cam = camera.Camera((goal[0] + 0.05, goal[1], goal[2]), 0.6, 90.0, -89.9)
    backends.activate(backends.active_backend())
    scene.gl_context(800, 600)
    context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
    try:
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, context)
        ids = scene._draw(composed, context, cam, 800, 600, segmentation=True)
    finally:
        context.free()
    arrow = next(i for i in range(composed.scene.ngeom) if composed.scene.geoms[i].type == mujoco.mjtGeom.mjGEOM_ARROW)
    _, cols = np.nonzero(ids == arrow)
    # The arrow lies at the look-at point's height, cam.distance_m below the camera: 300 px span tan(fovy / 2)
    # there; +x is to the right and the goal 5 cm left of the centre. (The ball hides the arrow's start.)
    px_per_m = 300 / (np.tan(np.radians(cam.fovy_deg) / 2) * cam.distance_m)
    drawn_m = (cols.max() + 1 - (400 - 0.05 * px_per_m)) / px_per_m
    assert drawn_m == pytest.approx(scene.AXIS_LENGTH_M, rel=0.15), f"arrow drawn {drawn_m:.3f} m long"


def test_single_goal_pictures_draw_no_ghost_and_no_axis(posed: tuple[str, dict[str, float], np.ndarray]) -> None:
    urdf, angles, _ = posed
    counts = _counts(*render.segment(urdf, angles, GOAL, width=400, height=300))
    assert counts["ghost"] == counts["tool_axis"] == counts["obstacle"] == 0 and counts["goal"] > 50


def test_the_camera_sees_a_long_arm_across_its_length() -> None:
    """The case that looked along the arm before: now the view is within the tolerance of square-on to it."""
    arrangement = Arrangement.from_names(load_catalog("hebi-x"), LONG_ARM)
    with ReachChecker() as checker:
        result = checker.check(arrangement, Goal(LONG_GOAL))
    assert result.reached
    urdf = to_urdf(arrangement)
    rendering = render.render_images(urdf, result.joint_angles, LONG_GOAL)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    (ARTIFACTS / "long-arm.png").write_bytes(rendering.png)
    import mujoco

    model = scene.build_model(urdf, None, 800, 600)
    data = mujoco.MjData(model)
    scene.pose(model, data, result.joint_angles)
    _, axes = camera.principal_axes(np.vstack([data.xpos[1:], [LONG_GOAL]]))
    assert rendering.camera is not None
    assert camera.angle_to_perpendicular_deg(rendering.camera.forward, axes[:, 0]) <= camera.PERPENDICULAR_TOLERANCE_DEG
    masks = _hue_masks(_rgb(rendering.png))
    ys, xs = np.nonzero(masks["link"])
    assert xs.max() - xs.min() > 0.45 * 800, "the arm's links do not span the picture"


def test_tiny_renderer_draws_the_task_too(task_posed: tuple[str, list[dict[str, float]], Marks],
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    urdf, poses, marks = task_posed
    monkeypatch.setattr(backends.here(), "backend", "tiny")
    rendering = render.render_images(urdf, poses, marks, width=400, height=300)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    (ARTIFACTS / "task-tiny.png").write_bytes(rendering.png)
    rgb = _rgb(rendering.png)
    masks = _hue_masks(rgb)
    for name in ("actuator", "link", "end_effector", "goal"):
        assert masks[name].sum() > 100, f"tiny renderer: too few {name} pixels"
    hsv = np.asarray(Image.fromarray(rgb).convert("HSV")).astype(float)
    hue, sat = hsv[..., 0] * 360 / 255, hsv[..., 1] / 255
    violet = (np.abs(hue - 280) < 20) & (sat > 0.45)
    assert violet.sum() > 20, "no achieved tool axis drawn"
    # Ghosts blended over the floor: pale red and pale blue, neither floor-grey nor module-saturated.
    pale = (sat > 0.08) & (sat < 0.4) & ((np.abs(hue - 214) < 20) | (hue < 15) | (hue > 345))
    assert pale.sum() > 400, "no translucent ghost pixels"
    assert rendering.camera is not None
    assert render.render_images(urdf, poses, marks, width=400, height=300).png == rendering.png, "not deterministic"


@pytest.mark.parametrize(("poses", "selected", "words"), [
    ([], 0, "not one of the 0 poses"),
    ([{"slot0_X8-9_joint": 0.1}], 1, "not one of the 1 poses"),
    ([None, {"slot0_X8-9_joint": 0.1}], 0, "has no joint angles"),
    ("angles", 0, "poses must be joint angles"),
    ([{"slot0_X8-9_joint": 0.1}, [0.1]], 0, "pose 1 must be joint angles"),
])
def test_bad_poses_are_a_clear_error(posed: tuple[str, dict[str, float], np.ndarray], poses: object,
                                     selected: int, words: str) -> None:
    with pytest.raises(render.RenderInputError, match=words):
        render.render_png(posed[0], poses, GOAL, selected=selected)  # type: ignore[arg-type]


def test_a_goal_without_a_solution_is_left_out(posed: tuple[str, dict[str, float], np.ndarray]) -> None:
    urdf, angles, _ = posed
    labels, names = render.segment(urdf, [angles, None], [GOAL[0], GOAL[1], GOAL[2]], width=320, height=240)
    assert _counts(labels, names)["ghost"] == 0


def test_marks_read_a_task_the_task_type_validates() -> None:
    marks = marks_of({"goals": [{"position": [0.3, 0.2, 0.2]}], "tolerance_m": 0.03})
    assert marks.goals == (GoalMark((0.3, 0.2, 0.2)),) and marks.tolerance_m == 0.03 and not marks.has_axes
    assert marks_of(None) == Marks() and marks_of(GOAL).goals[0].position_m == GOAL
    with pytest.raises(TaskError, match="tolerance_m"):
        marks_of({"goals": [{"position": [0.3, 0.2, 0.2]}], "tolerance_m": -1})
    # An orientation's required tool axis is its z axis: half a turn about y points the tool down.
    assert np.allclose(quaternion_z_axis([0.0, 1.0, 0.0, 0.0]), [0.0, 0.0, -1.0])
    assert np.allclose(quaternion_z_axis([0.0, 0.0, 0.0, 2.0]), [0.0, 0.0, 1.0])
    half = np.sqrt(0.5)
    assert np.allclose(quaternion_z_axis([half, 0.0, 0.0, half]), [0.0, -1.0, 0.0])  # +90 deg about x: z -> -y


# --- camera maths ------------------------------------------------------------------------------------

def _forward(azimuth: float, elevation: float) -> np.ndarray:
    return camera.Camera((0.0, 0.0, 0.0), 1.0, azimuth, elevation).forward


def test_every_candidate_view_looks_across_the_principal_axis() -> None:
    """Random elongated point clouds, any direction (vertical too): never a view along the long axis."""
    rng = np.random.default_rng(5)
    for _ in range(60):
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        length = rng.uniform(0.3, 1.2)
        points = np.outer(rng.uniform(0, length, 30), direction) + rng.normal(0, 0.03, (30, 3))
        _, axes = camera.principal_axes(points)
        views = camera.view_candidates(points, preferred_azimuth_deg=float(rng.uniform(0, 360)))
        assert 1 <= len(views) <= 4
        for azimuth, elevation in views:
            assert camera.ELEVATION_BAND_DEG[0] - 1e-9 <= elevation <= camera.ELEVATION_BAND_DEG[1] + 1e-9
            assert camera.angle_to_perpendicular_deg(_forward(azimuth, elevation), axes[:, 0]) \
                <= camera.PERPENDICULAR_TOLERANCE_DEG + 1e-9


def test_a_long_straight_arm_is_seen_square_on() -> None:
    rng = np.random.default_rng(8)
    for heading in np.radians([0, 37, 90, 145, 200, 290]):
        points = np.outer(np.linspace(0, 0.9, 25), [np.cos(heading), np.sin(heading), 0.15]) \
            + rng.normal(0, 0.005, (25, 3))
        _, axes = camera.principal_axes(points)
        azimuth, elevation = camera.view_candidates(points)[0]
        # Free up to FREE_PERPENDICULAR_DEG; a little more where looking down at a rising arm is worth it.
        assert camera.angle_to_perpendicular_deg(_forward(azimuth, elevation), axes[:, 0]) \
            <= camera.FREE_PERPENDICULAR_DEG + 5


def test_a_planar_arm_is_seen_three_quarter_from_above() -> None:
    """An L-shaped arm in a vertical plane: the best view turns about THREE_QUARTER_DEG from the plane's normal."""
    for heading in np.radians([0, 60, 135, 250]):
        out = np.array([np.cos(heading), np.sin(heading), 0.0])
        points = np.vstack([np.outer(np.linspace(0, 0.4, 12), [0, 0, 1]),
                            np.outer(np.linspace(0, 0.5, 12), out) + [0, 0, 0.4]])
        normal = np.cross(out, [0.0, 0.0, 1.0])
        azimuth, elevation = camera.view_candidates(points)[0]
        f = _forward(azimuth, elevation)
        across = f - (f @ camera.principal_axes(points)[1][:, 0]) * camera.principal_axes(points)[1][:, 0]
        turn = np.degrees(np.arccos(abs(across @ normal) / np.linalg.norm(across)))
        assert abs(turn - camera.THREE_QUARTER_DEG) <= 12, turn
        assert elevation <= -15


def test_view_candidates_are_deterministic_and_keep_their_quarters_apart() -> None:
    points = np.vstack([np.outer(np.linspace(0, 0.4, 12), [0, 0, 1]),
                        np.outer(np.linspace(0, 0.5, 12), [1, 0, 0]) + [0, 0, 0.4]])
    views = camera.view_candidates(points, preferred_azimuth_deg=120.0)
    assert views == camera.view_candidates(points, preferred_azimuth_deg=120.0)
    assert len(set(views)) == len(views) >= 2


def test_pick_view_takes_the_first_nearly_best() -> None:
    assert camera.pick_view([100, 105, 50]) == 0
    assert camera.pick_view([80, 100, 95]) == 1
    assert camera.pick_view([0, 0]) == 0


def test_clipped_boxes_frame_only_the_part_of_an_obstacle_near_the_arm() -> None:
    centres, radii = np.array([[0.0, 0.0, 0.2], [0.3, 0.0, 0.2]]), np.array([0.05, 0.05])
    table = (np.array([[-3.0, -3.0, -0.1]]), np.array([[3.0, 3.0, 0.0]]))
    c, r = camera.clipped_boxes(centres, radii, *table, margin_m=0.25)
    assert len(c) == 3 and r[2] < 1.0  # the 6 m table adds a sphere under the arm, not a 4 m one
    far = (np.array([[5.0, 5.0, 0.0]]), np.array([[5.2, 5.2, 0.2]]))
    assert len(camera.clipped_boxes(centres, radii, *far, margin_m=0.25)[0]) == 2


def test_marks_read_the_documented_task_json_shape() -> None:
    """Task.to_json's shape (core_api / docs/TASKS.md): tool axes, orientations and obstacles become marks."""
    from armforge.render.marks import _from_json

    marks = _from_json({
        "goals": [{"position": [0.3, 0.2, 0.2], "tool_axis": [0.0, 0.0, -2.0], "axis_tolerance_deg": 10},
                  {"position": [0.2, -0.2, 0.1], "orientation": [0.0, 1.0, 0.0, 0.0], "orientation_tolerance_deg": 5},
                  {"position": [0.1, 0.3, 0.3]}],
        "tolerance_m": 0.02, "payload_kg": 0.25, "safety_factor": 1.0, "floor": True,
        "obstacles": [{"box": {"center": [0.3, 0.0, 0.05], "size": [0.1, 0.2, 0.1]}},
                      {"sphere": {"center": [0.2, 0.3, 0.1], "radius": 0.05}}]})
    assert [g.tool_axis for g in marks.goals] == [(0.0, 0.0, -1.0), (0.0, 0.0, -1.0), None] and marks.has_axes
    assert marks.obstacles == (BoxMark((0.3, 0.0, 0.05), (0.1, 0.2, 0.1)), SphereMark((0.2, 0.3, 0.1), 0.05))
    lows, highs = marks.obstacle_boxes()
    assert np.allclose(lows, [[0.25, -0.1, 0.0], [0.15, 0.25, 0.05]])
    assert np.allclose(highs, [[0.35, 0.1, 0.1], [0.25, 0.35, 0.15]])
