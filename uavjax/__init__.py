"""uavjax: TD3 target tracking for a quadrotor, end to end in JAX on MuJoCo MJX."""

__version__ = "0.1.0"
