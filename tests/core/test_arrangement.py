import math

import numpy as np
import pytest

from armforge.arrangement import Arrangement, Slot, allowed_next, follows_rules
from armforge.catalog import Catalog, load_catalog, parse_catalog
from armforge.errors import ArrangementError, CatalogError

HEBI = load_catalog("hebi-x")
MINI = load_catalog("paper-mini")


def idx(name: str) -> int:
    return HEBI.index(name)


def test_first_module_must_be_an_actuator():
    mask = allowed_next(HEBI, [])
    assert {HEBI.modules[i].group for i in np.flatnonzero(mask)} == {"actuator"}


def groups_in(catalog: Catalog, mask: np.ndarray) -> set[str]:
    return {catalog.modules[i].group for i in np.flatnonzero(mask)}


def test_hebi_x_follows_hebis_kit():
    # after an actuator: a bracket, a link or an end-effector; after a bracket or a link: an actuator or
    # an end-effector (tests/core/test_hebi_model.py checks every pair against hebi-py)
    after_actuator = allowed_next(HEBI, [idx("X8-9")])
    assert groups_in(HEBI, after_actuator) == {"bracket", "link", "end_effector"}
    assert all(after_actuator[i] for i in HEBI.in_group("bracket") + HEBI.in_group("link"))
    for passive in ("X5-link-0.25", "X5-light-left", "X5-heavy-right-outside"):
        after = allowed_next(HEBI, [idx("X8-9"), idx(passive)])
        assert groups_in(HEBI, after) == {"actuator", "end_effector"}
        assert all(after[i] for i in HEBI.in_group("actuator"))
    with pytest.raises(ArrangementError, match="'X5-link-0.25' may not follow"):
        Arrangement.from_names(HEBI, ["X8-9", "X5-link-0.5", "X5-link-0.25", "gripper"])


def test_paper_mini_keeps_the_papers_rule():
    # "two actuators cannot be connected and two non-actuators can be connected"
    assert groups_in(MINI, allowed_next(MINI, [0])) == {"bracket", "link", "end_effector"}
    after_link = allowed_next(MINI, [0, MINI.index("X5-link-0.325")])
    assert after_link.all()
    Arrangement.from_names(MINI, ["X8-9", "X5-link-0.325", "X5-heavy-right-inside", "X5-link-0.325-twist", "gripper"])


def test_allowed_next_looks_ahead_to_an_end_effector():
    # a bracket whose output takes only an actuator needs two more slots (actuator, then end-effector)
    data = {
        "name": "ahead", "max_modules": 4, "interfaces": ["base", "flange", "mount"], "base_output": "base",
        "module": [
            {"name": "A", "group": "actuator", "inputs": ["base", "mount"], "output": "flange", "mass_kg": 0.3,
             "output_offset_m": 0.03, "peak_torque_nm": 5, "continuous_torque_nm": 2},
            {"name": "B", "group": "bracket", "inputs": ["flange"], "output": "mount", "mass_kg": 0.1,
             "output_xyz_m": [0, 0, 0.05], "output_rpy_rad": [0, 0, 0]},
            {"name": "G", "group": "end_effector", "inputs": ["flange"], "mass_kg": 0.1, "output_xyz_m": [0, 0, 0.05]},
        ],
    }
    catalog = parse_catalog(data)
    assert catalog.finish_steps.tolist() == [1, 2, 0]
    a, b, g = range(3)
    assert allowed_next(catalog, [a]).tolist() == [False, True, True]  # A B A G fits in 4
    assert allowed_next(catalog, [a, b, a]).tolist() == [False, False, True]
    assert allowed_next(catalog, [a, b, a], max_modules=10).tolist() == [False, True, True]
    assert allowed_next(catalog, [a, b, a, g]).tolist() == [False, False, False]
    assert allowed_next(catalog, [], max_modules=3).tolist() == [True, False, False]
    with pytest.raises(CatalogError, match="module 'B': the shortest finished arm using it has 4 modules"):
        parse_catalog({**data, "max_modules": 3})


def test_end_effector_ends_the_arm_and_max_modules_caps_it():
    assert not allowed_next(HEBI, [idx("X8-9"), idx("gripper")]).any()
    full = [idx("X8-9"), idx("X5-link-0.25")] * 5
    assert not allowed_next(HEBI, full).any()
    assert allowed_next(HEBI, full[:9]).any()


