"""The default precision: bf16 only where the device computes in bf16 natively."""

from __future__ import annotations

import pytest

from lamp_rewards import bf16_pays, describe_bf16, load_reward_model
from lamp_rewards.models import precision
from lamp_rewards.models.precision import cpu_flags, native_bf16, parse_cpu_flags

BASE = "fpu sse sse2 ssse3 sse4_1 sse4_2 avx f16c fma avx2 bmi2"
CPUS = {
    "AVX2 (e.g. EPYC Rome, Haswell-Skylake client)": (BASE, False),
    "AVX-512 without BF16 (e.g. Skylake / Cascade Lake Xeon)": (
        f"{BASE} avx512f avx512dq avx512cd avx512bw avx512vl avx512_vnni",
        False,
    ),
    "AVX512-BF16 (e.g. Cooper Lake, Zen 4)": (
        f"{BASE} avx512f avx512bw avx512vl avx512_vnni avx512_bf16",
        True,
    ),
    "AMX (e.g. Sapphire Rapids)": (
        f"{BASE} avx512f avx512bw avx512vl avx512_bf16 amx_bf16 amx_tile amx_int8",
        True,
    ),
    "AMX-BF16 alone": (f"{BASE} amx_tile amx_bf16", True),
}


@pytest.mark.parametrize("cpu", sorted(CPUS))
def test_the_cpu_decision_follows_the_native_bf16_flags(cpu: str) -> None:
    flags, native = CPUS[cpu]
    cpuinfo = f"processor\t: 0\nmodel name\t: some cpu\nflags\t\t: {flags}\nbugs\t\t: x\n\n"
    assert parse_cpu_flags(cpuinfo) == frozenset(flags.split())
    assert native_bf16("cpu", parse_cpu_flags(cpuinfo)) is native


def test_other_devices_and_unreadable_flags() -> None:
    assert native_bf16("cuda", (), cuda_bf16=True) is True
    assert native_bf16("cuda", ("avx512_bf16",), cuda_bf16=False) is False
    assert native_bf16("mps", ("avx512_bf16", "amx_bf16")) is False
    assert parse_cpu_flags("Features\t: fp asimd bf16\n") == frozenset()  # Arm: fp32
    assert native_bf16("cpu", parse_cpu_flags("")) is False


def test_this_machine_follows_its_own_flags(monkeypatch: pytest.MonkeyPatch) -> None:
    expected = native_bf16("cpu", cpu_flags())
    assert bf16_pays("cpu") is expected
    choice = "bf16" if expected else "fp32"
    assert describe_bf16("cpu").startswith(f"default precision on cpu: {choice} (")
    monkeypatch.setattr(precision, "CPUINFO", precision.Path("/nonexistent/cpuinfo"))
    precision.cpu_flags.cache_clear()
    try:
        assert cpu_flags() == frozenset()
    finally:
        precision.cpu_flags.cache_clear()


def test_the_default_model_uses_what_the_decision_names() -> None:
    model = load_reward_model("builtin", device="cpu")
    assert model.bf16 is native_bf16("cpu", cpu_flags())
    assert load_reward_model("builtin", device="cpu", bf16=True).bf16 is True  # forced
