"""PD trackers on the policy's interface: image-plane offset, its rate (and own velocity) -> velocity command."""

from __future__ import annotations

from uavjax.arrays import array_module


def pd_action(gains, image_offset, offset_rate):
    """Normalized velocity command in [-1, 1]^2; gains = (kp, kd), same gains on y and z (numpy or jax.numpy)."""
    xp = array_module(gains, image_offset, offset_rate)
    kp, kd = gains[0], gains[1]
    return xp.clip(kp * image_offset + kd * offset_rate, -1.0, 1.0)


def pd_ff_action(gains, image_offset, offset_rate, target_velocity):
    """PD plus target-velocity feedforward; gains = (kp, kd, kff), kff = 0 is the PD (numpy or jax.numpy).

    target_velocity: the target's velocity in units of max_speed as the policy observes it (the observation's
    target_velocity field, uavjax.env.observation.target_velocity_estimate / max_speed).
    """
    xp = array_module(gains, image_offset, offset_rate, target_velocity)
    kp, kd, kff = gains[0], gains[1], gains[2]
    return xp.clip(kp * image_offset + kd * offset_rate + kff * target_velocity, -1.0, 1.0)
