"""Masked World Models (Seo et al. 2022, multi-view MV-MWM) in PyTorch, as LAMP uses them.

    config.py        hyperparameters (paper defaults); presets paper, small, small-features, tiny
    vit.py, mae.py   the multi-view masked autoencoder that learns the visual representation
    world_model.py   the RSSM that reconstructs the frozen MAE's tokens (or the frame tower's
                     features), reward/discount heads
    actor_critic.py  behaviour learned in imagination (lambda-returns, slow critic)
    agent.py         the composition and one update; acting in an env
    checkpoint.py    named, shape-checked checkpoints
    replay.py        the episode replay (saved episodes, VLM relabelling, batches)
    envs.py, train.py  the envs, the training loop and its evaluation
    runs.py          training from scratch, pretraining, finetuning (``lamp ... --agent mwm``)
    diagnostics.py   the checks of a trained task run (``lamp diagnose``)
"""

from lamp_agents.mwm.agent import MWMAgent
from lamp_agents.mwm.config import PRESETS, MWMConfig, get_config

__all__ = ["PRESETS", "MWMAgent", "MWMConfig", "get_config"]
