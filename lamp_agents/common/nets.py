"""Building blocks shared by the PyTorch agents: MLPs, the paper's optimiser recipe, symlog,
and the running normalisers that keep rewards on a fixed scale.

Every optimiser in the paper's tables is "Adam, eps 1e-5, gradient clip 100, weight decay 1e-6
(on kernels only), optional linear warmup"; :class:`Optimizer` is exactly that, so a module's
training step reads ``metrics = opt.step(loss)``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import torch
from torch import nn
from torch.utils.checkpoint import checkpoint

from lamp_agents.common.settings import check_finite


def mlp(
    in_dim: int,
    layers: Sequence[int],
    out_dim: int | None = None,
    activation: type[nn.Module] = nn.ELU,
) -> nn.Sequential:
    """Dense layers ``layers`` with ``activation`` after each, then an optional linear output."""
    modules: list[nn.Module] = []
    for width in layers:
        modules += [nn.Linear(in_dim, width), activation()]
        in_dim = width
    if out_dim is not None:
        modules.append(nn.Linear(in_dim, out_dim))
    return nn.Sequential(*modules)


def symlog(x: torch.Tensor) -> torch.Tensor:
    """``sign(x) log(1 + |x|)``: squashes large targets so one loss scale fits every reward."""
    return torch.sign(x) * torch.log1p(x.abs())


def symexp(x: torch.Tensor) -> torch.Tensor:
    """The inverse of :func:`symlog`."""
    return torch.sign(x) * torch.expm1(x.abs())


@dataclass(frozen=True)
class OptimizerConfig:
    """One row of the paper's optimisation tables."""

    lr: float = 3e-4
    eps: float = 1e-5
    clip: float = 100.0
    weight_decay: float = 1e-6
    warmup: int = 0  # linear learning-rate warmup, in updates

    def __post_init__(self) -> None:
        check_finite(self)
        if not (self.lr > 0 and self.eps > 0 and self.clip > 0):
            raise ValueError(f"lr, eps and clip must be positive, got {self}")
        if self.weight_decay < 0 or self.warmup < 0:
            raise ValueError(f"weight_decay and warmup must be >= 0, got {self}")


class Optimizer:
    """Adam with the paper's epsilon, global-norm clipping, decoupled weight decay on weight
    matrices and kernels only (not biases or norms: "Weight Decay Pattern: kernel"), and warmup.

    ``fused`` uses PyTorch's fused Adam kernels (GPU only); it is chosen automatically.
    """

    def __init__(self, params: Iterable[nn.Parameter], config: OptimizerConfig, name: str = ""):
        params = [p for p in params if p.requires_grad]
        if not params:
            raise ValueError(f"optimizer {name!r} got no trainable parameters")
        self.name = name
        self.config = config
        self.params = params
        decay = [p for p in params if p.ndim >= 2]
        no_decay = [p for p in params if p.ndim < 2]
        fused = all(p.is_cuda for p in params)
        self.opt = torch.optim.AdamW(
            [
                {"params": decay, "weight_decay": config.weight_decay},
                {"params": no_decay, "weight_decay": 0.0},
            ],
            lr=config.lr,
            eps=config.eps,
            fused=fused or None,
        )
        self.updates = 0

    def step(self, loss: torch.Tensor) -> dict[str, float]:
        """Back-propagate ``loss``, clip, apply one update; returns the loss and gradient norm."""
        self.opt.zero_grad(set_to_none=True)
        self.backward(loss)
        return {f"{self.name}_loss": loss.item()} | self.apply()

    def backward(self, loss: torch.Tensor) -> None:
        """Accumulate the gradients of ``loss`` (of one micro-batch) for the next :meth:`apply`."""
        if not torch.isfinite(loss):
            raise FloatingPointError(f"{self.name} loss is {loss.item()}")
        loss.backward()

    def apply(self) -> dict[str, float]:
        """Clip the accumulated gradients, apply one update and clear them; returns the norm."""
        grad_norm = nn.utils.clip_grad_norm_(self.params, self.config.clip)
        if self.config.warmup:
            scale = min(1.0, (self.updates + 1) / self.config.warmup)
            for group in self.opt.param_groups:
                group["lr"] = self.config.lr * scale
        self.opt.step()
        self.opt.zero_grad(set_to_none=True)
        self.updates += 1
        return {f"{self.name}_grad_norm": grad_norm.item()}

    def state_dict(self) -> dict:
        return {"adam": self.opt.state_dict(), "updates": self.updates}

    def load_state_dict(self, state: dict) -> None:
        self.opt.load_state_dict(state["adam"])
        self.updates = int(state["updates"])


