"""Hyperparameters of every learner, importable without torch (the API checks a training request with them).

One frozen dataclass per algorithm, one line of docstring per field. Each number's range is part of
its type (`Annotated[float, Bounds(...)]`), so the same declaration validates on construction, sends
a request's errors back naming the field (`HyperparameterError`, a ConfigError) and describes the
field in the API's JSON schema (`json_schema`); `__post_init__` adds only the rules that relate two
fields. `make_config(CONFIGS[algorithm], values)` builds one from a request's dict and refuses
unknown names. The ranges keep a request's cost bounded (buffer sizes, layer widths, IK restarts,
threads), so a job that would exhaust the machine is refused before it allocates anything.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Annotated, Any, Literal, TypeVar, get_args, get_origin, get_type_hints

import numpy as np

from armforge.errors import ConfigError
from armforge.reach import DEFAULT_TOLERANCE_M, GOAL_BOUND_M


class HyperparameterError(ConfigError):
    """A hyperparameter is unknown, of the wrong type or out of range; `field` names it."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field


def require(condition: bool, field: str, message: str) -> None:
    """Raise HyperparameterError(field, "<field> <message>") unless condition holds."""
    if not condition:
        raise HyperparameterError(field, f"{field} {message}")


@dataclass(frozen=True)
class Bounds:
    """The interval a number field, or each element of a tuple field, must lie in (None: unbounded);
    for a tuple field also the lengths it may have."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    """True: the value must be greater than `low`, not equal to it."""
    high_open: bool = False
    """True: the value must be less than `high`, not equal to it."""
    lengths: tuple[int, ...] = ()
    """The lengths a tuple field may have (in increasing order); empty for a number field."""

    def holds(self, value: float) -> bool:
        above = self.low is None or (value > self.low if self.low_open else value >= self.low)
        below = self.high is None or (value < self.high if self.high_open else value <= self.high)
        return above and below

    def text(self) -> str:
        """'in (0, 1]', '>= 1', ...: the interval in words."""
        low, high = _number(self.low), _number(self.high)
        if self.low is not None and self.high is not None:
            return f"in {'(' if self.low_open else '['}{low}, {high}{')' if self.high_open else ']'}"
        if self.low is not None:
            return f"{'>' if self.low_open else '>='} {low}"
        if self.high is not None:
            return f"{'<' if self.high_open else '<='} {high}"
        return "finite"


def _number(value: float | None) -> str:
    return "" if value is None else (str(int(value)) if float(value).is_integer() else repr(value))


def at_least(low: float) -> Bounds:
    return Bounds(low=low)


def positive() -> Bounds:
    return Bounds(low=0, low_open=True)


def between(low: float, high: float, *, low_open: bool = False, high_open: bool = False) -> Bounds:
    return Bounds(low=low, high=high, low_open=low_open, high_open=high_open)


def layers(low: int, high: int) -> Bounds:
    """1 to MAX_LAYERS layer widths, each in [low, high]."""
    return Bounds(low=low, high=high, lengths=tuple(range(1, MAX_LAYERS + 1)))


MAX_LAYERS = 8
"""Most hidden layers a config may list: with the width bounds, it caps the size of a network."""

UNIT = between(0, 1, low_open=True)
"""(0, 1]: learning rates, Polyak factors, discounts that may not be 0."""

# Shared between SACConfig and the SAC half of HybridConfig (a test keeps both declarations equal).
SAC_HIDDEN = layers(8, 2048)
SAC_FEATURES = between(1, 256)
SAC_ALPHA = between(0, 10, low_open=True)
SAC_ENTROPY = between(-10, 10)
SAC_BATCH = between(1, 4096)
BUFFER = between(1, 10_000_000)
LOG_STD_MIN = between(-20, 5, high_open=True)
LOG_STD_MAX = between(-20, 5, low_open=True)
TOLERANCE = between(0, 0.5, low_open=True)
IK_RESTARTS = between(0, 100)
IK_ROUNDS = between(1, 100)
ENVS = between(1, 64)
SHARE = between(0, 1)
TRAIN_GOALS = between(1, 8)
TRAIN_PAYLOAD = between(0, 10)
GOAL_WIDTH = between(4, 512)


def _is_number(value: Any, *, integer: bool) -> bool:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    try:
        return (value == int(value)) if integer else math.isfinite(value)  # 64.0 counts as 64 (JSON numbers)
    except (OverflowError, ValueError):  # an int beyond float range, a NaN or infinity
        return False


def _shown(value: Any) -> str:
    """A value for an error message, cut short (a request may send a long list)."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _checked(field: str, kind: Any, bounds: Bounds | None, value: Any) -> Any:
    """`value` as a `kind` (an integral float -> int, int -> float, list -> tuple), within its bounds;
    HyperparameterError naming the field otherwise."""
    if kind is bool:
        require(isinstance(value, bool), field, f"must be true or false (got {_shown(value)})")
        return value
    if get_origin(kind) is tuple:
        integer = get_args(kind)[0] is int
        what = "integers" if integer else "numbers"
        lengths = bounds.lengths if bounds else ()
        count = (f"{lengths[0]} to {lengths[-1]}" if lengths == tuple(range(lengths[0], lengths[-1] + 1))
                 else " or ".join(map(str, lengths)))
        require(isinstance(value, list | tuple) and len(value) in lengths
                and all(_is_number(v, integer=integer) and (bounds is None or bounds.holds(v)) for v in value),
                field, f"must be a list of {count} {what}, each {bounds.text() if bounds else 'finite'} "
                       f"(got {_shown(value)})")
        return tuple(int(v) if integer else float(v) for v in value)
    integer = kind is int
    require(_is_number(value, integer=integer), field,
            f"must be {'an integer' if integer else 'a finite number'} (got {_shown(value)})")
    number = int(value) if integer else float(value)
    if bounds is not None:
        require(bounds.holds(number), field, f"must be {bounds.text()} (got {_shown(value)})")
    return number


