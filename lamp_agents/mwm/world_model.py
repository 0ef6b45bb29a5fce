"""MWM's world model: a discrete RSSM that reconstructs the *frozen* MAE features.

Masked World Models decouple vision from dynamics: the MAE (:mod:`lamp_agents.mwm.mae`) learns
the visual representation; the world model only sees the MAE's tokens (every view's patches
plus the state token, which carries proprio and the instruction embedding), encodes them with a
small ViT, and is trained to *reconstruct those tokens* from its latent, never pixels.

Per time step t (replay convention: ``action[t]`` led to observation t, ``reward[t]`` arrived
with it):

    embed_t    = TokenEncoder(mae_tokens_t)
    h_t        = GRU(h_{t-1}, [z_{t-1}, a_t])                    deterministic state (LayerNorm GRU)
    z_t ~ q(z_t | h_t, embed_t)   posterior, 32 categoricals of 32 classes (straight-through)
    z_t ~ p(z_t | h_t)            prior, what imagination samples
    feat_t     = [h_t, z_t]

    loss = feature MSE(TokenDecoder(feat_t), mae_tokens_t) + symlog-MSE reward + Bernoulli
           discount (1 - is_terminal) + proprio MSE + KL
    KL   = 0.8 * max(KL[sg(q) || p], free) + 0.2 * max(KL[q || sg(p)], free)   (KL balancing)
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from lamp_agents.common.nets import chunked, mlp, symexp, symlog
from lamp_agents.mwm.config import MWMConfig
from lamp_agents.mwm.vit import Transformer

State = dict[str, torch.Tensor]  # "deter" [.., D], "stoch" [.., S*K] one-hot, "logits" [.., S, K]


def stack_states(states: list[State], dim: int) -> State:
    """A list of states -> one state with a new time axis at ``dim``."""
    return {k: torch.stack([s[k] for s in states], dim) for k in states[0]}


class TokenEncoder(nn.Module):
    """The WM's "flat ViT": MAE tokens -> one embedding (each output token read out to a few
    dims and flattened, so the RSSM sees every token's position)."""

    def __init__(self, num_tokens: int, token_dim: int, config: MWMConfig):
        super().__init__()
        dim = config.wm_vit_embed_dim
        self.proj = nn.Linear(token_dim, dim)
        self.pos = nn.Parameter(torch.randn(num_tokens, dim) * 0.02)  # learned: grid + state
        self.transformer = Transformer(dim, config.wm_vit_depth, config.wm_vit_heads)
        self.readout = nn.Linear(dim, config.wm_token_readout)
        self.out_dim = num_tokens * config.wm_token_readout

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        lead = tokens.shape[:-2]
        x = self.transformer((self.proj(tokens) + self.pos).flatten(0, -3))
        return self.readout(x).flatten(-2).unflatten(0, lead)


class TokenDecoder(nn.Module):
    """feat -> the MAE tokens: positional queries plus the projected latent, through a ViT."""

    def __init__(self, num_tokens: int, token_dim: int, feat_dim: int, config: MWMConfig):
        super().__init__()
        dim = config.wm_vit_embed_dim
        self.latent = nn.Linear(feat_dim, dim)
        self.queries = nn.Parameter(torch.randn(num_tokens, dim) * 0.02)  # one per token
        self.transformer = Transformer(dim, config.wm_vit_decoder_depth, config.wm_vit_heads)
        self.head = nn.Linear(dim, token_dim)

    def forward(self, feat: torch.Tensor) -> torch.Tensor:
        lead = feat.shape[:-1]
        x = (self.latent(feat).unsqueeze(-2) + self.queries).flatten(0, -3)
        return self.head(self.transformer(x)).unflatten(0, lead)


