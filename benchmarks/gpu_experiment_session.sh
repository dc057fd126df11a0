#!/usr/bin/env bash
# One device call: selection throughput (1000 agents) and the method's experiment.
#   bash benchmarks/gpu_experiment_session.sh "$OUT" SEEDS ENV_STEPS TIME_LIMIT_S
set -uo pipefail
out=${1:?output folder}; seeds=${2:-2}; steps=${3:-1500000}; limit=${4:-300}
python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site .whl/*.whl && export PYTHONPATH=/tmp/site:$PWD:${PYTHONPATH:-}
export PYTHONUNBUFFERED=1 UAVJAX_COMPILATION_CACHE=/tmp/xla
nvidia-smi --query-gpu=name --format=csv,noheader
python3 benchmarks/select_throughput.py --agents 1000 --episodes 64 2>&1 | grep -v -i warp | tee "$out/select_throughput.log"
timeout "$limit" python3 experiments/run_experiment.py --out "$out/report" --seeds "$seeds" --env-steps "$steps" 2>&1 \
  | grep -v -i warp | tee "$out/experiment.log"
# the device returns at most 8 files: the report folder travels as one archive
tar czf "$out/report.tgz" -C "$out" report && rm -rf "$out/report"
