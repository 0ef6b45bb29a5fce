"""lamp_agents: RL agents for LAMP pretraining and finetuning, and the paper's experiment.

- :mod:`lamp_agents.feature_sac`: the laptop agent, SAC on frozen visual features
  (``lamp train|pretrain|finetune``, the default agent).
- :mod:`lamp_agents.mwm`: the paper's agent, Masked World Models with Plan2Explore or RND
  (:mod:`lamp_agents.explore`) and its replay buffer (:mod:`lamp_agents.mwm.replay`)
  (``--agent mwm``).
- :mod:`lamp_agents.sb3`: the envs and language rewards in Stable-Baselines3: an RND bonus, a
  shared-model language reward for VecEnvs, the pretraining reward mix, finetuning, greedy
  evaluation, and PPO on pixels (``--agent ppo``).
- :mod:`lamp_agents.experiment`: the paper's comparison of pretraining arms on any of them,
  with rliable statistics (``lamp experiment``).
"""
