"""How often a feature-SAC run's own training transitions held the item, read from its saved
replay (``replay.npz``): per chunk of env steps, the share of transitions in the grasped branch
of the staged reward and, in the other branch, the tip's distance to the item.

    python benchmarks/replay_grasps.py RUN_LOGDIR [--chunk 5000]

The grasp tasks' shaped reward (``lamp_envs.tasks.base.staged_reward``) is ``exp(-d(item,
tip))`` until the item is grasped and ``1 + exp(-d(item, goal))`` while it is, so a reward above
1 is a grasped step and below 1 gives the tip's distance as ``-ln r``. A run that never holds the
item in its own data cannot learn to lift it: this tells exploration from credit assignment.
Tasks with another reward (reach, push) are refused.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from lamp_agents.sb3.replay_file import REPLAY_FILE

STAGED = ("LampPickUpCup-v0", "LampPickAndLift-v0")  # exp(-d) before the grasp, 1 + ... after


def chunks(rewards: np.ndarray, size: int) -> list[dict[str, float]]:
    """Per ``size`` transitions: start step, share grasped, median and 10th percentile of the
    tip-to-item distance (cm) over the not-grasped ones."""
    rows = []
    for start in range(0, len(rewards), size):
        part = rewards[start : start + size]
        free = part[part <= 1.0]
        distance = -np.log(np.clip(free, 1e-9, 1.0)) * 100 if len(free) else np.array([np.nan])
        rows.append({"start": start, "grasped": float((part > 1.0).mean()),
                     "median_cm": float(np.median(distance)),
                     "p10_cm": float(np.percentile(distance, 10))})  # fmt: skip
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("logdir", type=Path)
    parser.add_argument("--chunk", type=int, default=5_000)
    args = parser.parse_args()
    record = json.loads((args.logdir / "config.json").read_text())
    env_id, config = record["env_id"], record["config"]
    if env_id not in STAGED:
        raise SystemExit(f"{env_id} has no staged grasp reward; give a run of {', '.join(STAGED)}")
    if (config["action_repeat"], config["n_envs"]) != (1, 1):
        raise SystemExit("the replay's rewards are one env step's only without action repeat "
                         "and with one training env")  # fmt: skip
    with np.load(args.logdir / REPLAY_FILE) as saved:
        rewards = saved["rewards"].ravel()
        pos, full = int(saved["state"][0]), bool(saved["state"][1])
    filled = len(rewards) if full else min(pos, len(rewards))
    rewards = rewards[:filled]  # in step order while the buffer has not wrapped
    print(f"{args.logdir} ({env_id}): {filled} transitions in its replay")
    print("env steps        grasped  tip to item, not grasped: median (cm)  10th pct (cm)")
    for row in chunks(rewards, args.chunk):
        end = min(row["start"] + args.chunk, filled)
        print(f"{row['start']:>6}-{end:<7} {row['grasped']:8.4f}  "
              f"{row['median_cm']:37.1f}  {row['p10_cm']:13.1f}")  # fmt: skip


if __name__ == "__main__":
    main()
