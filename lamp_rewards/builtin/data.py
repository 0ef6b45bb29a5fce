"""Rendered demonstrations for the built-in reward model: what happened, and what was said of it.

Every episode is rendered by the suite itself (64 x 64 front camera) and kept every
``FRAME_STRIDE``-th step (plus the last), as uint8 frames with the env step of each:

- downstream tasks (8): the scripted expert, run until ``HOLD_STEPS`` after its first success,
  paired with the task's instruction variants; plus smoothed random-action episodes (failures).
- ``LampPretrain-v0`` (randomized textures, random objects): the expert reaches, grasps and lifts
  the object nearest the gripper; its instructions are relevant-verb sentences (imperative and
  statement forms) about the grasped object's synonyms, its distractors the same about the other
  objects in the scene. Random-action episodes fail a sentence about a random scene object.

Seeds (:mod:`lamp_envs.seeds`): episode ``i`` of env ``k`` of kind ``kind`` (0 expert, 1
random) is reset to ``reward_data_seed(seed, k, kind, i)``, in ``REWARD_DATA_TRAINING_SEEDS``;
the held-out evaluation episodes to ``reward_data_eval_seed(k, i)``, in
``REWARD_DATA_EVALUATION_SEEDS``, disjoint from it and from the agents' evaluation layouts.

One compressed ``.npz`` shard per env id. ``python -m lamp_rewards.builtin.data --out DIR``.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import lamp_envs
from lamp_envs.arguments import non_negative_int, positive_int
from lamp_envs.seeds import check_run_seed, reward_data_eval_seed, reward_data_seed
from lamp_rewards.prompts import RELEVANT_VERBS, SYNONYMS, fill_template

PRETRAIN_ID = lamp_envs.PRETRAIN_ENV_ID
DOWNSTREAM_IDS = lamp_envs.TASK_ENV_IDS
ALL_IDS: tuple[str, ...] = (PRETRAIN_ID, *DOWNSTREAM_IDS)
FRAME_STRIDE = 3
HOLD_STEPS = 12  # steps kept after the first success: the goal state, briefly held
RANDOM_STEPS = (30, 90)  # length range of random-action episodes (experts take ~10-60 steps)
SENTENCES_PER_OBJECT = 8


@dataclass
class Episode:
    """One rendered episode; ``labels`` are fulfilled if ``success``, else attempted and failed."""

    env_id: str
    seed: int
    frames: np.ndarray  # uint8 [T, 64, 64, 3]
    steps: np.ndarray  # int [T], env step of each frame (0 = the reset observation)
    success: bool
    expert: bool
    labels: list[str]
    target: str = ""  # the object class the labels are about (pretrain), else ""
    distractors: list[str] = field(default_factory=list)  # said of other objects in the scene


def object_sentences(object_class: str, rng: np.random.Generator, n: int) -> list[str]:
    """``n`` distinct relevant-verb sentences about ``object_class`` under random synonyms."""
    nouns = SYNONYMS[object_class.strip().lower()]
    pairs = [(verb, noun) for verb in RELEVANT_VERBS for noun in nouns]
    chosen = rng.choice(len(pairs), size=min(n, len(pairs)), replace=False)
    return [fill_template(*pairs[int(i)]) for i in chosen]


def train_seed(seed: int, env_id: str, kind: int, index: int) -> int:
    return reward_data_seed(seed, ALL_IDS.index(env_id), kind, index)


def eval_seed(env_id: str, index: int) -> int:
    return reward_data_eval_seed(ALL_IDS.index(env_id), index)


def rollout(
    env: gym.Env,
    seed: int,
    expert: bool,
    rng: np.random.Generator,
    stride: int = FRAME_STRIDE,
) -> tuple[np.ndarray, np.ndarray, bool, dict]:
    """Frames (every ``stride``-th step and the last), their steps, success and the last info.

    An expert runs to the time limit and a random episode a random length of temporally smoothed
    random actions (so it moves like a robot); either stops ``HOLD_STEPS`` after its first
    success.
    """
    obs, info = env.reset(seed=seed)
    policy = lamp_envs.make_expert(env) if expert else None
    length = lamp_envs.MAX_EPISODE_STEPS if expert else int(rng.integers(*RANDOM_STEPS))
    frames, steps = [obs["image_front"]], [0]
    action = np.zeros(4, np.float32)
    success_step = None
    for step in range(1, length + 1):
        if policy is not None:
            action = policy(obs)
        else:
            action = np.clip(0.7 * action + 0.7 * rng.uniform(-1, 1, 4), -1, 1).astype(np.float32)
        obs, _, _, _, info = env.step(action)
        if info["is_success"] and success_step is None:
            success_step = step
        last = step == length or (success_step is not None and step >= success_step + HOLD_STEPS)
        if step % stride == 0 or last:
            frames.append(obs["image_front"])
            steps.append(step)
        if last:
            break
    return np.stack(frames), np.asarray(steps, np.int16), bool(info["is_success"]), info


def _pretrain_labels(
    env: gym.Env, success: bool, info: dict, rng: np.random.Generator
) -> tuple[list[str], str, list[str]]:
    """Sentences about the lifted object (or, for a failure, a random one), its class, and
    sentences about the other objects in the scene."""
    task = env.unwrapped.task
    classes = list(info["objects"])
    target = None
    if success:
        lifted = (i.class_name for b, i in task.objects if task.grasped(b) and task.lifted(b))
        target = next(lifted, None)
    if target is None:
        target = classes[int(rng.integers(len(classes)))]
    labels = object_sentences(target, rng, SENTENCES_PER_OBJECT)
    others = sorted({c for c in classes if c != target})
    distractors = [s for c in others for s in object_sentences(c, rng, SENTENCES_PER_OBJECT)]
    return labels, target, distractors


def generate_env(
    env_id: str, seed: int, n_expert: int, n_random: int, progress: tqdm | None = None
) -> list[Episode]:
    """Expert then random episodes of one env, deterministic under ``seed``."""
    env = gym.make(env_id)
    episodes = []
    try:
        for kind, count in ((0, n_expert), (1, n_random)):
            for index in range(count):
                episode_seed = train_seed(seed, env_id, kind, index)
                rng = np.random.default_rng(episode_seed)
                frames, steps, success, info = rollout(env, episode_seed, kind == 0, rng)
                if env_id == PRETRAIN_ID:
                    labels, target, distractors = _pretrain_labels(env, success, info, rng)
                else:
                    labels, target, distractors = list(env.unwrapped.task.instructions), "", []
                episodes.append(
                    Episode(
                        env_id,
                        episode_seed,
                        frames,
                        steps,
                        success,
                        kind == 0,
                        labels,
                        target,
                        distractors,
                    )
                )
                if progress is not None:
                    progress.update(1)
    finally:
        env.close()
    return episodes


def save_shard(path: Path, episodes: list[Episode]) -> None:
    """All episodes of one env in one compressed ``.npz`` (frames concatenated)."""
    lengths = np.array([len(e.frames) for e in episodes], np.int32)
    np.savez_compressed(
        path,
        env_id=np.array(episodes[0].env_id),
        frames=np.concatenate([e.frames for e in episodes]),
        steps=np.concatenate([e.steps for e in episodes]),
        lengths=lengths,
        seeds=np.array([e.seed for e in episodes], np.int64),
        success=np.array([e.success for e in episodes]),
        expert=np.array([e.expert for e in episodes]),
        labels=np.array(json.dumps([e.labels for e in episodes])),
        targets=np.array(json.dumps([e.target for e in episodes])),
        distractors=np.array(json.dumps([e.distractors for e in episodes])),
    )


def load_shards(folder: str | Path) -> list[Episode]:
    """Every episode of every shard in ``folder`` (sorted by file name)."""
    paths = sorted(Path(folder).glob("*.npz"))
    if not paths:
        raise FileNotFoundError(f"no .npz shards in {folder} (run python -m {__name__} --out DIR)")
    episodes = []
    for path in paths:
        with np.load(path) as shard:
            starts = np.concatenate([[0], np.cumsum(shard["lengths"])])
            frames, steps = shard["frames"], shard["steps"]
            labels = json.loads(str(shard["labels"]))
            targets = json.loads(str(shard["targets"]))
            distractors = json.loads(str(shard["distractors"]))
            for i in range(len(shard["lengths"])):
                a, b = starts[i], starts[i + 1]
                episodes.append(
                    Episode(
                        str(shard["env_id"]),
                        int(shard["seeds"][i]),
                        frames[a:b],
                        steps[a:b],
                        bool(shard["success"][i]),
                        bool(shard["expert"][i]),
                        labels[i],
                        targets[i],
                        distractors[i],
                    )
                )
    return episodes


def generate(
    out: str | Path,
    seed: int = 0,
    episodes_per_task: int = 60,
    random_per_task: int = 25,
    pretrain_episodes: int = 120,
    env_ids: tuple[str, ...] = ALL_IDS,
    progress: bool = True,
) -> list[Path]:
    """Write one shard per env id into ``out`` (none for an env given no episodes); returns
    their paths."""
    check_run_seed(seed)
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    counts = {
        e: (pretrain_episodes, pretrain_episodes // 3)
        if e == PRETRAIN_ID
        else (episodes_per_task, random_per_task)
        for e in env_ids
    }
    counts = {e: n for e, n in counts.items() if sum(n)}
    if not counts:
        raise ValueError("no episodes to generate: every count is 0")
    total = sum(a + b for a, b in counts.values())
    paths = []
    with tqdm(total=total, desc="episodes", disable=not progress) as bar:
        for env_id, (n_expert, n_random) in counts.items():
            bar.set_postfix_str(env_id)
            episodes = generate_env(env_id, seed, n_expert, n_random, bar)
            path = folder / f"{env_id}.npz"
            save_shard(path, episodes)
            paths.append(path)
    return paths


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="folder for the .npz shards")
    parser.add_argument(
        "--seed", type=non_negative_int, default=0, help="the data's run seed (default 0)"
    )
    parser.add_argument(
        "--episodes-per-task", type=positive_int, default=60, help="expert episodes"
    )
    parser.add_argument(
        "--random-per-task", type=non_negative_int, default=25, help="random-action episodes"
    )
    parser.add_argument(
        "--pretrain-episodes",
        type=non_negative_int,
        default=120,
        help="LampPretrain experts (and 1/3 random)",
    )
    args = parser.parse_args(argv)
    start = time.perf_counter()
    paths = generate(
        args.out, args.seed, args.episodes_per_task, args.random_per_task, args.pretrain_episodes
    )
    size = sum(p.stat().st_size for p in paths) / 2**20
    print(f"wrote {len(paths)} shards ({size:.1f} MiB) in {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
