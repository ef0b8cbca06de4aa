"""The hybrid designer: a DQN picks the next module or the link group, a SAC sets the link's
(extension, twist), both trained together on the real IK task (HybridArm-v0) with HER.

This is parameterised-action RL (the shape of P-DQN): the DQN has one output per catalog module;
its output for the continuous link is the value of "a link, shaped the way the SAC actor would
shape it". The update rules (docs/ALGORITHMS.md, H1-H5), for a batch of transitions
(s, k, u, r, s', d) with a one-step bootstrap shared by both learners:

- y = r + gamma (1 - d) min(1, Qbar(s', k*)),  k* = argmax over valid k of Q(s', k)   (H1, double DQN)
- DQN, discrete k:   minimise huber(Q(s, k) - y)                                  (H2)
- DQN, link output:  minimise huber(Q(s, L) - min_i Qbar_c,i(s, tanh(mu(s))))     (H3, where L is valid)
- SAC critics, on link transitions: minimise sum_i (Q_c,i(s, u) - y)^2            (H4)
- SAC actor and temperature, where L is valid: the usual SAC objectives            (H5)

What the networks read besides the arm (`Layout`): one goal's position by default; with HybridConfig.sample_tasks
the whole task (its goals through a set encoder per network, armforge.rl.networks.SetEncoder, and its task-wide
features), drawn per episode from the DQN's task mix and relabelled over tasks (armforge.rl.dqn.hindsight); with
sample_weights also the weights.

With demonstrations (HybridConfig.demo_*), two supervised terms join: behaviour cloning of the demonstrated
links in the actor's loss (`link_imitation`) and a large-margin term for the demonstrated module choices in
the DQN's (`choice_margin`, DQfD's).

Read top to bottom: networks, the policy object used by `armforge.designers.facade`, the learner,
then `train_hybrid` (the contract of armforge/rl/training.py). The hyperparameters are
armforge.rl.configs.HybridConfig.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from armforge.arrangement import Arrangement
from armforge.catalog import Catalog, load_catalog
from armforge.errors import PolicyError
from armforge.goal import Goal
from armforge.objective import DEFAULT_WEIGHTS, Weights
from armforge.reach import IKSettings, ReachChecker
from armforge.reach.bounds import prefix_screen
from armforge.rl.artifacts import (
    CHECKPOINT_NAME,
    POLICY_NAME,
    PolicyArtifact,
    load_checkpoint,
    numpy_rng_state,
    policy_metadata,
    restore_numpy_rng,
    save_checkpoint,
    save_policy,
)
from armforge.rl.configs import HybridConfig, make_config
from armforge.rl.dqn import BEST_GREEDY_NAME, SELECTION_SUCCESS, hindsight, masked
from armforge.rl.envs.hybrid import SLOT_VARIABLES, HybridArmEnv, clip_link_values, encode_variables, hybrid_mask
from armforge.rl.envs.link_design import continuous_link
from armforge.rl.envs.modular import VALIDATION_GOALS_M, encode
from armforge.rl.networks import mlp
from armforge.rl.optim import FlatAdam, load_adam_state
from armforge.rl.replay import ReplayBuffer, Step, hindsight_goal
from armforge.rl.rollout import Screen, greedy_rollout, rollout_objective
from armforge.rl.sac import (
    Actor,
    Inputs,
    SACLearner,
    VariableEncoder,
    check_resumable,
    from_bounds,
    goal_encoder,
    seeded_torch,
    single_thread,
    state_features,
    to_bounds,
)
from armforge.rl.selection import Shortlist, selected_from, selection_goals
from armforge.rl.tasks import (
    GOAL_FEATURES,
    TASK_FEATURES,
    WEIGHT_FEATURES,
    Condition,
    TrainingTasks,
    WeightMix,
    cost_bound,
    reward_scale,
    task_mix,
    weight_features,
)
from armforge.rl.training import (
    LOADED_ARMS,
    METRICS_NAME,
    Callback,
    MetricsLog,
    Progress,
    RecentStats,
    Timer,
    TrainResult,
)
from armforge.rl.vector import Episode
from armforge.rl.vector import Step as EpisodeStep
from armforge.task import MAX_GOALS, Task

ALGORITHM = "hybrid"
PARALLEL = len(os.sched_getaffinity(0)) > 1
"""Whether a learner runs the SAC's half of each update on a second thread (`_Learner.update`): where this
process may use more than one core. Either way the update computes the same tensors."""
CONDITIONED_INPUTS = ["arrangement", "goal", "weights"]
"""What a hybrid trained with `sample_weights` reads (artifact metadata "inputs"); older ones read no weights."""
TASK_INPUTS = ["arrangement", "task"]
"""What a hybrid trained with `sample_tasks` reads (with "weights" too when it also samples them)."""

# --- networks ----------------------------------------------------------------------------------------


class HybridQNet(nn.Module):
    """DQN over catalog modules (Fig. 1A) whose input also carries the processed design variables."""

    def __init__(self, context_dim: int, encoder: VariableEncoder, hidden: Sequence[int], n_actions: int,
                 goal_width: int = 0) -> None:
        super().__init__()
        self.encoder = encoder
        self.goals = goal_encoder(goal_width)
        """The set encoder over a task's goals (a hybrid trained with `sample_tasks`), else None."""
        self.body = mlp([context_dim + encoder.out_dim + goal_width, *hidden, n_actions])

    def forward(self, x: Inputs) -> torch.Tensor:
        """Q-values (B, n_modules)."""
        return self.body(state_features(x, self.encoder, self.goals))  # type: ignore[no-any-return]


