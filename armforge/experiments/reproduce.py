"""Re-create the paper's figures from our own training runs: Figure 2 (DQN total reward per episode),
Figure 3 (SAC on the relaxed problem), the validation strips of Figures 4-8, Figure 9 (ours: the
hybrid designer's strips, from a finished run's metrics) and the report RESULTS.md.

Every number written comes from the runs made here: `reproduce` trains `trials` seeds of each
algorithm with the same functions `armforge train` uses, reads their metrics files, and plots with
matplotlib's Agg backend (no display needed). Figure 9 is drawn from the validation records of the
run that produced armforge/policies/hebi-x-hybrid.pt (HYBRID_VALIDATION, committed), not retrained.
"""

from __future__ import annotations

import gzip
import json
import os
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from datetime import date
from pathlib import Path
from typing import Any

import numpy as np

from armforge.catalog import Catalog, load_catalog
from armforge.errors import ConfigError
from armforge.objective import Weights
from armforge.rl.training import train
from armforge.urdf import COLOURS

PAPER_POSITIVE_EPISODE = 500
"""The paper: total reward turns positive after roughly 500 episodes (Figs. 2 and 3)."""
SMOOTHING = 50
"""Episodes in the moving average drawn over the raw per-episode returns."""
RUNS_INDEX = "reproduce-runs.json"
"""File in the runs folder recording which runs a reproduction made (for --plot-only)."""
HYBRID_VALIDATION = Path("docs/results/hebi-x-hybrid-validation.jsonl.gz")
"""The validation and greedy-selection records (metrics.jsonl lines with "validation" or "greedy_selection") of
the run that produced the shipped hebi-x-hybrid policy; Figure 9 is drawn from them. Made by the commands in
HYBRID_SOURCE."""
HYBRID_SOURCE = """
That file holds the 180 validation records (every 50 episodes) and the 18 greedy-selection scores (every 500) of
the run that produced the shipped `armforge/policies/hebi-x-hybrid.pt`, retrained on 2026-12-17 (issue 14:
taught by the default designer, its links cloned and its module choices learned by a large margin) with the
command in armforge/policies/README.md; the shipped file is that run's best-greedy.pt, its networks after
episode 8,500 (tensor sha256 af62ee56...; tests/core/test_reproduce.py checks the records against the score the
artifact records for itself):

    armforge train hybrid --catalog hebi-x --episodes 9000 --seed 0 --out var/train/hebi-x-hybrid \\
        --hyperparameters '{"demo_share": 0.5, "azimuth_invariant": true, "demo_imitation": 30,
            "demo_batch": 128, "demo_margin": 0.05, "select_goals": 100, "select_every": 500,
            "hidden": [128, 128]}'
    grep -E '"(validation|greedy_selection)"' var/train/hebi-x-hybrid/metrics.jsonl | gzip -n -9 \\
        > docs/results/hebi-x-hybrid-validation.jsonl.gz
"""


@dataclass(frozen=True)
class Run:
    """One finished training run, read back from its metrics file."""

    algorithm: str
    trial: int
    seed: int
    returns: np.ndarray
    """Total reward of each episode, (episodes,)."""
    validation: list[tuple[int, list[dict[str, Any]]]]
    """(episode, validation records) in episode order."""
    wall_s: float
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def final_validation_success(self) -> float:
        if not self.validation:
            return float("nan")
        return float(np.mean([bool(r["reached"]) for r in self.validation[-1][1]]))


def read_run(algorithm: str, trial: int, seed: int, metrics_path: Path, wall_s: float,
             summary: dict[str, Any]) -> Run:
    """A Run from a metrics.jsonl file written by any of the training functions (or a gzip of some of its lines)."""
    returns: list[float] = []
    validation: list[tuple[int, list[dict[str, Any]]]] = []
    data = metrics_path.read_bytes()
    text = (gzip.decompress(data) if metrics_path.suffix == ".gz" else data).decode("utf-8")
    for line in text.splitlines():
        record = json.loads(line)
        if "validation" in record:
            validation.append((int(record["episode"]), record["validation"]))
        elif "return" in record:
            returns.append(float(record["return"]))
    return Run(algorithm, trial, seed, np.asarray(returns), validation, wall_s, summary)


