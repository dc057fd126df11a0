"""Test conditions of an evaluation: the disturbance and randomisation an episode is flown under.

By default (`own`) every run is tested under its own training conditions, so `evaluate A B` and
`evaluate B A` test each run the same way; runs that share conditions fly as one group. Explicit
conditions (`nominal`: all off, or a TOML/JSON file with only these sections, then --set overrides)
apply to every run. The conditions are leaves of EnvParams: changing them never recompiles.
"""

from __future__ import annotations

import dataclasses
import json

from uavjax.config import Config, ConfigError, load_file, override, to_dict
from uavjax.env.disturbances import make_disturbance_params
from uavjax.env.randomization import make_randomization_params
from uavjax.env.variants import VARIANTS, variant_changes

SECTIONS = ("disturbance", "randomization")
OWN, NOMINAL = "own", "nominal"


@dataclasses.dataclass(frozen=True)
class ConditionGroup:
    """Runs (indices) tested under one set of conditions; name is '' when there is only one group."""

    name: str
    conditions: dict  # {"disturbance": {...}, "randomization": {...}} as in config.json
    members: tuple[int, ...]


def of_config(config: Config) -> dict:
    """The conditions (disturbance, randomization sections) of a config, as plain dicts."""
    values = to_dict(config)
    return {section: values[section] for section in SECTIONS}


def explicit(source: str, sets=()) -> dict:
    """Conditions given explicitly: 'nominal' or a file of these sections, then section.field=value overrides."""
    config = Config()
    if source != NOMINAL:
        values = load_file(source)
        other = sorted(set(values) - set(SECTIONS))
        if other:
            raise ConfigError(f"conditions file {source}: only sections {', '.join(SECTIONS)} are allowed, "
                              f"got {', '.join(other)}")
        config = override(config, values)
    other = [item for item in sets if item.split(".", 1)[0] not in SECTIONS]
    if other:
        raise ConfigError(f"--set {other[0]}: evaluation conditions are sections {', '.join(SECTIONS)} only")
    return of_config(override(config, list(sets)))


def variant(name: str, extra_latency_steps: int = 0) -> dict:
    """The explicit conditions of a vehicle variant (uavjax/env/variants.py), with extra command latency on top."""
    latency = dict(VARIANTS[name][1]).get("latency_steps", 0) + extra_latency_steps
    changes = [c for c in variant_changes(name) if not c.startswith("randomization.latency_steps=")]
    return explicit(NOMINAL, changes + [f"randomization.latency_steps={latency},{latency}"])


def groups(run_configs: list[Config], given: dict | None) -> list[ConditionGroup]:
    """Runs grouped by the conditions they are tested under (their own, or the given ones for all)."""
    if given is not None:
        return [ConditionGroup("", given, tuple(range(len(run_configs))))]
    found: dict[str, list[int]] = {}
    for index, config in enumerate(run_configs):
        found.setdefault(json.dumps(of_config(config), sort_keys=True), []).append(index)
    named = len(found) > 1
    return [ConditionGroup(f"C{number + 1}" if named else "", json.loads(key), tuple(members))
            for number, (key, members) in enumerate(found.items())]


def summary(conditions: dict) -> str:
    """The fields that differ from the defaults ('nominal' where none do), one line."""
    nominal = of_config(Config())
    changed = [f"{section}.{name}={json.dumps(value)}" for section in SECTIONS
               for name, value in conditions[section].items() if value != nominal[section][name]]
    return ", ".join(changed) or "nominal (no disturbance, no randomisation)"


def apply(env_params, conditions: dict):
    """EnvParams with the disturbance and randomisation of the given conditions (validated)."""
    config = override(Config(), conditions)
    return env_params.replace(disturbance=make_disturbance_params(config.disturbance),
                              randomization=make_randomization_params(config.randomization))
