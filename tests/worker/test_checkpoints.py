"""Which local checkpoint a resuming worker trusts: its note, else the episode the file records."""

from __future__ import annotations

import json
from pathlib import Path

from armforge.rl.artifacts import save_checkpoint
from worker.checkpoints import _note, _signature, local_episode


def test_a_checkpoint_written_just_before_its_worker_died_counts_by_its_own_episode(tmp_path: Path) -> None:
    path = tmp_path / "checkpoint.pt"
    assert local_episode(path) is None  # nothing there
    save_checkpoint(path, {"episode": 20, "total_steps": 100})
    signature = _signature(path)
    assert signature is not None
    _note(path, signature, 20)
    assert local_episode(path) == 20
    # The trainer replaces the file at episode 40; the worker is killed before its callback notes it.
    save_checkpoint(path, {"episode": 40, "total_steps": 200})
    assert json.loads((tmp_path / "checkpoint.pt.episode.json").read_text())["episode"] == 20  # a stale note
    assert local_episode(path) == 40
    (tmp_path / "checkpoint.pt.episode.json").unlink()
    assert local_episode(path) == 40  # no note at all
    path.write_bytes(b"not a checkpoint")
    assert local_episode(path) is None
