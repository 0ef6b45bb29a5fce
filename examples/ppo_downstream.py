"""Train SB3 PPO on a downstream lamp task with its shaped reward (no language, no pretraining).

    python examples/ppo_downstream.py [--env LampReachTarget-v0] [--steps 2048] [--n-envs 2]

The baseline that LAMP pretraining is compared against: the same policy from scratch.
"""

import argparse

from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

import lamp_envs

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--env", default="LampReachTarget-v0", choices=lamp_envs.ENV_IDS)
parser.add_argument("--steps", type=int, default=2048, help="total env steps")
parser.add_argument("--n-envs", type=int, default=2)
parser.add_argument("--image-size", type=int, default=64)
parser.add_argument("--seed", type=int, default=0)
parser.add_argument("--out", default=None, help="where to save the trained model (.zip)")
args = parser.parse_args()

venv = make_vec_env(
    args.env,
    n_envs=args.n_envs,
    seed=args.seed,
    env_kwargs={"image_size": args.image_size, "reward_type": "shaped"},
)
n_steps = max(16, min(512, args.steps // args.n_envs))
agent = PPO("MultiInputPolicy", venv, n_steps=n_steps, batch_size=min(64, n_steps), verbose=1)
agent.learn(total_timesteps=args.steps)
if args.out:
    agent.save(args.out)
    print(f"saved {args.out}")
