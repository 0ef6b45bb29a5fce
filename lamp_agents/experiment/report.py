"""Markdown tables of results, rendered from their files, so that a number on a results page is
the number in the data: ``python -m lamp_agents.experiment.report PATH [--only KIND]``.

What PATH may be, and what it gives:

- an experiment logdir (``summary.json``, ``results.csv``, ``runs_done.csv``): the arms' IQM
  success AUC with its interval, final success per task and the probabilities of improvement
  (kind ``summary``), then every run's evaluations (kind ``runs``);
- a folder of run logdirs (each with a ``curve.csv`` or ``metrics.csv``, and a ``config.json``
  where the agent writes one) or of such CSV files (kind ``runs``): a row per run with the
  settings that differ between runs, its evaluations and its training episodes, then, per group
  of runs that differ only in seed, their final success with a bootstrap 95% interval;
- an experiment's ``summary.json``: its tables alone;
- a ``diagnosis.json`` of ``lamp diagnose``, or a folder holding several (kind ``diagnoses``):
  the checks, a column per run;
- a CSV file: its table (a long table of (label, step, value) rows gets a column per label);
- any other file: its text, as a code block.

The documentation site renders them where a page holds a line ``<!-- lamp-report PATH [KIND]
-->`` (PATH relative to the page; indented, the tables are too, e.g. inside a collapsed block):
the site's hooks (``docs/hooks.py``) call :func:`on_page_markdown`.
"""

from __future__ import annotations

import argparse
import json
import re
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lamp_agents.common.arguments import refuse
from lamp_agents.experiment.plots import RUN_FILES
from lamp_agents.experiment.stats import SUMMARY_FILE, arm_order, load_curves, summary_table
from lamp_agents.experiment.storage import RUNS_DONE_FILE, read_rows, row_key
from lamp_envs.checks import check_choice

KINDS = ("summary", "runs", "diagnoses")
DIRECTIVE = re.compile(r"( *)<!-- lamp-report (\S+)(?: (\w+))? -->")


def fmt(value: Any) -> str:
    """A cell: text and numbers of up to 4 decimals as they are, longer floats rounded (2
    decimals, or 3 significant digits below 1)."""
    text = str(value)
    try:
        number = float(text)
    except ValueError:
        return text
    if "." not in text or len(text.split(".")[1]) <= 4 or not np.isfinite(number):
        return text
    return f"{number:.3g}" if abs(number) < 1 else f"{number:.2f}"


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(cell) for cell in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


# --- an experiment logdir -------------------------------------------------------------------


def experiment_tables(logdir: Path, only: str | None = None) -> str:
    """``summary.json``'s tables (kind ``summary``), then each run's evaluations, success
    (greedy return) at each step (kind ``runs``)."""
    parts = []
    if only in (None, "summary"):
        parts.append(summary_table(json.loads((logdir / SUMMARY_FILE).read_text())))
    if only in (None, "runs"):
        curves = load_curves(logdir)
        minutes = {row_key(r): float(r["seconds"]) / 60 for r in read_rows(logdir / RUNS_DONE_FILE)}
        steps = sorted({point[0] for points in curves.values() for point in points})
        order = {arm: i for i, arm in enumerate(arm_order({a for a, _, _ in curves}))}
        rows = []
        for key in sorted(curves, key=lambda k: (order[k[0]], k[1], k[2])):
            at = {point[0]: point for point in curves[key]}
            cells = [f"{at[s][1]:.2f} ({at[s][2]:.1f})" if s in at else "–" for s in steps]
            rows.append([*key, *cells, f"{minutes[key]:.1f}" if key in minutes else "–"])
        header = ["arm", "task", "seed", *(f"{s:,}" for s in steps), "minutes"]
        runs = "Every run: greedy success rate (return) at each evaluation step\n\n"
        parts.append(runs + markdown_table(header, rows))
    return "\n".join(parts)


# --- a folder of runs -------------------------------------------------------------------------


