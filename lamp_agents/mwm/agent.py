"""The MWM agent: MAE + world model + actor-critic + exploration, and what each update does.

One training step (every ``train_every`` env steps), as the LAMP reference:

1. MAE: one masked-reconstruction step on ``mae_batch x mae_length`` replayed frames.
2. World model: the frozen MAE's tokens of ``batch x length`` sequences are filtered by the RSSM;
   the reward head learns the *training reward* of the batch (below).
3. Exploration: Plan2Explore's ensemble learns to predict the next posterior latent; RND's
   predictor learns the batch's images.
4. Actor-critic: imagination from every posterior state, with the imagined reward

       pretraining, P2E:  r = alpha * disagreement(feat, action) + (1 - alpha) * reward_head(feat)
       pretraining, RND:  r = reward_head(feat), the head having learned
                          alpha * RND bonus(o) + (1 - alpha) * r_LAMP(o)  on the replayed batch
       finetuning:        r = reward_head(feat), the head having learned the task reward

   then normalised by the running mean of |r| (StreamNorm, momentum 0.99).

The *training reward* of replayed data is the key ``reward_key`` of the replay: ``vlm_reward``
(the VLM relabelling, LAMP) at pretraining and ``reward`` (the env's task reward) at finetuning.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from contextlib import contextmanager

import numpy as np
import torch
from gymnasium import spaces
from torch import nn

from lamp_agents.common.devices import check_device
from lamp_agents.common.nets import Optimizer, StreamNorm, chunk_slices, chunked, frozen
from lamp_agents.explore import RND, Plan2Explore
from lamp_agents.mwm.actor_critic import ActorCritic
from lamp_agents.mwm.config import MWMConfig
from lamp_agents.mwm.mae import MaskedAutoencoder
from lamp_agents.mwm.world_model import RSSM, State, WorldModel
from lamp_rewards import RewardModel, bf16_pays, load_reward_model

PolicyState = tuple[State, torch.Tensor] | None  # (RSSM state, previous action) of one env


class MWMAgent(nn.Module):
    """Builds every part from the env's spaces and ``config``; see the module docs."""

    def __init__(
        self,
        config: MWMConfig,
        observation_space: spaces.Dict,
        action_space: spaces.Box,
        reward_key: str = "vlm_reward",
        device: str | torch.device = "cpu",
    ):
        super().__init__()
        self.config = config
        self.reward_key = reward_key
        self.device = torch.device(check_device(str(device)))
        self.proprio_dim, self.lang_dim = _check_spaces(config, observation_space, action_space)
        self.action_dim = action_space.shape[0]
        c = config
        self.mae: MaskedAutoencoder | None = None
        self.frame_encoder: RewardModel | None = None
        if c.encoder == "mae":
            self.mae = build_mae(c, state_dim=self.proprio_dim + self.lang_dim)
            num_tokens = len(c.camera_keys) * (c.image_size // c.mae_patch_size) ** 2 + 1
            token_dim = c.mae_embed_dim
        else:  # frozen, loaded, never trained nor checkpointed: one token per view
            self.frame_encoder = load_reward_model(c.encoder, c.encoder_checkpoint, device)
            probe = np.zeros((1, c.image_size, c.image_size, 3), np.uint8)
            num_tokens = len(c.camera_keys)
            token_dim = int(self.frame_encoder.encode_frames(probe).shape[-1])
        self.world_model = WorldModel(num_tokens, token_dim, self.action_dim, self.proprio_dim, c)
        self.actor_critic = ActorCritic(self.action_dim, c, self.lang_dim)
        self.explorer: Plan2Explore | RND | None = None
        if c.exploration == "p2e":
            self.explorer = Plan2Explore(
                c.feat_dim,
                c.stoch_dim,
                self.action_dim,
                members=c.p2e_members,
                layers=c.p2e_layers,
                optimizer=c.p2e_optimizer,
                vectorized=c.vectorized_ensemble,
            )
        elif c.exploration == "rnd":
            image_shape = observation_space[c.rnd_image_key].shape
            self.explorer = RND(
                image_shape, c.rnd_embedding_dim, c.rnd_hidden_dim, optimizer=c.rnd_optimizer
            )
        self.intrinsic_norm = StreamNorm(c.p2e_norm_momentum)
        self.to(self.device)
        if c.compile:
            self._compile()
        self.mae_opt = (
            None if self.mae is None else Optimizer(self.mae.parameters(), c.mae_optimizer, "mae")
        )
        self.model_opt = Optimizer(self.world_model.parameters(), c.model_optimizer, "model")
        self.train_steps = 0

    def _compile(self) -> None:
        """``torch.compile`` the networks the update spends its time in, in place (so
        checkpoint keys do not change). Worth it on a GPU; on a CPU the first update then
        takes minutes."""
        modules = [
            self.world_model.encoder,
            self.world_model.decoder,
            self.actor_critic.actor.net,
            self.actor_critic.critic,
        ]
        if self.mae is not None:
            modules.append(self.mae)
        if self.explorer is not None:
            modules.append(self.explorer)
        for module in modules:
            module.compile()

    # --- what checkpoints hold ---------------------------------------------------------------

    def parts(self) -> dict[str, nn.Module]:
        """The named parts a checkpoint stores (the MAE and the explorer where they exist)."""
        parts: dict[str, nn.Module] = {
            "world_model": self.world_model,
            "actor_critic": self.actor_critic,
        }
        if self.mae is not None:
            parts["mae"] = self.mae
        if self.explorer is not None:
            parts["explorer"] = self.explorer
        return parts

    def optimizers(self) -> dict[str, Optimizer]:
        """The optimizers a checkpoint stores (the explorer keeps its own in its state_dict)."""
        optimizers = {
            "model": self.model_opt,
            "actor": self.actor_critic.actor_opt,
            "critic": self.actor_critic.critic_opt,
        }
        if self.mae_opt is not None:
            optimizers["mae"] = self.mae_opt
        return optimizers

    def model_parts(self) -> list[str]:
        """The parts a finetuning or a diagnosis loads from a pretraining: all but exploration."""
        return [name for name in self.parts() if name != "explorer"]

    # --- finetuning ----------------------------------------------------------------------

    def start_task_training(self) -> None:
        """Training on a task from scratch: task reward only, no exploration, every part
        (the critic included) trained."""
        self.reward_key = "reward"
        self.explorer = None

    def start_finetuning(self) -> None:
        """The paper's finetuning: task reward only, no exploration, critic linear probe."""
        self.start_task_training()
        self.actor_critic.linear_probe_critic()

    # --- data ------------------------------------------------------------------------------

    @contextmanager
    def autocast(self) -> Iterator[None]:
        """bf16 autocast of the forward passes if configured (``None``: where the device has
        native bf16, :func:`lamp_rewards.bf16_pays`)."""
        enabled = bf16_pays(self.device) if self.config.bf16 is None else self.config.bf16
        with torch.autocast(self.device.type, torch.bfloat16, enabled=enabled):
            yield

    def to_torch(self, batch: Mapping[str, np.ndarray]) -> dict[str, torch.Tensor]:
        """Replay arrays [B, T, ...] -> tensors; the camera views stacked as [B, T, V, H, W, 3]."""
        c = self.config
        out = {
            key: torch.as_tensor(np.asarray(value), device=self.device)
            for key, value in batch.items()
            if key not in c.camera_keys and isinstance(value, np.ndarray) and value.dtype != object
        }
        out["images"] = torch.as_tensor(
            np.stack([batch[k] for k in c.camera_keys], axis=-4), device=self.device
        )
        out["proprio"] = out[c.state_key].float()
        out["mae_state"] = self._mae_state(out)
        return out

    def _mae_state(self, data: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """The MAE state token's input: proprio and the instruction embedding."""
        if not self.lang_dim:
            return data[self.config.state_key].float()
        return torch.cat([data[self.config.state_key], data[self.config.lang_key]], -1).float()

    def instruction_embedding(self, data: Mapping[str, torch.Tensor]) -> torch.Tensor | None:
        """The batch's instruction embeddings (what the actor and critic are conditioned on),
        ``None`` for an agent without language."""
        return data[self.config.lang_key].float() if self.lang_dim else None

    def training_reward(self, data: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """What the reward head learns: ``reward_key``, mixed with RND's bonus when exploring
        with RND (which also takes its predictor step on these images)."""
        reward = data[self.reward_key].float()
        if isinstance(self.explorer, RND):
            view = self.config.camera_keys.index(self.config.rnd_image_key)
            images = data["images"][:, :, view]
            bonus = self.explorer.normalized_bonus(images.flatten(0, 1)).view(reward.shape)
            self.explorer.update(images.flatten(0, 1))
            reward = self.config.alpha * bonus + (1 - self.config.alpha) * reward
        return reward

    def tokens(self, images: torch.Tensor, mae_state: torch.Tensor) -> torch.Tensor:
        """The world model's input and target for ``[..., V, H, W, 3]`` frames: the frozen MAE's
        tokens, or the frozen frame tower's features of each view (``[..., V, F]``)."""
        lead = images.shape[:-4]
        if self.frame_encoder is not None:
            frames = images.flatten(0, -4).cpu().numpy()
            features = self.frame_encoder.encode_frames(frames).to(self.device)
            return features.unflatten(0, images.shape[:-3])
        frames, state = images.flatten(0, len(lead) - 1), mae_state.flatten(0, -2)
        with torch.no_grad(), self.autocast():
            tokens = chunked(self.mae.features, frames, state, chunk=self.config.frame_chunk)
        return tokens.float().unflatten(0, lead)

    # --- updates ---------------------------------------------------------------------------

    def train_mae(self, batch: Mapping[str, np.ndarray]) -> dict[str, float]:
        """One MAE step on a ``[B, T]`` batch (frames flattened), its gradient accumulated over
        micro-batches of ``frame_chunk`` frames (the same gradient: the loss is a mean over
        frames that each count alike)."""
        if self.mae is None or self.mae_opt is None:
            raise RuntimeError(f"encoder={self.config.encoder!r}: this agent has no MAE to train")
        data = self.to_torch(batch)
        images, state = data["images"].flatten(0, 1), data["mae_state"].flatten(0, 1)
        reward = data[self.reward_key].float().flatten()
        metrics: dict[str, float] = {}
        for part in chunk_slices(images, self.config.frame_chunk):
            weight = (part.stop - part.start) / len(images)
            with self.autocast():
                loss, parts = self.mae.loss(images[part], state[part], reward[part])
            self.mae_opt.backward(weight * loss)
            parts["mae_loss"] = loss.item()
            for key, value in parts.items():
                metrics[key] = metrics.get(key, 0.0) + weight * value
        return metrics | self.mae_opt.apply()

    def train_step(self, batch: Mapping[str, np.ndarray]) -> dict[str, float]:
        """World model, exploration and actor-critic on a ``[B, T]`` batch of sequences."""
        data = self.to_torch(batch)
        reward = self.training_reward(data)
        tokens = self.tokens(data["images"], data["mae_state"])
        with self.autocast():
            loss, post, metrics = self.world_model.loss(
                tokens,
                data["action"].float(),
                reward,
                data["is_first"].bool(),
                data["is_terminal"].bool(),
                data["proprio"],
            )
        metrics |= self.model_opt.step(loss)
        post = {k: v.detach() for k, v in post.items()}
        if isinstance(self.explorer, Plan2Explore):
            with self.autocast():
                metrics |= self.explorer.update_from_sequence(
                    RSSM.feat(post), post["stoch"], data["action"].float()
                )
        start = {k: v.flatten(0, 1) for k, v in post.items()}
        lang = self.instruction_embedding(data)
        lang = None if lang is None else lang.flatten(0, 1)
        with self.autocast(), frozen(self.explorer):
            metrics |= self.actor_critic.update(
                self.world_model,
                start,
                data["is_terminal"].flatten(0, 1),
                self.imagined_reward,
                lang,
            )
        self.train_steps += 1
        return metrics

    def imagined_reward(self, feat: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Reward of imagined states 1..H (see the module docs)."""
        extrinsic = self.world_model.reward(feat[1:])
        if not isinstance(self.explorer, Plan2Explore):
            return extrinsic
        intrinsic = self.intrinsic_norm(self.explorer.intrinsic_reward(feat[:-1], action[1:]))
        return self.config.alpha * intrinsic.float() + (1 - self.config.alpha) * extrinsic

    # --- acting ----------------------------------------------------------------------------

    def act(
        self, obs: Mapping[str, np.ndarray], state: PolicyState, explore: bool = True
    ) -> tuple[np.ndarray, PolicyState]:
        """One env step of the policy: filter the new observation, then sample (or take the
        mode of) the actor. ``state`` is None at an episode's first step."""
        batch = {k: np.asarray(v)[None] for k, v in obs.items() if k != "instruction"}
        actions, state = self.act_batch(batch, state, np.array([state is None]), explore)
        return actions[0], state

    @torch.no_grad()
    def act_batch(
        self,
        obs: Mapping[str, np.ndarray],
        state: PolicyState,
        is_first: np.ndarray,
        explore: bool = True,
    ) -> tuple[np.ndarray, PolicyState]:
        """:meth:`act` for ``N`` envs at once: ``obs`` arrays [N, ...], ``is_first`` [N] marks
        the envs whose episode starts here (their state restarts); ``state`` None at the first
        step of all. Returns the actions [N, A] and the new state."""
        data = self.to_torch({k: v[:, None] for k, v in obs.items()})
        count = len(is_first)
        if state is None:
            rssm_state = self.world_model.rssm.initial(count, self.device)
            prev_action = torch.zeros(count, self.action_dim, device=self.device)
        else:
            rssm_state, prev_action = state
        tokens = self.tokens(data["images"], data["mae_state"])[:, 0]
        with self.autocast():
            embed = self.world_model.encoder(tokens)
            first = torch.as_tensor(is_first, device=self.device)
            post, _ = self.world_model.rssm.obs_step(rssm_state, prev_action, embed, first)
            lang = self.instruction_embedding(data)
            inputs = self.actor_critic.inputs(RSSM.feat(post), None if lang is None else lang[:, 0])
            policy = self.actor_critic.actor(inputs)
        action = (policy.rsample() if explore else policy.mode()).float()
        post = {k: v.float() for k, v in post.items()}
        return action.cpu().numpy(), (post, action)


def build_mae(config: MWMConfig, state_dim: int, masked_loss: bool = True) -> MaskedAutoencoder:
    """The MAE of ``config``, its state token ``state_dim`` wide (proprio + instruction);
    ``masked_loss=False``: the pixel loss on all patches (see :class:`MaskedAutoencoder`)."""
    c = config
    return MaskedAutoencoder(
        image_size=c.image_size,
        patch_size=c.mae_patch_size,
        cameras=len(c.camera_keys),
        embed_dim=c.mae_embed_dim,
        depth=c.mae_depth,
        heads=c.mae_heads,
        decoder_embed_dim=c.mae_decoder_embed_dim,
        decoder_depth=c.mae_decoder_depth,
        decoder_heads=c.mae_decoder_heads,
        mask_ratio=c.mask_ratio,
        early_conv=c.mae_early_conv,
        state_dim=state_dim,
        reward_prediction=c.mae_reward_prediction,
        state_prediction=c.mae_state_prediction,
        masked_loss=masked_loss,
        reward_scale=c.mae_reward_scale,
    )


def _check_spaces(
    config: MWMConfig, observation_space: spaces.Space, action_space: spaces.Space
) -> tuple[int, int]:
    """(proprio dim, instruction-embedding dim) after checking the env fits ``config``."""
    if not isinstance(observation_space, spaces.Dict):
        raise ValueError(f"MWM needs a Dict observation space, got {observation_space}")
    if not isinstance(action_space, spaces.Box) or len(action_space.shape) != 1:
        raise ValueError(f"MWM needs a 1-D Box action space, got {action_space}")
    want = (config.image_size, config.image_size, 3)
    for key in (*config.camera_keys, config.state_key):
        if key not in observation_space.spaces:
            raise ValueError(
                f"observation key {key!r} missing; the env has {sorted(observation_space.spaces)}"
            )
    for key in config.camera_keys:
        if observation_space[key].shape != want:
            raise ValueError(
                f"{key!r} is {observation_space[key].shape}, the {config.name!r} config expects "
                f"{want}: make the env with image_size={config.image_size}"
            )
    lang = observation_space.spaces.get(config.lang_key)
    return observation_space[config.state_key].shape[0], 0 if lang is None else lang.shape[0]


__all__ = ["MWMAgent", "PolicyState", "build_mae"]
