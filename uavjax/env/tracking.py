"""The tracking environment: a quadrotor under its flight stack keeps a moving target centred.

Pure API on brax's Env/State (so brax's trainers can run on it):

    state = env.reset(key, params)          # one episode; vmap for many
    state = env.step(state, action, params)  # one policy step = several physics substeps

`params` (EnvParams) holds everything one may sweep or stage: scenario weights and ranges,
reward weights, flight-stack gains. It is a pytree argument, so changing it never recompiles;
leaving it out uses the env's defaults. Termination (target lost when env.lost_terminates, out of
the flight volume, flipped, diverged, or held when end_on_hold; uavjax/env/limits.episode_status)
is kept apart from truncation (time limit) in info["terminated"] / info["truncation"], so
learners bootstrap through time limits; info["failed"] marks the failures.
"""

from __future__ import annotations

import collections
import json
import math

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State
from mujoco import mjx

from uavjax.config import (Config, ConfigError, episode_steps, physics_dt, physics_substeps, policy_dt, to_dict,
                           validate)
from uavjax.control.flight_stack import FlightStackParams, actuator_controls, make_flight_stack_params, velocity_command
from uavjax.env import observation as ob
from uavjax.env import randomization as rnd
from uavjax.env.disturbances import DisturbanceParams, gust_step, make_disturbance_params, sample_wind, sense
from uavjax.env.limits import episode_status
from uavjax.env.rewards import TERMS, RewardParams, make_reward_params, reward_terms
from uavjax.env.targets import (SCENARIO_IDS, ScenarioRanges, load_trajectory_csv, sample_target,
                                scenario_weights_array, target_position)
from uavjax.leaves import f32
from uavjax.sim.model import QuadrotorModel, file_sha256, load_quadrotor, resolve_mjcf


@flax.struct.dataclass
class EnvParams:
    """Everything about an episode that may change without recompiling."""

    scenarios: ScenarioRanges
    reward: RewardParams
    flight: FlightStackParams
    disturbance: DisturbanceParams
    randomization: rnd.RandomizationParams


METRICS = ("image_error", "position_error_m", "in_view", "held", "lost", "out_of_bounds", "flipped",
           "diverged") + tuple(f"reward/{t}" for t in TERMS)