def run_sources(folder: Path) -> dict[str, Path]:
    """{name: path} of the runs in ``folder``: sub-folders holding a run's CSV and CSV files with
    a ``step`` column and evaluations (``success_rate``) or a ``kind`` column."""
    sources = {}
    for path in sorted(folder.iterdir()):
        if path.is_dir() and any((path / name).is_file() for name in RUN_FILES):
            sources[path.name] = path
        elif path.suffix == ".csv":
            header = set(next(iter(read_rows(path)), {}))
            if "step" in header and header & {"success_rate", "kind"}:
                sources[path.stem] = path
    return sources


def run_settings(path: Path) -> dict[str, str]:
    """A run logdir's ``config.json``, flat (the agent config's fields at the top level); paths
    by their last part."""
    file = path / "config.json"
    if not file.is_file():
        return {}
    saved = json.loads(file.read_text())
    flat = {**{k: v for k, v in saved.items() if k != "config"}, **saved.get("config", {})}
    return {k: Path(v).name if "/" in str(v) else str(v) for k, v in flat.items()}


def _training(episodes: dict[str, np.ndarray], parts: int = 4) -> list[str]:
    """Successful training episodes (k of n) and the mean return in ``parts`` equal spans of
    steps; blanks for a run that logs no training episodes."""
    if "return" not in episodes:
        return ["–", "–"]
    steps, returns = episodes["step"], episodes["return"]
    edges = np.linspace(0, steps.max(), parts + 1)
    spans = [
        returns[(steps > lo) & (steps <= hi)] for lo, hi in zip(edges, edges[1:], strict=False)
    ]
    means = ", ".join(f"{span.mean():.1f}" if span.size else "–" for span in spans)
    wins = int(np.sum(episodes.get("success", np.zeros_like(returns)) > 0))
    return [f"{wins} of {len(returns)}", means]


def runs_tables(folder: Path, reps: int = 2_000) -> str:
    """A row per run (differing settings, evaluations, training episodes), then per group of
    runs that differ only in seed, their final success: mean, bootstrap 95% CI, min–max."""
    from lamp_agents.experiment.plots import bootstrap_band, read_run_curves

    sources = run_sources(folder)
    if not sources:
        raise FileNotFoundError(f"{folder} holds no runs ({' or '.join(RUN_FILES)})")
    settings = {name: run_settings(path) for name, path in sources.items()}
    keys = sorted({k for s in settings.values() for k in s})
    differing = [k for k in keys if len({s.get(k, "–") for s in settings.values()}) > 1]
    curves = {name: read_run_curves(path) for name, path in sources.items()}
    steps = sorted({int(s) for _, evals in curves.values() for s in evals.get("step", [])})
    rows, finals = [], defaultdict(list)
    for name, (episodes, evals) in curves.items():
        at = {int(s): i for i, s in enumerate(evals.get("step", []))}
        cells = [_eval_cell(evals, at[s]) if s in at else "–" for s in steps]
        values = [settings[name].get(k, "–") for k in differing]
        rows.append([name, *values, *cells, *_training(episodes)])
        if "success_rate" in evals:
            group = tuple(v for k, v in zip(differing, values, strict=True) if k != "seed")
            finals[group].append(float(evals["success_rate"][-1]))
    header = ["run", *differing, *(f"{s:,}" for s in steps)]
    header += ["successful training episodes", "training return, 4 spans of steps"]
    text = "Greedy success rate (return) at each evaluation step\n\n"
    text += markdown_table(header, rows)
    configured = all(settings.values())  # without config.json, runs cannot be grouped
    if configured and any(len(v) > 1 for v in finals.values()):
        grouped = [k for k in differing if k != "seed"]
        table = []
        for group, values in finals.items():
            mean, low, high = bootstrap_band(values, reps)
            interval = f"{mean:.2f} [{low:.2f}, {high:.2f}]"
            table.append([*group, len(values), interval, f"{min(values):.2f}–{max(values):.2f}"])
        text += "\nFinal success over seeds\n\n" + markdown_table(
            [*grouped, "runs", "mean [bootstrap 95% CI]", "min–max"], table
        )
    return text


def _eval_cell(evals: dict[str, np.ndarray], i: int) -> str:
    if "success_rate" in evals and np.isfinite(evals["success_rate"][i]):
        return f"{evals['success_rate'][i]:.2f} ({evals['return'][i]:.1f})"
    return f"({evals['return'][i]:.1f})" if "return" in evals else "–"


