"""Head to head on the same env: uavjax's TD3 loop vs brax's own SAC and PPO (brax Env API).

    python benchmarks/brax_head_to_head.py --size gpu           # one H100, 2M env steps each
    python benchmarks/brax_head_to_head.py --size cpu           # this CPU, small budget
    python benchmarks/brax_head_to_head.py --smoke              # tiny, for the test suite

Same process, same machine, same env-step budget for every algorithm. brax 0.14.2 ships apg,
ars, bc, es, ppo and sac (no TD3), so SAC is the off-policy peer and PPO the reference.

- ours: benchmarks/time_to_solve.run over the whole budget (FM-multistage, achievement reward,
  PD-guided exploration), its learning curve = the latest snapshot's test errors.
- brax sac / ppo: brax.training.agents.<algo>.train on uavjax.interop.brax_training.StageEnv (the
  TrackingEnv with the FM one-stage scenario mix and the same reward kind), same num_envs, network
  width and updates per env step (SAC) as ours. brax's own periodic evaluation is wrapped to keep
  a copy of the policy parameters and the time it took; afterwards every kept policy is scored
  with uavjax's evaluator on the same test episodes (fixed, square) as the tuned PD.

Wall-clock on the curves is training-only: compile included, evaluation time subtracted (ours:
its periodic evaluation; brax: its own evaluator plus the copy). "to PD" = the first point at
which the policy's test error is below the tuned PD's on fixed, on square, and on both.
"""

from __future__ import annotations

import functools
import json
import pathlib
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
for path in (ROOT, ROOT / "benchmarks"):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import time_to_solve as tts  # noqa: E402
from uavjax import cli  # noqa: E402
from uavjax.env.tracking import TrackingEnv  # noqa: E402
from uavjax.interop.brax_training import StageEnv, brax_policy, ensure_brax_compat  # noqa: E402

BUDGETS = {"gpu": 2_000_000, "cpu": 40_000, "smoke": 240}
EVALS = {"gpu": 20, "cpu": 5, "smoke": 2}


