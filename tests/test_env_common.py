"""Shared harness of the env tests (imported by test_env_*.py, test_targets.py, test_rewards.py).

Compiling TrackingEnv.step costs ~35 s on a small CPU, so every env test runs through ONE jitted,
vmapped rollout (`rollout_fn`), compiled once per session for one batch shape and reused for
every scenario, reward kind and per-episode behaviour: the behaviour (PD gains, a constant action,
a NaN action, a target placed by hand, auto-reset on/off) is per-episode data, not code.
Results are cached per (plan, scenario weights, reward kind, dynamic terms), so a test module that
asks for a run another module already made gets it for free.

The module holds no tests of its own; it is named test_env_* only because that is where the env
tests live.
"""

from __future__ import annotations

import collections
import functools
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uavjax.config import Config, override
from uavjax.control.pd import pd_action
from uavjax.env.observation import obs_field
from uavjax.env.tracking import TrackingEnv

ROOT = pathlib.Path(__file__).resolve().parents[1]
MJCF = ROOT / "mjcf" / "quadrotor.xml"

EPISODES = 256  # the one batch size every shared run uses
EPISODE_SECONDS = 6.0
LOST_SECONDS = 2.0  # long enough that flying out of the volume terminates before the target counts as lost
PD_GAINS = (6.0, 0.3)  # kp, kd of the PD runs

CONFIG = override(Config(), [
    f"env.mjcf_path={MJCF}",
    f"env.episode_seconds={EPISODE_SECONDS}",
    f"env.lost_seconds={LOST_SECONDS}",
])

# Per-episode behaviour of the "mixed" plan: name -> episode slice.
GROUPS = {
    "zero": slice(0, 32),  # action 0, random fixed target: runs to the time limit
    "fly_out": slice(32, 64),  # action +1.5 in y (the env clips it to +1), no auto-reset: leaves the flight volume
    "fly_out_reset": slice(64, 96),  # action +1 in y with step_autoreset: several episodes in a row
    "nan": slice(96, 128),  # NaN actions
    "out_of_view": slice(128, 160),  # action 0, target placed outside the field of view
    "placed": slice(160, 192),  # action 0, target placed in view at PLACED_YZ
    "pd": slice(192, 256),  # PD tracker with auto-reset
}
OUT_OF_VIEW_YZ = (2.0, 0.0)  # metres from the centre: 2 m to the side at ~1.9 m depth, past the 35 deg half-FOV
PLACED_YZ = (0.3, 0.2)
FLY_OUT_TARGET_YZ = (0.8, 0.0)  # far side of the fixed range: in view for longest while flying +y

# (scenario weights, reward kind, dynamic terms) of the trace-count test, besides the default run (fixed,
# exponential+achievement); the reward and target tests reuse these runs, so they cost no extra calls
COMBOS = (
    ((("square", 1.0),), "linear", True),
    ((("circle", 1.0),), "exponential+achievement", False),  # staged reward
    ((("blinking", 1.0),), "exponential", True),
)

# The modules that use this harness run on one pytest-xdist worker, so its rollout compiles once per session
# and each cached run is made once.
ONE_WORKER = pytest.mark.xdist_group("env_harness")

TRACES = collections.Counter()  # Python traces of rollout_fn's body, per (batch, steps) signature


@functools.lru_cache(maxsize=None)
def env() -> TrackingEnv:
    return TrackingEnv(CONFIG)


