#!/usr/bin/env bash
# Issue 15 on one GPU: `python -m uavjax.train --preset gpu` (TD3, then the refinement through the simulator, then
# the selection and the closing table against every baseline) for each seed in turn, each capped.
#   bash benchmarks/gpu_refine_session.sh OUT_DIR [SECONDS_PER_SEED] [SEED ...]     # default 190 s; seeds 0 1 2
# Writes OUT_DIR/device.txt, train_<seed>.log and summary_<seed>.json, selection_<seed>.json, refine_<seed>.jsonl.
# The seeds share the compile cache and the tuned baselines (pd.baseline_store), so the first seed pays for both.
# BOUND_STORE (default /tmp/uavjax_bounds, where gpu_bound_session.sh puts them) is bound.store_dir: the closing
# table shows the bound and the headroom closed where one is stored for these test episodes.
# SETS (default none): more --set overrides for every seed, e.g. SETS="train.total_env_steps=1000000".
set -u
out=${1:?usage: gpu_refine_session.sh OUT_DIR [SECONDS_PER_SEED] [SEED ...]}
cap=${2:-190}
shift $(( $# < 2 ? $# : 2 ))
seeds=${*:-0 1 2}
store=${BOUND_STORE:-/tmp/uavjax_bounds}
mkdir -p "$out"
echo "sets: ${SETS:-none}" > "$out/sets.txt"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$out/device.txt"
for seed in $seeds; do
  run=/tmp/gpu_refine_$seed
  start=$(date +%s)
  PYTHONUNBUFFERED=1 timeout "$cap" python3 -m uavjax.train --preset gpu --no-progress --overwrite --run-dir "$run" \
    --set train.seed="$seed" pd.baseline_store=/tmp/uavjax_baselines bound.store_dir="$store" ${SETS:-} 2>&1 | grep -v -i warp | tee "$out/train_$seed.log"
  echo "seed $seed: $(( $(date +%s) - start )) s from launch" | tee -a "$out/train_$seed.log"
  for name in summary.json selection.json refine.jsonl; do
    [ -f "$run/$name" ] && cp "$run/$name" "$out/${name%.*}_$seed.${name##*.}"
  done
done
