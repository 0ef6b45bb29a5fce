"""Few-seed statistics of an experiment with ``rliable`` (Agarwal et al. 2021): point
estimates with 95% stratified-bootstrap intervals, and the figures that go with them.

A run's score is its **success AUC**: the mean of its evaluations' success rates over
finetuning (evaluations are equally spaced, so this is the area under the success curve
divided by its length); ``final_success`` is its last evaluation. Per arm: the IQM of the
scores over all runs (tasks x seeds), with its interval. Between arms: the probability of
improvement P(X > Y) of ``lamp`` over ``scratch`` and over the novelty-only arms.
"""

from __future__ import annotations

import json
import warnings
from collections import defaultdict
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from lamp_agents.common.files import write_text
from lamp_agents.experiment.grid import ARMS
from lamp_agents.experiment.storage import RESULTS_FILE, finished_runs, read_rows

SUMMARY_FILE = "summary.json"
COMPARISONS = (("lamp", "scratch"), ("lamp", "p2e"), ("lamp", "rnd"), ("lamp", "vlm"))
BOOTSTRAP_REPS = 2_000

Curves = dict[tuple[str, str, int], list[tuple[int, float, float]]]


def load_curves(logdir: Path) -> Curves:
    """{(arm, task, seed): [(step, success_rate, return), ...]} of finished runs, by step."""
    done = finished_runs(logdir)
    curves: Curves = defaultdict(list)
    for row in read_rows(logdir / RESULTS_FILE):
        key = (row["arm"], row["task"], int(row["seed"]))
        if key in done:
            curves[key].append((int(row["step"]), float(row["success_rate"]), float(row["return"])))
    return {key: sorted(points) for key, points in curves.items()}


def arm_order(arms: Any) -> list[str]:
    """The paper's arms first, in :data:`ARMS` order, then ablation variants by name."""
    arms = set(arms)
    base = [a for a in ARMS if a in arms]
    return base + sorted(arms - set(base))


def complete_seeds(curves: Curves, arm: str, tasks: list[str]) -> list[int]:
    """The seeds of ``arm`` that ran every task (rliable needs full [seeds, tasks] matrices)."""
    seeds = sorted({s for a, _, s in curves if a == arm})
    return [s for s in seeds if all((arm, t, s) in curves for t in tasks)]


def score_matrices(curves: Curves) -> tuple[list[str], dict[str, np.ndarray]]:
    """Tasks, and per arm a ``[seeds, tasks]`` matrix of success AUCs over
    :func:`complete_seeds` (rliable's layout)."""
    tasks = sorted({task for _, task, _ in curves})
    matrices = {}
    for arm in arm_order({a for a, _, _ in curves}):
        seeds = complete_seeds(curves, arm, tasks)
        if seeds:
            matrices[arm] = np.array(
                [[np.mean([p[1] for p in curves[(arm, t, s)]]) for t in tasks] for s in seeds]
            )
    return tasks, matrices


def comparisons(arms: list[str]) -> list[tuple[str, str]]:
    """The pairs whose probability of improvement a summary gives: :data:`COMPARISONS`, then
    each arm variant (``lamp@style6``, ``lamp@fresh``) over ``scratch`` and over its base arm."""
    pairs = [(x, y) for x, y in COMPARISONS if x in arms and y in arms]
    for variant in (a for a in arms if "@" in a):
        base = variant.split("@")[0]
        pairs += [(variant, y) for y in ("scratch", base) if y in arms and y != variant]
    return pairs


