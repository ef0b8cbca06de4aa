"""The task editor and the design page in headless Chromium against the live stack: a two-goal
pick-and-place task with a table and a payload, made with the mouse (drag in the views) and again with
the keyboard alone; per-goal results, torque bars, the bill of materials and working downloads; a bad
payload refused in the page. Screenshots land in test-artifacts/e2e/ (git-ignored), one per step."""

from __future__ import annotations

import json
from typing import Any

import hebi
import pytest

from tests.e2e.conftest import SHOTS, wait_done

pytestmark = pytest.mark.e2e
DESIGN_TIMEOUT_MS = 120_000
DESIGN_TIMEOUT_S = DESIGN_TIMEOUT_MS / 1000
TAB_LIMIT = 80


def field(name: str) -> str:
    return f"[data-field='{name}']"


def shot(page: Any, name: str) -> None:
    SHOTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SHOTS / f"{name}.png"), full_page=True)


def designs_count(page: Any) -> int:
    return len(page.request.get("/designs?limit=100").json()["items"])


def open_editor(page: Any) -> None:
    page.goto("/#/design")
    page.wait_for_function("() => document.querySelector('#goal-count-text').textContent.includes('at most')")


def check_design_page(page: Any, design_id: int) -> dict[str, Any]:
    """The design page of a finished two-goal task: the picture, a result per goal, a torque bar per
    joint (red past its rating), the bill of materials, and downloads that work."""
    design = wait_done(page, design_id, timeout_s=DESIGN_TIMEOUT_S)
    assert design["status"] == "succeeded", design
    page.wait_for_function("() => { const i = document.querySelector('#design-image');"
                           " return i && i.complete && i.naturalWidth === 800; }", timeout=DESIGN_TIMEOUT_MS)
    assert "each of its 2 goals" in (page.get_attribute("#design-image", "alt") or "")
    rows = page.locator("#detail-goals tr[data-goal-result]")
    assert rows.count() == 2
    for k, goal in enumerate(design["goals"]):
        text = rows.nth(k).inner_text()
        assert ("yes" if goal["reached"] else "no") in text and "points down" in text, text
    bars = page.locator("#detail-torques .torque-row")
    ratios = {j: max(g["torque_ratio"][j] for g in design["goals"] if g.get("torque_ratio"))
              for j in design["goals"][0]["torque_ratio"]}
    assert bars.count() == len(ratios) == design["joints"]
    for k in range(bars.count()):
        bar = bars.nth(k)
        ratio = ratios[bar.get_attribute("data-joint")]
        assert float(bar.locator("[role=meter]").get_attribute("aria-valuenow")) == pytest.approx(ratio, abs=1e-3)
        assert ("over" in (bar.get_attribute("class") or "")) == (ratio > 1)
        assert f"{ratio:.2f} of its rating" in bar.inner_text()
    bom = page.inner_text("#detail-bom")
    for part in design["bill_of_materials"]["parts"]:
        assert part["part"] in bom
    assert f"{design['bill_of_materials']['total_mass_kg']:.3f} kg" in bom
    urdf = page.request.get(page.get_attribute("#urdf-link", "href"))
    assert urdf.ok and "<robot" in urdf.text()
    hrdf = page.request.get(page.get_attribute("#hrdf-link", "href"))
    assert hrdf.ok and hebi.robot_model.import_from_hrdf_string(hrdf.text()).dof_count == design["joints"]
    as_json = page.request.get(page.get_attribute("#json-link", "href"))
    assert as_json.ok and json.loads(as_json.text())["goals"] == design["goals"]
    assert page.get_attribute("#json-link", "download") == f"design-{design_id}.json"
    return design


