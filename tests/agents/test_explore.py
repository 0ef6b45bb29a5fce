"""The exploration terms: Plan2Explore's ensemble and RND (tiny sizes, one torch thread)."""

import numpy as np
import pytest
import torch
from stable_baselines3.common.env_util import make_vec_env

import lamp_envs  # noqa: F401
from lamp_agents.common.nets import OptimizerConfig
from lamp_agents.explore import RND, Disagreement, EnsembleLinear, Plan2Explore
from lamp_agents.sb3 import RNDRewardWrapper

FEAT, STOCH, ACTION, MEMBERS = 24, 16, 3, 5
SMALL = {"members": MEMBERS, "layers": (64, 64)}
FAST = OptimizerConfig(lr=1e-3)
IMAGE = (36, 36, 3)  # the smallest image RND's Nature-CNN takes


def ensemble(vectorized=True, seed=0, **kwargs):
    torch.manual_seed(seed)
    return Plan2Explore(FEAT, STOCH, ACTION, vectorized=vectorized, **{**SMALL, **kwargs})


def transitions(n, seed):
    """Random ``(feat, action)`` inputs and one-hot targets (4 groups of 4 classes)."""
    g = torch.Generator().manual_seed(seed)
    feat, action = torch.randn(n, FEAT, generator=g), torch.rand(n, ACTION, generator=g) * 2 - 1
    classes = torch.randint(0, 4, (n, STOCH // 4), generator=g)
    return feat, action, torch.nn.functional.one_hot(classes, 4).flatten(1).float()


# --- Plan2Explore ---------------------------------------------------------------------------


def test_ensemble_linear_is_one_linear_layer_per_member():
    layer = EnsembleLinear(3, 7, 5)
    x = torch.randn(3, 4, 7)
    want = torch.stack([x[m] @ layer.weight[:, m] + layer.bias[m] for m in range(3)])
    assert torch.allclose(layer(x), want, atol=1e-6)
    assert torch.allclose(layer(x[0]), layer(x[0].expand(3, 4, 7)))  # shared input
    assert layer.weight.abs().max() <= 7**-0.5  # nn.Linear's U(-1/sqrt(in), 1/sqrt(in))


def test_shapes_for_sequence_batches():
    p2e = ensemble()
    feat, action = torch.randn(2, 6, FEAT), torch.randn(2, 6, ACTION)
    assert p2e.predict(feat, action).shape == (MEMBERS, 2, 6, STOCH)
    assert p2e.intrinsic_reward(feat, action).shape == (2, 6)
    stoch = torch.randn(2, 6, 4, 4)  # 4 groups of 4 classes, flattened inside
    metrics = p2e.update_from_sequence(feat, stoch, action)
    assert set(metrics) == {"expl_loss", "expl_grad_norm"}


def test_update_from_sequence_pairs_feat_t_with_the_next_action_and_latent():
    p2e = ensemble()
    feat, stoch, action = torch.randn(2, 5, FEAT), torch.randn(2, 5, STOCH), torch.randn(2, 5, 3)
    want = p2e.loss(feat[:, :-1], action[:, 1:], stoch[:, 1:]).item()
    assert p2e.update_from_sequence(feat, stoch, action)["expl_loss"] == pytest.approx(want)


def test_an_update_lowers_the_loss_on_its_batch():
    p2e = ensemble()
    batch = transitions(64, seed=1)
    before = p2e.loss(*batch).item()
    assert p2e.update(*batch)["expl_loss"] == pytest.approx(before)
    assert p2e.loss(*batch).item() < before


def test_disagreement_is_lower_on_trained_transitions_than_on_new_ones():
    p2e = ensemble(optimizer=FAST)
    seen, unseen = transitions(64, seed=2), transitions(64, seed=3)
    for _ in range(300):
        p2e.update(*seen)
    with torch.no_grad():
        on_seen = p2e.intrinsic_reward(*seen[:2]).mean()
        on_unseen = p2e.intrinsic_reward(*unseen[:2]).mean()
    assert on_seen < 0.25 * on_unseen  # about 0.05 here


def test_vectorized_and_loop_heads_are_the_same_function():
    loop, vectorized = ensemble(vectorized=False, seed=0), ensemble(vectorized=True, seed=1)
    feat, action, _ = transitions(32, seed=4)
    assert not torch.allclose(loop.predict(feat, action), vectorized.predict(feat, action))
    vectorized.copy_weights_from(loop)
    assert torch.allclose(loop.predict(feat, action), vectorized.predict(feat, action), atol=1e-6)
    # ... and they train alike (same gradients, so the same Adam step).
    sequence = torch.randn(2, 5, FEAT), torch.randn(2, 5, STOCH), torch.randn(2, 5, ACTION)
    want, got = loop.update_from_sequence(*sequence), vectorized.update_from_sequence(*sequence)
    assert got == pytest.approx(want, rel=1e-5)
    assert torch.allclose(loop.predict(feat, action), vectorized.predict(feat, action), atol=1e-5)
    # Copying back the other way round gives identical weights.
    other = ensemble(vectorized=False, seed=2)
    other.copy_weights_from(vectorized)
    for mine, theirs in zip(other.member_layers(), vectorized.member_layers(), strict=True):
        for (w, b), (w_src, b_src) in zip(mine, theirs, strict=True):
            assert torch.equal(w, w_src) and torch.equal(b, b_src)


def test_state_dict_carries_the_optimizer():
    p2e, copy = ensemble(seed=0), ensemble(seed=1)
    batch = transitions(16, seed=5)
    p2e.update(*batch)
    copy.load_state_dict(p2e.state_dict())
    assert copy.optimizer.updates == 1
    p2e.update(*batch), copy.update(*batch)
    assert torch.equal(copy.predict(*batch[:2]), p2e.predict(*batch[:2]))


def test_disagreement_is_the_population_std_with_its_exact_gradient():
    mu = torch.randn(4, 3, 5, 6, dtype=torch.float64, requires_grad=True)
    want = (mu - mu.mean(dim=0)).pow(2).mean(dim=0).sqrt().mean(dim=-1)
    assert torch.allclose(Disagreement.apply(mu), want)
    assert torch.autograd.gradcheck(Disagreement.apply, (mu,))
    # bf16 predictions (autocast): fp32 result, gradient back in bf16
    half = mu.detach().bfloat16().requires_grad_()
    out = Disagreement.apply(half)
    assert out.dtype == torch.float32
    out.sum().backward()
    assert half.grad.dtype == torch.bfloat16
    # members that agree: zero disagreement and a zero (not NaN) gradient
    same = torch.ones(3, 2, 4, requires_grad=True)
    Disagreement.apply(same).sum().backward()
    assert torch.equal(same.grad, torch.zeros_like(same))


# --- RND ------------------------------------------------------------------------------------


def images(n, seed):
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, (n, *IMAGE), generator=g, dtype=torch.uint8)


def rnd(seed=0, **kwargs):
    torch.manual_seed(seed)
    return RND(IMAGE, optimizer=FAST, **kwargs)


def test_rnd_bonus_shrinks_on_the_images_it_learns():
    model = rnd()
    seen, fresh = images(8, seed=0), images(8, seed=1)
    for _ in range(40):
        metrics = model.update(seen)
    assert {"rnd_loss", "rnd_grad_norm", "rnd_bonus_scale"} <= set(metrics)
    assert model.bonus(seen).mean() < 0.5 * model.bonus(fresh).mean()  # about 0.13 here


def test_rnd_shapes_and_bonus_normalisation():
    model = rnd()
    metrics = model.update(images(6, seed=2))
    # The reference's normaliser: a running mean of |b| (momentum 0.99, starting at 1); the
    # loss is the mean bonus of the batch, before the predictor's step.
    assert metrics["rnd_bonus_scale"] == pytest.approx(0.99 + 0.01 * metrics["rnd_loss"])
    batch = images(6, seed=3).reshape(2, 3, *IMAGE)
    bonus = model.bonus(batch)
    assert bonus.shape == (2, 3) and not bonus.requires_grad
    want = bonus / (model.bonus_norm.mag + 1e-8)
    assert torch.allclose(model.normalized_bonus(batch), want)
    with pytest.raises(ValueError, match="at least 36x36"):
        RND((32, 32, 3))


def test_rnd_state_dict_round_trip():
    model, copy = rnd(seed=0), rnd(seed=1)
    batch = images(4, seed=4)
    model.update(batch)
    copy.load_state_dict(model.state_dict())
    assert torch.equal(copy.bonus(batch), model.bonus(batch))
    assert torch.equal(copy.normalized_bonus(batch), model.normalized_bonus(batch))
    model.update(batch), copy.update(batch)  # the optimiser state came along too
    assert torch.equal(copy.bonus(batch), model.bonus(batch))


def test_sb3_wrapper_state_dict_round_trip(tmp_path):
    def wrapper(seed):
        venv = make_vec_env("LampReachTarget-v0", n_envs=1, env_kwargs={"image_size": 36})
        return RNDRewardWrapper(venv, learning_rate=1e-3, seed=seed)

    venv, copy = wrapper(0), wrapper(1)
    obs = venv.reset()
    for _ in range(2):
        obs, *_ = venv.step(np.zeros((1, 4), np.float32))
    torch.save(venv.state_dict(), tmp_path / "rnd.pt")
    copy.load_state_dict(torch.load(tmp_path / "rnd.pt", weights_only=True))
    assert np.array_equal(copy.bonus(obs), venv.bonus(obs))
    assert copy.steps == 2
    np.testing.assert_array_equal(copy.rnd.obs_rms.var, venv.rnd.obs_rms.var)
    assert copy.rnd.bonus_norm.mag == venv.rnd.bonus_norm.mag != 1.0

