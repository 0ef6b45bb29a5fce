"""What a greedy evaluation costs, one episode at a time against waves of envs side by side.

An experiment's evaluations (20 unseen layouts of 150 steps every few thousand env steps) are
more env steps than its training: in the ``quick`` preset 42,000 against 28,000. Running the
layouts as one batch of sub-envs leaves the simulation as it is but gives the frozen encoder
and the policy one batch per step instead of one frame. Same layouts, same policy (feature-SAC,
untrained), same results, one torch thread; the ratio is against one env in the same run.

    python benchmarks/evaluation_speed.py [--episodes 20] [--steps 150]
"""

from __future__ import annotations

import argparse
import resource
import time

import torch

from lamp_agents.feature_sac.config import get_config
from lamp_agents.feature_sac.train import Models, make_task_venv, new_agent
from lamp_agents.sb3.evaluation import EVAL_SEED_BASE, evaluate

TASK = "LampReachTarget-v0"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--steps", type=int, default=150, help="steps per episode")
    parser.add_argument("--envs", type=int, nargs="+", default=[1, 5, 10, 20])
    args = parser.parse_args()
    torch.set_num_threads(1)
    config = get_config("default", max_episode_steps=args.steps)
    models = Models(config)
    agent = new_agent(config, make_task_venv(TASK, config, models, seed=0), seed=0)
    print(f"greedy evaluation of {args.episodes} x {args.steps}-step episodes on {TASK}, "
          f"feature-SAC, 1 thread, CPU {torch.backends.cpu.get_cpu_capability()}")  # fmt: skip
    baseline = None
    for n_envs in args.envs:
        venv = make_task_venv(TASK, config, models, EVAL_SEED_BASE, n_envs=n_envs)
        start = time.perf_counter()
        scores = evaluate(agent, venv, args.episodes)
        seconds = time.perf_counter() - start
        venv.close()
        baseline = baseline or seconds
        steps_per_s = args.episodes * args.steps / seconds
        peak_gib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
        print(f"  {n_envs:3d} env(s) side by side: {seconds:6.1f} s  {steps_per_s:6.0f} steps/s  "
              f"{baseline / seconds:4.2f}x  return {scores['return']:8.2f}  "
              f"peak RSS so far {peak_gib:.2f} GiB")  # fmt: skip


if __name__ == "__main__":
    main()