def test_design_a_pick_and_place_task_with_a_table_and_a_payload_with_the_mouse(page: Any) -> None:
    open_editor(page)
    page.fill(field("task.goals[0].position[0]"), "0.35")
    page.fill(field("task.goals[0].position[1]"), "0.1")
    page.fill(field("task.goals[0].position[2]"), "0.08")
    page.click("#add-goal")
    assert page.locator(".goal-row").count() == 2
    # Drag goal 2 in the top view: its x and y follow the pointer (5 mm steps), z stays.
    dot = page.locator("#view-top [data-key='goal-1']")
    box = dot.bounding_box()
    before = [float(page.input_value(field(f"task.goals[1].position[{k}]"))) for k in range(3)]
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.mouse.down()
    page.mouse.move(box["x"] + box["width"] / 2 + 12, box["y"] + box["height"] / 2 - 6, steps=4)
    page.mouse.up()
    after = [float(page.input_value(field(f"task.goals[1].position[{k}]"))) for k in range(3)]
    assert after[0] > before[0] and after[1] > before[1] and after[2] == before[2], (before, after)
    page.fill(field("task.goals[1].position[0]"), "0.1")
    page.fill(field("task.goals[1].position[1]"), "-0.4")
    page.fill(field("task.goals[1].position[2]"), "0.12")
    for k in range(2):
        page.select_option(field(f"task.goals[{k}].tool_axis"), "down")
    assert page.locator("#view-side .down-arrow").count() == 2
    page.click("#add-table")
    page.fill(field("task.obstacles[0].box.center[0]"), "0.3")
    page.fill(field("task.obstacles[0].box.center[1]"), "-0.1")
    page.fill(field("task.obstacles[0].box.size[1]"), "0.3")
    assert page.locator("#view-top .obstacle").count() == 1 and page.locator("#view-side .obstacle").count() == 1
    page.fill("#payload", "0.3")
    shot(page, "editor-pick-and-place")
    page.click("#design-form button[type=submit]")
    page.wait_for_url("**/#/designs/*")
    design_id = int(page.url.rsplit("/", 1)[1])
    design = check_design_page(page, design_id)
    assert design["task"]["payload_kg"] == 0.3 and len(design["task"]["obstacles"]) == 1
    assert [g["tool_axis"] for g in design["task"]["goals"]] == [[0.0, 0.0, -1.0]] * 2
    assert design["task"]["obstacles"][0]["box"] == {"center": [0.3, -0.1, 0.02], "size": [0.3, 0.3, 0.04]}
    shot(page, "design-page-pick-and-place")
    # The gallery shows it among the tasks of several goals, with its thumbnail.
    page.goto("/#/gallery")
    page.select_option("#gallery-goals", "several")
    page.wait_for_selector("#gallery-grid[data-query*='goals=several']")  # the filtered page, not the first
    page.wait_for_selector(f".tile[data-design='{design_id}'] img")
    assert "2 goals, 1 box, 0.3 kg" in page.inner_text(f".tile[data-design='{design_id}']")
    shown = page.eval_on_selector_all(".tile", "t => t.map(x => x.dataset.design)")
    assert all(page.request.get(f"/designs/{i}").json()["goal_count"] > 1 for i in shown)
    shot(page, "gallery-several-goals")
    page.select_option("#gallery-status", "failed")
    page.wait_for_function(f"() => !document.querySelector(\".tile[data-design='{design_id}']\")")
    if page.locator(".tile").count() == 0:
        assert page.inner_text("#gallery-empty").startswith("No designs match these filters.")


def tab_to(page: Any, selector: str) -> None:
    """Press Tab until the focused element matches `selector` (a keyboard user's way there)."""
    for _ in range(TAB_LIMIT):
        page.keyboard.press("Tab")
        if page.evaluate("(s) => document.activeElement && document.activeElement.matches(s)", selector):
            return
    raise AssertionError(f"{selector} is not reachable with Tab")


