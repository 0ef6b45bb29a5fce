"""Held-out evaluation of a reward model on the downstream tasks, and a figure like LAMP's Fig. 3.

Episodes use the evaluation seeds ``reward_data_eval_seed(k, i)`` (:mod:`lamp_envs.seeds`, see
:mod:`lamp_rewards.builtin.data`), never used for training data. Every step is scored; the expert
runs until ``HOLD_STEPS`` after its first success, as in the training data. Per task:

- Spearman: rank correlation of reward and time step over each successful expert episode, for each
  of the task's instruction variants, averaged (goal >= 0.6);
- match: how often, at the episode's last frame, a matching instruction outscores a mismatched
  one (every pair of this task's variants and other tasks' variants; goal >= 80%);
- vs random: how often the expert's last-frame reward beats that of a random-action episode of the
  same task, for the same instruction.

Works for any registered reward model:
``python -m lamp_rewards.builtin.evaluate --model r3m --checkpoint PATH --out DIR``.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from scipy.stats import spearmanr
from tqdm import tqdm

from lamp_envs.arguments import checked
from lamp_rewards.builtin.data import DOWNSTREAM_IDS, eval_seed, rollout
from lamp_rewards.models import RewardModel, load_reward_model

RANDOM_SEED_OFFSET = 5_000  # random-action evaluation episodes: eval_seed(env, 5000 + i)


def held_out_episodes(text: str) -> int:
    """``--episodes``: more than RANDOM_SEED_OFFSET would reuse the random episodes' seeds."""
    return checked(text, int, "an integer", lambda n: 1 <= n <= RANDOM_SEED_OFFSET,
                   f"from 1 to {RANDOM_SEED_OFFSET}")  # fmt: skip


@dataclass
class TaskEpisodes:
    env_id: str
    instructions: tuple[str, ...]
    expert: list[tuple[np.ndarray, np.ndarray]]  # successful episodes' (frames, steps)
    random: list[np.ndarray]  # random-action episodes' frames


def collect(episodes: int, env_ids: tuple[str, ...], progress: bool = True) -> list[TaskEpisodes]:
    """Held-out expert (every step, successes only) and random-action episodes of each task."""
    out = []
    with tqdm(total=2 * episodes * len(env_ids), desc="rollouts", disable=not progress) as bar:
        for env_id in env_ids:
            env = gym.make(env_id)
            expert, random = [], []
            for i in range(episodes):
                seed = eval_seed(env_id, i)
                frames, steps, success, _ = rollout(env, seed, True, np.random.default_rng(seed), 1)
                if success:
                    expert.append((frames, steps))
                seed = eval_seed(env_id, RANDOM_SEED_OFFSET + i)
                frames, *_ = rollout(env, seed, False, np.random.default_rng(seed), 1)
                random.append(frames)
                bar.update(2)
            out.append(TaskEpisodes(env_id, tuple(env.unwrapped.task.instructions), expert, random))
            env.close()
    return out


def episode_rewards(model: RewardModel, frames: np.ndarray, instructions: list[str]) -> np.ndarray:
    """Rewards ``[len(instructions), T]``: frames encoded once, scored for each instruction."""
    features = model.encode_frames(frames)
    with torch.inference_mode():
        rows = [
            model.score(features, model.instruction_context(x), range(len(features))).float()
            for x in instructions
        ]
    return torch.stack(rows).cpu().numpy()


