"""Episode keys, one stream per purpose, so that no test episode is ever flown while learning or tuning.

    training     jax.random.PRNGKey(train.seed), split inside the learner (uavjax/training/learner.py)
    tuning       PD / baseline gain search           scenario_keys(eval.seed + TUNING_SEED_OFFSET, scenario, n)
    validation   choosing among the agents of a pool scenario_keys(eval.seed + VALIDATION_SEED_OFFSET, scenario, n)
    test         the reported comparison             scenario_keys(eval.seed, scenario, n)

Each evaluation stream folds the scenario's name into its seed, so every scenario has its own
episodes and the same keys are flown by every controller compared. Imports nothing of the env.
"""

from __future__ import annotations

import jax

TUNING_SEED_OFFSET = 1
VALIDATION_SEED_OFFSET = 7919  # the offset uavjax.evaluation.selection uses
PURPOSE_SEED_OFFSETS = {"test": 0, "tuning": TUNING_SEED_OFFSET, "validation": VALIDATION_SEED_OFFSET}


def scenario_keys(seed: int, scenario: str, episodes: int) -> jax.Array:
    """The episode keys (episodes,) of a scenario's evaluation set from a seed."""
    return jax.random.split(jax.random.fold_in(jax.random.PRNGKey(seed), sum(map(ord, scenario))), episodes)


def purpose_seed(eval_seed: int, purpose: str) -> int:
    """The seed of an evaluation purpose's stream (test, tuning, validation)."""
    if purpose not in PURPOSE_SEED_OFFSETS:
        raise ValueError(f"unknown episode purpose '{purpose}' (known: {', '.join(PURPOSE_SEED_OFFSETS)})")
    return eval_seed + PURPOSE_SEED_OFFSETS[purpose]


def episode_keys(config, purpose: str, scenario: str, episodes: int | None = None) -> jax.Array:
    """The keys of `episodes` (default eval.episodes) episodes of a scenario for a purpose of the config."""
    count = config.eval.episodes if episodes is None else int(episodes)
    return scenario_keys(purpose_seed(config.eval.seed, purpose), scenario, count)
