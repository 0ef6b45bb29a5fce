"""Seconds per full MWM update, on the MAE and on the frozen frame tower's features; the
fraction of the machine's matmul peak each reaches; what the tower's pass costs of it.

    python benchmarks/agent_speed.py                   # small, small-features: ~2 min on 1 core
    python benchmarks/agent_speed.py --repeats 10      # more updates per path
    python benchmarks/agent_speed.py --presets paper paper:encoder=builtin --threads 2
    python benchmarks/agent_speed.py --straightforward --replay --peak-steps 1500   # all of it
    python benchmarks/agent_speed.py --device cuda --straightforward --compile      # on a GPU

A full update is what the loop does every ``train_every`` env steps: one MAE step on
``mae_batch x mae_length`` frames (none with ``encoder`` other than ``mae``), then world model +
Plan2Explore + imagination + actor-critic on ``batch x length`` sequences (random data of the
env's shapes: the cost does not depend on the values). The paths (``--presets``, each a preset
name with optional ``:field=value,...`` overrides) are timed round-robin, one update of each in
turn, so that a busy machine slows them alike. The defaults compare, at the same RSSM:

- ``small``: the MAE path (the MAE step, the frozen MAE's token pass, the rest);
- ``small-features``: the preset of the feature path (the built-in reward model's frozen frame
  tower gives one token per view; its token read-out is wider, ``wm_token_readout=32``);
- ``small:encoder=builtin``: ``small`` with only the encoder changed.

For each path it prints the update's floating-point operations (``torch.utils.flop_counter``:
matmuls, convolutions, attention), seconds per update (best and median), the FLOP rate as a
fraction of the matmul peak measured in the same run (large square fp32 matmuls, 1024 to 4096,
on the run's threads, before and after the updates, the best of them; with bf16 autocast, bf16
ones too), and the split of the update: the MAE step, the token pass inside the world-model
step (on the feature path that is the frozen tower's forward over the batch's frames, which
caching tower features in the replay would save; on the MAE path the frozen MAE's forward, which
cannot be cached since the MAE trains), and the rest.

Flags add the older figures: ``--straightforward`` also times the straightforward path (fp32,
the Plan2Explore ensemble as a Python loop, every batch in one piece) against the package's
(bf16 autocast where native, the ensemble as one batched matmul per layer, at the paper's size
``frame_chunk`` / ``imag_chunk`` chunks); ``--compile`` the ``torch.compile``'d package path;
``--replay`` the replay buffer's bytes per stored transition against the raw bytes of one
observation (episodes of LampPretrain-v0); ``--peak-steps N`` the peak resident memory of an
N-step ``small`` pretraining in a fresh process.
"""

from __future__ import annotations

import argparse
import datetime
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from lamp_agents.common.settings import parse_assignments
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


CPU_FLAGS_SHOWN = ("avx2", "avx512f", "avx512_bf16", "amx_bf16", "amx_tile", "amx_int8")


def describe_cpu() -> str:
    """The CPU's model name, which of the flags that set its matmul peak it has, its cores."""
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return f"CPU unknown (no /proc/cpuinfo), {os.cpu_count()} logical cores"
    model, flags = "unknown", set()
    for line in info.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "model name" and model == "unknown":
            model = value.strip()
        elif key.strip() == "flags" and not flags:
            flags = set(value.split())
    has = [f for f in CPU_FLAGS_SHOWN if f in flags]
    lacks = [f for f in CPU_FLAGS_SHOWN if f not in flags]
    return (
        f"CPU {model!r}, {os.cpu_count()} logical cores; flags: has {', '.join(has) or 'none'}"
        f"; lacks {', '.join(lacks) or 'none'}"
    )