def moving_average(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over up to `window` values, same length as the input."""
    cumulative = np.cumsum(np.insert(np.asarray(values, dtype=float), 0, 0.0))
    index = np.arange(1, len(values) + 1)
    start = np.maximum(0, index - window)
    return (cumulative[index] - cumulative[start]) / (index - start)


def first_positive_episode(runs: Sequence[Run], window: int = SMOOTHING) -> int | None:
    """The first episode (1-based) at which the smoothed mean-over-trials reward is above 0 and stays
    above 0 for the next `window` episodes; None if it never does."""
    curve = moving_average(_mean_returns(runs), window)
    positive = curve > 0
    for i in range(len(curve)):
        if positive[i] and positive[i:i + window].all():
            return i + 1
    return None


def _mean_returns(runs: Sequence[Run]) -> np.ndarray:
    length = min(len(r.returns) for r in runs)
    return np.mean([r.returns[:length] for r in runs], axis=0)


# --- figures --------------------------------------------------------------------------------------------

def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_rewards(runs: Sequence[Run], path: Path, *, title: str, ylabel: str) -> None:
    """Total reward per episode: each trial's smoothed curve faint, their mean bold, min-max band shaded."""
    plt = _pyplot()
    length = min(len(r.returns) for r in runs)
    episodes = np.arange(1, length + 1)
    smoothed = np.array([moving_average(r.returns[:length], SMOOTHING) for r in runs])
    mean = moving_average(_mean_returns(runs), SMOOTHING)
    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=110)
    ax.fill_between(episodes, smoothed.min(axis=0), smoothed.max(axis=0), color="tab:blue", alpha=0.2,
                    label=f"min-max over {len(runs)} trials")
    for i, curve in enumerate(smoothed):
        ax.plot(episodes, curve, color="tab:blue", alpha=0.35, lw=0.8, label="one trial" if i == 0 else None)
    ax.plot(episodes, mean, color="tab:blue", lw=2.0, label=f"mean of trials ({SMOOTHING}-episode moving average)")
    ax.axhline(0.0, color="black", lw=0.8)
    positive = first_positive_episode(runs)
    if positive is not None:
        ax.axvline(positive, color="tab:green", ls="--", lw=1.2, label=f"ours: positive from episode {positive}")
    if length >= PAPER_POSITIVE_EPISODE:
        ax.axvline(PAPER_POSITIVE_EPISODE, color="tab:red", ls=":", lw=1.2,
                   label=f"paper: positive after ~{PAPER_POSITIVE_EPISODE}")
    ax.set_xlabel("episode")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.set_xlim(1, length)
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


_SHORT = {"light": "L", "heavy": "H", "right": "R", "left": "L", "inside": "in", "outside": "out"}


def short_name(name: str) -> str:
    """A label that fits in a block: 'X5-heavy-right-inside' -> 'HRin', 'X5-link-0.25' -> '0.25 m'."""
    parts = name.split("-")
    if len(parts) >= 3 and parts[1] in ("light", "heavy"):
        return "".join(_SHORT.get(p, p) for p in parts[1:])
    if len(parts) >= 2 and parts[1] == "link":
        if len(parts) < 3:
            return "link"
        return f"{parts[2]} m" + ("\ntwist" if "twist" in parts[3:] else "")
    if name == "gripper":
        return "grip"
    return name if len(name) <= 6 else name[:6]


def _block_width(catalog: Catalog, module: dict[str, Any] | str) -> float:
    name = module if isinstance(module, str) else module["name"]
    m = catalog.module(name)
    if m.group == "link":
        extension = m.extension_m if isinstance(module, str) else float(module.get("extension_m", m.extension_m))
        return 0.5 + 2.0 * extension
    return {"actuator": 1.0, "bracket": 0.7, "end_effector": 0.8}[m.group]


