#!/usr/bin/env bash
# Issue 5 in one device call (one H100, < 9 min): time-to-solve, head to head with brax's SAC/PPO,
# env throughput beside crazyflow, the stage profile and the scaling tables.
#
#   bash benchmarks/gpu_perf_session.sh "$OUT"            # on the GPU machine; carry [".whl", ".whl-peers"]
#   bash benchmarks/gpu_perf_session.sh /tmp/out --smoke  # this CPU: every part at smoke size (minutes)
#
# Every part runs under its own timeout, clipped to what is left of TOTAL_S, and writes its JSON to
# OUT as it goes; all output goes to OUT/session.log. At most 8 files in OUT: session.log,
# tts.json, h2h.json, env.json, crazyflow.json, profile.json, scaling.json, trace.tar.gz.
set -uo pipefail
out=${1:?output folder}; shift
smoke=""; [[ "${1:-}" == "--smoke" ]] && smoke="--smoke"
mkdir -p "$out"
log="$out/session.log"
TOTAL_S=${TOTAL_S:-525}
t0=$(date +%s)
export PYTHONUNBUFFERED=1 UAVJAX_COMPILATION_CACHE=off

if [[ -z "$smoke" ]]; then
  PY=python3
  python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site .whl/*.whl 2>&1 | tail -2
  python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site-peers .whl-peers/*.whl 2>&1 | tail -2
  export PYTHONPATH=/tmp/site:$PWD:${PYTHONPATH:-}
  CF_PY=python3; CF_PATH=/tmp/site-peers:$PYTHONPATH
  nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader 2>&1 | tee -a "$log"
else
  PY=${PY:-/work/venv/bin/python}
  export PYTHONPATH=$PWD:${PYTHONPATH:-}
  CF_PY=${CF_PY:-/work/venv-crazyflow/bin/python}; CF_PATH=$PYTHONPATH
fi
$PY -c "import jax, mujoco, scipy, numpy, flax, optax; print('jax', jax.__version__, jax.devices(), 'mujoco', mujoco.__version__, 'scipy', scipy.__version__, 'numpy', numpy.__version__, 'flax', flax.__version__, 'optax', optax.__version__)" 2>&1 | grep -v -i warp | tee -a "$log"
echo "setup done at $(( $(date +%s) - t0 )) s" | tee -a "$log"

# part NAME TIMEOUT_S CMD...: runs CMD under min(TIMEOUT_S, time left), output appended to the log
part() {
  local name=$1 limit=$2; shift 2
  local left=$(( TOTAL_S - ($(date +%s) - t0) ))
  (( left < limit )) && limit=$left
  if (( limit < 15 )); then echo "== $name: skipped, ${left} s left" | tee -a "$log"; return; fi
  echo "== $name (timeout ${limit} s) at $(( $(date +%s) - t0 )) s: $*" | tee -a "$log"
  timeout -k 5 "$limit" "$@" 2>&1 | grep -v -i -E "warp|^WARNING: All log messages" | tee -a "$log"
  echo "== $name: rc ${PIPESTATUS[0]} at $(( $(date +%s) - t0 )) s" | tee -a "$log"
}

if [[ -z "$smoke" ]]; then
  # 2. time to solve (the target: < 60 s on one H100); --no-stop keeps training to the 2M budget so
  #    the same run gives our learning curve for part 3 (the solve time is the first solved evaluation)
  part time_to_solve 130 $PY benchmarks/time_to_solve.py --size gpu --no-stop --json "$out/tts.json"
  # 3. brax SAC and PPO on the same env, same 2M env-step budget; ours from the run above
  part brax_head_to_head 170 $PY benchmarks/brax_head_to_head.py --size gpu --algos sac,ppo,ours \
       --ours-json "$out/tts.json" --json "$out/h2h.json"
  # 1. env throughput beside crazyflow (same sizes, same 160 physics steps per scan, 200 Hz)
  part env_throughput 75 $PY benchmarks/env_throughput.py --sizes 1024,65536,262144 --steps 20 --repeats 3 \
       --time-budget 50 --json "$out/env.json"
  part crazyflow 60 env PYTHONPATH="$CF_PATH" $CF_PY benchmarks/crazyflow_throughput.py --sizes 1024,65536,262144 \
       --steps 20 --time-budget 40 --json "$out/crazyflow.json"
  # 4. where the epoch time goes (collect / learn / eval / host sync) + a jax.profiler trace
  part profile 60 $PY benchmarks/profile_stages.py --size gpu --repeats 5 --trace /tmp/trace --json "$out/profile.json"
  # 5. scaling of time and memory with learner batch, buffer and pool size
  part scaling 75 $PY benchmarks/scaling.py --time-budget 22 --json "$out/scaling.json"
else
  part time_to_solve 300 $PY benchmarks/time_to_solve.py --smoke --no-stop --json "$out/tts.json"
  part brax_head_to_head 400 $PY benchmarks/brax_head_to_head.py --smoke --algos sac,ours --ours-json "$out/tts.json" \
       --json "$out/h2h.json"
  part env_throughput 200 $PY benchmarks/env_throughput.py --smoke --json "$out/env.json"
  if [[ -x "$CF_PY" ]]; then
    part crazyflow 200 env PYTHONPATH="$CF_PATH" $CF_PY benchmarks/crazyflow_throughput.py --smoke --json "$out/crazyflow.json"
  else
    echo "== crazyflow: skipped, no $CF_PY" | tee -a "$log"
  fi
  part profile 300 $PY benchmarks/profile_stages.py --smoke --trace /tmp/trace_smoke --json "$out/profile.json"
  part scaling 300 $PY benchmarks/scaling.py --smoke --json "$out/scaling.json"
fi
trace=/tmp/trace; [[ -n "$smoke" ]] && trace=/tmp/trace_smoke
if [[ -d $trace ]]; then  # the device returns files up to 16 MiB
  tar -czf "$out/trace.tar.gz" -C "$(dirname $trace)" "$(basename $trace)" 2>/dev/null
  (( $(stat -c %s "$out/trace.tar.gz") > 15000000 )) && { echo "trace.tar.gz over 15 MB: dropped" | tee -a "$log"; rm -f "$out/trace.tar.gz"; }
fi
ls -la "$out" | tee -a "$log"
echo "session total $(( $(date +%s) - t0 )) s" | tee -a "$log"
