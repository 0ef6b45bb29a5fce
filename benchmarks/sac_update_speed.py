"""Milliseconds per feature-SAC update: SB3's ``SAC.train`` against the package's
``FeatureSAC.train`` (the same math, see ``lamp_agents/feature_sac/update.py``), and the floor
the machine's matmul rate sets; optionally env steps per second of a short training run.

    python benchmarks/sac_update_speed.py                      # updates only, 1 thread
    python benchmarks/sac_update_speed.py --run-steps 3000 --set n_steps=3 action_repeat=2

Both paths run on the same networks (the ``default`` preset: two 256 x 256 critics, a 256 x 256
actor, batch 256), the same replay buffer and the same observations as a task run (two 128-d
views, 10-D proprio, a 384-d instruction embedding), alternating in rounds so drift in the
machine's load hits both. The floor is each update's floating-point operations
(``torch.utils.flop_counter``) at the rate of a ``batch x inputs x width`` matmul (the update's
largest) timed in the same run: no path that does the same arithmetic can be faster.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import gymnasium as gym
import numpy as np
import torch
from agent_speed import describe_cpu  # a sibling script: benchmarks/ is on sys.path
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.vec_env import DummyVecEnv
from torch.utils.flop_counter import FlopCounterMode

from lamp_agents.common.settings import parse_assignments
from lamp_agents.feature_sac.config import get_config
from lamp_agents.feature_sac.update import FeatureSAC
from lamp_rewards import describe_bf16

SPACE = spaces.Dict(
    {
        "features": spaces.Box(-3, 3, (256,), np.float32),
        "state": spaces.Box(-1, 1, (10,), np.float32),
        "lang_embedding": spaces.Box(-1, 1, (384,), np.float32),
    }
)


class RandomFeatures(gym.Env):
    observation_space = SPACE
    action_space = spaces.Box(-1, 1, (4,), np.float32)

    def reset(self, *, seed=None, options=None):
        return SPACE.sample(), {}

    def step(self, action):
        return SPACE.sample(), float(np.random.rand()), False, False, {}  # noqa: NPY002


def agents(overrides: dict) -> tuple[SAC, FeatureSAC]:
    """SB3's SAC and the package's on one buffer, with equal weights."""
    config = get_config("default", learning_starts=0, buffer_size=10_000, **overrides)
    venv = DummyVecEnv([RandomFeatures])
    kwargs = {"policy_kwargs": config.policy_kwargs(), **config.sac_kwargs(), "seed": 0}
    from lamp_agents.feature_sac.policy import FeatureSACPolicy

    ours = FeatureSAC(FeatureSACPolicy, venv, **kwargs)
    ours.learn(2_000)
    theirs = SAC(FeatureSACPolicy, venv, **kwargs)
    theirs.set_parameters(ours.get_parameters())
    theirs.replay_buffer = ours.replay_buffer
    theirs.set_logger(ours.logger)
    return theirs, ours


def ms_per_update(agent: SAC, batch: int, updates: int) -> float:
    start = time.perf_counter()
    agent.train(gradient_steps=updates, batch_size=batch)
    return (time.perf_counter() - start) / updates * 1e3


def update_gflop(agent: SAC, batch: int) -> float:
    with FlopCounterMode(display=False) as counter:
        agent.train(gradient_steps=1, batch_size=batch)
    return counter.get_total_flops() / 1e9


def matmul_gflops(batch: int, inputs: int, width: int, repeats: int = 200) -> float:
    a, b = torch.randn(batch, inputs), torch.randn(inputs, width)
    for _ in range(20):
        a @ b
    start = time.perf_counter()
    for _ in range(repeats):
        a @ b
    return 2 * batch * inputs * width * repeats / (time.perf_counter() - start) / 1e9


def run_speed(steps: int, overrides: dict) -> float:
    """Env steps per second of ``train_from_scratch`` on a grasp task, evaluation excluded."""
    from lamp_agents.feature_sac.train import train_from_scratch

    config = get_config("default", **overrides)
    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        train_from_scratch(  # one evaluation, at the end
            "LampPickUpCup-v0", f"{folder}/run", steps, config, eval_every=steps, progress=False
        )
        return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--updates", type=int, default=40, help="updates per timed round")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--run-steps", type=int, default=0, help="also time a training run")
    parser.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    from lamp_agents.feature_sac.config import FeatureSACConfig

    overrides = parse_assignments(FeatureSACConfig, args.set)
    print(f"{describe_cpu()}; {describe_bf16('cpu')}")
    print(f"torch {torch.__version__}, {args.threads} thread(s), batch {args.batch}, {overrides}")
    sb3, ours = agents(overrides)
    times: dict[str, list[float]] = {"sb3": [], "package": []}
    for _ in range(args.rounds):
        times["sb3"].append(ms_per_update(sb3, args.batch, args.updates))
        times["package"].append(ms_per_update(ours, args.batch, args.updates))
    inputs = ours.critic.q_networks[0][0].in_features
    rate = matmul_gflops(args.batch, inputs, ours.critic.q_networks[0][0].out_features)
    print(f"matmul {args.batch} x {inputs} x {ours.critic.q_networks[0][0].out_features}: "
          f"{rate:.1f} GFLOP/s")  # fmt: skip
    for name, agent in (("sb3", sb3), ("package", ours)):
        gflop = update_gflop(agent, args.batch)
        ms = float(np.median(times[name]))
        floor = gflop / rate * 1e3
        print(f"{name:>8}: {ms:6.1f} ms/update (median of {args.rounds} rounds), "
              f"{gflop:.3f} GFLOP, floor {floor:5.1f} ms, {ms / floor:.2f}x the floor")  # fmt: skip
    sb3_floor = update_gflop(sb3, args.batch) / rate * 1e3
    package_ms = float(np.median(times["package"]))
    print(f"package vs sb3: {np.median(times['sb3']) / package_ms:.2f}x faster; "
          f"package / floor of SB3's arithmetic: {package_ms / sb3_floor:.2f}x")  # fmt: skip
    if args.run_steps:
        speed = run_speed(args.run_steps, overrides)
        print(f"training run, LampPickUpCup-v0, {args.run_steps} env steps: {speed:.1f} steps/s")


if __name__ == "__main__":
    main()
