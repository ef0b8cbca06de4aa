"""DQN module picker (paper Fig. 1A) on ModularArm-v0, conditioned on the weights and the task: networks,
policy, update, loop (its hyperparameters: armforge.rl.configs.DQNConfig).

Input: the arrangement (one-hot per slot), the weights (w_J, w_M) and the task (its goals with their
orientation requirements as a set, its payload): armforge.rl.networks.ConditionedQNet, one Q-value per
catalog module. Rewards are armforge.rl.tasks' form of F: F itself wherever F prefers reaching, rescaled
(reach - cost / s(w)) where it would not. Invalid actions are masked both when choosing and in the
bootstrap target (double DQN: the online net picks the next action among the valid ones, the target net
values it). Exploration is Boltzmann over the valid actions with T = t_min + (t0 - t_min) *
exp(-episode / decay), uniform over valid actions for the first `random_episodes`. HER: each failed
episode is stored again for its task relabelled with the poses the arm achieved (armforge.rl.tasks.
hindsight_task), its rewards recomputed by the environment's `compute_reward`; `hindsight_weights` more
copies of every episode under other weights.

Training steps `envs` episodes together (armforge.rl.vector): one forward pass chooses the actions of
all of them, a gradient step follows every `train_every` environment steps, as before.

`train_dqn` follows the contract at the top of armforge/rl/training.py. `DQNPolicy` is what the designer
and the search use: `conditioned_on(task, weights)` binds a policy to a design's task and weights, and
the bound policy gives `q_values(arrangement, goal)` and `greedy(goal, weights)`. Artifacts written
before conditioning (metadata without "inputs") load as `LegacyDQNPolicy`: the goal position only, one
weight setting.
"""

from __future__ import annotations

import contextlib
import copy
import json
import math
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from armforge.arrangement import Arrangement, Slot
from armforge.catalog import Catalog, load_catalog
from armforge.errors import ConfigError, PolicyError
from armforge.goal import Goal
from armforge.objective import DEFAULT_WEIGHTS, Weights
from armforge.reach import IKSettings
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
from armforge.rl.configs import DQNConfig, as_stored, make_config
from armforge.rl.envs.conditioning import TaskReachSource
from armforge.rl.envs.modular import VALIDATION_GOALS_M, ModularArmEnv, encode, valid_actions
from armforge.rl.networks import ConditionedQNet
from armforge.rl.optim import FlatAdam
from armforge.rl.reach_process import reach_source
from armforge.rl.rollout import Screen, greedy_rollout, rollout_objective
from armforge.rl.selection import Shortlist, selected_from, selection_goals
from armforge.rl.tasks import (
    GOAL_FEATURES,
    TASK_FEATURES,
    WEIGHT_FEATURES,
    Condition,
    CostBound,
    TrainingTasks,
    WeightMix,
    cost_bound,
    goal_features,
    hindsight_task,
    no_poses,
    reward_scale,
    task_mix,
)
from armforge.rl.training import METRICS_NAME, Callback, MetricsLog, Progress, RecentStats, Timer, TrainResult
from armforge.rl.vector import Episode, VectorEpisodes
from armforge.task import MAX_GOALS, Task

ALGORITHM = "dqn"
INPUTS = ["arrangement", "weights", "task"]
"""What a network of this version reads (artifact metadata "inputs"; absent: the legacy arrangement + goal)."""


def q_network(n_inputs: int, hidden: Sequence[int], n_actions: int) -> nn.Sequential:
    """Fully connected ReLU layers: (batch, n_inputs) -> (batch, n_actions) Q-values (the legacy network)."""
    layers: list[nn.Module] = []
    width = n_inputs
    for h in hidden:
        layers += [nn.Linear(width, h), nn.ReLU()]
        width = h
    layers.append(nn.Linear(width, n_actions))
    return nn.Sequential(*layers)