_FIELDS: dict[type, dict[str, tuple[Any, Bounds | None]]] = {}


def _fields(cls: type) -> dict[str, tuple[Any, Bounds | None]]:
    """Field name -> (its type without Annotated, its Bounds or None)."""
    if cls in _FIELDS:
        return _FIELDS[cls]
    fields = {}
    for name, hint in get_type_hints(cls, include_extras=True).items():
        bounds = None
        if get_origin(hint) is Annotated:
            hint, *extras = get_args(hint)
            bounds = next((e for e in extras if isinstance(e, Bounds)), None)
        fields[name] = (hint, bounds)
    _FIELDS[cls] = {f.name: fields[f.name] for f in dataclasses.fields(cls)}
    return _FIELDS[cls]


def check_fields(config: Any) -> None:
    """Check every field of a frozen config against its type and bounds, normalising it in place."""
    for name, (kind, bounds) in _fields(type(config)).items():
        value = _checked(name, kind, bounds, getattr(config, name))
        object.__setattr__(config, name, value)  # frozen: the normalised value (1 -> 1.0, list -> tuple)


# --- the task mix (shared by the conditioned learners) ---------------------------------------------------


@dataclass(frozen=True)
class TaskMixConfig:
    """What a conditioned learner trains on and how many episodes it steps together: the fields DQNConfig
    and HybridConfig share (declared once here; a request names them flat, like every other field)."""

    envs: Annotated[int, ENVS] = 8
    """Episodes stepped together: one batched forward pass chooses all their actions."""
    sample_weights: bool = True
    """Draw each episode's weights (armforge.rl.tasks.WeightMix); false: every episode has the run's weights."""
    multi_goal_share: Annotated[float, SHARE] = 0.3
    """Share of training tasks with 2 to max_train_goals goals (the others have one)."""
    max_train_goals: Annotated[int, TRAIN_GOALS] = 3
    """Most goals in a training task."""
    axis_share: Annotated[float, SHARE] = 0.3
    """Share of training tasks whose goals ask for a tool axis (mostly pointing down)."""
    payload_share: Annotated[float, SHARE] = 0.25
    """Share of training tasks with a payload at the tool point."""
    max_payload_kg: Annotated[float, TRAIN_PAYLOAD] = 0.5
    """Largest training payload (kg; drawn uniformly up to it)."""
    goal_width: Annotated[int, GOAL_WIDTH] = 32
    """Width of the set encoder over a task's goals (armforge.rl.networks)."""


