"""LAMP end to end, briefly: pretrain PPO on the reward mix, save it, finetune on a task.

    python examples/finetune_pretrained.py [--steps 1024] [--finetune-steps 1024]
        [--task LampReachTarget-v0] [--alpha 0.9] [--linear-probe-critic]

Pretraining runs on ``LampPretrain-v0`` with ``r = alpha * r_RND + (1 - alpha) * r_LAMP`` and a
language-conditioned policy (``lang_embedding`` of each episode's sampled instruction).
Finetuning conditions the policy on the task's own instruction and trains on its shaped reward.
The critic's features extractor is kept separate (``share_features_extractor=False``) so that
``--linear-probe-critic`` (``finetune_critic="probe"``) freezes the whole critic body under a
fresh value head, as the paper's critic linear probe does.
"""

import argparse
import tempfile
from pathlib import Path

from stable_baselines3 import PPO

import lamp_envs
from lamp_agents.sb3 import finetune, make_pretrain_venv
from lamp_rewards import load_reward_model

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--steps", type=int, default=1024, help="pretraining env steps")
parser.add_argument("--finetune-steps", type=int, default=1024)
parser.add_argument("--task", default="LampReachTarget-v0", choices=lamp_envs.ENV_IDS[1:])
parser.add_argument("--alpha", type=float, default=0.9, help="the RND share of the reward")
parser.add_argument("--n-envs", type=int, default=2)
parser.add_argument("--image-size", type=int, default=64)
parser.add_argument("--linear-probe-critic", action="store_true")
parser.add_argument("--out", default=None, help="where to save the pretrained model (.zip)")
parser.add_argument("--seed", type=int, default=0)
args = parser.parse_args()

model = load_reward_model()  # one frozen VLM for pretraining and for the task's instruction
venv = make_pretrain_venv(
    n_envs=args.n_envs, alpha=args.alpha, model=model, image_size=args.image_size, seed=args.seed
)
n_steps = max(16, min(512, args.steps // args.n_envs))
ppo_kwargs = {"n_steps": n_steps, "batch_size": min(64, n_steps)}
agent = PPO(
    "MultiInputPolicy",
    venv,
    policy_kwargs={"share_features_extractor": False},
    seed=args.seed,
    verbose=1,
    **ppo_kwargs,
)
agent.learn(total_timesteps=args.steps)
path = Path(args.out or Path(tempfile.mkdtemp()) / "lamp_pretrained.zip")
agent.save(path)
print(f"pretrained policy saved to {path}")

tuned = finetune(
    path,
    args.task,
    total_timesteps=args.finetune_steps,
    finetune_critic="probe" if args.linear_probe_critic else None,
    n_envs=args.n_envs,
    seed=args.seed,
    model=model,
    verbose=1,
)
print(f"finetuned on {args.task} for {tuned.num_timesteps} steps")
