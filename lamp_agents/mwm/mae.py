"""The multi-view masked autoencoder of MWM / MV-MWM, with LAMP's state token.

MWM learns its visual representation apart from the world model: this MAE reconstructs pixels
from a few visible patches of all camera views, and the world model then reconstructs the frozen
encoder's unmasked output (:meth:`MaskedAutoencoder.features`) instead of pixels.

Defaults are the paper's "MAE Hyperparameters" table. Details taken from the LAMP reference:

- images are standardised with the ImageNet mean and std, for the encoder input and also as
  the pixel target (so the target is not per-patch normalised);
- the early-convolution stem is ``log2(patch_size)`` 4x4 stride-2 convolutions (width
  ``embed_dim / 2^(n - i)``, ReLU) then a 1x1 convolution, one token per ``patch_size`` pixels;
- view masking hides one randomly chosen camera entirely, then the visible tokens are drawn
  from the other views' patches (MV-MWM), so the encoder learns to infer one view from another;
- the reward is regressed in symlog space from a learned reward query token of the decoder, its
  loss scaled by ``reward_scale`` (the paper's "MAE Reward" loss scale, 1).

Deliberate differences from the reference: one frame per sample (the reference masks clips of
4 frames with time embeddings), no CLS token, the state token always visible to the encoder,
and the pixel loss on masked patches only (MAE's choice; ``masked_loss=False`` averages all
patches as the MWM reference does; ``benchmarks/mae_design.py`` compares the two).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from lamp_agents.common.nets import symlog
from lamp_agents.mwm.vit import Transformer, sincos_pos_embed_2d, xavier_init

PROPRIO_DIM = 10  # gripper open, tip pose (7), finger joints (2)
LANG_DIM = 768  # R3M's DistilBERT instruction embedding
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def early_conv_stem(patch_size: int, embed_dim: int) -> nn.Sequential:
    """MWM's convolutional patchify: a small CNN before the ViT helps with fine details."""
    n = int(math.log2(patch_size))
    if 2**n != patch_size or embed_dim % 2**n:
        raise ValueError(
            f"early convolution needs a power-of-2 patch_size ({patch_size}) dividing "
            f"embed_dim ({embed_dim})"
        )
    layers: list[nn.Module] = []
    in_ch = 3
    for i in range(n):
        out_ch = embed_dim // 2 ** (n - i)
        layers += [nn.Conv2d(in_ch, out_ch, 4, stride=2, padding=1), nn.ReLU()]
        in_ch = out_ch
    return nn.Sequential(*layers, nn.Conv2d(in_ch, embed_dim, 1))


