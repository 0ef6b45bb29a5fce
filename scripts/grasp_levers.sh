#!/usr/bin/env bash
# The grasping lever ablation: feature-SAC from scratch on a grasp task, one lever at a time and
# all together, two runs side by side with one thread each. Re-running skips finished runs.
# usage: scripts/grasp_levers.sh ENV_ID STEPS OUT_DIR [SEED] [NAME ...]
set -uo pipefail
env_id=$1 steps=$2 out=$3 seed=${4:-0}
shift $(( $# < 4 ? $# : 4 ))
declare -A levers=(
  [baseline]=""
  [nstep3]="n_steps=3"
  [repeat2]="action_repeat=2"
  [layernorm_utd2]="critic_layer_norm=true gradient_steps=2"
  [success25]="success_fraction=0.25"
  [combined]="n_steps=3 action_repeat=2 critic_layer_norm=true gradient_steps=2 success_fraction=0.25"
)
names=("$@")
[ ${#names[@]} -eq 0 ] && names=(combined baseline nstep3 layernorm_utd2 repeat2 success25)
mkdir -p "$out"
for name in "${names[@]}"; do
  logdir="$out/${name}_seed$seed"
  [ -f "$logdir/model.zip" ] && continue
  rm -rf "$logdir"
  set_args=()
  [ -n "${levers[$name]}" ] && set_args=(--set ${levers[$name]})
  echo "OMP_NUM_THREADS=1 lamp train --env $env_id --steps $steps --seed $seed --eval-every 5000 --no-progress --logdir $logdir ${set_args[*]} > $logdir.log 2>&1"
done | xargs -P 2 -I{} bash -c "{}"
