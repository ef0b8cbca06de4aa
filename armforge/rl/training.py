"""Training infrastructure every algorithm shares: `train()`, which dispatches by algorithm name, the
progress / stop callback protocol, and metrics. Hyperparameters live in armforge.rl.configs (no
torch), the files a run leaves (policy artifacts, checkpoints) in armforge.rl.artifacts.

The algorithm contract (stable; armforge.rl.dqn, armforge.rl.sac and armforge.rl.hybrid each provide it)::

    def train_<algo>(*, catalog: str, episodes: int, seed: int, weights: Weights,
                     hyperparameters: dict[str, Any] | None, out_dir: Path,
                     callback: Callback | None = None, resume: bool = False,
                     command: str | None = None) -> TrainResult

- `catalog` is a built-in catalog name or a TOML path; `episodes` is the TOTAL number of episodes
  (resume continues from the checkpoint up to this total); `hyperparameters` are field names of the
  algorithm's frozen config dataclass (`armforge.rl.configs.CONFIGS[algorithm]`; unknown names or
  bad values -> HyperparameterError naming the field, see `make_config`).
- `callback(progress)` is called after every episode; returning False stops training cleanly: a
  checkpoint and a policy artifact are written and `TrainResult.stopped` is True. Throttle inside the
  callback if reporting is expensive.
- Files in `out_dir`: `checkpoint.pt` (atomic, every `checkpoint_every` episodes and at the end),
  `metrics.jsonl` (one JSON object per episode, plus {"validation": ...} lines), `policy.pt` (the
  artifact written by `armforge.rl.artifacts.save_policy`, loadable with `torch.load(path, weights_only=True)`).
- `command` is recorded verbatim in the artifact's metadata (the CLI passes its own argv).

The Celery worker calls `train(...)` below directly.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from armforge.errors import ConfigError
from armforge.objective import Weights

LOADED_ARMS = 8
"""How many arms a training run's reach checker keeps loaded in PyBullet (`ReachChecker.max_bodies`, 64 by default;
the hybrid's checker and the DQN's reach process). Each body in PyBullet's world makes every pose reset of the
others dearer (timed in a hybrid run's checks: 15 us with one body loaded, ~100 us with 57), while keeping few
costs few loads again: a hybrid run's arms are nearly all new (continuous links), and a DQN run, whose arms
repeat, still ran faster with 8. The answers are the same either way: the outcomes of 1,500 hybrid episodes,
replayed, took 12.3 s with 64 and 10.1 s with 8; a 3,500-episode DQN run took 0.93 of its time
(docs/BENCHMARKS.md)."""

METRICS_NAME = "metrics.jsonl"


@dataclass(frozen=True)
class Progress:
    """What a training loop reports after each episode. Rates are over the last `window` episodes."""

    algorithm: str
    episode: int
    """Episodes finished so far (1-based count)."""
    total_episodes: int
    mean_reward: float
    """Mean undiscounted episode return over the recent window."""
    success_rate: float
    """Fraction of recent episodes whose final arrangement reached its goal."""
    episodes_per_s: float
    """Throughput of this process since it started or resumed."""
    elapsed_s: float
    validation_success: float | None = None
    """Fraction of the validation goals reached at the latest validation (None before the first)."""
    validation: list[dict[str, Any]] | None = None
    """The latest validation records: goal, arrangement, reached, objective."""
    extra: dict[str, float] = field(default_factory=dict)
    """Algorithm-specific figures (temperature, loss, ...)."""

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


Callback = Callable[[Progress], bool]
"""Called after each episode; return False to stop training cleanly (checkpoint + policy written)."""


@dataclass(frozen=True)
class TrainResult:
    """Where a finished (or stopped) run left its files, and its summary figures."""

    algorithm: str
    policy_path: Path
    checkpoint_path: Path
    metrics_path: Path
    episodes: int
    """Episodes completed in total (including those before a resume)."""
    stopped: bool
    """True when the callback asked to stop before `episodes` were done."""
    summary: dict[str, Any]

    def to_json(self) -> dict[str, Any]:
        return {"algorithm": self.algorithm, "policy_path": str(self.policy_path),
                "checkpoint_path": str(self.checkpoint_path), "metrics_path": str(self.metrics_path),
                "episodes": self.episodes, "stopped": self.stopped, "summary": self.summary}


class TrainFunction(Protocol):
    def __call__(self, *, catalog: str, episodes: int, seed: int, weights: Weights,
                 hyperparameters: dict[str, Any] | None, out_dir: Path, callback: Callback | None = None,
                 resume: bool = False, command: str | None = None) -> TrainResult: ...


ALGORITHMS: dict[str, tuple[str, str]] = {
    "dqn": ("armforge.rl.dqn", "train_dqn"),
    "sac-relaxed": ("armforge.rl.sac", "train_relaxed"),
    "hybrid": ("armforge.rl.hybrid", "train_hybrid"),
}
"""Algorithm name -> (module, function) implementing the contract above (the names of configs.CONFIGS)."""


def train(algorithm: str, *, catalog: str, episodes: int, seed: int, weights: Weights | None = None,
          hyperparameters: dict[str, Any] | None = None, out_dir: Path | str,
          callback: Callback | None = None, resume: bool = False, command: str | None = None) -> TrainResult:
    """Train one algorithm by name; raises ConfigError for an unknown name or bad settings."""
    if algorithm not in ALGORITHMS:
        raise ConfigError(f"unknown algorithm {algorithm!r} (known: {', '.join(ALGORITHMS)})")
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ConfigError(f"episodes must be an integer >= 1 (got {episodes!r})")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"seed must be a non-negative integer (got {seed!r})")
    module_name, function_name = ALGORITHMS[algorithm]
    function: TrainFunction = getattr(importlib.import_module(module_name), function_name)
    if command is None:
        command = (f"armforge.rl.training.train({algorithm!r}, catalog={catalog!r}, episodes={episodes}, "
                   f"seed={seed}, hyperparameters={hyperparameters!r})")
    return function(catalog=catalog, episodes=episodes, seed=seed, weights=weights or Weights(),
                    hyperparameters=hyperparameters, out_dir=Path(out_dir), callback=callback,
                    resume=resume, command=command)


# --- running statistics, metrics ---------------------------------------------------------------------

class RecentStats:
    """Mean return and success rate over the last `window` episodes."""

    def __init__(self, window: int = 100) -> None:
        self.returns: deque[float] = deque(maxlen=window)
        self.successes: deque[float] = deque(maxlen=window)

    def add(self, episode_return: float, success: bool) -> None:
        self.returns.append(float(episode_return))
        self.successes.append(1.0 if success else 0.0)

    @property
    def mean_reward(self) -> float:
        return float(np.mean(self.returns)) if self.returns else 0.0

    @property
    def success_rate(self) -> float:
        return float(np.mean(self.successes)) if self.successes else 0.0

    def state(self) -> dict[str, Any]:
        return {"window": self.returns.maxlen, "returns": list(self.returns),
                "successes": list(self.successes)}

    def load(self, state: Mapping[str, Any]) -> None:
        self.returns = deque((float(v) for v in state["returns"]), maxlen=int(state["window"]))
        self.successes = deque((float(v) for v in state["successes"]), maxlen=int(state["window"]))


class MetricsLog:
    """Append-only JSON-lines metrics; on resume, lines past the checkpoint's episode are dropped."""

    def __init__(self, path: Path, *, resume_from_episode: int | None = None) -> None:
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        if resume_from_episode is None:
            path.write_text("", encoding="utf-8")
        else:
            kept = []
            if path.exists():
                for line in path.read_text(encoding="utf-8").splitlines():
                    try:
                        record = json.loads(line)
                    except json.JSONDecodeError:
                        break  # a line cut short by a crash: everything after it is newer than the checkpoint
                    if int(record.get("episode", 0)) <= resume_from_episode:
                        kept.append(line)
            path.write_text("".join(f"{line}\n" for line in kept), encoding="utf-8")
        self._file = path.open("a", encoding="utf-8")

    def write(self, record: Mapping[str, Any]) -> None:
        self._file.write(json.dumps(record, allow_nan=False) + "\n")

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        self._file.close()


class Timer:
    """Episodes per second since construction (reset on resume, so rates are this process's)."""

    def __init__(self) -> None:
        self.start = time.perf_counter()
        self.count = 0

    def tick(self) -> None:
        self.count += 1

    @property
    def elapsed_s(self) -> float:
        return time.perf_counter() - self.start

    @property
    def rate(self) -> float:
        elapsed = self.elapsed_s
        return self.count / elapsed if elapsed > 0 else 0.0
