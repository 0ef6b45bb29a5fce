"""Torch device names, checked once where a user gives them (``--device``, ``device=``), so a
typo, a missing GPU or a device kind this torch build lacks fails before any run starts rather
than inside a worker."""

from __future__ import annotations

# The device kinds lamp's agents run on; torch knows more (xpu, meta, hpu, ...).
DEVICE_TYPES = ("cpu", "cuda", "mps")


def check_device(name: str, on_this_machine: bool = True) -> str:
    """``name`` if it is a torch device lamp runs on (``cpu``, ``cuda``, ``cuda:1``, ``mps``)
    and, when ``on_this_machine``, one this machine and its torch build have; else a
    ValueError saying why."""
    import torch

    try:
        device = torch.device(name)
    except RuntimeError:
        raise ValueError(f"{name!r} is not a torch device (cpu, cuda, cuda:1, ...)") from None
    if device.type not in DEVICE_TYPES:
        raise ValueError(f"{name}: lamp runs on {', '.join(DEVICE_TYPES)} devices only")
    if not on_this_machine:
        return name
    build = f"this torch build ({torch.__version__})"
    if device.type == "cuda":
        if not torch.backends.cuda.is_built():
            raise ValueError(f"{name}: {build} has no CUDA support")
        count = torch.cuda.device_count()
        if count == 0 or (device.index or 0) >= count:
            raise ValueError(f"{name}: this machine has {count} CUDA device(s)")
    if device.type == "mps" and not torch.backends.mps.is_available():
        lacks = "this machine has no MPS device" if torch.backends.mps.is_built() else None
        raise ValueError(f"{name}: {lacks or build + ' has no MPS support (Apple GPUs)'}")
    return name


def is_cuda(name: str) -> bool:
    return name.split(":")[0] == "cuda"


__all__ = ["DEVICE_TYPES", "check_device", "is_cuda"]
