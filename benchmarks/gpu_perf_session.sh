#!/usr/bin/env bash
# Issue 5 in one device call (one H100, < 9 min): time-to-solve, head to head with brax's SAC/PPO,
# env throughput beside crazyflow, the stage profile and the scaling tables.
#
#   bash benchmarks/gpu_perf_session.sh "$OUT"            # on the GPU machine; carry [".whl", ".whl-peers"]
#   bash benchmarks/gpu_perf_session.sh /tmp/out --smoke  # this CPU: every part at smoke size (minutes)
#
# Every part runs under its own timeout, clipped to what is left of TOTAL_S (default 530 s), and
# writes its JSON into $res; after every part $res is packed again into OUT/results.tar.gz, so a
# cut-off session still returns what finished. All output goes to OUT/session.log. OUT holds three
# files: session.log, results.tar.gz (tts_cold, tts_warm, h2h, env, crazyflow, profile, scaling
# .json), trace.tar.gz (jax.profiler trace of one training epoch, dropped if over 15 MB).
set -uo pipefail
out=${1:?output folder}; shift
smoke=""; [[ "${1:-}" == "--smoke" ]] && smoke="--smoke"
mkdir -p "$out"
log="$out/session.log"
TOTAL_S=${TOTAL_S:-530}
res=/tmp/perf_results; rm -rf "$res"; mkdir -p "$res"
t0=$(date +%s)
export PYTHONUNBUFFERED=1  # no persistent XLA cache unless a part asks for one (time_to_solve --compile-cache)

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
  tar -czf "$out/results.tar.gz" -C "$(dirname "$res")" "$(basename "$res")"
}

if [[ -z "$smoke" ]]; then
  # (time_to_solve --size gpu is the gpu preset's residual learning setup since issue 15; add --method for the
  #  plain-TD3 agent type the brax head to head below was written against)
  # 2. time to solve (target < 60 s on one H100), cold: every function compiled (4 threads), the persistent
  #    cache filled; --no-stop trains the whole 2M budget so the same run is our curve for part 3
  part time_to_solve_cold 130 $PY benchmarks/time_to_solve.py --size gpu --no-stop --compile-cache /tmp/xla-tts \
       --json "$res/tts_cold.json"
  # 2b/4. the same launch again with the cache warm (compile -> load), stopping when solved
  part time_to_solve_warm 60 $PY benchmarks/time_to_solve.py --size gpu --compile-cache /tmp/xla-tts \
       --json "$res/tts_warm.json"
  # 3. brax SAC and PPO on the same env, same 2M env-step budget; ours from the cold run above
  part brax_head_to_head 165 $PY benchmarks/brax_head_to_head.py --size gpu --algos sac,ppo,ours \
       --ours-json "$res/tts_cold.json" --json "$res/h2h.json"
  # 1. env throughput beside crazyflow (same sizes, same 160 physics steps per scan, 200 Hz)
  part env_throughput 65 $PY benchmarks/env_throughput.py --sizes 1024,65536,262144 --steps 20 --repeats 3 \
       --time-budget 45 --json "$res/env.json"
  part crazyflow 50 env PYTHONPATH="$CF_PATH" $CF_PY benchmarks/crazyflow_throughput.py --sizes 1024,65536,262144 \
       --steps 20 --time-budget 35 --json "$res/crazyflow.json"
  # 4. where the epoch time goes (collect / learn / eval / host sync) + a jax.profiler trace
  part profile 100 $PY benchmarks/profile_stages.py --size gpu --repeats 5 --trace /tmp/trace --json "$res/profile.json"
  # 5. scaling of time and memory with learner batch, buffer and pool size
  part scaling 60 $PY benchmarks/scaling.py --time-budget 15 --json "$res/scaling.json"
else
  part time_to_solve_cold 300 $PY benchmarks/time_to_solve.py --smoke --no-stop --compile-cache /tmp/xla-tts-smoke \
       --json "$res/tts_cold.json"
  part time_to_solve_warm 300 $PY benchmarks/time_to_solve.py --smoke --compile-cache /tmp/xla-tts-smoke \
       --json "$res/tts_warm.json"
  part brax_head_to_head 400 $PY benchmarks/brax_head_to_head.py --smoke --algos sac,ours --ours-json "$res/tts_cold.json" \
       --json "$res/h2h.json"
  part env_throughput 200 $PY benchmarks/env_throughput.py --smoke --json "$res/env.json"
  if [[ -x "$CF_PY" ]]; then
    part crazyflow 200 env PYTHONPATH="$CF_PATH" $CF_PY benchmarks/crazyflow_throughput.py --smoke --json "$res/crazyflow.json"
  else
    echo "== crazyflow: skipped, no $CF_PY" | tee -a "$log"
  fi
  part profile 300 $PY benchmarks/profile_stages.py --smoke --trace /tmp/trace_smoke --json "$res/profile.json"
  part scaling 300 $PY benchmarks/scaling.py --smoke --json "$res/scaling.json"
fi
trace=/tmp/trace; [[ -n "$smoke" ]] && trace=/tmp/trace_smoke
if [[ -d $trace ]]; then  # the device returns files up to 16 MiB
  tar -czf "$out/trace.tar.gz" -C "$(dirname $trace)" "$(basename $trace)" 2>/dev/null
  (( $(stat -c %s "$out/trace.tar.gz") > 15000000 )) && { echo "trace.tar.gz over 15 MB: dropped" | tee -a "$log"; rm -f "$out/trace.tar.gz"; }
fi
ls -la "$out" | tee -a "$log"
echo "session total $(( $(date +%s) - t0 )) s" | tee -a "$log"