@dataclass(frozen=True)
class Layout:
    """Sizes of one catalog's hybrid state: slots, modules, and the continuous link's index."""

    max_modules: int
    n_modules: int
    link_index: int
    conditioned: bool = False
    """Whether the context also holds the weights' features (a policy trained with `sample_weights`)."""
    azimuth_invariant: bool = False
    """Whether the networks read goals turned onto the x axis (`canonical_goals`; HybridConfig.azimuth_invariant)."""
    goal_width: int = 0
    """Width of each network's set encoder over the task's goals: > 0 for a policy trained with `sample_tasks`
    (HybridConfig.goal_width), which reads the task; 0 for one that reads one goal's position."""

    @property
    def task_conditioned(self) -> bool:
        return self.goal_width > 0

    @property
    def weight_dim(self) -> int:
        """Width of the weights' features in the context (0 when not conditioned)."""
        return WEIGHT_FEATURES if self.conditioned else 0

    @property
    def context_dim(self) -> int:
        return self.max_modules * self.n_modules + (TASK_FEATURES if self.task_conditioned else 3) + self.weight_dim

    @property
    def state_dim(self) -> int:
        return self.max_modules * (self.n_modules + SLOT_VARIABLES)

    def condition_fields(self) -> dict[str, tuple[tuple[int, ...], Any]]:
        """The replay fields of what the networks read besides the arm (`condition`)."""
        fields: dict[str, tuple[tuple[int, ...], Any]] = (
            {"goals": ((MAX_GOALS, GOAL_FEATURES), np.float32), "task": ((TASK_FEATURES,), np.float32)}
            if self.task_conditioned else {"goal": ((3,), np.float32)})
        if self.weight_dim:
            fields["weights"] = ((self.weight_dim,), np.float32)
        return fields

    def condition(self, task: Task, weights: Weights) -> dict[str, np.ndarray]:
        """What the networks read of a design's task and weights, one row of each `condition_fields` field: the
        task's goals and features (a task-conditioned layout) or its first goal's position (m), and the weights'
        features when conditioned on them."""
        if self.task_conditioned:
            return self.encoded(Condition.of(task, weights))
        out = {"goal": task.goals[0].array.astype(np.float32)}
        if self.weight_dim:
            out["weights"] = weight_features(weights)
        return out

    def encoded(self, condition: Condition) -> dict[str, np.ndarray]:
        """The condition fields of a task-conditioned layout from an encoded task and weights."""
        out = {"goals": condition.goals, "task": condition.task}
        if self.weight_dim:
            out["weights"] = condition.weights
        return out

    def inputs(self, state: Any, condition: Mapping[str, Any]) -> Inputs:
        """Network inputs from goal-free states (B, state_dim) and their `condition` fields (B rows each, arrays
        or tensors)."""
        s = torch.as_tensor(state, dtype=torch.float32).reshape(-1, self.state_dim)
        width = self.max_modules * self.n_modules
        onehot = s[:, :width]
        variables = s[:, width:].reshape(-1, self.max_modules, SLOT_VARIABLES)
        types = onehot.reshape(-1, self.max_modules, self.n_modules)[:, :, self.link_index:self.link_index + 1]
        goals = None
        if self.task_conditioned:
            goals = torch.as_tensor(condition["goals"], dtype=torch.float32).reshape(-1, MAX_GOALS, GOAL_FEATURES)
            if self.azimuth_invariant:
                goals = canonical_tasks(goals)
            parts = [onehot, torch.as_tensor(condition["task"], dtype=torch.float32).reshape(-1, TASK_FEATURES)]
        else:
            g = torch.as_tensor(condition["goal"], dtype=torch.float32).reshape(-1, 3)
            parts = [onehot, canonical_goals(g) if self.azimuth_invariant else g]
        if self.weight_dim:
            parts.append(torch.as_tensor(condition["weights"], dtype=torch.float32).reshape(-1, self.weight_dim))
        return Inputs(torch.cat(parts, dim=1), variables, types, goals)


def canonical_goals(goals: torch.Tensor) -> torch.Tensor:
    """Goals (B, 3) in m turned about the base's z axis onto the x axis: (hypot(x, y), 0, z)."""
    return torch.stack([torch.hypot(goals[:, 0], goals[:, 1]), torch.zeros_like(goals[:, 0]), goals[:, 2]], dim=1)


def canonical_tasks(goals: torch.Tensor) -> torch.Tensor:
    """Encoded tasks (B, MAX_GOALS, GOAL_FEATURES) turned about the base's z axis, each by the angle that puts the
    centre of its goals' positions on the x axis (a one-goal task: its goal, as `canonical_goals`; the centre does
    not depend on the goals' order): every goal's position, tool axis and orientation x axis turn together, a turn
    of the whole task about the base's first joint, which an arm that reaches one reaches the other with."""
    present = goals[:, :, :1]
    centre = (goals[:, :, 1:3] * present).sum(dim=1) / present.sum(dim=1).clamp(min=1.0)
    r = torch.hypot(centre[:, 0], centre[:, 1])
    safe = torch.where(r > 0, r, torch.ones_like(r))
    c = torch.where(r > 0, centre[:, 0] / safe, torch.ones_like(r))[:, None]
    s = torch.where(r > 0, centre[:, 1] / safe, torch.zeros_like(r))[:, None]
    out = goals.clone()
    for x in (1, 5, 9):  # position, tool z axis, orientation x axis: (x, y) turned by minus the centre's angle
        out[:, :, x] = c * goals[:, :, x] + s * goals[:, :, x + 1]
        out[:, :, x + 1] = c * goals[:, :, x + 1] - s * goals[:, :, x]
    return out


def new_networks(cfg: HybridConfig, layout: Layout, seed: int) -> tuple[HybridQNet, SACLearner]:
    """A fresh DQN and SAC learner, initialised from `seed` without touching the global torch RNG."""
    with seeded_torch(seed):
        encoder = VariableEncoder((SLOT_VARIABLES,), layout.max_modules, cfg.feature_size)
        q_net = HybridQNet(layout.context_dim, encoder, cfg.hidden, layout.n_modules, layout.goal_width)
    sac = SACLearner(cfg.sac(), context_dim=layout.context_dim, var_dims=(SLOT_VARIABLES,),
                     slots=layout.max_modules, action_dim=2, seed=seed + 1, goal_width=layout.goal_width)
    return q_net, sac


def subset(x: Inputs, rows: torch.Tensor) -> Inputs:
    return Inputs(x.context[rows], x.variables[rows], x.types[rows], None if x.goals is None else x.goals[rows])


# --- the policy ---------------------------------------------------------------------------------------


