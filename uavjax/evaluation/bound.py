"""The optimal-control bound: per test episode, the lowest mean image error of any action sequence found.

    python -m uavjax.bound --scenarios fixed,square --episodes 8 --gains 12,1.2
    python -m uavjax.bound --run runs/F-exp+ach-20261213-031500      # warm start from the run's pd.json
    python -m uavjax.bound --run RUN --agent --scenarios fixed       # ... and from its selected agent

For each test episode of a scenario (the same keys as evaluation: pd_tuning.scenario_keys) the
action sequence is optimised through the differentiable MJX env with the whole target path known:
Adam on pre-tanh actions u (action = tanh u), warm-started from the best PD's actions (or a trained
agent's, `--agent`, where that is better on the episode), every
episode of the batch at once (the loss is a sum over episodes, and Adam is per coordinate, so the
episodes are independent problems). One compiled program: a lax.scan of `check_every` optimiser
steps, each the value_and_grad of evaluation's own rollout (rollout.run_episodes, open loop, with
jax.checkpoint on each env step), reused by a host loop that judges convergence after every chunk.

The causal bound (`--set bound.causal=true`, stored apart): the same optimisation with the gradient
through the state cut at every target jump (rollout.run_episodes cut_at_jump_m = CAUSAL_JUMP_M), so no
error after a jump is differentiated into an action before it: each segment's actions are optimised for
that segment's errors, knowing the current target exactly but neither where the next jump lands nor when.
It is the feasible trajectory of such a controller (an upper bound on its optimum; one that hedges on the
jump distribution could be lower), and equals the bound on paths without jumps. It measures how much of
the blinking bound's headroom is foresight.

The reported bound of an episode is the error of the actions actually replayed through env.step
and scored by evaluation's episode_metrics (failed steps count 2), and the lower of that and the
warm-start PD's replayed actions, so it is never above the PD. It is a feasible trajectory: an
upper bound on the optimum, which a causal controller may not reach (the bound knows the future).

Stored once per plant, scenario and key set under bound.store_dir (default ~/.cache/uavjax/bounds)
as <hash>.json (+ <hash>.npz, the actions); `load_stored_bound(config, scenario, keys)` reads it, from
there or else from the package's store (uavjax/stores/bounds: the bounds of the default plant's test
episodes, copied in from a store this CLI filled; uavjax/stores/README.md says how each was computed).
"""

from __future__ import annotations

import hashlib
import json
import math
import pathlib
import time
import weakref

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
import optax

from uavjax import cli
from uavjax.config import Config, ConfigError, from_dict, keyed_randomization, load_file, override, to_dict
from uavjax.env.tracking import TrackingEnv, make_env
from uavjax.evaluation.baselines import classical_policy
from uavjax.evaluation.pd_tuning import scenario_keys
from uavjax.evaluation.rollout import per_policy_episodes, run_episodes
from uavjax.evaluation.tracking_metrics import episode_metrics, smooth_step_errors
from uavjax.sim.model import file_sha256, resolve_mjcf
from uavjax.training import checkpoint as ckpt
from uavjax.training.compile_cache import enable_compilation_cache

BOUND_FORMAT = 1  # bump when the env or the metric changes what a stored bound means
DEFAULT_STORE = pathlib.Path.home() / ".cache" / "uavjax" / "bounds"
SHIPPED_STORE = pathlib.Path(__file__).resolve().parent.parent / "stores" / "bounds"  # package data, read-only
WARM_START_LIMIT = 0.9999  # |PD action| is clipped to this before arctanh (a saturated PD action is +-1)
CAUSAL_JUMP_M = 0.1  # m per policy step: a target moving more is a jump (the smooth paths move <= 0.02 m per step)


# ----------------------------------------------------------------------------- compiled pieces


def _scenario_params(env: TrackingEnv, scenario: str):
    """EnvParams of one scenario; unknown scenario -> ConfigError."""
    from uavjax.config import SCENARIOS

    if scenario not in SCENARIOS:
        raise ConfigError(f"unknown scenario '{scenario}' (known: {', '.join(SCENARIOS)})")
    return env.make_params(scenario_weights={scenario: 1.0})


