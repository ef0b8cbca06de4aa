"""The shortlist a run chooses its greedy networks from (armforge.rl.selection)."""

from __future__ import annotations

import numpy as np
import pytest

from armforge.experiments.streams import goals
from armforge.rl.selection import Shortlist, pooled, selected_from, selection_goals


def _key(score: dict) -> tuple:
    return score["success"] >= 0.95, score["objective"]


def _offer(shortlist: Shortlist, episode: int, success: float, objective: float) -> None:
    shortlist.offer(episode, {"success": success, "objective": objective}, lambda: {"net": episode})


def test_the_shortlist_keeps_the_best_scores_best_first_and_copies_only_what_it_keeps() -> None:
    shortlist = Shortlist(3, _key)
    copied = []
    for episode, success, objective in [(1, 0.9, 0.9), (2, 0.96, 0.7), (3, 0.95, 0.8), (4, 0.97, 0.7),
                                        (5, 0.5, 0.99), (6, 0.99, 0.75)]:
        shortlist.offer(episode, {"success": success, "objective": objective},
                        lambda e=episode: copied.append(e) or {"net": e})
    assert [e["episode"] for e in shortlist.entries] == [3, 6, 2]
    assert 5 not in copied and 4 in copied  # 5 never ranked; 4 did (tied with 2, behind it), then fell out
    assert shortlist.best is not None and shortlist.best["networks"] == {"net": 3}


def test_a_later_copy_with_the_same_key_stays_behind_so_size_one_is_the_first_best() -> None:
    one = Shortlist(1, _key)
    for episode in (1, 2, 3):
        _offer(one, episode, 0.96, 0.8)
    assert [e["episode"] for e in one.entries] == [1]
    chosen, rescored = one.choose(100, None, 0)
    assert chosen["episode"] == 1 and rescored == []


def test_choose_pools_the_scores_on_the_further_goals_and_takes_the_best_of_them() -> None:
    shortlist = Shortlist(3, _key)
    _offer(shortlist, 10, 0.98, 0.80)  # the luckiest on the first goals
    _offer(shortlist, 20, 0.96, 0.79)
    _offer(shortlist, 30, 0.90, 0.85)
    more = {10: {"success": 0.90, "objective": 0.70}, 20: {"success": 0.96, "objective": 0.78},
            30: {"success": 1.0, "objective": 0.9}}
    chosen, rescored = shortlist.choose(100, lambda networks: more[networks["net"]], 300)
    assert [s["episode"] for s in rescored] == [10, 20, 30]
    assert rescored[0]["success"] == pytest.approx((0.98 * 100 + 0.90 * 300) / 400)
    # 30: 0.975 success over the 400 goals now meets the target, at the best F
    assert chosen["episode"] == 30 and chosen["networks"] == {"net": 30}
    assert chosen["success"] == pytest.approx(0.975) and chosen["first_goals"] == {"success": 0.9, "objective": 0.85}
    with pytest.raises(ValueError, match="no networks"):
        Shortlist(2, _key).choose(100, None, 0)


def test_pooled_means_weigh_each_part_by_its_goals_elementwise_for_lists() -> None:
    got = pooled({"success": 1.0, "per_weights": [1.0, 0.5]}, 1, {"success": 0.0, "per_weights": [0.0, 1.0]}, 3)
    assert got == {"success": 0.25, "per_weights": [0.25, 0.875]}


def test_the_state_round_trips_and_loading_trims_to_the_size() -> None:
    shortlist = Shortlist(3, _key)
    for episode in (1, 2, 3):
        _offer(shortlist, episode, 0.96, 0.8 - episode / 100)
    again = Shortlist(2, _key)
    again.load(shortlist.state())
    assert [e["episode"] for e in again.entries] == [1, 2]
    again.load(None)
    assert again.entries == []


def test_the_further_goals_follow_the_selection_goals_in_the_validation_stream() -> None:
    first, more = selection_goals(5), selection_goals(3, skip=5)
    assert np.allclose(first + more, np.array(goals("validation", 8)))
    test_goals = np.array(goals("test", 50))
    assert not any(np.allclose(g, t) for g in first + more for t in test_goals)


def test_the_metadata_line_says_how_the_networks_were_chosen() -> None:
    assert selected_from(9000, {"episode": 4500}, 100, 1, 0) == (
        "9000 episodes of the run; the networks after episode 4500, the best greedy score on validation goals 0-100")
    assert "of the 5 best greedy scores on validation goals 0-100, the best on goals 0-200" in selected_from(
        9000, {"episode": 4500}, 100, 5, 100)