class HybridPolicy:
    """A trained hybrid designer bound to its catalog: `greedy(goal, weights) -> Arrangement`."""

    def __init__(self, q_net: HybridQNet, actor: Actor, catalog: Catalog, *, max_modules: int | None = None,
                 weights: Weights | None = None, conditioned: bool = False, azimuth_invariant: bool = False,
                 goal_width: int = 0, task: Task | None = None) -> None:
        self.q_net = q_net.eval()
        self.actor = actor.eval()
        self.catalog = catalog
        self.max_modules = max_modules or catalog.max_modules
        self.conditioned = conditioned
        """Whether the networks read the weights (artifact metadata "inputs" lists "weights")."""
        self.weights = weights or Weights()
        """The weights it designs for: a conditioned policy's are set per design (`for_weights`); an older
        policy's are those it was trained for, whatever weights a design asks for."""
        link_index, link = continuous_link(catalog)
        self.layout = Layout(self.max_modules, len(catalog), link_index, conditioned, azimuth_invariant, goal_width)
        self.task = task if self.layout.task_conditioned else None
        """The task a task-conditioned policy is bound to (`conditioned_on`), whose goals its networks read
        whatever goal a call names; None: each call's goal, as a one-goal task."""
        self._bound = None if self.task is None else self.layout.condition(self.task, self.weights)
        bounds = np.array(link.variable_bounds)
        self.low, self.high = bounds[:, 0], bounds[:, 1]

    def _with(self, weights: Weights, task: Task | None) -> HybridPolicy:
        return HybridPolicy(self.q_net, self.actor, self.catalog, max_modules=self.max_modules, weights=weights,
                            conditioned=self.conditioned, azimuth_invariant=self.layout.azimuth_invariant,
                            goal_width=self.layout.goal_width, task=task)

    def for_weights(self, weights: Weights) -> HybridPolicy:
        """This policy designing for `weights` (itself when it is not conditioned on them)."""
        if not self.conditioned or weights == self.weights:
            return self
        return self._with(weights, self.task)

    def conditioned_on(self, task: Task, weights: Weights) -> HybridPolicy:
        """This policy for one design (`armforge.designers.facade.bind_designer`): for its weights, and for its
        task when the networks read tasks (trained with `sample_tasks`); otherwise the task's goals reach it one
        position at a time."""
        if not self.layout.task_conditioned:
            return self.for_weights(weights)
        return self._with(weights if self.conditioned else self.weights, task)

    def condition(self, goal: Sequence[float]) -> dict[str, np.ndarray]:
        """What the networks read besides the arm: the bound task's, else the one-goal task's at `goal` (m)."""
        if self._bound is not None:
            return self._bound
        if self.layout.task_conditioned:
            return self.layout.condition(Task.single(Goal.parse([float(v) for v in goal])), self.weights)
        out = {"goal": np.asarray(goal, dtype=np.float32)}
        if self.conditioned:
            out["weights"] = weight_features(self.weights)
        return out

    @classmethod
    def from_artifact(cls, artifact: PolicyArtifact, catalog: Catalog | None = None) -> HybridPolicy:
        """The policy stored in a verified artifact; PolicyError if its networks do not fit."""
        meta = artifact.metadata
        catalog = catalog or load_catalog(meta["catalog"])
        hp = dict(meta["hyperparameters"])
        hp["hidden"] = tuple(hp["hidden"])
        try:
            cfg = HybridConfig(**hp)
        except TypeError as exc:
            raise PolicyError(f"{artifact.path}: hybrid hyperparameters do not match this armforge ({exc})") from None
        max_modules = int(meta.get("max_modules", catalog.max_modules))
        conditioned = artifact.reads_weights
        goal_width = cfg.goal_width if cfg.sample_tasks else 0
        layout = Layout(max_modules, len(catalog), continuous_link(catalog)[0], conditioned, cfg.azimuth_invariant,
                        goal_width)
        q_net, sac = new_networks(cfg, layout, 0)
        try:
            q_net.load_state_dict(artifact.state_dicts["q_net"])
            sac.actor.load_state_dict(artifact.state_dicts["actor"])
        except (KeyError, RuntimeError) as exc:
            raise PolicyError(f"{artifact.path}: the hybrid networks do not fit catalog {catalog.name!r} "
                              f"({str(exc).splitlines()[0]})") from None
        w = meta.get("weights", {})
        return cls(q_net, sac.actor, catalog, max_modules=max_modules, conditioned=conditioned,
                   azimuth_invariant=cfg.azimuth_invariant, goal_width=goal_width,
                   weights=DEFAULT_WEIGHTS if conditioned else Weights(float(w.get("joints", DEFAULT_WEIGHTS.joints)),
                                                                       float(w.get("mass", DEFAULT_WEIGHTS.mass))))

    def q_values(self, arrangement: Arrangement, goal: Sequence[float]) -> tuple[np.ndarray, tuple[float, float]]:
        """(Q-values (n_modules,) with invalid modules at -inf, the link (extension m, twist rad) the actor picks)
        for `goal` (m), or for the bound task (`conditioned_on`; `goal` is then ignored).
        One torch thread (`single_thread`): the search asks this thousands of times per design, and torch's
        thread pool made each of these tiny products ~50x slower on a loaded 2-core machine (measured: 1 ms per
        layer with two training runs beside it)."""
        q, links = self.q_and_links_batch([arrangement], goal)
        return q[0], links[0]

    def q_and_links_batch(self, arrangements: Sequence[Arrangement],
                          goal: Sequence[float]) -> tuple[np.ndarray, list[tuple[float, float]]]:
        """`q_values` of many arrangements and one goal (or the bound task) in one forward pass of each network, on one
        torch thread: (Q-values (n, n_modules) float64 with invalid modules at -inf, the link the actor picks for
        each). The search's beam asks this once per depth instead of once per prefix (docs/BENCHMARKS.md)."""
        if not arrangements:
            return np.zeros((0, len(self.catalog))), []
        x = self._batch_inputs(arrangements, goal)
        with torch.no_grad(), single_thread():
            q = self.q_net(x).double().numpy()
            u = self.actor.greedy(x).double().numpy()
        links = [clip_link_values(self.catalog, to_bounds(row, self.low, self.high)) for row in u]
        return np.where(self._masks(arrangements), q, -np.inf), links

    def _batch_inputs(self, arrangements: Sequence[Arrangement], goal: Sequence[float]) -> Inputs:
        states = np.stack([state_vector(self.catalog, a, self.max_modules) for a in arrangements])
        rows = len(arrangements)
        condition = {k: np.repeat(np.asarray(v)[None], rows, axis=0) for k, v in self.condition(goal).items()}
        return self.layout.inputs(states, condition)

    def _masks(self, arrangements: Sequence[Arrangement]) -> np.ndarray:
        return np.stack([hybrid_mask(self.catalog, [s.index for s in a.slots], self.max_modules) for a in arrangements])

    def q_values_batch(self, arrangements: Sequence[Arrangement], goal: Sequence[float]) -> np.ndarray:
        """The Q-values of `q_values` for many arrangements and one goal (or the bound task), in one forward pass
        of the Q-network and without the actor: (n, n_modules) float64, invalid modules at -inf. The search's reach
        estimates (`armforge.designers.policy_search.predicted_reaches`) need only these; one pass instead of one
        call per arm took the hybrid-guided search's median design from 103 to 67 ms of CPU, with the same designs
        (docs/BENCHMARKS.md, "The hybrid as the search's guide")."""
        if not arrangements:
            return np.zeros((0, len(self.catalog)))
        with torch.no_grad(), single_thread():
            q = self.q_net(self._batch_inputs(arrangements, goal)).double().numpy()
        return np.where(self._masks(arrangements), q, -np.inf)

    def greedy(self, goal: Sequence[float], weights: Weights | None = None,
               excluded: Screen | None = None) -> Arrangement:
        """The arrangement built by always taking the best valid module, links shaped by the actor
        (`armforge.rl.rollout`, `excluded` its screen), for `weights` (None: `self.weights`) when the policy is
        conditioned on them; an older policy designs for the weights it was trained for. A task-conditioned policy
        designs for its bound task, else for the one-goal task at `goal`.
        """
        policy = self.for_weights(weights) if weights is not None else self
        if policy.layout.task_conditioned and policy.task is None:
            policy = policy.conditioned_on(Task.single(Goal.parse([float(v) for v in goal])), policy.weights)
        with single_thread():
            return greedy_rollout(policy, goal, excluded)


