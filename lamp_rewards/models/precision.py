"""Which precision a device computes in by default: bf16 only where its arithmetic is native.

oneDNN *supports* bf16 on every AVX-512 CPU, but without the AVX512-BF16 or AMX instructions it
emulates it, slower than fp32. So the decision reads what the CPU has, not what oneDNN offers:

- a CUDA GPU: bf16 where torch says the GPU has it (``torch.cuda.is_bf16_supported()``);
- a CPU: bf16 where its flags (``/proc/cpuinfo`` on Linux) name ``avx512_bf16`` or
  ``amx_bf16``; fp32 on every other CPU, and on systems whose flags cannot be read (macOS,
  Windows, Arm Linux), so such a CPU runs fp32 unless ``bf16=True`` asks for bf16;
- any other device (``mps``, ...): fp32.

:func:`native_bf16` is the decision as a pure function of a device type and a CPU's flags;
:func:`bf16_pays` applies it to this machine.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable
from pathlib import Path

import torch

# x86 instructions that compute in bf16 natively: AVX512-BF16 (Cooper Lake, Zen 4 and later),
# AMX's bf16 tile multiply (Sapphire Rapids and later).
NATIVE_BF16_CPU_FLAGS = frozenset({"avx512_bf16", "amx_bf16"})
CPUINFO = Path("/proc/cpuinfo")


def parse_cpu_flags(cpuinfo: str) -> frozenset[str]:
    """The flags of a ``/proc/cpuinfo`` text (its first ``flags`` line; empty if none)."""
    for line in cpuinfo.splitlines():
        key, sep, value = line.partition(":")
        if sep and key.strip() == "flags":
            return frozenset(value.split())
    return frozenset()


@functools.cache
def cpu_flags() -> frozenset[str]:
    """This machine's CPU flags; empty where ``/proc/cpuinfo`` is absent or unreadable."""
    try:
        return parse_cpu_flags(CPUINFO.read_text())
    except OSError:
        return frozenset()


def native_bf16(device_type: str, flags: Iterable[str] = (), cuda_bf16: bool = True) -> bool:
    """Whether a device computes in bf16 natively: ``cuda`` if ``cuda_bf16`` (the GPU has bf16),
    ``cpu`` if its ``flags`` include AVX512-BF16 or AMX-BF16, nothing else."""
    if device_type == "cuda":
        return cuda_bf16
    if device_type == "cpu":
        return not NATIVE_BF16_CPU_FLAGS.isdisjoint(flags)
    return False


def _cuda_bf16() -> bool:
    return torch.cuda.is_available() and torch.cuda.is_bf16_supported()


@functools.cache
def _bf16_pays(device_type: str) -> bool:
    flags = cpu_flags() if device_type == "cpu" else ()
    return native_bf16(device_type, flags, device_type == "cuda" and _cuda_bf16())


def bf16_pays(device: torch.device | str) -> bool:
    """Whether bf16 autocast speeds ``device`` up (:func:`native_bf16` on this machine): a
    ``bf16=None`` ("where it pays") model or agent runs bf16 there, fp32 elsewhere."""
    return _bf16_pays(torch.device(device).type)


def describe_bf16(device: torch.device | str) -> str:
    """One line for benchmarks: the decision for ``device`` and what it rests on."""
    kind = torch.device(device).type
    choice = "bf16" if bf16_pays(device) else "fp32"
    if kind == "cpu":
        found = ", ".join(sorted(NATIVE_BF16_CPU_FLAGS & cpu_flags()))
        wanted = " or ".join(sorted(NATIVE_BF16_CPU_FLAGS))
        reason = f"CPU flags {found}" if found else f"no {wanted} in the CPU's flags"
    elif kind == "cuda":
        reason = "the GPU has bf16" if bf16_pays(device) else "no CUDA GPU with bf16"
    else:
        reason = f"no native bf16 rule for {kind}"
    return f"default precision on {device}: {choice} ({reason})"


__all__ = [
    "NATIVE_BF16_CPU_FLAGS",
    "bf16_pays",
    "cpu_flags",
    "describe_bf16",
    "native_bf16",
    "parse_cpu_flags",
]