def masked(q: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Q-values with invalid actions set to -inf (mask: bool, same shape)."""
    return q.masked_fill(~mask, -math.inf)


BATCH_ROWS = 8
"""Rows per numpy matrix product in a batched forward pass: OpenBLAS runs larger products on several
threads, which on a busy 2-core machine cost ~2.5x the CPU (measured: 5 us per row in blocks of 8,
13-16 us in blocks of 16-147, 16 us one row at a time)."""


def _numpy_layers(modules: Sequence[nn.Linear]) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(m.weight.detach().double().numpy().T.copy(), m.bias.detach().double().numpy().copy()) for m in modules]


def _dense(x: np.ndarray, layers: list[tuple[np.ndarray, np.ndarray]], *, relu_first: bool = False) -> np.ndarray:
    """ReLU MLP in numpy (no ReLU after the last layer); relu_first: apply one to the input first."""
    if relu_first:
        x = np.maximum(x, 0.0)
    for i, (w, b) in enumerate(layers):
        x = x @ w + b
        if i < len(layers) - 1:
            x = np.maximum(x, 0.0)
    return x


def _in_blocks(fn: Any, x: np.ndarray) -> np.ndarray:
    if x.ndim == 2 and len(x) > BATCH_ROWS:
        return np.concatenate([fn(x[i:i + BATCH_ROWS]) for i in range(0, len(x), BATCH_ROWS)])
    return fn(x)  # type: ignore[no-any-return]


def _indices(arrangement: Arrangement | Sequence[int]) -> list[int]:
    if isinstance(arrangement, Arrangement):
        return [s.index for s in arrangement.slots]
    return [int(i) for i in arrangement]


def _trained_weights(meta: dict[str, Any]) -> Weights:
    w = meta.get("weights", {})
    return Weights(float(w.get("joints", DEFAULT_WEIGHTS.joints)), float(w.get("mass", DEFAULT_WEIGHTS.mass)))


# --- policies -----------------------------------------------------------------------------------------


class BoundDQNPolicy:
    """A conditioned DQN bound to one task and one weight setting: Q-values of arrangements (numpy).

    `weights` are the weights the Q-values are in units of, w / s(w) (armforge.rl.tasks.reward_scale): with
    them, Q(prefix, end-effector) + the end-effector's cost is the predicted reach (policy_search reads it).
    """

    def __init__(self, policy: DQNPolicy, task: Task, weights: Weights) -> None:
        self.policy = policy
        self.catalog = policy.catalog
        self.max_modules = policy.max_modules
        self.task = task
        self.user_weights = weights
        scale = reward_scale(weights, policy.bound)
        self.weights = Weights(weights.joints / scale, weights.mass / scale)
        self.n_modules = policy.n_modules
        condition = Condition.of(task, weights)
        with torch.no_grad():
            first = policy.net.condition(torch.from_numpy(condition.weights).unsqueeze(0),
                                         torch.from_numpy(condition.goals).unsqueeze(0),
                                         torch.from_numpy(condition.task).unsqueeze(0))[0]
        self._first = first.double().numpy()

    def _forward(self, codes: np.ndarray) -> np.ndarray:
        def block(c: np.ndarray) -> np.ndarray:
            return _dense(self.policy.arm[c].sum(axis=-2) + self._first, self.policy.trunk, relu_first=True)

        return _in_blocks(block, codes)

    def _codes(self, indices: Sequence[int]) -> np.ndarray:
        """(max_modules,) rows of the first layer to add: slot s holding module k is row s * n + k; an empty
        slot the zero row at the end."""
        out = np.full(self.max_modules, self.max_modules * self.n_modules, dtype=np.int64)
        for slot, k in enumerate(indices[:self.max_modules]):
            out[slot] = slot * self.n_modules + k
        return out

    def q_values(self, arrangement: Arrangement | Sequence[int], goal: Sequence[float] | None = None) -> np.ndarray:
        """Q-values (n_modules,) float64 of each next module for the bound task; invalid actions are -inf.
        `goal` is ignored (the policy reads its task)."""
        indices = _indices(arrangement)
        q = self._forward(self._codes(indices))
        return np.where(valid_actions(self.catalog, indices, self.max_modules), q, -np.inf)

    def q_values_batch(self, arrangements: Sequence[Arrangement | Sequence[int]],
                       goal: Sequence[float] | None = None) -> np.ndarray:
        """`q_values` of many arrangements in one forward pass: (n, n_modules) float64."""
        if not arrangements:
            return np.zeros((0, self.n_modules))
        rows = [_indices(a) for a in arrangements]
        codes = np.stack([self._codes(r) for r in rows])
        masks = np.stack([valid_actions(self.catalog, r, self.max_modules) for r in rows])
        return np.where(masks, self._forward(codes), -np.inf)

    def greedy(self, goal: Sequence[float] | None = None, weights: Weights | None = None,
               excluded: Screen | None = None) -> Arrangement:
        """The greedy rollout (`armforge.rl.rollout`, `excluded` its screen) for the bound task and weights
        (arguments ignored)."""
        return greedy_rollout(self, [], excluded)


class DQNPolicy:
    """A trained conditioned Q-network bound to its catalog; `conditioned_on(task, weights)` designs."""

    def __init__(self, net: ConditionedQNet, catalog: Catalog, *, max_modules: int | None = None) -> None:
        self.net = net.eval()
        self.catalog = catalog
        self.max_modules = max_modules or catalog.max_modules
        self.n_modules = len(catalog)
        self.bound = cost_bound(catalog, self.max_modules)
        self.weights = DEFAULT_WEIGHTS
        arm = net.arm.weight.detach().double().numpy().T
        self.arm = np.vstack([arm, np.zeros((1, arm.shape[1]))])
        """The first layer's arrangement rows (slots * n_modules + 1, width): one-hot input as a sum of rows."""
        self.trunk = _numpy_layers([m for m in net.trunk if isinstance(m, nn.Linear)])

    @classmethod
    def from_artifact(cls, artifact: PolicyArtifact, catalog: Catalog | None = None) -> DQNPolicy | LegacyDQNPolicy:
        """The policy stored in a verified artifact (a legacy one when its metadata lists no inputs);
        PolicyError if its network does not fit."""
        meta = artifact.metadata
        if meta.get("inputs") is None:
            return LegacyDQNPolicy.from_artifact(artifact, catalog)
        catalog = catalog or load_catalog(meta["catalog"])
        max_modules = int(meta.get("max_modules", catalog.max_modules))
        hp = meta["hyperparameters"]
        net = ConditionedQNet(max_modules, len(catalog), tuple(int(h) for h in hp["hidden"]), len(catalog),
                              int(hp.get("goal_width", 32)))
        try:
            net.load_state_dict(artifact.state_dicts["q_net"])
        except (KeyError, RuntimeError) as exc:
            raise PolicyError(f"{artifact.path}: the Q-network does not fit catalog {catalog.name!r} "
                              f"({str(exc).splitlines()[0]})") from None
        return cls(net, catalog, max_modules=max_modules)

    def conditioned_on(self, task: Task, weights: Weights) -> BoundDQNPolicy:
        """This policy for one design's task and weights."""
        return BoundDQNPolicy(self, task, weights)

    def q_values(self, arrangement: Arrangement | Sequence[int], goal: Sequence[float]) -> np.ndarray:
        """Q-values for the one-goal task at `goal` (m) under the default weights."""
        return self.conditioned_on(Task.single(Goal.parse(list(goal))), DEFAULT_WEIGHTS).q_values(arrangement)

    def greedy(self, goal: Sequence[float], weights: Weights | None = None,
               excluded: Screen | None = None) -> Arrangement:
        """The greedy arrangement for the one-goal task at `goal` (m) under `weights` (default: the defaults)."""
        return self.conditioned_on(Task.single(Goal.parse(list(goal))), weights or DEFAULT_WEIGHTS).greedy(
            excluded=excluded)


class LegacyDQNPolicy:
    """A DQN trained before conditioning: Q-values of (arrangement, goal position) for one weight setting."""

    def __init__(self, net: nn.Module, catalog: Catalog, *, max_modules: int | None = None,
                 weights: Weights | None = None) -> None:
        self.net = net.eval()
        self.catalog = catalog
        self.max_modules = max_modules or catalog.max_modules
        self.weights = weights or Weights()
        """The weights the policy was trained for; its choices do not depend on other weights."""
        self.n_modules = len(catalog)
        self._layers = _numpy_layers([m for m in net.modules() if isinstance(m, nn.Linear)])

    @classmethod
    def from_artifact(cls, artifact: PolicyArtifact, catalog: Catalog | None = None) -> LegacyDQNPolicy:
        meta = artifact.metadata
        catalog = catalog or load_catalog(meta["catalog"])
        max_modules = int(meta.get("max_modules", catalog.max_modules))
        hidden = tuple(int(h) for h in meta["hyperparameters"]["hidden"])
        net = q_network(max_modules * len(catalog) + 3, hidden, len(catalog))
        try:
            net.load_state_dict(artifact.state_dicts["q_net"])
        except (KeyError, RuntimeError) as exc:
            raise PolicyError(f"{artifact.path}: the Q-network does not fit catalog {catalog.name!r} "
                              f"({str(exc).splitlines()[0]})") from None
        return cls(net, catalog, max_modules=max_modules, weights=_trained_weights(meta))

    def _forward(self, obs: np.ndarray) -> np.ndarray:
        return _in_blocks(lambda x: _dense(x.astype(np.float64), self._layers), obs)

    def q_values(self, arrangement: Arrangement | Sequence[int], goal: Sequence[float]) -> np.ndarray:
        """Q-values (n_modules,) float64 of each next module; invalid actions are -inf."""
        indices = _indices(arrangement)
        obs = np.concatenate([encode(indices, self.n_modules, self.max_modules), np.asarray(goal, dtype=np.float32)])
        return np.where(valid_actions(self.catalog, indices, self.max_modules), self._forward(obs), -np.inf)

    def q_values_batch(self, arrangements: Sequence[Arrangement | Sequence[int]],
                       goal: Sequence[float]) -> np.ndarray:
        """`q_values` of many arrangements for one goal, in one forward pass: (n, n_modules) float64."""
        if not arrangements:
            return np.zeros((0, self.n_modules))
        rows = [_indices(a) for a in arrangements]
        target = np.asarray(goal, dtype=np.float32)
        obs = np.stack([np.concatenate([encode(r, self.n_modules, self.max_modules), target]) for r in rows])
        masks = np.stack([valid_actions(self.catalog, r, self.max_modules) for r in rows])
        return np.where(masks, self._forward(obs), -np.inf)

    def greedy(self, goal: Sequence[float], weights: Weights | None = None,
               excluded: Screen | None = None) -> Arrangement:
        """The greedy arrangement for a goal position; `weights` is ignored (trained for `self.weights`)."""
        del weights
        return greedy_rollout(self, goal, excluded)


# --- learning -----------------------------------------------------------------------------------------


def td_target(online: Any, target_net: Any, reward: torch.Tensor, next_obs: Any, done: torch.Tensor,
              next_mask: torch.Tensor, *, gamma: float, double: bool) -> torch.Tensor:
    """Bootstrap targets (batch,): r + gamma * (1 - done) * Q_target(s', a*), a* among VALID actions only.

    Double DQN picks a* with the online net; plain DQN takes the target net's valid maximum. `online` and
    `target_net` map `next_obs` to Q-values (batch, n_actions).
    """
    with torch.no_grad():
        # A terminal next state has no valid action: keep one column finite so argmax is defined
        # (its value is multiplied by (1 - done) = 0 anyway).
        safe_mask = next_mask.clone()
        safe_mask[:, 0] |= ~next_mask.any(dim=1)
        target_q = target_net(next_obs)
        if double:
            choice = masked(online(next_obs), safe_mask).argmax(dim=1, keepdim=True)
            next_value = target_q.gather(1, choice).squeeze(1)
        else:
            next_value = masked(target_q, safe_mask).max(dim=1).values
        return reward + gamma * (1.0 - done) * next_value


def replay_fields(slots: int, n_actions: int) -> dict[str, tuple[tuple[int, ...], Any]]:
    """The replay buffer's fields: one-hot arrangements before and after, the condition, action, reward,
    done, the next state's mask. The one-hot codes are kept as booleans (exactly their 0/1 values, a quarter
    of float32's bytes: a checkpoint of a 3,500-episode run is 36 MB, not 81) and sampled as float32."""
    width = slots * n_actions
    return {"codes": ((width,), np.bool_), "next_codes": ((width,), np.bool_),
            "weights": ((WEIGHT_FEATURES,), np.float32), "goals": ((MAX_GOALS, GOAL_FEATURES), np.float32),
            "task": ((TASK_FEATURES,), np.float32), "action": ((), np.int64), "reward": ((), np.float32),
            "done": ((), np.float32), "next_mask": ((n_actions,), np.bool_)}


class _Learner:
    """Networks, optimiser and replay of one DQN run; `update` is one gradient step."""

    def __init__(self, config: DQNConfig, slots: int, n_actions: int, rng: np.random.Generator) -> None:
        from armforge.rl.replay import ReplayBuffer

        self.config = config
        self.q_net = ConditionedQNet(slots, n_actions, config.hidden, n_actions, config.goal_width)
        self.target_net = ConditionedQNet(slots, n_actions, config.hidden, n_actions, config.goal_width)
        self.target_net.load_state_dict(self.q_net.state_dict())
        self.target_net.requires_grad_(False)
        self.optimizer = FlatAdam(self.q_net.parameters(), lr=config.learning_rate)
        self.buffer = ReplayBuffer(config.buffer_size, replay_fields(slots, n_actions), rng)
        self.gradient_steps = 0
        self.last_loss = 0.0

    def q_values(self, codes: np.ndarray, weights: np.ndarray, goals: np.ndarray, task: np.ndarray) -> np.ndarray:
        """Online Q-values (B, n) of a batch of states, no gradient."""
        with torch.no_grad():
            return self.q_net(torch.from_numpy(codes), torch.from_numpy(weights), torch.from_numpy(goals),
                              torch.from_numpy(task)).double().numpy()

    def update(self) -> None:
        cfg = self.config
        sample = self.buffer.sample(cfg.batch_size)
        for key in ("codes", "next_codes"):  # stored as booleans (replay_fields)
            sample[key] = sample[key].astype(np.float32)
        batch = {k: torch.from_numpy(v) for k, v in sample.items()}
        condition = self.q_net.condition(batch["weights"], batch["goals"], batch["task"])
        with torch.no_grad():
            target_condition = self.target_net.condition(batch["weights"], batch["goals"], batch["task"])
            detached = condition.detach()
        target = td_target(lambda c: self.q_net.from_condition(c, detached),
                           lambda c: self.target_net.from_condition(c, target_condition),
                           batch["reward"], batch["next_codes"], batch["done"], batch["next_mask"],
                           gamma=cfg.gamma, double=cfg.double_dqn)
        q = self.q_net.from_condition(batch["codes"], condition).gather(1, batch["action"].unsqueeze(1)).squeeze(1)
        loss = nn.functional.smooth_l1_loss(q, target)
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step(cfg.max_grad_norm)
        self.gradient_steps += 1
        self.last_loss = float(loss.item())
        if self.gradient_steps % cfg.target_update_every == 0:
            self.target_net.load_state_dict(self.q_net.state_dict())


class Updates:
    """A vector step's gradient steps, run in a second thread while the main thread steps the environments.

    Nothing in one vector step's environment steps reads what its gradient steps write (the actions are
    chosen before either starts; finished episodes enter the replay only at the next vector step, after
    `join`), and the gradient steps draw from the run's Generator after the actions, as they did when they
    ran after the environment steps: the same draws in the same order, so the same tensors. torch releases
    the GIL inside its operations, so on two cores the arithmetic of the updates overlaps the reach checks.
    """

    def __init__(self, learner: _Learner) -> None:
        self.learner = learner
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="dqn-updates")
        self._running: Future[None] | None = None

    def start(self, count: int) -> None:
        """Begin `count` gradient steps (none when count is 0); the previous batch must have been joined."""
        assert self._running is None, "join the previous gradient steps first"
        if count > 0:
            self._running = self._pool.submit(self._run, count)

    def _run(self, count: int) -> None:
        for _ in range(count):
            self.learner.update()

    def join(self) -> None:
        """Wait for the gradient steps started last (re-raising what they raised)."""
        running, self._running = self._running, None
        if running is not None:
            running.result()

    def close(self) -> None:
        self.join()
        self._pool.shutdown()


