#!/usr/bin/env bash
# MPC and oracle MPC on every scenario at the test episode count, on one GPU, in one call (issue 32).
#   bash benchmarks/gpu_mpc_session.sh OUT_DIR [EPISODES] [DEADLINE_S]
# First the config's own MPC (mpc section defaults) on the test episodes, its actions stored in OUT_DIR/store (copy
# them to uavjax/stores/mpc to ship them: the default train's table then shows MPC without flying it). Then, for
# each (horizon, iterations) setting, in order, benchmarks/mpc_yardstick.py tunes the Adam step over RATES on
# the tuning episodes of fixed, square and blinking, then flies MPC and the oracle on the test episodes of the five
# scenarios beside the strongest classical baseline and the stored bound, with the ms of compute per control step.
# A setting starts only while DEADLINE_S (default 540: the device tool's 600 s a call) leaves it room: each writes
# OUT_DIR/mpc_H<h>_I<i>.json and .log; the log of a setting cut short still has its finished rows.
set -u
out=${1:?usage: gpu_mpc_session.sh OUT_DIR [EPISODES] [DEADLINE_S]}
episodes=${2:-64}
deadline=${3:-540}
rates=${RATES:-0.03,0.1,0.3}
settings=${SETTINGS:-"10:8 20:8 10:16"}  # horizon_steps:iterations, most wanted first
mkdir -p "$out"
start=$(date +%s)
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$out/device.txt"
# first the default settings' MPC and oracle on the test episodes, stored for shipping (uavjax/stores/mpc)
PYTHONUNBUFFERED=1 timeout "$deadline" python3 benchmarks/mpc_yardstick.py --episodes "$episodes" --no-tuning --store \
  --set mpc.store_dir="$out/store" --json "$out/mpc_default.json" 2>&1 | tee "$out/mpc_default.log"
for setting in $settings; do
  horizon=${setting%%:*}
  iterations=${setting##*:}
  left=$((deadline - ($(date +%s) - start)))
  if [ "$left" -lt 60 ]; then
    echo "skipped H=$horizon I=$iterations: ${left} s left" | tee -a "$out/skipped.txt"
    continue
  fi
  name="mpc_H${horizon}_I${iterations}"
  PYTHONUNBUFFERED=1 timeout "$left" python3 benchmarks/mpc_yardstick.py --episodes "$episodes" --rates "$rates" \
    --set mpc.horizon_steps="$horizon" mpc.iterations="$iterations" --json "$out/$name.json" 2>&1 | tee "$out/$name.log"
done
echo "total $(($(date +%s) - start)) s" | tee "$out/total.txt"
