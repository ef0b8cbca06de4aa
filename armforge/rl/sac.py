"""Soft Actor-Critic for design variables (paper Fig. 1B/C, eq. 2-4), and its relaxed-problem trainer.

Read top to bottom: networks (per-module-type pre-processing, actor, twin critic), the
learner (critic, actor and temperature updates, Polyak targets), the replay buffer, then
`train_relaxed`, which trains on `armforge/LinkDesign-v0` (paper Fig. 3) with HER. The
hyperparameters are armforge.rl.configs.SACConfig.

Actions live in the network as u in (-1, 1)^d (tanh-squashed Gaussian samples) and are rescaled
to each variable's bounds only when they reach the environment, so one entropy target fits
variables with different units (m and rad). `armforge.rl.hybrid` reuses the networks and the learner
with its own bootstrap target.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from armforge.catalog import load_catalog
from armforge.errors import ConfigError
from armforge.objective import Weights
from armforge.rl.artifacts import (
    CHECKPOINT_NAME,
    POLICY_NAME,
    load_checkpoint,
    numpy_rng_state,
    policy_metadata,
    restore_numpy_rng,
    save_checkpoint,
    save_policy,
)
from armforge.rl.configs import SACConfig, make_config
from armforge.rl.envs.link_design import LinkDesignEnv
from armforge.rl.networks import SetEncoder, mlp
from armforge.rl.optim import FlatAdam, load_adam_state
from armforge.rl.replay import ReplayBuffer
from armforge.rl.training import METRICS_NAME, Callback, MetricsLog, Progress, RecentStats, Timer, TrainResult

# --- networks ----------------------------------------------------------------------------------------


class VariableEncoder(nn.Module):
    """Per-module-type pre-processing layers (paper III-A): equal-size features for every slot.

    Module type t has `var_dims[t]` design variables and its own layer mapping them to
    `feature_size` features, so types with different numbers of variables give features of one size.
    Input: variables (B, S, W) zero-padded to the widest type, types (B, S, T) one-hot of the slot's
    variable-carrying type (all zero for discrete modules and empty slots). Output: (B, S * feature_size).
    """

    def __init__(self, var_dims: Sequence[int], slots: int, feature_size: int) -> None:
        super().__init__()
        self.var_dims = tuple(var_dims)
        if not self.var_dims:
            raise ValueError("VariableEncoder: no module type carries design variables")
        self.slots = slots
        self.feature_size = feature_size
        self.layers = nn.ModuleList(nn.Linear(n, feature_size) for n in self.var_dims)

    @property
    def out_dim(self) -> int:
        return self.slots * self.feature_size

    def forward(self, variables: torch.Tensor, types: torch.Tensor) -> torch.Tensor:
        # The sum over types starts from the first type's term, not from zeros: the terms are >= +0, so 0 + term
        # is the term, bit for bit, and one type (the hybrid's link) needs no sum at all.
        terms = [types[..., t:t + 1] * torch.relu(layer(variables[..., :n]))
                 for t, (n, layer) in enumerate(zip(self.var_dims, self.layers, strict=True))]
        return sum(terms[1:], start=terms[0]).flatten(1)


@dataclass(frozen=True)
class Inputs:
    """A network's view of a batch of states: context (B, C), variables (B, S, W), types (B, S, T), and for a
    network conditioned on tasks their goals (B, G, F) (armforge.rl.tasks.goal_features), which its own
    set encoder reads."""

    context: torch.Tensor
    variables: torch.Tensor
    types: torch.Tensor
    goals: torch.Tensor | None = None


def state_features(x: Inputs, encoder: VariableEncoder, goals: SetEncoder | None) -> torch.Tensor:
    """(B, C + encoder.out_dim [+ goals.out_dim]): the context, the slots' processed variables and, for a
    network with a set encoder, the encoding of the goals."""
    parts = [x.context, encoder(x.variables, x.types)]
    if goals is not None:
        if x.goals is None:
            raise ValueError("a network conditioned on tasks needs the goals in its inputs")
        parts.append(goals(x.goals))
    return torch.cat(parts, dim=1)


def goal_encoder(width: int) -> SetEncoder | None:
    """A set encoder over goals of `width` features per goal, or None for width 0 (no task input)."""
    return SetEncoder(width=width, out=width) if width else None


class Actor(nn.Module):
    """Gaussian policy: state -> mean and clamped log std of u, squashed by tanh into (-1, 1)^d (Fig. 1C)."""

    def __init__(self, context_dim: int, encoder: VariableEncoder, hidden: Sequence[int], action_dim: int,
                 log_std_bounds: tuple[float, float], goal_width: int = 0) -> None:
        super().__init__()
        self.encoder = encoder
        self.goals = goal_encoder(goal_width)
        """The set encoder over a task's goals (`goal_width` > 0), else None."""
        self.body = mlp([context_dim + encoder.out_dim + goal_width, *hidden])
        self.mean = nn.Linear(hidden[-1], action_dim)
        self.log_std = nn.Linear(hidden[-1], action_dim)
        self.log_std_bounds = log_std_bounds

    def forward(self, x: Inputs) -> tuple[torch.Tensor, torch.Tensor]:
        h = torch.relu(self.body(state_features(x, self.encoder, self.goals)))
        log_std = torch.clamp(self.log_std(h), *self.log_std_bounds)
        return self.mean(h), log_std

    def sample(self, x: Inputs, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        """(u (B, d) in (-1, 1), log pi(u | s) (B,)) by the reparameterisation trick."""
        mean, log_std = self(x)
        std = log_std.exp()
        noise = self.noise(mean.shape[0], generator)
        pre = mean + std * noise
        u = torch.tanh(pre)
        log_prob = (-0.5 * noise.pow(2) - log_std - 0.5 * math.log(2 * math.pi)).sum(dim=1)
        # change of variables through tanh: log|du/dpre| = log(1 - tanh^2), written stably
        log_prob = log_prob - (2 * (math.log(2) - pre - nn.functional.softplus(-2 * pre))).sum(dim=1)
        return u, log_prob

    def noise(self, batch: int, generator: torch.Generator) -> torch.Tensor:
        """The standard normal draws (batch, d) `sample` makes: a caller that will not use a sample's u can draw
        just these, and leaves `generator` where the sample would have."""
        return torch.randn((batch, self.mean.out_features), generator=generator)

    def greedy(self, x: Inputs) -> torch.Tensor:
        """The deterministic action tanh(mean), (B, d) in (-1, 1)."""
        return torch.tanh(self(x)[0])


class TwinCritic(nn.Module):
    """Two independent Q(s, u) networks (Fig. 1B); the minimum of the two fights overestimation."""

    def __init__(self, context_dim: int, encoders: tuple[VariableEncoder, VariableEncoder], hidden: Sequence[int],
                 action_dim: int, goal_width: int = 0) -> None:
        super().__init__()
        self.encoders = nn.ModuleList(encoders)
        self.q = nn.ModuleList(mlp([context_dim + e.out_dim + goal_width + action_dim, *hidden, 1]) for e in encoders)
        self.goals = nn.ModuleList(SetEncoder(width=goal_width, out=goal_width) for _ in encoders) \
            if goal_width else None
        """Each network's own set encoder over a task's goals (`goal_width` > 0), else None."""

    def forward(self, x: Inputs, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = []
        goals: Any = self.goals if self.goals is not None else [None] * len(self.q)
        for encoder, q, goal_net in zip(self.encoders, self.q, goals, strict=True):
            features = torch.cat([state_features(x, encoder, goal_net), u], dim=1)  # type: ignore[arg-type]
            out.append(q(features).squeeze(1))
        return out[0], out[1]

    def min_q(self, x: Inputs, u: torch.Tensor) -> torch.Tensor:
        q1, q2 = self(x, u)
        return torch.minimum(q1, q2)


def polyak_update(target: nn.Module, online: nn.Module, tau: float) -> None:
    """target <- (1 - tau) * target + tau * online, every parameter in each tensor operation (foreach: the
    same two operations per element as a loop over the parameters, without the loop's Python overhead)."""
    with torch.no_grad():
        targets: list[torch.Tensor] = list(target.parameters())
        onlines: list[torch.Tensor] = list(online.parameters())
        if len(targets) != len(onlines):
            raise ValueError("polyak_update: the target and online networks differ in shape")
        torch._foreach_mul_(targets, 1.0 - tau)
        torch._foreach_add_(targets, onlines, alpha=tau)


@contextlib.contextmanager
def single_thread() -> Iterator[None]:
    """Run a block with one torch thread: on a small shared CPU, tiny networks run ~6x faster (measured)."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


@contextlib.contextmanager
def seeded_torch(seed: int) -> Iterator[None]:
    """Run a block (network initialisation) under a fixed torch seed without touching the caller's RNG."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        yield


def to_bounds(u: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Rescale u in [-1, 1]^d to [low, high] per variable."""
    return low + (np.clip(u, -1.0, 1.0) + 1.0) * 0.5 * (high - low)


def from_bounds(values: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """The inverse of to_bounds: values in [low, high] -> u in [-1, 1]."""
    return 2.0 * (np.asarray(values) - low) / (high - low) - 1.0


# --- the learner --------------------------------------------------------------------------------------


class SACLearner:
    """Actor, twin critics, their Polyak targets, and the automatic entropy temperature (one SAC)."""

    def __init__(self, cfg: SACConfig, *, context_dim: int, var_dims: Sequence[int], slots: int,
                 action_dim: int, seed: int, goal_width: int = 0) -> None:
        """`goal_width` > 0: the actor and each critic also read a task's goals through their own set
        encoder of that width (`Inputs.goals`)."""
        self.cfg = cfg
        self.action_dim = action_dim

        def encoder() -> VariableEncoder:
            return VariableEncoder(var_dims, slots, cfg.feature_size)

        with seeded_torch(seed):
            self.actor = Actor(context_dim, encoder(), cfg.hidden, action_dim, (cfg.log_std_min, cfg.log_std_max),
                               goal_width)
            self.critic = TwinCritic(context_dim, (encoder(), encoder()), cfg.hidden, action_dim, goal_width)
            self.critic_target = TwinCritic(context_dim, (encoder(), encoder()), cfg.hidden, action_dim, goal_width)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.requires_grad_(False)
        self.log_alpha = torch.tensor(math.log(cfg.initial_alpha), requires_grad=True)
        self.target_entropy = cfg.target_entropy_per_dim * action_dim
        self.actor_opt = FlatAdam(self.actor.parameters(), lr=cfg.actor_lr)
        self.critic_opt = FlatAdam(self.critic.parameters(), lr=cfg.critic_lr)
        self.alpha_opt = FlatAdam([self.log_alpha], lr=cfg.alpha_lr)

    @property
    def alpha(self) -> float:
        return float(self.log_alpha.detach().exp())

    def soft_value(self, x: Inputs, generator: torch.Generator) -> torch.Tensor:
        """Soft value V(s) = min_i Qtarget_i(s, u) - alpha * log pi(u | s), u ~ pi (eq. 4), (B,), no grad."""
        with torch.no_grad():
            u, log_prob = self.actor.sample(x, generator)
            return self.critic_target.min_q(x, u) - self.log_alpha.exp() * log_prob

    def update_critic(self, x: Inputs, u: torch.Tensor, target: torch.Tensor) -> float:
        """One Adam step on sum_i (Q_i(s, u) - y)^2 for the given bootstrap target y (B,); the loss."""
        q1, q2 = self.critic(x, u)
        loss = nn.functional.mse_loss(q1, target) + nn.functional.mse_loss(q2, target)
        self.critic_opt.zero_grad()
        loss.backward()
        self.critic_opt.step()
        return float(loss.detach())

    def update_actor(self, x: Inputs, generator: torch.Generator,
                     imitate: Callable[[Actor], torch.Tensor] | None = None) -> tuple[float, float]:
        """One step on E[alpha log pi - min Q] and one on the temperature; (actor loss, alpha). `imitate`: a
        term added to the actor's loss, of the actor (behaviour cloning, as TD3+BC adds it)."""
        u, log_prob = self.actor.sample(x, generator)
        alpha = self.log_alpha.exp().detach()
        # The critic's weights are constants of this loss: without their gradients the backward pass skips
        # the weight products it would otherwise compute and throw away (the critic's step sets fresh ones).
        # (Over the optimiser's list of them: Module.requires_grad_ walks the module tree, ~0.1 ms each way.)
        critic_weights = self.critic_opt.params
        for p in critic_weights:
            p.requires_grad_(False)
        try:
            actor_loss = (alpha * log_prob - self.critic.min_q(x, u)).mean()
            if imitate is not None:
                actor_loss = actor_loss + imitate(self.actor)
            self.actor_opt.zero_grad()
            actor_loss.backward()
        finally:
            for p in critic_weights:
                p.requires_grad_(True)
        self.actor_opt.step()
        alpha_loss = -(self.log_alpha * (log_prob.detach() + self.target_entropy)).mean()
        self.alpha_opt.zero_grad()
        alpha_loss.backward()
        self.alpha_opt.step()
        return float(actor_loss.detach()), self.alpha

    def update_targets(self) -> None:
        polyak_update(self.critic_target, self.critic, self.cfg.tau)

    def state(self) -> dict[str, Any]:
        """Everything needed to resume exactly: networks, optimisers, temperature."""
        return {"actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
                "critic_target": self.critic_target.state_dict(), "log_alpha": self.log_alpha.detach().clone(),
                "actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict(),
                "alpha_opt": self.alpha_opt.state_dict()}

    def load(self, state: Mapping[str, Any]) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.critic_target.load_state_dict(state["critic_target"])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        load_adam_state(self.actor_opt, state["actor_opt"])
        load_adam_state(self.critic_opt, state["critic_opt"])
        load_adam_state(self.alpha_opt, state["alpha_opt"])


# --- training on the relaxed problem -------------------------------------------------------------------

VALIDATION_RANGES: tuple[tuple[float, float], ...] = ((0.2, 0.2), (0.35, 0.35), (0.5, 0.5), (0.65, 0.65), (0.8, 0.8))
"""Range centres (fractions of the largest sums) used for greedy validation of the relaxed problem."""


def relaxed_inputs(obs: Any, achieved: Any, desired: Any, links: int) -> Inputs:
    """Network inputs from (batched) Dict-observation parts of LinkDesign-v0, as arrays or tensors."""
    obs_t = torch.as_tensor(obs, dtype=torch.float32).reshape(-1, 1 + 3 * links)
    step = obs_t[:, :1]
    variables = obs_t[:, 1:1 + 2 * links].reshape(-1, links, 2)
    filled = obs_t[:, 1 + 2 * links:].reshape(-1, links, 1)
    context = torch.cat([step, torch.as_tensor(achieved, dtype=torch.float32).reshape(-1, 2),
                         torch.as_tensor(desired, dtype=torch.float32).reshape(-1, 2)], dim=1)
    return Inputs(context, variables, filled)


def new_relaxed_learner(cfg: SACConfig, seed: int) -> SACLearner:
    return SACLearner(cfg, context_dim=5, var_dims=(2,), slots=cfg.links, action_dim=2, seed=seed)


def relaxed_greedy_episode(env: LinkDesignEnv, learner: SACLearner, goal: Sequence[float]) -> dict[str, Any]:
    """One greedy episode on a fixed range centre: its links, return and success."""
    obs, _ = env.reset(options={"goal": goal})
    total, info = 0.0, {"is_success": False}
    values = []
    terminated = False
    while not terminated:
        with torch.no_grad():
            u = learner.actor.greedy(relaxed_inputs(obs["observation"], obs["achieved_goal"],
                                                    obs["desired_goal"], env.links))[0].numpy()
        action = to_bounds(u, env.low, env.high).astype(np.float32)
        values.append([float(v) for v in action])
        obs, reward, terminated, _, info = env.step(action)
        total += reward
    return {"goal": list(goal), "links": values, "return": total, "reached": bool(info["is_success"])}


def train_relaxed(*, catalog: str, episodes: int, seed: int, weights: Weights,
                  hyperparameters: dict[str, Any] | None, out_dir: Path, callback: Callback | None = None,
                  resume: bool = False, command: str | None = None,
                  goal: Sequence[float] | None = None) -> TrainResult:
    """Train SAC with HER on LinkDesign-v0 (paper Fig. 3); returns where the files went.

    `goal` (two fractions) fixes the range centre of every episode; by default each episode draws one.
    """
    with single_thread():
        return _train_relaxed(catalog=catalog, episodes=episodes, seed=seed, weights=weights,
                              hyperparameters=hyperparameters, out_dir=out_dir, callback=callback,
                              resume=resume, command=command, goal=goal)


def _train_relaxed(*, catalog: str, episodes: int, seed: int, weights: Weights,
                   hyperparameters: dict[str, Any] | None, out_dir: Path, callback: Callback | None,
                   resume: bool, command: str | None, goal: Sequence[float] | None) -> TrainResult:
    cfg = make_config(SACConfig, hyperparameters)
    cat = load_catalog(catalog)
    env = LinkDesignEnv(catalog=cat, links=cfg.links, weights=weights, range_halfwidth=cfg.range_halfwidth,
                        goal_conditioned=True, goal=goal)
    val_env = LinkDesignEnv(catalog=cat, links=cfg.links, weights=weights, range_halfwidth=cfg.range_halfwidth,
                            goal_conditioned=True)
    learner = new_relaxed_learner(cfg, seed)
    n_obs = 1 + 3 * cfg.links
    rng = np.random.default_rng(seed)
    buffer = ReplayBuffer(cfg.buffer_size, {
        "obs": ((n_obs,), np.float32), "achieved": ((2,), np.float32), "desired": ((2,), np.float32),
        "u": ((2,), np.float32), "reward": ((), np.float32), "next_obs": ((n_obs,), np.float32),
        "next_achieved": ((2,), np.float32), "done": ((), np.float32)}, rng)
    generator = torch.Generator().manual_seed(seed)
    stats = RecentStats(cfg.stats_window)
    out_dir.mkdir(parents=True, exist_ok=True)
    checkpoint_path = out_dir / CHECKPOINT_NAME
    start, total_steps, validation = 0, 0, None
    env.reset(seed=seed)
    if resume:
        state = load_checkpoint(checkpoint_path)
        check_resumable(state, "sac-relaxed", cfg, seed)
        learner.load(state["learner"])
        buffer.load_state(state["buffer"])
        restore_numpy_rng(rng, state["rng"])
        restore_numpy_rng(env.np_random, state["env_rng"])
        generator.set_state(state["torch_rng"])
        stats.load(state["stats"])
        start, total_steps, validation = int(state["episode"]), int(state["total_steps"]), state["validation"]
    metrics = MetricsLog(out_dir / METRICS_NAME, resume_from_episode=start if resume else None)
    timer = Timer()
    losses = {"critic_loss": 0.0, "actor_loss": 0.0, "alpha": learner.alpha}

    def checkpoint(episode: int) -> None:
        save_checkpoint(checkpoint_path, {
            "algorithm": "sac-relaxed", "config": asdict(cfg), "seed": seed, "episode": episode,
            "total_steps": total_steps, "learner": learner.state(), "buffer": buffer.state(),
            "rng": numpy_rng_state(rng), "env_rng": numpy_rng_state(env.np_random),
            "torch_rng": generator.get_state(), "stats": stats.state(), "validation": validation})

    def update() -> None:
        batch = {k: torch.from_numpy(v) for k, v in buffer.sample(cfg.batch_size).items()}
        x = relaxed_inputs(batch["obs"], batch["achieved"], batch["desired"], cfg.links)
        x_next = relaxed_inputs(batch["next_obs"], batch["next_achieved"], batch["desired"], cfg.links)
        target = batch["reward"] + cfg.gamma * (1.0 - batch["done"]) * learner.soft_value(x_next, generator)
        losses["critic_loss"] = learner.update_critic(x, batch["u"], target)
        losses["actor_loss"], losses["alpha"] = learner.update_actor(x, generator)
        learner.update_targets()

    stopped, episode = False, start
    for episode in range(start + 1, episodes + 1):
        obs, _ = env.reset()
        episode_steps: list[dict[str, Any]] = []
        episode_return, terminated, info = 0.0, False, {"is_success": False}
        while not terminated:
            if total_steps < cfg.random_steps:
                u = rng.uniform(-1.0, 1.0, 2)
            else:
                with torch.no_grad():
                    x = relaxed_inputs(obs["observation"], obs["achieved_goal"], obs["desired_goal"], cfg.links)
                    u = learner.actor.sample(x, generator)[0][0].numpy().astype(np.float64)
            next_obs, reward, terminated, _, info = env.step(to_bounds(u, env.low, env.high).astype(np.float32))
            step = {"obs": obs["observation"], "achieved": obs["achieved_goal"], "u": u,
                    "next_obs": next_obs["observation"], "next_achieved": next_obs["achieved_goal"],
                    "done": float(terminated), "info": info}
            buffer.add(desired=obs["desired_goal"], reward=reward, **_fields(step))
            episode_steps.append(step)
            episode_return += reward
            total_steps += 1
            obs = next_obs
            if buffer.size >= cfg.batch_size and total_steps > min(cfg.random_steps, cfg.batch_size):
                for _ in range(cfg.updates_per_step):
                    update()
        final = np.asarray(obs["achieved_goal"], dtype=np.float64)
        if cfg.her and not info["is_success"] and env.goal_in_distribution(final):
            for step in episode_steps:
                reward = float(env.compute_reward(step["next_achieved"], final, step["info"]))
                buffer.add(desired=final, reward=reward, **_fields(step))
        stats.add(episode_return, bool(info["is_success"]))
        timer.tick()
        if episode % cfg.validate_every == 0 or episode == episodes:
            records = [relaxed_greedy_episode(val_env, learner, g) for g in VALIDATION_RANGES]
            validation = records
            metrics.write({"episode": episode, "validation": records})
        progress = Progress(
            algorithm="sac-relaxed", episode=episode, total_episodes=episodes, mean_reward=stats.mean_reward,
            success_rate=stats.success_rate, episodes_per_s=timer.rate, elapsed_s=timer.elapsed_s,
            validation_success=_success(validation), validation=validation, extra=dict(losses))
        metrics.write({"episode": episode, "return": episode_return, "success": bool(info["is_success"]),
                       "mean_reward": stats.mean_reward, "success_rate": stats.success_rate, **losses})
        if episode % cfg.checkpoint_every == 0:
            metrics.flush()
            checkpoint(episode)
        if callback is not None and callback(progress) is False:
            stopped = True
            break
    metrics.close()
    checkpoint(episode)
    summary = {"episodes": episode, "mean_reward": stats.mean_reward, "success_rate": stats.success_rate,
               "validation_success": _success(validation), "episodes_per_s": timer.rate,
               "total_steps": total_steps}
    meta = policy_metadata(algorithm="sac-relaxed", catalog=cat, hyperparameters=cfg, weights=weights,
                           seed=seed, episodes=episode, metrics=summary, command=command,
                           extra={"environment": "armforge/LinkDesign-v0"})
    policy_path = save_policy(out_dir / POLICY_NAME, {"actor": learner.actor.state_dict()}, meta)
    return TrainResult("sac-relaxed", policy_path, checkpoint_path, out_dir / METRICS_NAME, episode, stopped, summary)


def _fields(step: Mapping[str, Any]) -> dict[str, Any]:
    return {k: step[k] for k in ("obs", "achieved", "u", "next_obs", "next_achieved", "done")}


def _success(validation: list[dict[str, Any]] | None) -> float | None:
    return None if not validation else float(np.mean([bool(r["reached"]) for r in validation]))


def check_resumable(state: Mapping[str, Any], algorithm: str, cfg: Any, seed: int) -> None:
    """ConfigError unless a checkpoint was written by the same algorithm, config and seed."""
    if state.get("algorithm") != algorithm:
        raise ConfigError(f"cannot resume: the checkpoint is from {state.get('algorithm')!r}, not {algorithm!r}")
    saved = state.get("config")
    if isinstance(saved, dict):  # a field added since was off (its default) in the run that wrote it
        saved = _jsonish(asdict(type(cfg)())) | saved
    if saved != _jsonish(asdict(cfg)) or int(state.get("seed", -1)) != seed:
        raise ConfigError("cannot resume: the checkpoint was written with other hyperparameters or seed")


def _jsonish(value: Any) -> Any:
    """Tuples as lists, as they come back from a checkpoint."""
    if isinstance(value, dict):
        return {k: _jsonish(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonish(v) for v in value]
    return value


