"""Learned peers: Stable-Baselines3's DQN and sb3-contrib's MaskablePPO on our environment and budget.

The peers answer "does our learned designer beat off-the-shelf RL at the same budget?" (issue 14,
target 3). Each trains on ModularArm-v0 in its plain mode, what our DQN trained on before it was
conditioned (flat observation: one-hot arrangement + goal in m; rewards eq. 8-9, so an episode's return
is F at the default weights: an easier problem than ours, which also samples the weights and a mix of
tasks), with our reach check during training (IK rounds 6, restarts 6, goals beyond the arm's length
refused without IK), goals from the training stream (the env's `reset(seed=0)`, which SB3 performs
through `model.set_random_seed(0)`, then one uniform goal per `reset()`), and the budget of our row
`dqn-same-budget` (`ours_same_budget`: `armforge train dqn` with seed 0): 3,500 episodes, counted as
episodes, not steps (`EpisodeBudget` stops training when the 3,500th episode ends; the step budget
handed to SB3 is only an upper bound).

Invalid actions: MaskablePPO samples and trains under the env's action masks (`action_masks()`).
SB3's DQN cannot mask, so during training it meets the env's own rule: a forbidden module ends the
episode as a failed design with reward -1 (`info["invalid_action"]`; the count is in the training
summary). Both peers design with their deterministic greedy rollout UNDER the mask (the highest
Q-value, or the most probable action, among the valid modules), so every arm they propose is one the
connection rules allow, and it is then judged by `evaluate()`, the reach check of every designer. Like
our greedy designers, they skip modules after which the sound reach bound proves the goal out of reach
(`armforge.reach.bounds.prefix_screen`; the plain mask when it would exclude every valid module).

Hyperparameters (the frozen configs below) follow ours where they mean the same thing (128x128 ReLU
networks, Adam 1e-3, batch 128, replay 100k, gradient step every 2 env steps, target copy every 200
gradient steps, grad-norm clip 10, gamma 1: episodes are at most 10 steps and the return is F) and
SB3's defaults otherwise (DQN: epsilon-greedy 1 -> 0.05 over the first 10 % of the step bound;
MaskablePPO: clip 0.2, GAE 0.95, 10 epochs, minibatch 64), except MaskablePPO's rollout length: 512
steps, not 2,048, because 3,500 episodes are about 25,000 steps, so SB3's default gives ~12 updates.
Nothing was tuned on the test stream. Ours adds hindsight relabelling and 500 uniform episodes; the
peers run as their libraries ship them.

Trained peers are cached under `var/peers/` (never committed), one `.zip` (SB3's format) plus a `.json`
training summary (wall and CPU time, load average, episodes, steps, invalid actions, last-100 success)
per (peer, catalog checksum, episodes, seed). sb3 is imported only when a peer is trained or loaded.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from armforge.arrangement import Arrangement, Slot
from armforge.catalog import Catalog, load_catalog
from armforge.errors import ConfigError
from armforge.experiments.bootstrap import BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, paired_difference_ci
from armforge.goal import Goal
from armforge.objective import DEFAULT_WEIGHTS, Weights
from armforge.reach import DEFAULT_TOLERANCE_M, Evaluation, IKSettings, ReachCache, ReachChecker, evaluate
from armforge.reach.bounds import prefix_screen
from armforge.rl.configs import DQNConfig
from armforge.rl.envs.modular import ModularArmEnv, encode, valid_actions
from armforge.rl.rollout import Screen
from armforge.task import Task

if TYPE_CHECKING:
    from armforge.experiments.harness import BenchmarkRun

SB3_DQN, MASKABLE_PPO = "sb3-dqn", "maskable-ppo"
PEERS = (SB3_DQN, MASKABLE_PPO)
"""The peer designers' names, as `armforge bench designers --peers` reports them."""
PEER_EPISODES = 3500
"""The peers' training budget in episodes: the paper's DQN run length (the shipped hebi-x-dqn trained 6,000)."""
SAME_BUDGET = "dqn-same-budget"
"""Our DQN trained by `armforge train dqn` (its defaults) for the peers' budget and seed (`ours_same_budget`):
the row target 3 is judged on."""
SAME_BUDGET_SEARCH = "policy-search-same-budget"
"""The default designer's verified search (`armforge.designers.policy_search`) guided by the `dqn-same-budget`
policy alone: the designer a user runs, with no learned part trained longer than the peers. Target 3 is also
read for it, beside the greedy row."""
UNTRAINED_SEARCH = "policy-search-untrained"
"""The same search guided by a DQN that never took a gradient step (`untrained_guide`): the control that says how
much of a guided search's result is the search's and how much the learned guide's."""
PEER_SEARCH = "sb3-dqn-search"
"""The same search guided by SB3 DQN's Q-values (`PeerGuide`): their learning in the mode our designer runs, the
row `policy-search-same-budget` is compared with. (MaskablePPO has no Q-values to guide it.)"""
BESIDE_PEERS = (SAME_BUDGET, SAME_BUDGET_SEARCH, UNTRAINED_SEARCH)
"""Our rows whose policies `--peers` trains on first use and caches beside the peers (seeded by `--peer-seed`)."""
PEER_SEED = 0
"""The shipped policies' training seed."""
PEER_CACHE = Path("var") / "peers"
"""Where trained peers are kept, relative to the working directory (not committed)."""
TRAIN_IK = IKSettings(rounds=6, restarts=6)
"""The reach check during training: DQNConfig's ik_rounds / ik_restarts defaults (the peers' plain mode has no
tool-axis goals, so its ik_pose_restarts does not enter)."""