@contextmanager
def quiet_bootstrap() -> Iterator[None]:
    """rliable passes ``random_state`` to ``arch``, which warns that it is deprecated."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "random_state is deprecated", FutureWarning)
        yield


def summarize(logdir: str | Path, reps: int = BOOTSTRAP_REPS, seed: int = 0) -> dict[str, Any]:
    """Compute ``summary.json`` (and write it into the logdir): per run, per arm, per pair."""
    from rliable import library as rly
    from rliable import metrics

    logdir = Path(logdir)
    curves = load_curves(logdir)
    if not curves:
        raise ValueError(f"no finished runs in {logdir / RESULTS_FILE}")
    runs = [
        {"arm": arm, "task": task, "seed": s, "final_success": points[-1][1],
         "success_auc": float(np.mean([p[1] for p in points])), "final_return": points[-1][2]}
        for (arm, task, s), points in sorted(curves.items())
    ]  # fmt: skip
    tasks, matrices = score_matrices(curves)
    state = np.random.RandomState(seed)
    with quiet_bootstrap():
        iqm, iqm_ci = rly.get_interval_estimates(
            matrices, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=reps, random_state=state
        )
    arms = {}
    for arm, matrix in matrices.items():
        finals = [r["final_success"] for r in runs if r["arm"] == arm]
        arms[arm] = {
            "iqm_success_auc": float(iqm[arm][0]),
            "ci95": [float(iqm_ci[arm][0][0]), float(iqm_ci[arm][1][0])],
            "final_success_mean": float(np.mean(finals)),
            "runs": int(matrix.size),
        }
    pairs = {f"{x}>{y}": (matrices[x], matrices[y]) for x, y in comparisons(list(matrices))}
    improvement = {}
    if pairs:
        with quiet_bootstrap():
            p, p_ci = rly.get_interval_estimates(
                pairs,
                lambda x, y: np.array([metrics.probability_of_improvement(x, y)]),
                reps=reps,
                random_state=state,
            )
        for name in pairs:
            low, high = p_ci[name][0][0], p_ci[name][1][0]
            improvement[name] = {"p": float(p[name][0]), "ci95": [float(low), float(high)]}
    summary = {
        "score": "success_auc: mean success rate over a run's evaluations",
        "tasks": tasks,
        "runs": runs,
        "arms": arms,
        "probability_of_improvement": improvement,
        "bootstrap_reps": reps,
    }
    write_text(logdir / SUMMARY_FILE, json.dumps(summary, indent=1) + "\n")
    return summary


def summary_table(summary: dict[str, Any]) -> str:
    """Markdown tables of a summary: arms (IQM with interval, mean final success), then pairs."""
    lines = [
        "| arm | runs | IQM success AUC [95% CI] | mean final success |",
        "|---|---:|---|---:|",
    ]
    for arm, s in summary["arms"].items():
        lo, hi = s["ci95"]
        lines.append(
            f"| {arm} | {s['runs']} | {s['iqm_success_auc']:.2f} [{lo:.2f}, {hi:.2f}] | "
            f"{s['final_success_mean']:.2f} |"
        )
    tasks = summary["tasks"]
    lines += ["", "Final success per task, mean ± std over seeds (n)", ""]
    lines += ["| arm | " + " | ".join(tasks) + " |", "|---" * (len(tasks) + 1) + "|"]
    for arm in summary["arms"]:
        cells = []
        for task in tasks:
            finals = [
                r["final_success"] for r in summary["runs"] if (r["arm"], r["task"]) == (arm, task)
            ]
            cells.append(
                f"{np.mean(finals):.2f} ± {np.std(finals):.2f} ({len(finals)})" if finals else "–"
            )
        lines.append(f"| {arm} | " + " | ".join(cells) + " |")
    if summary["probability_of_improvement"]:
        lines += ["", "| comparison | P(X > Y) [95% CI] |", "|---|---|"]
        for name, s in summary["probability_of_improvement"].items():
            lo, hi = s["ci95"]
            lines.append(f"| {name} | {s['p']:.2f} [{lo:.2f}, {hi:.2f}] |")
    return "\n".join(lines) + "\n"


__all__ = [
    "SUMMARY_FILE",
    "arm_order",
    "comparisons",
    "complete_seeds",
    "load_curves",
    "summarize",
    "summary_table",
]
