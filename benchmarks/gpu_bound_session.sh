#!/usr/bin/env bash
# The optimal-control bound on every scenario at the test episode count, on one GPU (issue 14).
#   bash benchmarks/gpu_bound_session.sh OUT_DIR [EPISODES] [SECONDS_PER_SCENARIO]
# Writes OUT_DIR/bound.json (the table), OUT_DIR/bound.log and OUT_DIR/bounds.tgz (the store:
# <hash>.json + <hash>.npz per scenario, for bound.store_dir). Warm start: the PDs and PD+FFs tuned on
# the default plant (benchmarks/RESULTS.md "Issue 14: classical yardstick"). SECONDS_PER_SCENARIO
# (default 0: none) is bound.time_budget_s: the iterations are cut to what fits, the table says which
# episodes did not converge. BOUND_STORE (default /tmp/uavjax_bounds) is the store it fills.
set -u
out=${1:?usage: gpu_bound_session.sh OUT_DIR [EPISODES] [SECONDS_PER_SCENARIO]}
episodes=${2:-64}
budget=${3:-0}
store=${BOUND_STORE:-/tmp/uavjax_bounds}
mkdir -p "$out" "$store"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$out/device.txt"
PYTHONUNBUFFERED=1 python3 -m uavjax.bound --scenarios fixed,blinking,square,circle,random --episodes "$episodes" \
  --gains 8,1.2 --gains 16,2.7 --gains 12,2.0 --gains 8,1.2,1 --gains 12,2.0,1 --gains 16,3.333,1 \
  --set bound.time_budget_s="$budget" --store "$store" --json "$out/bound.json" 2>&1 | tee "$out/bound.log"
tar czf "$out/bounds.tgz" -C "$store" .
