"""Model-predictive tracking: the next H actions optimised through the same MJX env at every policy step.

    tracer = make_mpc_tracer(env, mpc_settings(config))     # jit: settings rows (P,) x episodes -> Trace (P, T, N)
    trace = tracer(stack_params([mpc_params(config), mpc_params(config, oracle=True)]), keys, env_params)

At each replanning (every mpc.replan_every policy steps) the controller takes mpc.iterations Adam steps
on the pre-tanh actions u (H, 2) of its plan (action = tanh u) on the cost

    mean over the horizon of smooth_step_errors + action_rate_weight x mean |a_k - a_(k-1)|^2

(the test metric, smoothed at 0 as the bound's and the refinement's losses) of the plan flown through
env.step (rollout.run_episodes, open loop) from the vehicle's current state, as an onboard estimator
gives it, under the nominal plant: no wind, gusts or sensing faults, the MJCF's dynamics. The target it
predicts is what the camera gives: the point on the target plane seen at the observation's image offset,
moving at the observation's target-velocity estimate (the PD+FF's), constant over the horizon, flown as
the env's waypoint ("csv") path. The oracle (MPCParams.oracle = 1) flies the target's true path instead.
The plan is the controller's carried state, warm-started from the previous one shifted by a step (its
last action repeated; the first plan is the seen offset at unit gain); the best iterate of each replanning
is kept (never worse than the warm start on the predicted cost) and its first action applied. Iteration
counts are fixed: a vmapped while-loop would run as long as its slowest episode.

Stored (mpc_traces): the flown actions per plant, scenario, episode keys and mpc settings under mpc.store_dir
(default ~/.cache/uavjax/mpc), then the package's uavjax/stores/mpc; a comparison replays stored actions open loop
(cheap) and flies MPC only where none are stored and mpc.enabled.

Episodes are vmapped, and so are rows of MPCParams (learning rate, action-rate weight, oracle): MPC and
the oracle, or a tuning grid of step sizes, fly the same episodes in one compiled program.
"""

from __future__ import annotations

import hashlib
import json
import pathlib
import weakref
from typing import NamedTuple

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
import optax

from uavjax.config import DisturbanceConfig, MPCConfig, override, to_dict
from uavjax.env import observation as ob
from uavjax.env.disturbances import make_disturbance_params
from uavjax.env.randomization import nominal_dynamics
from uavjax.env.targets import SCENARIO_IDS
from uavjax.evaluation.bound import bound_identity
from uavjax.evaluation.rollout import Trace, episode_record, run_episodes, start_states, step_record, trace_of
from uavjax.evaluation.tracking_metrics import smooth_step_errors
from uavjax.training import checkpoint as ckpt

MPC, ORACLE_MPC = "MPC", "MPC oracle"  # the comparison's row names
FORESIGHT = (ORACLE_MPC,)  # rows that know the target's future: shown, never the strongest classical tracker
ADAM = optax.chain(optax.zero_nans(), optax.scale_by_adam())


class MPCSettings(NamedTuple):
    """What shapes the compiled program (static): plan length, Adam steps per replanning, steps between them."""

    horizon_steps: int
    iterations: int
    replan_every: int = 1


@flax.struct.dataclass
class MPCParams:
    """What may change without recompiling (leaves; a leading axis makes rows of settings)."""

    learning_rate: jnp.ndarray  # () Adam step on the pre-tanh actions
    action_rate_weight: jnp.ndarray  # () cost weight of the squared action change
    oracle: jnp.ndarray  # () 1.0: the target's true future path; 0.0: the camera's estimate at constant velocity


def mpc_settings(config: MPCConfig) -> MPCSettings:
    """The static settings of the config's mpc section."""
    return MPCSettings(config.horizon_steps, config.iterations, config.replan_every)


