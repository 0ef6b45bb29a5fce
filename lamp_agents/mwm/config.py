"""Every hyperparameter of the MWM agent in one dataclass whose defaults are the paper's tables.

``PRESETS["paper"]`` is :class:`MWMConfig` as is (appendix tables: MAE, world model, actor
critic, Plan2Explore, RND); ``small`` trains on a 2-core CPU (64 px, narrow networks, an update
every 10 env steps) and ``tiny`` exists for the tests (seconds per run). Where the paper is
silent (the schedule, the evaluation) the values are those of the LAMP reference code.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from lamp_agents.common.nets import OptimizerConfig
from lamp_agents.common.settings import (
    SideBySideEvaluation,
    check_count,
    check_finite,
    preset_config,
)
from lamp_envs.checks import check_choice

EXPLORATIONS = ("p2e", "rnd", "none")


# int fields where 0 means "none" (no prefill, no chunking); every other int must be positive
ZERO_ALLOWED = frozenset({"prefill", "frame_chunk", "imag_chunk"})
# (field, lowest, highest) of the rates and fractions
UNIT_INTERVAL = (
    ("kl_balance", 0.0, 1.0), ("discount", 0.0, 1.0), ("discount_lambda", 0.0, 1.0),
    ("actor_grad_mix", 0.0, 1.0), ("slow_target_fraction", 0.0, 1.0),
    ("reward_norm_momentum", 0.0, 1.0), ("p2e_norm_momentum", 0.0, 1.0),
)  # fmt: skip


@dataclass(frozen=True)
class MWMConfig(SideBySideEvaluation):
    name: str = "paper"
    # --- env -------------------------------------------------------------------------------
    image_size: int = 128  # MAE image size; the env renders at this size
    camera_keys: tuple[str, ...] = ("image_front", "image_wrist")
    state_key: str = "state"
    max_episode_steps: int = 150  # the envs' own episode length
    lang_key: str = "lang_embedding"
    # --- representation: "mae" (the paper's, trained on the replay) or a lamp_rewards model
    # name (e.g. "builtin") whose frozen frame tower gives one token per view; then no MAE exists
    encoder: str = "mae"
    encoder_checkpoint: str | None = None
    # --- MAE (Table "MAE Hyperparameters") --------------------------------------------------
    mae_patch_size: int = 16
    mae_embed_dim: int = 256
    mae_depth: int = 8
    mae_heads: int = 4
    mae_decoder_embed_dim: int = 256
    mae_decoder_depth: int = 6
    mae_decoder_heads: int = 4
    mask_ratio: float = 0.95
    mae_early_conv: bool = True
    mae_reward_prediction: bool = True
    mae_state_prediction: bool = True
    mae_optimizer: OptimizerConfig = OptimizerConfig(lr=3e-4, warmup=2500)
    # --- world model (Table "World Model Hyperparameters"; "WM Flat VIT") ------------------
    wm_vit_embed_dim: int = 128
    wm_vit_depth: int = 2
    wm_vit_heads: int = 4
    wm_vit_decoder_depth: int = 2
    wm_token_readout: int = 8  # each encoder token is projected to this many dims, flattened
    rssm_hidden: int = 1024
    rssm_deter: int = 1024
    rssm_stoch: int = 32
    rssm_discrete: int = 32
    head_layers: tuple[int, ...] = (512, 512, 512, 512)  # reward, discount, proprio heads
    kl_balance: float = 0.8
    kl_free: float = 0.1  # "KL Minloss"
    kl_scale: float = 1.0
    feature_scale: float = 1.0
    reward_scale: float = 1.0
    discount_scale: float = 1.0
    proprio_scale: float = 1.0
    mae_reward_scale: float = 1.0  # "MAE Reward" (the MAE's reward-prediction loss)
    model_optimizer: OptimizerConfig = OptimizerConfig(lr=3e-4)
    # --- actor critic (Table "Actor Critic Hyperparameters") ------------------------------
    actor_layers: tuple[int, ...] = (512, 512, 512, 512)
    critic_layers: tuple[int, ...] = (512, 512, 512, 512)
    actor_min_std: float = 0.1
    actor_optimizer: OptimizerConfig = OptimizerConfig(lr=1e-4)
    critic_optimizer: OptimizerConfig = OptimizerConfig(lr=1e-4)
    discount: float = 0.99
    discount_lambda: float = 0.95
    imag_horizon: int = 15
    actor_grad: str = "dynamics"  # "dynamics" | "reinforce" | "both"
    actor_grad_mix: float = 0.1  # weight of the dynamics gradient when actor_grad == "both"
    actor_entropy: float = 1e-4
    slow_target_update: int = 100
    slow_target_fraction: float = 1.0
    reward_norm_momentum: float = 0.99
    lang_to_actor_critic: bool = False  # also feed the instruction embedding to actor/critic
    # --- exploration (Tables "Plan2Explore" and "Random Network Distillation") -----------
    exploration: str = "p2e"
    alpha: float = 0.9  # r = alpha * r_explore + (1 - alpha) * r_LAMP
    p2e_members: int = 10
    p2e_layers: tuple[int, ...] = (512, 512, 512, 512)
    p2e_optimizer: OptimizerConfig = OptimizerConfig(lr=3e-4)
    p2e_norm_momentum: float = 1.0
    rnd_embedding_dim: int = 512
    rnd_hidden_dim: int = 256
    rnd_image_key: str = "image_front"
    rnd_optimizer: OptimizerConfig = OptimizerConfig(lr=3e-4, warmup=2500)
    # --- schedule (LAMP reference) ---------------------------------------------------------
    prefill: int = 200  # random-action env steps before the first update
    train_every: int = 2  # env steps per update (one MAE + one WM/AC update)
    mae_batch: int = 32
    mae_length: int = 32
    batch: int = 50
    length: int = 50
    replay_capacity: int = 2_000_000
    # --- bookkeeping -----------------------------------------------------------------------
    checkpoint_every: int = 10_000  # env steps; checkpoints land at the next episode end
    eval_episodes: int = 5
    eval_envs: int = 20  # of those, how many run side by side (one batched policy step)
    log_every: int = 1_000
    # bf16 autocast of the forward passes; None: where the device has native bf16 (a GPU, an
    # AVX512-BF16 / AMX CPU; other CPUs emulate it, slower than fp32: lamp_rewards.bf16_pays)
    bf16: bool | None = None
    vectorized_ensemble: bool = True
    # Big batches in chunks on a CPU (``lamp_agents.common.nets.chunked``; 0 = all at once): frames
    # for the ViTs (MAE steps as accumulated micro-batches), start states for the imagined
    # rollouts' heads and Plan2Explore ensemble. The same update, cut up, so that no GB-sized
    # temporary is allocated fresh (page faults) on a CPU; benchmarks/agent_speed.py times it.
    frame_chunk: int = 64
    imag_chunk: int = 128
    compile: bool = False  # torch.compile the big networks (for a GPU)

    def __post_init__(self) -> None:
        """Refuse values that would fail much later, inside a network or a loop (a ``--set``
        typo should not cost a prefill)."""
        check_finite(self)
        for f in fields(self):
            value = getattr(self, f.name)
            if f.type == "int":
                check_count(f.name, value, least=0 if f.name in ZERO_ALLOWED else 1)
            if f.name.endswith("_layers") and (not value or min(value) <= 0):
                raise ValueError(f"{f.name} must be positive layer widths, got {value}")
            if f.name.endswith("_scale") and value < 0:  # the loss scales
                raise ValueError(f"{f.name} must be >= 0, got {value}")
        for name, low, high in UNIT_INTERVAL:
            if not low <= getattr(self, name) <= high:
                raise ValueError(f"{name} must be in [{low}, {high}], got {getattr(self, name)}")
        if not 0.0 < self.mask_ratio < 1.0:
            raise ValueError(f"mask_ratio must be in (0, 1), got {self.mask_ratio}")
        for dim, heads in (("mae_embed_dim", "mae_heads"), ("mae_decoder_embed_dim",
                           "mae_decoder_heads"), ("wm_vit_embed_dim", "wm_vit_heads")):  # fmt: skip
            if getattr(self, dim) % getattr(self, heads):
                raise ValueError(f"{dim} {getattr(self, dim)} is not a multiple of {heads} "
                                 f"{getattr(self, heads)}")  # fmt: skip
        check_choice("exploration", self.exploration, EXPLORATIONS)
        if not 0.0 <= self.alpha <= 1.0:
            raise ValueError(f"alpha must be in [0, 1], got {self.alpha}")
        check_choice("actor_grad", self.actor_grad, ("dynamics", "reinforce", "both"))
        if self.imag_chunk and self.p2e_norm_momentum != 1.0:
            raise ValueError(
                "p2e_norm_momentum must be the paper's 1.0 (a fixed scale) when imag_chunk is set:"
                " a running normaliser would update once per chunk; set imag_chunk=0"
            )
        from lamp_rewards import MODEL_LOADERS

        check_choice("encoder", self.encoder, ["mae", *sorted(MODEL_LOADERS)])
        if self.rnd_image_key not in self.camera_keys:
            raise ValueError(f"rnd_image_key {self.rnd_image_key!r} is not in {self.camera_keys}")
        if self.image_size % self.mae_patch_size:
            raise ValueError(
                f"image_size {self.image_size} is not a multiple of the MAE patch size "
                f"{self.mae_patch_size}"
            )

    @property
    def stoch_dim(self) -> int:
        return self.rssm_stoch * self.rssm_discrete

    @property
    def feat_dim(self) -> int:
        return self.rssm_deter + self.stoch_dim


# The fields that shape the pretrained networks (or what their inputs mean): a finetuning loads
# those networks (all but exploration's), so it keeps them as the pretraining set them.
NETWORK_FIELDS = ("image_size", "camera_keys", "state_key", "lang_key", "encoder",
                  "encoder_checkpoint", "mae_patch_size", "mae_embed_dim", "mae_depth",
                  "mae_heads", "mae_decoder_embed_dim", "mae_decoder_depth", "mae_decoder_heads",
                  "mae_early_conv", "mae_reward_prediction", "mae_state_prediction",
                  "wm_vit_embed_dim", "wm_vit_depth", "wm_vit_heads", "wm_vit_decoder_depth",
                  "wm_token_readout", "rssm_hidden", "rssm_deter", "rssm_stoch", "rssm_discrete",
                  "head_layers", "actor_layers", "critic_layers",
                  "lang_to_actor_critic")  # fmt: skip


_SMALL_OPT = OptimizerConfig(lr=3e-4, warmup=200)

PRESETS: dict[str, MWMConfig] = {
    "paper": MWMConfig(),
    # For a CPU: 64 px in 16 px patches (4x4 tokens per view, so few tokens of every replayed
    # frame for the frozen MAE to encode), narrow networks, one update every 10 env steps on
    # 16 x 16 sequences (its speed: docs/results/performance.md).
    "small": MWMConfig(
        name="small",
        image_size=64,
        mae_patch_size=16,
        mae_embed_dim=64,
        mae_depth=2,
        mae_decoder_embed_dim=64,
        mae_decoder_depth=1,
        mae_optimizer=_SMALL_OPT,
        wm_vit_embed_dim=64,
        wm_vit_depth=1,
        wm_vit_decoder_depth=1,
        wm_token_readout=4,
        rssm_hidden=256,
        rssm_deter=256,
        rssm_stoch=16,
        rssm_discrete=16,
        head_layers=(256, 256),
        actor_layers=(256, 256),
        critic_layers=(256, 256),
        p2e_members=10,
        p2e_layers=(256, 256),
        rnd_embedding_dim=128,
        rnd_hidden_dim=128,
        rnd_optimizer=_SMALL_OPT,
        prefill=600,
        train_every=10,
        mae_batch=16,
        mae_length=8,
        batch=16,
        length=16,
        frame_chunk=0,  # its batches are small: chunks would only add overhead
        imag_chunk=0,
        checkpoint_every=2_000,
        eval_episodes=2,
        log_every=500,
    ),
    # For tests: 32 px, 4x4 tokens, widths of 16-32.
    "tiny": MWMConfig(
        name="tiny",
        image_size=32,
        mae_patch_size=8,
        mae_embed_dim=16,
        mae_depth=1,
        mae_heads=2,
        mae_decoder_embed_dim=16,
        mae_decoder_depth=1,
        mae_decoder_heads=2,
        mae_optimizer=OptimizerConfig(lr=1e-3),
        wm_vit_embed_dim=16,
        wm_vit_depth=1,
        wm_vit_heads=2,
        wm_vit_decoder_depth=1,
        wm_token_readout=2,
        rssm_hidden=32,
        rssm_deter=32,
        rssm_stoch=4,
        rssm_discrete=4,
        head_layers=(32,),
        actor_layers=(32,),
        critic_layers=(32,),
        model_optimizer=OptimizerConfig(lr=1e-3),
        p2e_members=3,
        p2e_layers=(32,),
        rnd_embedding_dim=16,
        rnd_hidden_dim=16,
        rnd_optimizer=OptimizerConfig(lr=1e-3),
        imag_horizon=4,
        slow_target_update=10,
        prefill=20,
        train_every=5,
        mae_batch=4,
        mae_length=4,
        batch=4,
        length=8,
        checkpoint_every=40,
        eval_episodes=1,
        log_every=20,
        bf16=False,
        frame_chunk=0,
        imag_chunk=0,
    ),
}


DEFAULT_PRESET = "small"  # what get_config(), lamp and the experiment's "default" give

# "small" on the frozen built-in frame tower instead of the MAE (one 128-d token per view, read
# out to 32 dims): no MAE step, and an update every 5 env steps instead of 10.
PRESETS["small-features"] = replace(
    PRESETS["small"], name="small-features", encoder="builtin", wm_token_readout=32,
    train_every=5,
)  # fmt: skip


def get_config(preset: str = DEFAULT_PRESET, **overrides: Any) -> MWMConfig:
    """A preset with fields replaced; unknown preset or field names raise a ``ValueError``."""
    return preset_config("MWM", PRESETS, preset, **overrides)


def config_to_dict(config: MWMConfig) -> dict[str, Any]:
    """A plain, checkpointable dict (optimizer configs as dicts, tuples kept)."""
    return asdict(config)


def config_from_dict(values: dict[str, Any]) -> MWMConfig:
    kwargs = {}
    for f in fields(MWMConfig):
        if f.name in values:
            value = values[f.name]
            kwargs[f.name] = OptimizerConfig(**value) if isinstance(value, dict) else value
    return MWMConfig(**kwargs)


__all__ = [
    "DEFAULT_PRESET",
    "EXPLORATIONS",
    "PRESETS",
    "MWMConfig",
    "config_from_dict",
    "config_to_dict",
    "get_config",
]
