"""Every figure the package draws (``lamp plot``): an experiment's, from its logdir, and single
runs' learning curves.

An experiment's logdir gets:

finetune_curves.png    success rate and return against finetuning steps, per task and arm
                       (mean over seeds, band: its bootstrap 95% interval; the paper's Figure 5)
pretrain_curves.png    the pretraining evaluations' reach-and-grasp return per arm
                       (the paper's appendix figure)
sample_efficiency.png  IQM success rate over all runs of an arm against steps, 95% CIs
performance_profile.png  fraction of runs whose success AUC exceeds tau, 95% CIs
arm_scores.png         each arm's IQM success AUC with its 95% CI, and every run's AUC
                       (an ablation's arms side by side)
final_success.md       the summary's tables (see :mod:`lamp_agents.experiment.stats`)

Run logdirs (``lamp train|pretrain|finetune``, any agent) get one figure for all of them
(:func:`plot_runs`).
"""

from __future__ import annotations

import json
from collections import defaultdict
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lamp_agents.common.files import write_text
from lamp_agents.common.locks import is_experiment_logdir
from lamp_agents.experiment.stats import (
    BOOTSTRAP_REPS,
    Curves,
    arm_order,
    complete_seeds,
    load_curves,
    quiet_bootstrap,
    score_matrices,
    summary_table,
)
from lamp_agents.experiment.storage import read_rows

TABLE_FILE = "final_success.md"
RUN_FILES = ("curve.csv", "metrics.csv")  # a run's evaluations, and MWM's training log


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


BAND = "bootstrap 95% CI of the mean over seeds"


def bootstrap_band(
    values: Sequence[float], reps: int = BOOTSTRAP_REPS, seed: int = 0
) -> tuple[float, float, float]:
    """(mean, low, high): the mean of ``values`` and the 2.5th and 97.5th percentiles of the
    means of ``reps`` resamples (with replacement) of them."""
    values = np.asarray(values, dtype=float)
    rng = np.random.default_rng(seed)
    means = values[rng.integers(0, len(values), size=(reps, len(values)))].mean(axis=1)
    low, high = np.percentile(means, [2.5, 97.5])
    return float(values.mean()), float(low), float(high)


def _by_step(curves: Curves, arm: str, task: str, metric: int) -> tuple[np.ndarray, ...]:
    """(steps, mean, low, high) over the seeds of (arm, task) at each logged step, the band
    :func:`bootstrap_band`'s."""
    by_step: dict[int, list[float]] = defaultdict(list)
    for (a, t, _), points in curves.items():
        if (a, t) == (arm, task):
            for point in points:
                by_step[point[0]].append(point[metric])
    steps = np.array(sorted(by_step))
    bands = np.array([bootstrap_band(by_step[s]) for s in steps]).reshape(-1, 3)
    return steps, bands[:, 0], bands[:, 1], bands[:, 2]


def _budget(curves: Curves) -> int:
    return max(point[0] for points in curves.values() for point in points)


