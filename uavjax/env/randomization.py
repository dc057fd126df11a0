"""Domain randomisation per episode: the true plant and camera differ from what the flight stack assumes.

At reset each episode draws, from its own key, the plant it really flies (EpisodeDynamics): mass,
principal inertia (per axis), motor time constant and thrust coefficient as factors on the MJCF's
values, a linear drag coefficient (N per m/s), a control latency in whole policy steps, and a
camera fault (a constant image-plane bias of random direction and a camera mount pitch error of
random sign). The flight stack keeps the nominal (MJCF) constants: the mismatch is the point.
The autopilot's response is drawn too (flight_stack.RESPONSE_FACTORS): factors on the velocity
loop's gain, the attitude loop's time constant and the acceleration and tilt caps.

Where each acts (uavjax/env/tracking.py):
    mass, inertia, motor time constant  fields of the mjx.Model replaced per env (body_mass,
                                        body_inertia, actuator_dynprm) inside the vmapped step
    thrust coefficient                  actuator_gear scaled (thrust and its yaw reaction torque)
    linear drag                         a force -c v on the body through xfrc_applied, every substep
    latency                             the flight stack flies the action of `latency` steps ago
                                        (a ring of the last MAX_LATENCY_STEPS + 1 actions in info)
    camera bias / pitch error           the sensed offset only; image_error (the metric) is true
    autopilot response                  the episode's FlightStackParams (episode_flight), every substep

All ranges are RandomizationParams leaves, so changing them never recompiles; with the defaults
(factors 1, drag 0, latency 0, no camera fault) the env is the nominal one, bit for bit.
"""

from __future__ import annotations

import dataclasses

import flax.struct
import jax
import jax.numpy as jnp
from mujoco import mjx

from uavjax.config import MAX_LATENCY_STEPS, RandomizationConfig
from uavjax.control.flight_stack import RESPONSE_FACTORS, FlightStackParams, with_response
from uavjax.leaves import f32


@flax.struct.dataclass
class RandomizationParams:
    """Ranges (low, high) of the per-episode draws (leaves)."""

    mass_scale: jnp.ndarray  # (2,) true mass / MJCF mass
    inertia_scale: jnp.ndarray  # (2,) per axis
    motor_time_constant_scale: jnp.ndarray  # (2,)
    thrust_scale: jnp.ndarray  # (2,) true / nominal thrust (and yaw torque) per unit command
    linear_drag_n_s_m: jnp.ndarray  # (2,)
    latency_steps: jnp.ndarray  # (2,) int32, whole policy steps
    camera_bias: jnp.ndarray  # (2,) magnitude of the image-plane bias, normalized image units
    camera_pitch_error_deg: jnp.ndarray  # (2,) magnitude of the mount pitch error
    velocity_gain_scale: jnp.ndarray  # (2,) factors of the autopilot's response (flight_stack.with_response)
    attitude_time_constant_scale: jnp.ndarray  # (2,)
    max_accel_scale: jnp.ndarray  # (2,)
    tilt_cap_scale: jnp.ndarray  # (2,)


@flax.struct.dataclass
class EpisodeDynamics:
    """One episode's draw: the plant and camera it really flies."""

    mass_scale: jnp.ndarray
    inertia_scale: jnp.ndarray  # (3,)
    motor_time_constant_scale: jnp.ndarray
    thrust_scale: jnp.ndarray
    linear_drag_n_s_m: jnp.ndarray
    latency_steps: jnp.ndarray  # int32
    camera_bias: jnp.ndarray  # (2,)
    camera_pitch_error_rad: jnp.ndarray
    velocity_gain_scale: jnp.ndarray
    attitude_time_constant_scale: jnp.ndarray
    max_accel_scale: jnp.ndarray
    tilt_cap_scale: jnp.ndarray


def make_randomization_params(config: RandomizationConfig) -> RandomizationParams:
    """Leaves from the config section."""
    ranges = dataclasses.asdict(config)
    return RandomizationParams(**{name: jnp.asarray(pair, jnp.int32) if name == "latency_steps" else f32(pair)
                                  for name, pair in ranges.items()})


