"""The MWM masked autoencoder and its ViT blocks, on a tiny config (16 px, 4 px patches, dim 32)."""

import math

import pytest
import torch

from lamp_agents.common.nets import Optimizer, OptimizerConfig
from lamp_agents.mwm.mae import IMAGENET_MEAN, IMAGENET_STD, MaskedAutoencoder
from lamp_agents.mwm.vit import Attention, Transformer, sincos_pos_embed_2d

TINY = dict(
    image_size=16,
    patch_size=4,
    embed_dim=32,
    depth=1,
    heads=2,
    decoder_embed_dim=32,
    decoder_depth=1,
    decoder_heads=2,
    state_dim=6,
)
B, V, N = 3, 2, 16  # batch, views, patches per view


def make_batch(seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    images = torch.randint(0, 256, (B, V, 16, 16, 3), dtype=torch.uint8, generator=gen)
    return images, torch.randn(B, 6, generator=gen), torch.rand(B, generator=gen) * 4


def test_sincos_positions():
    pos = sincos_pos_embed_2d(8, 2, 3)  # quarters: sin(col), cos(col), sin(row), cos(row)
    assert pos.shape == (6, 8)
    assert torch.equal(pos[0], torch.tensor([0, 0, 1, 1, 0, 0, 1, 1.0]))
    omega = torch.tensor([1.0, 0.01])  # 10000^(-k / 2)
    token = 1 * 3 + 2  # row 1, col 2
    expected = torch.cat([(2 * omega).sin(), (2 * omega).cos(), omega.sin(), omega.cos()])
    torch.testing.assert_close(pos[token], expected)
    with pytest.raises(ValueError, match="divisible by 4"):
        sincos_pos_embed_2d(6, 2, 2)


def test_attention_matches_softmax_formula():
    attn = Attention(8, heads=2)
    x = torch.randn(2, 5, 8)
    q, k, v = attn.qkv(x).view(2, 5, 3, 2, 4).permute(2, 0, 3, 1, 4)
    weights = torch.softmax(q @ k.transpose(-1, -2) / math.sqrt(4), dim=-1)
    expected = attn.proj((weights @ v).transpose(1, 2).reshape(2, 5, 8))
    torch.testing.assert_close(attn(x), expected)
    assert Transformer(8, depth=2, heads=2)(x).shape == (2, 5, 8)


def test_shapes_of_loss_and_features():
    mae = MaskedAutoencoder(**TINY)
    images, state, reward = make_batch()
    loss, metrics = mae.loss(images, state, reward)
    assert loss.ndim == 0 and torch.isfinite(loss)
    assert set(metrics) == {"mae_image_loss", "mae_state_loss", "mae_reward_loss"}
    assert loss.item() == pytest.approx(sum(metrics.values()), rel=1e-5)
    _, metrics = mae.loss(images, state)  # no reward: no reward loss
    assert "mae_reward_loss" not in metrics
    bare = MaskedAutoencoder(**TINY, reward_prediction=False, state_prediction=False)
    assert set(bare.loss(images, state, reward)[1]) == {"mae_image_loss"}
    assert mae.features(images, state).shape == (B, V * N + 1, 32)


def test_visible_tokens_and_view_masking():
    # The paper's geometry: 2 views of 8x8 tokens at mask ratio 0.95 leave int(6.4) = 6 visible.
    small = dict(TINY, image_size=64, patch_size=8, depth=0, decoder_depth=0)
    assert MaskedAutoencoder(**small).num_visible == 6
    assert MaskedAutoencoder(**TINY, mask_ratio=0.7).num_visible == int(32 * 0.3 + 1e-6) == 9

    mae = MaskedAutoencoder(**TINY, mask_ratio=0.75)
    visible = mae._sample_visible(500, torch.device("cpu"))
    assert visible.shape == (500, 8)
    assert all(len(set(row.tolist())) == 8 for row in visible)
    views = visible // N
    assert (views == views[:, :1]).all(), "view masking hides one whole view per sample"
    assert 0 < (views[:, 0] == 0).float().mean() < 1, "either view can be the visible one"

    mae = MaskedAutoencoder(**TINY, mask_ratio=0.75, view_masking=False)
    views = mae._sample_visible(500, torch.device("cpu")) // N
    assert (views != views[:, :1]).any(dim=1).float().mean() > 0.9
    with pytest.raises(ValueError, match="do not fit"):
        MaskedAutoencoder(**TINY, mask_ratio=0.25)  # 24 visible patches > one view's 16


def test_the_pixel_loss_covers_the_masked_patches_or_all_of_them():
    # Two flat views, a zero pixel head (it predicts 0 everywhere): each patch's error is the
    # mean square of its view's standardised colour. At 75% masking, 8 of one view's 16
    # patches are visible and the other view is hidden.
    images = torch.zeros(B, V, 16, 16, 3, dtype=torch.uint8)
    images[:, 1] = 255
    state = torch.zeros(B, 6)
    mean, std = torch.tensor(IMAGENET_MEAN), torch.tensor(IMAGENET_STD)
    errors = [float(((value - mean) / std).square().mean()) for value in (0.0, 1.0)]
    for masked in (True, False):
        mae = MaskedAutoencoder(**TINY, mask_ratio=0.75, masked_loss=masked,
                                reward_prediction=False, state_prediction=False)  # fmt: skip
        torch.nn.init.zeros_(mae.pixel_head.weight)
        torch.nn.init.zeros_(mae.pixel_head.bias)
        torch.manual_seed(0)
        shown = (mae._sample_visible(B, torch.device("cpu"))[:, 0] // N).tolist()
        if masked:  # the hidden view's 16 patches and the shown view's other 8
            expected = sum(16 * errors[1 - v] + 8 * errors[v] for v in shown) / (24 * B)
        else:
            expected = sum(errors) / 2
        torch.manual_seed(0)  # the same visible patches
        assert mae.loss(images, state)[0].item() == pytest.approx(expected, rel=1e-5)


def test_the_reward_loss_is_the_symlog_error_times_its_scale():
    # A zero reward head predicts 0, so the error is the mean square of symlog(reward).
    images, state, reward = make_batch()
    expected = float((torch.sign(reward) * torch.log1p(reward.abs())).square().mean())
    for scale in (1.0, 250.0):
        mae = MaskedAutoencoder(**TINY, reward_scale=scale)
        torch.nn.init.zeros_(mae.reward_head.weight)
        torch.nn.init.zeros_(mae.reward_head.bias)
        loss, metrics = mae.loss(images, state, reward)
        assert metrics["mae_reward_loss"] == pytest.approx(scale * expected, rel=1e-5)
        assert loss.item() == pytest.approx(sum(metrics.values()), rel=1e-5)


def test_optimizer_steps_lower_the_loss():
    torch.manual_seed(0)
    mae = MaskedAutoencoder(**TINY, mask_ratio=0.75)
    opt = Optimizer(mae.parameters(), OptimizerConfig(lr=1e-3), name="mae")
    images, state, reward = make_batch()

    def fixed_mask_loss() -> float:
        torch.manual_seed(1)
        with torch.no_grad():
            return mae.loss(images, state, reward)[0].item()

    before = fixed_mask_loss()
    for _ in range(30):
        metrics = opt.step(mae.loss(images, state, reward)[0])
    assert set(metrics) == {"mae_loss", "mae_grad_norm"}
    assert fixed_mask_loss() < 0.7 * before


def test_features_are_deterministic_and_unmasked():
    mae = MaskedAutoencoder(**TINY)
    images, state, _ = make_batch()
    torch.manual_seed(0)
    first = mae.features(images, state)
    torch.manual_seed(1)
    torch.testing.assert_close(mae.features(images, state), first, rtol=0, atol=0)
    # Each sample's features are its own (no batch mixing), and every view matters.
    torch.testing.assert_close(mae.features(images[:1], state[:1]), first[:1])
    other = images.clone()
    other[:, 1] = 255 - other[:, 1]
    assert not torch.allclose(mae.features(other, state)[:, :N], first[:, :N])


def test_bf16_autocast_trains():
    mae = MaskedAutoencoder(**TINY)
    images, state, reward = make_batch()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        loss, _ = mae.loss(images, state, reward)
        assert mae.features(images, state).dtype == torch.float32  # final LayerNorm
    assert loss.dtype == torch.float32
    loss.backward()
    assert all(torch.isfinite(p.grad).all() for p in mae.parameters() if p.grad is not None)


def test_bad_inputs_raise_clear_errors():
    mae = MaskedAutoencoder(**TINY)
    images, state, reward = make_batch()
    with pytest.raises(ValueError, match="uint8"):
        mae.loss(images.float(), state, reward)
    with pytest.raises(ValueError, match=r"images must be uint8 \[B, 2, 16, 16, 3\]"):
        mae.features(images[:, :1], state)  # one view
    with pytest.raises(ValueError, match="images must be"):
        mae.features(torch.zeros(B, V, 32, 32, 3, dtype=torch.uint8), state)  # wrong size
    with pytest.raises(ValueError, match=r"state must be \[3, 6\]"):
        mae.features(images, state[:, :5])
    bad_state = state.clone()
    bad_state[0, 0] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        mae.loss(images, bad_state, reward)
    with pytest.raises(ValueError, match="reward must be"):
        mae.loss(images, state, reward[:, None])
    with pytest.raises(ValueError, match="multiple of patch"):
        MaskedAutoencoder(**dict(TINY, image_size=18))
    with pytest.raises(ValueError, match="power-of-2"):
        MaskedAutoencoder(**dict(TINY, image_size=12, patch_size=6))
    with pytest.raises(ValueError, match="mask_ratio"):
        MaskedAutoencoder(**TINY, mask_ratio=1.0)
