"""lamp_agents: RL agents for LAMP pretraining and finetuning.

:mod:`lamp_agents.sb3` adapts the envs and language rewards to Stable-Baselines3: an RND bonus,
a shared-model language reward for VecEnvs, the pretraining reward mix, and finetuning.
"""
