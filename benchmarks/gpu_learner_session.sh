#!/usr/bin/env bash
# Issue 30 on one GPU, in one call: the window learner's cost (benchmarks/window_throughput.py), then the gpu preset
# (`python -m uavjax.train --preset gpu`, selection and closing table) for each seed, each capped.
#   bash benchmarks/gpu_learner_session.sh OUT_DIR [SECONDS_PER_SEED] [SEED ...]     # default 170 s; seeds 0 1 2
# Writes OUT_DIR/device.txt, throughput.json and runs.tar.gz (train_<seed>.log, summary_<seed>.json, selection_<seed>.json
# and metrics_<seed>.jsonl): few files, as the device call returns at most 8. THROUGHPUT=0 skips the throughput sweep;
# SETS adds --set overrides for every seed (e.g. SETS="learner.actor_gradient=critic refine.iterations=100").
set -u
out=${1:?usage: gpu_learner_session.sh OUT_DIR [SECONDS_PER_SEED] [SEED ...]}
cap=${2:-170}
shift $(( $# < 2 ? $# : 2 ))
seeds=${*:-0 1 2}
mkdir -p "$out" /tmp/learner_runs
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$out/device.txt"
echo "sets: ${SETS:-none}" | tee -a "$out/device.txt"
if [ "${THROUGHPUT:-1}" != 0 ]; then
  PYTHONUNBUFFERED=1 timeout 200 python3 benchmarks/window_throughput.py --steps 8,32,64,128 --envs 256,1024,4096 \
    --repeats 3 --time-budget 150 --json "$out/throughput.json" 2>&1 | grep -v -i warp | tee "$out/throughput.txt"
fi
for seed in $seeds; do
  run=/tmp/gpu_learner_$seed
  start=$(date +%s)
  PYTHONUNBUFFERED=1 timeout "$cap" python3 -m uavjax.train --preset gpu --no-progress --overwrite --run-dir "$run" \
    --set train.seed="$seed" pd.baseline_store=/tmp/uavjax_baselines ${SETS:-} 2>&1 | grep -v -i warp \
    | tee /tmp/learner_runs/train_$seed.log
  echo "seed $seed: $(( $(date +%s) - start )) s from launch" | tee -a /tmp/learner_runs/train_$seed.log
  for name in summary.json selection.json metrics.jsonl; do
    [ -f "$run/$name" ] && cp "$run/$name" "/tmp/learner_runs/${name%.*}_$seed.${name##*.}"
  done
done
tar -czf "$out/runs.tar.gz" -C /tmp/learner_runs .