def mpc_params(config: MPCConfig, oracle: bool = False, learning_rate: float | None = None) -> MPCParams:
    """The leaves of the config's mpc section (learning_rate: another step size, as a tuning row)."""
    rate = config.learning_rate if learning_rate is None else learning_rate
    return MPCParams(np.float32(rate), np.float32(config.action_rate_weight), np.float32(oracle))


def stack_params(rows: list[MPCParams]) -> MPCParams:
    """Rows of MPCParams stacked on a leading axis (P,)."""
    return jax.tree.map(lambda *xs: np.stack(xs), *rows)


def predicted_target(env, state, horizon_steps: int, waypoints: int):
    """(waypoint times (W,) s, waypoints (W, 2) m from the centre, position (3,) m): the target the camera gives,
    on the plane x = standoff at the seen offset, moving at the observed velocity estimate over the horizon."""
    config = env.config.env
    qpos = state.pipeline_state.qpos
    position = ob.target_on_plane(qpos[:3], qpos[3:7], jnp.asarray(env.quad.camera_offset_m, jnp.float32),
                                  ob.obs_field(state.obs, "image_offset"), env.tan_half_fov, config.camera_stabilized,
                                  config.standoff_m)
    velocity = ob.obs_field(state.obs, "target_velocity") * config.max_speed_m_s  # (2,) m/s
    fraction = jnp.linspace(0.0, 1.0, waypoints)
    span_s = horizon_steps * env.dt
    times = state.info["time_s"] + fraction * span_s
    yz = position[1:] - env.centre + fraction[:, None] * velocity * span_s
    return times, yz, position


def prediction_model(env, state, params, mpc: MPCParams, horizon_steps: int):
    """(state, EnvParams) a plan is flown from: the vehicle's state under the nominal plant, the target the camera
    predicts (the oracle: its true path)."""
    scenarios = params.scenarios
    times, yz, position = predicted_target(env, state, horizon_steps, scenarios.trajectory_t_s.shape[0])
    pick = lambda true, predicted: jnp.where(mpc.oracle > 0, true, predicted)  # noqa: E731
    info = state.info
    target = info["target"].replace(scenario_id=pick(info["target"].scenario_id, SCENARIO_IDS["csv"]))
    model_info = {**info, "target": target, "target_position_m": pick(info["target_position_m"], position),
                  "wind_n": jnp.zeros(2), "gust_n": jnp.zeros(2), "dynamics": nominal_dynamics()}
    model_params = params.replace(
        scenarios=scenarios.replace(trajectory_t_s=pick(scenarios.trajectory_t_s, times),
                                    trajectory_yz_m=pick(scenarios.trajectory_yz_m, yz)),
        disturbance=make_disturbance_params(DisturbanceConfig()))
    return state.replace(info=model_info), model_params


def horizon_cost(env, model, model_params, pre_tanh, previous_action, action_rate_weight):
    """The plan tanh(pre_tanh) (H, 2) flown from the model state: mean smoothed image error over the horizon plus
    action_rate_weight x the mean squared action change (the first from previous_action (2,))."""
    actions = jnp.tanh(pre_tanh)
    trace = run_episodes(env, None, None, None, model_params, num_steps=pre_tanh.shape[0], actions=actions[None],
                         starts=jax.tree.map(lambda x: x[None], model))  # a batch of one; given starts need no keys
    change = jnp.diff(jnp.concatenate([previous_action[None], actions]), axis=0)
    return smooth_step_errors(trace).mean() + action_rate_weight * jnp.mean(jnp.sum(jnp.square(change), axis=-1))


