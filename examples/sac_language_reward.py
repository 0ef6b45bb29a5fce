"""SAC on an env that is not ours, rewarded by the language model: Gymnasium's Pendulum-v1.

    python examples/sac_language_reward.py [--steps 500] [--prompt "swing the pendulum up"]

Pendulum-v1's observations have no pixels, so :class:`lamp_rewards.LanguageRewardWrapper` scores
its ``render()`` frames (``render_mode="rgb_array"``) and the observation becomes
``{"observation": <the 3-D state>, "lang_embedding": ...}``, which SB3's ``MultiInputPolicy``
takes. The built-in reward model was trained on lamp scenes, so its score of a pendulum is only
a demonstration of the plumbing; pass ``--model`` and ``--checkpoint`` for a general VLM.

Rendering Pendulum needs pygame: ``pip install "gymnasium[classic-control]"`` (not a dependency
of this project, so this example is not run in CI).
"""

import argparse

import gymnasium as gym
from stable_baselines3 import SAC

from lamp_rewards import LanguageRewardWrapper, load_reward_model

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--steps", type=int, default=500, help="total env steps")
parser.add_argument("--prompt", default="swing the pendulum up")
parser.add_argument("--model", default="builtin", help="a lamp_rewards model name")
parser.add_argument("--checkpoint", default=None, help="the model's local checkpoint")
parser.add_argument("--seed", type=int, default=0)
args = parser.parse_args()

try:
    import pygame  # noqa: F401
except ImportError as error:
    hint = 'rendering Pendulum-v1 needs pygame: pip install "gymnasium[classic-control]"'
    raise SystemExit(hint) from error

model = load_reward_model(args.model, checkpoint=args.checkpoint)
env = gym.make("Pendulum-v1", render_mode="rgb_array")
env = LanguageRewardWrapper(env, model=model, prompts=[args.prompt], seed=args.seed)
agent = SAC(
    "MultiInputPolicy",
    env,
    buffer_size=min(100_000, args.steps),
    learning_starts=min(100, args.steps // 2),
    seed=args.seed,
    verbose=1,
)
agent.learn(total_timesteps=args.steps)
