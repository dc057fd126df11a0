"""MJCF loading and the static MJX model of the quadrotor."""

from uavjax.sim.model import ModelError, QuadrotorModel, load_quadrotor

__all__ = ["ModelError", "QuadrotorModel", "load_quadrotor"]
