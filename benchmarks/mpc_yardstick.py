"""MPC and oracle MPC per scenario beside the strongest classical baseline, and MPC's compute per control step.

    python benchmarks/mpc_yardstick.py --episodes 2 --rates 0.1          # a CPU look (minutes)
    python benchmarks/mpc_yardstick.py --episodes 64 --rates 0.03,0.1,0.3 --set mpc.horizon_steps=15 --json r.json
    python benchmarks/mpc_yardstick.py --episodes 64 --no-tuning --store --set mpc.store_dir=uavjax/stores/mpc

Every step size of --rates flies as one MPC row and one oracle row of one compiled program (uavjax/evaluation/
mpc.py, the config's mpc section otherwise): first on the tuning episodes of the training scenarios (episode_keys
"tuning"), where each of MPC and the oracle keeps the rate of least mean error over them, then on the test
episodes (episode_keys "test", those of the comparison tables) of every scenario. Beside them: the strongest of the
classical baselines (uavjax/evaluation/baselines.baseline_rows, the shipped or stored tuned ones) on the same
test episodes, and the stored bound where one is stored for these keys (64 test episodes on the default plant).
--store writes the test episodes' actions to the MPC store (evaluation/mpc.store_mpc), which the comparison
tables replay. Cost: wall seconds of a compiled call (compile excluded, reported apart) per control step of the
batch, and per control step per episode (divided by rows x episodes).
"""

from __future__ import annotations

import json
import pathlib
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import jax  # noqa: E402
import numpy as np  # noqa: E402

from uavjax import cli  # noqa: E402
from uavjax.config import Config, override  # noqa: E402
from uavjax.env.tracking import make_env  # noqa: E402
from uavjax.evaluation import mpc  # noqa: E402
from uavjax.evaluation.baselines import (BASELINE_SCENARIOS, baseline_rows, classical_metrics,  # noqa: E402
                                         load_or_tune_baselines)
from uavjax.evaluation.bound import load_stored_bound  # noqa: E402
from uavjax.evaluation.episode_keys import episode_keys  # noqa: E402
from uavjax.evaluation.tracking_metrics import episode_metrics  # noqa: E402
from uavjax.training.compile_cache import enable_compilation_cache  # noqa: E402

TUNING_SCENARIOS = ("fixed", "square", "blinking")  # the PD's training scenarios (pd_tuning.TUNING_SCENARIOS)


def fly_rows(env, compiled, rows, keys, params) -> tuple[np.ndarray, float, object]:
    """(mean error per row and episode (P, N), wall seconds, Traces (P, T, N, ...)) of a compiled MPC tracer on keys."""
    start = time.perf_counter()
    traces = jax.block_until_ready(compiled(rows, keys, params))
    seconds = time.perf_counter() - start
    metrics = jax.vmap(lambda trace: episode_metrics(trace, env.config.env.tolerance, env.dt))(traces)
    return np.asarray(metrics["mean_error"], np.float64), seconds, jax.device_get(traces)