class LayerNormGRUCell(nn.Module):
    """DreamerV2's GRU: one linear for all gates, LayerNorm on it, update gate biased to -1."""

    def __init__(self, in_dim: int, size: int):
        super().__init__()
        self.linear = nn.Linear(in_dim + size, 3 * size, bias=False)
        self.norm = nn.LayerNorm(3 * size)

    def forward(self, x: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        reset, cand, update = self.norm(self.linear(torch.cat([x, h], -1))).chunk(3, -1)
        reset = torch.sigmoid(reset)
        cand = torch.tanh(reset * cand)
        update = torch.sigmoid(update - 1)
        return update * cand + (1 - update) * h


class RSSM(nn.Module):
    """Recurrent state-space model with discrete latents (DreamerV2)."""

    def __init__(self, embed_dim: int, action_dim: int, config: MWMConfig):
        super().__init__()
        self.stoch, self.classes = config.rssm_stoch, config.rssm_discrete
        self.deter_dim = config.rssm_deter
        hidden, stoch_dim = config.rssm_hidden, config.stoch_dim
        self.img_in = nn.Sequential(nn.Linear(stoch_dim + action_dim, hidden), nn.ELU())
        self.gru = LayerNormGRUCell(hidden, self.deter_dim)
        self.prior_net = mlp(self.deter_dim, [hidden], stoch_dim)
        self.post_net = mlp(self.deter_dim + embed_dim, [hidden], stoch_dim)

    def initial(self, batch: int, device: torch.device) -> State:
        return {
            "deter": torch.zeros(batch, self.deter_dim, device=device),
            "stoch": torch.zeros(batch, self.stoch * self.classes, device=device),
            "logits": torch.zeros(batch, self.stoch, self.classes, device=device),
        }

    @staticmethod
    def feat(state: State) -> torch.Tensor:
        return torch.cat([state["deter"], state["stoch"]], -1)

    def _sample(self, flat_logits: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A one-hot sample per categorical with straight-through gradients."""
        logits = flat_logits.float().unflatten(-1, (self.stoch, self.classes))
        probs = logits.softmax(-1)
        index = torch.multinomial(probs.flatten(0, -2), 1).view(probs.shape[:-1])
        sample = F.one_hot(index, self.classes).to(probs.dtype)
        return (sample + probs - probs.detach()).flatten(-2), logits

    def img_step(self, state: State, action: torch.Tensor) -> State:
        """The prior p(z_t | h_t) after taking ``action`` from ``state``."""
        x = self.img_in(torch.cat([state["stoch"], action], -1))
        deter = self.gru(x, state["deter"])
        stoch, logits = self._sample(self.prior_net(deter))
        return {"deter": deter, "stoch": stoch, "logits": logits}

    def obs_step(
        self, state: State, action: torch.Tensor, embed: torch.Tensor, is_first: torch.Tensor
    ) -> tuple[State, State]:
        """Posterior and prior of step t; ``is_first`` resets the state and action to zero."""
        keep = (~is_first).to(action.dtype).unsqueeze(-1)
        state = {k: v * (keep if v.ndim == 2 else keep.unsqueeze(-1)) for k, v in state.items()}
        prior = self.img_step(state, action * keep)
        stoch, logits = self._sample(self.post_net(torch.cat([prior["deter"], embed], -1)))
        return {"deter": prior["deter"], "stoch": stoch, "logits": logits}, prior

    def observe(
        self,
        embed: torch.Tensor,
        action: torch.Tensor,
        is_first: torch.Tensor,
        state: State | None = None,
    ) -> tuple[State, State]:
        """Filter a batch of sequences ``[B, T, ...]``; returns posteriors and priors [B, T]."""
        if state is None:
            state = self.initial(embed.shape[0], embed.device)
        posts, priors = [], []
        for t in range(embed.shape[1]):
            state, prior = self.obs_step(state, action[:, t], embed[:, t], is_first[:, t])
            posts.append(state)
            priors.append(prior)
        return stack_states(posts, 1), stack_states(priors, 1)

    def kl_loss(
        self, post: State, prior: State, balance: float, free: float
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """KL balancing: the prior moves toward the posterior ``balance`` of the way."""

        def kl(lhs: torch.Tensor, rhs: torch.Tensor) -> torch.Tensor:
            lhs_log, rhs_log = lhs.log_softmax(-1), rhs.log_softmax(-1)
            return (lhs_log.exp() * (lhs_log - rhs_log)).sum(-1).sum(-1)

        q, p = post["logits"], prior["logits"]
        value = kl(q, p)
        loss_prior = torch.clamp(kl(q.detach(), p).mean(), min=free)
        loss_post = torch.clamp(kl(q, p.detach()).mean(), min=free)
        return balance * loss_prior + (1 - balance) * loss_post, value.mean()


class WorldModel(nn.Module):
    """Token encoder + RSSM + token decoder + reward, discount and proprio heads."""

    def __init__(
        self,
        num_tokens: int,
        token_dim: int,
        action_dim: int,
        proprio_dim: int,
        config: MWMConfig,
    ):
        super().__init__()
        self.config = config
        self.encoder = TokenEncoder(num_tokens, token_dim, config)
        self.rssm = RSSM(self.encoder.out_dim, action_dim, config)
        feat = config.feat_dim
        self.decoder = TokenDecoder(num_tokens, token_dim, feat, config)
        self.reward_head = mlp(feat, config.head_layers, 1)
        self.discount_head = mlp(feat, config.head_layers, 1)
        self.proprio_head = mlp(feat, config.head_layers, proprio_dim)

    def _feature_error(self, feat: torch.Tensor, tokens: torch.Tensor) -> torch.Tensor:
        """Per frame: the mean squared error of the decoded tokens."""
        return (self.decoder(feat).float() - tokens.float()).pow(2).mean(dim=(-1, -2))

    def reward(self, feat: torch.Tensor) -> torch.Tensor:
        """The reward head's prediction, back from symlog space."""
        return symexp(self.reward_head(feat).squeeze(-1).float())

    def discount(self, feat: torch.Tensor) -> torch.Tensor:
        """Probability that the episode continues after this state (not terminal)."""
        return torch.sigmoid(self.discount_head(feat).squeeze(-1).float())

    def posterior(
        self, tokens: torch.Tensor, action: torch.Tensor, is_first: torch.Tensor
    ) -> tuple[State, State]:
        """Posterior and prior states of ``[B, T]`` sequences of MAE tokens and actions."""
        frames = tokens.flatten(0, 1)
        embed = chunked(self.encoder, frames, chunk=self.config.frame_chunk)
        return self.rssm.observe(embed.unflatten(0, tokens.shape[:2]), action, is_first)

    def loss(
        self,
        tokens: torch.Tensor,
        action: torch.Tensor,
        reward: torch.Tensor,
        is_first: torch.Tensor,
        is_terminal: torch.Tensor,
        proprio: torch.Tensor,
    ) -> tuple[torch.Tensor, State, dict[str, float]]:
        """The world-model loss on ``[B, T]`` sequences; returns the posteriors for imagination."""
        c = self.config
        frames = tokens.flatten(0, 1)
        post, prior = self.posterior(tokens, action, is_first)
        feat = self.rssm.feat(post)
        feature_loss = chunked(
            self._feature_error, feat.flatten(0, 1), frames, chunk=c.frame_chunk
        ).mean()
        reward_loss = (self.reward_head(feat).squeeze(-1).float() - symlog(reward)).pow(2).mean()
        discount_loss = F.binary_cross_entropy_with_logits(
            self.discount_head(feat).squeeze(-1).float(), 1.0 - is_terminal.float()
        )
        proprio_loss = (self.proprio_head(feat).float() - proprio).pow(2).mean()
        kl_loss, kl_value = self.rssm.kl_loss(post, prior, c.kl_balance, c.kl_free)
        loss = (
            c.feature_scale * feature_loss
            + c.reward_scale * reward_loss
            + c.discount_scale * discount_loss
            + c.proprio_scale * proprio_loss
            + c.kl_scale * kl_loss
        )
        metrics = {
            "wm_feature_loss": feature_loss.item(),
            "wm_reward_loss": reward_loss.item(),
            "wm_discount_loss": discount_loss.item(),
            "wm_proprio_loss": proprio_loss.item(),
            "wm_kl": kl_value.item(),
        }
        return loss, post, metrics


__all__ = [
    "RSSM",
    "LayerNormGRUCell",
    "State",
    "TokenDecoder",
    "TokenEncoder",
    "WorldModel",
    "stack_states",
]