class MaskedAutoencoder(nn.Module):
    """Masked autoencoder over ``cameras`` views plus one state token (proprio + instruction).

    Token order, in the encoder, the decoder and :meth:`features`: view 0's patches row-major,
    then view 1's, ..., then the state token last; the decoder appends its reward query after.
    """

    def __init__(
        self,
        image_size: int = 128,
        patch_size: int = 16,
        cameras: int = 2,
        embed_dim: int = 256,
        depth: int = 8,
        heads: int = 4,
        decoder_embed_dim: int = 256,
        decoder_depth: int = 6,
        decoder_heads: int = 4,
        mask_ratio: float = 0.95,
        view_masking: bool = True,
        early_conv: bool = True,
        state_dim: int = PROPRIO_DIM + LANG_DIM,
        reward_prediction: bool = True,
        state_prediction: bool = True,
        masked_loss: bool = True,
        reward_scale: float = 1.0,
    ):
        super().__init__()
        if image_size % patch_size:
            raise ValueError(f"image_size {image_size} is not a multiple of patch {patch_size}")
        if not 0.0 < mask_ratio < 1.0:
            raise ValueError(f"mask_ratio must be in (0, 1), got {mask_ratio}")
        self.image_size, self.patch_size, self.cameras = image_size, patch_size, cameras
        self.state_dim, self.mask_ratio = state_dim, mask_ratio
        self.view_masking = view_masking and cameras > 1
        self.reward_prediction, self.state_prediction = reward_prediction, state_prediction
        self.masked_loss, self.reward_scale = masked_loss, reward_scale
        grid = image_size // patch_size
        self.tokens_per_view = grid * grid
        num_patches = cameras * self.tokens_per_view
        # the epsilon absorbs float error, e.g. 10 * (1 - 0.7) = 2.9999...
        self.num_visible = int(num_patches * (1.0 - mask_ratio) + 1e-6)
        if self.view_masking and self.num_visible > num_patches - self.tokens_per_view:
            raise ValueError(
                f"{self.num_visible} visible patches do not fit in {cameras - 1} unhidden views"
            )
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD), persistent=False)

        # Encoder: patch tokens + fixed 2-D positions + a learned embedding per view.
        self.patchify = (
            early_conv_stem(patch_size, embed_dim)
            if early_conv
            else nn.Conv2d(3, embed_dim, patch_size, stride=patch_size)
        )
        self.register_buffer("pos", sincos_pos_embed_2d(embed_dim, grid, grid), persistent=False)
        self.view_embed = nn.Parameter(torch.randn(cameras, 1, embed_dim) * 0.02)
        self.state_embed = nn.Linear(state_dim, embed_dim)
        self.encoder = Transformer(embed_dim, depth, heads)

        # Decoder: visible tokens scattered among mask tokens, positions again, then the heads.
        self.decoder_embed = nn.Linear(embed_dim, decoder_embed_dim)
        self.mask_token = nn.Parameter(torch.randn(decoder_embed_dim) * 0.02)
        self.register_buffer(
            "decoder_pos", sincos_pos_embed_2d(decoder_embed_dim, grid, grid), persistent=False
        )
        self.decoder_view_embed = nn.Parameter(torch.randn(cameras, 1, decoder_embed_dim) * 0.02)
        self.decoder_state_embed = nn.Parameter(torch.randn(decoder_embed_dim) * 0.02)
        self.decoder = Transformer(decoder_embed_dim, decoder_depth, decoder_heads)
        self.pixel_head = nn.Linear(decoder_embed_dim, patch_size * patch_size * 3)
        if state_prediction:
            self.state_head = nn.Linear(decoder_embed_dim, state_dim)
        if reward_prediction:
            self.reward_token = nn.Parameter(torch.randn(decoder_embed_dim) * 0.02)
            self.reward_head = nn.Linear(decoder_embed_dim, 1)
        self.apply(xavier_init)

    def _check(self, images: torch.Tensor, state: torch.Tensor) -> None:
        expected = (self.cameras, self.image_size, self.image_size, 3)
        if images.dtype != torch.uint8 or images.ndim != 5 or tuple(images.shape[1:]) != expected:
            raise ValueError(
                f"images must be uint8 [B, {', '.join(map(str, expected))}] (views, H, W, RGB), "
                f"got {images.dtype} {list(images.shape)}"
            )
        if state.shape != (images.shape[0], self.state_dim):
            raise ValueError(
                f"state must be [{images.shape[0]}, {self.state_dim}] (proprio + instruction), "
                f"got {list(state.shape)}"
            )
        if not torch.isfinite(state).all():
            raise ValueError("state contains NaN or inf")

    def _standardize(self, images: torch.Tensor) -> torch.Tensor:
        """uint8 ``[..., H, W, 3]`` -> ImageNet-standardised float, still channels-last."""
        return (images.float() / 255.0 - self.mean) / self.std

    def _patch_tokens(self, x: torch.Tensor) -> torch.Tensor:
        """Standardised ``[B, V, H, W, 3]`` -> ``[B, V * N, embed_dim]`` with positions."""
        b = x.shape[0]
        # NHWC storage viewed as NCHW: PyTorch's channels-last convolutions, no copy.
        x = self.patchify(x.flatten(0, 1).permute(0, 3, 1, 2))
        x = x.permute(0, 2, 3, 1).flatten(1, 2)  # [B * V, N, D], row-major patches
        x = x.view(b, self.cameras, self.tokens_per_view, -1) + self.pos + self.view_embed
        return x.flatten(1, 2)

    def _encode(self, patches: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """Patch tokens ``[B, n, D]`` + the state token -> encoder output ``[B, n + 1, D]``."""
        state_token = self.state_embed(state.to(patches.dtype))[:, None]
        return self.encoder(torch.cat([patches, state_token], dim=1))

    def _sample_visible(self, batch: int, device: torch.device) -> torch.Tensor:
        """Indices ``[B, num_visible]`` of the patches the encoder sees (MAE's noise argsort)."""
        noise = torch.rand(batch, self.cameras, self.tokens_per_view, device=device)
        if self.view_masking:
            hidden = torch.randint(self.cameras, (batch,), device=device)
            noise[torch.arange(batch, device=device), hidden] += 1.0  # sorted after every other
        return noise.flatten(1).argsort(dim=1)[:, : self.num_visible]

    def features(self, images: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """Unmasked encoder output ``[B, V * N + 1, embed_dim]``: what the world model rebuilds.

        Tokens are view 0's patches row-major, then view 1's, ..., then the state token. Wrap in
        ``torch.no_grad()`` for MWM's frozen features; flatten ``[B, T]`` batches first.
        """
        self._check(images, state)
        return self._encode(self._patch_tokens(self._standardize(images)), state)

    def loss(
        self, images: torch.Tensor, state: torch.Tensor, reward: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, dict[str, float]]:
        """Masked reconstruction loss of one batch and its parts.

        ``images`` uint8 ``[B, V, H, W, 3]``, ``state`` ``[B, state_dim]``, ``reward`` ``[B]``
        (skipped when ``None`` or without reward prediction). Pixel MSE on the masked patches
        (on all of them if not ``masked_loss``) and MSE of the state token input, both scaled 1,
        plus MSE of the reward in symlog space, scaled ``reward_scale``.
        """
        self._check(images, state)
        b, d = images.shape[0], self.decoder_embed.out_features
        x = self._standardize(images)
        visible = self._sample_visible(b, images.device)
        patches = self._patch_tokens(x)
        patches = patches.gather(1, visible[..., None].expand(-1, -1, patches.shape[-1]))
        latent = self.decoder_embed(self._encode(patches, state))

        # Decoder input: mask tokens everywhere, the visible patches back in their places.
        tokens = self.mask_token.to(latent.dtype).expand(b, self.cameras * self.tokens_per_view, d)
        tokens = tokens.scatter(1, visible[..., None].expand(-1, -1, d), latent[:, :-1])
        tokens = tokens.view(b, self.cameras, self.tokens_per_view, d)
        tokens = (tokens + self.decoder_pos + self.decoder_view_embed).flatten(1, 2)
        extra = [latent[:, -1:] + self.decoder_state_embed]
        if self.reward_prediction:
            extra.append(self.reward_token.expand(b, 1, d))
        out = self.decoder(torch.cat([tokens, *extra], dim=1))
        num_patches = tokens.shape[1]

        # Pixel loss: target patches [B, V * N, p * p * 3], (row, col, RGB).
        p, g = self.patch_size, self.image_size // self.patch_size
        target = x.view(b, self.cameras, g, p, g, p, 3)
        target = target.permute(0, 1, 2, 4, 3, 5, 6).reshape(b, num_patches, p * p * 3)
        pred = self.pixel_head(out[:, :num_patches]).float()
        per_patch = (pred - target).square().mean(-1)
        if self.masked_loss:
            masked = torch.ones(b, num_patches, device=images.device).scatter(1, visible, 0.0)
            losses = {"mae_image": (per_patch * masked).sum() / masked.sum()}
        else:
            losses = {"mae_image": per_patch.mean()}
        if self.state_prediction:
            state_pred = self.state_head(out[:, num_patches]).float()
            losses["mae_state"] = F.mse_loss(state_pred, state.float())
        if self.reward_prediction and reward is not None:
            if reward.shape != (b,) or not torch.isfinite(reward).all():
                raise ValueError(f"reward must be finite [{b}], got {list(reward.shape)}")
            reward_pred = self.reward_head(out[:, -1, :]).float().squeeze(-1)
            error = F.mse_loss(reward_pred, symlog(reward.float()))
            losses["mae_reward"] = self.reward_scale * error
        total = sum(losses.values())
        return total, {f"{k}_loss": v.item() for k, v in losses.items()}


__all__ = ["LANG_DIM", "PROPRIO_DIM", "MaskedAutoencoder"]