def main(argv=None) -> int:
    """CLI entry point."""
    parser = cli.Parser("python benchmarks/mpc_yardstick.py", __doc__)
    parser.add_argument("--episodes", type=int, default=2, help="episodes per scenario, tuning and test")
    parser.add_argument("--rates", default="", help="comma-separated Adam step sizes (default: mpc.learning_rate)")
    parser.add_argument("--scenarios", default=",".join(BASELINE_SCENARIOS))
    parser.add_argument("--no-tuning", action="store_true", help="skip the tuning episodes (the first rate is used)")
    parser.add_argument("--set", nargs="*", default=[], help="config overrides (section.field=value)")
    parser.add_argument("--json", help="write the results to this JSON file")
    parser.add_argument("--store", action="store_true",
                        help="store the test episodes' MPC and oracle actions (mpc.store_dir; one rate, --no-tuning)")
    args = parser.parse_args(argv)
    if args.store and (len([r for r in args.rates.split(",") if r]) > 1 or not args.no_tuning):
        parser.error("--store keeps the config's own MPC: give at most one --rates and --no-tuning")
    enable_compilation_cache()
    config = override(Config(), list(args.set))
    rates = [float(r) for r in args.rates.split(",") if r] or [config.mpc.learning_rate]
    config = override(config, [f"mpc.learning_rate={rates[0]}"]) if args.store else config
    settings = mpc.mpc_settings(config.mpc)
    env = make_env(config)
    tuned = load_or_tune_baselines(env, config, None)
    rows = mpc.stack_params([mpc.mpc_params(config.mpc, oracle, rate) for oracle in (False, True) for rate in rates])
    scenario_params = lambda s: env.make_params(scenario_weights={s: 1.0})  # noqa: E731
    start = time.perf_counter()
    first_keys = episode_keys(config, "test", "fixed", args.episodes)
    compiled = mpc.make_mpc_tracer(env, settings).lower(rows, first_keys, scenario_params("fixed")).compile()
    compile_s = time.perf_counter() - start
    print(f"MPC {settings}, rates {rates}, {args.episodes} episodes: compiled in {compile_s:.1f} s", flush=True)

    chosen, tuning = [0, len(rates)], {}
    if not args.no_tuning:
        errors = []
        for scenario in TUNING_SCENARIOS:
            keys = episode_keys(config, "tuning", scenario, args.episodes)
            error, _, _ = fly_rows(env, compiled, rows, keys, scenario_params(scenario))
            errors.append(error.mean(axis=1))
            tuning[scenario] = error.mean(axis=1).tolist()
        average = np.mean(errors, axis=0)  # (P,)
        chosen = [int(np.argmin(average[:len(rates)])), len(rates) + int(np.argmin(average[len(rates):]))]
        print("tuning (mean error over " + ", ".join(TUNING_SCENARIOS) + "): " + ", ".join(
            f"rate {rates[i % len(rates)]:g} {'oracle' if i >= len(rates) else 'MPC'} {average[i]:.4f}"
            for i in range(len(average))), flush=True)

    results = {"settings": settings._asdict(), "rates": rates, "episodes": args.episodes, "compile_s": compile_s,
               "chosen_rates": {"mpc": rates[chosen[0]], "oracle": rates[chosen[1] - len(rates)]}, "tuning": tuning,
               "device": str(jax.devices()[0]), "scenarios": {}}
    steps = env.episode_steps
    print("| scenario | strongest classical | its error | MPC | oracle MPC | bound | ms per step (batch) | "
          "ms per step per episode |")
    print("|---|---|---|---|---|---|---|---|")
    for scenario in [s.strip() for s in args.scenarios.split(",") if s.strip()]:
        keys = episode_keys(config, "test", scenario, args.episodes)
        error, seconds, traces = fly_rows(env, compiled, rows, keys, scenario_params(scenario))
        if args.store:  # one rate: the rows are the config's MPC and oracle, as the comparison flies them
            flown = {name: jax.tree.map(lambda x, i=i: np.asarray(x[i]), traces)
                     for i, name in enumerate((mpc.MPC, mpc.ORACLE_MPC))}
            print(f"stored {mpc.store_mpc(config, scenario, keys, flown)}", flush=True)
        classical = baseline_rows(tuned, scenario, (config.pd.kp, config.pd.kd))
        classical_errors = classical_metrics(env, np.stack(list(classical.values())), keys,
                                             scenario_params(scenario))["mean_error"].mean(axis=1)
        best = int(np.argmin(classical_errors))
        bound = load_stored_bound(config, scenario, keys)
        per_step_ms = 1e3 * seconds / steps
        per_episode_ms = per_step_ms / (len(rows.learning_rate) * args.episodes)
        entry = {"strongest_classical": list(classical)[best], "classical_error": float(classical_errors[best]),
                 "mpc": float(error[chosen[0]].mean()), "oracle": float(error[chosen[1]].mean()),
                 "bound": None if bound is None else float(np.mean(bound)), "seconds": seconds,
                 "ms_per_step_batch": per_step_ms, "ms_per_step_per_episode": per_episode_ms,
                 "all_rows": error.mean(axis=1).tolist()}
        results["scenarios"][scenario] = entry
        bound_text = "-" if bound is None else f"{entry['bound']:.4f}"
        print(f"| {scenario} | {entry['strongest_classical']} | {entry['classical_error']:.4f} | {entry['mpc']:.4f} | "
              f"{entry['oracle']:.4f} | {bound_text} | {per_step_ms:.1f} | {per_episode_ms:.2f} |", flush=True)
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