# --- DQN ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _DQNFields:
    """The DQN's own hyperparameters (defaults follow the paper and its reference snapshot)."""

    hidden: Annotated[tuple[int, ...], layers(1, 4096)] = (128, 128)
    """Widths of the fully connected ReLU layers."""
    learning_rate: Annotated[float, UNIT] = 1e-3
    """Adam step size."""
    batch_size: Annotated[int, between(1, 65536)] = 128
    """Transitions per gradient step."""
    buffer_size: Annotated[int, BUFFER] = 100_000
    """Replay capacity in transitions."""
    gamma: Annotated[float, between(0, 1)] = 1.0
    """Discount; episodes are at most max_modules steps, so the paper uses 1."""
    learning_starts: Annotated[int, at_least(1)] = 256
    """Transitions stored before the first gradient step."""
    train_every: Annotated[int, at_least(1)] = 4
    """Environment steps between gradient steps (2 in the runs of the shipped DQN files; docs/BENCHMARKS.md,
    "Training throughput")."""
    target_update_every: Annotated[int, at_least(1)] = 100
    """Gradient steps between hard copies of the online net into the target net (200 in the shipped DQN
    files' runs: the same 400 environment steps between copies)."""
    max_grad_norm: Annotated[float, positive()] = 10.0
    """Gradient-norm clip."""
    temperature_start: Annotated[float, positive()] = 0.5
    """Boltzmann temperature t0 at episode 0."""
    temperature_min: Annotated[float, positive()] = 0.01
    """Boltzmann temperature floor t_min (at most temperature_start)."""
    temperature_decay: Annotated[float, positive()] = 1000.0
    """Decay constant of the temperature, in episodes."""
    random_episodes: Annotated[int, at_least(0)] = 500
    """Initial episodes with uniform choice over valid actions."""
    her: bool = True
    """Store failed episodes again with the achieved end-effector position as goal."""
    double_dqn: bool = True
    """Bootstrap with the online net's argmax valued by the target net."""
    validate_every: Annotated[int, at_least(1)] = 50
    """Episodes between greedy validations on the paper's five goals."""
    checkpoint_every: Annotated[int, at_least(1)] = 250
    """Episodes between checkpoints (one is always written at the end)."""
    tolerance_m: Annotated[float, TOLERANCE] = DEFAULT_TOLERANCE_M
    """Reach tolerance eps_p in m."""
    torch_threads: Annotated[int, between(1, 64)] = 1
    """torch intra-op threads (1 keeps runs deterministic and polite on a shared machine)."""
    ik_restarts: Annotated[int, IK_RESTARTS] = 6
    """Random IK restarts per reach check during training (6 = the check designs are verified with)."""
    ik_rounds: Annotated[int, IK_ROUNDS] = 6
    """IK + reset rounds per start during training."""
    ik_pose_restarts: Annotated[int, IK_RESTARTS] = 4
    """Random IK restarts per reach check of a goal with a tool axis during training (10 = the check designs
    are verified with, and the shipped DQN files' runs)."""
    overlap_checks: bool = True
    """An environment whose action finishes its arm waits one vector step for that arm's reach check, which
    runs (in the reach process) beside the next vector step's gradient steps and actions; its episode enters
    the replay one vector step later. False (the shipped DQN files' runs): every environment steps at once, each waiting
    for its check."""
    goal_m: Annotated[tuple[float, ...], Bounds(-GOAL_BOUND_M, GOAL_BOUND_M, lengths=(0, 3))] = ()
    """A fixed training goal (x, y, z) in m (every task that one position); empty: the task mix below."""
    hindsight_weights: Annotated[int, between(0, 8)] = 0
    """Extra copies of every stored transition under other weights drawn from the mix (rewards recomputed)."""
    select_goals: Annotated[int, between(0, 1000)] = 0
    """Goals of the validation stream on which the net's screened greedy designs are scored at every weight
    setting of armforge.rl.dqn.SELECTION_WEIGHTS, every `select_every` episodes; the best-scoring net
    (`armforge.rl.dqn.selection_key`: issue 14's greedy success targets met first, then F at the default
    weights) is also written as best-greedy.pt. 0: off. policy.pt is the same."""
    select_every: Annotated[int, at_least(1)] = 500
    """Episodes between those scorings (one is always made at the end)."""
    select_shortlist: Annotated[int, between(1, 50)] = 1
    """With select_goals (no effect without): copies of the net kept, the best-scoring ones
    (armforge.rl.selection.Shortlist)."""
    select_more_goals: Annotated[int, between(0, 1000)] = 0
    """With select_goals: the kept copies are scored again at the end of the run on the next `select_more_goals`
    validation goals, and best-greedy.pt is the best on all of them together. 0: the best on the first ones."""