def _validate(policy: DQNPolicy, reach: TaskReachSource, weights: Weights) -> list[dict[str, Any]]:
    """Greedy rollouts on the five validation goals (one-goal tasks) under `weights`, checked by the run's
    reach check (its cache and checker)."""
    records = []
    for goal in VALIDATION_GOALS_M:
        arrangement = policy.greedy(goal, weights)
        complete = arrangement.is_complete
        reached = complete and reach.reached(arrangement, Goal(goal))
        objective = rollout_objective(reached, arrangement, weights)
        records.append({"goal_m": list(goal), "arrangement": arrangement.names, "reached": bool(reached),
                        "objective": objective})
    return records


SELECTION_WEIGHTS = (Weights(0.0, 0.0), DEFAULT_WEIGHTS, Weights(0.2, 0.05), Weights(0.0, 2.0), Weights(1.0, 1.0))
"""The weight grid a run's greedy designs are scored on when it selects a greedy policy (issue 14's grid)."""
BEST_GREEDY_NAME = "best-greedy.pt"
"""The file a run that selects a greedy policy writes beside policy.pt."""
SELECTION_SUCCESS = (0.95, 0.90)
"""Greedy success a selected net should reach: at the default weights, and at every setting of the grid."""


def selection_key(score: dict[str, Any]) -> tuple[bool, float, float]:
    """How greedy scores rank: meeting SELECTION_SUCCESS first (issue 14's greedy targets), then mean F at the
    default weights, then success over the grid. An arm long enough for every goal reaches nearly all of
    them at a poor F (what the nets do early in a run), so success alone would choose it."""
    per = score["per_weights"]
    default = per[SELECTION_WEIGHTS.index(DEFAULT_WEIGHTS)]
    meets = default >= SELECTION_SUCCESS[0] and min(per) >= SELECTION_SUCCESS[1]
    return meets, float(score["objective_default"]), float(score["success"])