def evaluate(model: RewardModel, tasks: list[TaskEpisodes]) -> list[dict]:
    """One row of metrics per task (see the module docstring)."""
    all_instructions = [x for t in tasks for x in t.instructions]
    rows = []
    for task in tasks:
        own = list(task.instructions)
        others = [x for x in all_instructions if x not in own]
        correlations, matches, beats = [], [], []
        for (frames, steps), random_frames in zip(task.expert, task.random, strict=False):
            rewards = episode_rewards(model, frames, own + others)
            mine, theirs = rewards[: len(own)], rewards[len(own) :]
            correlations += [spearmanr(r, steps).statistic for r in mine]
            matches.append((mine[:, -1:] > theirs[:, -1][None]).mean())
            random_final = episode_rewards(model, random_frames, own)[:, -1]
            beats.append((mine[:, -1] > random_final).mean())
        rows.append(
            {
                "task": task.env_id,
                "episodes": len(task.expert),
                "spearman": float(np.nanmean(correlations)) if correlations else float("nan"),
                "match": float(np.mean(matches)) if matches else float("nan"),
                "vs_random": float(np.mean(beats)) if beats else float("nan"),
            }
        )
    return rows


def markdown_table(rows: list[dict], title: str) -> str:
    lines = [
        f"### {title}",
        "",
        "| task | episodes | Spearman (reward, step) | match > mismatched | expert > random |",
        "|---|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['task']} | {r['episodes']} | {r['spearman']:.3f} | {r['match']:.1%} "
            f"| {r['vs_random']:.1%} |"
        )
    mean = {k: np.nanmean([r[k] for r in rows]) for k in ("spearman", "match", "vs_random")}
    total = sum(r["episodes"] for r in rows)
    lines.append(
        f"| **average** | {total} | **{mean['spearman']:.3f}** | **{mean['match']:.1%}** "
        f"| **{mean['vs_random']:.1%}** |"
    )
    return "\n".join(lines) + "\n"


def figure(model: RewardModel, tasks: list[TaskEpisodes], path: str | Path, title: str) -> None:
    """Reward over one held-out expert episode per task, with its first, middle and last frames."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = [t for t in tasks if t.expert]
    columns = 4
    rows = -(-len(shown) // columns)
    fig = plt.figure(figsize=(4 * columns, 3.6 * rows), constrained_layout=True)
    outer = fig.add_gridspec(rows, columns)
    for n, task in enumerate(shown):
        frames, steps = task.expert[0]
        reward = episode_rewards(model, frames, [task.instructions[0]])[0]
        picks = [0, len(frames) // 2, len(frames) - 1]
        cell = outer[n // columns, n % columns].subgridspec(2, 3, height_ratios=(1, 1.3))
        for k, pick in enumerate(picks):
            ax = fig.add_subplot(cell[0, k])
            ax.imshow(frames[pick])
            ax.set_title(f"t={steps[pick]}", fontsize=8)
            ax.axis("off")
        ax = fig.add_subplot(cell[1, :])
        ax.plot(steps, reward, color="tab:blue")
        ax.scatter(steps[picks], reward[picks], color="tab:red", zorder=3, s=14)
        ax.set_title(f'{task.env_id}\n"{task.instructions[0]}"', fontsize=8)
        ax.set_xlabel("step", fontsize=8)
        ax.set_ylabel("reward", fontsize=8)
        ax.tick_params(labelsize=7)
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="builtin", help="registered reward model name")
    parser.add_argument("--checkpoint", default=None, help="its local checkpoint (if it needs one)")
    parser.add_argument(
        "--episodes", type=held_out_episodes, default=10,
        help=f"held-out episodes per task (at most {RANDOM_SEED_OFFSET})",
    )
    parser.add_argument("--out", default="builtin_eval", help="folder for the table and figure")
    parser.add_argument("--device", default=None, help="torch device (default: a GPU if any)")
    args = parser.parse_args(argv)
    model = load_reward_model(args.model, args.checkpoint, device=args.device)
    tasks = collect(args.episodes, DOWNSTREAM_IDS)
    rows = evaluate(model, tasks)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    title = f"{args.model} reward on held-out episodes"
    table = markdown_table(rows, title)
    print(table)
    (out / "evaluation.md").write_text(table)
    (out / "evaluation.json").write_text(json.dumps(rows, indent=2))
    figure(model, tasks, out / "figure.png", title)
    print(f"wrote {out / 'evaluation.md'}, {out / 'evaluation.json'} and {out / 'figure.png'}")


if __name__ == "__main__":
    main()
