"""Seconds per full MWM update, replay bytes per transition, peak memory of a small run.

    python benchmarks/agent_speed.py                  # paper and small presets
    python benchmarks/agent_speed.py --presets small  # quicker
    python benchmarks/agent_speed.py --device cuda    # on a GPU
    python benchmarks/agent_speed.py --device cuda --compile   # also the torch.compile'd path

A full update is what the loop does every ``train_every`` env steps: one MAE step on
``mae_batch x mae_length`` frames (none with ``encoder`` other than ``mae``, as in the
``small-features`` preset, whose world model sees the frozen frame tower's features), then
world model + Plan2Explore + imagination + actor-critic on ``batch x length`` sequences (random
data of the env's shapes: the cost does not depend on the values). Two paths are timed in the
same run, on the same weights' shapes:

- straightforward: fp32, the Plan2Explore ensemble as a Python loop over its members, every
  batch in one piece;
- package: bf16 autocast where the device has native bf16 (AVX512-BF16 / AMX CPUs, GPUs; an AVX2
  CPU emulates it, slower than fp32, so there it stays fp32), the ensemble as one batched
  matmul per layer, and (``paper`` preset) big batches in chunks that keep temporaries small
  (``frame_chunk``, ``imag_chunk``: on a CPU, fresh GB-sized tensors cost more in page faults
  than in arithmetic).

To say how far any same-computation speed-up can go on the device, it also counts the update's
floating-point operations (``torch.utils.flop_counter``) and times large square matmuls
(1024 to 4096, in the dtype of the package path), which run nearer the device's peak than any
of the update's small ones: the update can take no less than its FLOPs at that rate, so
``straightforward / floor`` bounds what a path that does the same computation can gain.

It also prints the replay buffer's bytes per stored transition against the raw bytes of one
observation (two 64x64 RGB views, 10-D proprio, 384-D instruction embedding), measured on
episodes recorded from LampPretrain-v0, and the peak resident memory of a short ``small``
pretraining run in a fresh process.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time

import numpy as np
import torch

from lamp_agents.mwm.agent import MWMAgent
from lamp_agents.mwm.config import MWMConfig, get_config
from lamp_agents.mwm.envs import lamp_spaces
from lamp_rewards import bf16_pays, describe_bf16

LANG_DIM = 384  # the built-in model's instruction embedding


def random_batch(config: MWMConfig, batch: int, length: int, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    size = config.image_size
    data = {
        key: rng.integers(0, 256, (batch, length, size, size, 3), dtype=np.uint8)
        for key in config.camera_keys
    }
    data["state"] = rng.normal(size=(batch, length, 10)).astype(np.float32)
    data["lang_embedding"] = rng.normal(size=(batch, length, LANG_DIM)).astype(np.float32)
    data["action"] = rng.uniform(-1, 1, (batch, length, 4)).astype(np.float32)
    data["vlm_reward"] = rng.normal(size=(batch, length)).astype(np.float32)
    data["reward"] = data["vlm_reward"]
    data["is_first"] = np.zeros((batch, length), bool)
    data["is_first"][:, 0] = True
    data["is_terminal"] = np.zeros((batch, length), bool)
    return data


def agent_and_batches(config: MWMConfig, device: str) -> tuple[MWMAgent, dict, dict]:
    """A fresh agent (seed 0) and one MAE batch and one sequence batch of random data."""
    torch.manual_seed(0)
    agent = MWMAgent(config, *lamp_spaces(config, LANG_DIM), device=device)
    mae_batch = random_batch(config, config.mae_batch, config.mae_length, 0)
    return agent, mae_batch, random_batch(config, config.batch, config.length, 1)


def synchronize(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def seconds_per_update(config: MWMConfig, device: str, repeats: int) -> tuple[float, float]:
    """Best-of-``repeats`` wall time of one full update after one warm-up update, and the
    warm-up's own time (with ``compile``, the compilation)."""
    agent, mae_batch, batch = agent_and_batches(config, device)
    times = []
    for _ in range(repeats + 1):
        synchronize(device)
        start = time.perf_counter()
        if agent.mae is not None:
            agent.train_mae(mae_batch)
        agent.train_step(batch)
        synchronize(device)
        times.append(time.perf_counter() - start)
    return min(times[1:]), times[0]


def update_gflop(config: MWMConfig, device: str) -> float:
    """Floating-point operations of one full update (matmuls, convolutions, attention), in G."""
    from torch.utils.flop_counter import FlopCounterMode

    agent, mae_batch, batch = agent_and_batches(config, device)
    counter = FlopCounterMode(display=False)
    with counter:
        if agent.mae is not None:
            agent.train_mae(mae_batch)
        agent.train_step(batch)
    return counter.get_total_flops() / 1e9