@dataclass(frozen=True)
class SB3DQNConfig:
    """SB3 DQN's settings: ours where they mean the same, SB3's defaults otherwise."""

    hidden: tuple[int, ...] = (128, 128)
    """Widths of the ReLU Q-network's layers (ours: 128x128)."""
    learning_rate: float = 1e-3
    """Adam step size (ours)."""
    batch_size: int = 128
    """Transitions per gradient step (ours)."""
    buffer_size: int = 100_000
    """Replay capacity in transitions (ours)."""
    learning_starts: int = 256
    """Transitions stored before the first gradient step (ours)."""
    train_freq: int = 2
    """Environment steps between gradient steps (ours)."""
    target_update_interval: int = 400
    """Environment steps between target copies: ours copies every 200 gradient steps = 400 env steps."""
    gamma: float = 1.0
    """Discount (ours: episodes are at most max_modules steps; the return is F)."""
    max_grad_norm: float = 10.0
    """Gradient-norm clip (ours)."""
    exploration_fraction: float = 0.1
    """Share of the step bound over which epsilon falls (SB3's default)."""
    exploration_final_eps: float = 0.05
    """Final epsilon (SB3's default)."""


@dataclass(frozen=True)
class MaskablePPOConfig:
    """sb3-contrib MaskablePPO's settings: ours where they mean the same, SB3's defaults otherwise."""

    hidden: tuple[int, ...] = (128, 128)
    """Widths of the ReLU policy and value networks' layers (separate networks, as ours are 128x128)."""
    learning_rate: float = 3e-4
    """Adam step size (SB3's default for PPO)."""
    n_steps: int = 512
    """Steps per rollout (SB3: 2,048; 3,500 episodes are ~25,000 steps, so 512 gives ~50 updates)."""
    batch_size: int = 64
    """Minibatch size (SB3's default)."""
    n_epochs: int = 10
    """Epochs per rollout (SB3's default)."""
    gamma: float = 1.0
    """Discount (ours)."""
    gae_lambda: float = 0.95
    """GAE lambda (SB3's default)."""
    clip_range: float = 0.2
    """PPO clip (SB3's default)."""
    ent_coef: float = 0.0
    """Entropy bonus (SB3's default)."""


PEER_CONFIGS: dict[str, Any] = {SB3_DQN: SB3DQNConfig(), MASKABLE_PPO: MaskablePPOConfig()}


def require_sb3() -> None:
    """Nothing when stable-baselines3 and sb3-contrib import; ConfigError saying how to install them otherwise."""
    try:
        import sb3_contrib  # noqa: F401
        import stable_baselines3  # noqa: F401
    except ImportError as exc:
        raise ConfigError(f"--peers needs stable-baselines3 and sb3-contrib: pip install 'armforge[peers]' ({exc})"
                          ) from exc


def check_peer(name: str) -> str:
    """`name` when it is a peer; ConfigError naming --peers otherwise."""
    if name not in PEERS:
        raise ConfigError(f"--peers: unknown peer {name!r} (known: {', '.join(PEERS)})")
    return name


def training_env(catalog: Catalog, weights: Weights = DEFAULT_WEIGHTS) -> ModularArmEnv:
    """ModularArm-v0 as the shipped DQN trains on it: plain observation, uniform goals, its reach check."""
    checker = ReachChecker(settings=TRAIN_IK)
    reach = ReachCache(checker, tolerance_m=DEFAULT_TOLERANCE_M, skip_beyond_reach=True)
    return ModularArmEnv(catalog, weights=weights, reach=reach, tolerance_m=DEFAULT_TOLERANCE_M)


# ------------------------------------------------------------------------------------------- training
@dataclass
class TrainingLog:
    """What a peer's training run saw, episode by episode."""

    returns: list[float] = field(default_factory=list)
    successes: list[bool] = field(default_factory=list)
    invalid_actions: int = 0
    steps: int = 0