def commit() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True,
            cwd=Path(__file__).parent,
        )  # fmt: skip
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
            text=True, cwd=Path(__file__).parent,
        ).stdout.strip()  # fmt: skip
        return out.stdout.strip() + (" (with uncommitted changes)" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def parse_spec(spec: str, **defaults) -> MWMConfig:
    """``preset[:field=value,...]`` -> the config (``defaults`` first, the spec's fields win)."""
    name, _, rest = spec.partition(":")
    overrides = parse_assignments(MWMConfig, [a for a in rest.split(",") if a])
    return get_config(name, **(defaults | overrides))


@dataclass
class TimedPath:
    """One timed path: its agent, its two batches and the times of its updates."""

    label: str
    config: MWMConfig
    device: str
    agent: MWMAgent = field(init=False)
    mae_batch: dict = field(init=False)
    batch: dict = field(init=False)
    totals: list[float] = field(default_factory=list)
    mae: list[float] = field(default_factory=list)
    tokens: list[float] = field(default_factory=list)
    token_shape: tuple[int, ...] = ()  # one frame's tokens: (tokens, width)

    def __post_init__(self) -> None:
        self.agent, self.mae_batch, self.batch = agent_and_batches(self.config, self.device)
        original = self.agent.tokens

        def timed_tokens(images: torch.Tensor, mae_state: torch.Tensor) -> torch.Tensor:
            synchronize(self.device)
            start = time.perf_counter()
            out = original(images, mae_state)
            synchronize(self.device)
            self.tokens.append(time.perf_counter() - start)
            return out

        self.agent.tokens = timed_tokens  # type: ignore[method-assign]  (an instance attribute)

    def update(self) -> None:
        """One full update, timed: the MAE step (if any), then the world-model step."""
        synchronize(self.device)
        start = time.perf_counter()
        if self.agent.mae is not None:
            self.agent.train_mae(self.mae_batch)
        synchronize(self.device)
        middle = time.perf_counter()
        self.agent.train_step(self.batch)
        synchronize(self.device)
        self.totals.append(time.perf_counter() - start)
        self.mae.append(middle - start)

    def best(self) -> float:
        return min(self.totals[1:])

    def median(self) -> float:
        return statistics.median(self.totals[1:])

    def mean(self) -> float:
        return statistics.fmean(self.totals[1:])

    def ratios(self, other: TimedPath, scale: float = 1.0) -> str:
        """This path's seconds over ``other``'s (times ``scale``): by best, median, mean."""
        pairs = ((self.best(), other.best()), (self.median(), other.median()),
                 (self.mean(), other.mean()))  # fmt: skip
        return " / ".join(f"{scale * a / b:.2f}x" for a, b in pairs)

    def gflop(self) -> dict[str, float]:
        """GFLOP of the MAE step, of the world-model step and of its token pass alone."""
        agent = self.agent
        out = {"mae": 0.0}
        if agent.mae is not None:
            out["mae"] = count_gflop(lambda: agent.train_mae(self.mae_batch))
        out["step"] = count_gflop(lambda: agent.train_step(self.batch))
        data = agent.to_torch(self.batch)
        out["tokens"] = count_gflop(lambda: agent.tokens(data["images"], data["mae_state"]))
        with torch.no_grad():
            self.token_shape = tuple(agent.tokens(data["images"], data["mae_state"]).shape[2:])
        del self.tokens[len(self.totals) :]  # the counted passes are no update's
        return out


def count_gflop(fn: Callable[[], object]) -> float:
    """Floating-point operations of ``fn()`` (matmuls, convolutions, attention), in G."""
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False)
    with counter:
        fn()
    return counter.get_total_flops() / 1e9


def matmul_gflops(device: str, dtype: torch.dtype, repeats: int = 3) -> float:
    """The device's best rate on large square matmuls (1024 to 4096, best of ``repeats``
    each, on torch's current threads): a rate no update of the same dtype can beat."""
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

    from lamp_agents.mwm.replay import Replay, random_episodes
    from lamp_rewards import InstructionWrapper, load_reward_model

    env = InstructionWrapper(gym.make("lamp_envs:LampPretrain-v0"), load_reward_model())
    raw = sum(np.asarray(v).nbytes for v in env.reset(seed=0)[0].values())
    replay = Replay(None)
    for episode in random_episodes(env, range(episodes)):
        replay.add(episode)
    env.close()
    return replay.bytes_per_step() / raw, raw


