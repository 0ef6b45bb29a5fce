"""The package's one running mean and variance, for every stream it standardises: VLM scores per
instruction, RND's pixels, ensemble disagreement.

Batches are folded in with Chan et al.'s parallel combination, so a batch of one is Welford's
update and any split of a stream gives the statistics of the whole. Float64 throughout.
"""

from __future__ import annotations

import numpy as np
import torch
from numpy.typing import ArrayLike


class RunningMeanStd:
    """Mean and population variance of every sample folded in so far, per element of ``shape``.

    Before the first sample the mean is 0 and the variance 1. ``prior_count`` weighs that prior
    like so many samples (stable-baselines3 uses 1e-4): then the variance of a stream's first
    sample is a small positive number rather than 0, for streams divided by their std.
    """

    def __init__(self, shape: tuple[int, ...] = (), prior_count: float = 0.0) -> None:
        if prior_count < 0:
            raise ValueError(f"prior_count must be >= 0, got {prior_count}")
        self.mean = np.zeros(shape, np.float64)
        self.var = np.ones(shape, np.float64)
        self.count: float = prior_count

    @property
    def shape(self) -> tuple[int, ...]:
        return self.mean.shape

    def update(self, batch: ArrayLike | torch.Tensor) -> None:
        """Fold in ``batch`` ``[..., *shape]``: every leading index is one sample."""
        if isinstance(batch, torch.Tensor):
            batch = batch.detach().cpu().double().numpy()
        x = np.asarray(batch, np.float64).reshape(-1, *self.shape)
        if len(x):
            self.update_from_moments(x.mean(axis=0), x.var(axis=0), len(x))

    def update_from_moments(self, batch_mean: ArrayLike, batch_var: ArrayLike, n: int) -> None:
        """Fold in a batch of ``n`` samples given its mean and population variance (computed
        where the batch lives, e.g. on a GPU, so only ``shape``-sized moments move)."""
        batch_mean = np.array(batch_mean, np.float64).reshape(self.shape)
        batch_var = np.array(batch_var, np.float64).reshape(self.shape)
        if self.count == 0:
            self.mean, self.var, self.count = batch_mean, batch_var, n
            return
        total = self.count + n
        delta = batch_mean - self.mean
        m2 = self.var * self.count + batch_var * n + delta**2 * self.count * n / total
        self.mean = self.mean + delta * n / total
        self.var = m2 / total
        self.count = total

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(self.var)

    def state_dict(self) -> dict[str, torch.Tensor | float]:
        """Tensors and a float, so ``torch.load(..., weights_only=True)`` reads a checkpoint."""
        return {
            "mean": torch.from_numpy(np.array(self.mean)),
            "var": torch.from_numpy(np.array(self.var)),
            "count": float(self.count),
        }

    def load_state_dict(self, state: dict[str, torch.Tensor | float]) -> None:
        mean = np.asarray(state["mean"], np.float64)
        if mean.shape != self.shape:
            raise ValueError(f"running statistics of shape {mean.shape}, expected {self.shape}")
        self.mean, self.var = mean.copy(), np.asarray(state["var"], np.float64).copy()
        self.count = float(state["count"])


__all__ = ["RunningMeanStd"]