class TrackingEnv(Env):
    """Quadrotor target tracking on MJX; one instance per static configuration."""

    def __init__(self, config: Config = Config(), quad: QuadrotorModel | None = None):
        validate(config)
        self.config = config
        env = config.env
        self.quad = quad if quad is not None else load_quadrotor(env.mjcf_path, timestep_s=physics_dt(env))
        self.quad.mj_model.opt.timestep = physics_dt(env)
        self.mjx_model = mjx.put_model(self.quad.mj_model)
        self.substeps = physics_substeps(env)
        self.dt = policy_dt(env)
        self.episode_steps = episode_steps(env)
        self.tan_half_fov = jnp.array([math.tan(math.radians(env.camera_hfov_deg) / 2),
                                       math.tan(math.radians(env.camera_vfov_deg) / 2)], jnp.float32)
        self.centre = jnp.array([0.0, env.hover_height_m], jnp.float32)
        self.offset_scale_m = ob.offset_scale_m(env.standoff_m, jnp.asarray(self.quad.camera_offset_m, jnp.float32),
                                                self.tan_half_fov)
        self._template = mjx.make_data(self.mjx_model)
        if env.trajectory_csv:
            self._trajectory = load_trajectory_csv(env.trajectory_csv, env)
        else:
            self._trajectory = (np.array([0.0, 1.0], np.float32), np.zeros((2, 2), np.float32))
        self.params = self.make_params()

    # ------------------------------------------------------------------ parameters

    def make_params(self, scenario_weights: dict[str, float] | None = None, reward_kind: str | None = None,
                    dynamic_terms: bool = True) -> EnvParams:
        """EnvParams from the config, optionally with other scenario weights or reward kind."""
        env = self.config.env
        weights = env.scenario_weights if scenario_weights is None else scenario_weights
        dense = scenario_weights_array(weights)
        if dense.sum() <= 0:
            raise ConfigError("scenario weights must give some scenario a positive weight")
        if dense[SCENARIO_IDS["csv"]] > 0 and not env.trajectory_csv:
            raise ConfigError("scenario 'csv' needs env.trajectory_csv")
        scenarios = ScenarioRanges(
            scenario_weights=f32(dense),
            fixed_half_range_m=f32(env.fixed_half_range_m),
            square_side_m=f32(env.square_side_m),
            circle_radius_m=f32(env.circle_radius_m),
            target_speed_m_s=f32(env.target_speed_m_s),
            blink_period_s=f32(env.blink_period_s),
            blink_half_range_m=f32(env.blink_half_range_m),
            trajectory_t_s=f32(self._trajectory[0]),
            trajectory_yz_m=f32(self._trajectory[1]),
            random_half_range_m=f32(env.random_half_range_m),
            random_frequency_hz=f32(env.random_frequency_hz),
            random_max_speed_m_s=f32(env.random_max_speed_m_s),
            random_max_accel_m_s2=f32(env.random_max_accel_m_s2),
        )
        return EnvParams(
            scenarios=scenarios,
            reward=make_reward_params(self.config.reward, reward_kind, dynamic_terms),
            flight=jax.tree.map(f32, make_flight_stack_params(self.quad, self.config.flight)),
            disturbance=make_disturbance_params(self.config.disturbance),
            randomization=rnd.make_randomization_params(self.config.randomization),
        )

    # ------------------------------------------------------------------ brax Env interface

    @property
    def observation_size(self) -> int:
        return ob.OBS_SIZE

    @property
    def action_size(self) -> int:
        return ob.ACTION_SIZE

    @property
    def backend(self) -> str:
        return "mjx"

    def reset(self, rng: jax.Array, params: EnvParams | None = None) -> State:
        """A new episode: UAV hovering near the centre, a freshly drawn target."""
        params = self.params if params is None else params
        env = self.config.env
        key_target, key_start, key_next = jax.random.split(rng, 3)
        target = sample_target(key_target, params.scenarios)
        start_yz = self.centre + jax.random.uniform(key_start, (2,), minval=-1.0, maxval=1.0) * env.start_jitter_m
        qpos = jnp.array([0.0, start_yz[0], start_yz[1], 1.0, 0.0, 0.0, 0.0])
        target_world = self._target_world(jnp.zeros(()), target, params)
        data = self._template.replace(
            qpos=qpos, qvel=jnp.zeros(6), act=f32(self.quad.hover_act), ctrl=f32(self.quad.hover_ctrl),
            time=jnp.zeros(()),
            mocap_pos=self._template.mocap_pos.at[self.quad.target_mocap_id].set(target_world),
        )
        dynamics = rnd.draw_dynamics(jax.random.fold_in(rng, 11), params.randomization)
        offset, _ = self._image_offset(data, target_world)
        seen_offset, in_view = self._image_offset(data, target_world, dynamics)
        zeros2 = jnp.zeros(2)
        obs = ob.build_observation(seen_offset, zeros2, zeros2, zeros2, zeros2, in_view, env.max_speed_m_s,
                                   self.offset_scale_m)
        info = {
            "time_s": jnp.zeros(()),
            "episode_step": jnp.zeros((), jnp.int32),
            "target": target,
            "target_position_m": target_world,
            "image_offset": offset,
            "seen_offset": seen_offset,
            "previous_action": zeros2,
            "velocity_yz_m_s": zeros2,
            "lost_s": jnp.zeros(()),
            "held_s": jnp.zeros(()),
            "failed": jnp.zeros(()),
            "terminated": jnp.zeros(()),
            "truncation": jnp.zeros(()),
            "rng": jax.random.key_data(key_next),
            "wind_n": sample_wind(jax.random.fold_in(rng, 7), params.disturbance),
            "gust_n": zeros2,
            "dynamics": dynamics,
            "action_queue": rnd.empty_action_queue(ob.ACTION_SIZE),
        }
        metrics = {name: jnp.zeros(()) for name in METRICS}
        metrics["image_error"] = jnp.linalg.norm(offset)
        return State(pipeline_state=data, obs=obs, reward=jnp.zeros(()), done=jnp.zeros(()), metrics=metrics,
                     info=info)

    def step(self, state: State, action: jax.Array, params: EnvParams | None = None) -> State:
        """One policy step: the flight stack flies the velocity command for `substeps` physics steps."""
        params = self.params if params is None else params
        env, info = self.config.env, state.info
        action = jnp.clip(jnp.nan_to_num(action), -1.0, 1.0)
        dynamics = info["dynamics"]
        action_queue, applied_action = rnd.delayed_action(info["action_queue"], action, dynamics)
        command_yz = applied_action * env.max_speed_m_s
        model = rnd.episode_model(self.mjx_model, self.quad.body_id, dynamics)
        step_key = jax.random.fold_in(jax.random.wrap_key_data(info["rng"]), info["episode_step"])
        key_gust, key_sense = jax.random.split(step_key)
        gust = gust_step(key_gust, info["gust_n"], params.disturbance, self.dt)
        disturbance_force = jnp.concatenate([jnp.zeros(1), info["wind_n"] + gust, jnp.zeros(3)])
        start = state.pipeline_state
        flight = rnd.episode_flight(params.flight, dynamics)

        def physics_step(data, _):
            velocity_cmd = velocity_command(flight, data.qpos[:3], command_yz, jnp.zeros(()))
            ctrl = actuator_controls(flight, data.qpos[3:7], data.qvel[:3], data.qvel[3:6], velocity_cmd)
            force = disturbance_force.at[:3].add(rnd.drag_force(dynamics, data.qvel[:3]))
            data = data.replace(ctrl=ctrl, xfrc_applied=data.xfrc_applied.at[self.quad.body_id].set(force))
            return mjx.step(model, data), None

        data, _ = jax.lax.scan(physics_step, start, None, length=self.substeps)
        time_s = info["time_s"] + self.dt
        target_world = self._target_world(time_s, info["target"], params)
        data = data.replace(mocap_pos=data.mocap_pos.at[self.quad.target_mocap_id].set(target_world))

        diverged = ~(jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel)))
        offset, in_view = self._image_offset(data, target_world)
        offset = jnp.where(diverged, 0.0, offset)
        in_view = in_view & ~diverged
        camera_offset, camera_in_view = self._image_offset(data, target_world, dynamics)
        camera_in_view = camera_in_view & ~diverged
        sensed_offset, detected = sense(key_sense, jnp.where(diverged, 0.0, camera_offset), camera_in_view,
                                        params.disturbance)
        velocity_yz = jnp.where(diverged, 0.0, data.qvel[1:3])
        obs, seen_offset, accel_yz = ob.observe(info["seen_offset"], info["velocity_yz_m_s"], sensed_offset, detected,
                                                velocity_yz, action, self.dt, env.max_speed_m_s,
                                                self.offset_scale_m)
        image_error = jnp.linalg.norm(offset)

        status = episode_status(info["lost_s"], info["held_s"], detected, image_error, data.qpos[:3], data.qpos[3:7],
                                diverged, self.dt, env)
        position = jnp.where(diverged, 0.0, data.qpos[:3])
        steps = info["episode_step"] + 1
        truncation = (steps >= self.episode_steps) & ~status.terminated

        terms = reward_terms(params.reward, image_error, jnp.linalg.norm(velocity_yz), jnp.linalg.norm(accel_yz),
                             status.failed, action - info["previous_action"])
        reward = sum(terms.values())
        metrics = {
            "image_error": image_error,
            "position_error_m": jnp.linalg.norm(target_world[1:] - position[1:]),
            "in_view": in_view.astype(jnp.float32),
            "held": status.held.astype(jnp.float32),
            "lost": status.lost.astype(jnp.float32),
            "out_of_bounds": status.out_of_bounds.astype(jnp.float32),
            "flipped": status.flipped.astype(jnp.float32),
            "diverged": diverged.astype(jnp.float32),
            **{f"reward/{name}": value for name, value in terms.items()},
        }
        info = {
            **info,
            "time_s": time_s,
            "episode_step": steps,
            "target_position_m": target_world,
            "image_offset": offset,
            "seen_offset": seen_offset,
            "previous_action": action,
            "velocity_yz_m_s": velocity_yz,
            "lost_s": status.lost_s,
            "held_s": status.held_s,
            "gust_n": gust,
            "action_queue": action_queue,
            "failed": status.failed.astype(jnp.float32),
            "terminated": status.terminated.astype(jnp.float32),
            "truncation": truncation.astype(jnp.float32),
        }
        done = (status.terminated | truncation).astype(jnp.float32)
        return state.replace(pipeline_state=data, obs=obs, reward=reward, done=done, metrics=metrics, info=info)

    def step_autoreset(self, state: State, action: jax.Array, params: EnvParams | None = None):
        """step, then a fresh episode (new key, new target) where done; returns (final, next) states.

        `final` is the state the step produced (its obs is the true next observation for the
        learner); `next` continues from a reset where the episode ended.
        """
        final = self.step(state, action, params)
        fresh = self.reset(jax.random.wrap_key_data(final.info["rng"]), params)
        done = final.done > 0
        restarted = jax.tree.map(lambda a, b: jnp.where(done, a, b), fresh, final)
        return final, restarted

    # ------------------------------------------------------------------ helpers

    def _target_world(self, time_s, target, params: EnvParams) -> jnp.ndarray:
        yz = self.centre + target_position(time_s, target, params.scenarios)
        return jnp.array([self.config.env.standoff_m, yz[0], yz[1]])

    def _image_offset(self, data, target_world, dynamics: rnd.EpisodeDynamics | None = None):
        """(offset, in_view) from the true camera, or, given the episode's dynamics, from its faulty one."""
        mount = None if dynamics is None else rnd.camera_pitch_rotation(dynamics.camera_pitch_error_rad)
        offset, in_view = ob.image_offset(data.qpos[:3], data.qpos[3:7],
                                          jnp.asarray(self.quad.camera_offset_m, jnp.float32), target_world,
                                          self.tan_half_fov, self.config.env.camera_stabilized, mount)
        if dynamics is not None:
            offset = offset + dynamics.camera_bias
            in_view = in_view & jnp.all(jnp.abs(offset) <= 1.0)
        return offset, in_view