def draw_dynamics(key: jax.Array, params: RandomizationParams) -> EpisodeDynamics:
    """The episode's plant and camera, uniform in each range (signs and directions uniform too)."""
    keys = jax.random.split(key, 10)

    def uniform(k, pair, shape=()):
        return jax.random.uniform(k, shape, minval=pair[0], maxval=pair[1])

    angle = jax.random.uniform(keys[7], (), minval=0.0, maxval=2.0 * jnp.pi)
    sign = jnp.where(jax.random.bernoulli(keys[9]), 1.0, -1.0)
    return EpisodeDynamics(
        mass_scale=uniform(keys[0], params.mass_scale),
        inertia_scale=uniform(keys[1], params.inertia_scale, (3,)),
        motor_time_constant_scale=uniform(keys[2], params.motor_time_constant_scale),
        thrust_scale=uniform(keys[3], params.thrust_scale),
        linear_drag_n_s_m=uniform(keys[4], params.linear_drag_n_s_m),
        latency_steps=jax.random.randint(keys[5], (), params.latency_steps[0], params.latency_steps[1] + 1),
        camera_bias=uniform(keys[6], params.camera_bias) * jnp.stack([jnp.cos(angle), jnp.sin(angle)]),
        camera_pitch_error_rad=sign * jnp.deg2rad(uniform(keys[8], params.camera_pitch_error_deg)),
        # keys of their own: the draws above stay those of before the response was drawn
        **{name: uniform(jax.random.fold_in(key, 100 + index), getattr(params, name))
           for index, name in enumerate(RESPONSE_FACTORS)},
    )


def nominal_dynamics() -> EpisodeDynamics:
    """The MJCF's plant and a perfect camera: what a model-based controller assumes (factors 1, no drag, latency or fault)."""
    one, zero = jnp.ones(()), jnp.zeros(())
    return EpisodeDynamics(mass_scale=one, inertia_scale=jnp.ones(3), motor_time_constant_scale=one, thrust_scale=one,
                           linear_drag_n_s_m=zero, latency_steps=jnp.zeros((), jnp.int32), camera_bias=jnp.zeros(2),
                           camera_pitch_error_rad=zero, **{name: one for name in RESPONSE_FACTORS})


def episode_flight(flight: FlightStackParams, dynamics: EpisodeDynamics) -> FlightStackParams:
    """The autopilot this episode flies behind: the nominal cascade with the episode's response factors."""
    return with_response(flight, **{name: getattr(dynamics, name) for name in RESPONSE_FACTORS})


def episode_model(model: mjx.Model, body_id: int, dynamics: EpisodeDynamics) -> mjx.Model:
    """The nominal mjx.Model with this episode's mass, inertia, motor lag and thrust coefficient."""
    return model.replace(
        body_mass=model.body_mass.at[body_id].multiply(dynamics.mass_scale),
        body_inertia=model.body_inertia.at[body_id].multiply(dynamics.inertia_scale),
        actuator_dynprm=model.actuator_dynprm.at[:, 0].multiply(dynamics.motor_time_constant_scale),
        actuator_gear=model.actuator_gear * dynamics.thrust_scale,
    )


def drag_force(dynamics: EpisodeDynamics, velocity_m_s: jnp.ndarray) -> jnp.ndarray:
    """Linear drag (N, world frame, (3,)) on the body moving at velocity_m_s."""
    return -dynamics.linear_drag_n_s_m * velocity_m_s


def empty_action_queue(action_size: int) -> jnp.ndarray:
    """The action ring at reset: zeros (hover), newest first, (MAX_LATENCY_STEPS + 1, action_size)."""
    return jnp.zeros((MAX_LATENCY_STEPS + 1, action_size))


def delayed_action(queue: jnp.ndarray, action: jnp.ndarray, dynamics: EpisodeDynamics):
    """Pushes the policy's action; returns (new queue, the action `latency_steps` steps old)."""
    queue = jnp.concatenate([action[None], queue[:-1]])
    return queue, queue[dynamics.latency_steps]


def camera_pitch_rotation(pitch_rad: jnp.ndarray) -> jnp.ndarray:
    """Rotation of the mis-mounted camera relative to the nominal one (about its y axis; + looks up)."""
    c, s = jnp.cos(pitch_rad), jnp.sin(pitch_rad)
    return jnp.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])
