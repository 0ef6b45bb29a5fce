"""Train the built-in reward model with R3M's objectives on the rendered demonstrations.

Each step samples successful expert episodes (envs uniformly, then episodes), four frames of each
(``o_1`` and three sorted times ``a < b < c``) and, per episode, a failed (random-action) episode
of the same env, then minimises:

- time-contrastive (TCN, R3M): ``F(o_a)`` closer to ``F(o_b)`` than to the farther ``F(o_c)`` and
  to other episodes' frames (InfoNCE on cosine similarity);
- progress (R3M's language objective): ``G(o_1, o_j, x) > G(o_1, o_i, x)`` for ``j > i`` on an
  episode that fulfils ``x`` (pairwise logistic over ``1 < a < b < c``);
- language: at ``b`` and ``c`` the right instruction outscores mismatched ones (other tasks'
  instructions, sentences about other object classes, and the other objects in the same scene);
- failure: an episode that fails ``x`` scores below the expert's late frame ``c`` for ``x``, at a
  random frame and at its last one.

Frames get random shifts (+-4 pixels) so the convnet does not memorise layouts. MiniLM is frozen:
every sentence is embedded once, before training. bf16 autocast (where the CPU has native bf16)
with channels-last convolutions.
``python -m lamp_rewards.builtin.train --data DIR --out lamp_rewards/assets/builtin/model.pt``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.nn import functional
from tqdm import tqdm

from lamp_envs.arguments import non_negative_int, positive_float, positive_int
from lamp_rewards.builtin.data import PRETRAIN_ID, Episode, load_shards
from lamp_rewards.models.builtin import DEFAULT_CONFIG, BuiltinNet, MiniLM, save_checkpoint
from lamp_rewards.models.precision import bf16_pays

SHIFT = 4  # pixels of random translation
TCN_TEMPERATURE = 0.1
N_MISMATCHED = 8


@dataclass
class TrainConfig:
    steps: int = 4000
    batch: int = 48  # successful episodes per step (plus as many failed ones)
    lr: float = 1e-3
    weight_decay: float = 1e-4
    seed: int = 0
    log_every: int = 100


class Dataset:
    """Episodes as one uint8 frame tensor plus index arrays, and every sentence embedded once."""

    def __init__(self, episodes: list[Episode], text_encoder: MiniLM):
        self.frames = torch.from_numpy(np.concatenate([e.frames for e in episodes]))
        self.frames = self.frames.permute(0, 3, 1, 2).contiguous(memory_format=torch.channels_last)
        lengths = np.array([len(e.frames) for e in episodes])
        self.starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
        self.lengths = lengths
        sentences = sorted({s for e in episodes for s in (*e.labels, *e.distractors)})
        self.sentence_index = {s: i for i, s in enumerate(sentences)}
        self.sentences = sentences
        self.embeddings = torch.cat(
            [text_encoder(sentences[i : i + 256]) for i in range(0, len(sentences), 256)]
        )
        # A sentence's group: the downstream env it names, or the object class it is about.
        groups = {}
        for e in episodes:
            for s in e.labels:
                groups[s] = f"{PRETRAIN_ID}:{e.target}" if e.env_id == PRETRAIN_ID else e.env_id
        self.pool = np.array([self.sentence_index[s] for s in groups])
        group_names = sorted(set(groups.values()))
        self.pool_group = np.array([group_names.index(groups[s]) for s in groups])
        self.pool_pretrain = np.array([g.startswith(PRETRAIN_ID) for g in groups.values()])
        self.pretrain = [e.env_id == PRETRAIN_ID for e in episodes]
        self.labels = [np.array([self.sentence_index[s] for s in e.labels]) for e in episodes]
        self.group = [group_names.index(groups[e.labels[0]]) if e.success else -1 for e in episodes]
        self.distractors = [
            np.array([self.sentence_index[s] for s in e.distractors], int) for e in episodes
        ]
        envs = sorted({e.env_id for e in episodes})
        self.positives = {
            env: np.array([i for i, e in enumerate(episodes) if e.env_id == env and e.success])
            for env in envs
        }
        self.failures = {
            env: np.array([i for i, e in enumerate(episodes) if e.env_id == env and not e.success])
            for env in envs
        }
        self.envs = [env for env in envs if len(self.positives[env]) and len(self.failures[env])]
        if not self.envs:
            raise ValueError("training needs, for some env, successful and failed episodes")
        for pretrain in sorted(set(self.pretrain)):
            domain = self.pool_pretrain == pretrain
            if len(set(self.pool_group[domain])) < 2:
                kind = "pretraining object classes" if pretrain else "downstream tasks"
                raise ValueError(
                    f"training needs sentences of at least two {kind} to mismatch an episode's "
                    "instruction with: add the data of another env"
                )

    def mismatched(self, episode: int, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` sentences the episode does not fulfil: half from its own scene's other objects
        when it has them, the rest from other groups of its domain: other downstream tasks'
        instructions, or sentences about other object classes."""
        own = self.distractors[episode]
        n_own = min(len(own), n // 2)
        same_domain = self.pool_pretrain == self.pretrain[episode]
        others = self.pool[(self.pool_group != self.group[episode]) & same_domain]
        chosen = [rng.choice(own, n_own, replace=False)] if n_own else []
        chosen.append(rng.choice(others, n - n_own, replace=len(others) < n - n_own))
        return np.concatenate(chosen)


def sample_batch(data: Dataset, rng: np.random.Generator, batch: int) -> dict[str, torch.Tensor]:
    """Frame indices, instructions and mismatched instructions for one step."""
    frames, positive_sentences, negative_sentences = [], [], []
    times = []
    for _ in range(batch):
        env = data.envs[int(rng.integers(len(data.envs)))]
        p = int(rng.choice(data.positives[env]))
        q = int(rng.choice(data.failures[env]))
        length = data.lengths[p]
        abc = np.sort(rng.choice(np.arange(1, length), 3, replace=length - 1 < 3))
        d = int(rng.integers(data.lengths[q]))
        start_p, start_q = data.starts[p], data.starts[q]
        last_q = start_q + data.lengths[q] - 1
        frames.append([start_p, *(start_p + abc), start_q, start_q + d, last_q])
        times.append([0, *abc])
        x = int(rng.choice(data.labels[p]))
        positive_sentences.append(x)
        negative_sentences.append(data.mismatched(p, rng, N_MISMATCHED))
    return {
        "frames": torch.as_tensor(np.array(frames), dtype=torch.long),  # [B, 7]
        "times": torch.as_tensor(np.array(times), dtype=torch.long),  # [B, 4]
        "sentence": torch.as_tensor(positive_sentences, dtype=torch.long),  # [B]
        "mismatched": torch.as_tensor(np.stack(negative_sentences), dtype=torch.long),  # [B, K]
    }


def random_shift(pixels: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """Translate each frame by up to ``SHIFT`` pixels (edge pixels repeat), as DrQ does."""
    n, _, h, w = pixels.shape
    shift = (torch.rand(n, 2, generator=generator) * 2 - 1) * (2 * SHIFT / w)
    theta = torch.zeros(n, 2, 3)
    theta[:, 0, 0] = theta[:, 1, 1] = 1.0
    theta[:, :, 2] = shift
    grid = functional.affine_grid(theta, (n, 3, h, w), align_corners=False)
    shifted = functional.grid_sample(pixels, grid, padding_mode="border", align_corners=False)
    return shifted.contiguous(memory_format=torch.channels_last)


def losses(
    net: BuiltinNet, data: Dataset, batch: dict[str, torch.Tensor], generator: torch.Generator
) -> dict[str, torch.Tensor]:
    """R3M's objectives on one batch (see the module docstring)."""
    index = batch["frames"]
    b = len(index)
    pixels = random_shift(data.frames[index.flatten()].float(), generator)
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16_pays("cpu")):
        features = net.frames(pixels).float().view(b, 7, -1)
    f0, fa, fb, fc, q0, qd, q_last = features.unbind(1)

    z = functional.normalize(features[:, 1:4], dim=-1)
    za, zb, zc = z.unbind(1)
    near = (za * zb).sum(-1, keepdim=True)
    far = (za * zc).sum(-1, keepdim=True)
    other = za @ zb.T  # other episodes' frames (the diagonal is the positive, masked out)
    other = other.masked_fill(torch.eye(b, dtype=torch.bool), -math.inf)
    logits = torch.cat([near, far, other], dim=1) / TCN_TEMPERATURE
    tcn = functional.cross_entropy(logits, torch.zeros(b, dtype=torch.long))

    x = data.embeddings[batch["sentence"]]  # [B, 384]
    rewards = net.reward(f0.unsqueeze(1), torch.stack([f0, fa, fb, fc], 1), x.unsqueeze(1))
    times = batch["times"]
    pairs = [(0, 1), (1, 2), (2, 3), (1, 3), (0, 3)]
    progress_terms, weights = [], []
    for i, j in pairs:
        progress_terms.append(functional.softplus(rewards[:, i] - rewards[:, j]))
        weights.append((times[:, j] > times[:, i]).float())
    weight = torch.stack(weights, 1)
    progress = (torch.stack(progress_terms, 1) * weight).sum() / weight.sum().clamp(min=1)

    wrong = data.embeddings[batch["mismatched"]]  # [B, K, 384]
    language = 0.0
    for column, frame in ((2, fb), (3, fc)):
        wrong_rewards = net.reward(f0.unsqueeze(1), frame.unsqueeze(1), wrong)  # [B, K]
        logits = torch.cat([rewards[:, column : column + 1], wrong_rewards], dim=1)
        language = language + functional.cross_entropy(logits, torch.zeros(b, dtype=torch.long))
    language = language / 2

    failed = net.reward(q0.unsqueeze(1), torch.stack([qd, q_last], 1), x.unsqueeze(1))
    failure = functional.softplus(failed - rewards[:, 3:4]).mean()
    # Only differences of rewards are trained: keep their scale moderate for RL.
    regulariser = 1e-4 * features.pow(2).mean() + 1e-3 * rewards.pow(2).mean()
    total = tcn + progress + language + failure + regulariser
    return {
        "loss": total,
        "tcn": tcn,
        "progress": progress,
        "language": language,
        "failure": failure,
    }


def train(
    data_dir: str | Path,
    out: str | Path,
    config: TrainConfig = TrainConfig(),  # noqa: B008  (a frozen default)
    progress: bool = True,
) -> dict:
    """Train from the shards in ``data_dir`` and write the checkpoint ``out``; returns metadata."""
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    generator = torch.Generator().manual_seed(config.seed)
    start = time.perf_counter()
    episodes = load_shards(data_dir)
    data = Dataset(episodes, MiniLM(torch.device("cpu")))
    net = BuiltinNet(**DEFAULT_CONFIG)
    net.frames.to(memory_format=torch.channels_last)
    optimizer = torch.optim.AdamW(net.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    schedule = torch.optim.lr_scheduler.OneCycleLR(
        optimizer, max_lr=config.lr, total_steps=config.steps, pct_start=0.05
    )
    history: list[dict[str, float]] = []
    running: dict[str, float] = {}
    bar = tqdm(range(1, config.steps + 1), desc="train", disable=not progress)
    for step in bar:
        terms = losses(net, data, sample_batch(data, rng, config.batch), generator)
        optimizer.zero_grad(set_to_none=True)
        terms["loss"].backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 5.0)
        optimizer.step()
        schedule.step()
        for key, value in terms.items():
            running[key] = running.get(key, 0.0) + float(value.detach())
        if step % config.log_every == 0 or step == config.steps:
            count = config.log_every if step % config.log_every == 0 else step % config.log_every
            mean = {k: round(v / count, 4) for k, v in running.items()}
            history.append({"step": step, **mean})
            bar.set_postfix(mean)
            if progress:
                tqdm.write(json.dumps(history[-1]))
            running = {}
    metadata = {
        "seed": config.seed,
        "steps": config.steps,
        "batch": config.batch,
        "episodes": len(episodes),
        "train_seconds": round(time.perf_counter() - start, 1),
        "history": history,
    }
    save_checkpoint(net, out, metadata)
    return metadata


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True, help="folder of .npz shards (builtin.data)")
    parser.add_argument("--out", required=True, help="checkpoint to write (model.pt)")
    parser.add_argument(
        "--seed", type=non_negative_int, default=0, help="the training's seed (default 0)"
    )
    parser.add_argument(
        "--steps",
        type=positive_int,
        default=TrainConfig.steps,
        help="gradient steps (default %(default)s)",
    )
    parser.add_argument(
        "--batch",
        type=positive_int,
        default=TrainConfig.batch,
        help="batch size (default %(default)s)",
    )
    parser.add_argument(
        "--lr", type=positive_float, default=TrainConfig.lr,
        help="Adam learning rate (default %(default)s)",
    )
    args = parser.parse_args(argv)
    config = TrainConfig(steps=args.steps, batch=args.batch, lr=args.lr, seed=args.seed)
    metadata = train(args.data, args.out, config)
    size = Path(args.out).stat().st_size / 2**20
    print(f"wrote {args.out} ({size:.1f} MiB) in {metadata['train_seconds']:.0f} s")


if __name__ == "__main__":
    main()