# VmHWM, not ru_maxrss: Linux carries ru_maxrss over exec from the (big) parent process.
PEAK_SCRIPT = """
import sys, torch
torch.set_num_threads(1)
from lamp_agents.mwm.config import get_config
from lamp_agents.mwm.runs import pretrain
pretrain("LampPretrain-v0", sys.argv[1], int(sys.argv[2]), get_config("small"), progress=False)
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


def share(seconds: float, gflop: float, updates: int, total: float) -> str:
    """A part of the update: seconds per update, share of the update's time, GFLOP."""
    return f"{seconds / updates:5.2f} s {seconds / total:4.0%} {gflop:5.1f} GF"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--presets", nargs="+", default=["small", "small-features", "small:encoder=builtin"],
        help="paths to time: PRESET or PRESET:FIELD=VALUE,... (default: %(default)s)",
    )  # fmt: skip
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--repeats", type=int, default=5, help="timed updates per path")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument(
        "--straightforward", action="store_true", help="also the straightforward path"
    )
    parser.add_argument(
        "--compile", action="store_true", help="also the package path with compile=True"
    )
    parser.add_argument("--replay", action="store_true", help="also the replay's bytes")
    parser.add_argument("--peak-steps", type=int, default=0, help="> 0: the memory run")
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    torch.set_num_threads(args.threads)
    device = args.device
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    print(f"benchmarks/agent_speed.py, commit {commit()}, {now}")
    print(describe_cpu())
    if device.startswith("cuda"):
        print(f"GPU {torch.cuda.get_device_name(device)}")
    print(
        f"torch {torch.__version__} (CPU capability {torch.backends.cpu.get_cpu_capability()}), "
        f"device {device}, {args.threads} torch thread(s); the package path's "
        f"{describe_bf16(device)}; load average at start "
        f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}"
    )
    dtypes = {"fp32": torch.float32} | ({"bf16": torch.bfloat16} if bf16_pays(device) else {})
    peaks = {name: [matmul_gflops(device, dtype)] for name, dtype in dtypes.items()}

    paths: list[tuple[str, str, TimedPath]] = []  # (spec, kind, path)
    for spec in args.presets:
        paths.append((spec, "package", TimedPath(spec, parse_spec(spec, vectorized_ensemble=True),
                                             device)))  # fmt: skip
        if args.straightforward:
            config = parse_spec(
                spec, bf16=False, vectorized_ensemble=False, frame_chunk=0, imag_chunk=0
            )
            paths.append((spec, "straightforward", TimedPath(f"{spec} straightforward", config,
                                                         device)))  # fmt: skip
        if args.compile:
            config = parse_spec(spec, vectorized_ensemble=True, compile=True)
            paths.append((spec, "compiled", TimedPath(f"{spec} compiled", config, device)))
    for _ in range(args.repeats + 1):  # round-robin; the first round is the warm-up
        for _, _, path in paths:
            path.update()
    for name, dtype in dtypes.items():
        peaks[name].append(matmul_gflops(device, dtype))
    peak = {name: max(rates) for name, rates in peaks.items()}
    print(
        "matmul peak (square 1024-4096, best before / after the updates): "
        + "; ".join(
            f"{name} {peak[name]:.1f} GFLOP/s ({rates[0]:.1f} / {rates[1]:.1f})"
            for name, rates in peaks.items()
        )
        + f"; load average at end {' '.join(f'{x:.2f}' for x in os.getloadavg())}"
    )
    counts = {spec: path.gflop() for spec, kind, path in paths if kind == "package"}
    shapes = {spec: path.token_shape for spec, kind, path in paths if kind == "package"}
    width = max(len(path.label) for _, _, path in paths)

    print(
        f"\nseconds per update, {args.repeats} timed update(s) per path after one warm-up; "
        "GFLOP/s, the share of the peak and s per env step at the best update"
    )
    print(
        f"{'path':<{width}}  encoder  RSSM deter / stoch  tokens  GFLOP/update  best s  median s"
        "  mean s  GFLOP/s  of peak  train_every  s per env step"
    )
    for spec, kind, path in paths:
        c = path.config
        gflop = counts[spec]["mae"] + counts[spec]["step"]
        dtype = "bf16" if (bf16_pays(device) if c.bf16 is None else c.bf16) else "fp32"
        rate = gflop / path.best()
        tokens = "x".join(str(n) for n in shapes[spec])
        print(
            f"{path.label:<{width}}  {c.encoder:<7}  {c.rssm_deter:>5} / "
            f"{c.rssm_stoch}x{c.rssm_discrete:<9}  {tokens:>6}  {gflop:12.1f}  {path.best():6.2f}"
            f"  {path.median():8.2f}  {path.mean():6.2f}  {rate:7.1f}  {rate / peak[dtype]:6.0%}   "
            f"{c.train_every:>10}  {path.best() / c.train_every:14.3f}"
        )
        if kind == "compiled":
            print(f"{'':<{width}}  (its first update, the compilation: {path.totals[0]:.0f} s)")

    print("\nthe split of an update (shares of the timed updates' summed time; GFLOP counted)")
    print(
        f"{'path':<{width}}  {'MAE step':>22}  {'token pass':>22}  rest (world model, P2E, "
        "actor-critic)"
    )
    for spec, _, path in paths:
        total = sum(path.totals[1:])
        mae, tok = sum(path.mae[1:]), sum(path.tokens[1:])
        n, updates = counts[spec], len(path.totals) - 1
        print(
            f"{path.label:<{width}}  {share(mae, n['mae'], updates, total):>22}  "
            f"{share(tok, n['tokens'], updates, total):>22}  "
            f"{share(total - mae - tok, n['step'] - n['tokens'], updates, total)}"
        )

    package = [(spec, path) for spec, kind, path in paths if kind == "package"]
    mae_paths = [(s, p) for s, p in package if p.config.encoder == "mae"]
    features = [(s, p) for s, p in package if p.config.encoder != "mae"]
    if mae_paths and features:
        base_spec, base = mae_paths[0]
        print(
            f"\nfeature path against the MAE path {base_spec!r} (same run; by best / median / "
            "mean update)"
        )
        for spec, path in features:
            tokens = sum(path.tokens[1:]) / sum(path.totals[1:])
            every = path.config.train_every / base.config.train_every
            print(
                f"  {spec}: {path.ratios(base)} its seconds per update; per env step "
                f"(train_every {path.config.train_every} vs {base.config.train_every}) "
                f"{path.ratios(base, 1 / every)};\n    with the tower's features cached in the "
                f"replay (its pass, {tokens:.0%} of the update, gone) "
                f"{path.ratios(base, 1 - tokens)} its seconds per update"
            )
        mae_share = (sum(base.mae[1:]) + sum(base.tokens[1:])) / sum(
            base.totals[1:]
        )
        print(f"  {base_spec}: the MAE step and the MAE's token pass are {mae_share:.0%} of it")
    for spec, kind, path in paths:
        if kind == "straightforward":
            fast = next(p for s, k, p in paths if s == spec and k == "package")
            print(f"{spec}: package path {path.best() / fast.best():.2f}x faster than "
                  "straightforward")  # fmt: skip

    if args.replay:
        ratio, raw = replay_bytes_ratio()
        print(f"replay: {ratio:.3f}x the raw bytes of one observation ({raw} B) per transition")
    if args.peak_steps:
        mib = peak_memory_mib(args.peak_steps)
        print(f"peak memory of a small pretraining run ({args.peak_steps} steps): {mib:.0f} MiB")


if __name__ == "__main__":
    main()
