"""Does the MWM agent's MAE see the reach target? Which variant does, and at what cost.

``lamp diagnose`` found that a ``small`` MWM run from scratch on ``LampReachTarget-v0`` could
not predict its own reward (docs/results/mwm.md). The reward is minus the tip's
distance to a red sphere that covers about 2 x 2 pixels of the 64 x 64 front view, so the
representation has to say where that sphere is. This script measures which MAE does:

Frames of ``LampReachTarget-v0`` under random actions (every step of 60 layouts; the first 45
to train each MAE and fit the probe, the last 15 held out). Each MAE variant trains
``--steps`` steps on batches of 128 frames (proprio in its state token, no instruction) with
the ``small`` preset's optimizer; then a ridge probe from its unmasked features (the tokens the
world model rebuilds) + proprio to the target's xyz, read from the simulator for this probe only
(no agent sees it), scored as the held-out mean distance. Variants (``VARIANTS``): the
``small`` preset's 4 x 4 tokens per view (16-pixel patches: at the paper's 95% masking the
encoder sees 1 patch of 32) and the paper's 8 x 8 grid (8-pixel patches: 6 of 128), the pixel
loss on masked patches only or on all patches (the MWM reference's ``masked_decoder_loss=False``),
the 4 x 4 grid masked 80% (6 of 32 visible), and the 8 x 8 grid masked 75% (the MWM
reference's 64-pixel setting; 32 of 128 visible). Baselines: the untrained MAE, raw pixels
pooled to 16 x 16. ``--image-size`` renders larger frames (the paper's 128 px),
``--reward-multiplier`` gives the reward in other units and ``--reward-weight`` scales the MAE's
reward-prediction loss (``mae_reward_scale``): the one signal in its objective that depends on
the target.

    python benchmarks/mae_design.py                 # about 30 min on 1 thread
    python benchmarks/mae_design.py --steps 300     # quicker, noisier
    python benchmarks/mae_design.py --variants 0 2  # some of VARIANTS
    python benchmarks/mae_design.py --image-size 128 --variants 0 2   # the paper's resolution
    python benchmarks/mae_design.py --variants 0 --reward-weight 100  # mae_reward_scale=100
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np
import torch
from feature_sac_design import FIT_LAYOUTS, STEPS, collect, probe_error

from lamp_agents.common.nets import Optimizer, chunked
from lamp_agents.mwm.agent import build_mae
from lamp_agents.mwm.config import MWMConfig, get_config
from lamp_agents.mwm.mae import MaskedAutoencoder

EVERY = 1  # every step: 2,700 frames to train on
BATCH = 128


# (pixels per patch, pixel loss on masked patches only, mask ratio): the small preset first
VARIANTS = (
    (16, True, 0.95), (16, False, 0.95), (16, True, 0.8), (8, True, 0.95), (8, False, 0.95),
    (8, True, 0.75),
)


def train(mae: MaskedAutoencoder, images: torch.Tensor, state: torch.Tensor, reward: torch.Tensor,
          config: MWMConfig, steps: int) -> float:  # fmt: skip
    """``steps`` MAE steps on random batches of the fit frames; seconds per step."""
    optimizer = Optimizer(mae.parameters(), config.mae_optimizer, "mae")
    generator = torch.Generator().manual_seed(0)
    start = time.perf_counter()
    for _ in range(steps):
        batch = torch.randint(len(images), (BATCH,), generator=generator)
        loss, _ = mae.loss(images[batch], state[batch], reward[batch])
        optimizer.step(loss)
    return (time.perf_counter() - start) / max(steps, 1)


@torch.no_grad()
def features(mae: MaskedAutoencoder, images: torch.Tensor, state: torch.Tensor) -> np.ndarray:
    return chunked(mae.features, images, state, chunk=256).flatten(1).numpy()


def build(config: MWMConfig, patch_size: int, masked_loss: bool, mask_ratio: float
          ) -> MaskedAutoencoder:  # fmt: skip
    variant = replace(config, mae_patch_size=patch_size, mask_ratio=mask_ratio)
    return build_mae(variant, state_dim=10, masked_loss=masked_loss)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=1000, help="MAE steps per variant")
    parser.add_argument("--image-size", type=int, default=64,
                        help="frame size (the small preset's 64; the paper's MAE sees 128)")
    parser.add_argument("--reward-multiplier", type=float, default=1.0,
                        help="multiplies the reward itself (100: in cm instead of m)")
    parser.add_argument("--reward-weight", type=float, default=1.0,
                        help="the MAE's reward loss scale (mae_reward_scale; the paper's 1)")
    parser.add_argument("--variants", type=int, nargs="+", default=range(len(VARIANTS)),
                        help=f"indices into VARIANTS {VARIANTS}")  # fmt: skip
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    front, wrist, state, goal = collect(EVERY, args.image_size)
    config = get_config("small", image_size=args.image_size, mae_reward_scale=args.reward_weight)
    images = torch.as_tensor(np.stack([front, wrist], axis=1))
    proprio = torch.as_tensor(state)
    # the task's reward (minus the tip's distance to the target) for the MAE's reward head
    distance = np.linalg.norm(state[:, 1:4] - goal, axis=1)
    reward = torch.as_tensor(-args.reward_multiplier * distance, dtype=torch.float32)
    fit = FIT_LAYOUTS * (STEPS // EVERY)
    spread = float(np.linalg.norm(goal[fit:] - goal.mean(0), axis=1).mean())
    print(f"target position from MAE features + proprio, held-out error over "
          f"{len(goal) - fit} frames (guessing the mean: {100 * spread:.1f} cm; success needs "
          f"< 3 cm); {args.image_size}-px frames, reward x {args.reward_multiplier:g}, reward "
          f"loss x {args.reward_weight:g}, {args.steps} MAE steps of {BATCH} frames per variant, "
          f"1 thread")  # fmt: skip
    as_small = (args.image_size, args.reward_multiplier, args.reward_weight) == (64, 1.0, 1.0)

    def report(name: str, feats: np.ndarray, seconds: float | None = None) -> None:
        error = probe_error(feats, state, goal, EVERY)
        cost = "" if seconds is None else f"  {1000 * seconds:6.0f} ms/step"
        print(f"   {name:56s} {feats.shape[1]:5d}-d  {100 * error:5.1f} cm{cost}", flush=True)

    pooled = torch.nn.functional.adaptive_avg_pool2d(
        images.flatten(0, 1).permute(0, 3, 1, 2).float(), 16
    ).flatten(1).view(len(images), -1)
    report("raw pixels pooled to 16 x 16 (both views)", pooled.numpy())
    untrained = build(config, *VARIANTS[0])
    report("untrained MAE, 16-px patches", features(untrained, images, proprio))
    for index in args.variants:
        patch, masked, ratio = VARIANTS[index]
        mae = build(config, patch, masked, ratio)
        seconds = train(mae, images[:fit], proprio[:fit], reward[:fit], config, args.steps)
        grid = config.image_size // patch
        name = (f"{grid} x {grid} tokens/view, {mae.num_visible} of {2 * grid * grid} visible, "
                f"loss on {'masked' if masked else 'all'} patches")  # fmt: skip
        name += " (small)" if index == 0 and as_small else ""
        report(name, features(mae, images, proprio), seconds)


if __name__ == "__main__":
    main()
