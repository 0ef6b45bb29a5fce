"""The shared building blocks: chunked computation and accumulated optimiser steps give the
numbers of the one-piece versions."""

import pytest
import torch
from torch import nn

from lamp_agents.common.nets import Optimizer, OptimizerConfig, chunk_slices, chunked, mlp


def _two_heads(net: nn.Module):
    def fn(x, y):
        out = net(x)
        return out.sum(-1), out * y

    return fn


@pytest.mark.parametrize("dim", [0, 1])
def test_chunked_gives_the_same_outputs_and_gradients(dim):
    torch.manual_seed(0)
    net = mlp(5, [8], 3)
    x = torch.randn(4, 10, 5, requires_grad=True)
    y = torch.randn(4, 10, 3)
    want = _two_heads(net)(x, y)
    (want[0].square().sum() + want[1].sum()).backward()
    want_grads = [x.grad.clone()] + [p.grad.clone() for p in net.parameters()]
    x.grad = None
    net.zero_grad()
    got = chunked(_two_heads(net), x, y, chunk=3, dim=dim)
    (got[0].square().sum() + got[1].sum()).backward()
    got_grads = [x.grad] + [p.grad for p in net.parameters()]
    for w, g in zip(want, got, strict=True):
        assert torch.allclose(w, g, atol=1e-6)
    for w, g in zip(want_grads, got_grads, strict=True):
        assert torch.allclose(w, g, atol=1e-5)


def test_chunked_without_gradients_and_in_one_piece():
    net = mlp(5, [8], 3)
    x = torch.randn(7, 5)
    with torch.no_grad():
        assert torch.allclose(chunked(net, x, chunk=2), net(x), atol=1e-6)
    calls = []
    chunked(lambda t: calls.append(len(t)) or t, x, chunk=0)
    chunked(lambda t: calls.append(len(t)) or t, x, chunk=3)
    assert calls == [7, 3, 3, 1]
    assert chunk_slices(x, 3) == [slice(0, 3), slice(3, 6), slice(6, 7)]
    assert chunk_slices(x, 0) == [slice(0, 7)]


def test_accumulated_micro_batches_make_the_one_piece_step():
    torch.manual_seed(0)
    nets = [mlp(4, [6], 1) for _ in range(2)]
    nets[1].load_state_dict(nets[0].state_dict())
    opts = [Optimizer(net.parameters(), OptimizerConfig(lr=1e-2), "net") for net in nets]
    x, target = torch.randn(10, 4), torch.randn(10, 1)
    metrics = opts[0].step((nets[0](x) - target).pow(2).mean())
    for part in chunk_slices(x, 4):
        weight = (part.stop - part.start) / 10
        opts[1].backward(weight * (nets[1](x[part]) - target[part]).pow(2).mean())
    accumulated = opts[1].apply()
    assert accumulated["net_grad_norm"] == pytest.approx(metrics["net_grad_norm"], rel=1e-5)
    for a, b in zip(nets[0].parameters(), nets[1].parameters(), strict=True):
        assert torch.allclose(a, b, atol=1e-6)
        assert b.grad is None  # apply() clears what it used
    with pytest.raises(FloatingPointError, match="net loss is nan"):
        opts[1].backward(torch.tensor(float("nan")))
