"""The PD+FF prior of a residual actor: a linear policy on the observation, tuned on the plant.

    prior = prior_matrix(gains)          # (OBS_SIZE, 2); gains = (kp, kd, kff)
    action = squash(obs @ prior)         # what a fresh residual actor does (td3/networks.py Actor)

Per axis, before the squash: kp * image_offset + kd * offset_rate + kff * target_velocity, all
three observation fields (env/observation.py), so the prior is the PD tracker with target-velocity
feedforward, saturating smoothly: under tanh (td3.actor_squash) it is a softer tracker than the
clipped PD+FF baseline, under soft_clip it equals that baseline wherever |action| <= 0.9.
`tune_prior` searches (kp, kd, kff) for the run's squash on the
mean image error averaged over the tuning scenarios, on the grid that widens where the best gains
sit on its edge (uavjax.evaluation.baselines.widen_grid, the search of the PD and the baselines),
so the actor starts from the best such tracker of the plant and learning can only be judged by
what it adds to it.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from uavjax.config import Config
from uavjax.deploy.numpy_policy import squash
from uavjax.env.observation import ACTION_SIZE, OBS_SIZE, OBS_SLICES
from uavjax.env.tracking import TrackingEnv
from uavjax.evaluation.baselines import classical_policy, tune_on_average
from uavjax.evaluation.pd_tuning import TUNING_SCENARIOS


def prior_matrix(gains) -> jnp.ndarray:
    """(OBS_SIZE, 2) matrix of the PD+FF prior for gains (kp, kd, kff), the same gains on y and z."""
    kp, kd, kff = gains[0], gains[1], gains[2]
    matrix = jnp.zeros((OBS_SIZE, ACTION_SIZE), jnp.float32)
    for field, gain in (("image_offset", kp), ("offset_rate", kd), ("target_velocity", kff)):
        rows = jnp.arange(OBS_SLICES[field].start, OBS_SLICES[field].stop)
        matrix = matrix.at[rows, jnp.arange(ACTION_SIZE)].set(gain)
    return matrix


def prior_policy(gains: jnp.ndarray, obs: jnp.ndarray) -> jnp.ndarray:
    """The prior as a policy: tanh(obs @ prior_matrix(gains)), action in (-1, 1)."""
    return jnp.tanh(obs @ prior_matrix(gains))


def soft_clip_prior_policy(gains: jnp.ndarray, obs: jnp.ndarray) -> jnp.ndarray:
    """The prior of a soft_clip actor: soft_clip(obs @ prior_matrix(gains)), action in (-1, 1)."""
    return squash(obs @ prior_matrix(gains), "soft_clip", jnp)


PRIOR_POLICIES = {"tanh": prior_policy, "soft_clip": soft_clip_prior_policy}  # by td3.actor_squash
# The policy each squash's prior is tuned as: under soft_clip the prior is the clipped PD+FF baseline wherever
# |action| <= 0.9, so it is tuned as that baseline, on the points the baselines' search flies anyway
# (evaluation/baselines.known_scores); under tanh it is a different tracker, tuned as itself.
TUNING_POLICIES = {"tanh": prior_policy, "soft_clip": classical_policy}


def tune_prior(env: TrackingEnv, config: Config, scenarios=TUNING_SCENARIOS) -> tuple[np.ndarray, dict]:
    """The prior's (kp, kd, kff) of least mean image error averaged over scenarios, on the grid that widens at its
    edge, for the run's actor squash (TUNING_POLICIES)."""
    axes = {"kp": tuple(config.pd.tune_kp), "kd": tuple(config.pd.tune_kd), "kff": tuple(config.pd.tune_kff)}
    return tune_on_average(env, config, TUNING_POLICIES[config.td3.actor_squash], axes, scenarios)