def state_vector(catalog: Catalog, arrangement: Arrangement, max_modules: int) -> np.ndarray:
    """The goal-free state the networks read of an arrangement (modules one-hot, then slot variables)."""
    return np.concatenate([encode([s.index for s in arrangement.slots], len(catalog), max_modules),
                           encode_variables(arrangement, max_modules)])


# --- the learner --------------------------------------------------------------------------------------


class _HalfFailed(RuntimeError):
    """Handed to one half of an update in place of a value when the other half failed."""


class _Learner:
    """The DQN, its target, the SAC learner, and the shared replay; `update` is one joint step (H1-H5)."""

    def __init__(self, cfg: HybridConfig, layout: Layout, seed: int, rng: np.random.Generator,
                 twist_span: float = 2 * math.pi) -> None:
        self.cfg = cfg
        self.layout = layout
        self.q_net, self.sac = new_networks(cfg, layout, seed)
        self.q_target, _ = new_networks(cfg, layout, seed)
        self.q_target.load_state_dict(self.q_net.state_dict())
        self.q_target.requires_grad_(False)
        self.q_opt = FlatAdam(self.q_net.parameters(), lr=cfg.dqn_lr)
        n = layout.n_modules
        condition = layout.condition_fields()
        fields: dict[str, tuple[tuple[int, ...], Any]] = {
            "state": ((layout.state_dim,), np.float32), **condition, "action": ((), np.int64),
            "u": ((2,), np.float32), "reward": ((), np.float32), "next_state": ((layout.state_dim,), np.float32),
            "done": ((), np.float32), "mask": ((n,), np.bool_), "next_mask": ((n,), np.bool_)}
        self.buffer = ReplayBuffer(cfg.buffer_size, fields, rng)
        self.demos: ReplayBuffer | None = None
        """The demonstrations' links (state, condition, u), the behaviour-cloning term's own batches."""
        if cfg.demo_imitation > 0:
            self.demos = ReplayBuffer(cfg.buffer_size, {k: fields[k] for k in ("state", *condition, "u")}, rng)
        self.demo_choices: ReplayBuffer | None = None
        """The demonstrations' module choices (state, condition, action, mask), the large-margin term's."""
        if cfg.demo_margin > 0:
            self.demo_choices = ReplayBuffer(cfg.buffer_size, {k: fields[k] for k in (
                "state", *condition, "action", "mask")}, rng)
        self.twist_span = twist_span
        self.gradient_steps = 0
        self.parallel = PARALLEL
        self._pool: ThreadPoolExecutor | None = None
        self.losses = {"dqn_loss": 0.0, "critic_loss": 0.0, "actor_loss": 0.0, "alpha": self.sac.alpha}

    def update(self, generator: torch.Generator) -> None:
        """One joint step (H1-H5) on one batch, in two halves that touch disjoint networks and optimisers.

        The SAC's half (with `parallel`, on a second thread, which torch's matrix products let run beside this
        one) first computes the actor's greedy links for the H3 target and hands them over. The DQN's half (this
        thread) meanwhile computes the bootstrap target y (H1) and hands it over, then the H3 target from those
        links and the critic targets, then takes the DQN's step (H2, H3). The SAC's half takes the critics' step on
        y (H4), the actor's and temperature's (H5) and, once the H3 target is read, the critic targets' Polyak
        step. Every tensor operation is the sequential step's, each on one torch thread, so both ways give the
        same tensors bit for bit (tests/core/test_hybrid.py); the greedy links moved to the SAC's thread because
        the DQN's half was the longer one (py-spy, 1,200 episodes: 36.8 s against 29.5 s).
        """
        cfg, link = self.cfg, self.layout.link_index
        batch = {k: torch.from_numpy(v) for k, v in self.buffer.sample(cfg.batch_size).items()}
        x = self.layout.inputs(batch["state"], batch)
        x_next = self.layout.inputs(batch["next_state"], batch)
        is_link = batch["action"] == link
        link_valid = batch["mask"][:, link]
        any_link, any_valid = bool(is_link.any()), bool(link_valid.any())
        # The demonstration batches are drawn here, in this order, before either half runs: both draw from
        # the replay's generator, so the draws stay in the order of the sequential step.
        chosen = self._demonstrated(self.demo_choices) if self.demo_choices is not None and len(
            self.demo_choices) else None
        imitate = None
        if any_valid and self.demos is not None and len(self.demos):
            states, shown = self._demonstrated(self.demos)
            imitate = link_imitation(states, shown["u"], cfg.demo_imitation, self.twist_span)
        targets: Future[torch.Tensor] = Future()
        greedy_links: Future[torch.Tensor] = Future()
        link_values: Future[torch.Tensor] = Future()

        def greedy() -> None:
            with torch.no_grad():  # (grad mode is per thread)
                greedy_links.set_result(self.sac.actor.greedy(x))  # the H3 target's links, before H5 moves the actor

        def sac_half() -> None:
            if not greedy_links.done():
                try:
                    greedy()
                except BaseException:
                    greedy_links.set_exception(_HalfFailed("the SAC's half of the update failed"))
                    raise
            target = targets.result()
            if any_link:
                self.losses["critic_loss"] = self.sac.update_critic(subset(x, is_link), batch["u"][is_link],
                                                                    target[is_link])            # H4
            if any_valid:
                self.losses["actor_loss"], self.losses["alpha"] = self.sac.update_actor(
                    subset(x, link_valid), generator, imitate)                                 # H5
            link_values.result()  # read by the DQN's half from the critic targets before their Polyak step
            self.sac.update_targets()

        sac_done = self._other_core().submit(sac_half) if self.parallel else None
        try:
            with torch.no_grad():
                safe = batch["next_mask"].clone()
                safe[:, 0] |= ~safe.any(dim=1)  # terminal rows: any finite column; (1 - done) zeroes them
                choice = masked(self.q_net(x_next), safe).argmax(dim=1, keepdim=True)
                # No return exceeds the reach reward: clipping at 1 stops the max over modules inflating values.
                next_value = self.q_target(x_next).gather(1, choice).squeeze(1).clamp(max=1.0)
                targets.set_result(batch["reward"] + cfg.gamma * (1.0 - batch["done"]) * next_value)  # H1
                if sac_done is None:
                    greedy()
                link_values.set_result(self.sac.critic_target.min_q(x, greedy_links.result()))  # H3 target
            if sac_done is None:
                sac_half()
            target, link_value = targets.result(), link_values.result()
            q_all = self.q_net(x)
            q_taken = q_all.gather(1, batch["action"].unsqueeze(1)).squeeze(1)
            loss = torch.zeros(())
            if bool((~is_link).any()):
                loss = loss + nn.functional.smooth_l1_loss(q_taken[~is_link], target[~is_link])   # H2
            if any_valid:
                loss = loss + nn.functional.smooth_l1_loss(q_all[link_valid, link], link_value[link_valid])  # H3
            if chosen is not None:
                states, shown = chosen
                loss = loss + cfg.demo_margin_weight * choice_margin(self.q_net(states), shown["mask"],
                                                                     shown["action"], cfg.demo_margin)
            self.q_opt.zero_grad()
            loss.backward()
            self.q_opt.step(cfg.max_grad_norm, norm_of_norms=True)  # clip_grad_norm_'s clip, bit for bit
            self.losses["dqn_loss"] = float(loss.detach())
        except BaseException as failure:
            if sac_done is not None:  # let the SAC's half stop too, if it waits for a target, then raise the cause
                for handed in (targets, link_values):
                    if not handed.done():
                        handed.set_exception(_HalfFailed("the DQN's half of the update failed"))
                cause = sac_done.exception()
                if isinstance(failure, _HalfFailed) and cause is not None:
                    raise cause from None
            raise
        if sac_done is not None:
            sac_done.result()
        self.gradient_steps += 1
        if self.gradient_steps % cfg.target_update_every == 0:
            self.q_target.load_state_dict(self.q_net.state_dict())

    def _other_core(self) -> ThreadPoolExecutor:
        """The thread the SAC's halves run on, started at the first parallel update."""
        if self._pool is None:
            self._pool = ThreadPoolExecutor(1, thread_name_prefix="hybrid-sac")
        return self._pool

    def close(self) -> None:
        """Stop the SAC's thread (safe to call twice; a later update starts another)."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def _demonstrated(self, buffer: ReplayBuffer) -> tuple[Inputs, dict[str, torch.Tensor]]:
        """`demo_batch` demonstrated steps drawn from `buffer`: their network inputs and their fields."""
        shown = {k: torch.from_numpy(v) for k, v in buffer.sample(self.cfg.demo_batch).items()}
        return self.layout.inputs(shown["state"], shown), shown

    def state(self) -> dict[str, Any]:
        return {"q_net": self.q_net.state_dict(), "q_target": self.q_target.state_dict(),
                "q_opt": self.q_opt.state_dict(), "sac": self.sac.state(), "buffer": self.buffer.state(),
                "demos": None if self.demos is None else self.demos.state(),
                "demo_choices": None if self.demo_choices is None else self.demo_choices.state(),
                "gradient_steps": self.gradient_steps, "losses": dict(self.losses)}

    def load(self, state: dict[str, Any]) -> None:
        self.q_net.load_state_dict(state["q_net"])
        self.q_target.load_state_dict(state["q_target"])
        load_adam_state(self.q_opt, state["q_opt"])
        self.sac.load(state["sac"])
        self.buffer.load_state(state["buffer"])
        if self.demos is not None:
            self.demos.load_state(state["demos"])
        if self.demo_choices is not None:
            self.demo_choices.load_state(state["demo_choices"])
        self.gradient_steps = int(state["gradient_steps"])
        self.losses = {k: float(v) for k, v in state["losses"].items()}


def link_imitation(states: Inputs, shown: torch.Tensor, weight: float,
                   twist_span: float) -> Callable[[Actor], torch.Tensor]:
    """The behaviour-cloning term of the actor's loss for demonstrated links: weight * the mean over them of the
    squared distance of the actor's link u from the demonstration's, in u's units ([-1, 1] per variable), the
    twist's by its angle (2 (1 - cos d) for an angle d between them, ~ d^2): a twist near 0 and one near 2 pi
    are the same link, though their u lie at the two ends of [-1, 1]."""
    half = twist_span / 2.0  # radians per unit of u

    def term(actor: Actor) -> torch.Tensor:
        u = actor.greedy(states)
        extension = (u[:, 0] - shown[:, 0]).pow(2)
        twist = 2.0 * (1.0 - torch.cos((u[:, 1] - shown[:, 1]) * half)) / half ** 2
        return weight * (extension + twist).mean()

    return term


def choice_margin(q: torch.Tensor, mask: torch.Tensor, action: torch.Tensor, margin: float) -> torch.Tensor:
    """The large-margin term for demonstrated module choices (DQfD's supervised loss), from Q-values (B, n),
    valid-module masks (B, n) and the demonstrated modules (B,): the mean of max over valid k of (Q(s, k) +
    margin [k != a]) - Q(s, a). Zero exactly when the demonstrated module leads every other valid one by the
    margin."""
    others = torch.full_like(q, margin).scatter(1, action.unsqueeze(1), 0.0)
    best = masked(q + others, mask).max(dim=1).values
    return (best - q.gather(1, action.unsqueeze(1)).squeeze(1)).mean()


def _validate(policy: HybridPolicy, env: HybridArmEnv, weights: Weights) -> list[dict[str, Any]]:
    """Greedy rollouts on the five validation goals."""
    records = []
    for goal in VALIDATION_GOALS_M:
        arrangement = policy.greedy(goal, weights)
        complete = arrangement.is_complete
        reached = complete and env.reach.check(arrangement, Goal(goal)).reached
        objective = rollout_objective(reached, arrangement, weights)
        records.append({"goal_m": list(goal), "arrangement": arrangement.names,
                        "modules": arrangement.to_json()["modules"], "reached": bool(reached),
                        "objective": objective, "mass_kg": arrangement.mass_kg})
    return records


# --- demonstrations -----------------------------------------------------------------------------------


class Demonstrations:
    """The catalog's default designer for any task (`armforge.designers.default_designer(catalog)`, on hebi-x the
    verified search guided by hebi-x-dqn; never the hybrid guide of plain goals, which would teach a hybrid its
    own kind) as a teacher: `actions(goal, weights)` are the hybrid's actions (module, u in [-1, 1]^2) that build
    the arm it designs for a goal, on the run's reach checker."""

    def __init__(self, catalog: Catalog, checker: ReachChecker, layout: Layout) -> None:
        self.catalog, self.checker, self.layout = catalog, checker, layout
        bounds = np.array(continuous_link(catalog)[1].variable_bounds)
        self.low, self.high = bounds[:, 0], bounds[:, 1]
        self.designs = 0
        self.designer: dict[str, Any] = {}
        """The designer's name, mode and file sha256 (from its first design)."""

    def actions(self, task: Task, weights: Weights) -> list[tuple[int, np.ndarray]]:
        from armforge.designers.facade import design  # the designers build on armforge.rl
        from armforge.designers.spec import default_designer

        made = design(task, weights, policy=default_designer(self.catalog.name), checker=self.checker,
                      catalog=self.catalog.name)
        info = made.policy
        self.designer = {"designer": info.name, "mode": info.mode, "sha256": info.sha256}
        self.designs += 1
        arm = made.evaluation.arrangement
        # a link preset is played as the continuous link at the preset's values
        return [(self.layout.link_index, from_bounds(np.array(module.link_extension_twist(slot.values)),
                                                     self.low, self.high)) if module.group == "link"
                else (slot.index, np.zeros(2)) for module, slot in zip(arm.modules, arm.slots, strict=True)]

    def metadata(self) -> dict[str, Any]:
        return {**self.designer, "designs": self.designs}

    def restore(self, metadata: dict[str, Any]) -> None:
        """Continue the counts of `metadata` (a checkpoint's)."""
        self.designs = int(metadata["designs"])
        self.designer = {k: v for k, v in metadata.items() if k != "designs"}


