"""Choosing a run's greedy networks (the DQN's and the hybrid's `select_goals`).

Every `select_every` episodes a run scores its networks' greedy designs on the first `select_goals` goals of the
validation stream. Keeping the single best-scoring copy picks the luckiest of a dozen or so close candidates on
100 goals (a winner's curse: the chosen hybrid nets of two runs scored 95 % and 98 % there and 94.0 % and 94.5 % on
validation goals 200-400). A `Shortlist` keeps the `size` best copies instead, and at the end of the run scores
each again on the next `more_goals` validation goals; the chosen copy is the best on all of them together.
With size 1 and no more goals it is the old rule: the first copy with the best score.

The score of a copy is a dict of means over goals (numbers, or lists of numbers per weight setting); the ranking
`key` is the algorithm's (`armforge.rl.dqn.selection_key`, `armforge.rl.hybrid.selection_key`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

Score = dict[str, Any]
Key = Callable[[Score], tuple[Any, ...]]


def selection_goals(n: int, skip: int = 0) -> list[list[float]]:
    """Goals `skip` .. `skip + n` of the validation stream (armforge.experiments.streams: never a training or a
    test goal), where a run chooses its greedy networks."""
    from armforge.experiments.streams import stream  # the evaluation streams live with the experiments

    return [[float(v) for v in g] for g in stream("validation").goals(skip + n)[skip:]]


def pooled(first: Score, n_first: int, more: Score, n_more: int) -> Score:
    """The score over `n_first + n_more` goals from the scores (means) over each part."""
    def mean(a: Any, b: Any) -> Any:
        if isinstance(a, list):
            return [mean(x, y) for x, y in zip(a, b, strict=True)]
        return (a * n_first + b * n_more) / (n_first + n_more)

    return {name: mean(first[name], more[name]) for name in first}


class Shortlist:
    """The `size` best-scoring copies of a run's networks, best first (an earlier copy ahead of a later one with
    the same key). Each entry: {"episode", **score, "networks": state dicts}."""

    def __init__(self, size: int, key: Key) -> None:
        self.size, self.key = size, key
        self.entries: list[dict[str, Any]] = []

    def offer(self, episode: int, score: Score, networks: Callable[[], dict[str, Any]]) -> None:
        """Keep the networks after `episode` if `score` ranks among the best; `networks()` copies them (called only
        then)."""
        key = self.key(score)
        place = next((i for i, e in enumerate(self.entries) if key > self.key(e)), len(self.entries))
        if place < self.size:
            self.entries.insert(place, {"episode": episode, **score, "networks": networks()})
            del self.entries[self.size:]

    @property
    def best(self) -> dict[str, Any] | None:
        return self.entries[0] if self.entries else None

    def choose(self, n_goals: int, score_more: Callable[[dict[str, Any]], Score] | None,
               n_more: int) -> tuple[dict[str, Any], list[Score]]:
        """The chosen entry and, per entry, its score over all the goals: the best entry itself without more goals
        (`score_more` None or `n_more` 0), else the best after each is scored on the `n_more` further goals by
        `score_more(networks)` and pooled with its score on the first `n_goals`. The chosen entry's scores are
        then the pooled ones, with "first_goals" its score on the first goals alone."""
        if not self.entries:
            raise ValueError("no networks were scored")
        if score_more is None or n_more == 0:
            return self.entries[0], []
        firsts = [{k: v for k, v in e.items() if k not in ("episode", "networks")} for e in self.entries]
        pooled_scores = [{"episode": e["episode"], **pooled(first, n_goals, score_more(e["networks"]), n_more)}
                         for e, first in zip(self.entries, firsts, strict=True)]
        place = max(range(len(self.entries)), key=lambda i: (self.key(pooled_scores[i]), -i))
        return ({**pooled_scores[place], "first_goals": firsts[place], "networks": self.entries[place]["networks"]},
                pooled_scores)

    def state(self) -> list[dict[str, Any]]:
        return list(self.entries)

    def load(self, entries: Sequence[dict[str, Any]] | None) -> None:
        self.entries = list(entries or [])[:self.size]


def selected_from(episodes: int, chosen: Score, select_goals: int, shortlist: int, more_goals: int) -> str:
    """The metadata line saying how best-greedy.pt was chosen."""
    how = f"the best greedy score on validation goals 0-{select_goals}"
    if more_goals:
        how = (f"of the {shortlist} best greedy scores on validation goals 0-{select_goals}, the best on goals "
               f"0-{select_goals + more_goals}")
    return f"{episodes} episodes of the run; the networks after episode {chosen['episode']}, {how}"