@functools.lru_cache(maxsize=None)
def rollout_fn():
    """jit(vmap(episode)): (keys, env params, per-episode behaviour) -> per-step records (N, T, ...)."""
    e = env()
    steps = e.episode_steps

    def episode(key, params, gains, bias, nan_action, place_target, target_yz, autoreset):
        state = e.reset(key, params)
        target = state.info["target"]
        target = target.replace(
            scenario_id=jnp.where(place_target, 0, target.scenario_id),
            fixed_yz_m=jnp.where(place_target, target_yz, target.fixed_yz_m),
        )
        state = state.replace(info={**state.info, "target": target})
        start = state

        def body(state, _):
            action = pd_action(gains, obs_field(state.obs, "image_offset"), obs_field(state.obs, "offset_rate")) + bias
            action = jnp.where(nan_action, jnp.nan, action)
            final, restarted = e.step_autoreset(state, action, params)
            nxt = jax.tree.map(lambda a, b: jnp.where(autoreset, a, b), restarted, final)
            record = {
                "action": action,
                "obs": final.obs,
                "reward": final.reward,
                "done": final.done,
                "terminated": final.info["terminated"],
                "truncation": final.info["truncation"],
                "steps": final.info["episode_step"],
                "time_s": final.info["time_s"],
                "metrics": final.metrics,
                "target_position_m": final.info["target_position_m"],
                "mocap_pos": final.pipeline_state.mocap_pos[e.quad.target_mocap_id],
                "qpos": final.pipeline_state.qpos,
                "qvel": final.pipeline_state.qvel,
                "next_obs": nxt.obs,
                "next_steps": nxt.info["episode_step"],
                "next_qpos": nxt.pipeline_state.qpos,
                "next_target_position_m": nxt.info["target_position_m"],
                "next_scenario_id": nxt.info["target"].scenario_id,
                "next_fixed_yz_m": nxt.info["target"].fixed_yz_m,
            }
            return nxt, record

        _, records = jax.lax.scan(body, state, None, length=steps)
        first = {"obs": start.obs, "qpos": start.pipeline_state.qpos, "scenario_id": start.info["target"].scenario_id,
                 "fixed_yz_m": start.info["target"].fixed_yz_m, "target_position_m": start.info["target_position_m"]}
        return first, records

    def batch(keys, params, gains, bias, nan_action, place_target, target_yz, autoreset):
        TRACES[(keys.shape[0], steps)] += 1  # runs only while tracing
        return jax.vmap(episode, in_axes=(0, None, 0, 0, 0, 0, 0, 0))(
            keys, params, gains, bias, nan_action, place_target, target_yz, autoreset)

    return jax.jit(batch)


def behaviour(plan: str, n: int = EPISODES) -> dict[str, np.ndarray]:
    """Per-episode inputs of a plan: 'mixed' (GROUPS, n == EPISODES) or 'pd' (every episode the PD tracker)."""
    b = {
        "gains": np.zeros((n, 2), np.float32),
        "bias": np.zeros((n, 2), np.float32),
        "nan_action": np.zeros(n, bool),
        "place_target": np.zeros(n, bool),
        "target_yz": np.zeros((n, 2), np.float32),
        "autoreset": np.zeros(n, bool),
    }
    if plan == "pd":
        b["gains"][:] = PD_GAINS
        return b
    assert plan == "mixed" and n == EPISODES, (plan, n)
    g = GROUPS
    b["bias"][g["fly_out"]] = (1.5, 0.0)
    b["bias"][g["fly_out_reset"]] = (1.0, 0.0)
    b["place_target"][g["fly_out"]] = True
    b["target_yz"][g["fly_out"]] = FLY_OUT_TARGET_YZ
    b["autoreset"][g["fly_out_reset"]] = b["autoreset"][g["pd"]] = True
    b["nan_action"][g["nan"]] = True
    b["place_target"][g["out_of_view"]] = b["place_target"][g["placed"]] = True
    b["target_yz"][g["out_of_view"]] = OUT_OF_VIEW_YZ
    b["target_yz"][g["placed"]] = PLACED_YZ
    b["gains"][g["pd"]] = PD_GAINS
    return b


def keys(seed: int = 0) -> jax.Array:
    return jax.random.split(jax.random.PRNGKey(seed), EPISODES)


def call(params, plan: str = "mixed", seed: int = 0):
    """Runs the shared rollout (no caching) and returns numpy (first, records)."""
    b = behaviour(plan)
    out = rollout_fn()(keys(seed), params, b["gains"], b["bias"], b["nan_action"], b["place_target"],
                       b["target_yz"], b["autoreset"])
    return jax.device_get(out)


@functools.lru_cache(maxsize=None)
def run(plan: str = "mixed", scenarios: tuple[tuple[str, float], ...] | None = None, reward_kind: str | None = None,
        dynamic_terms: bool = True, seed: int = 0):
    """Cached shared run; scenarios as a tuple of (name, weight) pairs (None = the config's)."""
    weights = None if scenarios is None else dict(scenarios)
    params = env().make_params(scenario_weights=weights, reward_kind=reward_kind, dynamic_terms=dynamic_terms)
    return call(params, plan, seed)


def group(records, name: str):
    """The records of one GROUPS entry (arrays sliced on the episode axis)."""
    return jax.tree.map(lambda x: x[GROUPS[name]], records)
