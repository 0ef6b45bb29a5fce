"""Minimal pre-norm Vision Transformer pieces, shared by the MAE and the world model's flat ViT.

They follow the reference's ``tfimm`` ViT blocks: LayerNorm eps 1e-6, qkv with bias, MLP ratio 4
with GELU, no dropout, and Keras' default initialisation (Glorot-uniform kernels, zero biases),
which :func:`xavier_init` reproduces.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

LN_EPS = 1e-6


def sincos_pos_embed_1d(embed_dim: int, pos: torch.Tensor) -> torch.Tensor:
    """``[sin(pos * w_k), cos(pos * w_k)]`` with ``w_k = 10000^(-k / (embed_dim / 2))``."""
    omega = 1.0 / 10000 ** (torch.arange(embed_dim // 2, dtype=torch.float64) / (embed_dim / 2))
    angles = pos.double().flatten()[:, None] * omega[None]
    return torch.cat([angles.sin(), angles.cos()], dim=1).float()


def sincos_pos_embed_2d(embed_dim: int, grid_h: int, grid_w: int) -> torch.Tensor:
    """Fixed 2-D sin-cos positions of MAE, ``[grid_h * grid_w, embed_dim]``, rows row-major.

    As in MAE's ``get_2d_sincos_pos_embed``, the first half of each vector encodes the column,
    the second half the row.
    """
    if embed_dim % 4:
        raise ValueError(f"2-D sin-cos positions need embed_dim divisible by 4, got {embed_dim}")
    rows, cols = torch.meshgrid(torch.arange(grid_h), torch.arange(grid_w), indexing="ij")
    return torch.cat(
        [sincos_pos_embed_1d(embed_dim // 2, cols), sincos_pos_embed_1d(embed_dim // 2, rows)],
        dim=1,
    )


def xavier_init(module: nn.Module) -> None:
    """Keras' defaults, as in the TensorFlow reference: Glorot-uniform kernels, zero biases."""
    if isinstance(module, (nn.Linear, nn.Conv2d)):
        nn.init.xavier_uniform_(module.weight)
        if module.bias is not None:
            nn.init.zeros_(module.bias)


class Attention(nn.Module):
    """Multi-head self-attention: PyTorch's fused ``scaled_dot_product_attention``, written out
    for bf16 on a CPU."""

    def __init__(self, dim: int, heads: int):
        super().__init__()
        if dim % heads:
            raise ValueError(f"dim {dim} is not divisible by heads {heads}")
        self.heads = heads
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        # [B, N, 3D] -> 3 x [B, heads, N, D / heads]
        q, k, v = self.qkv(x).view(b, n, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        if q.dtype == torch.bfloat16 and q.device.type == "cpu" and q.requires_grad:
            # in training, these three ops instead of the fused CPU kernel, whose bf16 backward
            # is the slow path (its forward is the fast one, so inference keeps it)
            weights = (q @ k.transpose(-1, -2)) * (d // self.heads) ** -0.5
            out = weights.softmax(-1).to(v.dtype) @ v
        else:
            out = F.scaled_dot_product_attention(q, k, v)  # softmax(q k^T / sqrt(d_head)) v
        return self.proj(out.transpose(1, 2).reshape(b, n, d))


class Block(nn.Module):
    """Pre-norm transformer block: ``x + attn(LN(x))``, then ``x + mlp(LN(x))``."""

    def __init__(self, dim: int, heads: int, mlp_ratio: int = 4):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=LN_EPS)
        self.attn = Attention(dim, heads)
        self.norm2 = nn.LayerNorm(dim, eps=LN_EPS)
        self.mlp = nn.Sequential(
            nn.Linear(dim, mlp_ratio * dim), nn.GELU(), nn.Linear(mlp_ratio * dim, dim)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.attn(self.norm1(x))
        return x + self.mlp(self.norm2(x))


class Transformer(nn.Module):
    """``depth`` blocks then a final LayerNorm (pre-norm blocks leave the residual unnormalised)."""

    def __init__(self, dim: int, depth: int, heads: int):
        super().__init__()
        self.blocks = nn.Sequential(*(Block(dim, heads) for _ in range(depth)))
        self.norm = nn.LayerNorm(dim, eps=LN_EPS)
        self.apply(xavier_init)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``[B, N, dim] -> [B, N, dim]``."""
        return self.norm(self.blocks(x))


__all__ = ["Attention", "Block", "Transformer", "sincos_pos_embed_2d", "xavier_init"]