def plot_validation_strip(runs: Sequence[Run], goal_index: int, path: Path, catalog: Catalog, *,
                          figure: int, shown: int = 6) -> list[dict[str, Any]]:
    """The arrangement chosen greedily at `shown` validation episodes for one validation goal.

    Blocks are coloured by module group (the URDF colours), widths grow with link extension; a tick
    marks arrangements that reached the goal. Returns the rows drawn (episode, names, reached).
    """
    plt = _pyplot()
    from matplotlib.patches import Patch, Rectangle

    run = runs[0]
    picks = np.unique(np.linspace(0, len(run.validation) - 1, min(shown, len(run.validation))).round().astype(int))
    rows = []
    for p in picks:
        episode, records = run.validation[int(p)]
        record = records[goal_index]
        modules = record.get("modules") or record["arrangement"]
        rows.append({"episode": episode, "modules": modules, "reached": bool(record["reached"]),
                     "goal_m": record.get("goal_m")})
    goal = rows[0]["goal_m"]
    fig, ax = plt.subplots(figsize=(11, 0.75 * len(rows) + 1.3), dpi=110)
    widest = 0.0
    for row_i, row in enumerate(rows):
        y = len(rows) - 1 - row_i
        x = 0.0
        for module in row["modules"]:
            name = module if isinstance(module, str) else module["name"]
            group = catalog.module(name).group
            width = _block_width(catalog, module)
            ax.add_patch(Rectangle((x, y + 0.12), width - 0.06, 0.76, color=COLOURS[group][:3], ec="black", lw=0.6))
            label, size = short_name(name), 7
            if not isinstance(module, str) and "extension_m" in module:
                # a short link's block is narrow: drop the unit and the leading zero so the label fits
                label = f"{module['extension_m']:.2f} m" if width >= 0.9 else f"{module['extension_m']:.2f}"[1:]
                size = 7 if width >= 0.9 else 6
            ax.text(x + (width - 0.06) / 2, y + 0.5, label, ha="center", va="center", fontsize=size,
                    color="white" if group in ("actuator", "link") else "black")
            x += width
        widest = max(widest, x)
        verdict = "reached" if row["reached"] else "missed"
        ax.text(-0.25, y + 0.5, f"episode {row['episode']}\n{verdict}", ha="right", va="center", fontsize=8,
                color="tab:green" if row["reached"] else "tab:red")
    ax.set_xlim(-3.0, max(widest, 6.0) + 0.3)
    ax.set_ylim(-0.1, len(rows) + 0.05)
    ax.axis("off")
    handles = [Patch(color=COLOURS[g][:3], label=g.replace("_", "-")) for g in ("actuator", "bracket", "link",
                                                                                 "end_effector")]
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=4, fontsize=8, frameon=False)
    goal_text = ", ".join(f"{v:g}" for v in goal) if goal else "?"
    ax.set_title(f"Figure {figure}: validation arrangements for the goal [{goal_text}] m "
                 f"({run.algorithm}, trial {run.trial + 1}), base on the left", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return rows


# --- the whole reproduction ------------------------------------------------------------------------------

@dataclass(frozen=True)
class Settings:
    """What `armforge reproduce` runs and where it writes."""

    trials: int = 3
    dqn_episodes: int = 3500
    sac_episodes: int = 3500
    seed: int = 0
    catalog: str = "hebi-x"
    out_dir: Path = Path("var/reproduce/results")
    runs_dir: Path = Path("var/reproduce")
    results_md: Path = Path("var/reproduce/RESULTS.md")
    dqn_hyperparameters: dict[str, Any] = field(default_factory=dict)
    sac_hyperparameters: dict[str, Any] = field(default_factory=dict)
    hybrid_metrics: Path | None = None
    """metrics.jsonl of a finished hybrid run: its validation strips are drawn too (Figure 9, ours)."""
    write_docs: bool = False
    """The run writes the checkout's docs/ (`--write-docs`); only changes the command the report quotes."""


def settings_from_args(args: Any, *, dqn_hyperparameters: dict[str, Any],
                       sac_hyperparameters: dict[str, Any]) -> Settings:
    """The Settings of `armforge reproduce`'s parsed options: docs/ only with --write-docs, var/reproduce/ otherwise."""
    hybrid = args.hybrid_metrics
    if args.write_docs:
        if args.out or args.results:
            raise ConfigError("--write-docs writes docs/results and docs/RESULTS.md: leave out --out and --results")
        if not Path("docs").is_dir():
            raise ConfigError("--write-docs: no docs/ folder in the current directory (run it from a checkout)")
        hybrid = hybrid or str(HYBRID_VALIDATION)
    out = Path("docs/results" if args.write_docs else args.out or "var/reproduce/results")
    episodes = args.episodes or 3500
    return Settings(
        trials=args.trials, dqn_episodes=args.dqn_episodes or episodes, sac_episodes=args.sac_episodes or episodes,
        seed=args.seed, catalog=args.catalog, out_dir=out, runs_dir=Path(args.runs),
        results_md=Path(args.results) if args.results else out.parent / "RESULTS.md",
        dqn_hyperparameters=dqn_hyperparameters, sac_hyperparameters=sac_hyperparameters,
        hybrid_metrics=Path(hybrid) if hybrid else None, write_docs=bool(args.write_docs))


def command(settings: Settings) -> str:
    """The `armforge reproduce` command line that regenerates what `settings` writes."""
    parts = ["armforge reproduce", f"--trials {settings.trials}", f"--dqn-episodes {settings.dqn_episodes}",
             f"--sac-episodes {settings.sac_episodes}", f"--seed {settings.seed}"]
    if settings.catalog != Settings.catalog:
        parts.append(f"--catalog {settings.catalog}")
    for name, value in (("dqn", settings.dqn_hyperparameters), ("sac", settings.sac_hyperparameters)):
        if value:
            parts.append(f"--{name}-hyperparameters '{json.dumps(value)}'")
    if settings.hybrid_metrics is not None:
        parts.append(f"--hybrid-metrics {settings.hybrid_metrics}")
    if settings.write_docs:
        parts.append("--write-docs")
    else:
        parts += [f"--out {settings.out_dir}", f"--results {settings.results_md}"]
    return " ".join(parts)


def reproduce(settings: Settings, log: Callable[[str], None] = print, *, plot_only: bool = False) -> dict[str, Any]:
    """Train every trial, draw the figures, write RESULTS.md; returns the summary figures.

    With `plot_only`, the runs recorded by the last full reproduction in `runs_dir` are redrawn
    (their settings and wall times included) without training again.
    """
    catalog = load_catalog(settings.catalog)
    started = time.perf_counter()
    runs: dict[str, list[Run]] = {"dqn": [], "sac-relaxed": []}
    plan = (("dqn", settings.dqn_episodes, settings.dqn_hyperparameters),
            ("sac-relaxed", settings.sac_episodes, settings.sac_hyperparameters))
    index_path = settings.runs_dir / RUNS_INDEX
    if plot_only:
        if not index_path.exists():
            raise ConfigError(f"--plot-only: no earlier runs recorded in {index_path}; run without it first")
        recorded = json.loads(index_path.read_text(encoding="utf-8"))
        for item in recorded["runs"]:
            runs[item["algorithm"]].append(read_run(item["algorithm"], item["trial"], item["seed"],
                                                    Path(item["metrics"]), item["wall_s"], item["summary"]))
        started -= float(recorded["training_wall_s"])
        settings = replace(settings, **{k: v for k, v in recorded["settings"].items() if k != "catalog"})
    else:
        index: list[dict[str, Any]] = []
        for algorithm, episodes, hyperparameters in plan:
            for trial in range(settings.trials):
                seed = settings.seed + trial
                out = settings.runs_dir / f"{algorithm}-seed{seed}"
                log(f"training {algorithm} trial {trial + 1}/{settings.trials} (seed {seed}, {episodes} episodes)")
                t0, c0 = time.perf_counter(), time.process_time()
                result = train(algorithm, catalog=settings.catalog, episodes=episodes, seed=seed,
                               weights=Weights(), hyperparameters=hyperparameters or None, out_dir=out)
                wall = time.perf_counter() - t0
                # wall time on a shared machine measures its load as much as the run: keep the CPU
                # time of this process and the load average beside it
                summary = {k: v for k, v in result.summary.items() if k != "validation"}
                summary.update(cpu_s=time.process_time() - c0, load_average=os.getloadavg()[0])
                runs[algorithm].append(read_run(algorithm, trial, seed, result.metrics_path, wall, summary))
                index.append({"algorithm": algorithm, "trial": trial, "seed": seed, "wall_s": wall,
                              "metrics": str(result.metrics_path), "summary": summary})
                log(f"  done in {wall:.0f} s")
        index_path.write_text(json.dumps({
            "runs": index, "training_wall_s": time.perf_counter() - started,
            "settings": {"trials": settings.trials, "dqn_episodes": settings.dqn_episodes,
                         "sac_episodes": settings.sac_episodes, "seed": settings.seed,
                         "dqn_hyperparameters": settings.dqn_hyperparameters,
                         "sac_hyperparameters": settings.sac_hyperparameters}}), encoding="utf-8")
    out = settings.out_dir
    plot_rewards(runs["dqn"], out / "fig2_dqn_rewards.png",
                 title=f"Figure 2: DQN total reward per episode ({catalog.name}, {settings.trials} trials)",
                 ylabel="total reward\n(F of the finished arm; 1 less\nif it filled up without a gripper)")
    plot_rewards(runs["sac-relaxed"], out / "fig3_sac_relaxed_rewards.png",
                 title=f"Figure 3: SAC total reward per episode on the relaxed problem ({settings.trials} trials)",
                 ylabel="total reward (+1 in range, -0.1 per kg)")
    strips = {}
    for i, figure in enumerate(range(4, 9)):
        path = out / f"fig{figure}_validation_goal{i + 1}.png"
        strips[figure] = plot_validation_strip(runs["dqn"], i, path, catalog, figure=figure)
    hybrid_strips: dict[int, list[dict[str, Any]]] = {}
    if settings.hybrid_metrics is not None:
        if not settings.hybrid_metrics.is_file():
            raise ConfigError(f"--hybrid-metrics: no file {settings.hybrid_metrics}")
        hybrid = [read_run("hybrid", 0, 0, settings.hybrid_metrics, 0.0, {})]
        for i in range(5):
            hybrid_strips[i + 1] = plot_validation_strip(hybrid, i, out / f"fig9_hybrid_goal{i + 1}.png", catalog,
                                                         figure=9)
    summary = _summary(runs, strips, time.perf_counter() - started, settings)
    summary["hybrid_strips"] = hybrid_strips
    write_results(settings, summary)
    log(f"wrote {settings.results_md} and {len(strips) + len(hybrid_strips) + 2} figures in {out}")
    return summary


def _summary(runs: dict[str, list[Run]], strips: dict[int, list[dict[str, Any]]], wall_s: float,
             settings: Settings) -> dict[str, Any]:
    out: dict[str, Any] = {"wall_s": wall_s, "settings": {
        "trials": settings.trials, "dqn_episodes": settings.dqn_episodes, "sac_episodes": settings.sac_episodes,
        "seed": settings.seed, "catalog": settings.catalog}, "strips": strips}
    for algorithm, group in runs.items():
        finals = [r.final_validation_success for r in group]
        tail = min(100, min(len(r.returns) for r in group))
        out[algorithm] = {
            "positive_from_episode": first_positive_episode(group),
            "final_validation_success": finals,
            "final_validation_success_mean": float(np.mean(finals)),
            "mean_return_last_100": float(np.mean([r.returns[-tail:].mean() for r in group])),
            "success_rate_last_100": [float(r.summary.get("success_rate", r.summary.get("success_rate_last_100", 0.0)))
                                      for r in group],
            "wall_s": [r.wall_s for r in group],
            "episodes_per_s": [len(r.returns) / r.wall_s for r in group],
            "cpu_s": [r.summary.get("cpu_s") for r in group],
            "load_average": [r.summary.get("load_average") for r in group],
        }
    return out


def _fmt_list(values: Sequence[float], pattern: str) -> str:
    return ", ".join(pattern.format(v) for v in values)


def _timing(figures: dict[str, Any]) -> str:
    """Wall time per trial, its episodes/s, and (when recorded) the CPU time and the load average after it."""
    text = f"{_fmt_list(figures['wall_s'], '{:.0f} s')} ({_fmt_list(figures['episodes_per_s'], '{:.1f}')} episodes/s)"
    cpu, load = figures.get("cpu_s") or [], figures.get("load_average") or []
    if cpu and all(v is not None for v in cpu) and all(v is not None for v in load):
        text += f"; CPU {_fmt_list(cpu, '{:.0f} s')}; load average {_fmt_list(load, '{:.1f}')}"
    return text


def _hybrid_section(settings: Settings, s: dict[str, Any], rel: Path) -> str:
    """Figure 9 (ours): the joint DQN + SAC designer's validation arrangements, when a hybrid run was given."""
    if not s.get("hybrid_strips"):
        return ""
    images = "\n".join(f"![Figure 9, goal {i}]({rel}/fig9_hybrid_goal{i}.png)" for i in s["hybrid_strips"])
    last = [rows[-1] for rows in s["hybrid_strips"].values()]
    reached = sum(bool(r["reached"]) for r in last)
    source = (HYBRID_SOURCE if settings.hybrid_metrics is not None
              and settings.hybrid_metrics.as_posix().endswith(HYBRID_VALIDATION.as_posix()) else "")
    return f"""## Figure 9 (ours, no counterpart in the paper): the hybrid designer's validation arrangements

The paper left the joint DQN + SAC training as future work. These strips come from the validation records
in `{settings.hybrid_metrics}` (not retrained by this command): the DQN picks each module or the continuous
link, the SAC sets the link's extension (printed on the blue blocks, in m). At its last validation it reached
{reached} of the 5 goals. Test-stream figures for this designer are in docs/BENCHMARKS.md.
{source}
{images}
"""


def write_results(settings: Settings, s: dict[str, Any]) -> None:
    """docs/RESULTS.md: our figures beside the paper's claims, with the budget and the differences."""
    dqn, sac = s["dqn"], s["sac-relaxed"]
    rel = settings.out_dir.relative_to(settings.results_md.parent) if settings.out_dir.is_relative_to(
        settings.results_md.parent) else settings.out_dir.resolve()

    def positive(value: int | None) -> str:
        return "never (within this budget)" if value is None else f"episode {value}"

    strip_lines = []
    for figure, rows in s["strips"].items():
        last = rows[-1]
        names = [m if isinstance(m, str) else m["name"] for m in last["modules"]]
        strip_lines.append(f"| {figure} | {rows[0]['goal_m']} | {len(rows)} | {last['episode']} | "
                           f"{'yes' if last['reached'] else 'no'} | {len(names)} modules: {' / '.join(names)} |")
    dqn_val = _fmt_list(dqn["final_validation_success"], "{:.0%}")
    sac_val = _fmt_list(sac["final_validation_success"], "{:.0%}")
    sac_rate = _fmt_list(sac["success_rate_last_100"], "{:.0%}")
    dqn_time, sac_time = _timing(dqn), _timing(sac)
    cmd = command(settings)
    text = f"""# Results: the paper's figures, re-created

Generated by `{cmd}` on {date.today().isoformat()} ({platform.machine()}, {platform.python_version()},
the shared 2-core development machine; total wall time {s['wall_s']:.0f} s). Every number here was
measured in that run; rerun the command to regenerate this file and the figures in `{settings.out_dir}`.

**Budget.** {settings.trials} trials (seeds {settings.seed}..{settings.seed + settings.trials - 1}) of each algorithm,
{settings.dqn_episodes} DQN episodes and {settings.sac_episodes} SAC episodes per trial
(the paper: 3 trials; the reference snapshot of its code trained 3,500 episodes).
Default hyperparameters of `armforge train` unless listed: DQN {settings.dqn_hyperparameters or 'defaults'},
SAC {settings.sac_hyperparameters or 'defaults'}.

## Figure 2: DQN total reward per episode

![Figure 2]({rel}/fig2_dqn_rewards.png)

| | paper | ours |
|---|---|---|
| mean reward turns positive | after ~{PAPER_POSITIVE_EPISODE} episodes | {positive(dqn['positive_from_episode'])} |
| final validation success (5 goals) | not reported as a number | {dqn_val} per trial |
| mean total reward, last 100 episodes | positive, rising | {dqn['mean_return_last_100']:+.3f} (mean of trials) |
| wall time per trial (CPU time, load average after it) | not reported | {dqn_time} |

## Figure 3: SAC on the relaxed problem (LinkDesign-v0)

![Figure 3]({rel}/fig3_sac_relaxed_rewards.png)

| | paper | ours |
|---|---|---|
| mean reward turns positive | after ~{PAPER_POSITIVE_EPISODE} episodes | {positive(sac['positive_from_episode'])} |
| final validation success (5 fixed ranges) | not reported | {sac_val} per trial |
| training success rate, last 100 episodes (sampled actions) | not reported | {sac_rate} |
| mean total reward, last 100 episodes | positive, rising | {sac['mean_return_last_100']:+.3f} |
| wall time per trial (CPU time, load average after it) | not reported | {sac_time} |

## Figures 4-8: validation arrangements (DQN, trial 1)

Each strip shows the greedy arrangement at evenly spaced validation episodes (the base on the left;
red actuators, grey brackets, blue links, yellow gripper; link blocks are wider for longer links).
Bracket labels: L/H = X5 light/heavy, then L/R = left/right, then in/out = pointing towards/away from the arm
(HRin = X5-heavy-right-inside); link labels give the extension, "twist" marks the pi/2-twisted presets.

| figure | goal (m) | strips | last episode | last reached | last arrangement |
|---|---|---|---|---|---|
{chr(10).join(strip_lines)}

{chr(10).join(f'![Figure {f}]({rel}/fig{f}_validation_goal{i + 1}.png)' for i, f in enumerate(range(4, 9)))}

{_hybrid_section(settings, s, rel)}
## What differs from the paper, and why

- **Catalog.** We use `{settings.catalog}` (HEBI X5/X8 actuators, six brackets, link presets of 0.25 and 0.5 m with
  twist 0 or pi/2, one gripper: 18 discrete choices for the DQN). The paper's module set is not fully listed, so
  our reward scale (mass penalty 0.1 per kg, 0.025 per actuator) matches but the arms it can build differ.
- **Reward curves are per episode, not cumulative.** The paper plots total reward per episode averaged over three
  trials; we plot the same per-episode quantity with a {SMOOTHING}-episode moving average (raw returns are -1..+1
  and too noisy to read) and the min-max band of the trials' smoothed curves instead of an unspecified spread.
- **Where the curve turns positive depends on exploration settings.** Our DQN explores uniformly for its first
  500 episodes (the reference snapshot's setting), so its reward cannot turn positive before then; the SAC's
  random phase is its first `random_steps` environment steps (600 steps = 200 episodes of 3 links).
- **The relaxed problem is specified loosely in the paper** ("the sum of the lengths and the sum of the twists must
  fall within a randomly generated range"). Ours: 3 links per episode; the range centre is uniform and its
  half-width is 5 % of the largest possible sum (2.25 m, 6 pi rad); +1 when both sums are in range, -0.1 per kg
  of link mass each step. A narrower or wider range moves the curve.
- **Budget.** This reproduction ran with the budget above on a shared 2-core machine; with fewer episodes than the
  paper, our curves stop earlier. Validation success is over the paper's five goals only (a coarse measure;
  held-out success over 500 goals is in docs/BENCHMARKS.md).
"""
    settings.results_md.parent.mkdir(parents=True, exist_ok=True)
    settings.results_md.write_text(text, encoding="utf-8")