def plot_finetune_curves(logdir: Path, curves: Curves, columns: int = 4) -> Path:
    """Per task (``columns`` tasks a row): greedy success rate above, greedy return below."""
    plt = _pyplot()
    tasks = sorted({t for _, t, _ in curves})
    arms = arm_order({a for a, _, _ in curves})
    cols = min(columns, len(tasks))
    rows = 2 * -(-len(tasks) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.5 * cols, 3.2 * rows), squeeze=False)
    for empty in range(len(tasks), cols * rows // 2):  # the last row's unused places
        block, col = divmod(empty, cols)
        axes[2 * block][col].axis("off")
        axes[2 * block + 1][col].axis("off")
    for index, task in enumerate(tasks):
        block, col = divmod(index, cols)
        for metric, label in enumerate(("greedy success rate", "greedy return")):
            ax = axes[2 * block + metric][col]
            for arm in arms:
                n = sum(1 for a, t, _ in curves if (a, t) == (arm, task))
                if n:
                    steps, mean, low, high = _by_step(curves, arm, task, metric=metric + 1)
                    if metric == 0:  # success rates: the band stays inside [0, 1]
                        low, high = np.clip(low, 0.0, 1.0), np.clip(high, 0.0, 1.0)
                    (line,) = ax.plot(steps, mean, marker=".", label=f"{arm} (n={n})")
                    ax.fill_between(steps, low, high, alpha=0.2, color=line.get_color())
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
            if metric == 0:
                ax.set_title(f"{task}, {_budget(curves):,} finetuning steps", fontsize=10)
                ax.set_ylim(-0.05, 1.05)
            else:
                ax.set_xlabel("finetuning env steps")
    axes[0][0].legend(loc="best", fontsize="small", title=f"mean; band: {BAND}",
                      title_fontsize="x-small")  # fmt: skip
    fig.tight_layout()
    path = logdir / "finetune_curves.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_pretrain_curves(logdir: Path) -> Path | None:
    """Evaluation return (``info["eval_reward"]`` summed over greedy pretraining episodes)."""
    folders = sorted((logdir / "pretrain").glob("*/curve.csv"))
    if not folders:
        return None
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    budget = 0
    for curve in folders:
        rows = read_rows(curve)
        steps = [int(r["step"]) for r in rows]
        budget = max([budget, *steps])
        ax.plot(steps, [float(r["eval_return"]) for r in rows], marker=".", label=curve.parent.name)
    ax.set_xlabel("pretraining env steps")
    ax.set_ylabel("evaluation return (reach + 3 x grasp)")
    ax.set_title(f"LampPretrain-v0, {budget:,} steps: greedy episodes, unseen scenes", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small")
    fig.tight_layout()
    path = logdir / "pretrain_curves.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_statistics(logdir: Path, curves: Curves, reps: int = BOOTSTRAP_REPS) -> list[Path]:
    """rliable's sample-efficiency curve and performance profile of the finished runs."""
    from rliable import library as rly
    from rliable import metrics, plot_utils

    plt = _pyplot()
    tasks, matrices = score_matrices(curves)
    # Sample efficiency: [seeds, tasks, evaluations] success per arm, at the shared steps.
    steps = sorted(set.intersection(*({p[0] for p in c} for c in curves.values())))
    per_step = {}
    for arm in matrices:
        seeds = complete_seeds(curves, arm, tasks)
        per_step[arm] = np.array(
            [[[dict((p[0], p[1]) for p in curves[(arm, t, s)])[x] for x in steps] for t in tasks]
             for s in seeds]
        )  # fmt: skip
    with quiet_bootstrap():
        iqm, ci = rly.get_interval_estimates(
            per_step,
            lambda s: np.array([metrics.aggregate_iqm(s[..., i]) for i in range(s.shape[-1])]),
            reps=reps,
            random_state=np.random.RandomState(0),
        )
    fig, ax = plt.subplots(figsize=(6, 4))
    plot_utils.plot_sample_efficiency_curve(
        np.array(steps), iqm, ci, algorithms=list(per_step), ax=ax,
        xlabel="finetuning env steps", ylabel="IQM success rate", labelsize="medium",
        ticklabelsize="small",
    )  # fmt: skip
    title = f"{', '.join(tasks)}, {_budget(curves):,} finetuning steps"
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize="small", title="IQM; band: stratified bootstrap 95% CI",
              title_fontsize="x-small")  # fmt: skip
    fig.tight_layout()
    paths = [logdir / "sample_efficiency.png"]
    fig.savefig(paths[0], dpi=100)
    plt.close(fig)
    taus = np.linspace(0.0, 1.0, 41)
    with quiet_bootstrap():
        profiles, profile_cis = rly.create_performance_profile(matrices, taus, reps=reps)
    fig, ax = plt.subplots(figsize=(6, 4))
    plot_utils.plot_performance_profiles(
        profiles, taus, performance_profile_cis=profile_cis, ax=ax,
        xlabel=r"success AUC $\tau$", ylabel=r"fraction of runs with score $> \tau$",
    )  # fmt: skip
    ax.set_title(title, fontsize=9)
    ax.legend(list(profiles), fontsize="small", title="band: stratified bootstrap 95% CI",
              title_fontsize="x-small")  # fmt: skip
    fig.tight_layout()
    paths.append(logdir / "performance_profile.png")
    fig.savefig(paths[1], dpi=100)
    plt.close(fig)
    return paths


def draw_arm_scores(ax: Any, summary: dict[str, Any]) -> None:
    """One row per arm of ``summary`` (``summary.json``'s layout): its IQM success AUC, the
    IQM's 95% interval as a bar, and each run's success AUC as a dot (the seeds behind it)."""
    arms = arm_order(summary["arms"])
    for row, arm in enumerate(arms):
        stats = summary["arms"][arm]
        (low, high), iqm = stats["ci95"], stats["iqm_success_auc"]
        ax.plot([low, high], [row, row], color="C0", linewidth=6, alpha=0.35, solid_capstyle="butt")
        ax.plot([iqm], [row], "|", color="C0", markersize=16, markeredgewidth=2)
        runs = [r["success_auc"] for r in summary["runs"] if r["arm"] == arm]
        ax.plot(runs, [row] * len(runs), "o", color="k", markersize=3, alpha=0.6)
        ax.annotate(f"{iqm:.2f} [{low:.2f}, {high:.2f}]", (1.0, row), xycoords=("axes fraction",
                    "data"), xytext=(4, 0), textcoords="offset points", va="center",
                    fontsize="small")  # fmt: skip
    ax.set_yticks(range(len(arms)), arms)
    ax.set_ylim(len(arms) - 0.5, -0.5)  # the first arm on top
    ax.set_xlabel("success AUC (bar: IQM's stratified bootstrap 95% CI; dots: runs)")
    ax.grid(axis="x", alpha=0.3)


def plot_arm_scores(logdir: Path, summary: dict[str, Any]) -> Path:
    """:func:`draw_arm_scores` of the summary, titled with its tasks."""
    plt = _pyplot()
    arms = len(summary["arms"])
    fig, ax = plt.subplots(figsize=(7, 1.2 + 0.45 * arms))
    draw_arm_scores(ax, summary)
    ax.set_title(f"{', '.join(summary['tasks'])}: IQM success AUC per arm", fontsize=9)
    fig.tight_layout()
    path = logdir / "arm_scores.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def report(logdir: str | Path, reps: int = BOOTSTRAP_REPS) -> tuple[str, list[Path]]:
    """Summary, table and every figure of a logdir; returns the table and the files written."""
    from lamp_agents.experiment.stats import SUMMARY_FILE, summarize

    logdir = Path(logdir)
    summary = summarize(logdir, reps=reps)
    curves = load_curves(logdir)
    table = summary_table(summary)
    write_text(logdir / TABLE_FILE, table)
    files = [logdir / SUMMARY_FILE, logdir / TABLE_FILE, plot_finetune_curves(logdir, curves)]
    files += [*plot_statistics(logdir, curves, reps), plot_arm_scores(logdir, summary)]
    pretrain = plot_pretrain_curves(logdir)
    return table, files + ([pretrain] if pretrain else [])


# --- single runs' curves (``lamp plot RUN_DIR ...``) --------------------------------------------


def read_run_curves(logdir: str | Path) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """(training episodes, greedy evaluations) of one run, column-wise: the evaluations of its
    ``curve.csv`` (every agent's), and the training episodes of an MWM run's training log
    ``metrics.csv`` (``kind=episode`` rows; an older MWM run's evaluations are its
    ``kind=eval`` rows there). ``logdir`` may also name such a CSV file itself."""
    path = Path(logdir)
    if not path.exists():
        raise FileNotFoundError(
            f"{path} does not exist: give the logdir of a run (lamp train, pretrain, finetune) "
            "or of an experiment (lamp experiment)"
        )
    if path.is_file() and path.suffix != ".csv":
        raise ValueError(f"{path} is a file, not a run's folder or its curve.csv / metrics.csv")
    folder, files = (path, RUN_FILES) if path.is_dir() else (path.parent, (path.name,))
    found = [folder / name for name in files if (folder / name).is_file()]
    if not found:
        raise FileNotFoundError(
            f"{path} holds no run's curves (no curve.csv or metrics.csv): give runs' logdirs, "
            "or one experiment's logdir alone"
        )
    episodes: dict[str, np.ndarray] = {}
    evaluations: dict[str, np.ndarray] | None = None
    for file in found:
        rows = read_rows(file)
        if rows and "kind" in rows[0]:  # a training log
            episodes = _columns(r for r in rows if r["kind"] == "episode")
            legacy = _columns(r for r in rows if r["kind"] == "eval")
            evaluations = legacy if evaluations is None else evaluations
        else:
            evaluations = _columns(rows)
    return episodes, evaluations or {}


def _columns(rows: Iterable[dict[str, str]]) -> dict[str, np.ndarray]:
    rows = list(rows)
    keys = sorted({k for row in rows for k, v in row.items() if v not in ("", None)} - {"kind"})
    return {k: np.array([float(r[k]) if r.get(k) else np.nan for r in rows]) for k in keys}


def moving_average(values: np.ndarray, window: int) -> np.ndarray:
    """Mean of the last ``window`` values at each point (fewer at the start)."""
    sums = np.cumsum(np.insert(values, 0, 0.0))
    counts = np.minimum(np.arange(1, len(values) + 1), window)
    return (sums[1:] - sums[np.arange(1, len(values) + 1) - counts]) / counts


def plot_runs(
    logdirs: Sequence[str | Path], out: str | Path, window: int = 5, title: str | None = None
) -> Path:
    """One line per run (labelled ``parent/name``): its training episodes' return (a moving
    average over ``window`` episodes, the raw points faint behind it; MWM runs log them), and
    its greedy evaluations' success rate and return. ``title`` defaults to the runs' env ids
    (from their ``config.json``) and step budget. Returns the PNG's path."""
    out = Path(out)
    if out.suffix.lower() != ".png":
        raise ValueError(f"--out {out}: the figure is a PNG, give a path ending in .png")
    runs = {f"{Path(d).resolve().parent.name}/{Path(d).name}": d for d in logdirs}
    curves = {label: read_run_curves(logdir) for label, logdir in runs.items()}
    empty = [str(runs[label]) for label, (episodes, evals) in curves.items()
             if not len(episodes.get("step", ())) and not len(evals.get("step", ()))]  # fmt: skip
    if empty:
        raise ValueError(f"no evaluations or episodes yet in {', '.join(empty)}: nothing to draw")
    plt = _pyplot()
    with_episodes = any("return" in episodes for episodes, _ in curves.values())
    # a panel of training episodes only where a run logs them (MWM does, feature-SAC not)
    panels = 3 if with_episodes else 2
    fig, axes = plt.subplots(1, panels, figsize=(13 * panels / 3 + 0.5 * (3 - panels), 3.6))
    episode_ax, success_ax, return_ax = axes if with_episodes else (None, *axes)
    envs, budget = set(), 0
    for label, logdir in runs.items():
        config = Path(logdir) / "config.json"
        if config.is_file():
            envs.add(json.loads(config.read_text()).get("env_id", ""))
        episodes, evals = curves[label]
        budget = max([budget, *(int(x) for c in (episodes, evals) for x in c.get("step", []))])
        if "return" in episodes and episode_ax is not None:
            smooth = moving_average(episodes["return"], window)
            (line,) = episode_ax.plot(episodes["step"], smooth, label=label)
            episode_ax.plot(episodes["step"], episodes["return"], color=line.get_color(), alpha=0.2)
        for ax, key in zip((success_ax, return_ax), ("success_rate", "return"), strict=True):
            if key in evals:
                ax.plot(evals["step"], evals[key], marker="o", label=label)
    names = (f"training episode return (mean of {window})", "evaluation success rate",
             "evaluation return")  # fmt: skip
    for ax, name in zip(axes, names[3 - panels :], strict=True):
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
    success_ax.set_ylim(-0.05, 1.05)
    labelled = [ax for ax in axes if ax.get_legend_handles_labels()[0]]
    if labelled:  # one legend, on the first panel with lines (a run may have no evaluations)
        labelled[0].legend(fontsize=8)
    envs.discard("")
    fig.suptitle(title or f"{', '.join(sorted(envs)) or 'runs'}, {budget:,} env steps", fontsize=11)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


__all__ = [
    "bootstrap_band",
    "is_experiment_logdir",
    "moving_average",
    "plot_finetune_curves",
    "plot_pretrain_curves",
    "plot_runs",
    "plot_statistics",
    "read_run_curves",
    "report",
]