@dataclass(frozen=True)
class DQNConfig(TaskMixConfig, _DQNFields):
    """DQN hyperparameters: its own (_DQNFields), then the task mix (TaskMixConfig), in that order (a dataclass
    lists the fields of its last base first)."""

    def __post_init__(self) -> None:
        check_fields(self)
        require(self.temperature_min <= self.temperature_start, "temperature_min",
                "must be at most temperature_start")

    def temperature(self, episode: int) -> float:
        """Boltzmann temperature at an episode index (0-based)."""
        return self.temperature_min + (self.temperature_start - self.temperature_min) * math.exp(
            -episode / self.temperature_decay)


# --- SAC ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SACConfig:
    """SAC hyperparameters (the relaxed link-design trainer, and the SAC half of the hybrid)."""

    hidden: Annotated[tuple[int, ...], SAC_HIDDEN] = (128, 128)
    """Widths of the hidden ReLU layers of the actor and of each critic."""
    feature_size: Annotated[int, SAC_FEATURES] = 8
    """Features per slot after its module type's pre-processing layer (paper III-A)."""
    actor_lr: Annotated[float, UNIT] = 1e-3
    """Adam learning rate of the actor."""
    critic_lr: Annotated[float, UNIT] = 1e-3
    """Adam learning rate of the twin critics."""
    alpha_lr: Annotated[float, UNIT] = 1e-3
    """Adam learning rate of log(alpha), the entropy temperature."""
    initial_alpha: Annotated[float, SAC_ALPHA] = 0.05
    """Entropy temperature alpha at the start (eq. 2)."""
    target_entropy_per_dim: Annotated[float, SAC_ENTROPY] = -1.0
    """Target policy entropy per action dimension, in nats of the squashed unit action."""
    gamma: Annotated[float, UNIT] = 1.0
    """Discount; 1 because episodes are short and finite (the paper's setting)."""
    tau: Annotated[float, UNIT] = 0.01
    """Polyak factor: target <- (1 - tau) * target + tau * online after each update."""
    batch_size: Annotated[int, SAC_BATCH] = 128
    """Transitions per gradient step."""
    buffer_size: Annotated[int, BUFFER] = 50_000
    """Replay capacity in transitions (HER copies included; at least batch_size)."""
    random_steps: Annotated[int, at_least(0)] = 600
    """Uniform random actions for the first K environment steps."""
    updates_per_step: Annotated[int, between(1, 16)] = 1
    """Gradient steps per environment step once the buffer holds a batch."""
    log_std_min: Annotated[float, LOG_STD_MIN] = -5.0
    """Lower clamp of the actor's log standard deviation (below log_std_max)."""
    log_std_max: Annotated[float, LOG_STD_MAX] = 1.0
    """Upper clamp of the actor's log standard deviation."""
    her: bool = True
    """Store each failed episode again with its achieved sums as the goal (paper III-C)."""
    links: Annotated[int, between(1, 10)] = 3
    """Links per LinkDesign episode."""
    range_halfwidth: Annotated[float, between(0, 0.5, low_open=True, high_open=True)] = 0.05
    """Half-width of the goal range, as a fraction of the largest possible sum."""
    validate_every: Annotated[int, at_least(1)] = 50
    """Greedy validation on the fixed validation ranges every this many episodes."""
    checkpoint_every: Annotated[int, at_least(1)] = 100
    """Atomic checkpoint every this many episodes (and at the end)."""
    stats_window: Annotated[int, at_least(1)] = 100
    """Episodes over which Progress reports mean reward and success rate."""

    def __post_init__(self) -> None:
        check_fields(self)
        require(self.buffer_size >= self.batch_size, "buffer_size", "must be at least batch_size")
        require(self.log_std_min < self.log_std_max, "log_std_min", "must be below log_std_max")