def chunk_slices(x: torch.Tensor, chunk: int) -> list[slice]:
    """Consecutive slices of at most ``chunk`` rows covering ``x``'s rows: the micro-batches of
    an accumulated gradient. One slice if ``chunk`` is 0 or ``x`` is not on a CPU (see
    :func:`chunked` for why)."""
    rows = len(x)
    chunk = chunk if chunk and x.device.type == "cpu" else rows
    return [slice(start, min(start + chunk, rows)) for start in range(0, rows, chunk)]


def chunked(
    fn: Callable[..., torch.Tensor | tuple[torch.Tensor, ...]],
    *inputs: torch.Tensor,
    chunk: int,
    dim: int = 0,
) -> torch.Tensor | tuple[torch.Tensor, ...]:
    """``fn(*inputs)`` computed ``chunk`` slices (along ``dim``) at a time and concatenated
    along ``dim`` (each output when ``fn`` returns a tuple). The slices must be independent:
    ``fn`` acts on each alone. ``chunk`` 0, or inputs not on a CPU, call ``fn`` once.

    Why: on a CPU every tensor over glibc's mmap threshold (at most 32 MiB) is fresh memory from
    the kernel, and faulting its pages in costs more than the arithmetic of an element-wise op
    over it; a chunk's temporaries stay small and are recycled. Under autograd each chunk is
    checkpointed (its activations recomputed in the backward pass, one chunk at a time), so the
    backward's temporaries are chunk-sized too, for the price of one more forward. (A GPU's
    caching allocator recycles memory anyway.)
    """
    if not chunk or inputs[0].shape[dim] <= chunk or inputs[0].device.type != "cpu":
        return fn(*inputs)
    # split(), not slicing: ONE backward node that concatenates the chunks' gradients (a
    # slice's backward would write its chunk into a zero tensor of the whole input's size)
    pieces = zip(*(x.split(chunk, dim) for x in inputs), strict=True)
    if torch.is_grad_enabled():
        outputs = [checkpoint(fn, *args, use_reentrant=False) for args in pieces]
    else:
        outputs = [fn(*args) for args in pieces]
    if isinstance(outputs[0], tuple):
        return tuple(torch.cat(parts, dim) for parts in zip(*outputs, strict=True))
    return torch.cat(outputs, dim)


@contextmanager
def frozen(*modules: nn.Module | None) -> Iterator[None]:
    """No weight gradients into ``modules`` (``None`` skipped) while a loss flows *through*
    them, e.g. the actor's loss through the world model; each parameter's own
    ``requires_grad`` comes back afterwards (a frozen RND target stays frozen)."""
    params = [p for module in modules if module is not None for p in module.parameters()]
    flags = [p.requires_grad for p in params]
    for p in params:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p, flag in zip(params, flags, strict=True):
            p.requires_grad_(flag)


class StreamNorm(nn.Module):
    """Divides values by a running mean of their magnitude (DreamerV2's ``StreamNorm``).

    ``mag <- momentum * mag + (1 - momentum) * mean|x|``; ``x -> scale * x / (mag + eps)``.
    The paper normalises the actor's reward this way (momentum 0.99) and Plan2Explore's
    intrinsic reward with momentum 1.0, which keeps ``mag`` at its initial 1 (no-op).
    """

    def __init__(self, momentum: float = 0.99, scale: float = 1.0, eps: float = 1e-8):
        super().__init__()
        self.momentum, self.scale, self.eps = momentum, scale, eps
        self.register_buffer("mag", torch.ones(()))

    def forward(self, x: torch.Tensor, update: bool = True) -> torch.Tensor:
        if update and self.training:
            with torch.no_grad():
                batch_mag = x.detach().abs().mean()
                self.mag.copy_(self.momentum * self.mag + (1 - self.momentum) * batch_mag)
        return self.scale * x / (self.mag + self.eps)


__all__ = [
    "Optimizer",
    "OptimizerConfig",
    "StreamNorm",
    "chunk_slices",
    "chunked",
    "frozen",
    "mlp",
    "symexp",
    "symlog",
]