# --- choosing the greedy networks -----------------------------------------------------------------------


def selection_key(score: dict[str, Any]) -> tuple[bool, float, float]:
    """How greedy scores rank: reaching the greedy success target (armforge.rl.dqn.SELECTION_SUCCESS, at the
    default weights) first, then mean F, then success."""
    return score["success"] >= SELECTION_SUCCESS[0], float(score["objective"]), float(score["success"])


def greedy_score(policy: HybridPolicy, env: HybridArmEnv, goals: Sequence[Sequence[float]],
                 weights: Weights) -> dict[str, float]:
    """The policy's screened greedy designs (the greedy mode's: `prefix_screen`) for one-goal tasks at `goals`
    under `weights`, checked by the run's reach check: {"success", "objective": mean F}."""
    hits, objectives = 0, []
    for position in goals:
        task = Task.single(Goal.parse(list(position)))
        arm = policy.greedy(list(position), weights, prefix_screen(task, policy.catalog, policy.max_modules))
        reached = arm.is_complete and env.reach.check(arm, task.goals[0]).reached
        hits += bool(reached)
        objectives.append(rollout_objective(reached, arm, weights))
    return {"success": hits / len(goals), "objective": float(np.mean(objectives))}


# --- training -----------------------------------------------------------------------------------------