def test_the_last_free_slot_takes_only_an_end_effector():
    nine = [idx("X8-9"), idx("X5-link-0.25")] * 4 + [idx("X8-9")]
    last = allowed_next(HEBI, nine)
    assert set(np.flatnonzero(last)) == set(HEBI.in_group("end_effector"))
    assert set(np.flatnonzero(allowed_next(HEBI, nine[:2], max_modules=3))) == set(HEBI.in_group("end_effector"))
    assert allowed_next(HEBI, nine[:8])[idx("X8-9")]  # one slot earlier, anything the rules allow
    with pytest.raises(ArrangementError, match="may not follow"):
        Arrangement.make(HEBI, [Slot(i) for i in [*nine, idx("X5-link-0.25")]])
    assert Arrangement.make(HEBI, [Slot(i) for i in [*nine, idx("gripper")]]).is_complete


def test_append_refuses_forbidden_connections():
    arm = Arrangement.from_names(HEBI, ["X8-9"])
    with pytest.raises(ArrangementError, match="may not follow"):
        arm.append(Slot(idx("X5-9")))
    with pytest.raises(ArrangementError, match="may not follow"):
        Arrangement.from_names(HEBI, ["gripper"])


def test_design_variables_are_bounded():
    with pytest.raises(ArrangementError, match="extension_m = 0.9 is outside"):
        Arrangement.from_names(HEBI, ["X8-9", ("X5-link", (0.9, 0.0))])
    with pytest.raises(ArrangementError, match="twist_rad = nan is outside"):
        Arrangement.from_names(HEBI, ["X8-9", ("X5-link", (0.3, math.nan))])
    with pytest.raises(ArrangementError, match="takes 2 design variable"):
        Arrangement.from_names(HEBI, ["X8-9", ("X5-link", (0.3,))])


def test_encodings_are_the_papers():
    arm = Arrangement.from_names(HEBI, ["X8-9", ("X5-link", (0.3, 1.0)), "gripper"])
    one_hot = arm.one_hot()
    assert one_hot.shape == (10, len(HEBI))
    assert one_hot.sum() == 3 and one_hot[0, idx("X8-9")] == 1 and one_hot[3:].sum() == 0
    dv = arm.design_variables()
    assert dv.shape == (10, 2)
    assert dv[1].tolist() == pytest.approx([0.3, 1.0]) and dv[0].tolist() == [0, 0] and dv[2:].sum() == 0


def test_mass_joints_and_json_round_trip():
    arm = Arrangement.from_names(HEBI, ["X8-9", "X5-heavy-right-outside", "X5-9", ("X5-link", (0.5, 0.0)),
                                        "gripper"])
    assert arm.n_joints == 2
    assert arm.mass_kg == pytest.approx(0.48 + 0.215 + 0.36 + (0.4 * 0.5 + 0.199) + 0.2)
    assert arm.is_complete
    again = Arrangement.from_json(HEBI, arm.to_json())
    assert again.slots == arm.slots


@pytest.mark.parametrize("data, message", [
    ({"modules": "X8-9"}, "is a list of modules"),
    ([{"name": "X8-9"}, {"name": "X5-link"}], "missing design variable 'extension_m'"),
    ([{"name": "X8-9"}, {"name": "X5-link", "extension_m": "long", "twist_rad": 0}], "must be a number"),
    ([{"name": "X8-9", "colour": "red"}], "unknown field"),
    ([{"nom": "X8-9"}], "must be a module name"),
    ({"catalog": "paper-mini", "modules": ["X8-9"]}, "is for catalog 'paper-mini'"),
])
def test_bad_arrangement_json(data, message):
    with pytest.raises(ArrangementError, match=message):
        Arrangement.from_json(HEBI, data)


@pytest.mark.parametrize("name", ["paper-mini", "hebi-x"])
def test_follows_rules_is_allowed_next_at_every_prefix(name: str) -> None:
    catalog = load_catalog(name)
    rng = np.random.default_rng(0)
    agree = {True: 0, False: 0}
    for _ in range(400):
        length = int(rng.integers(0, catalog.max_modules + 2))
        indices = [int(i) for i in rng.integers(0, len(catalog), length)]
        if rng.random() < 0.5:  # half the sequences grown by the rules, so that many of them follow them
            indices = []
            for _ in range(length):
                allowed = np.flatnonzero(allowed_next(catalog, indices))
                if len(allowed) == 0:
                    break
                indices.append(int(rng.choice(allowed)))
        for limit in (None, 4):
            expected = all(allowed_next(catalog, indices[:k], limit)[i] for k, i in enumerate(indices))
            assert follows_rules(catalog, indices, limit) == expected
            agree[expected] += 1
    assert agree[True] > 50 and agree[False] > 50
