#!/usr/bin/env bash
# One device call: GPU-preset training (stage 1 + stage 2), selection over its pool, and the
# training-throughput table. Usage on the GPU machine (wheels carried in .whl/):
#   bash benchmarks/gpu_train_session.sh "$OUT" [extra --set overrides...]
set -uo pipefail
out=${1:?output folder}; shift
python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site .whl/*.whl && export PYTHONPATH=/tmp/site:$PWD:${PYTHONPATH:-}
export PYTHONUNBUFFERED=1 UAVJAX_COMPILATION_CACHE=/tmp/xla
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
python3 -c "import jax, mujoco; print('jax', jax.__version__, jax.devices(), 'mujoco', mujoco.__version__)"
start=$(date +%s)
python3 -m uavjax.train --preset gpu --run-dir /tmp/gpu_run --no-progress "$@" 2>&1 | grep -v -i warp | tee "$out/train.log"
echo "train wall incl. start-up: $(( $(date +%s) - start )) s" | tee -a "$out/train.log"
python3 -m uavjax.select /tmp/gpu_run 2>&1 | grep -v -i warp | tee "$out/select.log"
cp /tmp/gpu_run/metrics.jsonl /tmp/gpu_run/summary.json /tmp/gpu_run/selection.json "$out/" 2>/dev/null
cp /tmp/gpu_run/selection.png "$out/" 2>/dev/null
python3 benchmarks/train_throughput.py --json "$out/train_throughput.json" 2>&1 | grep -v -i warp | tee "$out/throughput.log"