def train_hybrid(*, catalog: str, episodes: int, seed: int, weights: Weights,
                 hyperparameters: dict[str, Any] | None, out_dir: Path, callback: Callback | None = None,
                 resume: bool = False, command: str | None = None,
                 goal: Sequence[float] | None = None) -> TrainResult:
    """Train the DQN and the SAC together on HybridArm-v0 (contract: armforge/rl/training.py).

    `goal` (m) fixes every episode's goal; by default goals are uniform in the paper's box.
    """
    with single_thread():
        return _train(catalog=catalog, episodes=episodes, seed=seed, weights=weights,
                      hyperparameters=hyperparameters, out_dir=out_dir, callback=callback, resume=resume,
                      command=command, goal=goal)


def _train(*, catalog: str, episodes: int, seed: int, weights: Weights, hyperparameters: dict[str, Any] | None,
           out_dir: Path, callback: Callback | None, resume: bool, command: str | None,
           goal: Sequence[float] | None) -> TrainResult:
    cfg = make_config(HybridConfig, hyperparameters)
    cat = load_catalog(catalog)
    rng = np.random.default_rng(seed)
    generator = torch.Generator().manual_seed(seed)
    checker = ReachChecker(settings=IKSettings(rounds=cfg.ik_rounds, restarts=cfg.ik_restarts), max_bodies=LOADED_ARMS)
    env = HybridArmEnv(cat, weights=weights, checker=checker, tolerance_m=cfg.tolerance_m, goal=goal,
                       conditioned=cfg.sample_tasks)
    env.reset(seed=seed)
    conditioned = cfg.sample_weights
    layout = Layout(env.max_modules, env.n_modules, env.link_index, conditioned, cfg.azimuth_invariant,
                    cfg.goal_width if cfg.sample_tasks else 0)
    bound, weight_mix = cost_bound(cat, env.max_modules), WeightMix()
    twist_low, twist_high = continuous_link(cat)[1].variable_bounds[1]
    learner = _Learner(cfg, layout, seed, rng, twist_high - twist_low)
    policy = HybridPolicy(learner.q_net, learner.sac.actor, cat, max_modules=env.max_modules, weights=weights,
                          conditioned=conditioned, azimuth_invariant=cfg.azimuth_invariant,
                          goal_width=layout.goal_width)
    demonstrations = Demonstrations(cat, checker, layout) if cfg.demo_share > 0 else None
    tasks = TrainingTasks(seed, task_mix(cfg), fixed_goal=None if goal is None else Goal.parse(list(goal)),
                          fixed_weights=None if conditioned else weights) if cfg.sample_tasks else None
    """With sample_tasks: the run's stream of (task, weights), one pair per episode (armforge.rl.tasks)."""
    selection = selection_goals(cfg.select_goals) if cfg.select_goals else []
    shortlist = Shortlist(cfg.select_shortlist, selection_key)
    """With select_goals: the best greedy scores so far, their episodes and copies of the networks."""
    stats = RecentStats(cfg.stats_window)
    out_dir.mkdir(parents=True, exist_ok=True)
    checkpoint_path, metrics_path = out_dir / CHECKPOINT_NAME, out_dir / METRICS_NAME
    episode, total_steps = 0, 0
    validation: list[dict[str, Any]] | None = None
    if resume:
        state = load_checkpoint(checkpoint_path)
        check_resumable(state, ALGORITHM, cfg, seed)
        learner.load(state["learner"])
        restore_numpy_rng(rng, state["rng"])
        restore_numpy_rng(env.np_random, state["env_rng"])
        generator.set_state(state["torch_rng"])
        stats.load(state["stats"])
        episode, total_steps, validation = int(state["episode"]), int(state["total_steps"]), state["validation"]
        if demonstrations is not None and state.get("demonstrations"):
            demonstrations.restore(state["demonstrations"])
        shortlist.load(state.get("shortlist") or ([state["best_greedy"]] if state.get("best_greedy") else []))
        if tasks is not None:
            tasks.load(state["tasks"])
    metrics = MetricsLog(metrics_path, resume_from_episode=episode if resume else None)

    def checkpoint() -> None:
        metrics.flush()
        save_checkpoint(checkpoint_path, {
            "algorithm": ALGORITHM, "config": asdict(cfg), "seed": seed, "catalog_sha256": cat.sha256,
            "episode": episode, "total_steps": total_steps, "learner": learner.state(),
            "rng": numpy_rng_state(rng), "env_rng": numpy_rng_state(env.np_random),
            "torch_rng": generator.get_state(), "stats": stats.state(), "validation": validation,
            "demonstrations": None if demonstrations is None else demonstrations.metadata(),
            "shortlist": shortlist.state(), "tasks": None if tasks is None else tasks.state()})

    timer = Timer()
    stopped = False
    width = layout.state_dim
    while episode < episodes:
        if tasks is not None:  # the episode's task and weights from the run's stream; the environment scales by s(w)
            task, episode_weights = tasks.draw()
            obs, info = env.reset(options={"task": task, "weights": episode_weights})
        else:
            if conditioned:  # each episode's weights from the mix; penalties divided by s(w), as the DQN's
                env.weights = weight_mix.draw(rng)
                env.reward_scale = reward_scale(env.weights, bound)
            obs, info = env.reset()
        condition = layout.condition(env.task, env.weights)
        """What the networks read besides the arm, this episode (one row of each condition field)."""
        temperature = cfg.temperature(episode)
        steps_per_update = cfg.steps_per_update(episode)
        demo: list[tuple[int, np.ndarray]] = []  # the actions of a demonstration, played from the front
        if demonstrations is not None and episode >= cfg.random_episodes and rng.random() < cfg.demo_share:
            demo = demonstrations.actions(env.task if tasks is not None else Task.single(
                Goal.parse([float(v) for v in env.goal])), env.weights)
        shown = bool(demo)  # a demonstration: its links also go to the behaviour-cloning batches
        played: list[EpisodeStep] = []
        episode_return, done = 0.0, False
        state = obs["arrangement"] if tasks is not None else obs[:width]
        while not done:
            mask = info["action_mask"]
            valid = np.flatnonzero(mask)
            if demo:
                k, u = demo.pop(0)
            elif episode < cfg.random_episodes:
                k = int(rng.choice(valid))
                u = rng.uniform(-1.0, 1.0, 2)
            else:
                x = layout.inputs(state, condition)
                with torch.no_grad():
                    q = learner.q_net(x)[0].double().numpy()[valid]
                probs = np.exp((q - q.max()) / temperature)
                k = int(valid[rng.choice(len(valid), p=probs / probs.sum())])
                with torch.no_grad():
                    if k == layout.link_index:
                        u = learner.sac.actor.sample(x, generator)[0][0].double().numpy()
                    else:  # u is unused (zeros below): only the draws a sample makes, so the generator moves as before
                        learner.sac.actor.noise(1, generator)
            if k != layout.link_index:
                u = np.zeros(2)
            values = to_bounds(u, env.variable_low, env.variable_high)
            next_obs, reward, done, _, info = env.step((k, values.astype(np.float32)))
            next_state = next_obs["arrangement"] if tasks is not None else next_obs[:width]
            learner.buffer.add(state=state, **condition, action=k, u=u, reward=reward, next_state=next_state,
                               done=float(done), mask=mask, next_mask=info["action_mask"])
            if shown and k == layout.link_index and learner.demos is not None:
                learner.demos.add(state=state, **condition, u=u)
            if shown and learner.demo_choices is not None:
                learner.demo_choices.add(state=state, **condition, action=k, mask=mask)
            played.append(EpisodeStep(state, k, u, float(reward), next_state, bool(done), mask, info["action_mask"],
                                      info))
            episode_return += float(reward)
            state = next_state
            total_steps += 1
            if len(learner.buffer) >= cfg.learning_starts and total_steps % steps_per_update == 0:
                learner.update(generator)
        success = bool(info.get("is_success", False))
        if cfg.her:
            for relabelled, rewards in _hindsight(env, layout, played, episode):
                for step, r in zip(played, rewards, strict=True):
                    learner.buffer.add(state=step.state, **relabelled, action=step.action, u=step.values, reward=r,
                                       next_state=step.next_state, done=float(step.done), mask=step.mask,
                                       next_mask=step.next_mask)
                    if shown and step.action == layout.link_index and learner.demos is not None:
                        # the demonstrated arm reaches where it ended up: its link, exactly, for that goal
                        learner.demos.add(state=step.state, **relabelled, u=step.values)
        episode += 1
        timer.tick()
        stats.add(episode_return, success)
        record = {"episode": episode, "return": episode_return, "success": success, "length": len(played),
                  "temperature": temperature, "goal_m": env.goal.tolist(),
                  "weights": [env.weights.joints, env.weights.mass],
                  "arrangement": env.arrangement.to_json()["modules"]}
        if tasks is not None:
            record["reach_fraction"] = info.get("reach_fraction", 0.0)
            if len(env.task.goals) > 1 or not env.task.position_only or env.task.payload_kg:
                record["task"] = env.task.to_json()
        metrics.write(record)
        if episode % cfg.validate_every == 0 or episode == episodes:
            validation = _validate(policy, env, weights)
            metrics.write({"episode": episode, "validation": validation})
        if selection and (episode % cfg.select_every == 0 or episode == episodes):
            score = greedy_score(policy, env, selection, weights)
            metrics.write({"episode": episode, "greedy_selection": score})
            shortlist.offer(episode, score, lambda: {
                "q_net": {k: v.detach().clone() for k, v in learner.q_net.state_dict().items()},
                "actor": {k: v.detach().clone() for k, v in learner.sac.actor.state_dict().items()}})
        progress = Progress(
            algorithm=ALGORITHM, episode=episode, total_episodes=episodes, mean_reward=stats.mean_reward,
            success_rate=stats.success_rate, episodes_per_s=timer.rate, elapsed_s=timer.elapsed_s,
            validation_success=_success(validation), validation=validation,
            extra={"temperature": temperature, **learner.losses})
        if episode % cfg.checkpoint_every == 0:
            checkpoint()
        if callback is not None and callback(progress) is False:
            stopped = episode < episodes
            break
    checkpoint()
    best_greedy = None
    more = selection_goals(cfg.select_more_goals, skip=cfg.select_goals)
    if shortlist.best is not None:

        def score_more(networks: dict[str, Any]) -> dict[str, float]:
            q_net, sac = new_networks(cfg, layout, 0)
            q_net.load_state_dict(networks["q_net"])
            sac.actor.load_state_dict(networks["actor"])
            return greedy_score(HybridPolicy(q_net, sac.actor, cat, max_modules=env.max_modules, weights=weights,
                                             conditioned=conditioned, azimuth_invariant=cfg.azimuth_invariant,
                                             goal_width=layout.goal_width),
                                env, more, weights)

        best_greedy, rescored = shortlist.choose(len(selection), score_more, len(more))
        for pooled_score in rescored:
            metrics.write({"episode": episode, "greedy_rescored": pooled_score, "goals": len(selection) + len(more)})
    metrics.close()
    checker.close()
    learner.close()
    summary: dict[str, Any] = {
        "episodes": episode, "reach_checks": env.reach.checks, "mean_reward_last_100": stats.mean_reward,
        "success_rate_last_100": stats.success_rate, "episodes_per_s": timer.rate, "validation": validation,
        "validation_success": _success(validation)}
    meta_extra = {"max_modules": env.max_modules, "tolerance_m": cfg.tolerance_m,
                  "environment": "armforge/HybridArm-v0",
                  **({"demonstrations": demonstrations.metadata()} if demonstrations else {}),
                  **({"inputs": inputs_of(cfg)} if conditioned or cfg.sample_tasks else {})}
    meta = policy_metadata(algorithm=ALGORITHM, catalog=cat, hyperparameters=cfg, weights=weights, seed=seed,
                           episodes=episode, metrics=summary, command=command, extra=meta_extra)
    policy_path = save_policy(out_dir / POLICY_NAME, {"q_net": learner.q_net.state_dict(),
                                                      "actor": learner.sac.actor.state_dict()}, meta)
    if best_greedy is not None:
        chosen = {k: v for k, v in best_greedy.items() if k != "networks"}
        summary["greedy_selection"] = chosen
        save_policy(out_dir / BEST_GREEDY_NAME, best_greedy["networks"], policy_metadata(
            algorithm=ALGORITHM, catalog=cat, hyperparameters=cfg, weights=weights, seed=seed,
            episodes=int(chosen["episode"]),
            metrics={"greedy_selection": chosen, "selection_goals": len(selection) + len(more)},
            command=command, extra={**meta_extra, "selected_from": selected_from(
                episode, chosen, len(selection), cfg.select_shortlist, len(more))}))
    return TrainResult(ALGORITHM, policy_path, checkpoint_path, metrics_path, episode, stopped, summary)


