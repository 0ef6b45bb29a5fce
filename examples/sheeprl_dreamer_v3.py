"""An independent world model on a lamp task: sheeprl's DreamerV3, next to this package's MWM.

sheeprl (``pip install sheeprl``) runs any Gymnasium id, so the envs need no glue beyond the
right keys: both cameras go to its CNN encoder and decoder, the 10-D proprio to its MLP ones.
This script sizes DreamerV3 like MWM's ``small`` preset (256-unit layers, a 256-d recurrent
state, 16 x 16 discrete latents, one update of 16 x 16 sequences every 10 env steps: the same
~26 trained steps per env step), runs it on the CPU, and plots its training-episode returns
against an MWM run's (its ``metrics.csv``) on the same task and budget:

    lamp train --env LampReachTarget-v0 --preset small --steps 12000 --logdir runs/mwm
    python examples/sheeprl_dreamer_v3.py --steps 12000 --logdir runs/dv3 --compare runs/mwm

If DreamerV3 learns where MWM does not, MWM has a bug; if neither does, the budget is short.
Any sheeprl override can follow ``--`` (e.g. ``-- algo.replay_ratio=0.5``).
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
from pathlib import Path

import numpy as np


def sheeprl_command(env_id: str, steps: int, logdir: Path, seed: int) -> list[str]:
    """``sheeprl`` with DreamerV3 sized as MWM's ``small`` preset, on the CPU, one env."""
    keys = ["[image_front,image_wrist]", "[state]"]
    overrides = {
        "exp": "dreamer_v3",
        "algo": "dreamer_v3_XS",
        "env": "gym",
        "env.id": f"lamp_envs:{env_id}",
        "env.num_envs": 1,
        "env.capture_video": False,
        "env.screen_size": 64,
        "algo.cnn_keys.encoder": keys[0],
        "algo.cnn_keys.decoder": keys[0],
        "algo.mlp_keys.encoder": keys[1],
        "algo.mlp_keys.decoder": keys[1],
        "algo.total_steps": steps,
        "algo.learning_starts": 600,  # MWM small's prefill
        "algo.replay_ratio": 0.1,  # one update every 10 env steps
        "algo.per_rank_batch_size": 16,
        "algo.per_rank_sequence_length": 16,
        "algo.mlp_layers": 2,
        "algo.world_model.stochastic_size": 16,
        "algo.world_model.discrete_size": 16,
        "buffer.size": steps,
        "buffer.checkpoint": False,
        "checkpoint.every": steps,
        "metric.log_every": 600,
        "fabric.accelerator": "cpu",
        "num_threads": 2,
        "seed": seed,
        "log_root": str(logdir),
        "root_dir": "dreamer_v3",
        "run_name": f"{env_id}_seed{seed}",
    }
    return [sys.executable, "-c", "from sheeprl.cli import run; run()"] + [
        f"{key}={value}" for key, value in overrides.items()
    ]


def sheeprl_returns(logdir: Path) -> tuple[np.ndarray, np.ndarray]:
    """(env steps, mean training-episode return) as sheeprl logged them (TensorBoard)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = sorted(logdir.rglob("events.out.tfevents.*"))
    if not events:
        raise FileNotFoundError(f"sheeprl wrote no TensorBoard events under {logdir}")
    points: dict[int, float] = {}
    for path in events:
        accumulator = EventAccumulator(str(path))
        accumulator.Reload()
        if "Rewards/rew_avg" in accumulator.Tags()["scalars"]:
            points.update((e.step, e.value) for e in accumulator.Scalars("Rewards/rew_avg"))
    steps = np.array(sorted(points))
    return steps, np.array([points[s] for s in steps])


def mwm_returns(run: Path, every: int = 600) -> tuple[np.ndarray, np.ndarray]:
    """An MWM run's training-episode returns averaged over windows of ``every`` env steps,
    the windows of sheeprl's logging."""
    with open(run / "metrics.csv", newline="") as file:
        rows = [r for r in csv.DictReader(file) if r["kind"] == "episode"]
    if not rows:
        raise ValueError(f"{run / 'metrics.csv'} has no training episodes")
    step = np.array([float(r["step"]) for r in rows])
    value = np.array([float(r["return"]) for r in rows])
    window = np.ceil(step / every) * every
    ends = np.unique(window)
    return ends, np.array([value[window == end].mean() for end in ends])


def plot(curves: dict[str, tuple[np.ndarray, np.ndarray]], env_id: str, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for label, (steps, returns) in curves.items():
        ax.plot(steps, returns, marker="o", label=label)
    ax.set(xlabel="env steps", ylabel="training-episode return", title=env_id)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="LampReachTarget-v0")
    parser.add_argument("--steps", type=int, default=12_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--logdir", type=Path, default=Path("runs/sheeprl_dreamer_v3"))
    parser.add_argument("--compare", type=Path, help="an MWM run's logdir (its metrics.csv)")
    parser.add_argument("overrides", nargs="*", help="sheeprl overrides, after --")
    args = parser.parse_args()
    if args.compare is not None and not (args.compare / "metrics.csv").is_file():
        parser.error(f"--compare {args.compare} holds no metrics.csv of an MWM run")
    command = sheeprl_command(args.env, args.steps, args.logdir.resolve(), args.seed)
    subprocess.run(command + args.overrides, check=True)
    curves = {"sheeprl DreamerV3": sheeprl_returns(args.logdir)}
    if args.compare is not None:
        curves["lamp MWM"] = mwm_returns(args.compare)
    with open(args.logdir / "returns.csv", "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(["agent", "step", "return"])
        for label, (steps, returns) in curves.items():
            writer.writerows([label, int(s), float(r)] for s, r in zip(steps, returns, strict=True))
    plot(curves, args.env, args.logdir / "returns.png")
    print(f"wrote {args.logdir / 'returns.csv'} and {args.logdir / 'returns.png'}")


if __name__ == "__main__":
    main()
