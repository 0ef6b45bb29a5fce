"""Torch device names, checked once where a user gives them (``--device``, ``device=``), so a
typo or a missing GPU fails before any run starts rather than inside a worker."""

from __future__ import annotations


def check_device(name: str, on_this_machine: bool = True) -> str:
    """``name`` if it is a torch device (``cpu``, ``cuda``, ``cuda:1``, ...) and, when
    ``on_this_machine``, one this machine has; else a ValueError saying why."""
    import torch

    try:
        device = torch.device(name)
    except RuntimeError:
        raise ValueError(f"{name!r} is not a torch device (cpu, cuda, cuda:1, ...)") from None
    if device.type == "cuda" and on_this_machine:
        count = torch.cuda.device_count()
        if count == 0 or (device.index or 0) >= count:
            raise ValueError(f"{name}: this machine has {count} CUDA device(s)")
    return name


def is_cuda(name: str) -> bool:
    return name.split(":")[0] == "cuda"


__all__ = ["check_device", "is_cuda"]