def test_the_same_task_with_the_keyboard_alone(page: Any) -> None:
    open_editor(page)
    tab_to(page, field("task.goals[0].position[0]"))
    for value in ("0.35", "0.1", "0.08"):  # x, y, z in focus order
        page.keyboard.press("Control+A")
        page.keyboard.type(value)
        page.keyboard.press("Tab")
    assert page.evaluate("() => document.activeElement.dataset.field") == "task.goals[0].tool_axis"
    page.keyboard.press("ArrowDown")  # "gripper points down"
    assert page.input_value(field("task.goals[0].tool_axis")) == "down"
    tab_to(page, "#add-goal")
    page.keyboard.press("Enter")
    assert page.evaluate("() => document.activeElement.dataset.field") == "task.goals[1].position[0]"
    for value in ("0.1", "-0.4", "0.12"):
        page.keyboard.press("Control+A")
        page.keyboard.type(value)
        page.keyboard.press("Tab")
    page.keyboard.press("ArrowDown")
    # The selected goal moves with the arrow keys in the side view: right is +x, up is +z (1 cm a press).
    tab_to(page, "#view-side [data-key='goal-1']")
    for key in ("ArrowRight", "ArrowUp", "ArrowUp", "ArrowDown"):
        page.keyboard.press(key)
    assert page.input_value(field("task.goals[1].position[0]")) == "0.11"
    assert page.input_value(field("task.goals[1].position[2]")) == "0.13"
    assert page.evaluate("() => document.activeElement.dataset.key") == "goal-1"  # focus stays on it
    page.keyboard.press("ArrowLeft")
    page.keyboard.press("ArrowDown")
    tab_to(page, "#add-table")
    page.keyboard.press("Enter")
    assert page.evaluate("() => document.activeElement.dataset.field") == "task.obstacles[0].box.center[0]"
    for value in ("0.3", "-0.1"):
        page.keyboard.press("Control+A")
        page.keyboard.type(value)
        page.keyboard.press("Tab")
    tab_to(page, field("task.obstacles[0].box.size[1]"))
    page.keyboard.press("Control+A")
    page.keyboard.type("0.3")
    tab_to(page, "#payload")
    page.keyboard.press("Control+A")
    page.keyboard.type("0.3")
    shot(page, "editor-keyboard")
    page.keyboard.press("Enter")  # Enter submits
    page.wait_for_url("**/#/designs/*")
    design_id = int(page.url.rsplit("/", 1)[1])
    design = check_design_page(page, design_id)
    assert [g["position"] for g in design["task"]["goals"]] == [[0.35, 0.1, 0.08], [0.1, -0.4, 0.12]]
    assert design["task"]["payload_kg"] == 0.3
    # The downloads are reachable from the keyboard too.
    tab_to(page, "#hrdf-link")
    tab_to(page, "#json-link")
    shot(page, "design-page-keyboard")


@pytest.mark.parametrize(("value", "words"), [("-1", "Payload must not be negative (got -1 kg)"),
                                              ("50", "Payload = 50 kg is absurd (at most 10 kg)"),
                                              ("", "Payload must be a number of kg")])
def test_a_bad_payload_is_refused_in_the_page_naming_the_field(page: Any, value: str, words: str) -> None:
    open_editor(page)
    before = designs_count(page)
    page.fill("#payload", value)
    page.click("#design-form button[type=submit]")
    page.wait_for_function("() => document.querySelector('#payload-error').textContent !== ''")
    assert words in page.inner_text("#payload-error"), page.inner_text("#payload-error")
    assert "invalid" in (page.get_attribute("#payload", "class") or "")
    assert page.url.endswith("#/design") and designs_count(page) == before
    if value == "-1":
        shot(page, "editor-bad-payload")


def test_the_api_s_task_errors_land_beside_the_goal_or_box_they_name(page: Any) -> None:
    """What only the core can judge (a goal inside a box) comes back from the API and is shown on the row
    it names, in words."""
    open_editor(page)
    page.click("#add-obstacle")
    for k, value in enumerate(("0.3", "0.2", "0.2")):
        page.fill(field(f"task.obstacles[0].box.center[{k}]"), value)
    page.click("#design-form button[type=submit]")
    slot = "[data-error-for='task.goals[0]']"
    page.wait_for_function(f"() => document.querySelector(\"{slot}\").textContent !== ''")
    assert page.inner_text(slot).strip().endswith("Goal 1 position lies inside box 1: no pose puts the tool there")
    assert page.url.endswith("#/design")
    shot(page, "editor-goal-inside-box")
