"""The PD+FF prior of a residual actor: a linear policy on the observation, tuned on the plant.

    prior = prior_matrix(gains)          # (OBS_SIZE, 2); gains = (kp, kd, kff)
    action = tanh(obs @ prior)           # what a fresh residual actor does (td3/networks.py Actor)

Per axis, before the tanh: kp * image_offset + kd * offset_rate + kff * target_velocity, all three
observation fields (env/observation.py), so the prior is the PD tracker with target-velocity
feedforward, saturating smoothly. `tune_prior` grid-searches (kp, kd, kff) for this tanh form on
the mean image error averaged over the tuning scenarios, so the actor starts from the best such
tracker of the plant and learning can only be judged by what it adds to it.
"""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np

from uavjax.config import Config
from uavjax.env.observation import ACTION_SIZE, OBS_SIZE, OBS_SLICES
from uavjax.env.tracking import TrackingEnv
from uavjax.evaluation.pd_tuning import TUNING_SCENARIOS, scenario_keys
from uavjax.evaluation.rollout import make_evaluator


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


def tune_prior(env: TrackingEnv, config: Config, scenarios=TUNING_SCENARIOS) -> tuple[np.ndarray, dict]:
    """Grid search over (kp, kd, kff): the gains with the lowest mean image error averaged over scenarios."""
    grid = np.array(list(itertools.product(config.pd.tune_kp, config.pd.tune_kd, config.pd.tune_kff)), np.float32)
    evaluate = make_evaluator(env, prior_policy)
    per_scenario = {}
    for scenario in scenarios:
        keys = scenario_keys(config.eval.seed + 1, scenario, config.pd.tune_episodes)
        metrics = evaluate(jnp.asarray(grid), keys, env.make_params(scenario_weights={scenario: 1.0}))
        per_scenario[scenario] = np.asarray(jax.device_get(metrics["mean_error"])).mean(axis=1)
    objective = np.mean([per_scenario[s] for s in scenarios], axis=0)
    best = int(np.argmin(objective))
    return grid[best], {"grid": grid.tolist(), "objective": objective.tolist(),
                        "per_scenario": {s: v.tolist() for s, v in per_scenario.items()}}
