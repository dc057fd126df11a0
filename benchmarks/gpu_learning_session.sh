#!/usr/bin/env bash
# Issue 15 on one GPU: residual_sweep.py at the gpu size, 3 seeds of the given variants (one call each).
#   bash benchmarks/gpu_learning_session.sh OUT_DIR VARIANT [VARIANT ...]
# Writes OUT_DIR/sweep_<variants>.json (every result as it lands) and .log; learning curves as PNG.
set -u
out=${1:?usage: gpu_learning_session.sh OUT_DIR VARIANT [VARIANT ...]}
shift
name=$(echo "$*" | tr ' ' '+')
mkdir -p "$out"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$out/device.txt"
python3 benchmarks/residual_sweep.py --size gpu --seeds 0 1 2 --variants "$@" --json "$out/sweep_$name.json" \
  2>&1 | tee "$out/sweep_$name.log"
python3 benchmarks/learning_curves.py "$out/sweep_$name.json" --png "$out/curves_$name.png" > /dev/null || true
