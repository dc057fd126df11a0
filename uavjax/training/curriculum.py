"""The training curriculum: which stages a config trains, with which scenarios and reward terms.

Training types (the method's): F = fixed target only; FM = fixed then moving. Schedules:
multistage (stage 1 fixed, stage 2 moving, continuing from stage 1's networks) or one-stage
"combinatory" (all scenarios from the start). With staged_reward, stage 1 trains on the error
terms only and the velocity / acceleration terms join in stage 2 (the thesis' second reading of
multistage training).
"""

from __future__ import annotations

import dataclasses

from uavjax.config import Config, ConfigError

REWARD_SHORT = {"linear": "lin", "exponential": "exp", "achievement": "ach", "exponential+achievement": "exp+ach"}


@dataclasses.dataclass(frozen=True)
class Stage:
    """One stage: its name, scenario weights, whether the dynamic reward terms are on, share of steps."""

    name: str
    scenario_weights: dict
    dynamic_terms: bool
    fraction: float


def stages(config: Config) -> list[Stage]:
    """The stages a config trains, in order; their fractions sum to 1."""
    cur = config.curriculum
    fixed = {"fixed": 1.0}
    first = cur.stage1_fraction
    if cur.staged_reward and cur.schedule == "one-stage":
        raise ConfigError("config curriculum.staged_reward needs the multistage schedule (two stages)")
    if cur.training_type == "F":
        if cur.staged_reward:
            return [Stage("stage1-fixed-error-only", fixed, False, first), Stage("stage2-fixed", fixed, True, 1 - first)]
        return [Stage("stage1-fixed", fixed, True, 1.0)]
    if cur.schedule == "one-stage":
        return [Stage("combinatory", dict(cur.moving_weights), True, 1.0)]
    return [Stage("stage1-fixed", fixed, not cur.staged_reward, first),
            Stage("stage2-moving", dict(cur.moving_weights), True, 1 - first)]


def run_label(config: Config) -> str:
    """Agent type label: training type x schedule x reward, e.g. FM-multistage-exp+ach."""
    cur = config.curriculum
    reward = REWARD_SHORT[config.reward.kind] + ("-staged" if cur.staged_reward else "")
    if cur.training_type == "F":
        return f"F-{reward}"
    return f"FM-{cur.schedule}-{reward}"