def episode_budget_callback(episodes: int, log: TrainingLog, progress: Callable[[str], None] | None,
                            name: str) -> Any:
    """An SB3 callback that stops training when the `episodes`-th episode ends (and records each episode)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class EpisodeBudget(BaseCallback):
        def _on_step(self) -> bool:
            log.steps += 1
            for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
                if info.get("invalid_action"):
                    log.invalid_actions += 1
                if not done:
                    continue
                log.returns.append(float(info["episode"]["r"]))
                log.successes.append(bool(info.get("is_success", False)))
                n = len(log.returns)
                if progress is not None and n % 250 == 0:
                    recent = log.successes[-250:]
                    progress(f"{name}: episode {n}/{episodes}, success over the last 250: "
                             f"{sum(recent) / len(recent):.0%}, invalid actions so far {log.invalid_actions}")
            return len(log.returns) < episodes

    return EpisodeBudget()


def make_model(name: str, env: ModularArmEnv, seed: int, config: Any = None) -> Any:
    """An untrained SB3 model of peer `name` on `env` (wrapped by SB3 in Monitor + DummyVecEnv), seeded;
    `config` (the peer's config class) replaces PEER_CONFIGS[name]."""
    import torch
    from torch import nn

    check_peer(name)
    require_sb3()
    config = config if config is not None else PEER_CONFIGS[name]
    if not isinstance(config, type(PEER_CONFIGS[name])):
        raise ConfigError(f"{name} takes a {type(PEER_CONFIGS[name]).__name__} (got {type(config).__name__})")
    if name == SB3_DQN:
        from stable_baselines3 import DQN

        c: Any = config
        return DQN("MlpPolicy", env, learning_rate=c.learning_rate, buffer_size=c.buffer_size,
                   learning_starts=c.learning_starts, batch_size=c.batch_size, gamma=c.gamma,
                   train_freq=c.train_freq, gradient_steps=1, target_update_interval=c.target_update_interval,
                   exploration_fraction=c.exploration_fraction, exploration_final_eps=c.exploration_final_eps,
                   max_grad_norm=c.max_grad_norm, seed=seed, device=torch.device("cpu"), verbose=0,
                   policy_kwargs={"net_arch": list(c.hidden), "activation_fn": nn.ReLU})
    from sb3_contrib import MaskablePPO

    p: Any = config
    return MaskablePPO("MlpPolicy", env, learning_rate=p.learning_rate, n_steps=p.n_steps, batch_size=p.batch_size,
                       n_epochs=p.n_epochs, gamma=p.gamma, gae_lambda=p.gae_lambda, clip_range=p.clip_range,
                       ent_coef=p.ent_coef, seed=seed, device=torch.device("cpu"), verbose=0,
                       policy_kwargs={"net_arch": {"pi": list(p.hidden), "vf": list(p.hidden)},
                                      "activation_fn": nn.ReLU})


def train_peer(name: str, catalog: str | Catalog = "hebi-x", *, episodes: int = PEER_EPISODES,
               seed: int = PEER_SEED, progress: Callable[[str], None] | None = None,
               config: Any = None) -> tuple[Any, dict[str, Any]]:
    """(trained SB3 model, training summary) of peer `name`: `episodes` episodes on the training env, with
    `config` (default PEER_CONFIGS[name]; the cache of `load_or_train` holds only the defaults)."""
    import torch

    check_peer(name)
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ConfigError(f"--peer-episodes must be at least 1 (got {episodes!r})")
    cat = load_catalog(catalog) if isinstance(catalog, str) else catalog
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as our trainers: deterministic and polite on a shared machine
    env = training_env(cat)
    try:
        model = make_model(name, env, seed, config)
        # A logger that writes nowhere: without one, every `learn` makes an empty folder in the temporary
        # directory (SB3's default logger, /tmp/SB3-<date>), and tests and benches train many peers.
        from stable_baselines3.common.logger import Logger

        model.set_logger(Logger(folder=None, output_formats=[]))
        log = TrainingLog()
        load_before = os.getloadavg()[0]
        t0, c0 = time.perf_counter(), time.process_time()
        # The step bound only has to exceed the steps 3,500 episodes take (<= max_modules each).
        model.learn(total_timesteps=episodes * env.max_modules,
                    callback=episode_budget_callback(episodes, log, progress, name))
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        env.reach.checker.close()
        torch.set_num_threads(threads)
    if len(log.returns) < episodes:
        raise ConfigError(f"{name} ran out of steps after {len(log.returns)} of {episodes} episodes")
    last = log.successes[-100:]
    summary = {"peer": name, "catalog": cat.name, "catalog_sha256": cat.sha256, "episodes": len(log.returns),
               "steps": log.steps, "seed": seed, "wall_s": round(wall, 1), "cpu_s": round(cpu, 1),
               "load_average": [round(load_before, 2), round(os.getloadavg()[0], 2)],
               "invalid_actions": log.invalid_actions, "success_last_100": sum(last) / len(last),
               "mean_return_last_100": float(np.mean(log.returns[-100:])),
               "config": asdict(model_config(name, config)), "versions": _versions()}
    return model, summary


def model_config(name: str, config: Any = None) -> Any:
    """`config`, or the peer's default when None."""
    return config if config is not None else PEER_CONFIGS[name]


def _versions() -> dict[str, str]:
    from importlib.metadata import version

    return {p: version(p) for p in ("stable-baselines3", "sb3-contrib", "torch", "gymnasium")}


def cache_path(name: str, catalog: Catalog, episodes: int, seed: int, cache_dir: Path = PEER_CACHE) -> Path:
    """The `.zip` a trained peer is kept in (its `.json` summary lies beside it)."""
    return cache_dir / f"{catalog.name}-{name}-{catalog.sha256[:12]}-{episodes}ep-seed{seed}.zip"


# --------------------------------------------------------------------------------------------- design
@dataclass
class Peer:
    """A trained peer: its SB3 model and the greedy, masked rollout that designs with it."""

    name: str
    model: Any
    catalog: Catalog
    max_modules: int
    summary: dict[str, Any]

    def observation(self, indices: Sequence[int], goal_m: Sequence[float]) -> np.ndarray:
        """What the peer reads (ModularArm-v0's plain mode): the one-hot arrangement, then the goal in m."""
        return np.concatenate([encode(indices, len(self.catalog), self.max_modules),
                               np.asarray(goal_m, dtype=np.float32)])

    def q_values(self, observation: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """SB3 DQN's Q-values (n_modules,) float64 for one observation, -inf off `mask`."""
        import torch

        with torch.no_grad():
            q = self.model.q_net(torch.as_tensor(observation[None], dtype=torch.float32))[0].numpy()
        return np.where(mask, q.astype(float), -np.inf)

    def action(self, observation: np.ndarray, mask: np.ndarray) -> int:
        """The peer's deterministic choice among the valid modules (`mask`, bool (n_modules,))."""
        if self.name == SB3_DQN:
            return int(np.argmax(self.q_values(observation, mask)))
        action, _ = self.model.predict(observation, action_masks=mask, deterministic=True)
        return int(action)

    def greedy(self, goal_m: Sequence[float], excluded: Screen | None = None) -> Arrangement:
        """The arm the peer builds for `goal_m` (m): one valid module per step until an end-effector.
        `excluded`: the screen our greedy designers use (`armforge.rl.rollout.greedy_rollout`): modules
        after which it proves the goal out of reach leave the mask, unless that leaves none."""
        from armforge.rl.sac import single_thread

        indices: list[int] = []
        with single_thread():  # batch-1 forward passes: one torch thread is several times faster here
            for _ in range(self.max_modules):
                mask = valid_actions(self.catalog, indices, self.max_modules)
                if not mask.any():
                    break
                if excluded is not None:
                    kept = mask.copy()
                    for k in np.flatnonzero(mask):
                        kept[k] = not excluded(Arrangement(self.catalog, tuple(Slot(i) for i in (*indices, k))))
                    mask = kept if kept.any() else mask
                index = self.action(self.observation(indices, goal_m), mask)
                if not mask[index]:
                    raise ConfigError(f"{self.name} chose a forbidden module under the mask")
                indices.append(index)
                if self.catalog.modules[index].is_end_effector:
                    break
        return Arrangement(self.catalog, tuple(Slot(i) for i in indices))

    def design(self, goal: Task | Goal, weights: Weights, cache: ReachCache) -> Evaluation:
        """The peer's greedy arm for a one-goal task, judged by `evaluate()` (the designers' reach check)."""
        position = goal.position_m if isinstance(goal, Goal) else goal.goals[0].position_m
        if isinstance(goal, Task) and len(goal.goals) != 1:
            raise ConfigError(f"{self.name} designs for one goal (the task has {len(goal.goals)})")
        arrangement = self.greedy(position, prefix_screen(cache.task(goal), self.catalog, self.max_modules))
        if not arrangement.is_complete:
            raise ConfigError(f"{self.name}'s greedy arm is unfinished")
        return evaluate(arrangement, goal, weights, cache=cache)


@dataclass
class PeerGuide:
    """SB3 DQN's Q-network as a search guide (`armforge.rl.rollout.QPolicy`): Q-values of the valid modules after
    an arrangement, -inf elsewhere. Its Q-values are in our units: it trained with gamma 1 on rewards whose
    return is F at the default weights (`weights`), as our DQN does."""

    peer: Peer
    weights: Weights = DEFAULT_WEIGHTS

    def __post_init__(self) -> None:
        if self.peer.name != SB3_DQN:
            raise ConfigError(f"only {SB3_DQN} has Q-values to guide a search (not {self.peer.name})")
        self.catalog = self.peer.catalog
        self.max_modules = self.peer.max_modules

    def q_values(self, arrangement: Arrangement, goal: Sequence[float]) -> np.ndarray:
        from armforge.rl.sac import single_thread

        indices = [s.index for s in arrangement.slots]
        with single_thread():
            return self.peer.q_values(self.peer.observation(indices, goal),
                                      valid_actions(self.catalog, indices, self.max_modules))


def load_or_train(name: str, catalog: str | Catalog = "hebi-x", *, episodes: int = PEER_EPISODES,
                  seed: int = PEER_SEED, cache_dir: Path = PEER_CACHE,
                  progress: Callable[[str], None] | None = None) -> Peer:
    """The peer `name` from the cache, trained (and cached) first when it is not there."""
    check_peer(name)
    require_sb3()
    cat = load_catalog(catalog) if isinstance(catalog, str) else catalog
    path = cache_path(name, cat, episodes, seed, cache_dir)
    summary_path = path.with_suffix(".json")
    if path.is_file() and summary_path.is_file():
        from sb3_contrib import MaskablePPO
        from stable_baselines3 import DQN

        model: Any = (DQN if name == SB3_DQN else MaskablePPO).load(path, device="cpu")
        summary = json.loads(summary_path.read_text(encoding="utf-8"))
    else:
        if progress is not None:
            progress(f"{name}: training {episodes} episodes (seed {seed}) into {path}")
        model, summary = train_peer(name, cat, episodes=episodes, seed=seed, progress=progress)
        path.parent.mkdir(parents=True, exist_ok=True)
        model.save(path)
        summary_path.write_text(json.dumps(summary, indent=1) + "\n", encoding="utf-8")
    return Peer(name, model, cat, cat.max_modules, summary)


# --------------------------------------------------------------------------------------------- report
SUBSECTION = "Learned designers against peers"
"""The heading (### ...) of the peers' subsection under docs/BENCHMARKS.md's "## Designers"."""
OURS = ("dqn", SAME_BUDGET, "hybrid", "policy-search", SAME_BUDGET_SEARCH, UNTRAINED_SEARCH)
RIVALS = (*PEERS, PEER_SEARCH)
"""The rows ours are compared with: the peers' greedy rollouts and the search SB3 DQN guides."""


def paired(run: BenchmarkRun, a: str, b: str) -> dict[str, Any]:
    """Designer `a` against `b` on the run's goals: paired bootstrap differences of success and F, and the
    goals where a's F is higher / equal / lower."""
    oa, ob = run.outcomes[a], run.outcomes[b]
    fa, fb = np.array([o.objective for o in oa]), np.array([o.objective for o in ob])
    sa, sb = np.array([o.reached for o in oa], float), np.array([o.reached for o in ob], float)
    return {"success": paired_difference_ci(sa, sb), "objective": paired_difference_ci(fa, fb),
            "better": int(np.sum(fa > fb + 1e-9)), "equal": int(np.sum(np.abs(fa - fb) <= 1e-9)),
            "worse": int(np.sum(fa < fb - 1e-9))}


def beats(comparison: dict[str, Any]) -> bool:
    """Whether the paired 95 % intervals of both differences (success and F) lie above 0."""
    return comparison["success"][1] > 0 and comparison["objective"][1] > 0


def success_ceiling(run: BenchmarkRun, peer: str) -> tuple[float, float, float]:
    """The paired success difference (mean, low, high) a designer reaching every goal of the run would have
    against `peer`: when its low end is not above 0, no designer can beat that peer on success by `beats` here."""
    reached = np.array([o.reached for o in run.outcomes[peer]], float)
    return paired_difference_ci(np.ones_like(reached), reached)


def comparison_lines(run: BenchmarkRun) -> list[str]:
    """One line per (ours, peer) pair present in the run: the paired differences and the per-goal counts."""
    lines = []
    for ours in (n for n in OURS if n in run.outcomes):
        for peer in (n for n in RIVALS if n in run.outcomes):
            c = paired(run, ours, peer)
            lower = c["success"][2] < 0 and c["objective"][2] < 0
            verdict = "beats" if beats(c) else ("loses to" if lower else "does not clearly beat")
            lines.append(f"{ours} {verdict} {peer}: {_differences(c, ' (paired bootstrap 95 %)')}")
    return lines


def distinct_arms(run: BenchmarkRun) -> list[tuple[str, int, int]]:
    """(designer, distinct arrangements over the run's goals, goals of its most common one), in row order."""
    out = []
    for name, outcomes in run.outcomes.items():
        counts: dict[tuple[str, ...], int] = {}
        for o in outcomes:
            counts[tuple(o.arrangement)] = counts.get(tuple(o.arrangement), 0) + 1
        out.append((name, len(counts), max(counts.values())))
    return out


def _differences(c: dict[str, Any], note: str = "") -> str:
    """A `paired` comparison in words: both differences with their intervals (then `note`), then the per-goal
    counts."""
    (ds, ls, hs), (df, lf, hf) = c["success"], c["objective"]
    return (f"success {100 * ds:+.1f} points [{100 * ls:+.1f}, {100 * hs:+.1f}] ({_resolved(ls, hs)}), mean F "
            f"{df:+.4f} [{lf:+.4f}, {hf:+.4f}] ({_resolved(lf, hf)}){note}; F higher on {c['better']} goals, equal "
            f"on {c['equal']}, lower on {c['worse']}")


def _resolved(low: float, high: float) -> str:
    return "higher" if low > 0 else ("lower" if high < 0 else "not resolved")


def _ours_training(catalog: str, kind: str, seed: int) -> str:
    from armforge.designers import shipped_policy_path
    from armforge.errors import ArmforgeError
    from armforge.rl.artifacts import POLICY_NAME, load_policy

    same = kind == SAME_BUDGET
    path = (same_budget_dir(load_catalog(catalog), seed=seed) / POLICY_NAME if same
            else shipped_policy_path(f"{catalog}-{kind}"))
    try:
        metrics = load_policy(path).metadata
    except (OSError, ValueError, ArmforgeError):
        return f"| {kind} | ours | n/a | | | | | |"
    m = metrics.get("metrics", {})
    episodes, rate = metrics.get("episodes"), m.get("episodes_per_s")
    seconds = f"{episodes / rate:.0f} (trainer's rate {rate:.1f} episodes/s)" if episodes and rate else "n/a"
    where = "cached under var/peers" if same else f"shipped `{catalog}-{kind}`"
    selected = metrics.get("selected_from")  # a best-greedy file: the networks chosen from a longer run
    count = f"{episodes} ({selected})" if selected else f"{episodes}"
    success = m.get("success_rate_last_100")
    return (f"| {kind} ({where}) | ours, {metrics.get('algorithm')} | {count} | | {seconds} | | "
            f"| {'n/a' if success is None else format(success, '.0%')} |")


def report(run: BenchmarkRun, command: str, rows_table: str) -> str:
    """The "### Learned designers against peers" subsection: the run's rows (with bootstrap intervals), the
    training of every learned row, the paired comparisons and whether target 3 is met."""
    load = os.getloadavg()
    lines = [f"### {SUBSECTION}", "",
             f"`{command}`: the first {len(run.goals)} goals of the {run.stream} stream, catalog {run.catalog}, "
             f"seed {run.seed} (IK restarts); {run.seconds:.0f} s of designing in all, load average "
             f"{load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} (1 / 5 / 15 min) at the end "
             f"({time.strftime('%Y-%m-%d')}). The peers (armforge/experiments/peers.py) trained on ModularArm-v0 in "
             f"its plain mode (one goal, default weights; our reach check), training-stream goals (seed "
             f"{run.peer_seed}), {PEER_EPISODES:,} episodes counted as episodes; they design by their greedy rollout "
             "under the action mask, one reach check per goal. Of ours, `dqn-same-budget` is the like-for-like row "
             f"(`armforge train dqn` with its defaults for the same {PEER_EPISODES:,} episodes and seed "
             f"{run.peer_seed}, "
             "on ModularArm-v0 conditioned on sampled weights and a mix of tasks, plus hindsight relabelling and "
             "500 uniform episodes; cached beside the peers); `dqn` is the shipped DQN (6,000 episodes of the same "
             "trainer); `hybrid` is the shipped hybrid (HybridArm-v0, continuous links), taught by the default "
             "designer's demonstrations, so it is not a same-budget row (armforge/policies/README.md); "
             "`policy-search`, the "
             "default designer, is a verified search guided by the shipped DQN, on hebi-x by the shipped hybrid for "
             "a plain goal (several reach checks per goal); `policy-search-same-budget` is the same search guided by "
             "the `dqn-same-budget` policy alone, so no learned part of it trained longer than the peers; "
             "`policy-search-untrained` is that search guided by our DQN as initialised (no gradient step), the "
             "control for what the learned guide adds to the search; `sb3-dqn-search` is that search guided by SB3 "
             "DQN's Q-values (its Q-values are in our units: gamma 1, return F at the default weights). "
             "The learned rows (ours and the peers) design by one greedy rollout whose modules skip those after "
             "which the sound reach bound proves the goal out of reach (`armforge.reach.bounds.prefix_screen`). "
             "Success and mean F carry percentile-bootstrap 95 % intervals over the goals "
             f"({BOOTSTRAP_RESAMPLES:,} resamples, seed {BOOTSTRAP_SEED}); `--per-goal FILE` writes every goal's "
             "outcome.", "", rows_table, "",
             "| learned designer | algorithm | training episodes | steps | training wall s | CPU s "
             "| load average (start, end) | training success, last 100 episodes |",
             "|---|---|---|---|---|---|---|---|"]
    for kind in ("dqn", SAME_BUDGET, "hybrid"):
        if kind in run.outcomes or (kind == SAME_BUDGET and SAME_BUDGET_SEARCH in run.outcomes):
            lines.append(_ours_training(run.catalog, kind, run.peer_seed))
    peer_rows = [r for r in run.rows if r.designer in PEERS]
    for row in peer_rows:
        s = cached_summary(row.designer, run.catalog, seed=run.peer_seed)
        lines.append(f"| {row.designer} | {'SB3 DQN' if row.designer == SB3_DQN else 'sb3-contrib MaskablePPO'} "
                     f"| {s.get('episodes', 'n/a')} | {s.get('steps', 'n/a')} | {s.get('wall_s', 'n/a')} "
                     f"| {s.get('cpu_s', 'n/a')} | {s.get('load_average', 'n/a')} "
                     f"| {_percent(s.get('success_last_100'))} |")
    invalid = (cached_summary(SB3_DQN, run.catalog, seed=run.peer_seed).get("invalid_actions")
               if SB3_DQN in run.outcomes else None)
    if invalid is not None:
        lines += ["", f"SB3 DQN cannot mask: during training it chose a forbidden module {invalid} times, each "
                      "ending its episode as a failed design (reward -1, the env's rule); its greedy designs are "
                      "masked."]
    lines += ["", "Distinct arms over the goals (a goal-blind designer builds one arm for every goal): "
              + "; ".join(f"{name} {n} (its most common arm on {top} goals)"
                          for name, n, top in distinct_arms(run)) + "."]
    lines += [""] + [f"- {line}" for line in comparison_lines(run)]
    same = [(p, paired(run, SAME_BUDGET, p)) for p in PEERS if p in run.outcomes and SAME_BUDGET in run.outcomes]
    if same:
        met = all(beats(c) for _, c in same)
        lines += ["", f"Target 3 (ours beats both peers on success and mean F at the same episode budget; judged on "
                      f"`{SAME_BUDGET}`, the one of ours trained for the same {PEER_EPISODES:,} episodes with the same "
                      f"seed, by paired 95 % intervals above 0): **{'met' if met else 'not met'}** in this run."]
    searched = [(p, paired(run, SAME_BUDGET_SEARCH, p)) for p in PEERS
                if p in run.outcomes and SAME_BUDGET_SEARCH in run.outcomes]
    if searched:
        met = all(beats(c) for _, c in searched)
        calls = {r.designer: r.ik_calls_per_design for r in run.rows}
        peer_calls = ", ".join(f"{calls[p]:.1f}" for p, _ in searched if calls.get(p) is not None)
        lines += ["", f"Target 3 read for the designer a user runs (`{SAME_BUDGET_SEARCH}`: the verified search guided "
                      f"by the same {PEER_EPISODES:,}-episode policy, same rule): **{'met' if met else 'not met'}** in "
                      f"this run. It spends {calls.get(SAME_BUDGET_SEARCH, float('nan')):.1f} IK calls per design "
                      f"against the peers' {peer_calls}: the budget that is the same is the training episodes, not "
                      "the design-time checks."]
    if SAME_BUDGET_SEARCH in run.outcomes and PEER_SEARCH in run.outcomes:
        c = paired(run, SAME_BUDGET_SEARCH, PEER_SEARCH)
        verdict = "ours better" if beats(c) else "ours not clearly better"
        lines += ["", f"Our guide against theirs in the same search (`{SAME_BUDGET_SEARCH}` against `{PEER_SEARCH}`, "
                      f"both guides trained for {PEER_EPISODES:,} episodes): **{verdict}** in this run; "
                      f"{_differences(c)}."]
    if searched and UNTRAINED_SEARCH in run.outcomes:
        c = paired(run, SAME_BUDGET_SEARCH, UNTRAINED_SEARCH)
        lines += ["", f"What its guide's training adds (`{SAME_BUDGET_SEARCH}` against `{UNTRAINED_SEARCH}`, the same "
                      f"search guided by the same DQN before its first gradient step): {_differences(c)}."]
    if same or searched:
        for peer, _ in same or searched:
            d, low, high = success_ceiling(run, peer)
            if low <= 0:
                misses = sum(not o.reached for o in run.outcomes[peer])
                lines += ["", f"On success this rule cannot be met against {peer} on these goals: it misses {misses} "
                              f"of {len(run.goals)}, so even a designer reaching every goal would differ by "
                              f"{100 * d:+.1f} points [{100 * low:+.1f}, {100 * high:+.1f}], an interval not above 0."]
    return "\n".join(lines) + "\n"


def _percent(value: Any) -> str:
    return "n/a" if value is None else f"{value:.0%}"


def same_budget_dir(catalog: Catalog, episodes: int = PEER_EPISODES, seed: int = PEER_SEED,
                    cache_dir: Path = PEER_CACHE) -> Path:
    """The run directory `ours_same_budget` trains into (its policy.pt, metrics and checkpoint), named also by
    the DQN's default hyperparameters, so that a change of them trains it again."""
    defaults = hashlib.sha256(json.dumps(asdict(DQNConfig()), sort_keys=True).encode()).hexdigest()[:8]
    return cache_dir / f"{catalog.name}-dqn-{catalog.sha256[:12]}-{defaults}-{episodes}ep-seed{seed}"


def ours_same_budget(catalog: str | Catalog = "hebi-x", *, episodes: int = PEER_EPISODES, seed: int = PEER_SEED,
                     cache_dir: Path = PEER_CACHE, progress: Callable[[str], None] | None = None) -> Path:
    """The policy file of our DQN at the peers' budget: `armforge train dqn --catalog NAME --episodes 3500
    --seed 0` (default weights and hyperparameters), trained on first use and cached beside the peers
    (its directory is named by the default hyperparameters; delete it to retrain with other code)."""
    from armforge.rl.artifacts import POLICY_NAME
    from armforge.rl.dqn import train_dqn

    cat = load_catalog(catalog) if isinstance(catalog, str) else catalog
    out = same_budget_dir(cat, episodes, seed, cache_dir)
    if not (out / POLICY_NAME).is_file():
        if progress is not None:
            progress(f"{SAME_BUDGET}: training our DQN for {episodes} episodes (seed {seed}) into {out}")
        train_dqn(catalog=cat.name, episodes=episodes, seed=seed, weights=DEFAULT_WEIGHTS, hyperparameters=None,
                  out_dir=out, command=f"armforge train dqn --catalog {cat.name} --episodes {episodes} --seed {seed}")
    return out / POLICY_NAME


def untrained_guide(catalog: str | Catalog = "hebi-x", *, seed: int = PEER_SEED, cache_dir: Path = PEER_CACHE) -> Path:
    """The policy file of our DQN as initialised with `seed`: `armforge train dqn --catalog NAME --episodes 1 --seed
    S --hyperparameters '{"random_episodes": 1}'`, one uniform episode, whose few transitions stay below
    `learning_starts` (checked in the run's checkpoint: no gradient step). Cached beside the peers, in the folder
    `same_budget_dir` names for one episode."""
    from armforge.rl.artifacts import CHECKPOINT_NAME, POLICY_NAME, load_checkpoint
    from armforge.rl.dqn import train_dqn

    cat = load_catalog(catalog) if isinstance(catalog, str) else catalog
    out = same_budget_dir(cat, 1, seed, cache_dir)
    if not (out / POLICY_NAME).is_file():
        train_dqn(catalog=cat.name, episodes=1, seed=seed, weights=DEFAULT_WEIGHTS,
                  hyperparameters={"random_episodes": 1}, out_dir=out,
                  command=f"armforge train dqn --catalog {cat.name} --episodes 1 --seed {seed} "
                          "--hyperparameters '{\"random_episodes\": 1}'")
    steps = int(load_checkpoint(out / CHECKPOINT_NAME)["gradient_steps"])
    if steps:
        raise ConfigError(f"the untrained guide in {out} took {steps} gradient steps (delete the folder)")
    return out / POLICY_NAME


def cached_summary(name: str, catalog: str | Catalog, *, episodes: int = PEER_EPISODES, seed: int = PEER_SEED,
                   cache_dir: Path = PEER_CACHE) -> dict[str, Any]:
    """The training summary cached beside peer `name`'s model ({} when it was never trained here)."""
    cat = load_catalog(catalog) if isinstance(catalog, str) else catalog
    path = cache_path(name, cat, episodes, seed, cache_dir).with_suffix(".json")
    return json.loads(path.read_text(encoding="utf-8")) if path.is_file() else {}
