"""feature-SAC: SAC on frozen visual features, the laptop agent (``lamp train|pretrain|finetune``).

    config.py     every hyperparameter, in one dataclass, and the named presets
    features.py   the frozen encoder as a VecEnv wrapper (frames -> features, once)
    novelty.py    Plan2Explore-like novelty on the features
    policy.py     the actor's and critics' input layer and the SAC policy
    replay.py     the replay buffer (n-step returns, a share of successful episodes)
    update.py     SB3's SAC update with less work
    train.py      training from scratch, LAMP pretraining and finetuning
                  (``lamp train|pretrain|finetune --agent feature-sac``)
"""