def brax_settings(size: str, config) -> dict:
    """Per-algorithm brax.train keyword arguments matched to our config's sizes."""
    t, d = config.train, config.td3
    hidden = tuple(d.hidden_sizes)
    sac = dict(num_envs=t.num_envs, batch_size=d.batch_size, grad_updates_per_step=max(1, int(t.updates_per_step)),
               learning_rate=3e-4, discounting=d.gamma, tau=d.tau, min_replay_size=min(t.warmup_env_steps, 8192),
               max_replay_size=d.buffer_size, normalize_observations=True, reward_scaling=1.0,
               hidden=hidden)
    ppo = dict(num_envs=t.num_envs, batch_size=max(1, t.num_envs // 4), num_minibatches=4, unroll_length=20,
               num_updates_per_batch=4, learning_rate=3e-4, entropy_cost=1e-3, discounting=0.97,
               normalize_observations=True, reward_scaling=1.0, hidden=hidden)
    if size == "smoke":
        sac.update(min_replay_size=32, max_replay_size=4096)
        ppo.update(batch_size=4, num_minibatches=1, unroll_length=5, num_updates_per_batch=1)
    return {"sac": sac, "ppo": ppo}


class PolicyRecorder:
    """Wraps brax.training.acting.Evaluator.run_evaluation to keep (params, time) of every evaluation."""

    def __init__(self):
        self.params, self.times, self.eval_s, self.steps = [], [], [], []

    def __enter__(self):
        from brax.training import acting

        self._acting, self._original = acting, acting.Evaluator.run_evaluation
        recorder = self

        def run_evaluation(evaluator, policy_params, training_metrics, aggregate_episodes=True):
            tick = time.perf_counter()
            out = recorder._original(evaluator, policy_params, training_metrics, aggregate_episodes)
            recorder.params.append(jax.device_get(policy_params))
            recorder.times.append(tick)
            recorder.eval_s.append(time.perf_counter() - tick)
            return out

        acting.Evaluator.run_evaluation = run_evaluation
        return self

    def __exit__(self, *exc):
        self._acting.Evaluator.run_evaluation = self._original

    def progress(self, step, metrics):
        """brax progress_fn: the env-step count of the evaluation just recorded."""
        self.steps.append(int(step))


def run_brax(algo: str, env: TrackingEnv, stage_env, settings: dict, budget: int, num_evals: int) -> dict:
    """Trains one brax algorithm; returns its kept policies, env steps and training-only times."""
    if algo == "sac":
        from brax.training.agents.sac import networks, train as trainer

        hidden = settings.pop("hidden")
        factory = functools.partial(networks.make_sac_networks, hidden_layer_sizes=hidden)
    else:
        from brax.training.agents.ppo import networks, train as trainer

        hidden = settings.pop("hidden")
        factory = functools.partial(networks.make_ppo_networks, policy_hidden_layer_sizes=hidden,
                                    value_hidden_layer_sizes=hidden)
    start = time.perf_counter()
    with PolicyRecorder() as recorder:
        make_policy, _, _ = trainer.train(stage_env, num_timesteps=budget, episode_length=env.episode_steps,
                                          num_evals=num_evals, num_eval_envs=16, network_factory=factory,
                                          progress_fn=recorder.progress, seed=0, **settings)
    total = time.perf_counter() - start
    eval_before = np.cumsum([0.0] + recorder.eval_s[:-1])
    train_wall = [t - start - e for t, e in zip(recorder.times, eval_before)]
    count = min(len(recorder.params), len(recorder.steps))
    return {"make_policy": make_policy, "params": recorder.params[:count], "env_steps": recorder.steps[:count],
            "train_wall_s": train_wall[:count], "total_wall_s": total, "eval_s": float(sum(recorder.eval_s))}


def score_policies(env: TrackingEnv, config, make_policy, params_list) -> list[dict]:
    """Test errors (fixed, square) of each kept brax policy, with uavjax's evaluator and the PD's keys."""
    names, key_sets, param_sets = tts.episode_sets(env, config)
    tests = [i for i, n in enumerate(names) if n.startswith("test/")]
    key_sets = key_sets[jnp.asarray(tests)]
    param_sets = jax.tree.map(lambda x: x[jnp.asarray(tests)], param_sets)
    evaluate = jax.jit(tts.make_set_evaluator(env, brax_policy(make_policy)))
    out = []
    for params in params_list:  # one at a time: brax's params are small; keeps memory flat
        stacked = jax.tree.map(lambda x: jnp.asarray(x)[None], params)
        errors = np.asarray(jax.device_get(evaluate(stacked, key_sets, param_sets)["mean_error"]))[:, 0].mean(axis=1)
        out.append({s: float(errors[i]) for i, s in enumerate(tts.TEST_SCENARIOS)})
    return out


def first_below(curve: list[dict], pd: dict, which) -> dict | None:
    """The first curve point whose errors beat the PD on the scenarios in `which`."""
    for point in curve:
        if all(point["errors"][s] < pd[s] for s in which):
            return point
    return None


def reach_table(results: dict, pd: dict) -> str:
    """Markdown: budget, wall-clock, best errors and the time / steps to the tuned PD's error."""
    lines = ["| algorithm | env steps | training wall s | best fixed | best square | to PD fixed: steps / s | "
             "to PD square: steps / s | to PD both: steps / s |", "|---|---|---|---|---|---|---|---|"]

    def cell(point):
        return "not reached" if point is None else f"{point['env_steps']:,} / {point['train_wall_s']:.1f}"

    for algo, r in results.items():
        if "error" in r:
            lines.append(f"| {algo} | failed: {r['error'][:120]} |||||||")
            continue
        curve = r["curve"]
        lines.append(f"| {algo} | {r['env_steps']:,} | {r['train_wall_s']:.1f} | "
                     f"{min(p['errors']['fixed'] for p in curve):.4f} | {min(p['errors']['square'] for p in curve):.4f} | "
                     f"{cell(first_below(curve, pd, ('fixed',)))} | {cell(first_below(curve, pd, ('square',)))} | "
                     f"{cell(first_below(curve, pd, ('fixed', 'square')))} |")
    return "\n".join(lines)


def curves_table(results: dict) -> str:
    """Markdown: every algorithm's learning curve (test errors vs env steps and training wall-clock)."""
    lines = ["| algorithm | env steps | training wall s | fixed | square |", "|---|---|---|---|---|"]
    for algo, r in results.items():
        for p in r.get("curve", []):
            lines.append(f"| {algo} | {p['env_steps']:,} | {p['train_wall_s']:.1f} | {p['errors']['fixed']:.4f} "
                         f"| {p['errors']['square']:.4f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    """CLI: runs the algorithms in turn, prints the tables, writes --json after each."""
    parser = cli.Parser("python benchmarks/brax_head_to_head.py", __doc__.split("\n\n")[0])
    parser.add_argument("--size", choices=sorted(tts.SIZES), default=None)
    parser.add_argument("--smoke", action="store_true")
    parser.add_argument("--env-steps", type=int, default=None, help="env-step budget of every algorithm")
    parser.add_argument("--algos", default="ours,sac,ppo")
    parser.add_argument("--evals", type=int, default=None, help="evaluation points per algorithm")
    parser.add_argument("--set", nargs="*", default=[], metavar="SECTION.FIELD=VALUE")
    parser.add_argument("--ours-json", help="take 'ours' from a time_to_solve.py --no-stop --json result of the "
                        "same budget (same session) instead of training it again")
    parser.add_argument("--json")
    args = parser.parse_args(argv)
    size = "smoke" if args.smoke else (args.size or ("gpu" if jax.default_backend() == "gpu" else "cpu"))
    if args.smoke:
        jax.config.update("jax_disable_most_optimizations", True)
    budget = args.env_steps or BUDGETS[size]
    num_evals = args.evals or EVALS[size]
    config = tts.method_config(size, [f"train.total_env_steps={budget}"] + args.set)
    patched = ensure_brax_compat()
    print(f"# brax head to head  size {size}  budget {budget:,} env steps  jax {jax.__version__}  "
          f"{jax.devices()[0].device_kind}  device_put_replicated shim {'on' if patched else 'not needed'}", flush=True)
    env = TrackingEnv(config)
    _, pd = tts.pd_baseline(env, config, ",".join(map(str, tts.TUNED_PD_GAINS)))
    print(f"tuned PD test error: fixed {pd['fixed']:.4f}  square {pd['square']:.4f}", flush=True)
    results: dict = {}
    meta = {"size": size, "budget": budget, "jax": jax.__version__, "device": jax.devices()[0].device_kind,
            "pd_errors": pd, "shim": patched}

    def dump():
        if args.json:
            clean = {a: {k: v for k, v in r.items() if k not in ("make_policy", "params")} for a, r in results.items()}
            pathlib.Path(args.json).write_text(json.dumps({"meta": meta, "results": clean}, indent=2))

    for algo in [a.strip() for a in args.algos.split(",") if a.strip()]:
        tick = time.perf_counter()
        try:
            if algo == "ours" and args.ours_json:
                r = json.loads(pathlib.Path(args.ours_json).read_text())
                curve = [{"env_steps": p["env_steps"], "train_wall_s": p["train_wall_s"], "errors": p["latest"]}
                         for p in r["curve"]]
                results[algo] = {"env_steps": r["env_steps_run"], "train_wall_s": curve[-1]["train_wall_s"],
                                 "total_wall_s": r["total_wall_s"], "curve": curve, "timing": r["timing"],
                                 "from": args.ours_json}
            elif algo == "ours":
                every = max(1, sum(tts.epochs_per_stage(config, tts.stages(config))) // num_evals)
                r = tts.run(config, eval_every=every, stop_when_solved=False, log=lambda m: None)
                curve = [{"env_steps": p["env_steps"], "train_wall_s": p["train_wall_s"], "errors": p["latest"]}
                         for p in r["curve"]]
                results[algo] = {"env_steps": r["env_steps_run"], "train_wall_s": curve[-1]["train_wall_s"],
                                 "total_wall_s": time.perf_counter() - tick, "curve": curve,
                                 "timing": r["timing"]}
            else:
                settings = brax_settings(size, config)[algo]
                stage_env = StageEnv(env, env.make_params(scenario_weights=dict(config.curriculum.moving_weights)))
                r = run_brax(algo, env, stage_env, settings, budget, num_evals)
                errors = score_policies(env, config, r["make_policy"], r["params"])
                curve = [{"env_steps": s, "train_wall_s": w, "errors": e}
                         for s, w, e in zip(r["env_steps"], r["train_wall_s"], errors)]
                results[algo] = {"env_steps": r["env_steps"][-1] if r["env_steps"] else 0,
                                 "train_wall_s": curve[-1]["train_wall_s"] if curve else float("nan"),
                                 "total_wall_s": r["total_wall_s"], "eval_s": r["eval_s"], "curve": curve}
        except Exception as error:  # report and go on with the next algorithm
            results[algo] = {"error": f"{type(error).__name__}: {str(error)[:1500]}"}
            import traceback

            traceback.print_exc()
        print(f"{algo}: done in {time.perf_counter() - tick:.1f} s", flush=True)
        dump()
    print()
    print(reach_table(results, pd))
    print()
    print(curves_table(results))
    dump()
    return 0 if all("error" not in r for r in results.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