# --- hybrid ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _HybridFields:
    """The hybrid's own hyperparameters."""

    hidden: Annotated[tuple[int, ...], SAC_HIDDEN] = (64, 64)
    """Widths of the hidden ReLU layers of the DQN, the actor and each critic. (128, 128) until 2026-12-18, and in
    the shipped hebi-x-hybrid's run: 64-wide layers train faster (the gradient steps are mostly matrix products)
    and learned at least as well on validation (docs/BENCHMARKS.md, "Latest for the hybrid: 64-wide networks")."""
    feature_size: Annotated[int, SAC_FEATURES] = 8
    """Features per slot after its module type's pre-processing layer (paper III-A)."""
    dqn_lr: Annotated[float, UNIT] = 1e-3
    """Adam learning rate of the DQN."""
    actor_lr: Annotated[float, UNIT] = 1e-3
    """Adam learning rate of the SAC actor."""
    critic_lr: Annotated[float, UNIT] = 1e-3
    """Adam learning rate of the SAC critics."""
    alpha_lr: Annotated[float, UNIT] = 1e-3
    """Adam learning rate of log(alpha)."""
    initial_alpha: Annotated[float, SAC_ALPHA] = 0.05
    """SAC entropy temperature at the start."""
    target_entropy_per_dim: Annotated[float, SAC_ENTROPY] = -1.0
    """SAC target entropy per link variable, in nats of the squashed unit action."""
    log_std_min: Annotated[float, LOG_STD_MIN] = -5.0
    """Lower clamp of the actor's log standard deviation (below log_std_max)."""
    log_std_max: Annotated[float, LOG_STD_MAX] = 1.0
    """Upper clamp of the actor's log standard deviation."""
    gamma: Annotated[float, UNIT] = 1.0
    """Discount; episodes are at most max_modules steps (the paper's 1)."""
    tau: Annotated[float, UNIT] = 0.01
    """Polyak factor of the SAC critic targets."""
    target_update_every: Annotated[int, at_least(1)] = 200
    """Gradient steps between hard copies of the DQN into its target."""
    batch_size: Annotated[int, SAC_BATCH] = 128
    """Transitions per gradient step."""
    buffer_size: Annotated[int, BUFFER] = 100_000
    """Replay capacity in transitions (HER copies included; at least batch_size)."""
    learning_starts: Annotated[int, at_least(1)] = 256
    """Transitions stored before the first gradient step."""
    train_every: Annotated[int, at_least(1)] = 2
    """Environment steps between gradient steps, before episode `later_from`."""
    later_train_every: Annotated[int, at_least(0)] = 0
    """Environment steps between gradient steps from episode `later_from` on; 0 (the default): `train_every`
    throughout. Fewer steps after the start train faster (a 6,000-episode run with 4 from episode 1,500 took 0.83
    of the time), but learned worse on one of two seeds measured (docs/BENCHMARKS.md, "Fewer gradient steps after
    the first 1,500 episodes"), so it is not the default."""
    later_from: Annotated[int, at_least(0)] = 1500
    """Episode index (0-based) from which `later_train_every` applies."""
    max_grad_norm: Annotated[float, positive()] = 10.0
    """Gradient-norm clip of the DQN."""
    temperature_start: Annotated[float, positive()] = 0.5
    """Boltzmann temperature of the module choice at episode 0."""
    temperature_min: Annotated[float, positive()] = 0.01
    """Boltzmann temperature floor (at most temperature_start)."""
    temperature_decay: Annotated[float, positive()] = 1000.0
    """Decay constant of the temperature, in episodes."""
    random_episodes: Annotated[int, at_least(0)] = 500
    """Initial episodes with uniform modules and uniform link variables (the SAC's first K steps)."""
    her: bool = True
    """Store failed episodes again with the achieved end-effector position as goal."""
    validate_every: Annotated[int, at_least(1)] = 50
    """Episodes between greedy validations on the paper's five goals."""
    checkpoint_every: Annotated[int, at_least(1)] = 250
    """Episodes between checkpoints (one is always written at the end)."""
    tolerance_m: Annotated[float, TOLERANCE] = DEFAULT_TOLERANCE_M
    """Reach tolerance eps_p in m."""
    ik_restarts: Annotated[int, IK_RESTARTS] = 6
    """Random IK restarts per reach check during training (2 made reachable arms look unreachable to the DQN)."""
    ik_rounds: Annotated[int, IK_ROUNDS] = 6
    """IK + reset rounds per start during training."""
    stats_window: Annotated[int, at_least(1)] = 100
    """Episodes over which Progress reports mean reward and success rate."""
    azimuth_invariant: bool = False
    """The networks read each goal turned about the base's vertical axis onto the x axis, as (horizontal
    distance, 0, height) (`armforge.rl.hybrid.canonical_goals`). An arm whose first module is an actuator at the
    base turns a full circle there (its joint range is 2 pi), so it reaches a goal exactly when it reaches the
    goal turned about that axis: one goal position stands for a whole circle of them."""
    demo_share: Annotated[float, SHARE] = 0.0
    """Share of the episodes after `random_episodes` that play a demonstration instead of exploring: the
    arm the catalog's default designer (the verified search, `armforge.designers.facade.design`) builds for
    the episode's goal and weights, its links as fitted, stepped through the environment like any other
    episode (its rewards are the environment's). 0: none."""
    demo_imitation: Annotated[float, between(0, 100)] = 0.0
    """Weight of behaviour cloning in the SAC actor's loss (`armforge.rl.hybrid.link_imitation`): the squared
    distance of its link from a demonstration's, over `demo_batch` demonstrated links drawn at each gradient
    step. The critic alone shapes the actor too loosely for a fitted link: a two-joint arm reaches a goal only
    with a link within about the tolerance of the fitted one. 0: off."""
    demo_batch: Annotated[int, SAC_BATCH] = 64
    """Demonstrated links per behaviour-cloning term (with `demo_imitation`), and demonstrated module choices
    per large-margin term (with `demo_margin`)."""
    demo_margin: Annotated[float, between(0, 1)] = 0.0
    """Margin of a large-margin term in the DQN's loss for the demonstrations' module choices
    (`armforge.rl.hybrid.choice_margin`, DQfD's supervised loss): the mean over `demo_batch` demonstrated steps
    of max over valid modules k of (Q(s, k) + margin [k is not the demonstrated one]) - Q(s, demonstrated). It is
    0 once the demonstrated module's value leads every other by the margin, so the greedy DQN builds the arms the
    search builds, whose links the behaviour cloning taught. 0: off."""
    demo_margin_weight: Annotated[float, between(0, 100)] = 1.0
    """Weight of that term in the DQN's loss (with `demo_margin`)."""
    select_goals: Annotated[int, between(0, 1000)] = 0
    """Goals of the validation stream on which the networks' screened greedy designs are scored at the run's
    weights every `select_every` episodes; the best-scoring networks (`armforge.rl.hybrid.selection_key`) are
    also written as best-greedy.pt. 0: off. policy.pt is the same either way."""
    select_every: Annotated[int, at_least(1)] = 500
    """Episodes between those scorings (one is always made at the end)."""
    select_shortlist: Annotated[int, between(1, 50)] = 1
    """With select_goals (no effect without): copies of the networks kept, the best-scoring ones
    (armforge.rl.selection.Shortlist)."""
    select_more_goals: Annotated[int, between(0, 1000)] = 0
    """With select_goals: the kept copies are scored again at the end of the run on the next `select_more_goals`
    validation goals, and best-greedy.pt is the best on all of them together. 0: the best on the first ones."""
    sample_tasks: bool = False
    """Draw each episode's task from the task mix (multi_goal_share, max_train_goals, axis_share, payload_share,
    max_payload_kg: several goals, tool axes, a payload) and let the networks read it through a set encoder of
    width goal_width (armforge.rl.networks.SetEncoder, one per network); failed episodes are relabelled with the
    poses the arm achieved (armforge.rl.tasks.hindsight_task). False (the default, what the shipped hebi-x-hybrid
    trained with): one-goal tasks uniform in the paper's box, the networks reading the goal's position."""


