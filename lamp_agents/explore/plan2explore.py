"""Plan2Explore (Sekar et al., 2020) as configured by LAMP: an ensemble's disagreement about the
next stochastic latent is the novelty reward.

``M = 10`` heads (MLP 4x512, ELU) each predict the next flattened one-hot sample ``z_{t+1}``
(32x32 = 1024 dims) from ``cat(feat_t, a_t)``, where ``feat_t = cat(h_t, z_t)`` is the RSSM
state and ``a_t`` the action taken from it ("Disaggregation Target Stochastic, Action Condition
True, Offset 1"). The intrinsic reward is their disagreement

    r_t = mean_d std_m(mu_m(feat_t, a_t)_d)

which stays high where the world model has seen few transitions. Each head's output is the mean
of ``Normal(mu_m, 1)`` (the "MSE" distribution), so training minimises

    L = sum_m mean_batch 1/2 ||mu_m - z_{t+1}||^2

(the heads' negative log-likelihood up to a constant, summed over heads as in DreamerV2).

The heads share their inputs, so by default they run as stacked :class:`EnsembleLinear` layers:
one batched matmul per layer instead of ``M`` small ones (``vectorized=False`` keeps the plain
per-head loop over :func:`lamp_agents.common.nets.mlp`, for comparison).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence

import torch
from torch import nn

from lamp_agents.common.nets import Optimizer, OptimizerConfig, mlp

P2E_OPTIMIZER = OptimizerConfig(lr=3e-4)  # the paper's "Exploration Optimization" row


class EnsembleLinear(nn.Module):
    """``members`` independent linear layers applied in one batched matmul.

    ``y_m = x @ W[:, m] + b_m`` with ``W`` [in, M, out] and ``b`` [M, 1, out]; ``x`` is either
    [M, N, in] (one input per member) or [N, in] (the same input for every member). The
    member axis sits in the middle so that a shared input needs no copy of the weights.
    """

    def __init__(self, members: int, in_dim: int, out_dim: int):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(in_dim, members, out_dim))
        self.bias = nn.Parameter(torch.empty(members, 1, out_dim))
        # nn.Linear's default initialisation, per member: U(-1/sqrt(in), 1/sqrt(in)).
        bound = 1.0 / math.sqrt(in_dim)
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        in_dim, members, out_dim = self.weight.shape
        if x.ndim == 2:
            # a shared input: ONE matmul against every member's weights side by side,
            # x [N, in] @ [in, M * out], instead of copying x once per member
            y = x @ self.weight.view(in_dim, members * out_dim)
            return y.view(-1, members, out_dim).transpose(0, 1) + self.bias
        return torch.baddbmm(self.bias, x, self.weight.transpose(0, 1))

    def extra_repr(self) -> str:
        in_dim, members, out_dim = self.weight.shape
        return f"members={members}, in_dim={in_dim}, out_dim={out_dim}"


class Disagreement(torch.autograd.Function):
    """``mean_d std_m(mu)`` of predictions ``mu`` [M, *batch, D], and its gradient, in fp32.

    The population std (``correction=0``, as TensorFlow's). Written by hand because over the
    ensemble's predictions in imagination, the update's largest tensors, autograd's op-by-op
    version makes fp32 copies of all of ``mu``: here the sums run member by member into
    [*batch, D] accumulators (``mu`` itself, bf16 under autocast, is all that is saved). The
    gradient is

        d r / d mu_m = (mu_m - mean_m mu) / (M * D * std)

    (the mean's own term cancels: the deviations sum to zero over members); 0 where std is 0.
    """

    @staticmethod
    def forward(ctx, mu: torch.Tensor) -> torch.Tensor:
        members, dtype = mu.shape[0], torch.promote_types(mu.dtype, torch.float32)
        mean = torch.zeros(mu.shape[1:], dtype=dtype, device=mu.device)
        for member in mu:
            mean += member
        mean /= members
        var = torch.zeros_like(mean)
        for member in mu:
            deviation = member - mean
            var.addcmul_(deviation, deviation)
        std = var.div_(members).sqrt_()
        ctx.save_for_backward(mu, mean, std)
        return std.mean(dim=-1)

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        mu, mean, std = ctx.saved_tensors
        per_dim = grad.unsqueeze(-1) / (mu.shape[0] * mu.shape[-1] * std).clamp_min(1e-30)
        grad_mu = torch.empty_like(mu)
        for member, out in zip(mu, grad_mu, strict=True):
            torch.mul(member - mean, per_dim, out=out)
        return grad_mu


class Plan2Explore(nn.Module):
    """The disagreement ensemble: ``predict``, ``intrinsic_reward``, and its own training step.

    The optimiser's state is saved with the module (``state_dict()["_extra_state"]``), so one
    ``state_dict`` checkpoints the ensemble completely.
    """

    def __init__(
        self,
        feat_dim: int,
        stoch_dim: int,
        action_dim: int,
        members: int = 10,
        layers: Sequence[int] = (512,) * 4,
        optimizer: OptimizerConfig = P2E_OPTIMIZER,
        vectorized: bool = True,
    ):
        super().__init__()
        self.members, self.vectorized = members, vectorized
        in_dim = feat_dim + action_dim
        if vectorized:
            modules: list[nn.Module] = []
            for width in layers:
                modules += [EnsembleLinear(members, in_dim, width), nn.ELU()]
                in_dim = width
            modules.append(EnsembleLinear(members, in_dim, stoch_dim))
            self.heads: nn.Module = nn.Sequential(*modules)
        else:
            self.heads = nn.ModuleList(mlp(in_dim, layers, stoch_dim) for _ in range(members))
        self.optimizer = Optimizer(self.parameters(), optimizer, name="expl")

    def predict(self, feat: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Every head's predicted next stochastic latent, ``[M, *batch, stoch_dim]``."""
        x = torch.cat([feat, action.to(feat.dtype)], dim=-1)
        batch = x.shape[:-1]
        x = x.reshape(-1, x.shape[-1])
        mu = self.heads(x) if self.vectorized else torch.stack([head(x) for head in self.heads])
        return mu.reshape(self.members, *batch, mu.shape[-1])

    def intrinsic_reward(self, feat: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """``mean_d std_m(mu_m)`` per sample, ``[*batch]``, where ``action`` is the one taken AT
        ``feat``: the pairing :meth:`update_from_sequence` trains on (in an imagined trajectory
        whose ``action[t]`` led to ``feat[t]``, score ``feat[t]`` with ``action[t + 1]``).

        Population std (``correction=0``, as TensorFlow's), in fp32. Differentiable in ``feat``
        and ``action``, for an actor trained by backpropagating through imagination; the heads'
        parameters then collect gradients too (cleared by their own :meth:`update`; freeze them
        with ``requires_grad_(False)`` around the actor step to skip that work).
        """
        return Disagreement.apply(self.predict(feat, action))

    def loss(self, feat: torch.Tensor, action: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """``sum_m mean_batch 1/2 ||mu_m - target||^2``: each head's Normal(mu_m, 1) NLL."""
        mu = self.predict(feat, action).float()  # fp32 sums also under bf16 autocast
        per_head = 0.5 * (mu - target.float()).pow(2).sum(dim=-1).flatten(1).mean(dim=1)
        return per_head.sum()

    def update(
        self, feat: torch.Tensor, action: torch.Tensor, target: torch.Tensor
    ) -> dict[str, float]:
        """One optimiser step on already aligned ``(feat, action) -> target`` pairs; the inputs
        are detached, so the ensemble never trains the world model."""
        return self.optimizer.step(self.loss(feat.detach(), action.detach(), target.detach()))

    def update_from_sequence(
        self, feat: torch.Tensor, stoch: torch.Tensor, action: torch.Tensor
    ) -> dict[str, float]:
        """One step on replayed posterior sequences: ``feat`` [B, T, F], ``stoch`` [B, T, S]
        (or [B, T, 32, 32]) and ``action`` [B, T, A], where ``action[:, t]`` is the action that
        led to observation ``t`` (the replay convention; ``action[:, 0]`` is unused).

        The transition ``t -> t+1`` is driven by ``action[:, t+1]``, so the pairs are
        ``(feat[:, t], action[:, t+1]) -> stoch[:, t+1]`` for ``t < T - 1``. (DreamerV2's code
        concatenates before slicing, i.e. conditions on ``action[:, t]``, the action that led
        to ``t``, in training and imagination alike; here each head sees the action it must
        predict the outcome of.)
        """
        return self.update(feat[:, :-1], action[:, 1:], stoch[:, 1:].flatten(2))

    def member_layers(self) -> list[list[tuple[torch.Tensor, torch.Tensor]]]:
        """Per head, per layer: views ``(W [in, out], b [1, out])`` of the parameters, the same
        for both layouts (writing into them writes the parameters)."""
        if self.vectorized:
            linears = [layer for layer in self.heads if isinstance(layer, EnsembleLinear)]
            return [
                [(lin.weight[:, m], lin.bias[m]) for lin in linears] for m in range(self.members)
            ]
        return [
            [(layer.weight.T, layer.bias[None]) for layer in head if isinstance(layer, nn.Linear)]
            for head in self.heads
        ]

    @torch.no_grad()
    def copy_weights_from(self, other: Plan2Explore) -> None:
        """Copy ``other``'s head weights, whichever layout (vectorized or loop) each uses."""
        for mine, theirs in zip(self.member_layers(), other.member_layers(), strict=True):
            for (weight, bias), (src_weight, src_bias) in zip(mine, theirs, strict=True):
                weight.copy_(src_weight)
                bias.copy_(src_bias)

    def get_extra_state(self) -> dict:
        return self.optimizer.state_dict()

    def set_extra_state(self, state: dict) -> None:
        # A copy: the optimiser's load keeps the given moment tensors, which may be live ones.
        self.optimizer.load_state_dict(copy.deepcopy(state))


__all__ = ["P2E_OPTIMIZER", "Disagreement", "EnsembleLinear", "Plan2Explore"]