def optimise_plan(env, state, params, plan, mpc: MPCParams, iterations: int):
    """The plan (H, 2) pre-tanh after `iterations` Adam steps from `plan` on horizon_cost: the best iterate."""
    model, model_params = prediction_model(env, state, params, mpc, plan.shape[0])
    cost = lambda u: horizon_cost(env, model, model_params, u, state.info["previous_action"],  # noqa: E731
                                  mpc.action_rate_weight)
    value_and_grad = jax.value_and_grad(cost)

    def adam_step(carry, _):
        u, adam, best_u, best_cost = carry
        value, grad = value_and_grad(u)
        better = value < best_cost
        direction, adam = ADAM.update(grad, adam, u)
        return (u - mpc.learning_rate * direction, adam, jnp.where(better, u, best_u),
                jnp.where(better, value, best_cost)), None

    start = (plan, ADAM.init(plan), plan, jnp.asarray(jnp.inf, plan.dtype))
    (u, _, best_u, best_cost), _ = jax.lax.scan(adam_step, start, None, length=iterations)
    return jnp.where(cost(u) < best_cost, u, best_u)


def run_mpc_episodes(env, mpc: MPCParams, keys: jax.Array | None, env_params, settings: MPCSettings,
                     num_steps: int | None = None, starts=None) -> Trace:
    """MPC's closed-loop episodes (keys (N,), or their reset states `starts`) as a rollout.Trace (T, N, ...)."""
    num_steps = env.episode_steps if num_steps is None else num_steps
    params = env.params if env_params is None else env_params
    starts = start_states(env, keys, params) if starts is None else starts

    def one_episode(start):
        def body(carry, step_index):
            state, plan, alive = carry
            replan = lambda p: optimise_plan(env, state, params, p, mpc, settings.iterations)  # noqa: E731
            if settings.replan_every > 1:  # the index is the scan's, unbatched: a real branch under vmap
                plan = jax.lax.cond(step_index % settings.replan_every == 0, replan, lambda p: p, plan)
            else:
                plan = replan(plan)
            action = jnp.tanh(plan[0])
            state = env.step(state, action, params)
            record, alive = step_record(state, action, alive)
            return (state, jnp.concatenate([plan[1:], plan[-1:]]), alive), record

        # the first plan flies towards the seen offset (unit gain): at rest, an exact zero action has no y gradient
        seen = ob.obs_field(start.obs, "image_offset")
        plan = jnp.broadcast_to(seen, (settings.horizon_steps, ob.ACTION_SIZE)).astype(jnp.float32)
        _, records = jax.lax.scan(body, (start, plan, 1.0 - start.done), jnp.arange(num_steps))
        return episode_record(records, start)

    return trace_of(jax.vmap(one_episode)(starts))


def make_mpc_tracer(env, settings: MPCSettings, num_steps: int | None = None):
    """jit(fn(MPCParams rows (P,), keys (N,), env_params) -> Trace (P, T, N, ...)): every row on the same episodes."""

    def trace(rows, keys, env_params):
        count = rows.learning_rate.shape[0]
        starts = jax.tree.map(lambda x: jnp.broadcast_to(x, (count,) + x.shape), start_states(env, keys, env_params))
        return jax.vmap(lambda row, start: run_mpc_episodes(env, row, None, env_params, settings, num_steps, start))(
            rows, starts)

    return jax.jit(trace)


_TRACERS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def mpc_tracer(env, settings: MPCSettings, num_steps: int | None = None):
    """The env's compiled MPC tracer for these settings, built once and reused."""
    per_env = _TRACERS.setdefault(env, {})
    if (settings, num_steps) not in per_env:
        per_env[(settings, num_steps)] = make_mpc_tracer(env, settings, num_steps)
    return per_env[(settings, num_steps)]


def fly_mpc(env, config, keys, env_params, oracle: bool = True) -> dict[str, Trace]:
    """{MPC: Trace (T, N, ...)[, MPC oracle: ...]} of the config's mpc section on keys, as host arrays."""
    rows = [mpc_params(config.mpc)] + ([mpc_params(config.mpc, oracle=True)] if oracle else [])
    stacked = jax.device_get(mpc_tracer(env, mpc_settings(config.mpc))(stack_params(rows), keys, env_params))
    names = [MPC, ORACLE_MPC][:len(rows)]
    return {name: jax.tree.map(lambda x, i=i: np.asarray(x[i]), stacked) for i, name in enumerate(names)}