@dataclass(frozen=True)
class HybridConfig(TaskMixConfig, _HybridFields):
    """Hyperparameters of the joint DQN + SAC designer: its own (_HybridFields), then the task mix
    (TaskMixConfig), in that order. The hybrid steps one environment (`envs` has no effect), and reads the task
    mix's other fields only with `sample_tasks`."""

    sample_weights: bool = False
    """Draw each episode's weights (armforge.rl.tasks.WeightMix) and let the networks read them; false (the
    default, what the shipped hebi-x-hybrid trained with): every episode has the run's weights."""

    def __post_init__(self) -> None:
        check_fields(self)
        require(self.temperature_min <= self.temperature_start, "temperature_min",
                "must be at most temperature_start")
        self.sac()  # the rules relating SAC fields are SACConfig's, under the same names

    def sac(self) -> SACConfig:
        """The SAC settings inside this config, as the SAC learner takes them."""
        return SACConfig(hidden=self.hidden, feature_size=self.feature_size, actor_lr=self.actor_lr,
                         critic_lr=self.critic_lr, alpha_lr=self.alpha_lr, initial_alpha=self.initial_alpha,
                         target_entropy_per_dim=self.target_entropy_per_dim, gamma=self.gamma, tau=self.tau,
                         batch_size=self.batch_size, buffer_size=self.buffer_size,
                         log_std_min=self.log_std_min, log_std_max=self.log_std_max)

    def steps_per_update(self, episode: int) -> int:
        """Environment steps between gradient steps at an episode index (0-based)."""
        if self.later_train_every and episode >= self.later_from:
            return self.later_train_every
        return self.train_every

    def temperature(self, episode: int) -> float:
        """Boltzmann temperature at an episode index (0-based)."""
        return self.temperature_min + (self.temperature_start - self.temperature_min) * float(
            np.exp(-episode / self.temperature_decay))


