"""What a greedy evaluation costs, one episode at a time against waves of envs side by side.

An experiment's evaluations (20 unseen layouts of 150 steps every few thousand env steps) are
more env steps than its training: in the ``quick`` preset 42,000 against 28,000. Running the
layouts as one batch of sub-envs leaves the simulation as it is but gives the frozen encoder
and the policy one batch per step instead of one frame. Same layouts, same untrained policy, one
torch thread; the ratio is against one env in the same run. feature-SAC's results are the
same at any width; MWM's differ a little, because its latent is sampled even when it acts
greedily (in another order in a batch).

    python benchmarks/evaluation_speed.py [--agent mwm] [--episodes 20] [--steps 150]
"""

from __future__ import annotations

import argparse
import resource
import time
from collections.abc import Callable

import torch

TASK = "LampReachTarget-v0"
Evaluation = Callable[[int], dict[str, float]]  # side-by-side envs -> scores


def feature_sac(episodes: int, steps: int) -> Evaluation:
    from lamp_agents.feature_sac.config import get_config
    from lamp_agents.feature_sac.train import Models, make_task_venv, new_agent
    from lamp_agents.sb3.evaluation import EVAL_SEED_BASE, evaluate

    config = get_config("default", max_episode_steps=steps)
    models = Models(config)
    agent = new_agent(config, make_task_venv(TASK, config, models, seed=0), seed=0)

    def run(n_envs: int) -> dict[str, float]:
        venv = make_task_venv(TASK, config, models, EVAL_SEED_BASE, n_envs=n_envs)
        try:
            return evaluate(agent, venv, episodes)
        finally:
            venv.close()

    return run


def mwm(episodes: int, steps: int) -> Evaluation:
    """The ``small`` preset (64 px, both views)."""
    import lamp_envs
    from lamp_agents.mwm.agent import MWMAgent
    from lamp_agents.mwm.config import get_config
    from lamp_agents.mwm.envs import make_eval_envs
    from lamp_agents.mwm.train import evaluate
    from lamp_rewards import load_reward_model

    model = load_reward_model()
    instruction = lamp_envs.instructions(TASK)[0]

    def run(n_envs: int) -> dict[str, float]:
        config = get_config("small", eval_episodes=episodes, eval_envs=n_envs,
                            max_episode_steps=steps)  # fmt: skip
        envs = make_eval_envs(TASK, model, config, instruction=instruction)
        torch.manual_seed(0)
        agent = MWMAgent(config, envs[0].observation_space, envs[0].action_space)
        try:
            return evaluate(agent, envs, episodes, seed=10**9, video=None)
        finally:
            for env in envs:
                env.close()

    return run


AGENTS = {"feature-sac": feature_sac, "mwm": mwm}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agent", choices=list(AGENTS), default="feature-sac")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--steps", type=int, default=150, help="steps per episode")
    parser.add_argument("--envs", type=int, nargs="+", default=[1, 5, 10, 20])
    args = parser.parse_args()
    torch.set_num_threads(1)
    run = AGENTS[args.agent](args.episodes, args.steps)
    print(f"greedy evaluation of {args.episodes} x {args.steps}-step episodes on {TASK}, "
          f"{args.agent}, 1 thread, CPU {torch.backends.cpu.get_cpu_capability()}")  # fmt: skip
    baseline = None
    for n_envs in args.envs:
        start = time.perf_counter()
        scores = run(n_envs)
        seconds = time.perf_counter() - start
        baseline = baseline or seconds
        steps_per_s = args.episodes * args.steps / seconds
        peak_gib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
        print(f"  {n_envs:3d} env(s) side by side: {seconds:6.1f} s  {steps_per_s:6.0f} steps/s  "
              f"{baseline / seconds:4.2f}x  return {scores['return']:8.2f}  "
              f"peak RSS so far {peak_gib:.2f} GiB")  # fmt: skip


if __name__ == "__main__":
    main()