# ----------------------------------------------------------------------------- storage

MPC_FORMAT = 1  # bump when the controller or the env changes what stored MPC actions mean
DEFAULT_STORE = pathlib.Path.home() / ".cache" / "uavjax" / "mpc"
SHIPPED_STORE = pathlib.Path(__file__).resolve().parent.parent / "stores" / "mpc"  # package data, read-only


def mpc_identity(config, scenario: str, keys) -> dict:
    """What stored MPC results depend on: the bound's identity (plant, rules, scenario, keys) and the mpc settings."""
    identity = bound_identity(override(config, ["bound.causal=false"]), scenario, keys)
    settings = {k: v for k, v in to_dict(config)["mpc"].items() if k not in ("enabled", "store_dir")}
    return {**identity, "format": MPC_FORMAT, "mpc": settings}


def mpc_stem(config, scenario: str, keys, folder: pathlib.Path) -> pathlib.Path:
    """The store path (without suffix) of (config, scenario, keys) in a folder: sha256 of mpc_identity."""
    text = json.dumps(mpc_identity(config, scenario, keys), sort_keys=True)
    return folder / hashlib.sha256(text.encode()).hexdigest()[:24]


def store_folder(config) -> pathlib.Path:
    """mpc.store_dir, or ~/.cache/uavjax/mpc."""
    return pathlib.Path(config.mpc.store_dir).expanduser() if config.mpc.store_dir else DEFAULT_STORE


def store_mpc(config, scenario: str, keys, traces: dict[str, Trace]) -> pathlib.Path:
    """Writes the flown actions {name: Trace (T, N, ...)} of (config, scenario, keys) to the store (.npz, .json)."""
    stem = mpc_stem(config, scenario, keys, store_folder(config))
    stem.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(stem.with_suffix(".npz"), names=np.asarray(list(traces)),
                        actions=np.stack([np.swapaxes(np.asarray(t.action), 0, 1) for t in traces.values()]))
    record = {"identity": mpc_identity(config, scenario, keys), "names": list(traces)}
    ckpt.write_json(stem.with_suffix(".json"), record)
    return stem.with_suffix(".npz")


def load_stored_mpc(config, scenario: str, keys) -> dict[str, np.ndarray] | None:
    """{name: actions (N, T, 2)} stored for (config, scenario, keys) (mpc.store_dir, then the package's), or None."""
    for folder in (store_folder(config), SHIPPED_STORE):
        path = mpc_stem(config, scenario, keys, folder).with_suffix(".npz")
        if path.is_file():
            with np.load(path) as data:
                return dict(zip(data["names"].tolist(), data["actions"]))
    return None


_REPLAYS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def replay_traces(env, actions: dict[str, np.ndarray], keys, env_params) -> dict[str, Trace]:
    """{name: Trace (T, N, ...)} of stored actions (N, T, 2) flown open loop (the same episodes, the same steps)."""
    if env not in _REPLAYS:
        _REPLAYS[env] = jax.jit(lambda a, k, p: run_episodes(env, None, None, k, p, num_steps=a.shape[1], actions=a))
    return {name: jax.device_get(_REPLAYS[env](jnp.asarray(a), keys, env_params)) for name, a in actions.items()}


def mpc_traces(env, config, scenario: str, keys, env_params) -> dict[str, Trace]:
    """MPC's and oracle MPC's Traces for the comparison: stored ones replayed; else, with mpc.enabled, flown and
    stored; else none."""
    stored = load_stored_mpc(config, scenario, keys)
    if stored is not None:
        return replay_traces(env, stored, keys, env_params)
    if not config.mpc.enabled:
        return {}
    traces = fly_mpc(env, config, keys, env_params)
    store_mpc(config, scenario, keys, traces)
    return traces