def greedy_score(policy: DQNPolicy, reach: TaskReachSource, goals: Sequence[Sequence[float]]) -> dict[str, Any]:
    """The policy's screened greedy designs (the greedy mode's: `armforge.reach.bounds.prefix_screen`) for
    one-goal tasks at `goals` under every weight setting of SELECTION_WEIGHTS, checked by the run's reach check:
    {"success": over all of them, "per_weights": success per setting, "objective_default": mean F at the
    default weights}."""
    tasks = [Task.single(Goal.parse(list(position))) for position in goals]
    screens = [prefix_screen(task, policy.catalog, policy.max_modules) for task in tasks]
    per_weights, default_objectives = [], []
    for weights in SELECTION_WEIGHTS:
        hits = 0
        for task, screen in zip(tasks, screens, strict=True):
            arm = policy.conditioned_on(task, weights).greedy(excluded=screen)
            reached = arm.is_complete and reach.reached(arm, task.goals[0])
            hits += bool(reached)
            if weights == DEFAULT_WEIGHTS:
                default_objectives.append(rollout_objective(reached, arm, weights))
        per_weights.append(hits / len(goals))
    return {"success": float(np.mean(per_weights)), "per_weights": per_weights,
            "objective_default": float(np.mean(default_objectives))}


def episode_record(episode: Episode, finished: int, temperature: float) -> dict[str, Any]:
    """The metrics line of a finished episode (shared with the hybrid)."""
    info = episode.info
    record = {"episode": finished, "index": episode.index, "return": episode.episode_return,
              "success": bool(info.get("is_success", False)), "reach_fraction": info.get("reach_fraction", 0.0),
              "length": len(episode.steps), "temperature": temperature,
              "goal_m": list(episode.task.goals[0].position_m),
              "weights": [episode.weights.joints, episode.weights.mass]}
    if len(episode.task.goals) > 1 or not episode.task.position_only or episode.task.payload_kg:
        record["task"] = episode.task.to_json()
    return record


