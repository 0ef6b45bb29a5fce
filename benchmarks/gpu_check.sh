#!/usr/bin/env bash
# The GPU figures of the MWM agent, in one short run (under 12 minutes):
#   1. paper-preset seconds per update: straightforward, package, torch.compile'd
#      (agent_speed.py; the compiled path's first update is its compilation);
#   2. the env steps/s a paper-preset pretraining sustains past its prefill (acting, VLM
#      relabelling and updates included): a pretraining stopped after 4 minutes at most.
# Usage: bash benchmarks/gpu_check.sh [OUT_DIR]   (the package installed, a CUDA GPU)
set -uo pipefail
out="${1:-gpu_check}"
mkdir -p "$out"
python -c "import torch; assert torch.cuda.is_available(), 'no CUDA GPU'; print(torch.cuda.get_device_name())" | tee "$out/device.txt" || exit 1
timeout 420 python benchmarks/agent_speed.py --device cuda --presets paper --repeats 3 \
    --peak-steps 0 --compile | tee "$out/agent_speed.txt"
start=$(date +%s)
timeout 240 lamp pretrain --agent mwm --preset paper --steps 3000 --device cuda \
    --logdir "$out/pretrain" --no-progress > "$out/pretrain.txt" 2>&1
python - "$out/pretrain/metrics.csv" "$start" <<'PY'
import csv, os, sys
path, start = sys.argv[1], int(sys.argv[2])
rows = list(csv.DictReader(open(path)))
episodes = [r for r in rows if r["kind"] == "episode"]
train = [r for r in rows if r["kind"] == "train"]
wall = os.path.getmtime(path) - start
steps = int(episodes[-1]["step"]) if episodes else 0
print(f"paper pretraining: {steps} env steps in {wall:.0f} s of wall time, start-up included "
      f"({steps / wall:.2f} env steps/s); updates/s past the prefill: "
      f"{train[-1]['updates_per_s'] if train else 'none logged'}")
PY