def make_warm_start(env: TrackingEnv, policy=classical_policy):
    """jit(fn(policy params (G, ...), keys (N,), params) -> (actions (G, N, T, 2), mean_error (G, N))): closed-loop
    episodes of each controller, by default the classical trackers (gains kp, kd, kff: the PD where kff = 0,
    else the PD+FF; baselines.classical_policy)."""

    def warm_start(policy_params, keys, params):
        def one(trace):
            metrics = episode_metrics(trace, env.config.env.tolerance, env.dt)
            return jnp.swapaxes(trace.action, 0, 1), metrics["mean_error"]

        return jax.vmap(one)(per_policy_episodes(env, policy, policy_params, keys, params))

    return jax.jit(warm_start)


def make_replay(env: TrackingEnv):
    """jit(fn(actions (N, T, 2), keys (N,), params) -> mean_error (N,)): evaluation's metric of open-loop actions."""

    def replay(actions, keys, params):
        trace = run_episodes(env, None, None, keys, params, actions=actions)
        return episode_metrics(trace, env.config.env.tolerance, env.dt)["mean_error"]

    return jax.jit(replay)


def episode_loss(env: TrackingEnv, pre_tanh, keys, params, causal: bool = False):
    """(sum over episodes of the smoothed mean image error, exact per-episode mean error (N,)) of tanh(pre_tanh);
    causal: the gradient is cut at every target jump (the causal bound)."""
    trace = run_episodes(env, None, None, keys, params, actions=jnp.tanh(pre_tanh), remat=True,
                         cut_at_jump_m=CAUSAL_JUMP_M if causal else 0.0)
    smooth = smooth_step_errors(trace)  # (T, N)
    exact = episode_metrics(trace, env.config.env.tolerance, env.dt)["mean_error"]
    return smooth.mean(axis=0).sum(), jax.lax.stop_gradient(exact)


@flax.struct.dataclass
class Carry:
    """The optimiser's state over a batch of N episodes (arrays, so one compiled chunk serves any settings)."""

    pre_tanh: jnp.ndarray  # (N, T, 2) current iterate u; action = tanh(u)
    adam: optax.OptState
    iteration: jnp.ndarray  # () Adam steps taken
    error: jnp.ndarray  # (N,) exact error of the last iterate evaluated
    best_pre_tanh: jnp.ndarray  # (N, T, 2)
    best_error: jnp.ndarray  # (N,) exact error of best_pre_tanh's actions (evaluation's metric through env.step)


ADAM = optax.chain(optax.zero_nans(), optax.scale_by_adam())


def init_carry(pre_tanh) -> Carry:
    """The optimiser's state at a warm start u (N, T, 2)."""
    inf = lambda: jnp.full(pre_tanh.shape[:1], jnp.inf, jnp.float32)  # noqa: E731 (fresh buffers: the carry is donated)
    return Carry(pre_tanh, ADAM.init(pre_tanh), jnp.zeros((), jnp.int32), inf(), jnp.copy(pre_tanh), inf())


def make_chunk(env: TrackingEnv, check_every: int, causal: bool = False):
    """jit(chunk(carry, keys (N,), params, schedule (4,)) -> carry): check_every Adam steps on every episode at once.

    schedule = (learning rate, final fraction, total iterations, warm-up iterations) of a linearly
    warmed-up, cosine-decayed step: arguments, not constants, so changing them reuses the compiled program.
    causal: the gradient is cut at every target jump (episode_loss).
    """
    value_and_grad = jax.value_and_grad(lambda u, keys, params: episode_loss(env, u, keys, params, causal),
                                        has_aux=True)

    def chunk(carry: Carry, keys, params, schedule):
        def one_step(carry: Carry, _):
            (_, error), grad = value_and_grad(carry.pre_tanh, keys, params)
            better = error < carry.best_error
            best_pre_tanh = jnp.where(better[:, None, None], carry.pre_tanh, carry.best_pre_tanh)
            direction, adam = ADAM.update(grad, carry.adam, carry.pre_tanh)
            progress = jnp.minimum(carry.iteration / jnp.maximum(schedule[2], 1.0), 1.0)
            warmup = jnp.minimum((carry.iteration + 1) / jnp.maximum(schedule[3], 1.0), 1.0)
            rate = schedule[0] * warmup * (schedule[1] + (1 - schedule[1]) * 0.5 * (1 + jnp.cos(jnp.pi * progress)))
            return Carry(carry.pre_tanh - rate * direction, adam, carry.iteration + 1, error, best_pre_tanh,
                         jnp.where(better, error, carry.best_error)), None

        return jax.lax.scan(one_step, carry, None, length=check_every)[0]

    return jax.jit(chunk, donate_argnums=0)