def hindsight(episode: Episode, env: Any, her: bool, extra_weights: Sequence[Weights],
              bound: CostBound) -> list[tuple[Condition, np.ndarray]]:
    """(condition, rewards per step) of every copy of a finished episode to store (shared with the hybrid):
    the episode itself with the rewards it got; for a failed episode (HER) its task relabelled with the
    poses the arm achieved; and each of these under every one of `extra_weights`.

    Every relabelled reward is the environment's `compute_reward` (as SB3's HER calls it) for the achieved
    poses: the one reward function.
    """
    infos = [s.info for s in episode.steps]
    poses = episode.info.get("achieved_poses")
    poses = no_poses() if poses is None else poses
    copies: list[tuple[Task, np.ndarray]] = [(episode.task, poses)]
    if her and not episode.info.get("is_success", False):
        relabelled = hindsight_task(episode.task, poses)
        if relabelled is not None:
            copies.append(relabelled)
    out = [(episode.condition, np.array([s.reward for s in episode.steps]))]
    for k, (task, achieved) in enumerate(copies):
        desired = np.stack([goal_features(task, np.float64)] * len(infos))
        achieved_rows = np.stack([achieved] * len(infos))
        for w in ([] if k == 0 else [episode.weights]) + list(extra_weights):
            scale = reward_scale(w, bound)
            step_infos = [{**i, "step_penalty": -(w.joints * i["joints"] + w.mass * i["mass_kg"]) / scale}
                          for i in infos]
            out.append((Condition.of(task, w), np.atleast_1d(env.compute_reward(achieved_rows, desired, step_infos))))
    return out


def train_dqn(*, catalog: str, episodes: int, seed: int, weights: Weights,
              hyperparameters: dict[str, Any] | None, out_dir: Path, callback: Callback | None = None,
              resume: bool = False, command: str | None = None) -> TrainResult:
    """Train the DQN on ModularArm-v0 (contract: armforge/rl/training.py); writes policy.pt in out_dir."""
    config = make_config(DQNConfig, hyperparameters)
    cat = load_catalog(catalog)
    torch.set_num_threads(config.torch_threads)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    reach = reach_source(cat, settings=IKSettings(rounds=config.ik_rounds, restarts=config.ik_restarts,
                                                  pose_restarts=config.ik_pose_restarts),
                         tolerance_m=config.tolerance_m)
    try:  # the reach process never outlives the run (an error, a stop)
        return _Run(config, cat, reach, rng, seed, weights, out_dir, resume=resume).train(episodes, callback, command)
    finally:
        reach.close()