# --- by algorithm name -------------------------------------------------------------------------------

Algorithm = Literal["dqn", "sac-relaxed", "hybrid"]
"""The algorithm names `armforge.rl.training.train` dispatches on."""

Config = DQNConfig | SACConfig | HybridConfig

CONFIGS: dict[str, type[Config]] = {"dqn": DQNConfig, "sac-relaxed": SACConfig, "hybrid": HybridConfig}
"""Algorithm name -> its hyperparameter dataclass (the keys are `Algorithm`'s values, in order)."""

_TEMPERATURES = ("temperature_min", "temperature_start")
_SAC_RULES = (("buffer_size", "batch_size"), ("log_std_min", "log_std_max"))
RELATED_FIELDS: dict[type[Config], tuple[tuple[str, str], ...]] = {
    DQNConfig: (_TEMPERATURES,), SACConfig: _SAC_RULES, HybridConfig: (_TEMPERATURES, *_SAC_RULES)}
"""The pairs of fields a rule in `__post_init__` relates (each may lie in its bounds, the pair still
be refused); the error names the first of the pair. JSON Schema states bounds, not these rules."""

FIELDS_ADDED: dict[type[Config], dict[str, Any]] = {DQNConfig: {"ik_pose_restarts": 10, "overlap_checks": False}}
"""Fields added to a config after runs were made without them, each with what those runs did (a field added with
its default off needs no entry: its default is what they did). A checkpoint or a stored complete config without
such a field is read with this value."""