_COMPILED: "weakref.WeakKeyDictionary[TrackingEnv, dict]" = weakref.WeakKeyDictionary()


def compiled_chunk(env: TrackingEnv, check_every: int, carry: Carry, keys, params, schedule, causal: bool = False):
    """(compiled chunk, compile seconds): compiled once per env, check_every, causality and shapes, reused by every
    scenario."""
    signature = (check_every, causal, tuple((x.shape, str(x.dtype)) for x in jax.tree.leaves((carry, keys, params))))
    cache = _COMPILED.setdefault(env, {})
    if signature in cache:
        return cache[signature], 0.0
    start = time.perf_counter()
    cache[signature] = make_chunk(env, check_every, causal).lower(carry, keys, params, schedule).compile()
    return cache[signature], time.perf_counter() - start


def _schedule(bound_config, chunks: int):
    """(learning rate, final fraction, total iterations, warm-up iterations) of `chunks` compiled chunks."""
    total = chunks * bound_config.check_every
    return jnp.array([bound_config.learning_rate, bound_config.final_lr_fraction, total,
                      max(1.0, bound_config.warmup_fraction * total)], jnp.float32)


def optimise_actions(env: TrackingEnv, bound_config, warm_actions, keys, params, log=None) -> dict:
    """Adam from warm_actions (N, T, 2): best actions, their error, iterations, last relative improvement, timing.

    An episode has converged when its best error improved by less than bound.tolerance (relative)
    over the last chunk and its last iterate is within 10 x tolerance of the best (not oscillating).
    """
    chunks = max(1, math.ceil(bound_config.iterations / bound_config.check_every))
    schedule = _schedule(bound_config, chunks)
    warm = jnp.arctanh(jnp.clip(jnp.asarray(warm_actions, jnp.float32), -WARM_START_LIMIT, WARM_START_LIMIT))
    carry = init_carry(warm)
    compiled, compile_s = compiled_chunk(env, bound_config.check_every, carry, keys, params, schedule,
                                         bound_config.causal)
    start = time.perf_counter()
    previous, converged = None, np.zeros(len(warm), bool)
    relative = np.full(len(warm), np.inf)
    index = 0
    while index < chunks:
        carry = compiled(carry, keys, params, schedule)
        index += 1
        if index == 1 and bound_config.time_budget_s > 0:  # the first chunk's time says how many fit the budget
            jax.block_until_ready(carry.best_error)
            chunk_s = time.perf_counter() - start
            fitting = max(1, int(bound_config.time_budget_s // max(chunk_s, 1e-9)))
            if fitting < chunks:
                chunks = fitting
                schedule = _schedule(bound_config, chunks)
                if log is not None:
                    log(f"  time budget {bound_config.time_budget_s:g} s: {chunks * bound_config.check_every} "
                        f"iterations fit ({chunk_s:.1f} s per {bound_config.check_every}); schedule shortened")
        best, last = (np.asarray(x, np.float64) for x in jax.device_get((carry.best_error, carry.error)))
        if previous is not None:
            relative = np.where(np.isfinite(previous), (previous - best) / np.maximum(previous, 1e-12), np.inf)
        previous = best
        converged = (relative < bound_config.tolerance) & ((last - best) / np.maximum(best, 1e-12)
                                                           < 10 * bound_config.tolerance)
        if log is not None:
            log(f"  iteration {int(carry.iteration):4d}: mean best error {best.mean():.5f}, last iterate "
                f"{last.mean():.5f}, largest last relative improvement {np.max(relative):.2e}, "
                f"converged {int(converged.sum())}/{len(converged)}")
        if converged.all():
            break
    return {
        "actions": np.tanh(np.asarray(jax.device_get(carry.best_pre_tanh))),
        "optimiser_error": previous,
        "iterations": int(carry.iteration),
        "relative_improvement": relative,
        "converged": converged,
        "compile_s": compile_s,
        "optimise_s": time.perf_counter() - start,
    }


def compute_bound(env: TrackingEnv, config: Config, scenario: str, keys, warm_gains, log=None,
                  warm_actor=None) -> dict:
    """The bound of each episode (keys (N,)) of a scenario, warm-started from the best of warm_gains (G, 2 or 3)
    and, where given, warm_actor = (policy, actor params): a trained agent's closed-loop episodes (row G).

    Per episode: the lower of the optimised actions' error (evaluation's metric of those actions run
    through env.step, in the optimiser's program) and the best warm-start controller's closed-loop error.
    """
    params = _scenario_params(env, scenario)
    gains = np.asarray(warm_gains, np.float32)
    gains = gains.reshape(-1, gains.shape[-1] if gains.ndim else 2)
    gains = np.concatenate([gains, np.zeros((len(gains), 3 - gains.shape[1]), np.float32)], axis=1)  # kff 0: a PD
    pd_actions, pd_errors = jax.device_get(make_warm_start(env)(jnp.asarray(gains), keys, params))
    if warm_actor is not None:
        policy, actor = warm_actor
        batch = jax.tree.map(lambda x: np.asarray(x)[None], actor)
        actor_actions, actor_errors = jax.device_get(make_warm_start(env, policy)(batch, keys, params))
        pd_actions = np.concatenate([pd_actions, actor_actions])
        pd_errors = np.concatenate([pd_errors, actor_errors])
    pd_errors = np.asarray(pd_errors, np.float64)
    best_gain = np.argmin(pd_errors, axis=0)  # (N,)
    episodes = np.arange(len(best_gain))
    warm = pd_actions[best_gain, episodes]  # (N, T, 2)
    found = optimise_actions(env, config.bound, warm, keys, params, log)
    pd_best = pd_errors[best_gain, episodes]
    keep_pd = pd_best <= found["optimiser_error"]
    return {
        "scenario": scenario,
        "episodes": int(len(best_gain)),
        "bound": np.where(keep_pd, pd_best, found["optimiser_error"]),
        "actions": np.where(keep_pd[:, None, None], warm, found["actions"]).astype(np.float32),
        "pd_errors": pd_errors,  # (G, N) closed-loop PD errors
        "warm_gains": gains,
        "warm_gain_index": best_gain,
        "pd_kept": keep_pd,
        "iterations": found["iterations"],
        "relative_improvement": found["relative_improvement"],
        "converged": found["converged"],
        "compile_s": found["compile_s"],
        "optimise_s": found["optimise_s"],
        "settings": to_dict(config)["bound"],
    }


def replay_error(env: TrackingEnv, scenario: str, actions, keys) -> np.ndarray:
    """(N,) evaluation's mean image error of actions (N, T, 2) replayed open loop through env.step."""
    return np.asarray(jax.device_get(make_replay(env)(jnp.asarray(actions), keys, _scenario_params(env, scenario))))


# ----------------------------------------------------------------------------- storage


def _key_bytes(keys) -> bytes:
    keys = jax.random.key_data(keys) if jax.dtypes.issubdtype(keys.dtype, jax.dtypes.prng_key) else keys
    return np.ascontiguousarray(np.asarray(jax.device_get(keys), np.uint32)).tobytes()


def bound_identity(config: Config, scenario: str, keys) -> dict:
    """What a stored bound depends on: the MJCF's contents, the env/flight/disturbance/randomization config, scenario, keys."""
    sections = to_dict(config)
    env = {k: v for k, v in sections["env"].items() if k not in ("mjcf_path", "trajectory_csv", "scenario_weights")}
    identity = {"format": BOUND_FORMAT, "scenario": scenario,
                "mjcf_sha256": file_sha256(resolve_mjcf(config.env.mjcf_path)),
                "env": env, "flight": sections["flight"], "disturbance": sections["disturbance"],
                "randomization": keyed_randomization(config),
                "keys_sha256": hashlib.sha256(_key_bytes(keys)).hexdigest()}
    if scenario == "csv":
        identity["trajectory_sha256"] = file_sha256(config.env.trajectory_csv)
    if config.bound.causal:  # another quantity, stored apart (the non-causal bound's key is unchanged)
        identity["causal_jump_m"] = CAUSAL_JUMP_M
    return identity


def bound_hash(config: Config, scenario: str, keys) -> str:
    """The store key of a bound: sha256 of bound_identity (first 24 hex digits)."""
    text = json.dumps(bound_identity(config, scenario, keys), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def store_directory(config: Config) -> pathlib.Path:
    """bound.store_dir, or ~/.cache/uavjax/bounds."""
    return pathlib.Path(config.bound.store_dir).expanduser() if config.bound.store_dir else DEFAULT_STORE


PER_EPISODE = ("bound", "pd_kept", "relative_improvement", "converged", "warm_gain_index")


def load_stored_result(config: Config, scenario: str, keys) -> dict | None:
    """The stored bound record of (plant, scenario, keys) with its actions (bound.store_dir first, then the
    package's store), or None."""
    name = bound_hash(config, scenario, keys)
    stems = [folder / name for folder in (store_directory(config), SHIPPED_STORE)]
    stem = next((s for s in stems if s.with_suffix(".json").is_file() and s.with_suffix(".npz").is_file()), None)
    if stem is None:
        return None
    record = ckpt.read_json(stem.with_suffix(".json"))
    with np.load(stem.with_suffix(".npz")) as data:
        record["actions"] = data["actions"]
    for name in PER_EPISODE:
        record[name] = np.asarray(record[name])
    return record


def load_stored_bound(config: Config, scenario: str, keys) -> np.ndarray | None:
    """Per-episode bound (N,) mean image errors stored for (plant, scenario, keys), or None if not computed.

    Episodes whose optimisation did not converge are still feasible (upper bounds on the optimum);
    load_stored_result(...)["converged"] says which, for the tables' flag.
    """
    record = load_stored_result(config, scenario, keys)
    return None if record is None else np.asarray(record["bound"], np.float64)


def load_stored_bound_table(config: Config, scenario: str, keys) -> dict | None:
    """{"bound": (N,) mean image errors, "converged": (N,) bool} stored for (plant, scenario, keys), or None: what
    the comparison tables show (a bound whose optimiser did not converge everywhere is marked there)."""
    record = load_stored_result(config, scenario, keys)
    if record is None:
        return None
    return {"bound": np.asarray(record["bound"], np.float64), "converged": np.asarray(record["converged"], bool)}


def causal_config(config: Config) -> Config:
    """config with bound.causal on: the key (and the optimisation) of the causal bound."""
    return override(config, ["bound.causal=true"])


def load_stored_causal_bound_table(config: Config, scenario: str, keys) -> dict | None:
    """load_stored_bound_table of the causal bound (bound.causal: no action prepares for a target jump), or None."""
    return load_stored_bound_table(causal_config(config), scenario, keys)


def store_bound(config: Config, result: dict, keys) -> pathlib.Path:
    """Writes result (compute_bound's) to the store, keeping per episode the lower of it and any stored bound."""
    old = load_stored_result(config, result["scenario"], keys)
    result = dict(result)
    if old is not None and len(old["bound"]) == len(result["bound"]):
        older = old["bound"] < result["bound"]
        for name in PER_EPISODE:
            result[name] = np.where(older, old[name], result[name])
        result["actions"] = np.where(older[:, None, None], old["actions"], result["actions"])
    stem = store_directory(config) / bound_hash(config, result["scenario"], keys)
    stem.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(stem.with_suffix(".npz"), actions=result["actions"])
    record = {"identity": bound_identity(config, result["scenario"], keys),
              **{k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in result.items() if k != "actions"}}
    ckpt.write_json(stem.with_suffix(".json"), record)
    return stem.with_suffix(".json")


# ----------------------------------------------------------------------------- CLI


def summary_row(result: dict) -> dict:
    """Means over episodes and the convergence flag of one scenario's bound."""
    warm_errors = np.mean(np.asarray(result["pd_errors"], np.float64), axis=1)  # (G [+ 1 agent],)
    classical = len(np.atleast_2d(np.asarray(result["warm_gains"])))  # rows of gains; an agent after them
    best_warm = float(np.min(warm_errors[:classical]))  # the best classical warm-start tracker on average
    bound = float(np.mean(result["bound"]))
    converged = np.asarray(result["converged"], bool)
    agent = {"agent": float(warm_errors[classical])} if len(warm_errors) > classical else {}
    return {"scenario": result["scenario"], "episodes": int(result["episodes"]), "pd": best_warm, **agent, "bound": bound,
            "reduction_percent": 100 * (best_warm - bound) / best_warm if best_warm > 0 else float("nan"),
            "iterations": int(result["iterations"]),
            "last_relative_improvement": float(np.max(result["relative_improvement"])),
            "converged_episodes": int(converged.sum()), "pd_kept_episodes": int(np.sum(result["pd_kept"])),
            "flag": "ok" if converged.all() else f"NOT CONVERGED ({int((~converged).sum())} of {len(converged)})"}


def print_table(rows: list[dict], causal: bool = False) -> None:
    """The bound table: an upper bound on the optimum (a feasible trajectory), non-causal unless causal."""
    print("bound = lowest mean image error found with the target path known (a feasible trajectory: an upper "
          "bound on the optimum; " + ("causal: the gradient is cut at every target jump, so no action prepares for "
                                       "a jump)" if causal else "non-causal)"))
    print("PD = the best classical warm-start tracker (--gains) on average over the episodes; agent = the run's "
          "selected agent (--agent), also a warm start; PD kept = episodes where a warm start beat the optimiser")
    print(f"{'scenario':9s} {'N':>4s} {'PD':>8s} {'agent':>8s} {'bound':>8s} {'red. %':>7s} {'iters':>6s} {'last rel':>9s} "
          f"{'conv.':>6s} {'PD kept':>7s}  flag")
    for r in rows:
        agent = f"{r['agent']:8.4f}" if "agent" in r else f"{'-':>8s}"
        print(f"{r['scenario']:9s} {r['episodes']:4d} {r['pd']:8.4f} {agent} {r['bound']:8.4f} {r['reduction_percent']:7.1f} "
              f"{r['iterations']:6d} {r['last_relative_improvement']:9.2e} {r['converged_episodes']:3d}/{r['episodes']:<2d} "
              f"{r['pd_kept_episodes']:7d}  {r['flag']}")


def run_agent(run_dir: pathlib.Path, config: Config, env: TrackingEnv) -> tuple:
    """(policy, actor params) of a run's selected agent (selection.json's choice; else its last pool snapshot)."""
    from uavjax.evaluation.selection import actor_policy_for
    from uavjax.training.rundir import RunDir

    run = RunDir(run_dir)
    actors, info = run.pool()
    index = run.selection()["chosen"] if run.has("selection.json") else len(info) - 1
    return actor_policy_for(config, env), jax.tree.map(lambda x: np.asarray(x[index]), actors)


def warm_start_gains(args, env: TrackingEnv, config: Config) -> np.ndarray:
    """(G, 3) kp, kd, kff: --gains (kp,kd for a PD, kp,kd,kff for a PD+FF), else the run's pd.json, else
    pd_tuning.tune_pd; the default PD is always added."""
    rows = []
    for text in args.gains or []:
        try:
            values = [float(v) for v in text.split(",")]
        except ValueError:
            values = []
        if len(values) not in (2, 3) or not np.all(np.isfinite(values)):
            raise ConfigError(f"--gains takes kp,kd or kp,kd,kff (finite numbers), got {text!r}")
        rows.append(values + [0.0] * (3 - len(values)))
    if args.run:
        rows.append(list(ckpt.read_json(pathlib.Path(args.run) / "pd.json")["tuned_gains"])[:2] + [0.0])
    if not rows:
        from uavjax.evaluation.pd_tuning import tune_pd

        rows.append([float(g) for g in tune_pd(env, config)[0]][:2] + [0.0])
    rows.append([config.pd.kp, config.pd.kd, 0.0])
    return np.asarray(rows, np.float32)


def main(argv=None) -> int:
    """CLI: compute (or read from the store) the bound of each scenario and print the table."""
    if not jax.config.jax_compilation_cache_dir:
        enable_compilation_cache()
    parser = cli.Parser("python -m uavjax.bound", __doc__)
    parser.add_argument("--config", help="TOML or JSON file of overrides")
    parser.add_argument("--set", nargs="*", default=[], metavar="SECTION.FIELD=VALUE", help="config overrides")
    parser.add_argument("--run", help="run directory: its config.json and pd.json (warm-start gains)")
    parser.add_argument("--agent", action="store_true",
                        help="also warm-start from the --run's selected agent (selection.json; else its last snapshot)")
    parser.add_argument("--scenarios", default="fixed,square,blinking,circle", help="comma-separated scenarios")
    parser.add_argument("--episodes", type=int, help="episodes per scenario (default bound.episodes or eval.episodes)")
    parser.add_argument("--gains", action="append", metavar="KP,KD[,KFF]",
                        help="warm-start PD (or PD+FF with KFF) gains (repeatable)")
    parser.add_argument("--store", help="store directory (default bound.store_dir or ~/.cache/uavjax/bounds)")
    parser.add_argument("--recompute", action="store_true", help="optimise even where a bound is stored")
    parser.add_argument("--verify", action="store_true",
                        help="replay the stored actions through env.step and print the largest difference to the bound")
    parser.add_argument("--json", help="write the table rows to this JSON file")
    return cli.run(parser, _bound_cli, argv)


def _bound_cli(args) -> int:
    """The CLI's work on parsed arguments."""
    if args.json:
        cli.writable_file(args.json, "--json")
    config = Config()
    if args.run:
        config = from_dict(ckpt.read_json(pathlib.Path(args.run) / "config.json")["config"])
    if args.config:
        config = override(config, load_file(args.config))
    config = override(config, list(args.set) + ([f"bound.store_dir={args.store}"] if args.store else []))
    if args.episodes is not None and args.episodes < 1:
        raise ConfigError(f"--episodes must be positive, got {args.episodes}")
    episodes = args.episodes or config.bound.episodes or config.eval.episodes
    scenarios = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    env = make_env(config)
    for scenario in scenarios:
        _scenario_params(env, scenario)  # unknown scenario / csv without a trajectory: fail before any work
    if args.agent and not args.run:
        raise ConfigError("--agent warm-starts from a run's selected agent: give the run with --run")
    warm_actor = run_agent(pathlib.Path(args.run), config, env) if args.agent else None
    gains = None
    rows = []
    for scenario in scenarios:
        keys = scenario_keys(config.eval.seed, scenario, episodes)
        stored = None if args.recompute else load_stored_result(config, scenario, keys)
        if stored is None:
            gains = warm_start_gains(args, env, config) if gains is None else gains
            print(f"{scenario}: optimising {episodes} episodes from classical gains (kp, kd, kff) "
                  f"{', '.join(f'({kp:g}, {kd:g}, {kff:g})' for kp, kd, kff in gains)}", flush=True)
            result = compute_bound(env, config, scenario, keys, gains, log=lambda line: print(line, flush=True),
                                   warm_actor=warm_actor)
            path = store_bound(config, result, keys)
            print(f"{scenario}: compile {result['compile_s']:.1f} s, optimise {result['optimise_s']:.1f} s "
                  f"({result['iterations']} iterations); stored {path}", flush=True)
            stored = load_stored_result(config, scenario, keys)
        rows.append(summary_row(stored))
        if args.verify:
            replayed = replay_error(env, scenario, stored["actions"], keys)
            rows[-1]["replay_difference"] = float(np.max(np.abs(replayed - stored["bound"])))
            print(f"{scenario}: replayed actions differ from the stored bound by at most "
                  f"{rows[-1]['replay_difference']:.1e}", flush=True)
    print_table(rows, config.bound.causal)
    if args.json:
        ckpt.write_json(pathlib.Path(args.json), {"rows": rows})
    return 0