class _Run:
    """One DQN training run: its environments, learner, counters and files (`train_dqn`).

    `train` alternates vector steps (every active environment's action, chosen by Boltzmann exploration over
    the Q-values, or uniformly during the first `random_episodes`; the gradient steps in a second thread,
    `Updates`) with recording the episodes the last vector step ended (hindsight copies into the replay,
    metrics, validation, checkpoints), in order: the draws from the run's Generator, and so the tensors,
    depend on nothing else.
    """

    def __init__(self, config: DQNConfig, cat: Catalog, reach: Any, rng: np.random.Generator, seed: int,
                 weights: Weights, out_dir: Path, *, resume: bool) -> None:
        self.config, self.cat, self.reach, self.rng, self.seed, self.weights = config, cat, reach, rng, seed, weights
        self.envs = [ModularArmEnv(cat, conditioned=True, screened=reach, tolerance_m=config.tolerance_m)
                     for _ in range(config.envs)]
        self.slots, self.n = self.envs[0].max_modules, self.envs[0].n_modules
        tasks = TrainingTasks(seed, task_mix(config),
                              fixed_goal=Goal.parse(list(config.goal_m)) if config.goal_m else None,
                              fixed_weights=None if config.sample_weights else weights)
        self.vector = VectorEpisodes(self.envs, tasks, lambda e: encode(e.indices, self.n, self.slots))
        self.learner = _Learner(config, self.slots, self.n, rng)
        self.weight_mix = WeightMix()
        self.stats = RecentStats()
        out_dir.mkdir(parents=True, exist_ok=True)
        self.checkpoint_path, self.metrics_path, self.policy_path = (out_dir / CHECKPOINT_NAME,
                                                                     out_dir / METRICS_NAME, out_dir / POLICY_NAME)
        self.finished, self.total_steps = 0, 0
        self.pending: list[Episode] = []  # episodes the last vector step ended, not yet recorded
        self.waiting: list[tuple[int, int]] = []  # (environment, action) whose arm's check runs (overlap_checks)
        self.validation: list[dict[str, Any]] | None = None
        self.shortlist = Shortlist(config.select_shortlist, selection_key)
        """With select_goals: the best greedy scores so far, their episodes and copies of the net's state."""
        self.selection = selection_goals(config.select_goals) if config.select_goals else []
        if resume:
            self._resume()
        self.metrics = MetricsLog(self.metrics_path, resume_from_episode=self.finished if resume else None)

    def _resume(self) -> None:
        """Continue from the run's checkpoint, which this run's settings must have written."""
        state = load_checkpoint(self.checkpoint_path)
        saved = _saved_config(state)
        if isinstance(saved, dict):  # a field added since had its old value in the run that wrote it
            saved = _config_json(DQNConfig()) | as_stored(ALGORITHM, saved)
        if state.get("algorithm") != ALGORITHM or saved != _config_json(self.config) \
                or state.get("catalog_sha256") != self.cat.sha256 or state.get("seed") != self.seed:
            raise ConfigError(f"cannot resume: {self.checkpoint_path} was written by a different run "
                              "(algorithm, catalog, seed or hyperparameters differ)")
        learner = self.learner
        learner.q_net.load_state_dict(state["q_net"])
        learner.target_net.load_state_dict(state["target_net"])
        learner.optimizer.load_state_dict(state["optimizer"])
        learner.buffer.load_state(state["buffer"])
        learner.gradient_steps, learner.last_loss = int(state["gradient_steps"]), float(state["last_loss"])
        restore_numpy_rng(self.rng, state["rng"])
        self.stats.load(state["stats"])
        self.finished, self.total_steps = int(state["episode"]), int(state["total_steps"])
        self.validation = state["validation"]
        old = state.get("best_greedy")  # a checkpoint from before the shortlist: its one best net
        self.shortlist.load(state.get("shortlist") or ([{**{k: v for k, v in old.items() if k != "q_net"},
                                                          "networks": {"q_net": old["q_net"]}}] if old else []))
        self.vector.load(state["vector"], lambda _env, action, _u: action)
        self.pending = [_restore_episode(e) for e in state["pending"]]
        self.waiting = [(int(i), int(a)) for i, a in state.get("waiting", [])]  # checked again at the next step

    def checkpoint(self) -> None:
        learner = self.learner
        save_checkpoint(self.checkpoint_path, {
            "algorithm": ALGORITHM, "config": json.dumps(asdict(self.config)), "catalog_sha256": self.cat.sha256,
            "seed": self.seed,
            "episode": self.finished, "total_steps": self.total_steps, "q_net": learner.q_net.state_dict(),
            "target_net": learner.target_net.state_dict(), "optimizer": learner.optimizer.state_dict(),
            "buffer": learner.buffer.state(), "gradient_steps": learner.gradient_steps,
            "last_loss": learner.last_loss, "rng": numpy_rng_state(self.rng), "stats": self.stats.state(),
            "validation": self.validation, "shortlist": self.shortlist.state(), "vector": self.vector.state(),
            "pending": [_saved_episode(e) for e in self.pending], "waiting": [list(w) for w in self.waiting]})
        self.metrics.flush()

    def train(self, episodes: int, callback: Callback | None, command: str | None) -> TrainResult:
        """Run until `episodes` are recorded (or `callback` returns False), then write the policy."""
        timer = Timer()
        stopped = False
        updating = Updates(self.learner)
        try:
            while self.finished < episodes:
                updating.join()  # the last vector step's gradient steps, before anything reads the net or the replay
                while self.pending and self.finished < episodes:  # in the order the last vector step ended them
                    progress = self._record(self.pending.pop(0), episodes, timer)
                    if self.finished % self.config.checkpoint_every == 0:
                        self.checkpoint()
                    if callback is not None and callback(progress) is False:
                        stopped = self.finished < episodes
                        break
                if stopped or self.finished >= episodes:
                    break
                self._vector_step(updating)
            updating.close()
        finally:  # the update thread never outlives the run (an error, a stop)
            with contextlib.suppress(Exception):  # the error on its way out is the one to see
                updating.close()
        self.checkpoint()
        best_greedy = self._choose()
        self.metrics.close()
        return self._finish(stopped, timer, command, best_greedy)

    def _store(self, episode: Episode) -> None:
        """The episode and its hindsight copies (other tasks, other weights) into the replay."""
        config, learner = self.config, self.learner
        extra = [self.weight_mix.draw(self.rng) for _ in range(config.hindsight_weights)]
        env = self.envs[0]
        for condition, rewards in hindsight(episode, env, config.her, extra, env.bound):
            for step, reward in zip(episode.steps, rewards, strict=True):
                learner.buffer.add(codes=step.state, next_codes=step.next_state, weights=condition.weights,
                                   goals=condition.goals, task=condition.task, action=step.action, reward=reward,
                                   done=float(step.done), next_mask=step.next_mask)

    def _record(self, episode: Episode, episodes: int, timer: Timer) -> Progress:
        """Store a finished episode, count it, log it (validating the net every `validate_every`)."""
        config, learner, cat = self.config, self.learner, self.cat
        self._store(episode)
        self.finished += 1
        timer.tick()
        temperature = config.temperature(episode.index)
        self.stats.add(episode.episode_return, bool(episode.info.get("is_success", False)))
        self.metrics.write({**episode_record(episode, self.finished, temperature),
                            "arrangement": [cat.modules[s.action].name for s in episode.steps],
                            "end_effector_m": episode.info.get("end_effector_m")})
        if self.finished % config.validate_every == 0 or self.finished == episodes:
            # a policy of the net as it is now (DQNPolicy copies the weights it designs with)
            self.validation = _validate(DQNPolicy(learner.q_net, cat, max_modules=self.slots), self.reach,
                                        DEFAULT_WEIGHTS)
            learner.q_net.train()
            self.metrics.write({"episode": self.finished, "validation": self.validation})
        if self.selection and (self.finished % config.select_every == 0 or self.finished == episodes):
            self._select()
        validation = self.validation
        return Progress(
            algorithm=ALGORITHM, episode=self.finished, total_episodes=episodes, mean_reward=self.stats.mean_reward,
            success_rate=self.stats.success_rate, episodes_per_s=timer.rate, elapsed_s=timer.elapsed_s,
            validation_success=None if validation is None else float(np.mean([v["reached"] for v in validation])),
            validation=validation, extra={"temperature": temperature, "loss": learner.last_loss,
                                          "buffer": float(len(learner.buffer))})

    def _select(self) -> None:
        """Score the net's greedy designs on the selection goals; keep a copy of the best net."""
        learner = self.learner
        score = greedy_score(DQNPolicy(learner.q_net, self.cat, max_modules=self.slots), self.reach, self.selection)
        learner.q_net.train()
        self.metrics.write({"episode": self.finished, "greedy_selection": score})
        self.shortlist.offer(self.finished, score, lambda: {
            "q_net": {k: v.detach().clone() for k, v in learner.q_net.state_dict().items()}})

    def _choose(self) -> dict[str, Any] | None:
        """The chosen greedy net (with select_goals), the shortlist scored again on the further goals."""
        if self.shortlist.best is None:
            return None
        more = selection_goals(self.config.select_more_goals, skip=self.config.select_goals)

        def score_more(networks: dict[str, Any]) -> dict[str, Any]:
            net = copy.deepcopy(self.learner.q_net)
            net.load_state_dict(networks["q_net"])
            return greedy_score(DQNPolicy(net, self.cat, max_modules=self.slots), self.reach, more)

        chosen, rescored = self.shortlist.choose(len(self.selection), score_more, len(more))
        for pooled_score in rescored:
            self.metrics.write({"episode": self.finished, "greedy_rescored": pooled_score,
                                "goals": len(self.selection) + len(more)})
        return chosen

    def _vector_step(self, updating: Updates) -> None:
        """One action in every active environment: the actions first, then the gradient steps start, then the
        reach checks of the arms this step finishes, then the environments step.

        With `overlap_checks`, an environment whose action finishes its arm steps only at the next vector step
        (`self.waiting`, after that step's actions and with its gradient steps running), so that its check
        runs beside them; it chooses no action meanwhile."""
        config, cat, envs, vector = self.config, self.cat, self.envs, self.vector
        vector.fill()
        waiting, self.waiting = self.waiting, []
        busy = {i for i, _ in waiting}
        actions = self._actions([(i, e) for i, e in vector.active if i not in busy])
        before = self.total_steps
        self.total_steps += len(actions)
        if len(self.learner.buffer) >= config.learning_starts:
            updating.start(self.total_steps // config.train_every - before // config.train_every)
        now = []  # what steps now: the arms that waited first, then every action not set to wait
        for i, action in actions:  # the checks of the arms this step finishes start now, side by side
            if cat.modules[action].is_end_effector:
                self.reach.prefetch(Arrangement(cat, (*envs[i].arrangement.slots, Slot(action))), envs[i].task)
                if config.overlap_checks:
                    self.waiting.append((i, action))
                    continue
            now.append((i, action))
        for i, action in waiting + now:
            ended = vector.step(i, action, action)
            if ended is not None:
                self.pending.append(ended)

    def _actions(self, active: list[tuple[int, Episode]]) -> list[tuple[int, int]]:
        """(environment, module) for every active environment: uniform over the valid modules during the first
        `random_episodes`, else Boltzmann over the Q-values at the episode's temperature. Each choice reads only
        its own environment's mask, so all are chosen before any environment steps."""
        config, rng, n, slots = self.config, self.rng, self.n, self.slots
        learned = [(i, e) for i, e in active if e.index >= config.random_episodes]
        q_rows: dict[int, np.ndarray] = {}
        if learned:
            codes = np.stack([encode(self.envs[i].indices, n, slots) for i, _ in learned])
            conditions = [e.condition for _, e in learned]
            q = self.learner.q_values(codes, np.stack([c.weights for c in conditions]),
                                      np.stack([c.goals for c in conditions]), np.stack([c.task for c in conditions]))
            q_rows = {i: row for (i, _), row in zip(learned, q, strict=True)}
        actions = []
        for i, episode in active:
            valid = np.flatnonzero(self.vector.masks[i])
            if i not in q_rows:
                actions.append((i, int(rng.choice(valid))))
            else:
                values = q_rows[i][valid]
                probs = np.exp((values - values.max()) / config.temperature(episode.index))
                actions.append((i, int(valid[rng.choice(len(valid), p=probs / probs.sum())])))
        return actions

    def _finish(self, stopped: bool, timer: Timer, command: str | None,
                best_greedy: dict[str, Any] | None) -> TrainResult:
        """The run's summary and its policy file."""
        validation = self.validation
        summary = {"episodes": self.finished, **self.reach.counters(),
                   "mean_reward_last_100": self.stats.mean_reward, "success_rate_last_100": self.stats.success_rate,
                   "episodes_per_s": timer.rate, "validation": validation,
                   "validation_success": None if validation is None else float(
                       np.mean([v["reached"] for v in validation]))}

        def save(path: Path, q_net: dict[str, Any], episodes: int, metrics: dict[str, Any], **extra: Any) -> None:
            save_policy(path, {"q_net": q_net}, policy_metadata(
                algorithm=ALGORITHM, catalog=self.cat, hyperparameters=self.config, weights=self.weights,
                seed=self.seed, episodes=episodes, metrics=metrics, command=command,
                extra={"max_modules": self.slots, "tolerance_m": self.config.tolerance_m, "inputs": INPUTS, **extra}))

        save(self.policy_path, self.learner.q_net.state_dict(), self.finished, summary)
        if best_greedy is not None:
            chosen = {k: v for k, v in best_greedy.items() if k != "networks"}
            summary["greedy_selection"] = chosen
            more = self.config.select_more_goals
            save(self.policy_path.with_name(BEST_GREEDY_NAME), best_greedy["networks"]["q_net"],
                 int(chosen["episode"]), {"greedy_selection": chosen, "selection_goals": len(self.selection) + more},
                 selected_from=selected_from(self.finished, chosen, len(self.selection), self.config.select_shortlist,
                                             more))
        return TrainResult(ALGORITHM, self.policy_path, self.checkpoint_path, self.metrics_path, self.finished,
                           stopped, summary)


def _config_json(config: DQNConfig) -> dict[str, Any]:
    """A config as its checkpoint stores it, parsed back (tuples as lists)."""
    return json.loads(json.dumps(asdict(config)))  # type: ignore[no-any-return]


def _saved_config(state: dict[str, Any]) -> Any:
    """A checkpoint's config, parsed (None when it holds no JSON text): compared as a value, because the
    order of a config's fields (TaskMixConfig's come first since they are shared) is not part of it."""
    text = state.get("config")
    if not isinstance(text, str):
        return None
    try:
        return json.loads(text)
    except ValueError:
        return None


def _saved_episode(episode: Episode) -> dict[str, Any]:
    """A finished episode waiting to be stored, as checkpoint data."""
    return {"index": episode.index, "task": episode.task.to_json(),
            "weights": [episode.weights.joints, episode.weights.mass], "return": episode.episode_return,
            "steps": [{"state": s.state, "action": s.action, "values": s.values, "reward": s.reward,
                       "next_state": s.next_state, "done": s.done, "mask": s.mask, "next_mask": s.next_mask,
                       "info": s.info} for s in episode.steps]}


def _restore_episode(data: dict[str, Any]) -> Episode:
    from armforge.rl.vector import Step

    task = Task.parse(data["task"])
    weights = Weights(float(data["weights"][0]), float(data["weights"][1]))
    steps = [Step(s["state"], int(s["action"]), s["values"], float(s["reward"]), s["next_state"], bool(s["done"]),
                  s["mask"], s["next_mask"], dict(s["info"])) for s in data["steps"]]
    return Episode(int(data["index"]), task, weights, Condition.of(task, weights), steps, float(data["return"]))
