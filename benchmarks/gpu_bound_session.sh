#!/usr/bin/env bash
# The optimal-control bound on every scenario at the test episode count, on one GPU (issue 14).
#   bash benchmarks/gpu_bound_session.sh OUT_DIR [EPISODES]
# Stores the bounds under OUT_DIR/bounds (bound.store_dir), the table in OUT_DIR/bound.json and the
# log in OUT_DIR/bound.log. Warm start: the PDs tuned per scenario on the default plant
# (benchmarks/RESULTS.md "Issue 14: classical yardstick"): (8, 1.2) and (16, 2.7).
set -u
out=${1:?usage: gpu_bound_session.sh OUT_DIR [EPISODES]}
episodes=${2:-64}
mkdir -p "$out/bounds"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$out/device.txt"
python3 -m uavjax.bound --scenarios fixed,square,blinking,circle,random --episodes "$episodes" \
  --gains 8,1.2 --gains 16,2.7 --store "$out/bounds" --json "$out/bound.json" 2>&1 | tee "$out/bound.log"
