"""Gather separate run logdirs into one experiment-style logdir, so that ``lamp plot --logdir``
gives their rliable summary and figures as it does for ``lamp experiment``'s own runs.

    python scripts/gather_runs.py OUT --task ENV_ID [--until STEP] ARM=RUN_LOGDIR [...]

Each run is recorded under its arm label (an arm variant such as ``lamp@fresh`` is compared with
``scratch`` and with its base arm); its seed is read from its folder's name (``..._seedN``).
A run already recorded in OUT is skipped, so the command can be re-run as runs finish.
``--until`` keeps each curve's evaluations up to that env step, so that runs which went on past
a common budget are compared at it (a run's seconds are then those of its last kept evaluation).
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from lamp_agents.experiment.plots import read_run_curves
from lamp_agents.experiment.storage import record_run

SEED = re.compile(r"_seed(\d+)$")


def gather(
    out: Path, task: str, runs: list[tuple[str, Path]], until: int | None = None
) -> int:
    """Record each run that has evaluations (a run not yet evaluated is left for a later
    call), its evaluations up to ``until`` env steps if given; returns how many were new."""
    out.mkdir(parents=True, exist_ok=True)
    new = 0
    for arm, folder in runs:
        match = SEED.search(folder.name)
        if match is None:
            raise ValueError(f"{folder}: its name does not end in _seedN")
        _, evaluations = read_run_curves(folder)
        if not len(evaluations.get("step", ())):
            continue  # not yet evaluated: recorded once it is
        if until is not None:
            kept = evaluations["step"] <= until
            if not kept.any():
                raise ValueError(f"{folder}: no evaluation at or before step {until}")
            evaluations = {key: values[kept] for key, values in evaluations.items()}
        steps = evaluations["step"].astype(int)
        columns = zip(steps, evaluations["success_rate"], evaluations["return"], strict=True)
        curve = [{"step": int(s), "success_rate": float(r), "return": float(g)}
                 for s, r, g in columns]  # fmt: skip
        who = {"arm": arm, "task": task, "seed": int(match.group(1))}
        seconds = float(evaluations["seconds"][-1]) if "seconds" in evaluations else float("nan")
        new += record_run(out, who, curve, {"steps": int(steps[-1]), "seconds": round(seconds, 1)})
    return new


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("--task", required=True)
    parser.add_argument("--until", type=int, help="keep evaluations up to this env step")
    parser.add_argument("runs", nargs="+", metavar="ARM=RUN_LOGDIR")
    args = parser.parse_args()
    runs = []
    for item in args.runs:
        arm, sep, folder = item.partition("=")
        if not sep or not arm:
            parser.error(f"{item!r} is not ARM=RUN_LOGDIR")
        runs.append((arm, Path(folder)))
    print(f"{gather(args.out, args.task, runs, args.until)} new runs recorded in {args.out}")


if __name__ == "__main__":
    main()
