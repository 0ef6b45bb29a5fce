#!/usr/bin/env bash
# The GPU figures of the MWM agent, in one short run (under 10 minutes, the timeouts' sum):
#   1. paper-preset seconds per update: straightforward, package, torch.compile'd
#      (agent_speed.py; the compiled path's first update is its compilation);
#   2. the feature path (encoder=builtin: the frozen frame tower's features, no MAE) beside the
#      MAE path at the same RSSM, paper and small sizes (agent_speed.py, one run, round-robin);
#   3. the env steps/s a paper-preset pretraining sustains past its prefill (acting, VLM
#      relabelling and updates included): a pretraining stopped after 2.5 minutes at most;
#   4. the same for a small-features training run on LampReachTarget-v0 (no evaluations).
# Usage: bash benchmarks/gpu_check.sh [OUT_DIR]   (the package installed, a CUDA GPU)
#        DRY_RUN=1 bash benchmarks/gpu_check.sh [OUT_DIR]   (every step on the CPU at the tiny
#        preset's sizes, in about 2 minutes: checks the script, measures nothing)
set -uo pipefail
out="${1:-gpu_check}"
mkdir -p "$out"
if [[ "${DRY_RUN:-0}" == 1 ]]; then
    device=cpu paper=tiny small=tiny features=tiny repeats=1 pretrain_steps=60 train_steps=60
    speed_flags="--straightforward"  # torch.compile on a CPU takes minutes
    echo "dry run on the CPU: tiny preset, nothing measured" | tee "$out/device.txt"
else
    device=cuda paper=paper small=small features=small-features repeats=3 pretrain_steps=3000
    train_steps=3000 speed_flags="--straightforward --compile"
    python -c "import torch; assert torch.cuda.is_available(), 'no CUDA GPU'; print(torch.cuda.get_device_name())" | tee "$out/device.txt" || exit 1
fi
# shellcheck disable=SC2086  # speed_flags is a list of flags
timeout 270 python benchmarks/agent_speed.py --device "$device" --presets "$paper" \
    --repeats "$repeats" $speed_flags | tee "$out/agent_speed.txt"
timeout 150 python benchmarks/agent_speed.py --device "$device" --repeats "$repeats" \
    --presets "$paper" "$paper:encoder=builtin" "$small" "$features" "$small:encoder=builtin" \
    | tee "$out/agent_speed_features.txt"

# env steps/s of a run from its metrics.csv: label, metrics.csv, start time (seconds)
rate() {
    python - "$@" <<'PY'
import csv, os, sys
label, path, start = sys.argv[1], sys.argv[2], int(sys.argv[3])
if not os.path.exists(path):
    sys.exit(f"{label}: no {path} (see the run's log beside it)")
rows = list(csv.DictReader(open(path)))
episodes = [r for r in rows if r["kind"] == "episode"]
train = [r for r in rows if r["kind"] == "train"]
wall = os.path.getmtime(path) - start
steps = int(episodes[-1]["step"]) if episodes else 0
print(f"{label}: {steps} env steps in {wall:.0f} s of wall time, start-up included "
      f"({steps / wall:.2f} env steps/s); updates/s past the prefill: "
      f"{train[-1]['updates_per_s'] if train else 'none logged'}")
PY
}

start=$(date +%s)
timeout 150 lamp pretrain --agent mwm --preset "$paper" --steps "$pretrain_steps" \
    --device "$device" --logdir "$out/pretrain" --no-progress > "$out/pretrain.txt" 2>&1
rate "$paper pretraining" "$out/pretrain/metrics.csv" "$start" | tee "$out/rates.txt"
start=$(date +%s)
timeout 120 lamp train --agent mwm --preset "$features" --env LampReachTarget-v0 \
    --steps "$train_steps" --eval-every 1000000 --device "$device" \
    --logdir "$out/train_features" --no-progress > "$out/train_features.txt" 2>&1
rate "$features training on LampReachTarget-v0" "$out/train_features/metrics.csv" "$start" \
    | tee -a "$out/rates.txt"