def inputs_of(cfg: HybridConfig) -> list[str]:
    """What a hybrid trained with `cfg` reads besides the arm (artifact metadata "inputs")."""
    if not cfg.sample_tasks:
        return CONDITIONED_INPUTS
    return [*TASK_INPUTS, "weights"] if cfg.sample_weights else TASK_INPUTS


def _hindsight(env: HybridArmEnv, layout: Layout, played: list[EpisodeStep],
               index: int) -> list[tuple[dict[str, np.ndarray], np.ndarray]]:
    """(condition fields, rewards per step) of a finished episode's hindsight copies (HER), none for a success:
    one goal, the achieved tool position as the goal (`hindsight_goal`); tasks, the task relabelled with the
    achieved poses (armforge.rl.dqn.hindsight, the DQN's). Every reward is the environment's `compute_reward`,
    as SB3's HER calls it (the one relabelling reward)."""
    infos = [step.info for step in played]
    if env.conditioned:
        episode = Episode(index, env.task, env.weights, env.condition, played)
        return [(layout.encoded(condition), rewards)
                for condition, rewards in hindsight(episode, env, True, [], env.bound)[1:]]
    steps = [Step(p.state, p.action, p.info["step_penalty"], p.next_state, p.done, p.info["terminal"], p.next_mask)
             for p in played]
    last = played[-1].info
    achieved = env.achieved_goal_m if last["terminal"] == "end_effector" else None
    her_goal = hindsight_goal(steps, achieved, bool(last.get("is_success", False)))
    if her_goal is None:
        return []
    rewards = np.atleast_1d(env.compute_reward(np.stack([her_goal] * len(infos)), np.stack([her_goal] * len(infos)),
                                               infos))  # the achieved position is the relabelled goal
    return [({"goal": her_goal, **({"weights": weight_features(env.weights)} if layout.weight_dim else {})}, rewards)]


def _success(validation: list[dict[str, Any]] | None) -> float | None:
    return None if not validation else float(np.mean([bool(r["reached"]) for r in validation]))
