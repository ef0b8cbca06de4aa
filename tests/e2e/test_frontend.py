"""The frontend in a real browser against a live armforge: design an arm and see it, browse, get told off."""

from __future__ import annotations

from typing import Any

import pytest

from tests.e2e.conftest import API_KEY, wait_done

pytestmark = pytest.mark.e2e
DESIGN_TIMEOUT_MS = 90_000
DESIGN_TIMEOUT_S = DESIGN_TIMEOUT_MS / 1000


def goal_input(goal: int, axis: int) -> str:
    return f"[data-field='task.goals[{goal}].position[{axis}]']"


def _design(page: Any, x: str, y: str, z: str) -> None:
    page.goto("/#/design")
    page.wait_for_selector(goal_input(0, 0))
    for axis, value in enumerate((x, y, z)):
        page.fill(goal_input(0, axis), value)
    page.click("#design-form button[type=submit]")


def test_submit_a_design_and_see_its_image(page: Any) -> None:
    _design(page, "0.3", "0.2", "0.2")
    page.wait_for_url("**/#/designs/*")
    wait_done(page, int(page.url.rsplit("/", 1)[1]), timeout_s=DESIGN_TIMEOUT_S)
    page.wait_for_function("() => { const i = document.querySelector('#design-image');"
                           " return i && i.complete && i.naturalWidth > 0; }", timeout=DESIGN_TIMEOUT_MS)
    size = page.evaluate("() => [document.querySelector('#design-image').naturalWidth,"
                         " document.querySelector('#design-image').naturalHeight]")
    assert size == [800, 600]
    figures = page.inner_text("#detail-figures")
    assert "Reached the goal" in figures and "Mass" in figures and "kg" in figures
    assert page.inner_text("#detail-status").startswith("succeeded")
    modules = page.locator("#detail-modules tr")
    assert modules.count() >= 3, "the module list should show the arm's modules"
    assert "gripper" in page.inner_text("#detail-modules")
    href = page.get_attribute("#urdf-link", "href")
    urdf = page.request.get(href)
    assert urdf.ok and "<robot" in urdf.text()


def test_a_bad_goal_shows_its_message_beside_the_field(page: Any) -> None:
    _design(page, "7", "0.2", "0.2")
    slot = "[data-error-for='task.goals[0]']"
    message = page.locator(slot)
    page.wait_for_function(f"() => document.querySelector(\"{slot}\").textContent !== ''")
    text = message.inner_text()
    assert text.startswith("Goal 1 x ") and "at most 3" in text, text
    assert "invalid" in (page.get_attribute(goal_input(0, 0), "class") or "")
    assert page.url.endswith("#/design"), "a rejected design must not navigate away"
    # Fixing the field clears the message on the next submit.
    page.fill(goal_input(0, 0), "")
    page.click("#design-form button[type=submit]")
    page.wait_for_function(f"() => document.querySelector(\"{slot}\").textContent.includes('empty')")


def test_weights_out_of_range_are_reported_beside_the_slider(page: Any, server: str) -> None:
    page.goto("/#/design")
    # Sliders cannot go out of range, so send what an old page or a script might: the API must name it.
    page.evaluate("() => { const s = document.querySelector('input[name=wm]'); s.max = '50'; s.value = '40'; }")
    page.click("#design-form button[type=submit]")
    slot = page.locator("[data-error-for='weights.mass']")
    page.wait_for_function("() => document.querySelector(\"[data-error-for='weights.mass']\").textContent !== ''")
    assert "Mass weight" in slot.inner_text()


def test_browse_the_gallery_newest_first_filter_and_open(page: Any) -> None:
    ids = []
    for goal in ([0.25, 0.1, 0.2], [2.5, 2.5, 2.5]):
        response = page.request.post("/designs", data={"goal": {"position": goal}})
        assert response.status == 202
        ids.append(response.json()["id"])
    for design_id in ids:  # wait for both to finish (the far one is a design that does not reach)
        wait_done(page, design_id, timeout_s=DESIGN_TIMEOUT_S)
    page.goto("/#/gallery")
    page.wait_for_selector(f".tile[data-design='{ids[-1]}']")
    shown = [int(x) for x in page.eval_on_selector_all(".tile", "tiles => tiles.map(t => t.dataset.design)")]
    assert shown == sorted(shown, reverse=True), "gallery must be newest first"
    assert set(ids) <= set(shown)
    page.wait_for_function("() => document.querySelectorAll('.tile img').length > 0", timeout=DESIGN_TIMEOUT_MS)

    page.select_option("#gallery-filter", "false")
    page.wait_for_function(f"() => !document.querySelector(\".tile[data-design='{ids[0]}']\")")
    badges = page.eval_on_selector_all(".tile .badge", "b => b.map(x => x.textContent)")
    assert badges and all(b == "not reached" for b in badges), badges

    page.select_option("#gallery-filter", "")
    page.click(f".tile[data-design='{ids[0]}']")
    page.wait_for_url(f"**/#/designs/{ids[0]}")
    # The address changes before the hashchange handler fills the page: wait for the title, then read it.
    page.wait_for_function("t => document.querySelector('#detail-title').textContent === t",
                           arg=f"Design #{ids[0]}", timeout=10_000)
    assert page.inner_text("#detail-title") == f"Design #{ids[0]}"