def matmul_gflops(device: str, bf16: bool, repeats: int = 5) -> float:
    """The device's best rate on large square matmuls (1024 to 4096, best of ``repeats`` each):
    a rate no update can beat."""
    dtype = torch.bfloat16 if bf16 else torch.float32
    best = 0.0
    for size in (1024, 2048, 4096):
        a = torch.randn(size, size, device=device, dtype=dtype)
        b = torch.randn(size, size, device=device, dtype=dtype)
        for _ in range(repeats + 1):
            synchronize(device)
            start = time.perf_counter()
            a @ b
            synchronize(device)
            best = max(best, 2 * size**3 / (time.perf_counter() - start) / 1e9)
    return best


def replay_bytes_ratio(episodes: int = 2) -> tuple[float, int]:
    """Replay bytes per stored transition / raw bytes of one observation (real episodes)."""
    import gymnasium as gym

    from lamp_agents.mwm.replay import EpisodeRecorder, Replay
    from lamp_rewards import InstructionWrapper, load_reward_model

    env = InstructionWrapper(gym.make("lamp_envs:LampPretrain-v0"), load_reward_model())
    replay, recorder = Replay(None), EpisodeRecorder()
    raw = 0
    for seed in range(episodes):
        obs, info = env.reset(seed=seed)
        raw = sum(np.asarray(v).nbytes for v in obs.values())
        recorder.reset(obs, info)
        episode = None
        while episode is None:
            action = env.action_space.sample()
            obs, reward, terminated, truncated, info = env.step(action)
            episode = recorder.step(action, obs, reward, terminated, truncated, info)
        replay.add(episode)
    env.close()
    return replay.bytes_per_step() / raw, raw


# VmHWM, not ru_maxrss: Linux carries ru_maxrss over exec from the (big) parent process.
PEAK_SCRIPT = """
import sys, torch
torch.set_num_threads(1)
from lamp_agents.mwm.config import get_config
from lamp_agents.mwm.train import pretrain
pretrain(get_config("small"), sys.argv[1], steps=int(sys.argv[2]), progress=False)
status = open("/proc/self/status").read().split("VmHWM:")[1]
print(int(status.split()[0]))
"""


def peak_memory_mib(steps: int) -> float:
    """Peak resident memory of a fresh process pretraining ``small`` for ``steps`` env steps."""
    with tempfile.TemporaryDirectory() as logdir:
        out = subprocess.run(
            [sys.executable, "-c", PEAK_SCRIPT, logdir, str(steps)],
            capture_output=True, text=True, check=True,
        )
    return int(out.stdout.split()[-1]) / 1024


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--presets", nargs="+", default=["paper", "small", "small-features"])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument("--peak-steps", type=int, default=1500, help="0 skips the memory run")
    parser.add_argument(
        "--compile", action="store_true", help="also the package path with compile=True"
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(
        f"device {args.device}, {args.threads} torch threads, best of {args.repeats}, CPU "
        f"capability {torch.backends.cpu.get_cpu_capability()}; package path's "
        f"{describe_bf16(args.device)}"
    )
    peak = matmul_gflops(args.device, bf16_pays(args.device))
    print(f"matmul peak {peak:.0f} GFLOP/s (square, 1024-4096, the package path's dtype)")
    for name in args.presets:
        naive = get_config(
            name, bf16=False, vectorized_ensemble=False, frame_chunk=0, imag_chunk=0
        )
        fast = get_config(name, vectorized_ensemble=True)  # bf16 where native
        t_naive, _ = seconds_per_update(naive, args.device, args.repeats)
        t_fast, _ = seconds_per_update(fast, args.device, args.repeats)
        print(
            f"{name:>6}: straightforward {t_naive:7.2f} s/update | package {t_fast:7.2f} s/update"
            f" ({1 / t_fast:.2f} updates/s) | speed-up {t_naive / t_fast:.2f}x"
        )
        gflop = update_gflop(fast, args.device)
        floor = gflop / peak
        print(
            f"{name:>6}: {gflop:.1f} GFLOP/update; at the matmul peak >= {floor:.2f} "
            f"s/update, so no same-computation path beats {t_naive / floor:.1f}x; the package "
            f"path runs at {floor / t_fast:.0%} of the peak"
        )
        if args.compile:
            compiled = get_config(name, vectorized_ensemble=True, compile=True)
            t_compiled, first = seconds_per_update(compiled, args.device, args.repeats)
            print(
                f"{name:>6}: compiled {t_compiled:7.2f} s/update ({1 / t_compiled:.2f} updates/s)"
                f" | speed-up {t_naive / t_compiled:.2f}x | first update {first:.0f} s"
            )
    ratio, raw = replay_bytes_ratio()
    print(f"replay: {ratio:.3f}x the raw bytes of one observation ({raw} B) per transition")
    if args.peak_steps:
        mib = peak_memory_mib(args.peak_steps)
        print(f"peak memory of a small pretraining run ({args.peak_steps} steps): {mib:.0f} MiB")


if __name__ == "__main__":
    main()
