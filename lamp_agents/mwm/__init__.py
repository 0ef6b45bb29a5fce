"""Masked World Models (Seo et al. 2022, multi-view MV-MWM) in PyTorch, as LAMP uses them.

    config.py        every hyperparameter (paper defaults) and the paper / small / tiny presets
    vit.py, mae.py   the multi-view masked autoencoder that learns the visual representation
    world_model.py   the RSSM that reconstructs the frozen MAE's tokens, reward/discount heads
    actor_critic.py  behaviour learned in imagination (lambda-returns, slow critic)
    agent.py         the composition and one update; acting in an env
    checkpoint.py    named, shape-checked checkpoints
    replay.py        the episode replay (saved episodes, VLM relabelling, batches)
    envs.py, train.py  the envs, the training loop and its evaluation
    runs.py          training from scratch, pretraining, finetuning (``lamp ... --agent mwm``)
"""

from lamp_agents.mwm.agent import MWMAgent
from lamp_agents.mwm.config import PRESETS, MWMConfig, get_config

__all__ = ["PRESETS", "MWMAgent", "MWMConfig", "get_config"]
