"""TD3 (twin delayed DDPG) as pure jit-able functions; see agent.make_td3."""

from uavjax.td3.agent import METRIC_NAMES, TD3, make_optimizer, make_td3
from uavjax.td3.losses import actor_loss, critic_loss, critic_target, smoothed_target_action
from uavjax.td3.networks import NUM_CRITICS, Actor, QNetwork
from uavjax.td3.types import TD3State, Transition, example_transition

__all__ = [
    "METRIC_NAMES",
    "NUM_CRITICS",
    "TD3",
    "Actor",
    "QNetwork",
    "TD3State",
    "Transition",
    "actor_loss",
    "critic_loss",
    "critic_target",
    "example_transition",
    "make_optimizer",
    "make_td3",
    "smoothed_target_action",
]