ENV_SECTIONS = ("env", "flight", "reward", "disturbance", "randomization")  # what a TrackingEnv reads of its config
SHARED_ENVS = 8  # envs make_env keeps (each holds its compiled programs: trainer, evaluators)
_SHARED: "collections.OrderedDict[str, TrackingEnv]" = collections.OrderedDict()


def make_env(config: Config = Config()) -> TrackingEnv:
    """The tracking env for a config, shared: configs equal in ENV_SECTIONS and file contents give one instance.

    A TrackingEnv is never changed after construction and reads only ENV_SECTIONS of its config (its
    .config's other sections are those of the first caller), so sharing it lets the programs compiled
    for it (the trainer, the evaluators, cached per env) be reused by every later train, select or
    evaluate in the process, whatever their seeds. The MJCF and trajectory paths count by their files'
    contents: a run directory's MJCF copy shares the env its source trained on, an edited file does not.
    """
    sections = to_dict(config)
    values = {section: sections[section] for section in ENV_SECTIONS}
    values["env"]["mjcf_path"] = file_sha256(resolve_mjcf(config.env.mjcf_path))
    values["env"]["trajectory_csv"] = file_sha256(config.env.trajectory_csv)
    key = json.dumps(values, sort_keys=True)
    if key in _SHARED:
        _SHARED.move_to_end(key)
        return _SHARED[key]
    env = TrackingEnv(config)
    _SHARED[key] = env
    while len(_SHARED) > SHARED_ENVS:
        _SHARED.popitem(last=False)
    return env
