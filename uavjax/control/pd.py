"""PD tracker on the policy's interface: image-plane offset and its rate -> velocity command."""

from __future__ import annotations

from uavjax.arrays import array_module


def pd_action(gains, image_offset, offset_rate):
    """Normalized velocity command in [-1, 1]^2; gains = (kp, kd), same gains on y and z (numpy or jax.numpy)."""
    xp = array_module(gains, image_offset, offset_rate)
    kp, kd = gains[0], gains[1]
    return xp.clip(kp * image_offset + kd * offset_rate, -1.0, 1.0)