# --- diagnoses, CSV files, text --------------------------------------------------------------


def diagnoses_table(path: Path) -> str:
    """The checks of one ``diagnosis.json`` or of every one under a folder, a column each."""
    from lamp_agents.mwm.diagnostics import Diagnosis

    files = [path] if path.is_file() else sorted(path.rglob("diagnosis.json"))
    if not files:
        raise FileNotFoundError(f"{path} holds no diagnosis.json")
    names = [_diagnosis_name(file, path) for file in files]
    columns = [dict(Diagnosis(**json.loads(file.read_text())).rows()) for file in files]
    rows = [[check, *(column[check] for column in columns)] for check in columns[0]]
    return markdown_table(["check", *names], rows)


def _diagnosis_name(file: Path, root: Path) -> str:
    if file == root:
        return "result"
    parts = [p for p in file.relative_to(root).parent.parts if p != "diagnosis"]
    return "/".join(parts) or root.name


def csv_table(path: Path) -> str:
    """A CSV file as a table; one of (label, step, value) columns pivoted to a column per
    label, a row per step."""
    rows = read_rows(path)
    if not rows:
        raise ValueError(f"{path} has no rows")
    header = list(rows[0])
    text = [k for k in header if not all(_is_number(r[k]) for r in rows)]
    if "step" in header and len(header) == 3 and len(text) == 1:
        (label,) = text
        (value,) = (k for k in header if k not in (label, "step"))
        labels = list(dict.fromkeys(r[label] for r in rows))
        cells = {(r["step"], r[label]): r[value] for r in rows}
        steps = sorted({r["step"] for r in rows}, key=float)
        table = [[s, *(cells.get((s, lab), "–") for lab in labels)] for s in steps]
        return f"{value} by step\n\n" + markdown_table(["step", *labels], table)
    return markdown_table(header, [[r[k] for k in header] for r in rows])


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def render(path: str | Path, only: str | None = None) -> str:
    """Markdown for ``path`` (see the module docs); ``only`` picks one of :data:`KINDS`."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path} does not exist")
    if only is not None:
        check_choice("kind", only, KINDS)
    if path.is_file():
        if path.name == "diagnosis.json":
            return diagnoses_table(path)
        if path.name == SUMMARY_FILE:
            return summary_table(json.loads(path.read_text()))
        if path.suffix == ".csv":
            return csv_table(path)
        return f"```text\n{path.read_text().rstrip()}\n```\n"
    if (path / SUMMARY_FILE).is_file():
        return experiment_tables(path, only)
    parts = []
    if only in (None, "runs") and run_sources(path):
        parts.append(runs_tables(path))
    if only in (None, "diagnoses") and any(path.rglob("diagnosis.json")):
        parts.append(diagnoses_table(path))
    if not parts:
        raise FileNotFoundError(f"{path} holds no results this module renders")
    return "\n".join(parts)


def on_page_markdown(markdown: str, page: Any, **_: Any) -> str:
    """mkdocs hook: each ``<!-- lamp-report PATH [KIND] -->`` line outside code fences replaced
    by its tables."""
    base = Path(page.file.abs_src_path).parent
    lines, fenced = [], False
    for line in markdown.split("\n"):
        if line.lstrip().startswith(("```", "~~~")):
            fenced = not fenced
        match = None if fenced else DIRECTIVE.fullmatch(line)
        if match:
            tables = render(base / match[2], match[3]).rstrip("\n").split("\n")
            lines += [match[1] + row if row else row for row in tables]
        else:
            lines.append(line)
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m lamp_agents.experiment.report", description=__doc__.split("\n")[0]
    )
    parser.add_argument("paths", nargs="+", type=Path, metavar="PATH")
    parser.add_argument("--only", choices=KINDS, help="one kind of a folder's tables")
    args = parser.parse_args(argv)
    for path in args.paths:
        try:
            print(render(path, args.only))
        except (OSError, ValueError) as error:  # no such path, or no runs or tables in it
            refuse(parser, str(error))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())


__all__ = [
    "csv_table",
    "diagnoses_table",
    "experiment_tables",
    "markdown_table",
    "on_page_markdown",
    "render",
    "run_sources",
    "runs_tables",
]