def test_gallery_pages_with_the_cursor(page: Any) -> None:
    for _ in range(13):  # one more than a page of 12
        assert page.request.post("/designs", data={"goal": {"position": [0.2, 0.2, 0.2]}}).status == 202
    page.goto("/#/gallery")
    page.wait_for_selector(".tile")
    first = page.eval_on_selector_all(".tile", "t => t.map(x => x.dataset.design)")
    assert len(first) == 12
    page.click("#gallery-next")
    page.wait_for_function(f"() => document.querySelector('.tile').dataset.design !== '{first[0]}'")
    second = page.eval_on_selector_all(".tile", "t => t.map(x => x.dataset.design)")
    assert not set(first) & set(second) and int(second[0]) < int(first[-1])
    page.click("#gallery-first")
    page.wait_for_function(f"() => document.querySelector('.tile').dataset.design === '{first[0]}'")


def test_training_needs_an_api_key_and_a_wrong_one_is_named(page: Any) -> None:
    page.goto("/#/training")
    page.click("#training-form button[type=submit]")
    slot = page.locator("[data-error-for='apikey']")
    page.wait_for_function("() => document.querySelector(\"[data-error-for='apikey']\").textContent !== ''")
    assert "API key" in slot.inner_text()
    page.fill("#training-form input[name=apikey]", "not-the-key")
    page.click("#training-form button[type=submit]")
    page.wait_for_function("() => document.querySelector(\"[data-error-for='apikey']\").textContent"
                           ".includes('not accepted')")
    page.fill("#training-form input[name=apikey]", API_KEY)
    page.fill("#training-form input[name=episodes]", "100000000")
    page.click("#training-form button[type=submit]")
    page.wait_for_function("() => document.querySelector(\"[data-error-for='episodes']\").textContent !== ''")


def test_policies_show_the_registry_and_default(page: Any) -> None:
    page.goto("/#/policies")
    page.wait_for_selector(".policy")
    text = page.inner_text("#policies-list")
    assert "default" in text and "v1" in text


def test_training_shows_live_progress_and_can_be_cancelled(page: Any) -> None:
    page.goto("/#/training")
    page.fill("#training-form input[name=apikey]", API_KEY)
    page.fill("#training-form input[name=episodes]", "5000")
    page.fill("#training-form input[name=policy_name]", "e2e-dqn")
    page.click("#training-form button[type=submit]")
    page.wait_for_function("() => document.querySelector('#job-title').textContent.startsWith('Job #')")
    # Live progress: the bar grows and the canvas gets a curve while the real worker trains.
    page.wait_for_function("() => parseFloat(document.querySelector('#job-bar').style.width) > 0", timeout=120_000)
    page.wait_for_function("() => /episode [1-9]\\d* of 5000/.test(document.querySelector('#job-status').textContent)")
    assert page.is_visible("#job-cancel")
    page.click("#job-cancel")
    page.wait_for_function("() => document.querySelector('#job-status').textContent.startsWith('cancelled')",
                           timeout=60_000)
    assert page.is_hidden("#job-cancel")
    page.wait_for_function("() => document.querySelector('#jobs-table').textContent.includes('cancelled')")


def test_promote_needs_the_key_then_moves_the_alias(page: Any) -> None:
    page.goto("/#/policies")
    card = page.locator(".policy").first
    card.wait_for()
    card.locator("input[data-field=alias]").fill("staging")
    card.locator("button[type=submit]").click()
    page.wait_for_function("() => document.querySelector('.policy .form-error').textContent.includes('API key')")
    page.fill("#policies-apikey", API_KEY)
    page.locator(".policy").first.locator("input[data-field=alias]").fill("staging")
    page.locator(".policy").first.locator("button[type=submit]").click()
    page.wait_for_function("() => document.querySelector('.policy h2').textContent.includes('staging')")
    assert "staging" in page.inner_text(".policy table")


def test_legend_bounds_and_trained_box_come_from_the_api(page: Any) -> None:
    """The page holds no copy of the core's constants: what it shows is what GET /meta says."""
    meta = page.request.get("/meta").json()
    page.goto("/#/design")
    page.wait_for_function("() => document.querySelector('#box-text').textContent.includes('between')")
    chips = dict(page.eval_on_selector_all(
        "[data-colour]", "cs => cs.map(c => [c.dataset.colour, getComputedStyle(c).backgroundColor])"))
    expected = {**meta["group_colours"], "goal": meta["goal_colour"]}
    assert chips == {group: "rgb({}, {}, {})".format(*(int(colour[i:i + 2], 16) for i in (1, 3, 5)))
                     for group, colour in expected.items()}
    box = meta["trained_goal_box"]
    text = page.inner_text("#box-text")
    assert f"x between {box['low_m'][0]:g} and {box['high_m'][0]:g} m" in text
    assert f"\u00b1{meta['goal_bound_m']:g} m" in text
    assert page.input_value("#design-form input[name=wj]") == f"{meta['default_weights']['joints']:g}"
    assert page.get_attribute(goal_input(0, 0), "max") == f"{meta['goal_bound_m']:g}"
    assert f"0 to {meta['max_weight']:g};" in page.inner_text("#weights-text")
    # The inside/outside note follows the served box: just inside and just outside its x edge.
    page.fill(goal_input(0, 1), "0")
    page.fill(goal_input(0, 2), f"{box['high_m'][2] / 2:g}")
    page.fill(goal_input(0, 0), f"{box['high_m'][0] - 0.01:g}")
    assert page.inner_text("#box-note") == "Every goal is inside the trained box."
    page.fill(goal_input(0, 0), f"{box['high_m'][0] + 0.01:g}")
    assert page.inner_text("#box-note").startswith("Goal 1 lies outside the trained box")
    limits = meta["task_limits"]
    assert f"0 to {limits['max_payload_kg']:g} kg" in page.inner_text("#payload-hint")
    assert page.get_attribute("#payload", "max") == f"{limits['max_payload_kg']:g}"
    assert page.inner_text("#goal-count-text") == f"1 of at most {limits['max_goals']} goals"