def as_stored(algorithm: str, values: Mapping[str, Any]) -> dict[str, Any]:
    """A complete config stored before some of its fields existed (a training job's row, written at submission):
    `values`, with each field added since (`FIELDS_ADDED`) as the runs of its day had it."""
    cls = CONFIGS.get(algorithm)
    return {**(FIELDS_ADDED.get(cls, {}) if cls is not None else {}), **values}


C = TypeVar("C", bound=Config)


def make_config(cls: type[C], values: Mapping[str, Any] | None) -> C:
    """A config from a request's dict (JSON values: lists for tuples); HyperparameterError naming the
    first unknown, mistyped or out-of-range field."""
    values = dict(values or {})
    known = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(values) - set(known))
    if unknown:
        names = ", ".join(name[:40] for name in unknown[:5]) + (f" and {len(unknown) - 5} more" * (len(unknown) > 5))
        raise HyperparameterError(unknown[0], f"unknown hyperparameter(s) {names} (known: {', '.join(known)})")
    return cls(**values)


def config_for(algorithm: str, values: Mapping[str, Any] | None) -> Config:
    """The validated config of an algorithm given by name; ConfigError for an unknown algorithm."""
    if algorithm not in CONFIGS:
        raise ConfigError(f"unknown algorithm {algorithm!r} (known: {', '.join(CONFIGS)})")
    return make_config(CONFIGS[algorithm], values)


# --- as JSON Schema (the API documents each algorithm's hyperparameters with it) ------------------------


def field_docs(cls: type) -> dict[str, str]:
    """Field name -> the docstring under it in the body of the class that declares it (the class itself
    or a base, e.g. TaskMixConfig); {} for a class whose source is not available."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if klass is object:
            continue
        try:
            body = ast.parse(inspect.getsource(klass)).body[0]
        except (OSError, TypeError):
            continue
        assert isinstance(body, ast.ClassDef)
        docs |= {stmt.target.id: after.value.value.strip()
                 for stmt, after in zip(body.body, body.body[1:], strict=False)
                 if isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name)
                 and isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant)
                 and isinstance(after.value.value, str)}
    return docs


def _number_schema(integer: bool, bounds: Bounds | None) -> dict[str, Any]:
    schema: dict[str, Any] = {"type": "integer" if integer else "number"}
    if bounds is not None and bounds.low is not None:
        schema["exclusiveMinimum" if bounds.low_open else "minimum"] = bounds.low
    if bounds is not None and bounds.high is not None:
        schema["exclusiveMaximum" if bounds.high_open else "maximum"] = bounds.high
    return schema


def json_schema(cls: type[Config]) -> dict[str, Any]:
    """A JSON Schema of a config's fields as a request sends them: every field optional, its type,
    bounds, default and docstring; no other names. The rules relating fields (`RELATED_FIELDS`) are
    in the descriptions only."""
    docs = field_docs(cls)
    properties: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        kind, bounds = _fields(cls)[f.name]
        if kind is bool:
            schema: dict[str, Any] = {"type": "boolean"}
        elif get_origin(kind) is tuple:
            lengths = bounds.lengths if bounds else ()
            schema = {"type": "array", "items": _number_schema(get_args(kind)[0] is int, bounds)}
            if lengths == tuple(range(lengths[0], lengths[-1] + 1)):
                schema |= {"minItems": lengths[0], "maxItems": lengths[-1]}
            else:
                schema["anyOf"] = [{"minItems": n, "maxItems": n} for n in lengths]
        else:
            schema = _number_schema(kind is int, bounds)
        default = f.default
        schema["default"] = list(default) if isinstance(default, tuple) else default
        if f.name in docs:
            schema["description"] = docs[f.name]
        properties[f.name] = schema
    return {"type": "object", "properties": properties, "additionalProperties": False}
