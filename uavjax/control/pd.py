"""PD trackers on the policy's interface: image-plane offset, its rate (and own velocity) -> velocity command."""

from __future__ import annotations

from uavjax.arrays import array_module


def pd_action(gains, image_offset, offset_rate):
    """Normalized velocity command in [-1, 1]^2; gains = (kp, kd), same gains on y and z (numpy or jax.numpy)."""
    xp = array_module(gains, image_offset, offset_rate)
    kp, kd = gains[0], gains[1]
    return xp.clip(kp * image_offset + kd * offset_rate, -1.0, 1.0)


def target_velocity_estimate(offset_rate, velocity_norm, rate_to_speed):
    """Target velocity (y, z) in units of max_speed from what the policy observes.

    With the target at a constant depth d along the optical axis, offset = (p_target - p_uav) / (d tan(fov/2)),
    so v_target = offset_rate d tan(fov/2) + v_uav; rate_to_speed = d tan(fov/2) / max_speed per axis.
    """
    return offset_rate * rate_to_speed + velocity_norm


def pd_ff_action(gains, image_offset, offset_rate, velocity_norm, rate_to_speed):
    """PD plus target-velocity feedforward; gains = (kp, kd, kff), kff = 0 is the PD (numpy or jax.numpy)."""
    xp = array_module(gains, image_offset, offset_rate, velocity_norm)
    kp, kd, kff = gains[0], gains[1], gains[2]
    feedforward = target_velocity_estimate(offset_rate, velocity_norm, rate_to_speed)
    return xp.clip(kp * image_offset + kd * offset_rate + kff * feedforward, -1.0, 1.0)
